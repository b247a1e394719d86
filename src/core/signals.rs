//! Every signal of any DBC out of every frame: the sans-IO heart of
//! `chainrig decode`. Fed frames one at a time, it returns the
//! (column, value, label) cells the frame carries and counts the frames too
//! short for a signal; reading the recording and writing the table are the
//! IO layer's.
//!
//! The scaled value is computed **exactly as cantools does** (its
//! `BaseConversion.factory` and `raw_to_scaled`, cantools 45): scale 1 and
//! offset 0 give the raw value itself; an integer signal with integer scale
//! and offset is scaled in exact integer arithmetic; both stay integers
//! (Python's, of any width: a 55-bit counter is exact, not rounded to a
//! double); every other signal is `f64(raw) * factor + offset`, two IEEE
//! roundings, no fused multiply-add. The replay decoder (`DecodeTable::decode`) divides
//! by the exact integer for decimal factors instead (see `dbc::Scale`), so
//! the two can differ in the last bit; replay keeps its arithmetic (its
//! outputs are fixed by the fixtures) and `decode` matches the tool users
//! check it against.

use std::fmt;

use crate::config::suggest::close_names;
use crate::core::dbc::{CanId, DbcLoadError, DecodeTable, RawValue, SignalRef};
use crate::core::frame::Frame;
use crate::core::undecoded::UndecodedFrames;

/// How many close names an unknown `--signals` entry lists.
const MAX_CLOSE_NAMES: usize = 8;
/// Integer scale and offset beyond this magnitude are scaled in f64 (the
/// exact product would not fit in i128); no real DBC comes near it.
const EXACT_INTEGER_LIMIT: f64 = 9.223_372_036_854_776e18;

/// A decoded physical value: an exact integer where cantools gives one
/// (integer signals with integer factor and offset), a double otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SignalValue {
    /// An exact integer.
    Int(i128),
    /// A double.
    Float(f64),
}

impl SignalValue {
    /// The value as a double (integers past 2^53 round).
    pub fn as_f64(self) -> f64 {
        match self {
            SignalValue::Int(i) => i as f64,
            SignalValue::Float(f) => f,
        }
    }
}

/// cantools' conversion classes, chosen by the same rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Conversion {
    /// Factor 1 and offset 0: the raw value itself.
    Identity,
    /// Integer signal, integer factor and offset: exact.
    Integer {
        /// The DBC factor, exactly.
        factor: i128,
        /// The DBC offset, exactly.
        offset: i128,
    },
    /// `f64(raw) * factor + offset`.
    Linear {
        /// The DBC factor.
        factor: f64,
        /// The DBC offset.
        offset: f64,
    },
}

impl Conversion {
    /// The class cantools would choose for a signal's factor and offset
    /// (`is_float`: an IEEE float signal).
    pub fn new(factor: f64, offset: f64, is_float: bool) -> Conversion {
        let integral = |x: f64| x.fract() == 0.0 && x.abs() < EXACT_INTEGER_LIMIT;
        if factor == 1.0 && offset == 0.0 {
            Conversion::Identity
        } else if !is_float && integral(factor) && integral(offset) {
            Conversion::Integer {
                factor: factor as i128,
                offset: offset as i128,
            }
        } else {
            Conversion::Linear { factor, offset }
        }
    }

    /// The physical value of a raw value, as cantools computes it.
    #[inline]
    pub fn apply(self, raw: RawValue) -> SignalValue {
        let raw_f64 = || match raw {
            RawValue::Unsigned(u) => u as f64,
            RawValue::Signed(i) => i as f64,
            RawValue::Float(f) => f,
        };
        let int = match raw {
            RawValue::Unsigned(u) => Some(i128::from(u)),
            RawValue::Signed(i) => Some(i128::from(i)),
            RawValue::Float(_) => None,
        };
        match (self, int) {
            (Conversion::Identity, Some(i)) => SignalValue::Int(i),
            (Conversion::Identity, None) => SignalValue::Float(raw_f64()),
            // |raw| < 2^64 and |factor| < 2^63: the product fits in i128;
            // only the offset's addition can overflow.
            (Conversion::Integer { factor, offset }, Some(i)) => {
                (i * factor).checked_add(offset).map_or_else(
                    || SignalValue::Float(raw_f64() * factor as f64 + offset as f64),
                    SignalValue::Int,
                )
            }
            // Float signals never get an Integer conversion.
            (Conversion::Integer { factor, offset }, None) => {
                SignalValue::Float(raw_f64() * factor as f64 + offset as f64)
            }
            (Conversion::Linear { factor, offset }, _) => {
                SignalValue::Float(raw_f64() * factor + offset)
            }
        }
    }

    /// Whether every value of a signal with these raw values is an exact
    /// integer that fits in an i64 (a Parquet INT64 column).
    pub fn integer_i64(self, raw_range: Option<(i128, i128)>) -> bool {
        let Some((lo, hi)) = raw_range else {
            return false;
        };
        let (factor, offset) = match self {
            Conversion::Identity => (1, 0),
            Conversion::Integer { factor, offset } => (factor, offset),
            Conversion::Linear { .. } => return false,
        };
        let fits = |r: i128| {
            r.checked_mul(factor)
                .and_then(|x| x.checked_add(offset))
                .is_some_and(|x| i64::try_from(x).is_ok())
        };
        fits(lo) && fits(hi)
    }
}

/// One output column: a decodable signal of the DBC.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// The message's name in the DBC.
    pub message: String,
    /// The signal's name in the DBC.
    pub signal: String,
    /// The signal's unit as the DBC writes it (empty when none).
    pub unit: String,
    /// The message's CAN id.
    pub id: CanId,
    /// The signal has a value table (`VAL_`).
    pub has_labels: bool,
    /// Every value is an exact integer within i64 (an INT64 column in Parquet).
    pub integer: bool,
}

impl Column {
    /// `Message.Signal`, the wide table's column name.
    pub fn qualified(&self) -> String {
        format!("{}.{}", self.message, self.signal)
    }
}

/// One decoded signal of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Index into [`SignalDecoder::columns`].
    pub column: u32,
    /// The physical value: the raw value through the signal's [`Conversion`].
    pub value: SignalValue,
    /// Index into the column's value table when the raw value has a label.
    pub label: Option<u32>,
}

#[derive(Clone, Debug)]
struct Planned {
    sig: SignalRef,
    column: u32,
    conversion: Conversion,
    /// Bytes a frame needs for the signal (and its switch, if multiplexed).
    bytes_needed: u8,
}

/// Frames too short for some of their signals: those signals were left out
/// of the table rather than decoded from bytes the frame does not have.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShortFrames {
    /// Frames that were too short for at least one chosen signal.
    pub frames: u64,
    /// Signal values left out because of them.
    pub values: u64,
    /// The first such frame: its index among all frames read (from 0).
    pub first_index: u64,
    /// The first such frame's id.
    pub first_id: CanId,
    /// Its message's name.
    pub first_message: String,
    /// The first signal it was too short for.
    pub first_signal: String,
    /// Its DLC.
    pub first_dlc: u8,
    /// Bytes that signal (and its multiplexor switch) needs.
    pub first_needed: u8,
}

impl fmt::Display for ShortFrames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frame(s) were shorter than a signal needs; {} signal value(s) were left out \
             instead of being decoded from missing bytes. The first: frame {} (counting from 0), \
             id {} ({}), DLC {}, signal {} needs {} bytes",
            self.frames,
            self.values,
            self.first_index,
            self.first_id,
            self.first_message,
            self.first_dlc,
            self.first_signal,
            self.first_needed
        )
    }
}

/// Why `--signals` cannot choose the columns.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectError {
    /// A `--signals` name matches no signal of the DBC.
    #[error("{file}: --signals: no signal named \"{name}\"; {}", close_list(.close))]
    Unknown {
        /// The DBC file's name.
        file: String,
        /// The name as given.
        name: String,
        /// The closest `Signal` and `Message.Signal` names, at most 8.
        close: Vec<String>,
    },
    /// A `--signals` name matches a signal that cannot be decoded.
    #[error("--signals {name}: {source}")]
    Unusable {
        /// The name as given.
        name: String,
        /// Why it cannot be decoded.
        #[source]
        source: DbcLoadError,
    },
    /// No signal of the DBC can be decoded at all.
    #[error("{file}: no signal of the DBC can be decoded{}", reasons(.skipped))]
    Nothing {
        /// The DBC file's name.
        file: String,
        /// Why each signal was left out.
        skipped: Vec<DbcLoadError>,
    },
}

fn close_list(close: &[String]) -> String {
    if close.is_empty() {
        "no name is close (names are Signal or Message.Signal, case-sensitive)".to_string()
    } else {
        format!("close names: {}", close.join(", "))
    }
}

fn reasons(skipped: &[DbcLoadError]) -> String {
    skipped.iter().map(|e| format!("\n  {e}")).collect()
}

/// The DBC, the chosen columns, and the short-frame count of one decode.
#[derive(Debug)]
pub struct SignalDecoder {
    table: DecodeTable,
    columns: Vec<Column>,
    labels: Vec<Vec<(i64, String)>>,
    /// Per message slot, the chosen signals in file order.
    by_slot: Vec<Vec<Planned>>,
    /// Per message slot, a multiplexed message's switch and every k its
    /// `m<k>` signals have in the DBC (chosen or not).
    switches: Vec<Option<(SignalRef, Vec<u64>)>>,
    short: Option<ShortFrames>,
    undecoded: UndecodedFrames,
}

impl SignalDecoder {
    /// Chooses the columns: every decodable signal, or those `wanted` names
    /// (`Signal`, matching that name in any message, or `Message.Signal`).
    /// Without `wanted`, signals that cannot be decoded are returned as
    /// warnings; a wanted one that cannot be is an error.
    pub fn new(
        table: DecodeTable,
        wanted: Option<&[String]>,
    ) -> Result<(SignalDecoder, Vec<DbcLoadError>), SelectError> {
        let pairs: Vec<(String, String)> = table
            .signal_names()
            .map(|(m, s)| (m.to_string(), s.to_string()))
            .collect();
        let mut chosen = vec![wanted.is_none(); pairs.len()];
        if let Some(wanted) = wanted {
            for name in wanted {
                let mut found = false;
                for (i, (m, s)) in pairs.iter().enumerate() {
                    let hit = match name.split_once('.') {
                        Some((wm, ws)) if wm == m && ws == s => true,
                        _ => name == s,
                    };
                    if hit {
                        chosen[i] = true;
                        found = true;
                        if let Err(source) = table.signal(m, s) {
                            return Err(SelectError::Unusable {
                                name: name.clone(),
                                source,
                            });
                        }
                    }
                }
                if !found {
                    let mut candidates: Vec<String> =
                        pairs.iter().map(|(m, s)| format!("{m}.{s}")).collect();
                    candidates.extend(pairs.iter().map(|(_, s)| s.clone()));
                    let mut close = close_names(name, &candidates, MAX_CLOSE_NAMES * 2);
                    close.dedup();
                    close.truncate(MAX_CLOSE_NAMES);
                    return Err(SelectError::Unknown {
                        file: table.source().to_string(),
                        name: name.clone(),
                        close,
                    });
                }
            }
        }

        let mut skipped = Vec::new();
        let mut columns = Vec::new();
        let mut labels = Vec::new();
        let mut planned: Vec<(u16, Planned)> = Vec::new();
        for ((m, s), _) in pairs.iter().zip(&chosen).filter(|(_, c)| **c) {
            let sig = match table.signal(m, s) {
                Ok(sig) => sig,
                Err(e) => {
                    skipped.push(e);
                    continue;
                }
            };
            let (factor, offset) = table.factor_offset(sig);
            let conversion = Conversion::new(factor, offset, table.is_float(sig));
            let column = columns.len() as u32;
            let value_table = table.labels(sig).to_vec();
            columns.push(Column {
                message: m.clone(),
                signal: s.clone(),
                unit: table.unit(sig).to_string(),
                id: CanId {
                    id: table.message_id(sig),
                    is_extended: table.is_extended(sig),
                },
                has_labels: !value_table.is_empty(),
                integer: conversion.integer_i64(table.raw_range(sig)),
            });
            labels.push(value_table);
            planned.push((
                sig.slot(),
                Planned {
                    sig,
                    column,
                    conversion,
                    bytes_needed: table
                        .bytes_needed(sig)
                        .max(table.mux_switch_bytes_needed(sig)),
                },
            ));
        }
        if columns.is_empty() {
            return Err(SelectError::Nothing {
                file: table.source().to_string(),
                skipped,
            });
        }
        let slots = usize::from(planned.iter().map(|(s, _)| *s).max().unwrap_or(0)) + 1;
        let mut by_slot = vec![Vec::new(); slots];
        for (slot, p) in planned {
            by_slot[usize::from(slot)].push(p);
        }
        let mut switches: Vec<Option<(SignalRef, Vec<u64>)>> = vec![None; slots];
        for (m, s) in &pairs {
            let Some((switch, k)) = table.signal(m, s).ok().and_then(|sig| table.mux_of(sig))
            else {
                continue;
            };
            let Some(entry) = switches.get_mut(usize::from(switch.slot())) else {
                continue;
            };
            entry.get_or_insert_with(|| (switch, Vec::new())).1.push(k);
        }
        Ok((
            SignalDecoder {
                table,
                columns,
                labels,
                by_slot,
                switches,
                short: None,
                undecoded: UndecodedFrames::default(),
            },
            skipped,
        ))
    }

    /// The chosen columns, in DBC file order; a [`Cell`]'s `column` indexes them.
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The label of a [`Cell`].
    pub fn label(&self, cell: &Cell) -> Option<&str> {
        cell.label
            .map(|i| self.labels[cell.column as usize][i as usize].1.as_str())
    }

    /// The DBC file the columns come from.
    pub fn source(&self) -> &str {
        self.table.source()
    }

    /// Decodes one frame into `out` (cleared first): the chosen signals it
    /// carries, in file order. An `m<k>` signal is carried only when the
    /// switch reads k. `index` is the frame's position in its input, for
    /// the short-frame report. Returns the message slot (see
    /// [`message_name`](Self::message_name)) when at least one cell was
    /// written; remote, error and unknown-id frames give none.
    pub fn handle_frame(&mut self, index: u64, frame: &Frame, out: &mut Vec<Cell>) -> Option<u16> {
        out.clear();
        if frame.is_rtr || frame.is_error {
            return None;
        }
        let Some(slot) = self.table.slot(frame.id, frame.is_extended) else {
            self.undecoded.unknown_id(CanId {
                id: frame.id,
                is_extended: frame.is_extended,
            });
            return None;
        };
        if let Some(Some((switch, ks))) = self.switches.get(usize::from(slot))
            && frame.dlc >= self.table.bytes_needed(*switch)
        {
            let k = match self.table.decode_raw(*switch, &frame.data) {
                RawValue::Unsigned(u) => Some(u),
                RawValue::Signed(i) => u64::try_from(i).ok(),
                RawValue::Float(_) => None,
            };
            if let Some(k) = k.filter(|k| !ks.contains(k)) {
                self.undecoded.unknown_mux(
                    self.table.slot_message_name(slot),
                    self.table.signal_name(*switch),
                    k,
                );
            }
        }
        let planned = self.by_slot.get(usize::from(slot))?;
        let mut short_here = 0u64;
        for p in planned {
            if frame.dlc < p.bytes_needed {
                short_here += 1;
                if self.short.is_none() {
                    self.short = Some(ShortFrames {
                        frames: 0,
                        values: 0,
                        first_index: index,
                        first_id: CanId {
                            id: frame.id,
                            is_extended: frame.is_extended,
                        },
                        first_message: self.columns[p.column as usize].message.clone(),
                        first_signal: self.columns[p.column as usize].signal.clone(),
                        first_dlc: frame.dlc,
                        first_needed: p.bytes_needed,
                    });
                }
                continue;
            }
            if !self.table.carries(p.sig, &frame.data) {
                continue;
            }
            let raw = self.table.decode_raw(p.sig, &frame.data);
            let label = match raw {
                RawValue::Unsigned(u) => i64::try_from(u).ok(),
                RawValue::Signed(i) => Some(i),
                RawValue::Float(_) => None,
            }
            .and_then(|key| {
                self.labels[p.column as usize]
                    .binary_search_by_key(&key, |&(v, _)| v)
                    .ok()
            })
            .map(|i| i as u32);
            out.push(Cell {
                column: p.column,
                value: p.conversion.apply(raw),
                label,
            });
        }
        if short_here > 0 {
            let s = self.short.as_mut().expect("set above");
            s.frames += 1;
            s.values += short_here;
        }
        (!out.is_empty()).then_some(slot)
    }

    /// The message name of a slot [`handle_frame`](Self::handle_frame) returned.
    pub fn message_name(&self, slot: u16) -> &str {
        self.table.slot_message_name(slot)
    }

    /// The frames of unknown ids and unknown multiplexer values.
    pub fn undecoded(&self) -> &UndecodedFrames {
        &self.undecoded
    }

    /// The frames too short for some signal, if any.
    pub fn short_frames(&self) -> Option<&ShortFrames> {
        self.short.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversion_follows_cantools_classes() {
        assert_eq!(Conversion::new(1.0, 0.0, false), Conversion::Identity);
        assert_eq!(Conversion::new(1.0, 0.0, true), Conversion::Identity);
        assert_eq!(
            Conversion::new(2.0, -40.0, false),
            Conversion::Integer {
                factor: 2,
                offset: -40
            }
        );
        assert!(matches!(
            Conversion::new(2.0, -40.0, true),
            Conversion::Linear { .. }
        ));
        assert!(matches!(
            Conversion::new(0.1, 0.0, false),
            Conversion::Linear { .. }
        ));
        // (2^53 + 1) * 2 + 1 = 2^54 + 3 exactly (Python's int arithmetic);
        // through f64 it would round to 2^54.
        let c = Conversion::new(2.0, 1.0, false);
        let raw = (1u64 << 53) + 1;
        assert_eq!(
            c.apply(RawValue::Unsigned(raw)),
            SignalValue::Int((1i128 << 54) + 3)
        );
        // The 55-bit odometer, factor 1: the integer itself.
        let c = Conversion::new(1.0, 0.0, false);
        assert_eq!(
            c.apply(RawValue::Unsigned(9_724_581_362_510_537)),
            SignalValue::Int(9_724_581_362_510_537)
        );
        assert_ne!(
            9_724_581_362_510_537u64 as f64 as u64,
            9_724_581_362_510_537
        );
        // −123456 × 0.0001 in f64 is one ulp off −12.3456: cantools' value.
        let c = Conversion::new(0.0001, 0.0, false);
        assert_eq!(
            c.apply(RawValue::Signed(-123_456)),
            SignalValue::Float(-123_456.0 * 0.0001)
        );
        assert_ne!(c.apply(RawValue::Signed(-123_456)).as_f64(), -12.3456);
        // A 64-bit unsigned signal does not fit an i64 column; 63 bits do.
        let id = Conversion::Identity;
        assert!(!id.integer_i64(Some((0, (1i128 << 64) - 1))));
        assert!(id.integer_i64(Some((0, (1i128 << 63) - 1))));
        assert!(!Conversion::new(2.0, 0.0, false).integer_i64(Some((0, (1i128 << 63) - 1))));
        assert!(!Conversion::new(0.5, 0.0, false).integer_i64(Some((0, 255))));
        assert!(!id.integer_i64(None));
    }
}
