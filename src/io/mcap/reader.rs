//! Reading a recording: mcap's sans-IO [`LinearReader`] for the record
//! stream, our own chunk walk (`walk`) and decompression (`workers`), every
//! item visited strictly in file order. Damaged chunks are skipped and
//! reported; a file cut short is read up to its last whole record. The
//! message-index blocks that the summary locates, and that the file bears
//! out, are seeked past rather than read.

use std::{
    fs::File,
    io::{self, Read, Seek, SeekFrom},
    path::{Path, PathBuf},
};

use mcap::{
    McapError,
    records::{Record, op},
    sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions},
};

use super::RecordError;
use super::items::{
    ChannelDef, Item, ReadReport, ReaderOptions, SchemaDef, SkipReason, Skipped, SkippedKind,
    Truncation,
};
use super::layout::RECORD_PREFIX;
use super::walk::{WalkCtx, parse_chunk, parse_record_checked, split_record};
use super::workers::{Decoders, Engine, Inline, UnpackPool};

/// The streaming MCAP reader: every item in file order, damaged chunks
/// skipped and reported, a cut file read up to its last whole record.
pub struct RecordingReader<R: Read + Seek = File> {
    path: PathBuf,
    src: R,
    opts: ReaderOptions,
    /// Schemas and channels from the summary section, so that messages after
    /// a skipped chunk stay decodable even though their channel record sat in it.
    summary_schemas: Vec<(u16, SchemaDef)>,
    summary_channels: Vec<ChannelDef>,
    /// Message-index blocks, `[from, to)` in file order, that reading seeks
    /// past ([`ReaderOptions::skip_message_indexes`]).
    index_blocks: Vec<(u64, u64)>,
}

impl RecordingReader<File> {
    /// Opens the recording at `path` with the default limits.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        Self::open_with(path, ReaderOptions::default())
    }

    /// Opens the recording at `path` with these limits.
    pub fn open_with(path: &Path, opts: ReaderOptions) -> Result<Self, RecordError> {
        let file = File::open(path).map_err(|source| RecordError::Open {
            path: path.to_owned(),
            source,
        })?;
        // An empty file is no truncated recording: there is nothing to
        // recover, and "truncated at byte 0" would send the user looking.
        if file.metadata().is_ok_and(|m| m.is_file() && m.len() == 0) {
            return Err(RecordError::Empty {
                path: path.to_owned(),
            });
        }
        Ok(Self::with_name(file, path, opts))
    }
}

impl<R: Read + Seek> RecordingReader<R> {
    /// A reader over any seekable stream (named `<stream>` in errors).
    pub fn from_reader(src: R, opts: ReaderOptions) -> Self {
        Self::with_name(src, Path::new("<stream>"), opts)
    }

    fn with_name(mut src: R, path: &Path, opts: ReaderOptions) -> Self {
        // Best effort: a truncated file has no summary, and a broken one is
        // no reason not to read the data section.
        let Summary {
            schemas: summary_schemas,
            channels: summary_channels,
            chunk_indexes,
        } = read_summary(&mut src, opts.max_record_bytes).unwrap_or_default();
        let index_blocks = if opts.skip_message_indexes {
            message_index_blocks(&mut src, chunk_indexes).unwrap_or_default()
        } else {
            Vec::new()
        };
        Self {
            path: path.to_owned(),
            src,
            opts,
            summary_schemas,
            summary_channels,
            index_blocks,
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
            Engine::Pipelined(UnpackPool::new(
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
        let file_len = self
            .src
            .seek(SeekFrom::End(0))
            .map_err(|e| self.io_err(0, e))?;
        self.src
            .seek(SeekFrom::Start(0))
            .map_err(|e| self.io_err(0, e))?;
        let record_limit = usize::try_from(self.opts.max_record_bytes).unwrap_or(usize::MAX);
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(record_limit),
        );
        let mut at = Position {
            pos: mcap::MAGIC.len() as u64,
            file_pos: 0,
            next_block: 0,
            in_summary: false,
            file_len,
        };
        loop {
            let Some(event) = reader.next_event() else {
                return Ok(());
            };
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = self.fill(&mut reader, need, &mut at)?;
                    ctx.report.bytes_read += n as u64;
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let start = at.pos;
                    at.pos += RECORD_PREFIX + data.len() as u64;
                    self.record(ctx, engine, visit, opcode, data, start, &mut at.in_summary)?;
                }
                Err(e) => return self.stop(e, ctx, engine, visit, &at),
            }
        }
    }

    fn io_err(&self, offset: u64, source: io::Error) -> RecordError {
        RecordError::Io {
            path: self.path.clone(),
            offset,
            source,
        }
    }

    /// Reads what the reader asks for, in large blocks, skipping the
    /// message-index blocks the summary located; the bytes read.
    fn fill(
        &mut self,
        reader: &mut LinearReader,
        need: usize,
        at: &mut Position,
    ) -> Result<usize, RecordError> {
        const READ_BLOCK: usize = 256 * 1024;
        if let Some(&(from, to)) = self.index_blocks.get(at.next_block)
            && at.file_pos >= from
        {
            if at.pos == from {
                // Every record before the block is taken and none straddles
                // it: the summary told the truth.
                self.src
                    .seek(SeekFrom::Start(to))
                    .map_err(|e| self.io_err(at.file_pos, e))?;
                (at.file_pos, at.pos) = (to, to);
                at.next_block += 1;
            } else {
                // A record runs over where the summary put the block: read
                // the rest of the file as it is.
                at.next_block = self.index_blocks.len();
            }
        }
        let mut want = need.max(READ_BLOCK);
        if let Some(&(from, _)) = self.index_blocks.get(at.next_block) {
            // Reads stop at the block, so that it is never read.
            want = want.min(usize::try_from(from - at.file_pos).unwrap_or(usize::MAX));
        }
        let buf = reader.insert(want);
        let n = loop {
            match self.src.read(buf) {
                Ok(n) => break n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.io_err(at.file_pos, e)),
            }
        };
        reader.notify_read(n);
        at.file_pos += n as u64;
        Ok(n)
    }

    /// One whole record of the data section, at byte `at`.
    #[allow(clippy::too_many_arguments)]
    fn record<E, F>(
        &self,
        ctx: &mut WalkCtx,
        engine: &mut Engine,
        visit: &mut F,
        opcode: u8,
        data: &[u8],
        at: u64,
        in_summary: &mut bool,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        match opcode {
            op::DATA_END => *in_summary = true,
            op::FOOTER => {
                ctx.report.footer_present = true;
                ctx.report.summary_present = data.len() >= 8
                    && u64::from_le_bytes(data[..8].try_into().expect("8 bytes")) != 0;
            }
            _ if *in_summary => {}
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
                attachment(ctx, visit, data, at)?;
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
        Ok(())
    }

    /// The end of reading on an error of the reader: a cut-off file ends
    /// the read with everything before the cut kept; anything else is an
    /// error naming the byte.
    fn stop<E, F>(
        &self,
        error: McapError,
        ctx: &mut WalkCtx,
        engine: &mut Engine,
        visit: &mut F,
        at: &Position,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        let (pos, file_pos, file_len) = (at.pos, at.file_pos, at.file_len);
        match error {
            McapError::UnexpectedEof => {
                // Chunks still in flight are whole and come before the cut.
                engine.drain(ctx, visit)?;
                // Short of the magic, nothing at all is readable.
                let at = if file_pos < mcap::MAGIC.len() as u64 {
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
                        file_pos
                    ),
                });
                Ok(())
            }
            McapError::BadMagic => Err(RecordError::Format {
                path: self.path.clone(),
                offset: if pos == mcap::MAGIC.len() as u64 {
                    0
                } else {
                    pos
                },
                message: "not an MCAP file: bad magic bytes".into(),
            }
            .into()),
            // A record running past the end of the file is one a crash cut
            // off; the writer's chunk in progress even declares u64::MAX
            // until it is closed. Everything before it stands.
            McapError::RecordTooLarge { opcode, len }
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
                Ok(())
            }
            McapError::RecordTooLarge { opcode, len } => Err(RecordError::Format {
                path: self.path.clone(),
                offset: pos,
                message: format!(
                    "record with opcode 0x{opcode:02x} is {len} bytes, over the limit of \
                     {} bytes (ReaderOptions::max_record_bytes)",
                    self.opts.max_record_bytes
                ),
            }
            .into()),
            source => Err(RecordError::Mcap {
                path: self.path.clone(),
                offset: pos,
                source,
            }
            .into()),
        }
    }
}

/// Where the linear read stands in the file.
struct Position {
    /// Offset of the next record: the magic, then opcode + length + body
    /// per record.
    pos: u64,
    /// Where `src` stands (past skipped blocks, so not `bytes_read`).
    file_pos: u64,
    /// The first of the message-index blocks still ahead of `file_pos`.
    next_block: usize,
    in_summary: bool,
    file_len: u64,
}

/// An attachment handed on, or skipped with why (a bad CRC, malformed).
fn attachment<E, F>(ctx: &mut WalkCtx, visit: &mut F, data: &[u8], at: u64) -> Result<(), E>
where
    F: FnMut(Item<'_>) -> Result<(), E>,
{
    match parse_record_checked(op::ATTACHMENT, data) {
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
    Ok(())
}

/// What reading takes from the summary section.
#[derive(Default)]
struct Summary {
    schemas: Vec<(u16, SchemaDef)>,
    channels: Vec<ChannelDef>,
    /// Chunks with message indexes.
    chunk_indexes: Vec<ChunkExtent>,
}

/// A chunk record's place, and its message-index records' (one per channel).
#[derive(Debug)]
struct ChunkExtent {
    start: u64,
    len: u64,
    index_start: u64,
    index_len: u64,
    index_records: u64,
}

/// Message-index blocks smaller than this, or with smaller records on
/// average, are read rather than seeked past: a skip costs a seek and cuts
/// a read short, and checking a block costs a small read per record, so it
/// pays only where it saves a good part of a 256 KiB read (the foreign-style
/// benchmark file's blocks, of one record each, are well above both bounds;
/// see benches/README.md).
const MIN_SKIPPED_BLOCK: u64 = 64 * 1024;
const MIN_SKIPPED_RECORD: u64 = 4 * 1024;

/// Loads schema, channel and chunk-index records from the summary section,
/// if the file has a footer pointing at one.
fn read_summary<R: Read + Seek>(src: &mut R, limit: u64) -> io::Result<Summary> {
    const FOOTER_LEN: u64 = RECORD_PREFIX + 20;
    let magic_len = mcap::MAGIC.len() as u64;
    let file_len = src.seek(SeekFrom::End(0))?;
    let none = Ok(Summary::default());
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
    let mut found = Summary::default();
    let mut rest = &summary[..];
    while let Some((opcode, body, after)) = split_record(rest) {
        rest = after;
        match parse_record_checked(opcode, body) {
            Ok(Record::Schema { header, .. }) => found.schemas.push((
                header.id,
                SchemaDef {
                    name: header.name,
                    encoding: header.encoding,
                },
            )),
            Ok(Record::Channel(c)) => found.channels.push(ChannelDef {
                id: c.id,
                schema_id: c.schema_id,
                topic: c.topic,
                message_encoding: c.message_encoding,
            }),
            Ok(Record::ChunkIndex(c)) if c.message_index_length > 0 => {
                if let Some(&index_start) = c.message_index_offsets.values().min() {
                    found.chunk_indexes.push(ChunkExtent {
                        start: c.chunk_start_offset,
                        len: c.chunk_length,
                        index_start,
                        index_len: c.message_index_length,
                        index_records: c.message_index_offsets.len() as u64,
                    });
                }
            }
            _ => {}
        }
    }
    Ok(found)
}

/// The message-index blocks that the summary's chunk indexes locate and
/// that check out in the file: each right after its chunk, before the next,
/// and made of message-index records that end exactly where it does (one
/// record per channel, so a few small reads a chunk). Anything else in the
/// file is read, so a summary that is wrong costs the skip, never a record.
fn message_index_blocks<R: Read + Seek>(
    src: &mut R,
    mut chunks: Vec<ChunkExtent>,
) -> io::Result<Vec<(u64, u64)>> {
    let mut blocks = Vec::with_capacity(chunks.len());
    let mut after = mcap::MAGIC.len() as u64;
    chunks.sort_by_key(|c| c.start);
    for c in chunks {
        let (Some(from), Some(to)) = (
            c.start.checked_add(c.len),
            c.index_start.checked_add(c.index_len),
        ) else {
            continue;
        };
        if c.start < after
            || c.len < RECORD_PREFIX
            || c.index_start != from
            || c.index_len < MIN_SKIPPED_BLOCK
            || c.index_len / c.index_records.max(1) < MIN_SKIPPED_RECORD
        {
            continue;
        }
        if tiled_by_message_indexes(src, from, to)? {
            blocks.push((from, to));
            after = to;
        }
    }
    Ok(blocks)
}

fn tiled_by_message_indexes<R: Read + Seek>(src: &mut R, from: u64, to: u64) -> io::Result<bool> {
    let mut at = from;
    let mut prefix = [0u8; RECORD_PREFIX as usize];
    while at < to {
        src.seek(SeekFrom::Start(at))?;
        if src.read_exact(&mut prefix).is_err() || prefix[0] != op::MESSAGE_INDEX {
            return Ok(false);
        }
        let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
        match at
            .checked_add(RECORD_PREFIX)
            .and_then(|a| a.checked_add(len))
        {
            Some(next) => at = next,
            None => return Ok(false),
        }
    }
    Ok(at == to)
}
