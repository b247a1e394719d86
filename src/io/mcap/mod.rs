//! MCAP recordings of raw CAN frames, rig events, results and signals:
//! the writer, the streaming reader and the recording layout.
//!
//! The writer lays out the records itself (one compression call per chunk;
//! the crate's streaming writer cost the rig PC more than the compression).
//! Reading does not use the `mcap` crate's message iterators: replay must
//! run at several million frames per second, stay in
//! bounded memory on multi-gigabyte recordings and survive files that were cut
//! short by a crash, so the reader takes raw chunk records from mcap's sans-IO
//! [`LinearReader`], decompresses them itself (on worker threads if asked) and
//! walks the records inside. With worker threads, each worker also splits
//! its chunk into compact 32-byte records with the CDR frames decoded
//! (`Predecoded`), because the calling thread runs the measurement core and is the
//! one to keep light.
//!
//! Memory while reading is bounded by [`ReaderOptions`]: the largest
//! allocation is one decompressed chunk (refused above
//! `max_chunk_uncompressed_bytes`), and with `threads >= 2` at most
//! `threads * chunks_in_flight_per_thread` chunks are in flight, their buffers
//! (and their 32-byte record lists, at most twice the chunk's size)
//! recycled from chunk to chunk.

use std::{io, path::PathBuf};

use mcap::McapError;
use thiserror::Error;

pub mod attachments;
mod items;
pub mod layout;
mod reader;
mod walk;
mod workers;
mod writer;

pub use items::{
    Item, OwnedItem, ReadReport, ReaderOptions, SkipReason, Skipped, SkippedKind, Truncation,
};
pub use reader::RecordingReader;
pub use writer::{Compression, RecordingWriter, WriteStats, WriterOptions};

#[derive(Debug, Error)]
pub enum RecordError {
    #[error("{}: {source}", path.display())]
    Open { path: PathBuf, source: io::Error },
    #[error("{}: at byte {offset}: {source}", path.display())]
    Io {
        path: PathBuf,
        offset: u64,
        source: io::Error,
    },
    #[error("{}: at byte {offset}: {}", path.display(), mcap_detail(source))]
    Mcap {
        path: PathBuf,
        offset: u64,
        source: McapError,
    },
    #[error("{}: writing the recording failed at byte {offset}: {source}", path.display())]
    Write {
        path: PathBuf,
        offset: u64,
        source: io::Error,
    },
    #[error("{}: at byte {offset}: {message}", path.display())]
    Format {
        path: PathBuf,
        offset: u64,
        message: String,
    },
    #[error(
        "{}: at byte {offset}: chunk declares {declared} bytes uncompressed, over the \
         limit of {limit} bytes (ReaderOptions::max_chunk_uncompressed_bytes); refusing to \
         allocate it",
        path.display()
    )]
    ChunkTooLarge {
        path: PathBuf,
        offset: u64,
        declared: u64,
        limit: u64,
    },
    #[error(
        "{}: frame id 0x{id:x} has dlc {dlc}; classic CAN frames carry at most 8 bytes",
        path.display()
    )]
    InvalidFrame { path: PathBuf, id: u32, dlc: u8 },
    #[error(
        "{}: JSON topic {topic} is not registered; call register_json_topic first",
        path.display()
    )]
    UnregisteredTopic { path: PathBuf, topic: String },
    #[error("{}: JSON topic {topic} is already registered", path.display())]
    DuplicateTopic { path: PathBuf, topic: String },
    #[error("{}: JSON Schema {schema_name} for {topic} is not valid JSON: {source}", path.display())]
    InvalidSchema {
        path: PathBuf,
        topic: String,
        schema_name: String,
        source: serde_json::Error,
    },
    #[error("{}: decompression worker threads: {reason}", path.display())]
    Workers { path: PathBuf, reason: String },
}

/// `McapError::Io` displays a fixed text; the I/O error under it is what an
/// operator needs to see ("No space left on device").
fn mcap_detail(e: &McapError) -> String {
    match e {
        McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}
