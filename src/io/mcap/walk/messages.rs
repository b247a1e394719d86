//! The walk itself: the records of a decompressed chunk, or the
//! [`Predecoded`] records a worker made of it, each message handed to the
//! visitor by its channel's kind, CDR frames decoded where no worker did.
//! Apart from the channel table because this is the per-message path.

use std::{fmt, path::Path};

use mcap::records::op;

use super::channels::{Chan, ChanKind, WalkCtx};
use super::predecoded::{PRE_SAME_NAME, Predecoded, PredecodedKind};
use super::records::{message_head, split_record};
use crate::core::frame::{Direction, Frame};
use crate::io::cdr;
use crate::io::mcap::RecordError;
use crate::io::mcap::items::{Item, ReadReport};

impl WalkCtx {
    /// Walks the records of one decompressed chunk that starts at file offset `at`.
    pub(in crate::io::mcap) fn walk_chunk<E, F>(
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
    pub(in crate::io::mcap) fn walk<E, F>(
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
    pub(in crate::io::mcap) fn walk_prewalked<E, F>(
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
