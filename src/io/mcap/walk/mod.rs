//! Walking the records inside a decompressed chunk: the channel table,
//! message heads, CDR frames, and the compact [`Predecoded`] records a worker
//! splits its chunk into so the calling thread only runs the core.
//!
//! One concern a file: `records` (the record format: framing, message
//! heads, length checks), `predecoded` (the 32-byte records a worker makes,
//! with the folder's `unsafe`), `chunk` (a chunk record's header),
//! `channels` (`WalkCtx`: the channel table and report) and `messages`
//! (the walk, message by message). This file only names them.

mod channels;
mod chunk;
mod messages;
mod predecoded;
mod records;

pub(super) use channels::WalkCtx;
pub(super) use chunk::{ChunkCodec, RawChunk, parse_chunk};
pub(super) use predecoded::{Predecoded, prewalk};
pub(super) use records::{parse_record_checked, split_record};
