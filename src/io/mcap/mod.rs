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
pub mod schemas;
mod walk;
mod workers;
mod writer;

pub use items::{
    Item, OwnedItem, ReadReport, ReaderOptions, SkipReason, Skipped, SkippedKind, Truncation,
};
pub use reader::RecordingReader;
pub use writer::{Compression, RecordingWriter, WriteStats, WriterOptions};

/// Why a recording could not be read or written; each names the file and,
/// where there is one, the byte offset.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be opened or created.
    #[error("{}: {source}", path.display())]
    Open {
        /// The recording's path.
        path: PathBuf,
        /// The IO error.
        source: io::Error,
    },
    /// Reading failed.
    #[error("{}: at byte {offset}: {source}", path.display())]
    Io {
        /// The recording's path.
        path: PathBuf,
        /// Byte offset where reading failed.
        offset: u64,
        /// The IO error.
        source: io::Error,
    },
    /// mcap's reader refused the file.
    #[error("{}: at byte {offset}: {}", path.display(), mcap_detail(source))]
    Mcap {
        /// The recording's path.
        path: PathBuf,
        /// Byte offset of the record.
        offset: u64,
        /// mcap's error.
        source: McapError,
    },
    /// Writing failed (a full disk, a lost device).
    #[error("{}: writing the recording failed at byte {offset}: {source}", path.display())]
    Write {
        /// The recording's path.
        path: PathBuf,
        /// Byte offset where writing failed.
        offset: u64,
        /// The IO error.
        source: io::Error,
    },
    /// The file holds no bytes at all: nothing was ever recorded in it.
    #[error(
        "{}: the file is empty (0 bytes): no recording was ever written to it",
        path.display()
    )]
    Empty {
        /// The recording's path.
        path: PathBuf,
    },
    /// The file is not an MCAP recording, or a record is larger than the reader takes.
    #[error("{}: at byte {offset}: {message}", path.display())]
    Format {
        /// The recording's path.
        path: PathBuf,
        /// Byte offset of the record.
        offset: u64,
        /// What is wrong.
        message: String,
    },
    /// A chunk declares more uncompressed bytes than the reader allows.
    #[error(
        "{}: at byte {offset}: chunk declares {declared} bytes uncompressed, over the \
         limit of {limit} bytes (ReaderOptions::max_chunk_uncompressed_bytes); refusing to \
         allocate it",
        path.display()
    )]
    ChunkTooLarge {
        /// The recording's path.
        path: PathBuf,
        /// Byte offset of the chunk.
        offset: u64,
        /// Uncompressed size the chunk declares, bytes.
        declared: u64,
        /// `ReaderOptions::max_chunk_uncompressed_bytes`.
        limit: u64,
    },
    /// A frame to write with a DLC over 8.
    #[error(
        "{}: frame id 0x{id:x} has dlc {dlc}; classic CAN frames carry at most 8 bytes",
        path.display()
    )]
    InvalidFrame {
        /// The recording's path.
        path: PathBuf,
        /// The frame's CAN id.
        id: u32,
        /// Its DLC.
        dlc: u8,
    },
    /// A JSON message for a topic the writer was not told of.
    #[error(
        "{}: JSON topic {topic} is not registered; call register_json_topic first",
        path.display()
    )]
    UnregisteredTopic {
        /// The recording's path.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// A JSON topic registered twice.
    #[error("{}: JSON topic {topic} is already registered", path.display())]
    DuplicateTopic {
        /// The recording's path.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// A JSON topic registered with a schema that is not JSON.
    #[error("{}: JSON Schema {schema_name} for {topic} is not valid JSON: {source}", path.display())]
    InvalidSchema {
        /// The recording's path.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The schema's name.
        schema_name: String,
        /// The JSON parser's error.
        source: serde_json::Error,
    },
    /// The decompression worker threads could not start, or stopped.
    #[error("{}: decompression worker threads: {reason}", path.display())]
    Workers {
        /// The recording's path.
        path: PathBuf,
        /// What happened to them.
        reason: String,
    },
}

/// `McapError::Io` displays a fixed text; the I/O error under it is what an
/// operator needs to see ("No space left on device").
fn mcap_detail(e: &McapError) -> String {
    match e {
        McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}
