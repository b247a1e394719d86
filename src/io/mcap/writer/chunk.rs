//! Chunks: when the open one closes (by size and by log-time span, before
//! a message that would pass either), and closing it: compressed in one
//! call, CRC'd once, written whole with its message indexes, and noted in
//! the chunk indexes. Apart because it is the one place a chunk reaches
//! the file.

use std::io::Write;

use mcap::records::op;

use super::compress::{Codec, lz4_compress};
use super::encode::{put_map, put_record, put_str, put_u64};
use super::state::RecordingWriter;
use crate::io::mcap::RecordError;
use crate::io::mcap::layout::*;

impl<W: Write> RecordingWriter<W> {
    /// Closes the current chunk and flushes the underlying writer, so that
    /// everything written so far survives a crash. The daemon calls this
    /// when the bus goes quiet, since span-based closing needs a next frame.
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        self.close_chunk()?;
        self.flush_sink()
    }

    /// Writes the open chunk, if it holds anything, with its message
    /// indexes, and notes its chunk index.
    pub(super) fn close_chunk(&mut self) -> Result<(), RecordError> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let chunk_start = self.sink_mut()?.pos;
        let records = &self.chunk.records;
        let uncompressed_crc = crc32fast::hash(records);
        self.packed.clear();
        let codec = match &mut self.codec {
            Codec::Zstd(c) => {
                self.packed
                    .reserve(zstd::zstd_safe::compress_bound(records.len()));
                c.compress_to_buffer(records.as_slice(), &mut self.packed)
                    .map(drop)
            }
            Codec::Lz4 => lz4_compress(records, &mut self.packed),
            Codec::None => Ok(()),
        };
        if let Err(source) = codec {
            return Err(RecordError::Write {
                path: self.path.clone(),
                offset: chunk_start,
                source,
            });
        }
        let compressed = match self.codec {
            Codec::None => records.as_slice(),
            _ => self.packed.as_slice(),
        };
        let compression = self.codec.name();
        let (start_ns, end_ns) = self.chunk.bounds.unwrap_or((0, 0));
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        let body_len = 8 + 8 + 8 + 4 + (4 + compression.len()) + 8 + compressed.len();
        put_u64(&mut head, body_len as u64);
        put_u64(&mut head, start_ns);
        put_u64(&mut head, end_ns);
        put_u64(&mut head, records.len() as u64);
        head.extend_from_slice(&uncompressed_crc.to_le_bytes());
        put_str(&mut head, compression);
        put_u64(&mut head, compressed.len() as u64);
        let chunk_len = (head.len() + compressed.len()) as u64;
        let uncompressed_size = records.len() as u64;
        let compressed_size = compressed.len() as u64;
        // Through the sink directly: `self.put` would borrow all of self
        // while `compressed` borrows the buffers.
        let sink = self.sink.as_mut().expect("sink_mut checked it");
        let written = sink.put(&head).and_then(|()| sink.put(compressed));
        if let Err(source) = written {
            self.broken = true;
            return Err(RecordError::Write {
                path: self.path.clone(),
                offset: chunk_start,
                source,
            });
        }

        let mut indexes = Vec::new();
        let mut index_offsets = Vec::new();
        let index_start = chunk_start + chunk_len;
        for (channel, entries) in self.chunk.index.iter_mut().enumerate() {
            if entries.is_empty() {
                continue;
            }
            index_offsets.push((channel as u16, index_start + indexes.len() as u64));
            put_record(&mut indexes, op::MESSAGE_INDEX, |b| {
                b.extend_from_slice(&(channel as u16).to_le_bytes());
                b.extend_from_slice(&((entries.len() * 16) as u32).to_le_bytes());
                for &(t, at) in entries.iter() {
                    put_u64(b, t);
                    put_u64(b, at);
                }
            });
            entries.clear();
        }
        if !indexes.is_empty() {
            self.put(&indexes)?;
        }
        put_record(&mut self.chunk_indexes, op::CHUNK_INDEX, |b| {
            put_u64(b, start_ns);
            put_u64(b, end_ns);
            put_u64(b, chunk_start);
            put_u64(b, chunk_len);
            put_map(b, |b| {
                for (channel, at) in index_offsets {
                    b.extend_from_slice(&channel.to_le_bytes());
                    put_u64(b, at);
                }
            });
            put_u64(b, indexes.len() as u64);
            put_str(b, compression);
            put_u64(b, compressed_size);
            put_u64(b, uncompressed_size);
        });
        self.stats.chunks += 1;
        self.chunk.records.clear();
        self.chunk.bounds = None;
        Ok(())
    }

    /// Closes the open chunk first if adding a message at `t` (and `new_defs`
    /// bytes of schema and channel records about to be added for it) would
    /// make it too big or make it span `max_chunk_span_ns`.
    pub(super) fn before_message(
        &mut self,
        t: u64,
        data_len: usize,
        new_defs: u64,
    ) -> Result<(), RecordError> {
        let rec = RECORD_PREFIX + MESSAGE_HEADER_LEN as u64 + data_len as u64;
        if let Some((lo, hi)) = self.chunk.bounds {
            let span = hi.max(t) - lo.min(t);
            if span >= self.opts.max_chunk_span_ns
                || self.chunk.records.len() as u64 + new_defs + rec > self.opts.chunk_size_bytes
            {
                self.close_chunk()?;
            }
        }
        self.sink_mut()?;
        self.chunk.bounds = Some(match self.chunk.bounds {
            Some((lo, hi)) => (lo.min(t), hi.max(t)),
            None => (t, t),
        });
        Ok(())
    }
}
