//! What reading a recording yields: items in file order, the report of what
//! was read and what was skipped, and the reader's limits. Shared by the
//! reader, the chunk walk and the decompression workers.

use std::{collections::BTreeMap, fmt};

use crate::core::frame::{Direction, Frame};

/// One thing found in a recording, in file order. Borrowed data lives only
/// for the `visit` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Item<'a> {
    /// `frame.timestamp_ns` is the message log_time.
    Frame {
        iface: &'a str,
        dir: Direction,
        frame: Frame,
    },
    Json {
        topic: &'a str,
        log_time_ns: u64,
        data: &'a [u8],
    },
    Attachment {
        name: &'a str,
        media_type: &'a str,
        log_time_ns: u64,
        data: &'a [u8],
    },
    Metadata {
        name: &'a str,
        map: &'a BTreeMap<String, String>,
    },
    /// A message on a channel that is neither CAN frames nor JSON.
    Other { topic: &'a str, log_time_ns: u64 },
}

/// An [`Item`] that owns its data, for tests and for keeping items past `visit`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OwnedItem {
    Frame {
        iface: String,
        dir: Direction,
        frame: Frame,
    },
    Json {
        topic: String,
        log_time_ns: u64,
        data: Vec<u8>,
    },
    Attachment {
        name: String,
        media_type: String,
        log_time_ns: u64,
        data: Vec<u8>,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    Other {
        topic: String,
        log_time_ns: u64,
    },
}

impl Item<'_> {
    pub fn to_owned_item(&self) -> OwnedItem {
        match *self {
            Item::Frame { iface, dir, frame } => OwnedItem::Frame {
                iface: iface.to_owned(),
                dir,
                frame,
            },
            Item::Json {
                topic,
                log_time_ns,
                data,
            } => OwnedItem::Json {
                topic: topic.to_owned(),
                log_time_ns,
                data: data.to_vec(),
            },
            Item::Attachment {
                name,
                media_type,
                log_time_ns,
                data,
            } => OwnedItem::Attachment {
                name: name.to_owned(),
                media_type: media_type.to_owned(),
                log_time_ns,
                data: data.to_vec(),
            },
            Item::Metadata { name, map } => OwnedItem::Metadata {
                name: name.to_owned(),
                map: map.clone(),
            },
            Item::Other { topic, log_time_ns } => OwnedItem::Other {
                topic: topic.to_owned(),
                log_time_ns,
            },
        }
    }
}

#[derive(Clone, Debug)]
pub struct ReaderOptions {
    /// Chunks declaring more uncompressed bytes than this are refused with
    /// [`RecordError::ChunkTooLarge`]: the decompressed chunk is the largest
    /// allocation the reader makes, and a corrupt header must not dictate it.
    pub max_chunk_uncompressed_bytes: u64,
    /// Largest record read whole into memory (a compressed chunk, an
    /// attachment, the summary section).
    pub max_record_bytes: u64,
    /// Chunks queued or being decompressed per thread when `threads >= 2`.
    pub chunks_in_flight_per_thread: usize,
    /// Seek past the message-index records that the summary's chunk indexes
    /// locate, instead of reading them: reading never uses them, and in
    /// other recorders' files they are 16 B a message, a large part of the
    /// foreign-style benchmark file (see benches/README.md). Blocks that do
    /// not check out are read.
    pub skip_message_indexes: bool,
}

impl Default for ReaderOptions {
    fn default() -> Self {
        Self {
            max_chunk_uncompressed_bytes: 64 << 20,
            max_record_bytes: 64 << 20,
            chunks_in_flight_per_thread: 2,
            skip_message_indexes: true,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkippedKind {
    Chunk,
    Attachment,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SkipReason {
    BadCrc { saved: u32, calculated: u32 },
    Decompress(String),
    SizeMismatch { declared: u64, actual: u64 },
    UnsupportedCompression(String),
    Malformed(String),
}

impl fmt::Display for SkipReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SkipReason::BadCrc { saved, calculated } => write!(
                f,
                "bad CRC: record says 0x{saved:08x}, contents give 0x{calculated:08x}"
            ),
            SkipReason::Decompress(e) => write!(f, "decompression failed: {e}"),
            SkipReason::SizeMismatch { declared, actual } => write!(
                f,
                "declared {declared} bytes uncompressed, decompressed to {actual}"
            ),
            SkipReason::UnsupportedCompression(c) => write!(f, "unsupported compression {c:?}"),
            SkipReason::Malformed(e) => write!(f, "malformed: {e}"),
        }
    }
}

/// A record that was not trusted and not visited; reading went on after it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    pub kind: SkippedKind,
    pub at_byte: u64,
    pub reason: SkipReason,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Everything before this offset was read; the record starting here is incomplete.
    pub at_byte: u64,
    /// Largest log_time among the messages that were read, if any.
    pub last_complete_log_time_ns: Option<u64>,
    pub message: String,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    pub frames: u64,
    pub json_messages: u64,
    pub other_messages: u64,
    pub attachments: u64,
    pub metadata: u64,
    pub chunks_read: u64,
    pub skipped: Vec<Skipped>,
    /// `Some` when the file ends early. Reading still returns `Ok`.
    pub truncated: Option<Truncation>,
    pub footer_present: bool,
    pub summary_present: bool,
    pub bytes_read: u64,
    /// Messages that could not be decoded (bad CDR, non-UTF-8 names); counted, not visited.
    pub malformed_messages: u64,
    /// Messages on channels whose definition was never seen (e.g. it sat in a
    /// skipped chunk of a file without summary); counted, not visited.
    pub unknown_channel_messages: u64,
    /// The first malformed or unknown-channel message, with its offset.
    pub first_problem: Option<String>,
}

impl ReadReport {
    pub fn chunks_skipped(&self) -> usize {
        self.skipped
            .iter()
            .filter(|s| s.kind == SkippedKind::Chunk)
            .count()
    }
}

#[derive(Clone, Debug)]
pub(super) struct SchemaDef {
    pub(super) name: String,
    pub(super) encoding: String,
}

#[derive(Clone, Debug)]
pub(super) struct ChannelDef {
    pub(super) id: u16,
    pub(super) schema_id: u16,
    pub(super) topic: String,
    pub(super) message_encoding: String,
}
