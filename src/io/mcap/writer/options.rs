//! What a writer is asked for ([`WriterOptions`]: compression, chunk size
//! and span, message indexes) and what it reports having written
//! ([`WriteStats`]). Apart because they are the writer's public face and
//! need nothing of how records are laid out.

use crate::math::units::NS_PER_S_U64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// `level` 0 means zstd's default (3).
    Zstd {
        level: u32,
    },
    Lz4,
    None,
}

#[derive(Clone, Debug)]
pub struct WriterOptions {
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

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WriteStats {
    pub frames: u64,
    pub json_messages: u64,
    pub attachments: u64,
    pub metadata: u64,
    pub chunks: u64,
    pub message_start_ns: u64,
    pub message_end_ns: u64,
}
