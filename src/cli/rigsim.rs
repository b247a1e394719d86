//! `chainrig rig-sim`: the virtual rig in real time on a CAN interface.

use anyhow::Result;

use chainrig::sim::rigsim;

use super::common::VirtualRigArgs;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    iface: String,
    #[command(flatten)]
    rig: VirtualRigArgs,
    /// KIND@SECONDS after the drive is first enabled; KIND: sensor,
    /// overload, stale, chain-skip, bus-off, drive-fault, brake-fault, drops,
    /// drive-watchdog; with --canopen also emcy, heartbeat-loss, reboot,
    /// sdo-abort, overspeed.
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
    /// The CANopen personality: TIM40-like torque modules, CiA 406
    /// encoders, a CiA 402 drive and brake (the config needs [canopen]).
    #[arg(long)]
    canopen: bool,
}

pub fn run(args: Args) -> Result<()> {
    let (loaded, mut truth) = args.rig.load()?;
    truth.chain_off = args.chain_off;
    let faults = args
        .fault
        .iter()
        .map(|f| rigsim::parse_fault(f))
        .collect::<Result<Vec<_>, _>>()?;
    rigsim::run(
        &loaded,
        rigsim::RigSimOptions {
            iface: args.iface,
            truth,
            faults,
            offset_deg: args.offset_deg,
            duration_s: args.duration_s,
            canopen: args.canopen,
        },
    )?;
    Ok(())
}
