//! Finishing a file: the data end with the data section's CRC, the
//! summary (schemas, channels, statistics, chunk, attachment and metadata
//! indexes), summary offsets and the footer, also when a writer is dropped
//! unfinished. Apart because it runs once, at the end.

use std::io::Write;

use mcap::records::op;

use super::encode::{MAGIC, put_map, put_record, put_u64};
use super::options::WriteStats;
use super::state::RecordingWriter;
use crate::io::mcap::RecordError;

impl<W: Write> RecordingWriter<W> {
    /// Writes the summary (schemas, channels, statistics, chunk indexes) and
    /// footer, and flushes.
    pub fn finish(self) -> Result<WriteStats, RecordError> {
        self.finish_into_inner().map(|(_, stats)| stats)
    }

    /// [`finish`](Self::finish), handing back the writer it wrote into.
    pub fn finish_into_inner(mut self) -> Result<(W, WriteStats), RecordError> {
        self.finish_file()?;
        let sink = self.sink.take().expect("finish_file leaves the sink");
        Ok((sink.w, self.stats.clone()))
    }

    fn finish_file(&mut self) -> Result<(), RecordError> {
        self.close_chunk()?;
        let data_crc = self.sink_mut()?.crc.clone().finalize();
        let mut end = Vec::new();
        put_record(&mut end, op::DATA_END, |b| {
            b.extend_from_slice(&data_crc.to_le_bytes())
        });
        self.put(&end)?;

        let summary_start = self.sink_mut()?.pos;
        let mut summary = Vec::new();
        let mut offsets = Vec::new();
        let statistics = self.statistics();
        let groups: [(u8, &[u8]); 6] = [
            (op::SCHEMA, &self.schemas),
            (op::CHANNEL, &self.channels),
            (op::STATISTICS, &statistics),
            (op::CHUNK_INDEX, &self.chunk_indexes),
            (op::ATTACHMENT_INDEX, &self.attachment_indexes),
            (op::METADATA_INDEX, &self.metadata_indexes),
        ];
        for (opcode, group) in groups {
            if !group.is_empty() {
                offsets.push((opcode, summary_start + summary.len() as u64, group.len()));
                summary.extend_from_slice(group);
            }
        }
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, start, len) in offsets {
            put_record(&mut summary, op::SUMMARY_OFFSET, |b| {
                b.push(opcode);
                put_u64(b, start);
                put_u64(b, len as u64);
            });
        }
        // The footer's CRC covers the summary and the footer up to itself.
        summary.push(op::FOOTER);
        put_u64(&mut summary, 8 + 8 + 4);
        put_u64(&mut summary, summary_start);
        put_u64(&mut summary, summary_offset_start);
        let summary_crc = crc32fast::hash(&summary);
        summary.extend_from_slice(&summary_crc.to_le_bytes());
        summary.extend_from_slice(MAGIC);
        self.put(&summary)?;
        self.flush_sink()
    }

    fn statistics(&self) -> Vec<u8> {
        let mut out = Vec::new();
        let counted = |&(_, n): &(usize, &u64)| *n > 0;
        put_record(&mut out, op::STATISTICS, |b| {
            put_u64(b, self.channel_counts.iter().sum());
            b.extend_from_slice(&(self.next_schema_id - 1).to_le_bytes());
            b.extend_from_slice(&u32::from(self.next_channel_id - 1).to_le_bytes());
            b.extend_from_slice(&(self.stats.attachments as u32).to_le_bytes());
            b.extend_from_slice(&(self.stats.metadata as u32).to_le_bytes());
            b.extend_from_slice(&(self.stats.chunks as u32).to_le_bytes());
            put_u64(b, self.stats.message_start_ns);
            put_u64(b, self.stats.message_end_ns);
            put_map(b, |b| {
                for (id, n) in self.channel_counts.iter().enumerate().filter(counted) {
                    b.extend_from_slice(&(id as u16).to_le_bytes());
                    put_u64(b, *n);
                }
            });
        });
        out
    }
}

/// A writer dropped unfinished (an error on the way, a panic) still ends
/// its file with a summary if it can, as the `mcap` crate's did.
impl<W: Write> Drop for RecordingWriter<W> {
    fn drop(&mut self) {
        if self.sink.is_some() && !self.broken {
            let _ = self.finish_file();
        }
    }
}
