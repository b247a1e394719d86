//! `chainrig import` and `chainrig export`: can-utils `candump -l` logs.

use std::path::PathBuf;

use anyhow::Result;

use chainrig::config::LoadedConfig;
use chainrig::io::candump::files;

#[derive(clap::Args)]
pub struct ImportArgs {
    log: PathBuf,
    #[arg(long, default_value = "rig-configs/reference-rig.toml")]
    config: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

pub fn import(args: ImportArgs) -> Result<()> {
    let ImportArgs { log, config, out } = args;

    let loaded = LoadedConfig::load(&config)?;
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
