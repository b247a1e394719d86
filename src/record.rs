//! MCAP recording and replay of raw CAN frames, rig events, results and signals.
//!
//! Writing goes through the `mcap` crate. Reading does not use its message
//! iterators: replay must run at several million frames per second, stay in
//! bounded memory on multi-gigabyte recordings and survive files that were cut
//! short by a crash, so the reader takes raw chunk records from mcap's sans-IO
//! [`LinearReader`], decompresses them itself (on worker threads if asked) and
//! walks the records inside. With worker threads, each worker also splits
//! its chunk into compact 32-byte records with the CDR frames decoded
//! (`Pre`), because the calling thread runs the measurement core and is the
//! one to keep light.
//!
//! Memory while reading is bounded by [`ReaderOptions`]: the largest
//! allocation is one decompressed chunk (refused above
//! `max_chunk_uncompressed_bytes`), and with `threads >= 2` at most
//! `threads * chunks_in_flight_per_thread` chunks are in flight, their buffers
//! (and their 32-byte record lists, at most twice the chunk's size)
//! recycled from chunk to chunk.

use std::{
    borrow::Cow,
    collections::{BTreeMap, VecDeque},
    fmt,
    fs::File,
    io::{self, BufWriter, Read, Seek, SeekFrom, Write},
    path::{Path, PathBuf},
    sync::{
        Arc, Condvar, Mutex, MutexGuard,
        mpsc::{self, Receiver},
    },
    thread::JoinHandle,
};

use mcap::{
    McapError,
    records::{MessageHeader, Metadata, Record, op},
    sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions},
};
use thiserror::Error;

use crate::cdr::{self, FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT};
pub use crate::frame::{Direction, Frame};

pub const FRAME_SCHEMA_ENCODING: &str = "ros2msg";
pub const FRAME_MESSAGE_ENCODING: &str = "cdr";
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
pub const JSON_MESSAGE_ENCODING: &str = "json";

pub const EVENTS_TOPIC: &str = "/rig/events";
pub const RESULTS_TOPIC: &str = "/rig/results";
pub const SIGNALS_TOPIC: &str = "/rig/signals";

pub const EVENTS_SCHEMA_NAME: &str = "chainrig.Event";
pub const RESULTS_SCHEMA_NAME: &str = "chainrig.RunResult";
pub const SIGNALS_SCHEMA_NAME: &str = "chainrig.Signals";

/// Deliberately loose: the event vocabulary grows with the test plan, and a
/// recording must never be rejected by its own schema.
pub const EVENTS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig rig event",
  "description": "Plan start/end, condition, run start/end, steady reached, faults, operator prompts.",
  "type": "object",
  "properties": {
    "type": { "type": "string", "description": "event kind, e.g. plan_start, run_start, steady_reached, fault, prompt" },
    "t_ns": { "type": "integer", "minimum": 0, "description": "event time, ns since the Unix epoch, on the frame time base" },
    "message": { "type": "string", "description": "human-readable text" }
  },
  "required": ["type"],
  "additionalProperties": true
}"#;

pub const RESULTS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig run result",
  "description": "One run's result as computed while recording.",
  "type": "object",
  "properties": {
    "type": { "type": "string" },
    "t_ns": { "type": "integer", "minimum": 0 },
    "efficiency": { "type": "number", "description": "energy ratio over the steady window" },
    "valid": { "type": "boolean" }
  },
  "additionalProperties": true
}"#;

/// Shafts are spelled out (no `$ref`) so that Foxglove's Plot panel, which
/// reads the schema to offer paths, sees every field.
pub const SIGNALS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig decoded signals",
  "description": "Decoded per-shaft values, decimated to about 100 Hz.",
  "type": "object",
  "properties": {
    "t_s": { "type": "number", "description": "seconds since the Unix epoch" },
    "input": {
      "type": "object",
      "properties": {
        "torque_nm": { "type": "number" },
        "speed_rpm": { "type": "number" },
        "power_w": { "type": "number" }
      },
      "additionalProperties": true
    },
    "output": {
      "type": "object",
      "properties": {
        "torque_nm": { "type": "number" },
        "speed_rpm": { "type": "number" },
        "power_w": { "type": "number" }
      },
      "additionalProperties": true
    },
    "efficiency": { "type": "number", "description": "live P_out / P_in" }
  },
  "required": ["t_s"],
  "additionalProperties": true
}"#;

const KNOWN_JSON_TOPICS: [(&str, &str, &str); 3] = [
    (EVENTS_TOPIC, EVENTS_SCHEMA_NAME, EVENTS_JSON_SCHEMA),
    (RESULTS_TOPIC, RESULTS_SCHEMA_NAME, RESULTS_JSON_SCHEMA),
    (SIGNALS_TOPIC, SIGNALS_SCHEMA_NAME, SIGNALS_JSON_SCHEMA),
];

/// Record opcode and length that precede every record body.
const RECORD_PREFIX: u64 = 9;
/// channel_id, sequence, log_time, publish_time.
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;

#[derive(Debug, Error)]
pub enum RecordError {
    #[error("{}: {source}", path.display())]
    Open { path: PathBuf, source: io::Error },
    #[error("{}: at byte {offset}: {source}", path.display())]
    Io {
        path: PathBuf,
        offset: u64,
        source: io::Error,
    },
    #[error("{}: at byte {offset}: {}", path.display(), mcap_detail(source))]
    Mcap {
        path: PathBuf,
        offset: u64,
        source: McapError,
    },
    /// The mcap writer does not say where in the file it failed.
    #[error("{}: writing the recording failed: {}", path.display(), mcap_detail(source))]
    Write { path: PathBuf, source: McapError },
    #[error("{}: at byte {offset}: {message}", path.display())]
    Format {
        path: PathBuf,
        offset: u64,
        message: String,
    },
    #[error(
        "{}: at byte {offset}: chunk declares {declared} bytes uncompressed, over the \
         limit of {limit} bytes (ReaderOptions::max_chunk_uncompressed_bytes); refusing to \
         allocate it",
        path.display()
    )]
    ChunkTooLarge {
        path: PathBuf,
        offset: u64,
        declared: u64,
        limit: u64,
    },
    #[error(
        "{}: frame id 0x{id:x} has dlc {dlc}; classic CAN frames carry at most 8 bytes",
        path.display()
    )]
    InvalidFrame { path: PathBuf, id: u32, dlc: u8 },
    #[error(
        "{}: JSON topic {topic} is not registered; call register_json_topic first",
        path.display()
    )]
    UnregisteredTopic { path: PathBuf, topic: String },
    #[error("{}: JSON topic {topic} is already registered", path.display())]
    DuplicateTopic { path: PathBuf, topic: String },
    #[error("{}: JSON Schema {schema_name} for {topic} is not valid JSON: {source}", path.display())]
    InvalidSchema {
        path: PathBuf,
        topic: String,
        schema_name: String,
        source: serde_json::Error,
    },
    #[error("{}: decompression worker threads: {reason}", path.display())]
    Workers { path: PathBuf, reason: String },
}

/// `McapError::Io` displays a fixed text; the I/O error under it is what an
/// operator needs to see ("No space left on device").
fn mcap_detail(e: &McapError) -> String {
    match e {
        McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}

// ---------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------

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
            compression: Compression::Zstd { level: 3 },
            chunk_size_bytes: 4 * 1024 * 1024,
            max_chunk_span_ns: 1_000_000_000,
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
        self.chunk = None;
        self.pending_def_bytes = 0;
        self.mcap
            .attach(&attachment)
            .map_err(|e| self.mcap_err(e))?;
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
        self.chunk = None;
        self.pending_def_bytes = 0;
        self.mcap
            .write_metadata(&metadata)
            .map_err(|e| self.mcap_err(e))?;
        self.stats.metadata += 1;
        Ok(())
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

// ---------------------------------------------------------------------------
// Reader
// ---------------------------------------------------------------------------

/// One thing found in a recording, in file order. Borrowed data lives only
/// for the `visit` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Item<'a> {
    /// `frame.timestamp_ns` is the message log_time.
    Frame {
        iface: &'a str,
        dir: Direction,
        frame: Frame,
    },
    Json {
        topic: &'a str,
        log_time_ns: u64,
        data: &'a [u8],
    },
    Attachment {
        name: &'a str,
        media_type: &'a str,
        log_time_ns: u64,
        data: &'a [u8],
    },
    Metadata {
        name: &'a str,
        map: &'a BTreeMap<String, String>,
    },
    /// A message on a channel that is neither CAN frames nor JSON.
    Other { topic: &'a str, log_time_ns: u64 },
}

/// An [`Item`] that owns its data, for tests and for keeping items past `visit`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OwnedItem {
    Frame {
        iface: String,
        dir: Direction,
        frame: Frame,
    },
    Json {
        topic: String,
        log_time_ns: u64,
        data: Vec<u8>,
    },
    Attachment {
        name: String,
        media_type: String,
        log_time_ns: u64,
        data: Vec<u8>,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    Other {
        topic: String,
        log_time_ns: u64,
    },
}

impl Item<'_> {
    pub fn to_owned_item(&self) -> OwnedItem {
        match *self {
            Item::Frame { iface, dir, frame } => OwnedItem::Frame {
                iface: iface.to_owned(),
                dir,
                frame,
            },
            Item::Json {
                topic,
                log_time_ns,
                data,
            } => OwnedItem::Json {
                topic: topic.to_owned(),
                log_time_ns,
                data: data.to_vec(),
            },
            Item::Attachment {
                name,
                media_type,
                log_time_ns,
                data,
            } => OwnedItem::Attachment {
                name: name.to_owned(),
                media_type: media_type.to_owned(),
                log_time_ns,
                data: data.to_vec(),
            },
            Item::Metadata { name, map } => OwnedItem::Metadata {
                name: name.to_owned(),
                map: map.clone(),
            },
            Item::Other { topic, log_time_ns } => OwnedItem::Other {
                topic: topic.to_owned(),
                log_time_ns,
            },
        }
    }
}

#[derive(Clone, Debug)]
pub struct ReaderOptions {
    /// Chunks declaring more uncompressed bytes than this are refused with
    /// [`RecordError::ChunkTooLarge`]: the decompressed chunk is the largest
    /// allocation the reader makes, and a corrupt header must not dictate it.
    pub max_chunk_uncompressed_bytes: u64,
    /// Largest record read whole into memory (a compressed chunk, an
    /// attachment, the summary section).
    pub max_record_bytes: u64,
    /// Chunks queued or being decompressed per thread when `threads >= 2`.
    pub chunks_in_flight_per_thread: usize,
}

impl Default for ReaderOptions {
    fn default() -> Self {
        Self {
            max_chunk_uncompressed_bytes: 64 << 20,
            max_record_bytes: 64 << 20,
            chunks_in_flight_per_thread: 2,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkippedKind {
    Chunk,
    Attachment,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SkipReason {
    BadCrc { saved: u32, calculated: u32 },
    Decompress(String),
    SizeMismatch { declared: u64, actual: u64 },
    UnsupportedCompression(String),
    Malformed(String),
}

impl fmt::Display for SkipReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SkipReason::BadCrc { saved, calculated } => write!(
                f,
                "bad CRC: record says 0x{saved:08x}, contents give 0x{calculated:08x}"
            ),
            SkipReason::Decompress(e) => write!(f, "decompression failed: {e}"),
            SkipReason::SizeMismatch { declared, actual } => write!(
                f,
                "declared {declared} bytes uncompressed, decompressed to {actual}"
            ),
            SkipReason::UnsupportedCompression(c) => write!(f, "unsupported compression {c:?}"),
            SkipReason::Malformed(e) => write!(f, "malformed: {e}"),
        }
    }
}

/// A record that was not trusted and not visited; reading went on after it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    pub kind: SkippedKind,
    pub at_byte: u64,
    pub reason: SkipReason,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Everything before this offset was read; the record starting here is incomplete.
    pub at_byte: u64,
    /// Largest log_time among the messages that were read, if any.
    pub last_complete_log_time_ns: Option<u64>,
    pub message: String,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    pub frames: u64,
    pub json_messages: u64,
    pub other_messages: u64,
    pub attachments: u64,
    pub metadata: u64,
    pub chunks_read: u64,
    pub skipped: Vec<Skipped>,
    /// `Some` when the file ends early. Reading still returns `Ok`.
    pub truncated: Option<Truncation>,
    pub footer_present: bool,
    pub summary_present: bool,
    pub bytes_read: u64,
    /// Messages that could not be decoded (bad CDR, non-UTF-8 names); counted, not visited.
    pub malformed_messages: u64,
    /// Messages on channels whose definition was never seen (e.g. it sat in a
    /// skipped chunk of a file without summary); counted, not visited.
    pub unknown_channel_messages: u64,
    /// The first malformed or unknown-channel message, with its offset.
    pub first_problem: Option<String>,
}

impl ReadReport {
    pub fn chunks_skipped(&self) -> usize {
        self.skipped
            .iter()
            .filter(|s| s.kind == SkippedKind::Chunk)
            .count()
    }
}

#[derive(Clone, Debug)]
struct SchemaDef {
    name: String,
    encoding: String,
}

#[derive(Clone, Debug)]
struct ChannelDef {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
}

#[derive(Debug)]
enum ChanKind {
    OwnFrame { iface: String, dir: Direction },
    ForeignFrame { fallback_iface: String },
    Json,
    Other,
}

#[derive(Debug)]
struct Chan {
    topic: String,
    kind: ChanKind,
}

pub struct RecordingReader<R: Read + Seek = File> {
    path: PathBuf,
    src: R,
    opts: ReaderOptions,
    /// Schemas and channels from the summary section, so that messages after
    /// a skipped chunk stay decodable even though their channel record sat in it.
    summary_schemas: Vec<(u16, SchemaDef)>,
    summary_channels: Vec<ChannelDef>,
}

impl RecordingReader<File> {
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        Self::open_with(path, ReaderOptions::default())
    }

    pub fn open_with(path: &Path, opts: ReaderOptions) -> Result<Self, RecordError> {
        let file = File::open(path).map_err(|source| RecordError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self::with_name(file, path, opts))
    }
}

impl<R: Read + Seek> RecordingReader<R> {
    pub fn from_reader(src: R, opts: ReaderOptions) -> Self {
        Self::with_name(src, Path::new("<stream>"), opts)
    }

    fn with_name(mut src: R, path: &Path, opts: ReaderOptions) -> Self {
        // Best effort: a truncated file has no summary, and a broken one is
        // no reason not to read the data section.
        let (summary_schemas, summary_channels) =
            read_summary_definitions(&mut src, opts.max_record_bytes).unwrap_or_default();
        Self {
            path: path.to_owned(),
            src,
            opts,
            summary_schemas,
            summary_channels,
        }
    }

    /// Reads the whole recording from the start, calling `visit` for every
    /// item strictly in file order. With `threads >= 2`, `threads - 1` worker
    /// threads decompress chunks ahead, check their CRCs and split them into
    /// records with their CAN frames decoded, so that this thread does little
    /// more than run `visit`; the items are the same as with one thread.
    ///
    /// Damaged chunks are skipped and reported, and a file that ends early is
    /// read up to its last whole record and reported as truncated; both still
    /// return `Ok`. An error from `visit` stops reading and is returned.
    pub fn read<E, F>(&mut self, threads: usize, mut visit: F) -> Result<ReadReport, E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        let mut ctx = WalkCtx::new(self.path.clone());
        for (id, s) in &self.summary_schemas {
            ctx.define_schema(*id, s.clone());
        }
        for c in &self.summary_channels {
            ctx.define_channel(c.clone());
        }
        let mut engine = if threads >= 2 {
            Engine::Pipelined(Pipeline::new(
                threads - 1,
                (threads * self.opts.chunks_in_flight_per_thread.max(1)).max(2),
                &self.path,
            )?)
        } else {
            Engine::Inline(Inline {
                decoders: Decoders::default(),
                out: Vec::new(),
            })
        };
        let result = self.drive(&mut ctx, &mut engine, &mut visit);
        result.and_then(|()| engine.drain(&mut ctx, &mut visit))?;
        Ok(ctx.report)
    }

    fn drive<E, F>(
        &mut self,
        ctx: &mut WalkCtx,
        engine: &mut Engine,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        const READ_BLOCK: usize = 256 * 1024;
        let path = self.path.clone();
        let io_err = |offset: u64, source: io::Error| RecordError::Io {
            path: path.clone(),
            offset,
            source,
        };
        let file_len = self.src.seek(SeekFrom::End(0)).map_err(|e| io_err(0, e))?;
        self.src
            .seek(SeekFrom::Start(0))
            .map_err(|e| io_err(0, e))?;
        let record_limit = usize::try_from(self.opts.max_record_bytes).unwrap_or(usize::MAX);
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(record_limit),
        );
        // Offset of the next record: the magic, then opcode + length + body per record.
        let mut pos: u64 = mcap::MAGIC.len() as u64;
        let mut in_summary = false;
        loop {
            let Some(event) = reader.next_event() else {
                return Ok(());
            };
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let buf = reader.insert(need.max(READ_BLOCK));
                    let n = loop {
                        match self.src.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                            Err(e) => return Err(io_err(ctx.report.bytes_read, e).into()),
                        }
                    };
                    reader.notify_read(n);
                    ctx.report.bytes_read += n as u64;
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let at = pos;
                    pos += RECORD_PREFIX + data.len() as u64;
                    match opcode {
                        op::DATA_END => in_summary = true,
                        op::FOOTER => {
                            ctx.report.footer_present = true;
                            ctx.report.summary_present = data.len() >= 8
                                && u64::from_le_bytes(data[..8].try_into().expect("8 bytes")) != 0;
                        }
                        _ if in_summary => {}
                        op::CHUNK => {
                            if let Some(chunk) = parse_chunk(ctx, at, data, &self.opts)? {
                                engine.submit(ctx, chunk, visit)?;
                            }
                        }
                        op::MESSAGE => {
                            engine.drain(ctx, visit)?;
                            ctx.walk(data, opcode, at, visit)?;
                        }
                        op::SCHEMA | op::CHANNEL => {
                            engine.drain(ctx, visit)?;
                            ctx.definition(opcode, data, at);
                        }
                        op::ATTACHMENT => {
                            engine.drain(ctx, visit)?;
                            match parse_record_checked(opcode, data) {
                                Ok(Record::Attachment { header, data, .. }) => {
                                    ctx.report.attachments += 1;
                                    visit(Item::Attachment {
                                        name: &header.name,
                                        media_type: &header.media_type,
                                        log_time_ns: header.log_time,
                                        data: &data,
                                    })?;
                                }
                                Ok(_) => unreachable!("parse_record keeps the opcode"),
                                Err(e) => ctx.report.skipped.push(Skipped {
                                    kind: SkippedKind::Attachment,
                                    at_byte: at,
                                    reason: match e {
                                        McapError::BadAttachmentCrc { saved, calculated } => {
                                            SkipReason::BadCrc { saved, calculated }
                                        }
                                        e => SkipReason::Malformed(e.to_string()),
                                    },
                                }),
                            }
                        }
                        op::METADATA => {
                            engine.drain(ctx, visit)?;
                            match parse_record_checked(opcode, data) {
                                Ok(Record::Metadata(m)) => {
                                    ctx.report.metadata += 1;
                                    visit(Item::Metadata {
                                        name: &m.name,
                                        map: &m.metadata,
                                    })?;
                                }
                                Ok(_) => unreachable!("parse_record keeps the opcode"),
                                Err(e) => ctx.problem(format!("metadata at byte {at}: {e}")),
                            }
                        }
                        // Header, indexes, private records: nothing to replay.
                        _ => {}
                    }
                }
                Err(McapError::UnexpectedEof) => {
                    // Chunks still in flight are whole and come before the cut.
                    engine.drain(ctx, visit)?;
                    // Short of the magic, nothing at all is readable.
                    let at = if ctx.report.bytes_read < mcap::MAGIC.len() as u64 {
                        0
                    } else {
                        pos
                    };
                    ctx.report.truncated = Some(Truncation {
                        at_byte: at,
                        last_complete_log_time_ns: ctx.last_log_time,
                        message: format!(
                            "{}: file ends at byte {} inside the record starting at byte {at}; \
                             everything before it was read",
                            self.path.display(),
                            ctx.report.bytes_read
                        ),
                    });
                    return Ok(());
                }
                Err(McapError::BadMagic) => {
                    return Err(RecordError::Format {
                        path: self.path.clone(),
                        offset: if pos == mcap::MAGIC.len() as u64 {
                            0
                        } else {
                            pos
                        },
                        message: "not an MCAP file: bad magic bytes".into(),
                    }
                    .into());
                }
                // A record running past the end of the file is one a crash
                // cut off; the writer's chunk in progress even declares
                // u64::MAX until it is closed. Everything before it stands.
                Err(McapError::RecordTooLarge { opcode, len })
                    if pos.saturating_add(RECORD_PREFIX).saturating_add(len) > file_len =>
                {
                    engine.drain(ctx, visit)?;
                    ctx.report.truncated = Some(Truncation {
                        at_byte: pos,
                        last_complete_log_time_ns: ctx.last_log_time,
                        message: format!(
                            "{}: the record at byte {pos} (opcode 0x{opcode:02x}{}) runs past \
                             the end of the file at byte {file_len}; everything before it was read",
                            self.path.display(),
                            if len == u64::MAX {
                                ", a chunk still being written"
                            } else {
                                ""
                            }
                        ),
                    });
                    return Ok(());
                }
                Err(McapError::RecordTooLarge { opcode, len }) => {
                    return Err(RecordError::Format {
                        path: self.path.clone(),
                        offset: pos,
                        message: format!(
                            "record with opcode 0x{opcode:02x} is {len} bytes, over the limit of \
                             {} bytes (ReaderOptions::max_record_bytes)",
                            self.opts.max_record_bytes
                        ),
                    }
                    .into());
                }
                Err(source) => {
                    return Err(RecordError::Mcap {
                        path: self.path.clone(),
                        offset: pos,
                        source,
                    }
                    .into());
                }
            }
        }
    }
}

/// `mcap::parse_record` reserves a string's or array's declared length
/// before it reads it, so a damaged length of 4 GB in a 30-byte record
/// allocates 4 GB (found by fuzzing `mcap_read`). Check every length
/// prefix against what the record really holds before handing it over.
fn parse_record_checked(opcode: u8, body: &[u8]) -> mcap::McapResult<Record<'_>> {
    if lengths_fit(opcode, body) {
        mcap::parse_record(opcode, body)
    } else {
        Err(McapError::UnexpectedEof)
    }
}

/// Walk a record's layout (MCAP spec) and check each length-prefixed field
/// fits in the bytes that remain.
fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    struct Cur<'a>(&'a [u8]);
    impl Cur<'_> {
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
            let mut inner = Cur(&self.0[..n]);
            while !inner.0.is_empty() {
                inner.prefixed32()?;
                inner.prefixed32()?;
            }
            self.0 = &self.0[n..];
            Some(())
        }
    }
    let mut c = Cur(body);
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

type Definitions = (Vec<(u16, SchemaDef)>, Vec<ChannelDef>);

/// Loads schema and channel records from the summary section, if the file
/// has a footer pointing at one.
fn read_summary_definitions<R: Read + Seek>(src: &mut R, limit: u64) -> io::Result<Definitions> {
    const FOOTER_LEN: u64 = RECORD_PREFIX + 20;
    let magic_len = mcap::MAGIC.len() as u64;
    let file_len = src.seek(SeekFrom::End(0))?;
    let none = Ok((Vec::new(), Vec::new()));
    if file_len < 2 * magic_len + FOOTER_LEN {
        return none;
    }
    let footer_at = file_len - magic_len - FOOTER_LEN;
    src.seek(SeekFrom::Start(footer_at))?;
    let mut tail = [0u8; (FOOTER_LEN + 8) as usize];
    src.read_exact(&mut tail)?;
    if tail[0] != op::FOOTER || &tail[FOOTER_LEN as usize..] != mcap::MAGIC {
        return none;
    }
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().expect("8 bytes"));
    if summary_start < magic_len || summary_start >= footer_at || footer_at - summary_start > limit
    {
        return none;
    }
    let mut summary = vec![0u8; (footer_at - summary_start) as usize];
    src.seek(SeekFrom::Start(summary_start))?;
    src.read_exact(&mut summary)?;
    let (mut schemas, mut channels) = (Vec::new(), Vec::new());
    let mut rest = &summary[..];
    while let Some((opcode, body, after)) = split_record(rest) {
        rest = after;
        match parse_record_checked(opcode, body) {
            Ok(Record::Schema { header, .. }) => schemas.push((
                header.id,
                SchemaDef {
                    name: header.name,
                    encoding: header.encoding,
                },
            )),
            Ok(Record::Channel(c)) => channels.push(ChannelDef {
                id: c.id,
                schema_id: c.schema_id,
                topic: c.topic,
                message_encoding: c.message_encoding,
            }),
            _ => {}
        }
    }
    Ok((schemas, channels))
}

/// A message record's channel id, log time and data.
#[inline]
fn message_head(body: &[u8]) -> Option<(u16, u64, &[u8])> {
    let (head, data) = body.split_first_chunk::<MESSAGE_HEADER_LEN>()?;
    let channel_id = u16::from_le_bytes([head[0], head[1]]);
    let log_time = u64::from_le_bytes(head[6..14].try_into().expect("8 bytes"));
    Some((channel_id, log_time, data))
}

/// One record of a decompressed chunk, as a worker thread found it.
///
/// 32 bytes, packed by hand: it is written on the worker's core and read on
/// the calling thread's, and with two threads the cost of moving it between
/// cores dominated (perf: a 48-byte enum of options made the hand-over cost
/// more than the walk it saved). For a frame it holds what the core needs; a
/// `frame_id`, needed only on foreign channels, is decoded again there.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Pre {
    log_time_ns: u64,
    /// The CAN payload, when the message decoded as a frame.
    payload: [u8; 8],
    /// CAN identifier, without flag bits.
    can_id: u32,
    /// Message data (or definition body) as a byte range of the chunk; for
    /// `Short` and `Overrun`, `end` is the length.
    start: u32,
    end: u32,
    channel_id: u16,
    dlc: u8,
    /// [`PreKind`] in bits 0–2, then `is_rtr`, `is_extended`, `is_error`.
    bits: u8,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum PreKind {
    /// A message whose data decodes as a CAN frame. The worker does not
    /// know the channels: it decodes every message it can, and the calling
    /// thread uses the frame only on a frame channel.
    Frame = 0,
    /// Any other message.
    Message = 1,
    Schema = 2,
    Channel = 3,
    Short = 4,
    Overrun = 5,
}

const PRE_RTR: u8 = 1 << 3;
const PRE_EXTENDED: u8 = 1 << 4;
const PRE_ERROR: u8 = 1 << 5;

impl Pre {
    const BLANK: Pre = Pre {
        log_time_ns: 0,
        payload: [0; 8],
        can_id: 0,
        start: 0,
        end: 0,
        channel_id: 0,
        dlc: 0,
        bits: PreKind::Message as u8,
    };

    fn kind(&self) -> PreKind {
        match self.bits & 0b111 {
            0 => PreKind::Frame,
            1 => PreKind::Message,
            2 => PreKind::Schema,
            3 => PreKind::Channel,
            4 => PreKind::Short,
            _ => PreKind::Overrun,
        }
    }

    fn frame(&self) -> Frame {
        Frame {
            timestamp_ns: self.log_time_ns,
            id: self.can_id,
            is_rtr: self.bits & PRE_RTR != 0,
            is_extended: self.bits & PRE_EXTENDED != 0,
            is_error: self.bits & PRE_ERROR != 0,
            dlc: self.dlc,
            data: self.payload,
        }
    }
}

/// Splits a decompressed chunk into [`Pre`] records, decoding CDR frames:
/// the part of walking a chunk that does not need the channel table, so it
/// runs on the worker that decompressed the chunk.
/// Returns false, with nothing kept, for a chunk too large for `u32` ranges
/// (possible only with a raised `max_chunk_uncompressed_bytes`) or with more
/// than one record per 16 bytes: the calling thread walks that one itself.
fn prewalk(chunk: &[u8], pre: &mut Vec<Pre>) -> bool {
    let done = prewalk_streamed(chunk, pre);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of x86_64. The fence orders the streamed stores
    // before the chunk (or its buffers, on every path) is handed on.
    unsafe {
        std::arch::x86_64::_mm_sfence();
    }
    done
}

fn prewalk_streamed(chunk: &[u8], pre: &mut Vec<Pre>) -> bool {
    pre.clear();
    if u32::try_from(chunk.len()).is_err() {
        return false;
    }
    let base = chunk.as_ptr() as usize;
    let offset = |s: &[u8]| (s.as_ptr() as usize - base) as u32;
    // Real messages are 70 bytes and more; a chunk packed with tiny records
    // (damaged, or made to hurt) is walked by the calling thread instead, so
    // the record list never outgrows twice the chunk.
    let max_records = chunk.len() / 16 + 1;
    let mut data = chunk;
    while !data.is_empty() {
        if pre.len() >= max_records {
            pre.clear();
            return false;
        }
        let Some((opcode, body, rest)) = split_record(data) else {
            pre.push(Pre {
                end: data.len() as u32,
                bits: PreKind::Overrun as u8,
                ..Pre::BLANK
            });
            return true;
        };
        data = rest;
        match opcode {
            op::MESSAGE => push_streamed(
                pre,
                match message_head(body) {
                    Some((channel_id, log_time_ns, msg)) => {
                        let start = offset(msg);
                        let end = start + msg.len() as u32;
                        match cdr::decode_frame(msg) {
                            Ok((f, _)) => Pre {
                                log_time_ns,
                                payload: f.data,
                                can_id: f.id,
                                start,
                                end,
                                channel_id,
                                dlc: f.dlc,
                                bits: PreKind::Frame as u8
                                    | if f.is_rtr { PRE_RTR } else { 0 }
                                    | if f.is_extended { PRE_EXTENDED } else { 0 }
                                    | if f.is_error { PRE_ERROR } else { 0 },
                            },
                            Err(_) => Pre {
                                log_time_ns,
                                start,
                                end,
                                channel_id,
                                ..Pre::BLANK
                            },
                        }
                    }
                    None => Pre {
                        end: body.len() as u32,
                        bits: PreKind::Short as u8,
                        ..Pre::BLANK
                    },
                },
            ),
            op::SCHEMA | op::CHANNEL => pre.push(Pre {
                start: offset(body),
                end: offset(body) + body.len() as u32,
                bits: if opcode == op::SCHEMA {
                    PreKind::Schema
                } else {
                    PreKind::Channel
                } as u8,
                ..Pre::BLANK
            }),
            _ => {}
        }
    }
    true
}

/// Appends `p` with non-temporal stores: the calling thread reads these on
/// another core, and ordinary stores would first pull each line back from
/// that core's cache (perf: the split cost three times as much on the worker
/// as on one core).
#[inline(always)]
fn push_streamed(pre: &mut Vec<Pre>, p: Pre) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_stream_si128};
        if pre.len() == pre.capacity() {
            pre.reserve(4096);
        }
        // SAFETY: there is room for one more element; `Pre` is 32 bytes,
        // 32-byte aligned (so both 16-byte halves are aligned), and `Copy`,
        // so writing its bytes and then counting it is a valid push.
        unsafe {
            let dst = pre.as_mut_ptr().add(pre.len()).cast::<__m128i>();
            let src = std::ptr::from_ref(&p).cast::<__m128i>();
            _mm_stream_si128(dst, _mm_loadu_si128(src));
            _mm_stream_si128(dst.add(1), _mm_loadu_si128(src.add(1)));
            pre.set_len(pre.len() + 1);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    pre.push(p);
}

const _: () = assert!(std::mem::size_of::<Pre>() == 32);

/// Splits `opcode, u64 length, body` off the front of `buf`.
#[inline]
fn split_record(buf: &[u8]) -> Option<(u8, &[u8], &[u8])> {
    let (prefix, rest) = buf.split_first_chunk::<9>()?;
    let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
    let len = usize::try_from(len).ok().filter(|&l| l <= rest.len())?;
    let (body, after) = rest.split_at(len);
    Some((prefix[0], body, after))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Codec {
    None,
    Zstd,
    Lz4,
}

/// A chunk record's header fields plus its compressed bytes.
struct RawChunk<'a> {
    at: u64,
    codec: Codec,
    uncompressed_size: usize,
    crc: u32,
    records: &'a [u8],
}

/// Parses a chunk record body. A chunk whose header does not add up is
/// skipped (`Ok(None)`); the record length around it is still good, so
/// reading can go on.
fn parse_chunk<'a>(
    ctx: &mut WalkCtx,
    at: u64,
    body: &'a [u8],
    opts: &ReaderOptions,
) -> Result<Option<RawChunk<'a>>, RecordError> {
    fn skip<'b>(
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
        b"" => Codec::None,
        b"zstd" => Codec::Zstd,
        b"lz4" => Codec::Lz4,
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

/// Per-thread decompression state, reused from chunk to chunk.
#[derive(Default)]
struct Decoders {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    lz4: Option<Lz4Context>,
}

impl Decoders {
    /// Decompresses (unless `Codec::None`) and checks the CRC. Returns whether
    /// the records are in `out` (true) or still in `input` (uncompressed chunk).
    fn unpack(
        &mut self,
        codec: Codec,
        input: &[u8],
        declared: usize,
        crc: u32,
        out: &mut Vec<u8>,
    ) -> Result<bool, SkipReason> {
        let in_out = match codec {
            Codec::None => {
                if input.len() != declared {
                    return Err(SkipReason::SizeMismatch {
                        declared: declared as u64,
                        actual: input.len() as u64,
                    });
                }
                false
            }
            Codec::Zstd => {
                let z = match &mut self.zstd {
                    Some(z) => z,
                    None => self.zstd.insert(
                        zstd::bulk::Decompressor::new()
                            .map_err(|e| SkipReason::Decompress(e.to_string()))?,
                    ),
                };
                out.clear();
                out.reserve(declared);
                z.decompress_to_buffer(input, out)
                    .map_err(|e| SkipReason::Decompress(format!("zstd: {e}")))?;
                true
            }
            Codec::Lz4 => {
                lz4_decompress(&mut self.lz4, input, declared, out)?;
                true
            }
        };
        let data: &[u8] = if in_out { out } else { input };
        if data.len() != declared {
            return Err(SkipReason::SizeMismatch {
                declared: declared as u64,
                actual: data.len() as u64,
            });
        }
        // A zero CRC means the writer did not compute one.
        if crc != 0 {
            let calculated = crc32fast::hash(data);
            if calculated != crc {
                return Err(SkipReason::BadCrc {
                    saved: crc,
                    calculated,
                });
            }
        }
        Ok(in_out)
    }
}

/// An LZ4 frame decompression context kept across chunks. The `lz4` crate's
/// `Decoder` would allocate a context and a staging buffer per chunk and
/// copy through it; decoding straight into the chunk buffer avoids both.
struct Lz4Context(lz4::liblz4::LZ4FDecompressionContext);

impl Lz4Context {
    fn new() -> Result<Self, SkipReason> {
        let mut ctx = lz4::liblz4::LZ4FDecompressionContext(std::ptr::null_mut());
        // SAFETY: `ctx` is a valid out-pointer; on success liblz4 stores a
        // context that we own and free in Drop.
        let code = unsafe {
            lz4::liblz4::LZ4F_createDecompressionContext(&mut ctx, lz4::liblz4::LZ4F_VERSION)
        };
        lz4::liblz4::check_error(code).map_err(|e| SkipReason::Decompress(e.to_string()))?;
        Ok(Self(ctx))
    }
}

impl Drop for Lz4Context {
    fn drop(&mut self) {
        // SAFETY: the context came from LZ4F_createDecompressionContext and is freed once.
        unsafe {
            lz4::liblz4::LZ4F_freeDecompressionContext(self.0);
        }
    }
}

fn lz4_decompress(
    slot: &mut Option<Lz4Context>,
    src: &[u8],
    declared: usize,
    out: &mut Vec<u8>,
) -> Result<(), SkipReason> {
    let ctx = match slot {
        Some(c) => c,
        None => slot.insert(Lz4Context::new()?),
    };
    out.clear();
    out.reserve(declared);
    let dst = out.spare_capacity_mut().as_mut_ptr().cast::<u8>();
    let (mut written, mut consumed) = (0usize, 0usize);
    let result = loop {
        let mut dst_size = declared - written;
        let mut src_size = src.len() - consumed;
        // SAFETY: dst has capacity for `declared` bytes and we pass the room
        // left after `written`; src is read within `src.len()`. liblz4 reports
        // how much it wrote and read through the size pointers.
        let code = unsafe {
            lz4::liblz4::LZ4F_decompress(
                ctx.0,
                dst.add(written),
                &mut dst_size,
                src.as_ptr().add(consumed),
                &mut src_size,
                std::ptr::null(),
            )
        };
        match lz4::liblz4::check_error(code) {
            Err(e) => break Err(SkipReason::Decompress(format!("lz4: {e}"))),
            Ok(hint) => {
                written += dst_size;
                consumed += src_size;
                if hint == 0 {
                    break Ok(());
                }
                if dst_size == 0 && src_size == 0 {
                    break Err(SkipReason::Decompress(format!(
                        "lz4: frame incomplete after {consumed} of {} bytes, {written} of \
                         {declared} bytes out",
                        src.len()
                    )));
                }
            }
        }
    };
    // SAFETY: liblz4 initialised exactly `written` bytes from the start of the
    // spare capacity, and written <= declared <= capacity.
    unsafe { out.set_len(written) };
    if result.is_err() {
        // A context that saw an error must not decode the next frame.
        *slot = None;
    }
    result
}

struct Job {
    codec: Codec,
    declared: usize,
    crc: u32,
    input: Vec<u8>,
    output: Vec<u8>,
    /// The chunk's records as the worker found them, so the calling thread
    /// does not parse records or CDR (it runs the measurement core).
    pre: Vec<Pre>,
    prewalked: bool,
}

struct Done {
    job: Job,
    result: Result<bool, SkipReason>,
}

impl Job {
    fn unpack(mut self, decoders: &mut Decoders) -> Done {
        // A panic in a decoder must not leave the reader waiting forever for
        // this chunk: it becomes a skipped chunk, and the decoders start over.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let in_out = decoders.unpack(
                self.codec,
                &self.input,
                self.declared,
                self.crc,
                &mut self.output,
            )?;
            let data = if in_out { &self.output } else { &self.input };
            self.prewalked = prewalk(data, &mut self.pre);
            Ok(in_out)
        }))
        .unwrap_or_else(|_| {
            *decoders = Decoders::default();
            Err(SkipReason::Decompress("decoder panicked".into()))
        });
        Done { job: self, result }
    }
}

/// Chunks waiting to be unpacked, oldest first, tagged with their sequence number.
#[derive(Default)]
struct JobQueue {
    jobs: VecDeque<(u64, Job)>,
    closed: bool,
}

#[derive(Default)]
struct Shared {
    queue: Mutex<JobQueue>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, JobQueue> {
        // Nothing panics while holding the lock, and the queue stays
        // consistent even if something did.
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Workers and the calling thread take jobs from one queue in file order;
/// the calling thread walks the results in file order and takes a job
/// itself only when the oldest chunk is not ready, so the workers are never
/// starved and a heavy `visit` keeps decompression off the calling thread.
struct Pipeline {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    done: Receiver<(u64, Done)>,
    /// Chunk offset and result per in-flight chunk; index 0 is `next_walk`.
    ring: VecDeque<(u64, Option<Done>)>,
    next_walk: u64,
    max_in_flight: usize,
    /// Buffers of walked chunks, reused whole so that each keeps the
    /// capacity of its role (a compressed chunk, a decompressed one, its
    /// records) and steady state allocates nothing.
    pool: VecDeque<(Vec<u8>, Vec<u8>, Vec<Pre>)>,
    local: Decoders,
    path: PathBuf,
}

impl Pipeline {
    fn new(n: usize, max_in_flight: usize, path: &Path) -> Result<Self, RecordError> {
        let shared = Arc::new(Shared::default());
        let (done_tx, done) = mpsc::channel::<(u64, Done)>();
        let mut workers = Vec::with_capacity(n);
        for i in 0..n {
            let shared = Arc::clone(&shared);
            let done_tx = done_tx.clone();
            let handle = std::thread::Builder::new()
                .name(format!("mcap-unpack-{i}"))
                .spawn(move || {
                    let mut decoders = Decoders::default();
                    loop {
                        let (seq, job) = {
                            let mut q = shared.lock();
                            loop {
                                if let Some(j) = q.jobs.pop_front() {
                                    break j;
                                }
                                if q.closed {
                                    return;
                                }
                                q = shared.wake.wait(q).unwrap_or_else(|e| e.into_inner());
                            }
                        };
                        if done_tx.send((seq, job.unpack(&mut decoders))).is_err() {
                            return;
                        }
                    }
                });
            match handle {
                Ok(h) => workers.push(h),
                Err(source) => {
                    return Err(RecordError::Workers {
                        path: path.to_owned(),
                        reason: format!("cannot start one: {source}"),
                    });
                }
            }
        }
        Ok(Self {
            shared,
            workers,
            done,
            ring: VecDeque::with_capacity(max_in_flight),
            next_walk: 0,
            max_in_flight,
            pool: VecDeque::new(),
            local: Decoders::default(),
            path: path.to_owned(),
        })
    }

    fn died(&self) -> RecordError {
        RecordError::Workers {
            path: self.path.clone(),
            reason: "all stopped with chunks unanswered".into(),
        }
    }

    fn store(&mut self, seq: u64, done: Done) {
        let i = usize::try_from(seq - self.next_walk).expect("in-flight index fits");
        self.ring[i].1 = Some(done);
    }

    fn submit(&mut self, chunk: &RawChunk<'_>) {
        // The oldest spare set: the one walked longest ago is the least
        // likely to be still in this thread's cache.
        let (mut input, output, pre) = self.pool.pop_front().unwrap_or_default();
        input.clear();
        input.extend_from_slice(chunk.records);
        let job = Job {
            codec: chunk.codec,
            declared: chunk.uncompressed_size,
            crc: chunk.crc,
            input,
            output,
            pre,
            prewalked: false,
        };
        let seq = self.next_walk + self.ring.len() as u64;
        self.ring.push_back((chunk.at, None));
        self.shared.lock().jobs.push_back((seq, job));
        self.shared.wake.notify_one();
    }

    /// Makes progress on the oldest chunk: walks it if it is ready, else
    /// unpacks the oldest job nobody has started if the workers are
    /// behind, else waits for a worker.
    fn step<E, F>(&mut self, ctx: &mut WalkCtx, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        while let Ok((seq, done)) = self.done.try_recv() {
            self.store(seq, done);
        }
        match self.ring.front_mut() {
            None => return Ok(()),
            Some((at, slot @ Some(_))) => {
                let at = *at;
                let Done { job, result } = slot.take().expect("matched Some");
                self.ring.pop_front();
                self.next_walk += 1;
                let walked = match result {
                    Ok(in_out) => {
                        ctx.report.chunks_read += 1;
                        let data = if in_out {
                            &job.output[..]
                        } else {
                            &job.input[..]
                        };
                        if job.prewalked {
                            ctx.walk_prewalked(data, &job.pre, at, visit)
                        } else {
                            ctx.walk_chunk(data, at, visit)
                        }
                    }
                    Err(reason) => {
                        ctx.skip_chunk(at, reason);
                        Ok(())
                    }
                };
                self.pool.push_back((job.input, job.output, job.pre));
                return walked;
            }
            Some((_, None)) => {}
        }
        // Take a job only when the workers are saturated: if one of them is
        // about to finish the oldest chunk, unpacking another here would
        // delay walking it by a whole chunk while that worker sits idle.
        let stolen = {
            let mut q = self.shared.lock();
            if q.jobs.len() > self.workers.len() {
                q.jobs.pop_front()
            } else {
                None
            }
        };
        if let Some((seq, job)) = stolen {
            let done = job.unpack(&mut self.local);
            self.store(seq, done);
            return Ok(());
        }
        match self.done.recv() {
            Ok((seq, done)) => {
                self.store(seq, done);
                Ok(())
            }
            Err(_) => Err(self.died().into()),
        }
    }
}

impl Drop for Pipeline {
    /// Closing the queue lets each worker finish its job and exit.
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.wake.notify_all();
        for h in self.workers.drain(..) {
            // Worker bodies catch decoder panics; there is nothing else to report.
            let _ = h.join();
        }
    }
}

enum Engine {
    Inline(Inline),
    Pipelined(Pipeline),
}

struct Inline {
    decoders: Decoders,
    out: Vec<u8>,
}

impl Engine {
    fn submit<E, F>(
        &mut self,
        ctx: &mut WalkCtx,
        chunk: RawChunk<'_>,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        match self {
            Engine::Inline(inline) => {
                match inline.decoders.unpack(
                    chunk.codec,
                    chunk.records,
                    chunk.uncompressed_size,
                    chunk.crc,
                    &mut inline.out,
                ) {
                    Ok(in_out) => {
                        let data = if in_out {
                            &inline.out[..]
                        } else {
                            chunk.records
                        };
                        ctx.report.chunks_read += 1;
                        ctx.walk_chunk(data, chunk.at, visit)
                    }
                    Err(reason) => {
                        ctx.skip_chunk(chunk.at, reason);
                        Ok(())
                    }
                }
            }
            Engine::Pipelined(p) => {
                while p.ring.len() >= p.max_in_flight {
                    p.step(ctx, visit)?;
                }
                p.submit(&chunk);
                Ok(())
            }
        }
    }

    /// Walks every chunk still in flight, so that what comes next in the file
    /// is visited after them.
    fn drain<E, F>(&mut self, ctx: &mut WalkCtx, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        if let Engine::Pipelined(p) = self {
            while !p.ring.is_empty() {
                p.step(ctx, visit)?;
            }
        }
        Ok(())
    }
}

/// Channel table and report, shared by every way of reading.
struct WalkCtx {
    path: PathBuf,
    schemas: Vec<Option<SchemaDef>>,
    /// Indexed by channel id: one bounds-checked load per message.
    channels: Vec<Option<Chan>>,
    report: ReadReport,
    last_log_time: Option<u64>,
}

impl WalkCtx {
    fn new(path: PathBuf) -> Self {
        Self {
            path,
            schemas: Vec::new(),
            channels: Vec::new(),
            report: ReadReport::default(),
            last_log_time: None,
        }
    }

    fn problem(&mut self, what: String) {
        if self.report.first_problem.is_none() {
            self.report.first_problem = Some(format!("{}: {what}", self.path.display()));
        }
    }

    fn skip_chunk(&mut self, at: u64, reason: SkipReason) {
        self.report.skipped.push(Skipped {
            kind: SkippedKind::Chunk,
            at_byte: at,
            reason,
        });
    }

    fn define_schema(&mut self, id: u16, def: SchemaDef) {
        let i = usize::from(id);
        if self.schemas.len() <= i {
            self.schemas.resize(i + 1, None);
        }
        self.schemas[i] = Some(def);
    }

    fn define_channel(&mut self, c: ChannelDef) {
        let schema = self
            .schemas
            .get(usize::from(c.schema_id))
            .and_then(Option::as_ref);
        let is_frame = c.message_encoding == FRAME_MESSAGE_ENCODING
            && schema.is_some_and(|s| {
                s.encoding == FRAME_SCHEMA_ENCODING
                    && (s.name == FRAME_SCHEMA_NAME || s.name == "can_msgs/Frame")
            });
        let kind = if is_frame {
            match parse_can_topic(&c.topic) {
                Some((iface, dir)) => ChanKind::OwnFrame {
                    iface: iface.to_owned(),
                    dir,
                },
                None => ChanKind::ForeignFrame {
                    fallback_iface: c.topic.trim_start_matches('/').to_owned(),
                },
            }
        } else if c.message_encoding == JSON_MESSAGE_ENCODING {
            ChanKind::Json
        } else {
            ChanKind::Other
        };
        let i = usize::from(c.id);
        if self.channels.len() <= i {
            self.channels.resize_with(i + 1, || None);
        }
        self.channels[i] = Some(Chan {
            topic: c.topic,
            kind,
        });
    }

    fn definition(&mut self, opcode: u8, body: &[u8], at: u64) {
        match parse_record_checked(opcode, body) {
            Ok(Record::Schema { header, .. }) => self.define_schema(
                header.id,
                SchemaDef {
                    name: header.name,
                    encoding: header.encoding,
                },
            ),
            Ok(Record::Channel(c)) => self.define_channel(ChannelDef {
                id: c.id,
                schema_id: c.schema_id,
                topic: c.topic,
                message_encoding: c.message_encoding,
            }),
            Ok(_) => {}
            Err(e) => self.problem(format!("record 0x{opcode:02x} at byte {at}: {e}")),
        }
    }

    /// Walks the records of one decompressed chunk that starts at file offset `at`.
    fn walk_chunk<E, F>(&mut self, mut data: &[u8], at: u64, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        while !data.is_empty() {
            let Some((opcode, body, rest)) = split_record(data) else {
                self.overrun(data.len(), at);
                return Ok(());
            };
            data = rest;
            match opcode {
                op::MESSAGE => self.walk(body, opcode, at, visit)?,
                op::SCHEMA | op::CHANNEL => self.definition(opcode, body, at),
                _ => {}
            }
        }
        Ok(())
    }

    /// Visits one message record body. `at` is the chunk (or record) offset,
    /// for reporting.
    #[inline]
    fn walk<E, F>(&mut self, body: &[u8], opcode: u8, at: u64, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        debug_assert_eq!(opcode, op::MESSAGE);
        match message_head(body) {
            Some((channel_id, log_time, data)) => {
                self.message(channel_id, log_time, data, None, at, visit)
            }
            None => {
                self.short_message(body.len(), at);
                Ok(())
            }
        }
    }

    fn short_message(&mut self, len: usize, at: u64) {
        self.report.malformed_messages += 1;
        self.problem(format!(
            "message of {len} bytes in record at byte {at} is shorter than its header"
        ));
    }

    fn overrun(&mut self, left: usize, at: u64) {
        // The CRC matched (or was absent), so this is the writer's bug;
        // what was walked so far stands.
        self.report.malformed_messages += 1;
        self.problem(format!(
            "chunk at byte {at}: record overruns the chunk with {left} bytes left"
        ));
    }

    /// Walks a chunk a worker has already split into [`Pre`] records.
    fn walk_prewalked<E, F>(
        &mut self,
        data: &[u8],
        pre: &[Pre],
        at: u64,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        for p in pre {
            let range = || &data[p.start as usize..p.end as usize];
            match p.kind() {
                PreKind::Frame => {
                    let frame = p.frame();
                    self.message(p.channel_id, p.log_time_ns, range(), Some(frame), at, visit)?;
                }
                PreKind::Message => {
                    self.message(p.channel_id, p.log_time_ns, range(), None, at, visit)?;
                }
                PreKind::Schema => self.definition(op::SCHEMA, range(), at),
                PreKind::Channel => self.definition(op::CHANNEL, range(), at),
                PreKind::Short => self.short_message(p.end as usize, at),
                PreKind::Overrun => self.overrun(p.end as usize, at),
            }
        }
        Ok(())
    }

    /// One message's data on its channel. `decoded` is the CDR frame a
    /// worker already decoded from `data`, if it could; without it a frame
    /// channel decodes here (and reports why not). A foreign channel decodes
    /// again anyway, for the `frame_id` that names its interface.
    #[inline]
    fn message<E, F>(
        &mut self,
        channel_id: u16,
        log_time: u64,
        data: &[u8],
        decoded: Option<Frame>,
        at: u64,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        let report = &mut self.report;
        let Some(Some(chan)) = self.channels.get(usize::from(channel_id)) else {
            report.unknown_channel_messages += 1;
            if report.first_problem.is_none() {
                report.first_problem = Some(format!(
                    "{}: message on unknown channel {channel_id} in record at byte {at}",
                    self.path.display()
                ));
            }
            return Ok(());
        };
        self.last_log_time = Some(self.last_log_time.map_or(log_time, |t| t.max(log_time)));
        let bad = |report: &mut ReadReport, e: &dyn fmt::Display| {
            report.malformed_messages += 1;
            if report.first_problem.is_none() {
                report.first_problem = Some(format!(
                    "{}: message on {} in record at byte {at}: {e}",
                    self.path.display(),
                    chan.topic
                ));
            }
        };
        match &chan.kind {
            ChanKind::OwnFrame { iface, dir } => {
                match decoded.map_or_else(|| cdr::decode_frame(data).map(|(f, _)| f), Ok) {
                    Ok(mut frame) => {
                        frame.timestamp_ns = log_time;
                        report.frames += 1;
                        visit(Item::Frame {
                            iface,
                            dir: *dir,
                            frame,
                        })?;
                    }
                    Err(e) => bad(report, &e),
                }
            }
            ChanKind::ForeignFrame { fallback_iface } => match cdr::decode_frame(data) {
                Ok((mut frame, frame_id)) => match std::str::from_utf8(frame_id) {
                    Ok(id) => {
                        frame.timestamp_ns = log_time;
                        report.frames += 1;
                        let iface = if id.is_empty() {
                            fallback_iface.as_str()
                        } else {
                            id
                        };
                        visit(Item::Frame {
                            iface,
                            dir: Direction::Rx,
                            frame,
                        })?;
                    }
                    Err(e) => bad(report, &format!("frame_id is not UTF-8: {e}")),
                },
                Err(e) => bad(report, &e),
            },
            ChanKind::Json => {
                report.json_messages += 1;
                visit(Item::Json {
                    topic: &chan.topic,
                    log_time_ns: log_time,
                    data,
                })?;
            }
            ChanKind::Other => {
                report.other_messages += 1;
                visit(Item::Other {
                    topic: &chan.topic,
                    log_time_ns: log_time,
                })?;
            }
        }
        Ok(())
    }
}

/// `/can/<iface>/rx|tx` → (iface, dir). Split from the right so that an
/// interface name with a `/` in it still keeps its direction.
fn parse_can_topic(topic: &str) -> Option<(&str, Direction)> {
    let rest = topic.strip_prefix("/can/")?;
    let (iface, dir) = rest.rsplit_once('/')?;
    if iface.is_empty() {
        return None;
    }
    match dir {
        "rx" => Some((iface, Direction::Rx)),
        "tx" => Some((iface, Direction::Tx)),
        _ => None,
    }
}
