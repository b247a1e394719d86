//! What a writer is asked for ([`WriterOptions`]: compression, chunk size
//! and span, message indexes) and what it reports having written
//! ([`WriteStats`]). Apart because they are the writer's public face and
//! need nothing of how records are laid out.

use crate::math::units::NS_PER_S_U64;

/// How each chunk's records are compressed, as the MCAP chunk's
/// `compression` field names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// zstd, what the recorder writes.
    Zstd {
        /// zstd's level; 0 means zstd's default (3).
        level: u32,
    },
    /// LZ4 frames, the other compression every MCAP reader knows.
    Lz4,
    /// Records stored as they are.
    None,
}

/// How a recording is laid out: compression, when a chunk closes, whether
/// message indexes are written.
#[derive(Clone, Debug)]
pub struct WriterOptions {
    /// The chunks' compression.
    pub compression: Compression,
    /// A chunk is closed before its uncompressed records would exceed this.
    pub chunk_size_bytes: u64,
    /// A chunk is closed before the log_time range it holds would reach this,
    /// which bounds what a crash can lose.
    pub max_chunk_span_ns: u64,
    /// Per-chunk, per-channel (log_time, offset) tables. Replay reads chunk by
    /// chunk and never uses them, and they cost 16 B per message: measured on
    /// reference-rig traffic, about as much as the compressed frames
    /// themselves (see benches/README.md). So they are off by default.
    /// The summary's chunk indexes and statistics are always written, so tools
    /// can still seek by time, and topic-filtered readers scan the chunks.
    pub emit_message_indexes: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            // Level 1, not 3: on reference-rig traffic it compresses much
            // faster for a few more bytes (`zstd -b1 -e3` on a daemon
            // recording's chunks, and the recorder's files in
            // `benches/daemon_path`; see benches/README.md). The recorder
            // runs beside the 50 Hz loop on the rig PC, so its CPU counts.
            compression: Compression::Zstd { level: 1 },
            chunk_size_bytes: 4 * 1024 * 1024,
            max_chunk_span_ns: NS_PER_S_U64,
            emit_message_indexes: false,
        }
    }
}

/// What a finished recording holds, as its summary's statistics record
/// says.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WriteStats {
    /// CAN frames written, both directions, every interface.
    pub frames: u64,
    /// JSON messages written (the rig's events, results and signals).
    pub json_messages: u64,
    /// Attachments written (the rig config, its DBC, a calibration).
    pub attachments: u64,
    /// Metadata records written.
    pub metadata: u64,
    /// Chunks closed and written.
    pub chunks: u64,
    /// log_time of the earliest message, ns on the recording's clock.
    pub message_start_ns: u64,
    /// log_time of the latest message, ns on the recording's clock.
    pub message_end_ns: u64,
}
