//! MCAP's byte layout as the writer appends it: the magic, little-endian
//! fields, length-prefixed strings and maps, records behind their opcode
//! and length, and the sizes of definition records as the chunk limit
//! counts them. Apart because every other file of the writer builds on it
//! and it knows nothing of the writer's state.

use std::collections::BTreeMap;

use crate::io::mcap::layout::*;

pub(super) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

pub(super) fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

pub(super) fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends a record: opcode, length, then the body that `body` appends.
pub(super) fn put_record(out: &mut Vec<u8>, opcode: u8, body: impl FnOnce(&mut Vec<u8>)) {
    out.push(opcode);
    let len_at = out.len();
    put_u64(out, 0);
    body(out);
    let len = (out.len() - len_at - 8) as u64;
    out[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
}

/// A map's entries behind their byte length.
pub(super) fn put_map(out: &mut Vec<u8>, entries: impl FnOnce(&mut Vec<u8>)) {
    let len_at = out.len();
    out.extend_from_slice(&[0; 4]);
    entries(out);
    let len = (out.len() - len_at - 4) as u32;
    out[len_at..len_at + 4].copy_from_slice(&len.to_le_bytes());
}

pub(super) fn put_string_map(out: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    put_map(out, |out| {
        for (k, v) in map {
            put_str(out, k);
            put_str(out, v);
        }
    });
}

/// Serialized size of a schema record, as the chunk size limit counts it.
pub(super) fn schema_record_len(name: &str, encoding: &str, data: &[u8]) -> u64 {
    RECORD_PREFIX
        + 2
        + (4 + name.len() as u64)
        + (4 + encoding.len() as u64)
        + 4
        + data.len() as u64
}

/// Serialized size of a channel record with empty metadata.
pub(super) fn channel_record_len(topic_len: usize, encoding: &str) -> u64 {
    RECORD_PREFIX + 2 + 2 + (4 + topic_len as u64) + (4 + encoding.len() as u64) + 4
}
