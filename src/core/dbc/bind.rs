//! A role bound to its signal by message and signal name, once at start-up:
//! `SignalRef`, whose holder knows the signal decodes, and what the table
//! says about the signal it names.

use can_dbc::MultiplexIndicator;

use crate::config::suggest::closest;
use crate::core::dbc::error::DbcLoadError;
use crate::core::dbc::table::{DecodeTable, SignalInfo};

/// A bound signal: which message slot it lives in and which extractor
/// decodes it. Only [`DecodeTable::signal`] makes one, so holding one proves
/// the signal is decodable — which is what lets the hot path be infallible.
/// Using a `SignalRef` with a table other than the one that issued it is a
/// logic error (it panics or decodes the wrong signal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SignalRef {
    pub(super) slot: u16,
    pub(super) signal: u32,
    /// Index into `DecodeTable::mux_conditions`, or `NO_MUX`.
    pub(super) mux: u32,
}

/// A plain signal's `SignalRef::mux`.
pub(super) const NO_MUX: u32 = u32::MAX;

impl SignalRef {
    /// The message slot, to compare with [`DecodeTable::slot`] of a frame.
    pub fn slot(self) -> u16 {
        self.slot
    }

    /// An `m<k>` signal: a frame carries it only when the switch reads k.
    #[inline]
    pub fn is_multiplexed(self) -> bool {
        self.mux != NO_MUX
    }
}

impl DecodeTable {
    /// Binds a signal by message and signal name. Startup only: it scans
    /// names linearly and builds rich errors.
    pub fn signal(&self, message: &str, signal: &str) -> Result<SignalRef, DbcLoadError> {
        let Some(slot) = self.messages.iter().position(|m| m.name == message) else {
            let names: Box<[String]> = self.messages.iter().map(|m| m.name.clone()).collect();
            return Err(DbcLoadError::UnknownMessage {
                file: self.file.clone(),
                message: message.to_string(),
                suggestion: closest(message, &names),
                available: names,
            });
        };
        let info = &self.messages[slot];
        let Some(sig) = info.signals.iter().find(|s| s.name == signal) else {
            let names: Box<[String]> = info.signals.iter().map(|s| s.name.clone()).collect();
            return Err(DbcLoadError::UnknownSignal {
                file: self.file.clone(),
                message: info.name.clone(),
                id: info.id,
                signal: signal.to_string(),
                suggestion: closest(signal, &names),
                available: names,
            });
        };
        // Extended multiplexing is refused for the switches and multiplexed
        // signals; plain signals of the message decode as usual.
        if let Some((culprit, indicator)) = &info.extended_mux
            && sig.indicator != MultiplexIndicator::Plain
        {
            // The signal's own indicator makes the clearer message.
            let (culprit, indicator) = match sig.indicator {
                MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => {
                    (&sig.name, sig.indicator)
                }
                _ => (culprit, *indicator),
            };
            return Err(DbcLoadError::Multiplexed {
                file: self.file.clone(),
                message: info.name.clone(),
                id: info.id,
                signal: sig.name.clone(),
                culprit: culprit.clone(),
                indicator,
            });
        }
        let mux = sig.mux;
        match &sig.compiled {
            Ok(index) => Ok(SignalRef {
                // Slots are checked to fit in u16 when the table is built.
                slot: slot as u16,
                signal: *index,
                mux,
            }),
            Err(reason) => Err(DbcLoadError::SignalUnusable {
                file: self.file.clone(),
                message: info.name.clone(),
                id: info.id,
                signal: sig.name.clone(),
                reason: reason.clone(),
            }),
        }
    }

    /// The CAN id (without flag bits) of the signal's message.
    pub fn message_id(&self, sig: SignalRef) -> u32 {
        self.hot[usize::from(sig.slot)].id
    }

    /// Whether the signal's message has an extended (29-bit) id.
    pub fn is_extended(&self, sig: SignalRef) -> bool {
        self.hot[usize::from(sig.slot)].is_extended
    }

    /// The message length the DBC declares; a shorter frame does not carry
    /// the signal.
    pub fn expected_dlc(&self, sig: SignalRef) -> u8 {
        self.hot[usize::from(sig.slot)].dlc
    }

    /// The name of the signal's message.
    pub fn message_name(&self, sig: SignalRef) -> &str {
        &self.messages[usize::from(sig.slot)].name
    }

    /// The signal's name.
    pub fn signal_name(&self, sig: SignalRef) -> &str {
        &self.signal_info(sig).name
    }

    /// The unit string exactly as written in the DBC (e.g. "N.m", "rpm").
    pub fn unit(&self, sig: SignalRef) -> &str {
        &self.signal_info(sig).unit
    }

    pub(super) fn signal_info(&self, sig: SignalRef) -> &SignalInfo {
        self.messages[usize::from(sig.slot)]
            .signals
            .iter()
            .find(|s| s.compiled == Ok(sig.signal))
            .expect("a SignalRef always names a compiled signal of its own table")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::dbc::test_dbc::{header, reference};

    #[test]
    fn extended_multiplexing_is_refused_for_its_multiplexed_signals() {
        let text = format!(
            "{}BO_ 257 TorqueIn: 8 Node\n\
             \x20SG_ Mux M : 0|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ Sub m1M : 8|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ X m2 : 16|16@1+ (1,0) [0|0] \"\" Node\n\
             \x20SG_ Plain : 56|8@1+ (1,0) [0|0] \"\" Node\n\n\
             SG_MUL_VAL_ 257 X Sub 2-2;\n",
            header()
        );
        let t = DecodeTable::from_dbc_str(&text, "ext.dbc").expect("the file itself loads");
        assert_eq!(
            t.signal("TorqueIn", "X").unwrap_err().to_string(),
            "ext.dbc: message TorqueIn (0x101): signal X shares the message with signal X, \
             which is multiplexed (m2); the message uses extended multiplexing (SG_MUL_VAL_, a second \
             switch, or a switch that is itself multiplexed), which chainrig does not decode: only \
             simple multiplexing (one M switch, m<k> signals)"
                .replace("signal X shares the message with signal X, which is", "signal X is")
        );
        assert!(
            t.signal("TorqueIn", "Sub")
                .unwrap_err()
                .to_string()
                .contains(
                    "signal Sub is multiplexed (m1M); the message uses extended multiplexing"
                )
        );
        // Its plain signals still decode.
        assert!(t.signal("TorqueIn", "Plain").is_ok());
    }

    #[test]
    fn name_typos_get_a_suggestion_and_the_list() {
        let t = reference();
        let err = t.signal("TorqueIn", "Torq").unwrap_err();
        assert_eq!(
            err.to_string(),
            "reference-rig.dbc: message TorqueIn (0x101) has no signal \"Torq\". \
             Did you mean \"Torque\"? Signals: Torque, Counter, Status"
        );
        let DbcLoadError::UnknownSignal { suggestion, .. } = err else {
            unreachable!()
        };
        assert_eq!(suggestion.as_deref(), Some("Torque"));

        let err = t.signal("TorqeIn", "Torque").unwrap_err();
        assert_eq!(
            err.to_string(),
            "reference-rig.dbc: no message named \"TorqeIn\". Did you mean \"TorqueIn\"? \
             Messages: TorqueIn, TorqueOut, SpeedIn, SpeedOut, DriveCommand, BrakeCommand, \
             DriveStatus, BrakeStatus"
        );
        let DbcLoadError::UnknownMessage { suggestion, .. } =
            t.signal("speedin", "Speed").unwrap_err()
        else {
            unreachable!()
        };
        assert_eq!(suggestion.as_deref(), Some("SpeedIn"));
        let DbcLoadError::UnknownMessage { suggestion, .. } =
            t.signal("Banana", "Speed").unwrap_err()
        else {
            unreachable!()
        };
        assert_eq!(suggestion, None);
    }
}
