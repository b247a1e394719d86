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
        /// The CAN interface: from a `/can/<iface>/<dir>` topic, or a foreign message's `frame_id`.
        iface: &'a str,
        /// Received or sent, from the topic (a foreign message counts as received).
        dir: Direction,
        /// The frame, timestamped with the message's log time.
        frame: Frame,
    },
    /// A JSON message (`/rig/events`, `/rig/results`, `/rig/signals`, or another tool's).
    Json {
        /// The channel's topic.
        topic: &'a str,
        /// The message's log time, ns since the Unix epoch.
        log_time_ns: u64,
        /// The message's JSON bytes.
        data: &'a [u8],
    },
    /// An attachment (the config, DBC, bearing calibration).
    Attachment {
        /// The attachment's name (a file name).
        name: &'a str,
        /// Its media type, which says which file it is.
        media_type: &'a str,
        /// Its log time, ns since the Unix epoch.
        log_time_ns: u64,
        /// Its bytes, as attached.
        data: &'a [u8],
    },
    /// A metadata record (the producer's, the virtual rig's truth).
    Metadata {
        /// The metadata record's name.
        name: &'a str,
        /// Its key–value pairs.
        map: &'a BTreeMap<String, String>,
    },
    /// A message on a channel that is neither CAN frames nor JSON.
    Other {
        /// The channel's topic.
        topic: &'a str,
        /// The message's log time, ns since the Unix epoch.
        log_time_ns: u64,
    },
}

/// An [`Item`] that owns its data, for tests and for keeping items past `visit`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OwnedItem {
    /// See [`Item::Frame`].
    Frame {
        /// The CAN interface.
        iface: String,
        /// Received or sent.
        dir: Direction,
        /// The frame, timestamped with the message's log time.
        frame: Frame,
    },
    /// See [`Item::Json`].
    Json {
        /// The channel's topic.
        topic: String,
        /// The message's log time, ns since the Unix epoch.
        log_time_ns: u64,
        /// The message's JSON bytes.
        data: Vec<u8>,
    },
    /// See [`Item::Attachment`].
    Attachment {
        /// The attachment's name.
        name: String,
        /// Its media type.
        media_type: String,
        /// Its log time, ns since the Unix epoch.
        log_time_ns: u64,
        /// Its bytes.
        data: Vec<u8>,
    },
    /// See [`Item::Metadata`].
    Metadata {
        /// The metadata record's name.
        name: String,
        /// Its key–value pairs.
        map: BTreeMap<String, String>,
    },
    /// See [`Item::Other`].
    Other {
        /// The channel's topic.
        topic: String,
        /// The message's log time, ns since the Unix epoch.
        log_time_ns: u64,
    },
}

impl Item<'_> {
    /// A copy that owns its data.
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

/// The reader's limits and choices.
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

/// What kind of record was skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkippedKind {
    /// A chunk, with every message in it.
    Chunk,
    /// An attachment.
    Attachment,
}

/// Why a record was skipped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SkipReason {
    /// The CRC stored in the record differs from its contents'.
    BadCrc {
        /// The CRC the record carries.
        saved: u32,
        /// The CRC of the contents as read.
        calculated: u32,
    },
    /// The chunk would not decompress; the decompressor's message.
    Decompress(String),
    /// The chunk decompressed to another size than its header declares.
    SizeMismatch {
        /// Uncompressed size the chunk header declares, bytes.
        declared: u64,
        /// Size it decompressed to, bytes.
        actual: u64,
    },
    /// A compression other than zstd, lz4 or none; its name.
    UnsupportedCompression(String),
    /// The record's contents do not parse; what is wrong.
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
    /// A chunk or an attachment.
    pub kind: SkippedKind,
    /// Byte offset of the record in the file.
    pub at_byte: u64,
    /// Why it was skipped.
    pub reason: SkipReason,
}

/// Where a cut file ends: what was read before the incomplete record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Everything before this offset was read; the record starting here is incomplete.
    pub at_byte: u64,
    /// Largest log_time among the messages that were read, if any.
    pub last_complete_log_time_ns: Option<u64>,
    /// The reader's sentence for it, naming the file and the offsets.
    pub message: String,
}

/// What reading a recording found: counts of what was visited, what was
/// skipped, and whether the file was whole.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// CAN frames visited.
    pub frames: u64,
    /// JSON messages visited.
    pub json_messages: u64,
    /// Messages on channels that are neither CAN frames nor JSON.
    pub other_messages: u64,
    /// Attachments visited.
    pub attachments: u64,
    /// Metadata records visited.
    pub metadata: u64,
    /// Chunks decompressed and walked.
    pub chunks_read: u64,
    /// Records that were not trusted and not visited, in file order.
    pub skipped: Vec<Skipped>,
    /// `Some` when the file ends early. Reading still returns `Ok`.
    pub truncated: Option<Truncation>,
    /// The file ends with a footer record.
    pub footer_present: bool,
    /// The footer points to a summary section.
    pub summary_present: bool,
    /// Bytes of the file read.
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
    /// How many chunks were skipped.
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
