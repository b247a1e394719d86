//! [`RecordingWriter`] itself: its state (channels by interface and
//! direction, JSON topics, the open chunk, the summary's groups, the
//! counts), its constructors, and the sink every byte goes through with
//! the CRC of the section being written. Apart because it is the central
//! type: the other files add its methods and it imports only the leaves
//! (`options`, `encode`, `compress`).

use std::{
    fs::File,
    io::{self, BufWriter, Write},
    path::{Path, PathBuf},
};

use mcap::records::op;

use super::compress::Codec;
use super::encode::{MAGIC, put_record, put_str};
use super::options::{Compression, WriteStats, WriterOptions};
use crate::io::mcap::RecordError;

#[derive(Clone, Copy)]
pub(super) struct ChannelSlot {
    pub(super) id: u16,
    pub(super) sequence: u32,
}

pub(super) struct IfaceChannels {
    pub(super) name: String,
    pub(super) by_dir: [Option<ChannelSlot>; 2],
}

pub(super) struct JsonChannel {
    pub(super) topic: String,
    pub(super) slot: ChannelSlot,
}

/// The chunk being filled: its records, uncompressed, as they will be in
/// the file.
#[derive(Default)]
pub(super) struct OpenChunk {
    pub(super) records: Vec<u8>,
    /// Log-time range of its messages; `None` while it holds only schema and
    /// channel records.
    pub(super) bounds: Option<(u64, u64)>,
    /// (log_time, offset in `records`) per channel id, when message indexes
    /// are written.
    pub(super) index: Vec<Vec<(u64, u64)>>,
}

/// The file as written so far: its length, and the CRC of the section being
/// written (the data section, then the summary).
pub(super) struct CrcWriter<W> {
    pub(super) w: W,
    pub(super) pos: u64,
    pub(super) crc: crc32fast::Hasher,
}

impl<W: Write> CrcWriter<W> {
    pub(super) fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.w.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }
}

/// An MCAP recording being written: frames on their interface's topics,
/// JSON on its own, attachments and metadata, chunk by chunk, the summary
/// and footer at [`finish`](Self::finish). A file, or any `Write`.
pub struct RecordingWriter<W: Write = BufWriter<File>> {
    pub(super) path: PathBuf,
    /// `None` once finished and handed back.
    pub(super) sink: Option<CrcWriter<W>>,
    pub(super) opts: WriterOptions,
    pub(super) codec: Codec,
    pub(super) frame_schema: Option<u16>,
    pub(super) ifaces: Vec<IfaceChannels>,
    pub(super) json: Vec<JsonChannel>,
    pub(super) chunk: OpenChunk,
    /// The chunk compressed, kept for its capacity.
    pub(super) packed: Vec<u8>,
    pub(super) next_schema_id: u16,
    pub(super) next_channel_id: u16,
    /// Summary groups, as records, in the order written.
    pub(super) schemas: Vec<u8>,
    pub(super) channels: Vec<u8>,
    pub(super) chunk_indexes: Vec<u8>,
    pub(super) attachment_indexes: Vec<u8>,
    pub(super) metadata_indexes: Vec<u8>,
    /// Messages per channel id.
    pub(super) channel_counts: Vec<u64>,
    pub(super) stats: WriteStats,
    /// A write failed: the file's end is unknown, so nothing more is written
    /// (not even a summary on drop), and what was written up to the last
    /// whole chunk stays readable.
    pub(super) broken: bool,
}

impl RecordingWriter<BufWriter<File>> {
    /// A new recording at `path`, replacing a file already there.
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
    /// A recording written into `w` (a buffer, a pipe); errors name it
    /// `<stream>`.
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
    pub(super) fn put(&mut self, bytes: &[u8]) -> Result<(), RecordError> {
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

    pub(super) fn sink_mut(&mut self) -> Result<&mut CrcWriter<W>, RecordError> {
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

    pub(super) fn flush_sink(&mut self) -> Result<(), RecordError> {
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
}
