//! Writing a recording through the `mcap` crate: CAN frames as
//! `can_msgs/msg/Frame` (CDR) per interface and direction, JSON topics with
//! their schemas, attachments and metadata, chunks closed by size and by
//! log-time span.

use std::{
    borrow::Cow,
    collections::BTreeMap,
    fs::File,
    io::{BufWriter, Seek, Write},
    path::{Path, PathBuf},
};

use mcap::{
    McapError,
    records::{MessageHeader, Metadata},
};

use super::RecordError;
use super::layout::*;
use crate::core::frame::{Direction, Frame};
use crate::io::cdr::{self, FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT};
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
    /// reference-rig traffic (4 ids at 1 kHz, zstd-3), 32.7 B/frame with them
    /// against 16.7 without, i.e. half the file. So they are off by default.
    /// The summary's chunk indexes and statistics are always written, so tools
    /// can still seek by time, and topic-filtered readers scan the chunks.
    pub emit_message_indexes: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            // Level 1, not 3: on reference-rig traffic it compresses 1.6-1.8 x
            // faster for 1-2 % more bytes (`zstd -b1 -e3` on a daemon
            // recording's chunks: 318 against 185-260 MB/s; the recorder's
            // files: 10.6 -> 10.7 MB in `benches/daemon_path`). The recorder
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

#[derive(Clone, Copy)]
struct ChannelSlot {
    id: u16,
    sequence: u32,
}

struct IfaceChannels {
    name: String,
    by_dir: [Option<ChannelSlot>; 2],
}

struct JsonChannel {
    topic: String,
    slot: ChannelSlot,
}

/// Log-time range and size of the chunk being filled.
struct OpenChunk {
    min_ns: u64,
    max_ns: u64,
    bytes: u64,
}

pub struct RecordingWriter<W: Write + Seek = BufWriter<File>> {
    path: PathBuf,
    mcap: mcap::Writer<W>,
    opts: WriterOptions,
    frame_schema: Option<u16>,
    ifaces: Vec<IfaceChannels>,
    json: Vec<JsonChannel>,
    cdr_buf: Vec<u8>,
    chunk: Option<OpenChunk>,
    /// Schema and channel bytes written while no chunk was open on our side
    /// (mcap opens one for them); they count towards the next chunk's size.
    pending_def_bytes: u64,
    stats: WriteStats,
}

/// Serialized size of a schema record, as the chunk size limit counts it.
fn schema_record_len(name: &str, encoding: &str, data: &[u8]) -> u64 {
    RECORD_PREFIX
        + 2
        + (4 + name.len() as u64)
        + (4 + encoding.len() as u64)
        + 4
        + data.len() as u64
}

/// Serialized size of a channel record with empty metadata.
fn channel_record_len(topic_len: usize, encoding: &str) -> u64 {
    RECORD_PREFIX + 2 + 2 + (4 + topic_len as u64) + (4 + encoding.len() as u64) + 4
}

impl RecordingWriter<BufWriter<File>> {
    pub fn create(path: &Path, opts: WriterOptions) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Open {
            path: path.to_owned(),
            source,
        })?;
        Self::with_name(BufWriter::with_capacity(1 << 16, file), path, opts)
    }

    /// Like [`create`](Self::create), but never over an existing file: a
    /// recording is never overwritten.
    pub fn create_new(path: &Path, opts: WriterOptions) -> Result<Self, RecordError> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|source| RecordError::Open {
                path: path.to_owned(),
                source,
            })?;
        Self::with_name(BufWriter::with_capacity(1 << 16, file), path, opts)
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    pub fn from_writer(w: W, opts: WriterOptions) -> Result<Self, RecordError> {
        Self::with_name(w, Path::new("<stream>"), opts)
    }

    fn with_name(w: W, path: &Path, opts: WriterOptions) -> Result<Self, RecordError> {
        let (compression, level) = match opts.compression {
            Compression::Zstd { level } => (Some(mcap::Compression::Zstd), level),
            Compression::Lz4 => (Some(mcap::Compression::Lz4), 0),
            Compression::None => (None, 0),
        };
        let mcap = mcap::WriteOptions::new()
            .compression(compression)
            .compression_level(level)
            // At a few hundred kB/s, zstd's worker threads would only take
            // cores from the daemon.
            .compression_threads(0)
            // Chunks are closed here, by size and by log-time span.
            .chunk_size(None)
            .emit_message_indexes(opts.emit_message_indexes)
            .library(concat!("chainrig/", env!("CARGO_PKG_VERSION")))
            .create(w)
            .map_err(|source| RecordError::Write {
                path: path.to_owned(),
                source,
            })?;
        Ok(Self {
            path: path.to_owned(),
            mcap,
            opts,
            frame_schema: None,
            ifaces: Vec::new(),
            json: Vec::new(),
            cdr_buf: Vec::with_capacity(64),
            chunk: None,
            pending_def_bytes: 0,
            stats: WriteStats::default(),
        })
    }

    fn mcap_err(&self, source: McapError) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Records one frame on `/can/<iface>/<rx|tx>`, with log_time, publish_time
    /// and header.stamp all equal to `frame.timestamp_ns`.
    pub fn write_frame(
        &mut self,
        iface: &str,
        dir: Direction,
        frame: &Frame,
    ) -> Result<(), RecordError> {
        if frame.dlc > 8 {
            return Err(RecordError::InvalidFrame {
                path: self.path.clone(),
                id: frame.id,
                dlc: frame.dlc,
            });
        }
        let t = frame.timestamp_ns;
        self.cdr_buf.clear();
        cdr::encode_frame(frame, iface, &mut self.cdr_buf);

        // A linear scan over a handful of names beats hashing every frame.
        let idx = match self.ifaces.iter().position(|c| c.name == iface) {
            Some(i) => i,
            None => {
                self.ifaces.push(IfaceChannels {
                    name: iface.to_owned(),
                    by_dir: [None, None],
                });
                self.ifaces.len() - 1
            }
        };
        let d = dir as usize;
        let new_defs = match (self.ifaces[idx].by_dir[d], self.frame_schema) {
            (Some(_), _) => 0,
            (None, schema) => {
                let topic_len = "/can//rx".len() + iface.len();
                let channel = channel_record_len(topic_len, FRAME_MESSAGE_ENCODING);
                let schema_len = if schema.is_some() {
                    0
                } else {
                    schema_record_len(
                        FRAME_SCHEMA_NAME,
                        FRAME_SCHEMA_ENCODING,
                        FRAME_SCHEMA_TEXT.as_bytes(),
                    )
                };
                channel + schema_len
            }
        };
        self.before_message(t, self.cdr_buf.len(), new_defs)?;
        let slot = match self.ifaces[idx].by_dir[d] {
            Some(slot) => slot,
            None => {
                let slot = self.add_frame_channel(iface, dir)?;
                self.ifaces[idx].by_dir[d] = Some(slot);
                slot
            }
        };
        let header = MessageHeader {
            channel_id: slot.id,
            sequence: slot.sequence,
            log_time: t,
            publish_time: t,
        };
        if let Err(e) = self.mcap.write_to_known_channel(&header, &self.cdr_buf) {
            return Err(self.mcap_err(e));
        }
        if let Some(s) = &mut self.ifaces[idx].by_dir[d] {
            s.sequence = s.sequence.wrapping_add(1);
        }
        self.count_message(t);
        self.stats.frames += 1;
        Ok(())
    }

    fn add_frame_channel(
        &mut self,
        iface: &str,
        dir: Direction,
    ) -> Result<ChannelSlot, RecordError> {
        let schema = match self.frame_schema {
            Some(id) => id,
            None => {
                let id = self
                    .mcap
                    .add_schema(
                        FRAME_SCHEMA_NAME,
                        FRAME_SCHEMA_ENCODING,
                        FRAME_SCHEMA_TEXT.as_bytes(),
                    )
                    .map_err(|e| self.mcap_err(e))?;
                self.frame_schema = Some(id);
                self.note_defs(schema_record_len(
                    FRAME_SCHEMA_NAME,
                    FRAME_SCHEMA_ENCODING,
                    FRAME_SCHEMA_TEXT.as_bytes(),
                ));
                id
            }
        };
        let topic = format!("/can/{iface}/{}", dir.as_str());
        let id = self
            .mcap
            .add_channel(schema, &topic, FRAME_MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        self.note_defs(channel_record_len(topic.len(), FRAME_MESSAGE_ENCODING));
        Ok(ChannelSlot { id, sequence: 0 })
    }

    /// Registers a JSON topic and its JSON Schema. `/rig/events`,
    /// `/rig/results` and `/rig/signals` register themselves with the
    /// schemas in this module on first use unless registered here first.
    pub fn register_json_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_json: &str,
    ) -> Result<(), RecordError> {
        if self.json.iter().any(|c| c.topic == topic) {
            return Err(RecordError::DuplicateTopic {
                path: self.path.clone(),
                topic: topic.to_owned(),
            });
        }
        // A broken schema makes Foxglove refuse the whole channel; catch it
        // here rather than in someone's viewer.
        if let Err(source) = serde_json::from_str::<serde_json::Value>(schema_json) {
            return Err(RecordError::InvalidSchema {
                path: self.path.clone(),
                topic: topic.to_owned(),
                schema_name: schema_name.to_owned(),
                source,
            });
        }
        let schema = self
            .mcap
            .add_schema(schema_name, JSON_SCHEMA_ENCODING, schema_json.as_bytes())
            .map_err(|e| self.mcap_err(e))?;
        let id = self
            .mcap
            .add_channel(schema, topic, JSON_MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        self.note_defs(
            schema_record_len(schema_name, JSON_SCHEMA_ENCODING, schema_json.as_bytes())
                + channel_record_len(topic.len(), JSON_MESSAGE_ENCODING),
        );
        self.json.push(JsonChannel {
            topic: topic.to_owned(),
            slot: ChannelSlot { id, sequence: 0 },
        });
        Ok(())
    }

    /// Records one JSON document (not validated: that is the caller's job).
    pub fn write_json(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        json: &[u8],
    ) -> Result<(), RecordError> {
        let idx = match self.json.iter().position(|c| c.topic == topic) {
            Some(i) => {
                self.before_message(log_time_ns, json.len(), 0)?;
                i
            }
            None => {
                let Some(&(_, name, schema)) = KNOWN_JSON_TOPICS.iter().find(|k| k.0 == topic)
                else {
                    return Err(RecordError::UnregisteredTopic {
                        path: self.path.clone(),
                        topic: topic.to_owned(),
                    });
                };
                let defs = schema_record_len(name, JSON_SCHEMA_ENCODING, schema.as_bytes())
                    + channel_record_len(topic.len(), JSON_MESSAGE_ENCODING);
                // Close first if need be, so the definitions travel with the message.
                self.before_message(log_time_ns, json.len(), defs)?;
                self.register_json_topic(topic, name, schema)?;
                self.json.len() - 1
            }
        };
        let slot = self.json[idx].slot;
        let header = MessageHeader {
            channel_id: slot.id,
            sequence: slot.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        if let Err(e) = self.mcap.write_to_known_channel(&header, json) {
            return Err(self.mcap_err(e));
        }
        self.json[idx].slot.sequence = slot.sequence.wrapping_add(1);
        self.count_message(log_time_ns);
        self.stats.json_messages += 1;
        Ok(())
    }

    /// Writes an attachment (rig config, DBC, calibration). Closes the current chunk.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let attachment = mcap::Attachment {
            log_time: log_time_ns,
            create_time: log_time_ns,
            name: name.to_owned(),
            media_type: media_type.to_owned(),
            data: Cow::Borrowed(data),
        };
        self.between_chunks(|m| m.attach(&attachment))?;
        self.stats.attachments += 1;
        Ok(())
    }

    /// Writes a metadata record. Closes the current chunk.
    pub fn write_metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let metadata = Metadata {
            name: name.to_owned(),
            metadata: map,
        };
        self.between_chunks(|m| m.write_metadata(&metadata))?;
        self.stats.metadata += 1;
        Ok(())
    }

    /// Attachments and metadata are records between chunks: ours closes
    /// first (mcap closes its own), and its size accounting starts over.
    fn between_chunks(
        &mut self,
        write: impl FnOnce(&mut mcap::Writer<W>) -> Result<(), McapError>,
    ) -> Result<(), RecordError> {
        self.chunk = None;
        self.pending_def_bytes = 0;
        write(&mut self.mcap).map_err(|e| self.mcap_err(e))
    }

    /// Closes the current chunk and flushes the underlying writer, so that
    /// everything written so far survives a crash. The daemon calls this
    /// when the bus goes quiet, since span-based closing needs a next frame.
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        self.chunk = None;
        self.pending_def_bytes = 0;
        self.mcap.flush().map_err(|e| self.mcap_err(e))
    }

    /// Writes the summary (schemas, channels, statistics, chunk indexes) and
    /// footer, and flushes.
    pub fn finish(self) -> Result<WriteStats, RecordError> {
        self.finish_into_inner().map(|(_, stats)| stats)
    }

    pub fn finish_into_inner(mut self) -> Result<(W, WriteStats), RecordError> {
        let summary = self.mcap.finish().map_err(|e| self.mcap_err(e))?;
        if let Some(s) = &summary.stats {
            self.stats.chunks = u64::from(s.chunk_count);
        }
        let mut w = self.mcap.into_inner();
        w.flush().map_err(|e| RecordError::Write {
            path: self.path.clone(),
            source: McapError::Io(e),
        })?;
        Ok((w, self.stats))
    }

    /// Closes the open chunk first if adding a message at `t` (and `new_defs`
    /// bytes of schema and channel records about to be added for it) would
    /// make it too big or make it span `max_chunk_span_ns`. The definitions
    /// are counted by [`Self::note_defs`] once written.
    fn before_message(
        &mut self,
        t: u64,
        data_len: usize,
        new_defs: u64,
    ) -> Result<(), RecordError> {
        let rec = RECORD_PREFIX + MESSAGE_HEADER_LEN as u64 + data_len as u64;
        if let Some(c) = &self.chunk {
            let span = c.max_ns.max(t) - c.min_ns.min(t);
            if span >= self.opts.max_chunk_span_ns
                || c.bytes + new_defs + rec > self.opts.chunk_size_bytes
            {
                self.flush_chunk()?;
            }
        }
        match &mut self.chunk {
            Some(c) => {
                c.min_ns = c.min_ns.min(t);
                c.max_ns = c.max_ns.max(t);
                c.bytes += rec;
            }
            None => {
                self.chunk = Some(OpenChunk {
                    min_ns: t,
                    max_ns: t,
                    bytes: rec + std::mem::take(&mut self.pending_def_bytes),
                })
            }
        }
        Ok(())
    }

    fn note_defs(&mut self, bytes: u64) {
        match &mut self.chunk {
            Some(c) => c.bytes += bytes,
            None => self.pending_def_bytes += bytes,
        }
    }

    fn count_message(&mut self, t: u64) {
        let s = &mut self.stats;
        if s.frames + s.json_messages == 0 {
            s.message_start_ns = t;
            s.message_end_ns = t;
        } else {
            s.message_start_ns = s.message_start_ns.min(t);
            s.message_end_ns = s.message_end_ns.max(t);
        }
    }
}
