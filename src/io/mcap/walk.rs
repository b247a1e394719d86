//! Walking the records inside a decompressed chunk: the channel table,
//! message heads, CDR frames, and the compact [`Predecoded`] records a worker
//! splits its chunk into so the calling thread only runs the core.
//!
//! `push_streamed` and `prewalk` hold the one `unsafe` outside the socket
//! code (`io::can`): non-temporal stores, see ARCHITECTURE.md.
#![allow(unsafe_code)]

use std::{
    fmt,
    path::{Path, PathBuf},
};

use mcap::{
    McapError,
    records::{Record, op},
};

use super::RecordError;
use super::items::{
    ChannelDef, Item, ReadReport, ReaderOptions, SchemaDef, SkipReason, Skipped, SkippedKind,
};
use super::layout::*;
use crate::core::frame::{Direction, Frame};
use crate::io::cdr::{self, FRAME_SCHEMA_NAME};

#[derive(Debug)]
pub(super) enum ChanKind {
    OwnFrame {
        iface: String,
        dir: Direction,
    },
    ForeignFrame {
        fallback_iface: String,
        /// The last `frame_id`, already checked as UTF-8: a recorder names
        /// the same interface in every message, so it is checked once.
        last_id: String,
        /// How the CDR bytes of `last_id`'s message spelled it, when a
        /// [`cdr::RawName`] covers it: a message that spells it the same way
        /// is named by `last_id` without its name being read.
        last_raw: Option<cdr::RawName>,
        /// `last_id` is the name of the last frame message on this channel
        /// (false until one is read, and after one whose name was not UTF-8),
        /// so a frame the worker marked [`PRE_SAME_NAME`] is named by it.
        last_ok: bool,
    },
    Json,
    Other,
}

#[derive(Debug)]
pub(super) struct Chan {
    pub(super) topic: String,
    pub(super) kind: ChanKind,
}

/// `mcap::parse_record` reserves a string's or array's declared length
/// before it reads it, so a damaged length of 4 GB in a 30-byte record
/// allocates 4 GB (found by fuzzing `mcap_read`). Check every length
/// prefix against what the record really holds before handing it over.
pub(super) fn parse_record_checked(opcode: u8, body: &[u8]) -> mcap::McapResult<Record<'_>> {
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

/// One record of a decompressed chunk, as a worker thread found it.
///
/// 32 bytes, packed by hand: it is written on the worker's core and read on
/// the calling thread's, and with two threads the cost of moving it between
/// cores dominated (measured: moving a larger enum of options between cores
/// cost more than the walk it saved; see benches/README.md). For a frame it
/// holds what the core needs; a `frame_id`, needed only on foreign channels,
/// is decoded again there.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub(super) struct Predecoded {
    pub(super) log_time_ns: u64,
    /// The CAN payload, when the message decoded as a frame.
    pub(super) payload: [u8; 8],
    /// CAN identifier, without flag bits.
    pub(super) can_id: u32,
    /// Message data (or definition body) as a byte range of the chunk; for
    /// `Short` and `Overrun`, `end` is the length.
    pub(super) start: u32,
    pub(super) end: u32,
    pub(super) channel_id: u16,
    pub(super) dlc: u8,
    /// [`PredecodedKind`] in bits 0–2, then `is_rtr`, `is_extended`, `is_error`.
    pub(super) bits: u8,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub(super) enum PredecodedKind {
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

pub(super) const PRE_RTR: u8 = 1 << 3;
pub(super) const PRE_EXTENDED: u8 = 1 << 4;
pub(super) const PRE_ERROR: u8 = 1 << 5;
/// On a foreign channel: this frame's `frame_id` is the previous frame's on
/// the same channel in this chunk, so the calling thread names it without
/// reading the message again (its bytes are in the worker's cache).
pub(super) const PRE_SAME_NAME: u8 = 1 << 6;

impl Predecoded {
    const BLANK: Predecoded = Predecoded {
        log_time_ns: 0,
        payload: [0; 8],
        can_id: 0,
        start: 0,
        end: 0,
        channel_id: 0,
        dlc: 0,
        bits: PredecodedKind::Message as u8,
    };

    pub(super) fn kind(&self) -> PredecodedKind {
        match self.bits & 0b111 {
            0 => PredecodedKind::Frame,
            1 => PredecodedKind::Message,
            2 => PredecodedKind::Schema,
            3 => PredecodedKind::Channel,
            4 => PredecodedKind::Short,
            _ => PredecodedKind::Overrun,
        }
    }

    pub(super) fn frame(&self) -> Frame {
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

/// Splits a decompressed chunk into [`Predecoded`] records, decoding CDR frames:
/// the part of walking a chunk that does not need the channel table, so it
/// runs on the worker that decompressed the chunk.
/// `foreign` is [`WalkCtx::foreign_mask`] when the chunk was handed on.
/// Returns false, with nothing kept, for a chunk too large for `u32` ranges
/// (possible only with a raised `max_chunk_uncompressed_bytes`) or with more
/// than one record per 16 bytes: the calling thread walks that one itself.
pub(super) fn prewalk(chunk: &[u8], pre: &mut Vec<Predecoded>, foreign: u64) -> bool {
    let done = prewalk_streamed(chunk, pre, foreign);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE2 is part of x86_64. The fence orders the streamed stores
    // before the chunk (or its buffers, on every path) is handed on.
    unsafe {
        std::arch::x86_64::_mm_sfence();
    }
    done
}

pub(super) fn prewalk_streamed(chunk: &[u8], pre: &mut Vec<Predecoded>, foreign: u64) -> bool {
    pre.clear();
    // The last frame on a foreign channel: its channel and name.
    let mut last_name: Option<(u16, LastName<'_>)> = None;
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
            pre.push(Predecoded {
                end: data.len() as u32,
                bits: PredecodedKind::Overrun as u8,
                ..Predecoded::BLANK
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
                            Ok((f, name)) => Predecoded {
                                log_time_ns,
                                payload: f.data,
                                can_id: f.id,
                                start,
                                end,
                                channel_id,
                                dlc: f.dlc,
                                bits: PredecodedKind::Frame as u8
                                    | if f.is_rtr { PRE_RTR } else { 0 }
                                    | if f.is_extended { PRE_EXTENDED } else { 0 }
                                    | if f.is_error { PRE_ERROR } else { 0 }
                                    | if channel_id < 64 && (foreign >> channel_id) & 1 != 0 {
                                        repeats_name(&mut last_name, channel_id, msg, name)
                                    } else {
                                        0
                                    },
                            },
                            Err(_) => Predecoded {
                                log_time_ns,
                                start,
                                end,
                                channel_id,
                                ..Predecoded::BLANK
                            },
                        }
                    }
                    None => Predecoded {
                        end: body.len() as u32,
                        bits: PredecodedKind::Short as u8,
                        ..Predecoded::BLANK
                    },
                },
            ),
            op::SCHEMA | op::CHANNEL => pre.push(Predecoded {
                start: offset(body),
                end: offset(body) + body.len() as u32,
                bits: if opcode == op::SCHEMA {
                    PredecodedKind::Schema
                } else {
                    PredecodedKind::Channel
                } as u8,
                ..Predecoded::BLANK
            }),
            _ => {}
        }
    }
    true
}

/// The name of the previous frame message on a foreign channel in a chunk,
/// as [`repeats_name`] keeps it: as spelled, or as bytes where a
/// [`cdr::RawName`] does not cover it.
#[derive(Clone, Copy)]
enum LastName<'a> {
    Spelled(cdr::RawName),
    Bytes(&'a [u8]),
}

/// [`PRE_SAME_NAME`] when message `msg`, whose `frame_id` is `name`, names
/// what `last` did on `channel_id`; `last` then becomes this frame's. A name
/// spelled differently for the same `frame_id` is not marked, and the reader
/// then reads it.
#[inline(always)]
fn repeats_name<'a>(
    last: &mut Option<(u16, LastName<'a>)>,
    channel_id: u16,
    msg: &'a [u8],
    name: &'a [u8],
) -> u8 {
    if let Some((c, LastName::Spelled(r))) = last
        && *c == channel_id
        && r.spells(msg)
    {
        return PRE_SAME_NAME;
    }
    let same = matches!(*last, Some((c, LastName::Bytes(n))) if c == channel_id && n == name);
    *last = Some((
        channel_id,
        cdr::RawName::of(msg).map_or(LastName::Bytes(name), LastName::Spelled),
    ));
    if same { PRE_SAME_NAME } else { 0 }
}

/// Appends `p` with non-temporal stores: the calling thread reads these on
/// another core, and ordinary stores would first pull each line back from
/// that core's cache (measured: with ordinary stores the split cost far more
/// on the worker than on one core; see benches/README.md).
#[inline(always)]
pub(super) fn push_streamed(pre: &mut Vec<Predecoded>, p: Predecoded) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_stream_si128};
        if pre.len() == pre.capacity() {
            pre.reserve(4096);
        }
        // SAFETY: there is room for one more element; `Predecoded` is 32 bytes,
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

const _: () = assert!(std::mem::size_of::<Predecoded>() == 32);

/// Splits `opcode, u64 length, body` off the front of `buf`.
#[inline]
pub(super) fn split_record(buf: &[u8]) -> Option<(u8, &[u8], &[u8])> {
    let (prefix, rest) = buf.split_first_chunk::<9>()?;
    let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
    let len = usize::try_from(len).ok().filter(|&l| l <= rest.len())?;
    let (body, after) = rest.split_at(len);
    Some((prefix[0], body, after))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum ChunkCodec {
    None,
    Zstd,
    Lz4,
}

/// A chunk record's header fields plus its compressed bytes.
pub(super) struct RawChunk<'a> {
    pub(super) at: u64,
    pub(super) codec: ChunkCodec,
    pub(super) uncompressed_size: usize,
    pub(super) crc: u32,
    pub(super) records: &'a [u8],
}

/// Parses a chunk record body. A chunk whose header does not add up is
/// skipped (`Ok(None)`); the record length around it is still good, so
/// reading can go on.
pub(super) fn parse_chunk<'a>(
    ctx: &mut WalkCtx,
    at: u64,
    body: &'a [u8],
    opts: &ReaderOptions,
) -> Result<Option<RawChunk<'a>>, RecordError> {
    pub(super) fn skip<'b>(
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
        b"" => ChunkCodec::None,
        b"zstd" => ChunkCodec::Zstd,
        b"lz4" => ChunkCodec::Lz4,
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

/// Channel table and report, shared by every way of reading.
pub(super) struct WalkCtx {
    pub(super) path: PathBuf,
    pub(super) schemas: Vec<Option<SchemaDef>>,
    /// Indexed by channel id: one bounds-checked load per message.
    pub(super) channels: Vec<Option<Chan>>,
    pub(super) report: ReadReport,
    pub(super) last_log_time: Option<u64>,
}

impl WalkCtx {
    pub(super) fn new(path: PathBuf) -> Self {
        Self {
            path,
            schemas: Vec::new(),
            channels: Vec::new(),
            report: ReadReport::default(),
            last_log_time: None,
        }
    }

    /// Bit `i` set when channel `i` (< 64) is a foreign frame channel: the
    /// workers mark its frames whose `frame_id` repeats the previous one's.
    /// Taken once per chunk handed on, from the channels defined so far.
    pub(super) fn foreign_mask(&self) -> u64 {
        self.channels
            .iter()
            .take(64)
            .enumerate()
            .filter(|(_, c)| {
                matches!(
                    c,
                    Some(Chan {
                        kind: ChanKind::ForeignFrame { .. },
                        ..
                    })
                )
            })
            .fold(0, |m, (i, _)| m | 1 << i)
    }

    pub(super) fn problem(&mut self, what: String) {
        if self.report.first_problem.is_none() {
            self.report.first_problem = Some(format!("{}: {what}", self.path.display()));
        }
    }

    pub(super) fn skip_chunk(&mut self, at: u64, reason: SkipReason) {
        self.report.skipped.push(Skipped {
            kind: SkippedKind::Chunk,
            at_byte: at,
            reason,
        });
    }

    pub(super) fn define_schema(&mut self, id: u16, def: SchemaDef) {
        let i = usize::from(id);
        if self.schemas.len() <= i {
            self.schemas.resize(i + 1, None);
        }
        self.schemas[i] = Some(def);
    }

    pub(super) fn define_channel(&mut self, c: ChannelDef) {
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
                    last_id: String::new(),
                    last_raw: None,
                    last_ok: false,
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

    pub(super) fn definition(&mut self, opcode: u8, body: &[u8], at: u64) {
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
    pub(super) fn walk_chunk<E, F>(
        &mut self,
        mut data: &[u8],
        at: u64,
        visit: &mut F,
    ) -> Result<(), E>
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
    pub(super) fn walk<E, F>(
        &mut self,
        body: &[u8],
        opcode: u8,
        at: u64,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        debug_assert_eq!(opcode, op::MESSAGE);
        match message_head(body) {
            Some((channel_id, log_time, data)) => {
                self.message(channel_id, log_time, || data, None, false, at, visit)
            }
            None => {
                self.short_message(body.len(), at);
                Ok(())
            }
        }
    }

    pub(super) fn short_message(&mut self, len: usize, at: u64) {
        self.report.malformed_messages += 1;
        self.problem(format!(
            "message of {len} bytes in record at byte {at} is shorter than its header"
        ));
    }

    pub(super) fn overrun(&mut self, left: usize, at: u64) {
        // The CRC matched (or was absent), so this is the writer's bug;
        // what was walked so far stands.
        self.report.malformed_messages += 1;
        self.problem(format!(
            "chunk at byte {at}: record overruns the chunk with {left} bytes left"
        ));
    }

    /// Walks a chunk a worker has already split into [`Predecoded`] records.
    pub(super) fn walk_prewalked<E, F>(
        &mut self,
        data: &[u8],
        pre: &[Predecoded],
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
                PredecodedKind::Frame => {
                    let frame = p.frame();
                    let same_name = p.bits & PRE_SAME_NAME != 0;
                    // The range is sliced only where it is read: an own
                    // channel's decoded frame never looks at its bytes.
                    self.message(
                        p.channel_id,
                        p.log_time_ns,
                        range,
                        Some(frame),
                        same_name,
                        at,
                        visit,
                    )?;
                }
                PredecodedKind::Message => {
                    self.message(p.channel_id, p.log_time_ns, range, None, false, at, visit)?;
                }
                PredecodedKind::Schema => self.definition(op::SCHEMA, range(), at),
                PredecodedKind::Channel => self.definition(op::CHANNEL, range(), at),
                PredecodedKind::Short => self.short_message(p.end as usize, at),
                PredecodedKind::Overrun => self.overrun(p.end as usize, at),
            }
        }
        Ok(())
    }

    /// One message's data on its channel. `decoded` is the CDR frame a
    /// worker already decoded from `data`, if it could; without it a frame
    /// channel decodes here (and reports why not). A foreign channel reads
    /// only the `frame_id` that names its interface from a decoded frame's
    /// message (the same bytes a decode gives, see [`cdr::frame_id`]), and
    /// not even that when the worker found it `same_name` as the last one.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn message<'d, E, F>(
        &mut self,
        channel_id: u16,
        log_time: u64,
        data: impl Fn() -> &'d [u8],
        decoded: Option<Frame>,
        same_name: bool,
        at: u64,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        let report = &mut self.report;
        let Some(Some(Chan { topic, kind })) = self.channels.get_mut(usize::from(channel_id))
        else {
            unknown_channel(report, &self.path, channel_id, at);
            return Ok(());
        };
        self.last_log_time = Some(self.last_log_time.map_or(log_time, |t| t.max(log_time)));
        let bad = |report: &mut ReadReport, e: &dyn fmt::Display| {
            malformed(report, &self.path, topic, at, e);
        };
        match kind {
            ChanKind::OwnFrame { iface, dir } => {
                // A match, not `map_or_else`: release builds did not inline
                // that, and the decode with it (counted under cachegrind; see
                // benches/README.md).
                let got = match decoded {
                    Some(frame) => Ok(frame),
                    None => cdr::decode_frame(data()).map(|(f, _)| f),
                };
                match got {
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
            ChanKind::ForeignFrame {
                fallback_iface,
                last_id,
                last_raw,
                last_ok,
            } => {
                let got = match decoded {
                    Some(frame) if same_name && *last_ok => Ok((frame, None)),
                    _ => {
                        let data = data();
                        // `last_raw` changes only with `last_id` (a bad name
                        // leaves both), so it needs no `last_ok`.
                        if last_raw.as_ref().is_some_and(|r| r.spells(data)) {
                            match decoded {
                                Some(f) => Ok((f, None)),
                                None => cdr::decode_frame(data).map(|(f, _)| (f, None)),
                            }
                        } else {
                            match decoded.and_then(|f| Some((f, cdr::frame_id(data)?))) {
                                Some((f, name)) => Ok((f, Some((data, name)))),
                                None => {
                                    cdr::decode_frame(data).map(|(f, name)| (f, Some((data, name))))
                                }
                            }
                        }
                    }
                };
                match got {
                    Ok((mut frame, name)) => {
                        if let Some((data, frame_id)) = name {
                            if frame_id != last_id.as_bytes() {
                                match std::str::from_utf8(frame_id) {
                                    Ok(id) => {
                                        last_id.clear();
                                        last_id.push_str(id);
                                    }
                                    Err(e) => {
                                        *last_ok = false;
                                        bad(report, &format!("frame_id is not UTF-8: {e}"));
                                        return Ok(());
                                    }
                                }
                            }
                            *last_ok = true;
                            *last_raw = cdr::RawName::of(data);
                        }
                        frame.timestamp_ns = log_time;
                        report.frames += 1;
                        let iface = if last_id.is_empty() {
                            fallback_iface.as_str()
                        } else {
                            last_id.as_str()
                        };
                        visit(Item::Frame {
                            iface,
                            dir: Direction::Rx,
                            frame,
                        })?;
                    }
                    Err(e) => bad(report, &e),
                }
            }
            ChanKind::Json => {
                report.json_messages += 1;
                visit(Item::Json {
                    topic,
                    log_time_ns: log_time,
                    data: data(),
                })?;
            }
            ChanKind::Other => {
                report.other_messages += 1;
                visit(Item::Other {
                    topic,
                    log_time_ns: log_time,
                })?;
            }
        }
        Ok(())
    }
}

/// Off the per-message path: a message on a channel no record defined.
#[cold]
#[inline(never)]
fn unknown_channel(report: &mut ReadReport, path: &Path, channel_id: u16, at: u64) {
    report.unknown_channel_messages += 1;
    if report.first_problem.is_none() {
        report.first_problem = Some(format!(
            "{}: message on unknown channel {channel_id} in record at byte {at}",
            path.display()
        ));
    }
}

/// Off the per-message path: a message whose data does not read.
#[cold]
#[inline(never)]
fn malformed(report: &mut ReadReport, path: &Path, topic: &str, at: u64, e: &dyn fmt::Display) {
    report.malformed_messages += 1;
    if report.first_problem.is_none() {
        report.first_problem = Some(format!(
            "{}: message on {topic} in record at byte {at}: {e}",
            path.display()
        ));
    }
}

/// `/can/<iface>/rx|tx` → (iface, dir). Split from the right so that an
/// interface name with a `/` in it still keeps its direction.
pub(super) fn parse_can_topic(topic: &str) -> Option<(&str, Direction)> {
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
