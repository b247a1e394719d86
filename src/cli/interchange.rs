//! `chainrig import` and `chainrig export`: can-utils `candump -l` logs and
//! ASAM MDF 4 (`.mf4`) CAN bus-logging files, in and out.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use chainrig::io::candump::files;
use chainrig::io::decode::read_dbc;
use chainrig::io::mdf4::{self, ExportOptions, Layout, WriteOptions, import::ConfigSource};

use super::common::{config_or_reference, threads};

#[derive(clap::Args)]
pub struct ImportArgs {
    /// A candump -l log or an MDF 4 file (told apart by their first bytes).
    input: PathBuf,
    /// Rig config to attach [default: an MDF file's own (a chainrig export),
    /// else the reference rig, compiled in].
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    out: PathBuf,
}

fn is_mdf(path: &Path) -> Result<bool> {
    let mut head = [0u8; 8];
    let mut f = std::fs::File::open(path).with_context(|| format!("{}", path.display()))?;
    let n = f
        .read(&mut head)
        .with_context(|| format!("{}", path.display()))?;
    Ok(n == 8 && (&head == b"MDF     " || &head == b"UnFinMF "))
}

pub fn import(args: ImportArgs) -> Result<()> {
    let ImportArgs { input, config, out } = args;
    if !is_mdf(&input)? {
        let loaded = config_or_reference(config.as_deref())?;
        let n = files::import(&input, &loaded, &out)?;
        eprintln!("wrote {}: {n} frames", out.display());
        return Ok(());
    }
    let given = match &config {
        Some(p) => Some(chainrig::io::config_files::load_config(p)?),
        None => None,
    };
    let s = mdf4::import(&input, given.as_ref(), &out)?;
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    let config_from = match s.config {
        ConfigSource::File => "the file's own",
        ConfigSource::Given => "--config",
        ConfigSource::Reference => "the reference rig",
    };
    eprintln!(
        "wrote {}: {} frames from {} bus-logging data group(s), {} message(s), config from {config_from}",
        out.display(),
        s.frames,
        s.bus_groups,
        s.messages,
    );
    Ok(())
}

/// What `export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ExportFormat {
    /// A can-utils `candump -l` log (microseconds).
    Candump,
    /// ASAM MDF 4.1 with CAN bus logging, signals, events and attachments.
    Mdf4,
}

/// How MDF 4 data groups are laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum MdfLayout {
    /// One channel group per data group (what analysis tools read fastest).
    Sorted,
    /// All channel groups in one data group, records in time order (as loggers write).
    Unsorted,
}

#[derive(clap::Args)]
pub struct ExportArgs {
    file: PathBuf,
    /// The output format [default: mdf4 for an --out ending in .mf4 or
    /// .mdf, else candump].
    #[arg(long, value_enum)]
    format: Option<ExportFormat>,
    /// The file to write.
    #[arg(long, conflicts_with = "candump")]
    out: Option<PathBuf>,
    /// The candump log to write (the same as `--format candump --out LOG`).
    #[arg(long)]
    candump: Option<PathBuf>,
    /// MDF 4: decode signals with this DBC [default: the recording's own].
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// MDF 4: only the raw bus, no signal groups.
    #[arg(long)]
    raw_only: bool,
    /// MDF 4: the data groups' layout.
    #[arg(long, value_enum, default_value = "sorted")]
    layout: MdfLayout,
    /// MDF 4: plain ##DT data blocks instead of compressed ##DZ.
    #[arg(long)]
    no_compress: bool,
    /// Threads for MCAP chunk decompression (the file does not depend on it).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn export(args: ExportArgs) -> Result<()> {
    let (format, out) = match (args.format, args.out, args.candump) {
        (Some(ExportFormat::Mdf4), _, Some(_)) => {
            bail!("--candump writes a candump log; use --out")
        }
        (f, None, Some(log)) => (f.unwrap_or(ExportFormat::Candump), log),
        (Some(f), Some(out), None) => (f, out),
        (None, Some(out), None) => {
            let ext = out
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase());
            match ext.as_deref() {
                Some("mf4" | "mdf") => (ExportFormat::Mdf4, out),
                _ => (ExportFormat::Candump, out),
            }
        }
        (_, None, None) => bail!("say where to write: --out FILE (or --candump LOG)"),
        (_, Some(_), Some(_)) => unreachable!("clap refuses --out with --candump"),
    };
    if format == ExportFormat::Candump {
        let n = files::export(&args.file, &out)?;
        eprintln!("wrote {}: {n} frames", out.display());
        return Ok(());
    }
    let opts = ExportOptions {
        write: WriteOptions {
            layout: match args.layout {
                MdfLayout::Sorted => Layout::Sorted,
                MdfLayout::Unsorted => Layout::Unsorted,
            },
            compress: !args.no_compress,
            ..WriteOptions::default()
        },
        dbc: args.dbc.as_deref().map(read_dbc).transpose()?,
        raw_only: args.raw_only,
        threads: threads(args.threads),
    };
    let s = mdf4::export(&args.file, &out, &opts)?;
    let signals = match &s.dbc {
        Some(dbc) => format!(
            "{} signal group(s) ({} records) from {dbc}",
            s.signal_groups, s.signal_records
        ),
        None if args.raw_only => "no signal groups (--raw-only)".into(),
        None => "no signal groups (the recording carries no DBC; give --dbc)".into(),
    };
    eprintln!(
        "wrote {}: {} frames, {signals}, {} event(s), {} message(s), {} attachment(s), {} bytes",
        out.display(),
        s.frames,
        s.events,
        s.messages,
        s.attachments,
        s.bytes
    );
    Ok(())
}
