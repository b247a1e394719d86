//! `can_msgs/msg/Frame` (ROS 2) in CDR, as ROS 2 socketcan drivers publish it.
//!
//! Layout after the 4-byte encapsulation header; offsets are relative to the
//! byte after that header, which is where CDR alignment is counted from:
//!
//! ```text
//!  0  int32  header.stamp.sec
//!  4  uint32 header.stamp.nanosec
//!  8  uint32 frame_id length L (bytes + NUL)
//! 12  L bytes frame_id, NUL-terminated
//!  a  uint32 id          a = align4(12 + L), so it moves with frame_id
//! a+4 bool is_rtr, bool is_extended, bool is_error, uint8 dlc
//! a+8 uint8[8] data
//! ```

use thiserror::Error;

use crate::core::frame::Frame;
use crate::math::units::NS_PER_S_U64;

/// Schema name as ROS 2 tools and Foxglove look it up.
pub const FRAME_SCHEMA_NAME: &str = "can_msgs/msg/Frame";

/// Complete `ros2msg` definition: the top-level type first, then every
/// dependency behind a line of 80 `=` and a `MSG: pkg/Type` line, which is how
/// rosbag2 writes it. `builtin_interfaces/Time` is spelled out even though
/// some decoders know it, because not all of them do.
pub const FRAME_SCHEMA_TEXT: &str = "\
std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

/// Encapsulation header for plain CDR, little-endian, no options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

const HEADER_LEN: usize = 4;
/// id, three bools, dlc, data[8]: fixed size, 4-aligned.
const TAIL_LEN: usize = 16;
/// Stamp and frame_id length: the part before the first variable-length field.
const FIXED_HEAD_LEN: usize = HEADER_LEN + 12;

/// Why a CDR message is not a `can_msgs/msg/Frame` chainrig reads.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    /// The message ends before a field.
    #[error(
        "CDR can_msgs/msg/Frame: expected {what} at byte {offset}, \
         but the message is {len} bytes (needs {need})"
    )]
    Truncated {
        /// The field expected.
        what: &'static str,
        /// Its byte offset.
        offset: usize,
        /// Bytes the message needs to hold it.
        need: usize,
        /// Bytes the message has.
        len: usize,
    },
    /// An encapsulation other than plain CDR, little- or big-endian.
    #[error(
        "CDR can_msgs/msg/Frame: encapsulation kind 0x{kind:04x} at byte 0; \
         expected CDR_LE (0x0001) or CDR_BE (0x0000)"
    )]
    BadEncapsulation {
        /// The encapsulation kind as read.
        kind: u16,
    },
    /// A DLC over 8 (CAN FD or garbage).
    #[error("CDR can_msgs/msg/Frame: dlc {dlc} at byte {offset}; expected 0..=8 (classic CAN)")]
    BadDlc {
        /// The DLC as read.
        dlc: u8,
        /// Its byte offset.
        offset: usize,
    },
}

#[inline]
const fn align4(n: usize) -> usize {
    (n + 3) & !3
}

/// Encoded size of a frame whose `frame_id` has `frame_id_len` bytes.
#[inline]
pub const fn encoded_len(frame_id_len: usize) -> usize {
    HEADER_LEN + align4(12 + frame_id_len + 1) + TAIL_LEN
}

/// Appends one CDR_LE message to `out`.
///
/// `header.stamp` is taken from `frame.timestamp_ns`. `sec` is stored as the
/// low 32 bits of the seconds count: identical to ROS's int32 until 2038 and,
/// read back as unsigned like [`decode_frame`] does, correct until 2106.
pub fn encode_frame(frame: &Frame, frame_id: &str, out: &mut Vec<u8>) {
    let id_bytes = frame_id.as_bytes();
    let str_end = 12 + id_bytes.len() + 1;
    let pad = align4(str_end) - str_end;
    out.reserve(encoded_len(id_bytes.len()));

    let sec = (frame.timestamp_ns / NS_PER_S_U64) as u32;
    let nanosec = (frame.timestamp_ns % NS_PER_S_U64) as u32;
    let mut head = [0u8; FIXED_HEAD_LEN];
    head[..4].copy_from_slice(&CDR_LE_HEADER);
    head[4..8].copy_from_slice(&sec.to_le_bytes());
    head[8..12].copy_from_slice(&nanosec.to_le_bytes());
    head[12..16].copy_from_slice(&((id_bytes.len() + 1) as u32).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(id_bytes);
    out.extend_from_slice(&[0u8; 4][..1 + pad]);

    let mut tail = [0u8; TAIL_LEN];
    tail[..4].copy_from_slice(&frame.id.to_le_bytes());
    tail[4] = frame.is_rtr as u8;
    tail[5] = frame.is_extended as u8;
    tail[6] = frame.is_error as u8;
    tail[7] = frame.dlc;
    tail[8..].copy_from_slice(&frame.data);
    out.extend_from_slice(&tail);
}

/// Decodes one message without allocating.
///
/// Returns the frame with `timestamp_ns` from `header.stamp` (readers of MCAP
/// usually overwrite it with the record's `log_time`) and the `frame_id`
/// bytes without their NUL. Bytes after `data` are ignored, as CDR allows.
#[inline(always)]
pub fn decode_frame(buf: &[u8]) -> Result<(Frame, &[u8]), CdrError> {
    let Some(head) = buf.first_chunk::<FIXED_HEAD_LEN>() else {
        return Err(CdrError::Truncated {
            what: "encapsulation header, header.stamp and frame_id length",
            offset: 0,
            need: FIXED_HEAD_LEN,
            len: buf.len(),
        });
    };
    match [head[0], head[1]] {
        [0x00, 0x01] => decode_body::<true>(buf, head),
        [0x00, 0x00] => decode_body::<false>(buf, head),
        [a, b] => Err(CdrError::BadEncapsulation {
            kind: u16::from_be_bytes([a, b]),
        }),
    }
}

/// A foreign frame message's `frame_id` as its CDR bytes spell it: the
/// encapsulation, the string's length field, and the string's first 8
/// bytes (its NUL included) masked to that length. Two messages that spell
/// it alike have the same `frame_id`; the MCAP reader and its workers tell that
/// with two compares instead of reading the name (reading it, stripping
/// its NUL and comparing was a good part of the one-thread foreign-style
/// walk's instructions under cachegrind; see benches/README.md).
/// Little-endian names of up to 8 bytes with their NUL, such as a recorder's
/// "can0"; anything else is compared as bytes.
#[derive(Clone, Copy, Debug)]
pub struct RawName {
    head: u64,
    word: u64,
    mask: u64,
}

impl RawName {
    /// The encapsulation and length field (bytes 0..2 and 12..16), and the
    /// 8 bytes from the string's start (16..24). Every whole frame message
    /// has them: its 16-byte tail follows the string.
    #[inline(always)]
    fn head_and_word(data: &[u8]) -> Option<(u64, u64)> {
        let b = data.first_chunk::<{ FIXED_HEAD_LEN + 8 }>()?;
        let str_len = *b[FIXED_HEAD_LEN - 4..]
            .first_chunk::<4>()
            .expect("24 bytes");
        let head = u64::from(u16::from_le_bytes([b[0], b[1]]))
            | u64::from(u32::from_le_bytes(str_len)) << 16;
        let word = u64::from_le_bytes(*b[FIXED_HEAD_LEN..].first_chunk::<8>().expect("24 bytes"));
        Some((head, word))
    }

    /// The spelling of `data`'s `frame_id`; None for a message that is not
    /// little-endian or whose name is longer than 7 bytes.
    pub fn of(data: &[u8]) -> Option<RawName> {
        let (head, word) = Self::head_and_word(data)?;
        // Little-endian only: the length field is read as such.
        if data[..2] != CDR_LE_HEADER[..2] {
            return None;
        }
        let len = head >> 16;
        let mask = match len {
            8 => u64::MAX,
            0..8 => (1u64 << (8 * len)) - 1,
            _ => return None,
        };
        Some(RawName {
            head,
            word: word & mask,
            mask,
        })
    }

    /// Whether `data`'s `frame_id` is spelled as this one's (the same name).
    #[inline(always)]
    pub fn spells(&self, data: &[u8]) -> bool {
        Self::head_and_word(data).is_some_and(|(h, w)| h == self.head && w & self.mask == self.word)
    }
}

/// The `frame_id` bytes (without their NUL) of a message, as
/// [`decode_frame`] returns them, without decoding the rest: for a reader
/// that has the frame already (decoded on another thread) and needs only
/// the name. For a message `decode_frame` accepts it gives exactly its
/// `frame_id`; `None` where the length or the byte order does not read.
#[inline]
pub fn frame_id(buf: &[u8]) -> Option<&[u8]> {
    let head = buf.first_chunk::<FIXED_HEAD_LEN>()?;
    let w = [head[12], head[13], head[14], head[15]];
    let str_len = match [head[0], head[1]] {
        [0x00, 0x01] => u32::from_le_bytes(w),
        [0x00, 0x00] => u32::from_be_bytes(w),
        _ => return None,
    } as usize;
    let mut id = buf.get(FIXED_HEAD_LEN..FIXED_HEAD_LEN.checked_add(str_len)?)?;
    if let [rest @ .., 0] = id {
        id = rest;
    }
    Some(id)
}

// Monomorphised per byte order so the hot little-endian path has no
// per-field branch.
#[inline(always)]
fn decode_body<'a, const LE: bool>(
    buf: &'a [u8],
    head: &[u8; FIXED_HEAD_LEN],
) -> Result<(Frame, &'a [u8]), CdrError> {
    let u32_at = |b: &[u8], at: usize| {
        let w = [b[at], b[at + 1], b[at + 2], b[at + 3]];
        if LE {
            u32::from_le_bytes(w)
        } else {
            u32::from_be_bytes(w)
        }
    };
    let sec = u32_at(head, 4);
    let nanosec = u32_at(head, 8);
    let str_len = u32_at(head, 12) as usize;

    let tail_at = HEADER_LEN + align4(12 + str_len);
    let Some(tail) = buf
        .get(tail_at..)
        .and_then(|rest| rest.first_chunk::<TAIL_LEN>())
    else {
        return Err(CdrError::Truncated {
            what: "id, flags, dlc and data (16 bytes after frame_id)",
            offset: tail_at,
            need: tail_at + TAIL_LEN,
            len: buf.len(),
        });
    };
    let dlc = tail[7];
    if dlc > 8 {
        return Err(CdrError::BadDlc {
            dlc,
            offset: tail_at + 7,
        });
    }
    // tail_at >= FIXED_HEAD_LEN + str_len, and tail exists, so this is in range.
    let mut frame_id = &buf[FIXED_HEAD_LEN..FIXED_HEAD_LEN + str_len];
    if let [rest @ .., 0] = frame_id {
        frame_id = rest;
    }
    let frame = Frame {
        timestamp_ns: u64::from(sec) * NS_PER_S_U64 + u64::from(nanosec),
        id: u32_at(tail, 0),
        is_rtr: tail[4] != 0,
        is_extended: tail[5] != 0,
        is_error: tail[6] != 0,
        dlc,
        data: *tail[8..].first_chunk::<8>().expect("tail is 16 bytes"),
    };
    Ok((frame, frame_id))
}
