//! A chunk record's header: its codec, sizes and CRC, checked against the
//! record that holds it (`parse_chunk`) before anything is decompressed.
//! Apart because it is the step between the reader and the workers, and
//! reads no record inside the chunk.

use super::channels::WalkCtx;
use crate::io::mcap::RecordError;
use crate::io::mcap::items::{ReaderOptions, SkipReason};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(in crate::io::mcap) enum ChunkCodec {
    None,
    Zstd,
    Lz4,
}

/// A chunk record's header fields plus its compressed bytes.
pub(in crate::io::mcap) struct RawChunk<'a> {
    pub(in crate::io::mcap) at: u64,
    pub(in crate::io::mcap) codec: ChunkCodec,
    pub(in crate::io::mcap) uncompressed_size: usize,
    pub(in crate::io::mcap) crc: u32,
    pub(in crate::io::mcap) records: &'a [u8],
}

/// Parses a chunk record body. A chunk whose header does not add up is
/// skipped (`Ok(None)`); the record length around it is still good, so
/// reading can go on.
pub(in crate::io::mcap) fn parse_chunk<'a>(
    ctx: &mut WalkCtx,
    at: u64,
    body: &'a [u8],
    opts: &ReaderOptions,
) -> Result<Option<RawChunk<'a>>, RecordError> {
    pub(super) fn skip<'b>(
        ctx: &mut WalkCtx,
        at: u64,
        reason: SkipReason,
    ) -> Result<Option<RawChunk<'b>>, RecordError> {
        ctx.skip_chunk(at, reason);
        Ok(None)
    }
    let u64_at = |o: usize| u64::from_le_bytes(body[o..o + 8].try_into().expect("8 bytes"));
    if body.len() < 40 {
        return skip(
            ctx,
            at,
            SkipReason::Malformed(format!(
                "chunk record of {} bytes is shorter than a chunk header",
                body.len()
            )),
        );
    }
    let uncompressed_size = u64_at(16);
    let crc = u32::from_le_bytes(body[24..28].try_into().expect("4 bytes"));
    let comp_len = u32::from_le_bytes(body[28..32].try_into().expect("4 bytes")) as usize;
    if body.len() < 40 + comp_len {
        return skip(
            ctx,
            at,
            SkipReason::Malformed(format!(
                "compression name of {comp_len} bytes overruns the chunk record"
            )),
        );
    }
    let compression = &body[32..32 + comp_len];
    let compressed_size = u64_at(32 + comp_len);
    let data = &body[40 + comp_len..];
    let Some(records) = usize::try_from(compressed_size)
        .ok()
        .and_then(|n| data.get(..n))
    else {
        return skip(
            ctx,
            at,
            SkipReason::Malformed(format!(
                "chunk declares {compressed_size} compressed bytes, record holds {}",
                data.len()
            )),
        );
    };
    if uncompressed_size > opts.max_chunk_uncompressed_bytes {
        return Err(RecordError::ChunkTooLarge {
            path: ctx.path.clone(),
            offset: at,
            declared: uncompressed_size,
            limit: opts.max_chunk_uncompressed_bytes,
        });
    }
    let codec = match compression {
        b"" => ChunkCodec::None,
        b"zstd" => ChunkCodec::Zstd,
        b"lz4" => ChunkCodec::Lz4,
        other => {
            return skip(
                ctx,
                at,
                SkipReason::UnsupportedCompression(String::from_utf8_lossy(other).into_owned()),
            );
        }
    };
    Ok(Some(RawChunk {
        at,
        codec,
        uncompressed_size: uncompressed_size as usize,
        crc,
        records,
    }))
}
