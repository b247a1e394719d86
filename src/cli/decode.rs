//! `chainrig decode`: every CAN frame of a recording or candump log through
//! any DBC into a CSV or Parquet table (what users otherwise reach for
//! cantools or asammdf to do).

use std::path::PathBuf;

use anyhow::{Result, bail};

use chainrig::io::decode::{DecodeOptions, decode_file, read_dbc};

use super::common::threads;

#[derive(clap::Args)]
pub struct Args {
    /// MCAP recording (ours, or any ROS 2 can_msgs/msg/Frame producer's) or
    /// a can-utils `candump -l` log.
    input: PathBuf,
    /// The DBC to decode with (any DBC, not only the rig's).
    #[arg(long)]
    dbc: PathBuf,
    /// Only these signals: comma-separated `Signal` (in any message) or
    /// `Message.Signal` names.
    #[arg(long, value_delimiter = ',')]
    signals: Option<Vec<String>>,
    /// One row per frame and one column per signal (`Message.Signal`),
    /// instead of one row per (frame, signal).
    #[arg(long)]
    wide: bool,
    /// Value tables (VAL_) as labels: a `label` column (long form), the
    /// label text in the signal's column (wide form).
    #[arg(long)]
    labels: bool,
    /// Only frames of this channel (interface name, or another tool's
    /// frame_id).
    #[arg(long)]
    channel: Option<String>,
    /// The table: `.csv` or `.parquet` (ZSTD).
    #[arg(long)]
    out: PathBuf,
    /// Threads for MCAP chunk decompression (the table does not depend on it).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    if !args.input.exists() {
        bail!("{}: no such file", args.input.display());
    }
    let table = read_dbc(&args.dbc)?;
    let summary = decode_file(
        &args.input,
        table,
        &args.out,
        &DecodeOptions {
            signals: args.signals,
            wide: args.wide,
            labels: args.labels,
            channel: args.channel,
            threads: threads(args.threads),
        },
    )?;
    for e in &summary.skipped_signals {
        eprintln!("warning: not decoded: {e}");
    }
    for w in &summary.read_warnings {
        eprintln!("warning: {w}");
    }
    if let Some(short) = &summary.short {
        eprintln!("warning: {short}");
    }
    for w in &summary.undecoded {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "wrote {}: {} rows, {} signal column(s), from {} of {} frames ({})",
        args.out.display(),
        summary.rows,
        summary.columns,
        summary.frames_decoded,
        summary.frames,
        summary.input_kind
    );
    Ok(())
}
