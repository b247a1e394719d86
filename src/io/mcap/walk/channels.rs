//! The channel table and report every way of reading shares ([`WalkCtx`]):
//! schemas and channels as their records define them, each channel's kind
//! (own frames, foreign frames, JSON, other) and the problems met. Apart
//! because it is the central type: the walk (`messages`) and the chunk
//! header (`chunk`) take it, and it imports only the record format.

use std::path::PathBuf;

use mcap::records::Record;

use super::records::parse_record_checked;
use crate::core::frame::Direction;
use crate::io::cdr::{self, FRAME_SCHEMA_NAME};
use crate::io::mcap::items::{ChannelDef, ReadReport, SchemaDef, SkipReason, Skipped, SkippedKind};
use crate::io::mcap::layout::*;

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

/// Channel table and report, shared by every way of reading.
pub(in crate::io::mcap) struct WalkCtx {
    pub(super) path: PathBuf,
    pub(super) schemas: Vec<Option<SchemaDef>>,
    /// Indexed by channel id: one bounds-checked load per message.
    pub(super) channels: Vec<Option<Chan>>,
    pub(in crate::io::mcap) report: ReadReport,
    pub(in crate::io::mcap) last_log_time: Option<u64>,
}

impl WalkCtx {
    pub(in crate::io::mcap) fn new(path: PathBuf) -> Self {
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
    pub(in crate::io::mcap) fn foreign_mask(&self) -> u64 {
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

    pub(in crate::io::mcap) fn problem(&mut self, what: String) {
        if self.report.first_problem.is_none() {
            self.report.first_problem = Some(format!("{}: {what}", self.path.display()));
        }
    }

    pub(in crate::io::mcap) fn skip_chunk(&mut self, at: u64, reason: SkipReason) {
        self.report.skipped.push(Skipped {
            kind: SkippedKind::Chunk,
            at_byte: at,
            reason,
        });
    }

    pub(in crate::io::mcap) fn define_schema(&mut self, id: u16, def: SchemaDef) {
        let i = usize::from(id);
        if self.schemas.len() <= i {
            self.schemas.resize(i + 1, None);
        }
        self.schemas[i] = Some(def);
    }

    pub(in crate::io::mcap) fn define_channel(&mut self, c: ChannelDef) {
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

    pub(in crate::io::mcap) fn definition(&mut self, opcode: u8, body: &[u8], at: u64) {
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
