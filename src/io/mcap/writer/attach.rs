//! Attachments and metadata: the records that sit between chunks, each
//! closing the open chunk and noted in the summary's indexes. Apart
//! because they are written whole, outside the chunk path.

use std::{collections::BTreeMap, io::Write};

use mcap::records::op;

use super::encode::{put_record, put_str, put_string_map, put_u64};
use super::state::RecordingWriter;
use crate::io::mcap::RecordError;
use crate::io::mcap::layout::*;

impl<W: Write> RecordingWriter<W> {
    /// Writes an attachment (rig config, DBC, calibration). Closes the current chunk.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let mut rec = Vec::with_capacity(data.len() + 64 + name.len() + media_type.len());
        put_record(&mut rec, op::ATTACHMENT, |b| {
            put_u64(b, log_time_ns);
            put_u64(b, log_time_ns);
            put_str(b, name);
            put_str(b, media_type);
            put_u64(b, data.len() as u64);
            b.extend_from_slice(data);
            // The CRC covers the fields before it.
            let crc = crc32fast::hash(&b[RECORD_PREFIX as usize..]);
            b.extend_from_slice(&crc.to_le_bytes());
        });
        let offset = self.put_between_chunks(&rec)?;
        put_record(&mut self.attachment_indexes, op::ATTACHMENT_INDEX, |b| {
            put_u64(b, offset);
            put_u64(b, rec.len() as u64);
            put_u64(b, log_time_ns);
            put_u64(b, log_time_ns);
            put_u64(b, data.len() as u64);
            put_str(b, name);
            put_str(b, media_type);
        });
        self.stats.attachments += 1;
        Ok(())
    }

    /// Writes a metadata record. Closes the current chunk.
    pub fn write_metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let mut rec = Vec::new();
        put_record(&mut rec, op::METADATA, |b| {
            put_str(b, name);
            put_string_map(b, &map);
        });
        let offset = self.put_between_chunks(&rec)?;
        put_record(&mut self.metadata_indexes, op::METADATA_INDEX, |b| {
            put_u64(b, offset);
            put_u64(b, rec.len() as u64);
            put_str(b, name);
        });
        self.stats.metadata += 1;
        Ok(())
    }

    /// Writes a record that sits between chunks (an attachment, metadata)
    /// after closing the open one; returns where it starts, for its index.
    fn put_between_chunks(&mut self, rec: &[u8]) -> Result<u64, RecordError> {
        self.close_chunk()?;
        let offset = self.sink_mut()?.pos;
        self.put(rec)?;
        Ok(offset)
    }
}
