//! The `chainrig` command line: the front doors to one measurement core,
//! one file per subcommand, and `common` for what several of them share.
//! This is the binary edge: errors become `anyhow` here and nowhere else.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod calibrate;
mod campaigns;
mod canopen;
mod common;
mod daemon;
mod decode;
mod fit;
mod init;
mod interchange;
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
    /// Turn a can-utils `candump -l` log or an ASAM MDF 4 CAN bus-logging
    /// file into a chainrig recording.
    Import(interchange::ImportArgs),
    /// Write a recording as a can-utils `candump -l` log or an ASAM MDF 4
    /// file (raw bus, DBC signals, events, attachments).
    Export(interchange::ExportArgs),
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
        Command::Import(a) => interchange::import(a),
        Command::Export(a) => interchange::export(a),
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
