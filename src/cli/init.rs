//! `chainrig init DIR`: the compiled-in reference rig's config, DBC and
//! bearing calibration written out as the start of a new rig's config.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use chainrig::config::REFERENCE_FILES;

#[derive(clap::Args)]
pub struct Args {
    /// Folder to write into (created if missing).
    dir: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let dir = &args.dir;
    // All or nothing: a half-written config that mixes old and new files
    // would load as neither.
    let existing: Vec<String> = REFERENCE_FILES
        .iter()
        .map(|(name, _)| dir.join(name))
        .filter(|p| p.exists())
        .map(|p| p.display().to_string())
        .collect();
    if !existing.is_empty() {
        bail!(
            "{}: refusing to overwrite {}; remove them or choose another folder",
            dir.display(),
            existing.join(", ")
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    for (name, text) in REFERENCE_FILES {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    let config = dir.join(REFERENCE_FILES[0].0);
    // What was written must load as it stands.
    chainrig::io::config_files::load_config(&config)?;
    eprintln!(
        "wrote {}: edit it (rig name, [signals] against your DBC, [plan]) and pass it with --config",
        REFERENCE_FILES
            .iter()
            .map(|(n, _)| dir.join(n).display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
