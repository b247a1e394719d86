//! The can-utils `candump -l` log format: `(seconds.micros) iface id#data`.
//!
//! `(1767225600.000125) can0 101#C01DFEFFC8020000` is a standard data frame,
//! `18FEF100#…` (eight hex digits) an extended one, `101#R` a remote
//! request, `101#R4` one with a DLC, and an ID with the CAN_ERR_FLAG
//! (0x20000000) an error frame. CAN FD (`##`) is not classic CAN and is
//! refused with the line number.

use std::fmt::Write as _;

use crate::core::frame::{CAN_ERR_FLAG, Frame};
use crate::math::units::{NS_PER_S_U64, NS_PER_US_U64};

/// A log line that is not a classic CAN frame as candump writes it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}; expected `(seconds.micros) iface id#hexdata`")]
pub struct CandumpError {
    /// The log's name.
    pub file: String,
    /// 1-based line number.
    pub line: usize,
    /// What is wrong with the line.
    pub message: String,
}

/// One parsed log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLine<'a> {
    /// The interface the frame was logged on.
    pub iface: &'a str,
    /// The frame, timestamped from the line's seconds.micros.
    pub frame: Frame,
}

/// Parse one line; `Ok(None)` for blank lines and `#` comments.
pub fn parse_line<'a>(
    text: &'a str,
    file: &str,
    line: usize,
) -> Result<Option<LogLine<'a>>, CandumpError> {
    let err = |message: String| CandumpError {
        file: file.to_string(),
        line,
        message,
    };
    let t = text.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let rest = t
        .strip_prefix('(')
        .ok_or_else(|| err("no `(timestamp)` at the start".into()))?;
    let (stamp, rest) = rest
        .split_once(')')
        .ok_or_else(|| err("no `)` after the timestamp".into()))?;
    let timestamp_ns = parse_stamp(stamp)
        .ok_or_else(|| err(format!("timestamp `{stamp}` is not seconds.micros")))?;
    let mut parts = rest.split_whitespace();
    let iface = parts
        .next()
        .ok_or_else(|| err("no interface name".into()))?;
    let body = parts.next().ok_or_else(|| err("no `id#data`".into()))?;
    if let Some(extra) = parts.next() {
        // candump -l may append a direction flag (R/T) in newer versions; anything else is suspect.
        if !matches!(extra, "R" | "T") {
            return Err(err(format!("unexpected `{extra}` after the frame")));
        }
    }
    let (id_text, data_text) = body
        .split_once('#')
        .ok_or_else(|| err(format!("`{body}` has no `#`")))?;
    if data_text.starts_with('#') {
        return Err(err(
            "CAN FD frame (`##`): chainrig records classic CAN only".into(),
        ));
    }
    let raw = u32::from_str_radix(id_text, 16)
        .map_err(|_| err(format!("CAN id `{id_text}` is not hex")))?;
    let (is_extended, id) = match id_text.len() {
        3 => (false, raw),
        8 => (true, raw & 0x1FFF_FFFF),
        n => {
            return Err(err(format!(
                "CAN id `{id_text}` has {n} digits; expected 3 (standard) or 8 (extended)"
            )));
        }
    };
    if !is_extended && id > 0x7FF {
        return Err(err(format!("standard CAN id 0x{id:X} exceeds 0x7FF")));
    }
    let is_error = is_extended && raw & CAN_ERR_FLAG != 0;
    let mut frame = Frame {
        timestamp_ns,
        id: if is_error {
            raw & 0x1FFF_FFFF & !CAN_ERR_FLAG
        } else {
            id
        },
        is_extended: is_extended && !is_error,
        is_rtr: false,
        is_error,
        dlc: 0,
        data: [0; 8],
    };
    if let Some(dlc) = data_text
        .strip_prefix('R')
        .or_else(|| data_text.strip_prefix('r'))
    {
        frame.is_rtr = true;
        frame.dlc = if dlc.is_empty() {
            0
        } else {
            dlc.parse::<u8>()
                .ok()
                .filter(|d| *d <= 8)
                .ok_or_else(|| err(format!("remote DLC `{dlc}` is not 0..8")))?
        };
        return Ok(Some(LogLine { iface, frame }));
    }
    let hex = data_text.replace('.', "");
    if hex.len() % 2 != 0 || hex.len() > 16 {
        return Err(err(format!(
            "data `{data_text}` is not 0..8 whole bytes of hex"
        )));
    }
    for (i, b) in hex.as_bytes().chunks(2).enumerate() {
        let s = std::str::from_utf8(b).map_err(|_| err("data is not ASCII hex".into()))?;
        frame.data[i] =
            u8::from_str_radix(s, 16).map_err(|_| err(format!("data byte `{s}` is not hex")))?;
    }
    frame.dlc = (hex.len() / 2) as u8;
    Ok(Some(LogLine { iface, frame }))
}

fn parse_stamp(s: &str) -> Option<u64> {
    let (sec, frac) = s.split_once('.')?;
    if sec.is_empty()
        || frac.is_empty()
        || frac.len() > 9
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let sec: u64 = sec.parse().ok()?;
    let frac_ns: u64 = frac.parse::<u64>().ok()? * 10u64.pow(9 - frac.len() as u32);
    sec.checked_mul(NS_PER_S_U64)?.checked_add(frac_ns)
}

/// Append one frame as a `candump -l` line. candump's resolution is a
/// microsecond: sub-microsecond parts are cut, as candump itself does.
pub fn write_line(out: &mut String, iface: &str, f: &Frame) {
    let _ = write!(
        out,
        "({}.{:06}) {iface} ",
        f.timestamp_ns / NS_PER_S_U64,
        (f.timestamp_ns % NS_PER_S_U64) / NS_PER_US_U64
    );
    if f.is_error {
        let _ = write!(out, "{:08X}#", f.id | CAN_ERR_FLAG);
    } else if f.is_extended {
        let _ = write!(out, "{:08X}#", f.id);
    } else {
        let _ = write!(out, "{:03X}#", f.id);
    }
    if f.is_rtr {
        out.push('R');
        if f.dlc > 0 {
            let _ = write!(out, "{}", f.dlc);
        }
    } else {
        for b in &f.data[..f.dlc.min(8) as usize] {
            let _ = write!(out, "{b:02X}");
        }
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_candump_writes() {
        let l = parse_line("(1767225600.000125) can0 101#C01DFEFFC8020000", "a.log", 1)
            .unwrap()
            .unwrap();
        assert_eq!(l.iface, "can0");
        assert_eq!(l.frame.timestamp_ns, 1_767_225_600_000_125_000);
        assert_eq!(
            (l.frame.id, l.frame.dlc, l.frame.is_extended),
            (0x101, 8, false)
        );
        assert_eq!(l.frame.data, [0xC0, 0x1D, 0xFE, 0xFF, 0xC8, 0x02, 0, 0]);
        let e = parse_line("(1.5) vcan1 18FEF100#0102", "a.log", 2)
            .unwrap()
            .unwrap();
        assert_eq!(
            (e.frame.id, e.frame.is_extended, e.frame.dlc),
            (0x18FE_F100, true, 2)
        );
        assert_eq!(e.frame.timestamp_ns, 1_500_000_000);
        let r = parse_line("(2.000001) can0 123#R4", "a.log", 3)
            .unwrap()
            .unwrap();
        assert!(r.frame.is_rtr && r.frame.dlc == 4);
        let er = parse_line("(3.0) can0 20000004#0004000000000000", "a.log", 4)
            .unwrap()
            .unwrap();
        assert!(er.frame.is_error && !er.frame.is_extended && er.frame.id == 4);
        assert_eq!(parse_line("  # comment", "a.log", 5).unwrap(), None);
    }

    #[test]
    fn round_trips_through_write_line() {
        for text in [
            "(1767225600.000125) can0 101#C01DFEFFC8020000",
            "(1.500000) vcan1 18FEF100#0102",
            "(2.000001) can0 123#R4",
            "(2.000002) can0 123#R",
            "(3.000000) can0 20000004#0004000000000000",
            "(4.000000) can0 7FF#",
        ] {
            let l = parse_line(text, "a.log", 1).unwrap().unwrap();
            let mut s = String::new();
            write_line(&mut s, l.iface, &l.frame);
            assert_eq!(s.trim_end(), text);
        }
    }

    #[test]
    fn bad_lines_name_file_line_and_problem() {
        let cases = [
            ("1.0 can0 101#00", "no `(timestamp)`"),
            ("(1.0 can0 101#00", "no `)`"),
            ("(x.y) can0 101#00", "timestamp `x.y`"),
            ("(1.0) can0", "no `id#data`"),
            ("(1.0) can0 101-00", "has no `#`"),
            ("(1.0) can0 101##100", "CAN FD"),
            ("(1.0) can0 1G1#00", "not hex"),
            ("(1.0) can0 1011#00", "has 4 digits"),
            ("(1.0) can0 101#0", "whole bytes"),
            ("(1.0) can0 101#000000000000000000", "whole bytes"),
            ("(1.0) can0 101#R9", "remote DLC"),
            ("(1.0) can0 801#00", "exceeds 0x7FF"),
            ("(1.0) can0 101#00 extra", "unexpected `extra`"),
        ];
        for (line, want) in cases {
            let e = parse_line(line, "dump.log", 7).unwrap_err().to_string();
            assert!(e.starts_with("dump.log:7: "), "{e}");
            assert!(e.contains(want), "{line}: {e} lacks {want}");
        }
    }
}

/// File-level import and export (the IO edge of this format).
pub mod files {
    use std::io::{BufRead, BufReader, BufWriter, Write};
    use std::path::Path;

    use super::{CandumpError, parse_line, write_line};
    use crate::config::LoadedConfig;
    use crate::core::frame::Direction;
    use crate::io::mcap::{Item, RecordError, RecordingReader, RecordingWriter, WriterOptions};
    use crate::math::units::NS_PER_US_U64;

    /// Why a candump log could not be imported or a recording exported.
    #[derive(Debug, thiserror::Error)]
    pub enum InterchangeError {
        /// A log line that is not a frame.
        #[error(transparent)]
        Line(#[from] CandumpError),
        /// The recording could not be read or written.
        #[error(transparent)]
        Record(#[from] RecordError),
        /// The log could not be read or written.
        #[error("{file}: {source}")]
        Io {
            /// The log's path.
            file: String,
            /// The IO error.
            #[source]
            source: std::io::Error,
        },
        /// The log's timestamps go back in time.
        #[error(
            "{file}:{line}: timestamp goes back by {back_us} µs; candump logs are in time order"
        )]
        Backwards {
            /// The log's path.
            file: String,
            /// 1-based line where time went back.
            line: usize,
            /// By how much, µs.
            back_us: u64,
        },
    }

    /// candump log → chainrig recording with the config, DBC and calibration
    /// attached. Returns the number of frames.
    pub fn import(log: &Path, loaded: &LoadedConfig, out: &Path) -> Result<u64, InterchangeError> {
        let name = log.display().to_string();
        let io = |file: &str| {
            let file = file.to_string();
            move |source| InterchangeError::Io { file, source }
        };
        let input = BufReader::new(std::fs::File::open(log).map_err(io(&name))?);
        let mut w = RecordingWriter::create(out, WriterOptions::default())?;
        let mut attached = false;
        let mut last = 0u64;
        let mut n = 0;
        for (i, line) in input.lines().enumerate() {
            let line = line.map_err(io(&name))?;
            let Some(l) = parse_line(&line, &name, i + 1)? else {
                continue;
            };
            if !attached {
                crate::io::mcap::attachments::write_attachments(
                    &mut w,
                    loaded,
                    l.frame.timestamp_ns,
                )?;
                attached = true;
            }
            if l.frame.timestamp_ns < last {
                return Err(InterchangeError::Backwards {
                    file: name,
                    line: i + 1,
                    back_us: (last - l.frame.timestamp_ns) / NS_PER_US_U64,
                });
            }
            last = l.frame.timestamp_ns;
            w.write_frame(l.iface, Direction::Rx, &l.frame)?;
            n += 1;
        }
        if !attached {
            crate::io::mcap::attachments::write_attachments(&mut w, loaded, 0)?;
        }
        w.finish()?;
        Ok(n)
    }

    /// Recording → candump log, every frame (received and sent) in file order.
    pub fn export(recording: &Path, out: &Path) -> Result<u64, InterchangeError> {
        let name = out.display().to_string();
        let file = std::fs::File::create(out).map_err(|source| InterchangeError::Io {
            file: name.clone(),
            source,
        })?;
        let mut w = BufWriter::new(file);
        let mut line = String::with_capacity(64);
        let mut n = 0;
        let mut failed: Option<std::io::Error> = None;
        RecordingReader::open(recording)?.read(2, |item| -> Result<(), RecordError> {
            if let Item::Frame { iface, frame, .. } = item
                && failed.is_none()
            {
                line.clear();
                write_line(&mut line, iface, &frame);
                if let Err(e) = w.write_all(line.as_bytes()) {
                    failed = Some(e);
                }
                n += 1;
            }
            Ok(())
        })?;
        if let Some(source) = failed {
            return Err(InterchangeError::Io { file: name, source });
        }
        w.flush()
            .map_err(|source| InterchangeError::Io { file: name, source })?;
        Ok(n)
    }
}
