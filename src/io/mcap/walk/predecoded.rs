//! The compact [`Predecoded`] records a worker splits its chunk into
//! (`prewalk`), with CDR frames decoded, so the calling thread only runs
//! the core. Apart because it runs on the worker, without the channel
//! table, and holds this folder's `unsafe`.
//!
//! `push_streamed` and `prewalk` hold the MCAP code's one `unsafe`:
//! non-temporal stores, see ARCHITECTURE.md.
#![allow(unsafe_code)]

use mcap::records::op;

use super::records::{message_head, split_record};
use crate::core::frame::Frame;
use crate::io::cdr;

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
pub(in crate::io::mcap) struct Predecoded {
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
pub(in crate::io::mcap) fn prewalk(chunk: &[u8], pre: &mut Vec<Predecoded>, foreign: u64) -> bool {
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
