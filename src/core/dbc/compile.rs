//! A DBC text parsed and compiled into a `DecodeTable`: ids checked and
//! given slots, each signal checked against its message with its extractor
//! precomputed (or the reason it cannot be decoded kept), value tables
//! sorted, and simple multiplexing's conditions wired up.

use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};

use crate::core::dbc::bind::NO_MUX;
use crate::core::dbc::error::parse_error;
use crate::core::dbc::error::{CanId, DbcLoadError};
use crate::core::dbc::extract::{Extractor, Kind, Scale};
use crate::core::dbc::table::{
    DecodeTable, HotMessage, MessageInfo, NO_SLOT, STANDARD_IDS, SignalInfo,
};

/// Vector's tools park signals that belong to no frame in this pseudo-message;
/// it is not on the bus, and its id (0xC0000000) would otherwise claim
/// extended id 0.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";

impl DecodeTable {
    /// Parses `text` and compiles every message. `source` (usually the file
    /// name) is carried into every error.
    pub fn from_dbc_str(text: &str, source: &str) -> Result<DecodeTable, DbcLoadError> {
        let dbc = Dbc::try_from(text).map_err(|e| parse_error(e, source))?;
        compile(&dbc, source)
    }
}

fn compile(dbc: &Dbc, file: &str) -> Result<DecodeTable, DbcLoadError> {
    let mut table = DecodeTable {
        file: file.to_string(),
        standard: vec![NO_SLOT; STANDARD_IDS].into_boxed_slice(),
        extended: Vec::new(),
        hot: Vec::new(),
        extractors: Vec::new(),
        mux_conditions: Vec::new(),
        messages: Vec::new(),
    };

    for message in dbc
        .messages
        .iter()
        .filter(|m| m.name != INDEPENDENT_SIGNALS)
    {
        let id = match message.id {
            MessageId::Standard(id) => CanId {
                id: u32::from(id),
                is_extended: false,
            },
            MessageId::Extended(id) => CanId {
                id,
                is_extended: true,
            },
        };
        if !id.is_extended && id.id as usize >= STANDARD_IDS {
            return Err(DbcLoadError::StandardIdTooLarge {
                file: file.to_string(),
                message: message.name.clone(),
                id: id.id,
            });
        }
        let slot = u16::try_from(table.messages.len())
            .ok()
            .filter(|&s| s != NO_SLOT)
            .ok_or_else(|| DbcLoadError::Invalid {
                file: file.to_string(),
                message: format!("more than {} messages", NO_SLOT),
            })?;
        if let Some(prev) = table.messages.iter().find(|m| m.id == id) {
            return Err(DbcLoadError::DuplicateId {
                file: file.to_string(),
                id,
                first: prev.name.clone(),
                second: message.name.clone(),
            });
        }
        if let Some(prev) = table.messages.iter().find(|m| m.name == message.name) {
            return Err(DbcLoadError::DuplicateMessageName {
                file: file.to_string(),
                message: message.name.clone(),
                first: prev.id,
                second: id,
            });
        }

        let mut signals = Vec::with_capacity(message.signals.len());
        for signal in &message.signals {
            if signals.iter().any(|s: &SignalInfo| s.name == signal.name) {
                return Err(DbcLoadError::DuplicateSignal {
                    file: file.to_string(),
                    message: message.name.clone(),
                    id,
                    signal: signal.name.clone(),
                });
            }
            let float = dbc
                .extended_value_type_for_signal(message.id, &signal.name)
                .copied()
                .unwrap_or(SignalExtendedValueType::SignedOrUnsignedInteger);
            let compiled = compile_signal(signal, float, message.size).map(|x| {
                table.extractors.push(x);
                (table.extractors.len() - 1) as u32
            });
            let mut labels: Vec<(i64, String)> = dbc
                .value_descriptions_for_signal(message.id, &signal.name)
                .unwrap_or_default()
                .iter()
                .map(|v| (v.id, v.description.clone()))
                .collect();
            // A value listed twice keeps its last label, as in cantools' dict.
            labels.reverse();
            labels.sort_by_key(|&(v, _)| v);
            labels.dedup_by_key(|&mut (v, _)| v);
            signals.push(SignalInfo {
                name: signal.name.clone(),
                unit: signal.unit.clone(),
                factor: signal.factor,
                offset: signal.offset,
                labels,
                indicator: signal.multiplexer_indicator,
                mux: NO_MUX,
                compiled,
            });
        }
        // Simple multiplexing is one switch (M) selecting m<k> signals.
        // SG_MUL_VAL_, a second switch or a multiplexed switch (m<k>M) make
        // it extended.
        let switches: Vec<usize> = (0..signals.len())
            .filter(|&i| signals[i].indicator == MultiplexIndicator::Multiplexor)
            .collect();
        let extended_mux = if let Some(e) = dbc
            .extended_multiplex
            .iter()
            .find(|e| e.message_id == message.id)
        {
            Some((
                e.signal_name.clone(),
                signals
                    .iter()
                    .find(|s| s.name == e.signal_name)
                    .map_or(MultiplexIndicator::Plain, |s| s.indicator),
            ))
        } else if let Some(s) = signals.iter().find(|s| {
            matches!(
                s.indicator,
                MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
            )
        }) {
            Some((s.name.clone(), s.indicator))
        } else if switches.len() > 1 {
            Some((
                signals[switches[1]].name.clone(),
                MultiplexIndicator::Multiplexor,
            ))
        } else {
            None
        };
        let has_muxed = signals
            .iter()
            .any(|s| matches!(s.indicator, MultiplexIndicator::MultiplexedSignal(_)));
        if extended_mux.is_none() && has_muxed {
            let switch = switches.first().map(|&i| signals[i].compiled.clone());
            for sig in &mut signals {
                let MultiplexIndicator::MultiplexedSignal(k) = sig.indicator else {
                    continue;
                };
                match &switch {
                    Some(Ok(sw)) => {
                        table.mux_conditions.push((*sw, k));
                        sig.mux = (table.mux_conditions.len() - 1) as u32;
                    }
                    Some(Err(reason)) => {
                        sig.compiled = Err(format!(
                            "its multiplexor switch cannot be decoded: {reason}"
                        ));
                    }
                    None => {
                        sig.compiled = Err(format!(
                            "it is multiplexed (m{k}) but the message has no multiplexor switch (M)"
                        ));
                    }
                }
            }
        }

        if id.is_extended {
            table.extended.push((id.id, slot));
        } else {
            table.standard[id.id as usize] = slot;
        }
        table.hot.push(HotMessage {
            id: id.id,
            is_extended: id.is_extended,
            // Messages longer than 8 bytes have no decodable signals, so
            // this value is never handed out for them.
            dlc: message.size.min(8) as u8,
        });
        table.messages.push(MessageInfo {
            name: message.name.clone(),
            id,
            extended_mux,
            signals,
        });
    }
    table.extended.sort_unstable_by_key(|&(id, _)| id);
    Ok(table)
}

/// Checks a signal against its message and precomputes its extractor, or
/// says (in words for the operator) why it cannot be decoded.
fn compile_signal(
    signal: &can_dbc::Signal,
    float: SignalExtendedValueType,
    message_size: u64,
) -> Result<Extractor, String> {
    if message_size > 8 {
        return Err(format!(
            "the message is {message_size} bytes long; chainrig decodes classic CAN frames (at most 8 bytes)"
        ));
    }
    let (start, size) = (signal.start_bit, signal.size);
    if size == 0 || size > 64 {
        return Err(format!(
            "{size} bits; chainrig decodes signals of 1 to 64 bits"
        ));
    }
    let kind = match (float, signal.value_type) {
        (SignalExtendedValueType::IEEEfloat32Bit, _) => Kind::F32,
        (SignalExtendedValueType::IEEEdouble64bit, _) => Kind::F64,
        (SignalExtendedValueType::SignedOrUnsignedInteger, ValueType::Signed) => Kind::Signed,
        (SignalExtendedValueType::SignedOrUnsignedInteger, ValueType::Unsigned) => Kind::Unsigned,
    };
    match (kind, size) {
        (Kind::F32, 32) | (Kind::F64, 64) | (Kind::Signed | Kind::Unsigned, _) => {}
        (Kind::F32, _) => {
            return Err(format!(
                "declared IEEE float (SIG_VALTYPE_ 1) but {size} bits long instead of 32"
            ));
        }
        (Kind::F64, _) => {
            return Err(format!(
                "declared IEEE double (SIG_VALTYPE_ 2) but {size} bits long instead of 64"
            ));
        }
    }
    if !(signal.factor.is_finite() && signal.factor != 0.0 && signal.offset.is_finite()) {
        return Err(format!(
            "factor {} and offset {} do not make a usable scaling",
            signal.factor, signal.offset
        ));
    }

    let available_bits = message_size * 8;
    let (big_endian, shift) = match signal.byte_order {
        ByteOrder::LittleEndian => {
            if start.saturating_add(size) > available_bits {
                return Err(format!(
                    "bits {start}..{} exceed the {message_size}-byte message",
                    start.saturating_add(size)
                ));
            }
            (false, start)
        }
        ByteOrder::BigEndian => {
            // Byte k of the frame is byte 7-k of the big-endian word, and
            // within a byte both numberings agree, so DBC bit n sits at
            // word position (7 - n/8)*8 + n%8. A Motorola signal runs down
            // from there without gaps.
            let first_byte = start / 8;
            let msb_in_byte = start % 8;
            let last_byte = first_byte + (size.saturating_sub(msb_in_byte + 1)).div_ceil(8);
            if last_byte >= message_size {
                return Err(format!(
                    "big-endian from start bit {start} over {size} bits it spans bytes \
                     {first_byte}..={last_byte}, beyond the {message_size}-byte message"
                ));
            }
            let msb_position = (7 - first_byte) * 8 + msb_in_byte;
            (true, msb_position + 1 - size)
        }
    };
    Ok(Extractor {
        big_endian,
        shift: shift as u8,
        size: size as u8,
        mask: if size == 64 {
            u64::MAX
        } else {
            (1u64 << size) - 1
        },
        kind,
        scale: Scale::new(signal.factor),
        offset: signal.offset,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::dbc::test_dbc::{header, probe_dbc};

    #[test]
    fn float_valtype_on_a_wrong_size_is_refused() {
        let line = "SG_ F : 0|16@1- (1,0) [0|0] \"\" Node".to_string();
        let t =
            DecodeTable::from_dbc_str(&probe_dbc(8, &[line], "SIG_VALTYPE_ 291 F : 1;\n"), "f.dbc")
                .unwrap();
        let err = t.signal("Probe", "F").unwrap_err();
        assert_eq!(
            err.to_string(),
            "f.dbc: message Probe (0x123): signal F: declared IEEE float (SIG_VALTYPE_ 1) \
             but 16 bits long instead of 32"
        );
    }

    #[test]
    fn signals_outside_the_message_are_refused_with_their_bits() {
        let lines = [
            "SG_ Long : 56|16@1+ (1,0) [0|0] \"\" Node".to_string(),
            "SG_ Ok : 0|8@1+ (1,0) [0|0] \"\" Node".to_string(),
        ];
        let t = DecodeTable::from_dbc_str(&probe_dbc(8, &lines, ""), "x.dbc").unwrap();
        assert_eq!(
            t.signal("Probe", "Long").unwrap_err().to_string(),
            "x.dbc: message Probe (0x123): signal Long: bits 56..72 exceed the 8-byte message"
        );
        assert!(t.signal("Probe", "Ok").is_ok());

        let line = "SG_ M : 7|16@0+ (1,0) [0|0] \"\" Node".to_string();
        let t = DecodeTable::from_dbc_str(&probe_dbc(1, &[line], ""), "x.dbc").unwrap();
        assert_eq!(
            t.signal("Probe", "M").unwrap_err().to_string(),
            "x.dbc: message Probe (0x123): signal M: big-endian from start bit 7 over 16 bits \
             it spans bytes 0..=1, beyond the 1-byte message"
        );

        let line = "SG_ Fd : 0|8@1+ (1,0) [0|0] \"\" Node".to_string();
        let t = DecodeTable::from_dbc_str(&probe_dbc(64, &[line], ""), "fd.dbc").unwrap();
        assert!(t.signal("Probe", "Fd").unwrap_err().to_string().ends_with(
            "the message is 64 bytes long; chainrig decodes classic CAN frames (at most 8 bytes)"
        ));
    }

    #[test]
    fn ambiguous_files_are_refused() {
        let text = format!("{}BO_ 257 A: 8 Node\n\nBO_ 257 B: 8 Node\n", header());
        assert_eq!(
            DecodeTable::from_dbc_str(&text, "dup.dbc")
                .unwrap_err()
                .to_string(),
            "dup.dbc: messages A and B both use CAN id 0x101"
        );
        let text = format!("{}BO_ 257 A: 8 Node\n\nBO_ 258 A: 8 Node\n", header());
        assert_eq!(
            DecodeTable::from_dbc_str(&text, "dup.dbc")
                .unwrap_err()
                .to_string(),
            "dup.dbc: two messages are named A (0x101 and 0x102)"
        );
        let text = format!("{}BO_ 4095 A: 8 Node\n", header());
        assert!(matches!(
            DecodeTable::from_dbc_str(&text, "big.dbc"),
            Err(DbcLoadError::StandardIdTooLarge { id: 4095, .. })
        ));
    }

    #[test]
    fn vector_independent_signal_pseudo_message_is_ignored() {
        let text = format!(
            "{}BO_ 3221225472 VECTOR__INDEPENDENT_SIG_MSG: 0 Vector__XXX\n \
             SG_ Loose : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n",
            header()
        );
        let t = DecodeTable::from_dbc_str(&text, "v.dbc").unwrap();
        assert_eq!(t.slot(0, true), None);
        assert!(matches!(
            t.signal(INDEPENDENT_SIGNALS, "Loose"),
            Err(DbcLoadError::UnknownMessage { .. })
        ));
    }

    #[test]
    fn syntax_errors_carry_file_line_and_column() {
        let text = format!(
            "{}BO_ 291 Probe: 8 Node\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" Node\n SG_ B : 8|8@2+ (1,0) [0|0] \"\" Node\n",
            header()
        );
        let err = DecodeTable::from_dbc_str(&text, "bad.dbc").unwrap_err();
        let DbcLoadError::Syntax { line, column, .. } = &err else {
            panic!("expected a syntax error, got {err:?}");
        };
        assert_eq!((*line, *column), (Some(11), Some(14)));
        assert_eq!(
            err.to_string(),
            "bad.dbc:11:14: DBC syntax error: expected `0` or `1` \
             in ` SG_ B : 8|8@2+ (1,0) [0|0] \"\" Node`"
        );
        // A `)` missing after the offset: the column of what follows the
        // offset, and the token, not the byte order tried before it.
        let text = format!(
            "{}BO_ 291 Probe: 8 Node\n SG_ A : 0|8@1+ (1,0 [0|0] \"\" Node\n",
            header()
        );
        let err = DecodeTable::from_dbc_str(&text, "bad.dbc").unwrap_err();
        assert_eq!(
            err.to_string(),
            "bad.dbc:10:22: DBC syntax error: expected `)` \
             in ` SG_ A : 0|8@1+ (1,0 [0|0] \"\" Node`"
        );
        // A `;` for the comma: a digit, exponent or the comma.
        let text = format!(
            "{}BO_ 291 Probe: 8 Node\n SG_ A : 0|8@1+ (1;0) [0|0] \"\" Node\n",
            header()
        );
        let err = DecodeTable::from_dbc_str(&text, "bad.dbc").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("bad.dbc:10:19: DBC syntax error: expected `,`"),
            "{err}"
        );

        let text = format!("{}BO_ 291 Probe 8 Node\n", header());
        let err = DecodeTable::from_dbc_str(&text, "bad.dbc").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("bad.dbc:9:1: DBC syntax error: not a valid DBC statement"),
            "{err}"
        );
    }

    #[test]
    fn semantic_parse_errors_name_the_file() {
        let text = format!("{}BO_ 99999999999 Probe: 8 Node\n", header());
        let err = DecodeTable::from_dbc_str(&text, "range.dbc").unwrap_err();
        assert!(matches!(err, DbcLoadError::Invalid { .. }), "{err:?}");
        assert!(
            err.to_string().starts_with("range.dbc: invalid DBC: "),
            "{err}"
        );
    }
}
