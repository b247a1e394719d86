//! `chainrig daemon`: the rig PC's service.

use std::path::PathBuf;

use anyhow::Result;

use chainrig::daemon::{self, DaemonOptions};

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    config: PathBuf,
    /// Where recordings go (default: daemon.data_dir of the config).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// HTTP address (default: daemon.listen of the config, 127.0.0.1:8080).
    #[arg(long)]
    listen: Option<std::net::SocketAddr>,
    /// CAN interface (default: the config's can.interfaces).
    #[arg(long)]
    iface: Option<String>,
    /// Bearer token file (default: daemon.token_file of the config).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Start the plan at once instead of waiting for POST /plan/start.
    #[arg(long)]
    start: bool,
    /// With --start: the chain-off bearing-calibration plan ([calibration])
    /// instead of the test plan (also POST /plan/calibration/start).
    #[arg(long, requires = "start")]
    calibration: bool,
    /// Confirm operator prompts automatically (unattended virtual-rig runs only).
    #[arg(long)]
    auto_confirm: bool,
    /// Exit once a plan has ended.
    #[arg(long)]
    exit_after_plan: bool,
    /// Drive the in-process virtual rig instead of the CAN interface (demo, dashboard test).
    #[arg(long)]
    virtual_rig: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        config,
        data_dir,
        listen,
        iface,
        token_file,
        start,
        calibration,
        auto_confirm,
        exit_after_plan,
        virtual_rig,
    } = args;
    daemon::run(DaemonOptions {
        config,
        data_dir,
        listen,
        iface,
        token_file,
        start,
        calibration,
        auto_confirm,
        exit_after_plan,
        virtual_rig,
        command_line: std::env::args().skip(1).collect::<Vec<_>>().join(" "),
    })?;
    Ok(())
}
