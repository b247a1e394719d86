//! `chainrig daemon`: the rig PC's service; its options are the daemon's own.

use anyhow::Result;

use chainrig::daemon::{self, DaemonOptions};

pub fn run(mut opts: DaemonOptions) -> Result<()> {
    opts.command_line = std::env::args().skip(1).collect::<Vec<_>>().join(" ");
    daemon::run(opts)?;
    Ok(())
}
