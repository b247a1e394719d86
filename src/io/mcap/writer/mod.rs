//! Writing a recording: CAN frames as `can_msgs/msg/Frame` (CDR) per
//! interface and direction, JSON topics with their schemas, attachments and
//! metadata, chunks closed by size and by log-time span.
//!
//! The records are laid out here rather than by the `mcap` crate's writer.
//! Its chunk path hands every message to zstd's streaming encoder field by
//! field, each write through two CRC writers, and on the rig PC that cost
//! more than zstd's compression itself (perf of `benches/daemon_path`: the
//! crate's writes and `ZSTD_compressStream2` against the compression; see
//! benches/README.md). Here a chunk's records are appended to one buffer,
//! and when the chunk closes it is compressed in one call, CRC'd once and
//! written whole: a crash can cut a file only between chunks or inside the
//! last one, and never leaves a placeholder chunk header behind.
//!
//! The file is what the crate wrote, record for record: header, then
//! chunks holding each schema and channel before the first message that
//! uses it, attachments and metadata between chunks, data end with the data
//! section's CRC, and a summary of schemas, channels, statistics, chunk,
//! attachment and metadata indexes with summary offsets and the footer's
//! CRC. `tests/record_roundtrip.rs` reads it with the crate's summary reader
//! and Python's `mcap` as well as ours.
//!
//! One concern a file: `options` (what a writer is asked for and reports),
//! `encode` (the byte layout of fields and records), `compress` (the chunk
//! codecs), `state` (`RecordingWriter`: its state, constructors and sink),
//! `messages` (frames and JSON into the open chunk), `chunk` (when a chunk
//! closes, and closing it), `attach` (attachments and metadata, between
//! chunks) and `summary` (the summary and footer). This file only names
//! them.

mod attach;
mod chunk;
mod compress;
mod encode;
mod messages;
mod options;
mod state;
mod summary;

pub use options::{Compression, WriteStats, WriterOptions};
pub use state::RecordingWriter;
