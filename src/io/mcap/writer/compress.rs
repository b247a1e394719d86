//! The chunk codecs: zstd's bulk compressor kept from chunk to chunk, LZ4
//! framed as the `mcap` crate frames it, or none. Apart because the
//! writer's state holds one and closing a chunk uses it, and it needs
//! nothing of either.

use std::io::{self, Write};

pub(super) enum Codec {
    Zstd(zstd::bulk::Compressor<'static>),
    Lz4,
    None,
}

impl Codec {
    pub(super) fn name(&self) -> &'static str {
        match self {
            Codec::Zstd(_) => "zstd",
            Codec::Lz4 => "lz4",
            Codec::None => "",
        }
    }
}

/// An LZ4 frame, as the `mcap` crate writes it: no block checksums, since
/// the chunk's CRC covers the data.
pub(super) fn lz4_compress(src: &[u8], out: &mut Vec<u8>) -> io::Result<()> {
    let mut enc = lz4::EncoderBuilder::new()
        .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
        .build(std::mem::take(out))?;
    enc.write_all(src)?;
    let (buf, result) = enc.finish();
    *out = buf;
    result
}
