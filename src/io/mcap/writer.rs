//! Writing a recording: CAN frames as `can_msgs/msg/Frame` (CDR) per
//! interface and direction, JSON topics with their schemas, attachments and
//! metadata, chunks closed by size and by log-time span.
//!
//! The records are laid out here rather than by the `mcap` crate's writer.
//! Its chunk path hands every message to zstd's streaming encoder field by
//! field, each write through two CRC writers, and on the rig PC that cost
//! more than zstd's compression itself (perf of `benches/daemon_path`: the
//! crate's writes and `ZSTD_compressStream2` against the compression; see
//! benches/README.md). Here a chunk's records are appended to one buffer,
//! and when the chunk closes it is compressed in one call, CRC'd once and
//! written whole: a crash can cut a file only between chunks or inside the
//! last one, and never leaves a placeholder chunk header behind.
//!
//! The file is what the crate wrote, record for record: header, then
//! chunks holding each schema and channel before the first message that
//! uses it, attachments and metadata between chunks, data end with the data
//! section's CRC, and a summary of schemas, channels, statistics, chunk,
//! attachment and metadata indexes with summary offsets and the footer's
//! CRC. `tests/record_roundtrip.rs` reads it with the crate's summary reader
//! and Python's `mcap` as well as ours.

use std::{
    collections::BTreeMap,
    fs::File,
    io::{self, BufWriter, Write},
    path::{Path, PathBuf},
};

use mcap::records::op;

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

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The chunk being filled: its records, uncompressed, as they will be in
/// the file.
#[derive(Default)]
struct OpenChunk {
    records: Vec<u8>,
    /// Log-time range of its messages; `None` while it holds only schema and
    /// channel records.
    bounds: Option<(u64, u64)>,
    /// (log_time, offset in `records`) per channel id, when message indexes
    /// are written.
    index: Vec<Vec<(u64, u64)>>,
}

enum Codec {
    Zstd(zstd::bulk::Compressor<'static>),
    Lz4,
    None,
}

impl Codec {
    fn name(&self) -> &'static str {
        match self {
            Codec::Zstd(_) => "zstd",
            Codec::Lz4 => "lz4",
            Codec::None => "",
        }
    }
}

/// The file as written so far: its length, and the CRC of the section being
/// written (the data section, then the summary).
struct CrcWriter<W> {
    w: W,
    pos: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> CrcWriter<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.w.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }
}

pub struct RecordingWriter<W: Write = BufWriter<File>> {
    path: PathBuf,
    /// `None` once finished and handed back.
    sink: Option<CrcWriter<W>>,
    opts: WriterOptions,
    codec: Codec,
    frame_schema: Option<u16>,
    ifaces: Vec<IfaceChannels>,
    json: Vec<JsonChannel>,
    chunk: OpenChunk,
    /// The chunk compressed, kept for its capacity.
    packed: Vec<u8>,
    next_schema_id: u16,
    next_channel_id: u16,
    /// Summary groups, as records, in the order written.
    schemas: Vec<u8>,
    channels: Vec<u8>,
    chunk_indexes: Vec<u8>,
    attachment_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    /// Messages per channel id.
    channel_counts: Vec<u64>,
    stats: WriteStats,
    /// A write failed: the file's end is unknown, so nothing more is written
    /// (not even a summary on drop), and what was written up to the last
    /// whole chunk stays readable.
    broken: bool,
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends a record: opcode, length, then the body that `body` appends.
fn put_record(out: &mut Vec<u8>, opcode: u8, body: impl FnOnce(&mut Vec<u8>)) {
    out.push(opcode);
    let len_at = out.len();
    put_u64(out, 0);
    body(out);
    let len = (out.len() - len_at - 8) as u64;
    out[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
}

/// A map's entries behind their byte length.
fn put_map(out: &mut Vec<u8>, entries: impl FnOnce(&mut Vec<u8>)) {
    let len_at = out.len();
    out.extend_from_slice(&[0; 4]);
    entries(out);
    let len = (out.len() - len_at - 4) as u32;
    out[len_at..len_at + 4].copy_from_slice(&len.to_le_bytes());
}

fn put_string_map(out: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    put_map(out, |out| {
        for (k, v) in map {
            put_str(out, k);
            put_str(out, v);
        }
    });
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

impl<W: Write> RecordingWriter<W> {
    pub fn from_writer(w: W, opts: WriterOptions) -> Result<Self, RecordError> {
        Self::with_name(w, Path::new("<stream>"), opts)
    }

    fn with_name(w: W, path: &Path, opts: WriterOptions) -> Result<Self, RecordError> {
        let codec = match opts.compression {
            Compression::Zstd { level } => {
                Codec::Zstd(zstd::bulk::Compressor::new(level as i32).map_err(|source| {
                    RecordError::Write {
                        path: path.to_owned(),
                        offset: 0,
                        source,
                    }
                })?)
            }
            Compression::Lz4 => Codec::Lz4,
            Compression::None => Codec::None,
        };
        let mut w = Self {
            path: path.to_owned(),
            sink: Some(CrcWriter {
                w,
                pos: 0,
                crc: crc32fast::Hasher::new(),
            }),
            opts,
            codec,
            frame_schema: None,
            ifaces: Vec::new(),
            json: Vec::new(),
            chunk: OpenChunk::default(),
            packed: Vec::new(),
            next_schema_id: 1,
            next_channel_id: 1,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            channel_counts: Vec::new(),
            stats: WriteStats::default(),
            broken: false,
        };
        let mut head = MAGIC.to_vec();
        put_record(&mut head, op::HEADER, |b| {
            put_str(b, "");
            put_str(b, concat!("chainrig/", env!("CARGO_PKG_VERSION")));
        });
        w.put(&head)?;
        Ok(w)
    }

    /// Writes `bytes` at the end of the file. A failure breaks the writer.
    fn put(&mut self, bytes: &[u8]) -> Result<(), RecordError> {
        self.sink_mut()?;
        let sink = self.sink.as_mut().expect("sink_mut checked it");
        let offset = sink.pos;
        sink.put(bytes).map_err(|source| {
            self.broken = true;
            RecordError::Write {
                path: self.path.clone(),
                offset,
                source,
            }
        })
    }

    fn sink_mut(&mut self) -> Result<&mut CrcWriter<W>, RecordError> {
        let offset = self.sink.as_ref().map_or(0, |s| s.pos);
        match &mut self.sink {
            Some(s) if !self.broken => Ok(s),
            _ => Err(RecordError::Write {
                path: self.path.clone(),
                offset,
                source: io::Error::other("an earlier write to this recording failed"),
            }),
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
        let data_len = cdr::encoded_len(iface.len());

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
        self.before_message(t, data_len, new_defs)?;
        let slot = match self.ifaces[idx].by_dir[d] {
            Some(slot) => slot,
            None => {
                let slot = self.add_frame_channel(iface, dir);
                self.ifaces[idx].by_dir[d] = Some(slot);
                slot
            }
        };
        let start = self.message_header(slot, t, data_len);
        cdr::encode_frame(frame, iface, &mut self.chunk.records);
        debug_assert_eq!(
            self.chunk.records.len() - start,
            RECORD_PREFIX as usize + MESSAGE_HEADER_LEN + data_len
        );
        if let Some(s) = &mut self.ifaces[idx].by_dir[d] {
            s.sequence = s.sequence.wrapping_add(1);
        }
        self.stats.frames += 1;
        Ok(())
    }

    /// Appends a message record's prefix and header to the open chunk and
    /// counts the message; the caller appends its `data_len` bytes of data.
    /// Returns where the record starts.
    fn message_header(&mut self, slot: ChannelSlot, t: u64, data_len: usize) -> usize {
        let rec = &mut self.chunk.records;
        let start = rec.len();
        let mut head = [0u8; RECORD_PREFIX as usize + MESSAGE_HEADER_LEN];
        head[0] = op::MESSAGE;
        head[1..9].copy_from_slice(&((MESSAGE_HEADER_LEN + data_len) as u64).to_le_bytes());
        head[9..11].copy_from_slice(&slot.id.to_le_bytes());
        head[11..15].copy_from_slice(&slot.sequence.to_le_bytes());
        head[15..23].copy_from_slice(&t.to_le_bytes());
        head[23..31].copy_from_slice(&t.to_le_bytes());
        rec.extend_from_slice(&head);
        let id = usize::from(slot.id);
        if self.opts.emit_message_indexes {
            if self.chunk.index.len() <= id {
                self.chunk.index.resize_with(id + 1, Vec::new);
            }
            self.chunk.index[id].push((t, start as u64));
        }
        self.channel_counts[id] += 1;
        let s = &mut self.stats;
        if s.frames + s.json_messages == 0 {
            s.message_start_ns = t;
            s.message_end_ns = t;
        } else {
            s.message_start_ns = s.message_start_ns.min(t);
            s.message_end_ns = s.message_end_ns.max(t);
        }
        start
    }

    fn add_frame_channel(&mut self, iface: &str, dir: Direction) -> ChannelSlot {
        let schema = match self.frame_schema {
            Some(id) => id,
            None => {
                let id = self.add_schema(
                    FRAME_SCHEMA_NAME,
                    FRAME_SCHEMA_ENCODING,
                    FRAME_SCHEMA_TEXT.as_bytes(),
                );
                self.frame_schema = Some(id);
                id
            }
        };
        let topic = format!("/can/{iface}/{}", dir.as_str());
        let id = self.add_channel(schema, &topic, FRAME_MESSAGE_ENCODING);
        ChannelSlot { id, sequence: 0 }
    }

    /// Writes a schema record into the open chunk and keeps it for the summary.
    fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        let id = self.next_schema_id;
        self.next_schema_id += 1;
        let at = self.schemas.len();
        put_record(&mut self.schemas, op::SCHEMA, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            put_str(b, name);
            put_str(b, encoding);
            b.extend_from_slice(&(data.len() as u32).to_le_bytes());
            b.extend_from_slice(data);
        });
        self.chunk.records.extend_from_slice(&self.schemas[at..]);
        id
    }

    /// Writes a channel record (no metadata) into the open chunk and keeps
    /// it for the summary.
    fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> u16 {
        let id = self.next_channel_id;
        self.next_channel_id += 1;
        let at = self.channels.len();
        put_record(&mut self.channels, op::CHANNEL, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&schema.to_le_bytes());
            put_str(b, topic);
            put_str(b, encoding);
            put_map(b, |_| {});
        });
        self.chunk.records.extend_from_slice(&self.channels[at..]);
        if self.channel_counts.len() <= usize::from(id) {
            self.channel_counts.resize(usize::from(id) + 1, 0);
        }
        id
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
        self.sink_mut()?;
        let schema = self.add_schema(schema_name, JSON_SCHEMA_ENCODING, schema_json.as_bytes());
        let id = self.add_channel(schema, topic, JSON_MESSAGE_ENCODING);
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
        self.message_header(slot, log_time_ns, json.len());
        self.chunk.records.extend_from_slice(json);
        self.json[idx].slot.sequence = slot.sequence.wrapping_add(1);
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

    /// Closes the current chunk and flushes the underlying writer, so that
    /// everything written so far survives a crash. The daemon calls this
    /// when the bus goes quiet, since span-based closing needs a next frame.
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        self.close_chunk()?;
        self.flush_sink()
    }

    fn flush_sink(&mut self) -> Result<(), RecordError> {
        self.sink_mut()?;
        let sink = self.sink.as_mut().expect("sink_mut checked it");
        let offset = sink.pos;
        sink.w.flush().map_err(|source| {
            self.broken = true;
            RecordError::Write {
                path: self.path.clone(),
                offset,
                source,
            }
        })
    }

    /// Writes the open chunk, if it holds anything, with its message
    /// indexes, and notes its chunk index.
    fn close_chunk(&mut self) -> Result<(), RecordError> {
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

    /// Writes the summary (schemas, channels, statistics, chunk indexes) and
    /// footer, and flushes.
    pub fn finish(self) -> Result<WriteStats, RecordError> {
        self.finish_into_inner().map(|(_, stats)| stats)
    }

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

    /// Closes the open chunk first if adding a message at `t` (and `new_defs`
    /// bytes of schema and channel records about to be added for it) would
    /// make it too big or make it span `max_chunk_span_ns`.
    fn before_message(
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

/// An LZ4 frame, as the `mcap` crate writes it: no block checksums, since
/// the chunk's CRC covers the data.
fn lz4_compress(src: &[u8], out: &mut Vec<u8>) -> io::Result<()> {
    let mut enc = lz4::EncoderBuilder::new()
        .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
        .build(std::mem::take(out))?;
    enc.write_all(src)?;
    let (buf, result) = enc.finish();
    *out = buf;
    result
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
