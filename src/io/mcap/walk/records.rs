//! The MCAP record format, as walking needs it: a record's framing
//! (`split_record`), a message's head (`message_head`) and the check that
//! every length prefix in a record fits before `mcap` parses it
//! (`parse_record_checked`, `lengths_fit`). Apart because the reader uses
//! them on the records outside chunks too, and they know nothing of channels.

use mcap::{
    McapError,
    records::{Record, op},
};

use crate::io::mcap::layout::*;

/// `mcap::parse_record` reserves a string's or array's declared length
/// before it reads it, so a damaged length of 4 GB in a 30-byte record
/// allocates 4 GB (found by fuzzing `mcap_read`). Check every length
/// prefix against what the record really holds before handing it over.
pub(in crate::io::mcap) fn parse_record_checked(
    opcode: u8,
    body: &[u8],
) -> mcap::McapResult<Record<'_>> {
    if lengths_fit(opcode, body) {
        mcap::parse_record(opcode, body)
    } else {
        Err(McapError::UnexpectedEof)
    }
}

/// Walk a record's layout (MCAP spec) and check each length-prefixed field
/// fits in the bytes that remain.
pub(super) fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    struct ByteCursor<'a>(&'a [u8]);
    impl ByteCursor<'_> {
        fn skip(&mut self, n: u64) -> Option<()> {
            let n = usize::try_from(n).ok().filter(|&n| n <= self.0.len())?;
            self.0 = &self.0[n..];
            Some(())
        }
        fn u32(&mut self) -> Option<u64> {
            let (b, rest) = self.0.split_first_chunk::<4>()?;
            self.0 = rest;
            Some(u64::from(u32::from_le_bytes(*b)))
        }
        fn u64(&mut self) -> Option<u64> {
            let (b, rest) = self.0.split_first_chunk::<8>()?;
            self.0 = rest;
            Some(u64::from_le_bytes(*b))
        }
        /// A u32-prefixed string, byte array or map.
        fn prefixed32(&mut self) -> Option<()> {
            let n = self.u32()?;
            self.skip(n)
        }
        fn prefixed64(&mut self) -> Option<()> {
            let n = self.u64()?;
            self.skip(n)
        }
        /// A map of strings: its byte length, then key/value strings that
        /// must each fit inside it.
        fn string_map(&mut self) -> Option<()> {
            let n = usize::try_from(self.u32()?)
                .ok()
                .filter(|&n| n <= self.0.len())?;
            let mut inner = ByteCursor(&self.0[..n]);
            while !inner.0.is_empty() {
                inner.prefixed32()?;
                inner.prefixed32()?;
            }
            self.0 = &self.0[n..];
            Some(())
        }
    }
    let mut c = ByteCursor(body);
    let ok = match opcode {
        op::HEADER => c.prefixed32().and_then(|_| c.prefixed32()),
        op::SCHEMA => c
            .skip(2)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed32()),
        op::CHANNEL => c
            .skip(4)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.string_map()),
        op::CHUNK => c
            .skip(28)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed64()),
        op::MESSAGE_INDEX => c.skip(2).and_then(|_| c.prefixed32()),
        op::CHUNK_INDEX => c
            .skip(32)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.skip(8))
            .and_then(|_| c.prefixed32()),
        op::ATTACHMENT => c
            .skip(16)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed64()),
        op::ATTACHMENT_INDEX => c
            .skip(40)
            .and_then(|_| c.prefixed32())
            .and_then(|_| c.prefixed32()),
        op::STATISTICS => c.skip(42).and_then(|_| c.prefixed32()),
        op::METADATA => c.prefixed32().and_then(|_| c.string_map()),
        op::METADATA_INDEX => c.skip(16).and_then(|_| c.prefixed32()),
        _ => Some(()),
    };
    ok.is_some()
}

/// A message record's channel id, log time and data.
#[inline]
pub(super) fn message_head(body: &[u8]) -> Option<(u16, u64, &[u8])> {
    let (head, data) = body.split_first_chunk::<MESSAGE_HEADER_LEN>()?;
    let channel_id = u16::from_le_bytes([head[0], head[1]]);
    let log_time = u64::from_le_bytes(head[6..14].try_into().expect("8 bytes"));
    Some((channel_id, log_time, data))
}

/// Splits `opcode, u64 length, body` off the front of `buf`.
#[inline]
pub(in crate::io::mcap) fn split_record(buf: &[u8]) -> Option<(u8, &[u8], &[u8])> {
    let (prefix, rest) = buf.split_first_chunk::<9>()?;
    let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
    let len = usize::try_from(len).ok().filter(|&l| l <= rest.len())?;
    let (body, after) = rest.split_at(len);
    Some((prefix[0], body, after))
}
