//! `chainrig import` and `chainrig export`: can-utils `candump -l` logs.

use std::path::PathBuf;

use anyhow::Result;

use chainrig::io::candump::files;

#[derive(clap::Args)]
pub struct ImportArgs {
    log: PathBuf,
    /// Rig config to attach [default: the reference rig, compiled in].
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    out: PathBuf,
}

pub fn import(args: ImportArgs) -> Result<()> {
    let ImportArgs { log, config, out } = args;

    let loaded = super::common::config_or_reference(config.as_deref())?;
    let n = files::import(&log, &loaded, &out)?;
    eprintln!("wrote {}: {n} frames", out.display());
    Ok(())
}

#[derive(clap::Args)]
pub struct ExportArgs {
    file: PathBuf,
    #[arg(long)]
    candump: PathBuf,
}

pub fn export(args: ExportArgs) -> Result<()> {
    let ExportArgs { file, candump } = args;

    let n = files::export(&file, &candump)?;
    eprintln!("wrote {}: {n} frames", candump.display());
    Ok(())
}
