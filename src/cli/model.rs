//! `chainrig model`: model predictions over a grid.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use chainrig::config::{Beta, ModelKind, ModelOptions, TensionFrom, file_name};
use chainrig::model::grid::{self, GridSpec, parse_axis};
use chainrig::model::multibody::MultibodyModel;
use chainrig::model::{EfficiencyMap, EfficiencyModel, ZhangTak};

use super::common::{ContactFactorArg, KindArg, PresetArg, TensionFromArg, ThetaFromArg};

#[derive(clap::Args)]
pub struct Args {
    /// Rig config [default: the reference rig, compiled in].
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    reading: Reading,
    /// Input speeds: a list (40,60,80) or start:stop:step [default: 40:80:10].
    #[arg(long)]
    speeds: Option<String>,
    /// Output torques, or input torques with --tension-from input [default: 5:9:1].
    #[arg(long)]
    torques: Option<String>,
    /// Lateral offset angles in degrees [default: 0,1,2,3].
    #[arg(long)]
    offsets: Option<String>,
    /// D_chain values in N·s/m [default: 40,60,80].
    #[arg(long)]
    damping: Option<String>,
    /// μ1 (pin–bush) instead of the config's.
    #[arg(long)]
    mu1: Option<f64>,
    /// μ2 (bush–roller) instead of the config's.
    #[arg(long)]
    mu2: Option<f64>,
    /// Use an efficiency map (CSV: speed_rpm,torque_nm,efficiency_percent)
    /// instead of Zhang–Tak.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Write the grid here: .csv or .json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No table on stdout.
    #[arg(long)]
    quiet: bool,
}

/// The reading of the Zhang–Tak model, overriding the config's [model].
#[derive(clap::Args)]
struct Reading {
    /// The predictor (overrides [model] kind).
    #[arg(long, value_enum)]
    kind: Option<KindArg>,
    /// The reading of the printed equations (overrides [model] preset).
    #[arg(long, value_enum)]
    preset: Option<PresetArg>,
    #[arg(long, value_enum)]
    contact_factor: Option<ContactFactorArg>,
    #[arg(long, value_enum)]
    theta_from: Option<ThetaFromArg>,
    /// max_pressure_angle | a pressure angle in degrees
    #[arg(long)]
    beta: Option<String>,
    #[arg(long, value_enum)]
    tension_from: Option<TensionFromArg>,
}

impl Reading {
    fn apply(&self, o: &mut ModelOptions) -> Result<()> {
        if let Some(k) = self.kind {
            o.kind = k.into();
        }
        if let Some(p) = self.preset {
            o.preset = p.into();
        }
        if let Some(v) = self.contact_factor {
            o.contact_factor = v.into();
        }
        if let Some(v) = self.theta_from {
            o.theta_from = v.into();
        }
        if let Some(v) = &self.beta {
            o.beta = match v.as_str() {
                "max_pressure_angle" => Beta::MaxPressureAngle,
                d => Beta::Degrees(d.parse().map_err(|_| {
                    anyhow::anyhow!(
                        "--beta: '{d}' is neither max_pressure_angle nor a number of degrees"
                    )
                })?),
            };
        }
        if let Some(v) = self.tension_from {
            o.tension_from = v.into();
        }
        Ok(())
    }
}

pub fn run(args: Args) -> Result<()> {
    let loaded = super::common::config_or_reference(args.config.as_deref())?;
    let config = std::path::PathBuf::from(&loaded.source);
    let mut options = loaded.config.model;
    args.reading.apply(&mut options)?;
    let mut geometry = loaded.config.chain.clone();
    if let Some(m) = args.mu1 {
        geometry.mu1 = m;
    }
    if let Some(m) = args.mu2 {
        geometry.mu2 = m;
    }
    let paper = GridSpec::paper();
    let axis = |spec: &Option<String>, option: &str, default: Vec<f64>| -> Result<Vec<f64>> {
        match spec {
            Some(s) => Ok(parse_axis(s, option)?),
            None => Ok(default),
        }
    };
    let spec = GridSpec {
        speeds_rpm: axis(&args.speeds, "--speeds", paper.speeds_rpm)?,
        torques_nm: axis(&args.torques, "--torques", paper.torques_nm)?,
        offsets_deg: axis(&args.offsets, "--offsets", paper.offsets_deg)?,
        dampings_ns_per_m: axis(&args.damping, "--damping", paper.dampings_ns_per_m)?,
        torque_is_input: options.tension_from == TensionFrom::Input,
    };
    if options.kind == ModelKind::Map && args.map.is_none() {
        bail!(
            "{}: [model] kind = \"map\" needs --map FILE",
            config.display()
        );
    }
    let model: Box<dyn EfficiencyModel> = match &args.map {
        None if options.kind == ModelKind::Multibody => {
            // One simulation per point: seconds each (see `chainrig multibody`
            // for a parallel, sharded grid of the same model).
            let zt = ZhangTak::new(geometry, options)
                .with_context(|| format!("{}", config.display()))?;
            Box::new(MultibodyModel::reference_rig(zt))
        }
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read", p.display()))?;
            let name = file_name(p);
            Box::new(EfficiencyMap::from_csv_str(&text, &name)?)
        }
        None => Box::new(
            ZhangTak::new(geometry, options).with_context(|| format!("{}", config.display()))?,
        ),
    };
    let rows = grid::evaluate(model.as_ref(), &spec)?;
    if !args.quiet {
        println!(
            "model {}{} over {} points",
            model.name(),
            if args.map.is_none() && options.kind == ModelKind::Analytical {
                format!(", preset {}", options.preset)
            } else {
                String::new()
            },
            rows.len()
        );
        print!("{}", grid::to_table(&rows));
    }
    if let Some(p) = &args.out {
        let text = match p.extension().and_then(|e| e.to_str()) {
            Some("csv") => grid::to_csv(&rows),
            Some("json") => grid::to_json(&spec, &rows),
            _ => bail!(
                "--out {}: expected a file ending in .csv or .json",
                p.display()
            ),
        };
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
