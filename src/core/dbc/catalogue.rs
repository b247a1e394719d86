//! What `chainrig decode` (`signals.rs`) reads besides the hot path: every
//! name pair, each signal's factor and offset as the DBC writes them, its
//! value table, whether it is IEEE, and the bytes a frame needs to carry it.

use crate::core::dbc::bind::NO_MUX;
use crate::core::dbc::bind::SignalRef;
use crate::core::dbc::extract::Kind;
use crate::core::dbc::table::DecodeTable;

impl DecodeTable {
    /// Every (message, signal) name pair in file order, decodable or not:
    /// what `chainrig decode` offers (each bound with [`signal`](Self::signal)).
    pub fn signal_names(&self) -> impl Iterator<Item = (&str, &str)> {
        self.messages.iter().flat_map(|m| {
            m.signals
                .iter()
                .map(move |s| (m.name.as_str(), s.name.as_str()))
        })
    }

    /// The message name of a frame's slot (from [`slot`](Self::slot)).
    pub fn slot_message_name(&self, slot: u16) -> &str {
        &self.messages[usize::from(slot)].name
    }

    /// The factor and offset exactly as the DBC writes them.
    pub fn factor_offset(&self, sig: SignalRef) -> (f64, f64) {
        let info = self.signal_info(sig);
        (info.factor, info.offset)
    }

    /// The signal's value table (`VAL_`), sorted by raw value.
    pub fn labels(&self, sig: SignalRef) -> &[(i64, String)] {
        &self.signal_info(sig).labels
    }

    /// An IEEE float or double signal (`SIG_VALTYPE_` 1 or 2).
    pub fn is_float(&self, sig: SignalRef) -> bool {
        matches!(
            self.extractors[sig.signal as usize].kind,
            Kind::F32 | Kind::F64
        )
    }

    /// The smallest and largest raw value an integer signal can carry
    /// (None for IEEE signals).
    pub fn raw_range(&self, sig: SignalRef) -> Option<(i128, i128)> {
        let x = &self.extractors[sig.signal as usize];
        let bits = u32::from(x.size);
        match x.kind {
            Kind::Unsigned => Some((0, (1i128 << bits) - 1)),
            Kind::F32 | Kind::F64 => None,
            _ => Some((-(1i128 << (bits - 1)), (1i128 << (bits - 1)) - 1)),
        }
    }

    /// How many data bytes a frame needs to carry the whole signal: a frame
    /// with a smaller DLC holds only part of it (or none).
    pub fn bytes_needed(&self, sig: SignalRef) -> u8 {
        let x = &self.extractors[sig.signal as usize];
        if x.big_endian {
            // The LSB sits at word bit `shift` of the big-endian view, i.e.
            // in frame byte 7 - shift/8, the signal's last byte.
            8 - x.shift / 8
        } else {
            (x.shift + x.size).div_ceil(8)
        }
    }

    /// The switch of an `m<k>` signal, and its k.
    pub fn mux_of(&self, sig: SignalRef) -> Option<(SignalRef, u64)> {
        if sig.mux == NO_MUX {
            return None;
        }
        let (switch, value) = self.mux_conditions[sig.mux as usize];
        Some((
            SignalRef {
                slot: sig.slot,
                signal: switch,
                mux: NO_MUX,
            },
            value,
        ))
    }

    /// The `m<k>` signal's switch, whose bytes a frame also needs.
    pub fn mux_switch_bytes_needed(&self, sig: SignalRef) -> u8 {
        if sig.mux == NO_MUX {
            return 0;
        }
        let (switch, _) = self.mux_conditions[sig.mux as usize];
        self.bytes_needed(SignalRef {
            slot: sig.slot,
            signal: switch,
            mux: NO_MUX,
        })
    }
}
