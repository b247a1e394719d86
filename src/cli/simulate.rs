//! `chainrig simulate`: the virtual rig runs the plan and records it.

use std::path::PathBuf;

use anyhow::{Context, Result};

use chainrig::config::RigConfig;
use chainrig::io::mcap::{Compression, WriterOptions};
use chainrig::sim::simulate::{Schedule, record_to_mcap, simulated_calibration};

use super::common::{Codec, VirtualRigArgs};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    rig: VirtualRigArgs,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_delimiter = ',')]
    speeds: Option<Vec<f64>>,
    #[arg(long, value_delimiter = ',')]
    torques: Option<Vec<f64>>,
    #[arg(long, value_delimiter = ',')]
    offsets: Option<Vec<f64>>,
    #[arg(long)]
    repeats: Option<u32>,
    #[arg(long)]
    run_length_s: Option<f64>,
    /// Set a transducer fault status in the middle of run COND:REPEAT.
    #[arg(long)]
    fault_run: Option<String>,
    #[arg(long, value_enum, default_value = "zstd")]
    compression: Codec,
    #[arg(long, default_value_t = 3)]
    zstd_level: u32,
    /// Also write the virtual rig's simulated chain-off bearing calibration here.
    #[arg(long)]
    write_bearings: Option<PathBuf>,
    /// Run the bearing-calibration sweep with the chain off instead of the
    /// plan: the input shaft at each of these speeds (rpm), up then down.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_missing_value = "50,75.6,101.1,126.7,152.2,177.8,203.3,228.9,254.4,280")]
    calibration_sweep: Option<Vec<f64>>,
    /// Seconds recorded at each speed of the sweep, after settling.
    #[arg(long, default_value_t = 5.0)]
    hold_s: f64,
}

pub fn run(args: Args) -> Result<()> {
    let (mut loaded, mut truth) = args.rig.load()?;
    let c = &mut loaded.config;
    let overridden = args.rig.rate_hz.is_some()
        || args.speeds.is_some()
        || args.torques.is_some()
        || args.offsets.is_some()
        || args.repeats.is_some()
        || args.run_length_s.is_some();
    if let Some(v) = args.speeds {
        c.plan.speeds_rpm = v;
    }
    if let Some(v) = args.torques {
        c.plan.torques_nm = v;
    }
    if let Some(v) = args.offsets {
        c.plan.offsets_deg = v;
    }
    if let Some(v) = args.repeats {
        c.plan.repeats = v;
    }
    if let Some(v) = args.run_length_s {
        c.plan.run_length_s = v;
    }
    if overridden {
        // The attached config must be the one the rig really ran.
        loaded.text = toml::to_string(&loaded.config).context("re-serialising the config")?;
        RigConfig::from_toml_str(&loaded.text, &loaded.source)?;
    }
    if let Some(f) = args.fault_run {
        let (a, b) = f
            .split_once(':')
            .context("--fault-run: expected COND:REPEAT, e.g. 3:2")?;
        truth.fault_run = Some((
            a.parse().context("--fault-run: condition index")?,
            b.parse().context("--fault-run: repeat index")?,
        ));
    }
    if let Some(p) = args.write_bearings {
        let speeds: Vec<f64> = (0..10).map(|i| 50.0 + i as f64 * (230.0 / 9.0)).collect();
        let cal = simulated_calibration(&truth, &loaded.config.rig.name, &speeds, 0.0008);
        std::fs::write(&p, cal.to_toml_string())
            .with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    let opts = WriterOptions {
        compression: match args.compression {
            Codec::Zstd => Compression::Zstd {
                level: args.zstd_level,
            },
            Codec::Lz4 => Compression::Lz4,
            Codec::None => Compression::None,
        },
        ..WriterOptions::default()
    };
    let command_line: Vec<String> = std::env::args().skip(1).collect();
    let schedule = match args.calibration_sweep {
        Some(speeds_rpm) => Schedule::CalibrationSweep {
            speeds_rpm,
            hold_s: args.hold_s,
        },
        None => Schedule::Plan,
    };
    let (report, _) = record_to_mcap(
        &loaded,
        truth,
        &schedule,
        &args.out,
        opts,
        &command_line.join(" "),
    )?;
    eprintln!(
        "wrote {}: {} runs in {} conditions",
        args.out.display(),
        report.runs.len(),
        report.conditions.len()
    );
    Ok(())
}
