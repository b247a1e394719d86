//! `chainrig calibrate`: a bearing-loss calibration from a chain-off sweep
//! recording and/or CSV points.

use std::path::PathBuf;

use anyhow::{Context, Result};

use chainrig::config::{BearingCalibration, file_name};
use chainrig::core::calibration::{CalibrateOptions, DragPoints, from_csv, read_points_csv};
use chainrig::io::calibration::from_recording;
use chainrig::math::bearing_fit::FitForm;

#[derive(clap::Args)]
pub struct Args {
    /// The sweep recording (`chainrig simulate --calibration-sweep`, or the daemon's).
    recording: Option<PathBuf>,
    /// The rig config to replay the recording with, instead of the one it
    /// carries as an attachment (a recording without one needs it).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    out: PathBuf,
    /// DragPoints for the input shaft instead of the recording's.
    #[arg(long)]
    input_csv: Option<PathBuf>,
    /// DragPoints for the output shaft (it does not turn with the chain off).
    #[arg(long)]
    output_csv: Option<PathBuf>,
    /// Polynomial order (1 or 2).
    #[arg(long, default_value_t = 1)]
    order: usize,
    /// Fit c0·sign(ω) + c1·ω instead of a polynomial.
    #[arg(long)]
    coulomb_viscous: bool,
    /// With CSV points only: the rig's name and the date of the measurement.
    #[arg(long)]
    rig: Option<String>,
    #[arg(long)]
    date: Option<String>,
}

pub fn run(args: Args) -> Result<()> {
    let csv = |p: Option<PathBuf>| -> Result<Option<(String, DragPoints)>> {
        p.map(|p| {
            let text =
                std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            let name = file_name(&p);
            Ok((name.clone(), read_points_csv(&text, &name)?))
        })
        .transpose()
    };
    let opts = CalibrateOptions {
        form: if args.coulomb_viscous {
            FitForm::CoulombViscous
        } else {
            FitForm::Polynomial
        },
        order: args.order,
        input_csv: csv(args.input_csv)?,
        output_csv: csv(args.output_csv)?,
    };
    let cal = match &args.recording {
        Some(r) => {
            let config = args
                .config
                .as_deref()
                .map(chainrig::io::config_files::load_config)
                .transpose()?;
            from_recording(r, config, &opts)?
        }
        None => {
            let rig = args
                .rig
                .context("--rig: needed when calibrating from CSV alone")?;
            let date = args
                .date
                .context("--date YYYY-MM-DD: needed when calibrating from CSV alone")?;
            from_csv(&rig, &date, &opts)?
        }
    };
    let out = &args.out;
    let text = cal.to_toml_string();
    // What we write must load: the same checks as any calibration file.
    BearingCalibration::from_toml_str(&text, &out.display().to_string())?;
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    for (shaft, f) in [("input", &cal.input), ("output", &cal.output)] {
        eprintln!(
            "{shaft}: T_b = {:.5} N·m + {:.3e} N·m/(rad/s)·ω  (u {:.1e}, {:.1e}; residual sd {:.2e} N·m, R² {:.4}, {:.0}–{:.0} rpm, {} points)",
            f.coefficients[0],
            f.coefficients[1],
            f.covariance[0][0].sqrt(),
            f.covariance[1][1].sqrt(),
            f.residual_sd_nm,
            f.r_squared,
            f.speed_min_rpm,
            f.speed_max_rpm,
            f.points.len()
        );
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}
