//! `chainrig canopen dbc DEVICE.eds`: the DBC messages of a device's
//! mapped TPDOs and RPDOs, from its EDS or DCF.

use std::path::PathBuf;

use anyhow::{Context, Result};

use chainrig::config::eds::Eds;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Write the DBC messages of a device's mapped PDOs (raw scaling: set
    /// the factors and units to the device's afterwards).
    Dbc(DbcArgs),
}

#[derive(clap::Args)]
pub struct DbcArgs {
    /// The device's EDS or DCF.
    eds: PathBuf,
    /// Node id for `$NODEID` (default: a DCF's [DeviceComissioning] NodeID, else 1).
    #[arg(long)]
    node_id: Option<u8>,
    /// Message name prefix: `{PREFIX}Tpdo1`, …; also the sending node's name.
    #[arg(long, default_value = "Device")]
    prefix: String,
    /// Output file (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Dbc(a) => {
            let text = std::fs::read_to_string(&a.eds)
                .with_context(|| format!("reading {}", a.eds.display()))?;
            let name = chainrig::config::file_name(&a.eds);
            let eds = Eds::parse(&text, &name)?;
            let node = a.node_id.or(eds.node_id).unwrap_or(1);
            if !(1..=127).contains(&node) {
                anyhow::bail!("--node-id {node}: expected 1..=127");
            }
            let dbc = eds.dbc(node, &a.prefix)?;
            match a.out {
                Some(p) => {
                    std::fs::write(&p, dbc).with_context(|| format!("writing {}", p.display()))?
                }
                None => print!("{dbc}"),
            }
            Ok(())
        }
    }
}
