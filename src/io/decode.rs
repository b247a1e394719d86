//! `chainrig decode`'s edge: a recording (MCAP, ours or any ROS 2
//! `can_msgs/msg/Frame` producer's, an ASAM MDF 4 CAN bus-logging file, or
//! a can-utils `candump -l` log) and a
//! DBC file in, a CSV or Parquet table out, through
//! [`SignalDecoder`](crate::core::signals::SignalDecoder).
//!
//! Every frame is decoded, received and sent alike (our recordings keep
//! the rig's own commands on `/can/<iface>/tx`): the table is what was on
//! the bus, with a `dir` column to tell them apart. Frames of other tools'
//! MCAPs and of candump logs are `rx`.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use crate::core::dbc::{DbcLoadError, DecodeTable};
use crate::core::frame::{Direction, Frame};
use crate::core::signals::{Cell, SelectError, ShortFrames, SignalDecoder};
use crate::io::candump::{CandumpError, parse_line};
use crate::io::mcap::{Item, RecordError, RecordingReader};
use crate::io::mdf4::{Mdf4Error, Mdf4Reader};
use crate::io::table::{FrameMeta, TableError, TableWriter};

/// Why `chainrig decode` failed.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The input or the DBC could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file (`:line` for a candump log's line).
        path: String,
        /// The IO error.
        source: std::io::Error,
    },
    /// The DBC could not be loaded.
    #[error(transparent)]
    Dbc(#[from] DbcLoadError),
    /// `--signals` cannot choose the columns.
    #[error(transparent)]
    Select(#[from] SelectError),
    /// The MCAP recording could not be read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A candump line that is not a frame.
    #[error(transparent)]
    Candump(#[from] CandumpError),
    /// The MDF 4 file could not be read.
    #[error(transparent)]
    Mdf4(#[from] Mdf4Error),
    /// The table could not be written.
    #[error(transparent)]
    Table(#[from] TableError),
    /// The input is neither MCAP nor a candump log.
    #[error(
        "{path}: not an input chainrig decodes: {found}; expected an MCAP file (it starts \
         with the bytes 89 4D 43 41 50 30 0D 0A), an MDF 4 file (`MDF     `) or a candump -l log (lines like \
         `(1767225600.000125) can0 101#C01DFEFF`)"
    )]
    UnknownInput {
        /// The input file.
        path: String,
        /// What its start looks like instead.
        found: String,
    },
}

/// What `chainrig decode` writes, and from which frames.
#[derive(Clone, Debug, Default)]
pub struct DecodeOptions {
    /// Signal names (`Signal` or `Message.Signal`); `None` for all.
    pub signals: Option<Vec<String>>,
    /// One row per frame with a column per signal, instead of one row per signal value.
    pub wide: bool,
    /// Write value-table labels (a `label` column, or label text in wide form).
    pub labels: bool,
    /// Only frames of this channel (MCAP: the interface, or the frame_id
    /// of another tool's frames; candump: the interface).
    pub channel: Option<String>,
    /// Decompression threads for an MCAP input (at least one).
    pub threads: usize,
}

/// What one decode did, for the command's summary and warnings.
#[derive(Clone, Debug, Default)]
pub struct DecodeSummary {
    /// `MCAP` or `candump log`.
    pub input_kind: &'static str,
    /// Frames read (before `channel`).
    pub frames: u64,
    /// Frames that gave at least one row (long) or their row (wide).
    pub frames_decoded: u64,
    /// Rows written.
    pub rows: u64,
    /// Signal columns chosen.
    pub columns: usize,
    /// Signals of the DBC that cannot be decoded (without `--signals`).
    pub skipped_signals: Vec<DbcLoadError>,
    /// Frames too short for some of their signals, when any were.
    pub short: Option<ShortFrames>,
    /// Problems the MCAP reader worked around (a truncated file, skipped chunks).
    pub read_warnings: Vec<String>,
    /// Frames of ids the DBC does not define, and of multiplexer values
    /// none of its signals has: one warning each, with counts per id or value.
    pub undecoded: Vec<String>,
}

/// DBC text from a file; files that are not UTF-8 are read as Windows-1252
/// is for its printable range (Latin-1), as cantools reads DBCs by default.
pub fn read_dbc(path: &Path) -> Result<DecodeTable, DecodeError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| DecodeError::Io {
        path: name.clone(),
        source,
    })?;
    let text = match String::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => e.into_bytes().iter().map(|&b| char::from(b)).collect(),
    };
    Ok(DecodeTable::from_dbc_str(&text, &name)?)
}

enum InputKind {
    Mcap,
    Candump,
    Mdf4,
}

fn sniff(path: &Path) -> Result<InputKind, DecodeError> {
    let name = path.display().to_string();
    let io = |source| DecodeError::Io {
        path: name.clone(),
        source,
    };
    let mut head = Vec::with_capacity(4096);
    std::fs::File::open(path)
        .map_err(io)?
        .take(4096)
        .read_to_end(&mut head)
        .map_err(io)?;
    if head.starts_with(mcap::MAGIC) {
        return Ok(InputKind::Mcap);
    }
    if head.starts_with(b"MDF     ") || head.starts_with(b"UnFinMF ") {
        return Ok(InputKind::Mdf4);
    }
    let text = String::from_utf8_lossy(&head);
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    match first {
        Some(l) if l.starts_with('(') => Ok(InputKind::Candump),
        Some(l) => Err(DecodeError::UnknownInput {
            path: name,
            found: format!(
                "its first line is `{}`",
                l.chars().take(60).collect::<String>()
            ),
        }),
        None if head.is_empty() => Err(DecodeError::UnknownInput {
            path: name,
            found: "the file is empty".into(),
        }),
        None => Err(DecodeError::UnknownInput {
            path: name,
            found: "it holds no frame line".into(),
        }),
    }
}

/// Decodes `input` through `table` into the table file `out`.
pub fn decode_file(
    input: &Path,
    table: DecodeTable,
    out: &Path,
    opts: &DecodeOptions,
) -> Result<DecodeSummary, DecodeError> {
    let kind = sniff(input)?;
    // Refuse a bad OUT before reading anything.
    crate::io::table::TableFormat::of(out)?;
    let (mut decoder, skipped) = SignalDecoder::new(table, opts.signals.as_deref())?;
    let mut writer = TableWriter::create(out, decoder.columns(), opts.wide, opts.labels)?;
    let mut summary = DecodeSummary {
        columns: decoder.columns().len(),
        skipped_signals: skipped,
        ..DecodeSummary::default()
    };
    let mut cells: Vec<Cell> = Vec::new();
    let mut index: u64 = 0;
    let mut on_frame = |channel: &str,
                        dir: Direction,
                        frame: &Frame,
                        summary: &mut DecodeSummary|
     -> Result<(), DecodeError> {
        let i = index;
        index += 1;
        summary.frames += 1;
        if opts.channel.as_deref().is_some_and(|c| c != channel) {
            return Ok(());
        }
        if let Some(slot) = decoder.handle_frame(i, frame, &mut cells) {
            summary.frames_decoded += 1;
            let meta = FrameMeta {
                time_ns: frame.timestamp_ns,
                channel,
                dir: dir.as_str(),
                can_id: frame.id,
                message: decoder.message_name(slot),
            };
            writer.write_frame(&meta, &cells, |c| decoder.label(c))?;
        }
        Ok(())
    };
    match kind {
        InputKind::Mcap => {
            summary.input_kind = "MCAP";
            let report = RecordingReader::open(input)?.read(
                opts.threads.max(1),
                |item| -> Result<(), DecodeError> {
                    if let Item::Frame { iface, dir, frame } = item {
                        on_frame(iface, dir, &frame, &mut summary)?;
                    }
                    Ok(())
                },
            )?;
            if let Some(t) = &report.truncated {
                summary.read_warnings.push(t.message.clone());
            }
            for s in &report.skipped {
                summary.read_warnings.push(format!(
                    "{}: skipped a damaged {:?} at byte {}: {}",
                    input.display(),
                    s.kind,
                    s.at_byte,
                    s.reason
                ));
            }
            if let Some(p) = &report.first_problem {
                summary.read_warnings.push(format!(
                    "{} message(s) could not be read; the first: {p}",
                    report.malformed_messages + report.unknown_channel_messages
                ));
            }
        }
        InputKind::Mdf4 => {
            summary.input_kind = "MDF 4";
            let counts = Mdf4Reader::open(input)?
                .frames(|iface, dir, frame| on_frame(iface, dir, frame, &mut summary))?;
            summary.read_warnings.extend(counts.warnings);
        }
        InputKind::Candump => {
            summary.input_kind = "candump log";
            let name = input.display().to_string();
            let file = std::fs::File::open(input).map_err(|source| DecodeError::Io {
                path: name.clone(),
                source,
            })?;
            for (n, line) in BufReader::new(file).lines().enumerate() {
                let line = line.map_err(|source| DecodeError::Io {
                    path: format!("{name}:{}", n + 1),
                    source,
                })?;
                if let Some(l) = parse_line(&line, &name, n + 1)? {
                    on_frame(l.iface, Direction::Rx, &l.frame, &mut summary)?;
                }
            }
        }
    }
    summary.short = decoder.short_frames().cloned();
    summary.undecoded = decoder.undecoded().warnings(decoder.source());
    summary.rows = writer.finish()?;
    Ok(summary)
}
