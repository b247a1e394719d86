//! The `chainrig` command line: the front doors to one measurement core,
//! one file per subcommand. This is the binary edge: errors become
//! `anyhow` here and nowhere else.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};

use chainrig::config::LoadedConfig;
use chainrig::sim::rig::Truth;

mod calibrate;
mod campaigns;
mod candump;
mod canopen;
mod daemon;
mod decode;
mod fit;
mod init;
mod model;
mod multibody;
mod recover;
mod replay;
mod report;
mod rigsim;
mod simulate;

#[derive(Parser)]
#[command(
    name = "chainrig",
    version,
    about = "Roller-chain efficiency rig: acquisition, replay, comparison"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Segment {
    Auto,
    Events,
    SteadyState,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum NoiseLevel {
    Realistic,
    None,
}

/// The virtual rig that `simulate` and `rig-sim` run: its config, seed,
/// noise and transducer rate.
#[derive(clap::Args)]
struct VirtualRigArgs {
    /// Rig config [default: the reference rig, compiled in].
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, value_enum, default_value = "realistic")]
    noise: NoiseLevel,
    /// Transducer frame rate (overrides can.transducer_rate_hz).
    #[arg(long)]
    rate_hz: Option<f64>,
}

impl VirtualRigArgs {
    /// The config with the rate applied, and the rig's truth at that rate.
    fn load(&self) -> Result<(LoadedConfig, Truth)> {
        let mut loaded = config_or_reference(self.config.as_deref())?;
        if let Some(r) = self.rate_hz {
            loaded.config.can.transducer_rate_hz = r;
        }
        let rate = loaded.config.can.transducer_rate_hz;
        let truth = match self.noise {
            NoiseLevel::Realistic => Truth::realistic(self.seed, rate),
            NoiseLevel::None => Truth::noise_free(self.seed, rate),
        };
        Ok((loaded, truth))
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum Codec {
    Zstd,
    Lz4,
    None,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a recording into per-run and per-condition results.
    Replay(replay::Args),
    /// Make a bearing-loss calibration from a chain-off sweep recording
    /// and/or CSV points (`speed_rpm,drag_nm[,sd_nm]`).
    Calibrate(calibrate::Args),
    /// Rewrite a damaged recording into a valid, indexed MCAP file.
    Recover(recover::Args),
    /// Decode every frame of a recording or candump log through any DBC into
    /// a CSV or Parquet table of signal values.
    Decode(decode::Args),
    /// Turn a can-utils `candump -l` log into a chainrig recording.
    Import(candump::ImportArgs),
    /// Write a recording's frames as a can-utils `candump -l` log.
    Export(candump::ExportArgs),
    /// Run the test plan on the virtual rig and record it to MCAP.
    Simulate(simulate::Args),
    /// The rig PC's service: live acquisition over SocketCAN, the test-plan
    /// sequencer, safety, MCAP recording and the HTTP API.
    Daemon(chainrig::daemon::DaemonOptions),
    /// The virtual rig in real time on a CAN interface: follows DriveCommand
    /// and BrakeCommand, stops on its 200 ms watchdogs, injects faults.
    RigSim(rigsim::Args),
    /// Model predictions over a grid (default: the paper's grid).
    Model(model::Args),
    /// The multibody chain-drive model (seed 001) at a point or over a grid;
    /// `multibody merge` joins sharded results.
    Multibody(multibody::Args),
    /// Compare campaigns with the model: report.html, report.md, comparison.csv.
    Report(report::Args),
    /// Least-squares fit of μ and D_chain to measured conditions (pooled).
    Fit(fit::Args),
    /// CANopen helpers: `canopen dbc DEVICE.eds` writes the DBC of a device's PDOs.
    #[command(subcommand)]
    Canopen(canopen::Command),
    /// Write the reference rig's config, DBC and bearing calibration into
    /// DIR, as the start of a new rig's config (never overwrites).
    Init(init::Args),
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Replay(a) => replay::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Recover(a) => recover::run(a),
        Command::Decode(a) => decode::run(a),
        Command::Import(a) => candump::import(a),
        Command::Export(a) => candump::export(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Daemon(a) => daemon::run(a),
        Command::RigSim(a) => rigsim::run(a),
        Command::Model(a) => model::run(a),
        Command::Multibody(a) => multibody::run(a),
        Command::Report(a) => report::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Canopen(c) => canopen::run(c),
        Command::Init(a) => init::run(a),
    }
}

/// A config-file enum from a command-line string, with the option named.
pub(crate) fn parse_enum<T: serde::de::DeserializeOwned>(
    value: &str,
    option: &str,
    expected: &str,
) -> Result<T> {
    use serde::de::IntoDeserializer;
    let de: serde::de::value::StrDeserializer<'_, serde::de::value::Error> =
        value.into_deserializer();
    T::deserialize(de)
        .map_err(|_| anyhow::anyhow!("{option}: unknown value '{value}', expected {expected}"))
}

/// `--config` when given, else the compiled-in reference rig: the commands
/// that default to it work from any folder.
pub(crate) fn config_or_reference(path: Option<&std::path::Path>) -> Result<LoadedConfig> {
    Ok(match path {
        Some(p) => chainrig::io::config_files::load_config(p)?,
        None => LoadedConfig::reference(),
    })
}

pub(crate) fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(4)
    })
}
