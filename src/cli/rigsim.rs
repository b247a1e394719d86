//! `chainrig rig-sim`: the virtual rig in real time on a CAN interface.

use std::path::PathBuf;

use anyhow::Result;

use chainrig::config::LoadedConfig;
use chainrig::sim::rig::Truth;
use chainrig::sim::rigsim;

use super::NoiseLevel;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    iface: String,
    #[arg(long, default_value = "rig-configs/reference-rig.toml")]
    config: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, value_enum, default_value = "realistic")]
    noise: NoiseLevel,
    /// Transducer frame rate (default: can.transducer_rate_hz).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// KIND@SECONDS after the drive is first enabled; KIND: sensor,
    /// overload, stale, chain-skip, bus-off, drive-fault, brake-fault, drops.
    #[arg(long)]
    fault: Vec<String>,
    /// Lateral offset the rig is set to (moved by hand on a real rig).
    #[arg(long, default_value_t = 0.0)]
    offset_deg: f64,
    /// Stop after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// The chain is off: the output shaft stands still and the input
    /// transducer reads the bearings' drag alone (calibration plan).
    #[arg(long)]
    chain_off: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        iface,
        config,
        seed,
        noise,
        rate_hz,
        fault,
        offset_deg,
        duration_s,
        chain_off,
    } = args;

    let mut loaded = LoadedConfig::load(&config)?;
    if let Some(r) = rate_hz {
        loaded.config.can.transducer_rate_hz = r;
    }
    let rate = loaded.config.can.transducer_rate_hz;
    let mut truth = match noise {
        NoiseLevel::Realistic => Truth::realistic(seed, rate),
        NoiseLevel::None => Truth::noise_free(seed, rate),
    };
    truth.chain_off = chain_off;
    let faults = fault
        .iter()
        .map(|f| rigsim::parse_fault(f))
        .collect::<Result<Vec<_>, _>>()?;
    rigsim::run(
        &loaded,
        rigsim::RigSimOptions {
            iface,
            truth,
            faults,
            offset_deg,
            duration_s,
        },
    )?;
    Ok(())
}
