//! `chainrig daemon`: the rig PC's service; its options are the daemon's
//! own. The binary wires the in-process virtual rig (`--virtual-rig`) in,
//! so the daemon's production loop knows only a frame bus.

use anyhow::Result;

use chainrig::daemon::{self, DaemonOptions, VirtualRigFactory};
use chainrig::io::bus::FrameBus;
use chainrig::sim::virtual_bus::VirtualBus;

pub fn run(mut opts: DaemonOptions) -> Result<()> {
    opts.command_line = std::env::args().skip(1).collect::<Vec<_>>().join(" ");
    let virtual_rig: Option<VirtualRigFactory> = opts.virtual_rig.then(|| {
        Box::new(|loaded: &_, chain_off| {
            VirtualBus::new(loaded, chain_off)
                .map(|b| Box::new(b) as Box<dyn FrameBus>)
                .map_err(|e| e.to_string())
        }) as VirtualRigFactory
    });
    daemon::run(opts, virtual_rig)?;
    Ok(())
}
