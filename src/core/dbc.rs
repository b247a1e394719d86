//! Signal decoding through a DBC file.
//!
//! The DBC is parsed once at startup (with `can-dbc`) and compiled into a
//! [`DecodeTable`]: a flat CAN-id → message-slot lookup plus one precomputed
//! extractor per signal. Everything that can fail — unknown names, signals
//! that do not fit the frame, multiplexing — fails when a role is bound to a
//! signal with [`DecodeTable::signal`], so the per-frame path
//! ([`DecodeTable::slot`], [`DecodeTable::decode`]) cannot fail, allocates
//! nothing and touches no strings.
//!
//! Bit numbering follows the DBC convention: bit `n` is bit `n % 8` (LSB = 0)
//! of byte `n / 8`. An Intel (`@1`) signal's start bit is its LSB and it grows
//! towards higher bit numbers; a Motorola (`@0`) signal's start bit is its MSB
//! and it runs down to bit 0 of that byte, then on from bit 7 of the *next*
//! byte.

use std::fmt;

use can_dbc::{
    ByteOrder, Dbc, DbcError, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType,
};

use crate::config::suggest::closest;
use crate::core::frame::Frame;

/// Marks an unused entry in the standard-id lookup array.
const NO_SLOT: u16 = u16::MAX;
/// Every 11-bit identifier gets an array entry: 4 KiB buys a lookup with one
/// bounds check and no hashing for the 1 kHz-per-sensor traffic.
const STANDARD_IDS: usize = 1 << 11;
/// Vector's tools park signals that belong to no frame in this pseudo-message;
/// it is not on the bus, and its id (0xC0000000) would otherwise claim
/// extended id 0.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";
/// Long lists of names in an error message hide the useful part.
const MAX_LISTED_NAMES: usize = 40;

/// A CAN identifier as it appears in error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CanId {
    pub id: u32,
    pub is_extended: bool,
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_extended {
            write!(f, "0x{:08X}, extended", self.id)
        } else {
            write!(f, "0x{:X}", self.id)
        }
    }
}

/// Everything that can go wrong between a DBC file and a bound signal.
///
/// Every variant names the DBC file, because a rig config may reference more
/// than one and the operator has to know which one to fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DbcLoadError {
    #[error("{file}{}: DBC syntax error: {message}{}", location(*.line, *.column), quoted_line(.text))]
    Syntax {
        file: String,
        line: Option<usize>,
        column: Option<usize>,
        message: String,
        /// The offending line of the file, as the parser saw it.
        text: String,
    },
    #[error("{file}: invalid DBC: {message}")]
    Invalid { file: String, message: String },
    #[error("{file}: messages {first} and {second} both use CAN id {id}")]
    DuplicateId {
        file: String,
        id: CanId,
        first: String,
        second: String,
    },
    #[error("{file}: two messages are named {message} ({first} and {second})")]
    DuplicateMessageName {
        file: String,
        message: String,
        first: CanId,
        second: CanId,
    },
    #[error("{file}: message {message} ({id}) defines signal {signal} twice")]
    DuplicateSignal {
        file: String,
        message: String,
        id: CanId,
        signal: String,
    },
    #[error(
        "{file}: message {message}: standard CAN id 0x{id:X} does not fit in 11 bits \
         (an extended id is written with bit 31 set, i.e. id + 2147483648)"
    )]
    StandardIdTooLarge {
        file: String,
        message: String,
        id: u32,
    },
    #[error("{file}: no message named \"{message}\".{} Messages: {}", did_you_mean(.suggestion), name_list(.available))]
    UnknownMessage {
        file: String,
        message: String,
        suggestion: Option<String>,
        available: Box<[String]>,
    },
    #[error("{file}: message {message} ({id}) has no signal \"{signal}\".{} Signals: {}", did_you_mean(.suggestion), name_list(.available))]
    UnknownSignal {
        file: String,
        message: String,
        id: CanId,
        signal: String,
        suggestion: Option<String>,
        available: Box<[String]>,
    },
    /// `culprit` is the signal that makes the message multiplexed; it differs
    /// from `signal` when a plain signal of a multiplexed message was asked for.
    #[error("{file}: message {message} ({id}): {}; the message uses extended multiplexing (SG_MUL_VAL_, a second switch, or a switch that is itself multiplexed), which chainrig does not decode: only simple multiplexing (one M switch, m<k> signals)", mux_reason(.signal, .culprit, .indicator))]
    Multiplexed {
        file: String,
        message: String,
        id: CanId,
        signal: String,
        culprit: String,
        indicator: MultiplexIndicator,
    },
    #[error("{file}: message {message} ({id}): signal {signal}: {reason}")]
    SignalUnusable {
        file: String,
        message: String,
        id: CanId,
        signal: String,
        reason: String,
    },
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

fn quoted_line(text: &str) -> String {
    if text.trim().is_empty() {
        String::new()
    } else {
        format!(" in `{}`", text.trim_end())
    }
}

fn did_you_mean(suggestion: &Option<String>) -> String {
    match suggestion {
        Some(s) => format!(" Did you mean \"{s}\"?"),
        None => String::new(),
    }
}

fn name_list(names: &[String]) -> String {
    if names.is_empty() {
        return "(none)".to_string();
    }
    let mut out = names
        .iter()
        .take(MAX_LISTED_NAMES)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > MAX_LISTED_NAMES {
        out.push_str(&format!(" … and {} more", names.len() - MAX_LISTED_NAMES));
    }
    out
}

fn mux_reason(signal: &str, culprit: &str, indicator: &MultiplexIndicator) -> String {
    let what = if *indicator == MultiplexIndicator::Multiplexor {
        "the multiplexor switch"
    } else {
        "multiplexed"
    };
    let indicator = indicator_text(*indicator).unwrap_or_default();
    if signal == culprit {
        format!("signal {signal} is {what} ({indicator})")
    } else {
        format!(
            "signal {signal} shares the message with signal {culprit}, which is {what} ({indicator})"
        )
    }
}

/// A bound signal: which message slot it lives in and which extractor
/// decodes it. Only [`DecodeTable::signal`] makes one, so holding one proves
/// the signal is decodable — which is what lets the hot path be infallible.
/// Using a `SignalRef` with a table other than the one that issued it is a
/// logic error (it panics or decodes the wrong signal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SignalRef {
    slot: u16,
    signal: u32,
    /// Index into `DecodeTable::mux_conditions`, or `NO_MUX`.
    mux: u32,
}

/// A plain signal's `SignalRef::mux`.
const NO_MUX: u32 = u32::MAX;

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

/// A signal's raw value as carried on the bus, before factor and offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RawValue {
    Unsigned(u64),
    Signed(i64),
    /// An IEEE float (`SIG_VALTYPE_` 1) or double (2) signal.
    Float(f64),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Unsigned,
    Signed,
    F32,
    F64,
}

/// How raw values become physical ones.
///
/// DBC factors are nearly always decimal fractions (0.01, 0.0001) that f64
/// cannot represent, so `raw * 0.0001` is often one ulp off the decimal the
/// sensor meant (−123456 × 0.0001 ≠ −12.3456 in f64). Dividing by the exact
/// integer 10000 is correctly rounded and gives back the literal the sensor
/// encoded, which keeps thresholds, tests and reports free of 1e-15 noise.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scale {
    Mul(f64),
    Div(f64),
}

impl Scale {
    fn new(factor: f64) -> Scale {
        let divisor = (1.0 / factor).round();
        // The check `1 / divisor == factor` means the file's factor is the
        // f64 nearest to 1/divisor, i.e. the author meant exactly 1/divisor.
        if divisor.is_finite()
            && divisor != 0.0
            && divisor.abs() <= 9_007_199_254_740_992.0
            && 1.0 / divisor == factor
        {
            Scale::Div(divisor)
        } else {
            Scale::Mul(factor)
        }
    }

    #[inline]
    fn to_physical(self, raw: f64) -> f64 {
        match self {
            Scale::Mul(f) => raw * f,
            Scale::Div(d) => raw / d,
        }
    }

    #[inline]
    fn to_raw(self, scaled: f64) -> f64 {
        match self {
            Scale::Mul(f) => scaled / f,
            Scale::Div(d) => scaled * d,
        }
    }
}

/// The per-signal recipe of the hot path. Both byte orders reduce to a
/// shift and a mask: Intel signals are contiguous in the little-endian view
/// of the 8 data bytes, Motorola signals are contiguous in the big-endian
/// view, so the Motorola start bit (MSB, DBC numbering) is converted once to
/// the position of the LSB in that view.
#[derive(Clone, Copy, Debug)]
struct Extractor {
    big_endian: bool,
    shift: u8,
    size: u8,
    mask: u64,
    kind: Kind,
    scale: Scale,
    offset: f64,
}

impl Extractor {
    #[inline]
    fn word(&self, data: &[u8; 8]) -> u64 {
        if self.big_endian {
            u64::from_be_bytes(*data)
        } else {
            u64::from_le_bytes(*data)
        }
    }

    #[inline]
    fn bits(&self, data: &[u8; 8]) -> u64 {
        self.bits_of(Words::of(data))
    }

    /// [`bits`](Self::bits) from the frame's two words, loaded once per
    /// frame for all its signals.
    #[inline]
    fn bits_of(&self, w: Words) -> u64 {
        (if self.big_endian { w.be } else { w.le } >> self.shift) & self.mask
    }

    /// The one formula from bits to the physical value, for every decode path.
    #[inline]
    fn physical(&self, bits: u64) -> f64 {
        self.scale.to_physical(self.raw_as_f64(bits)) + self.offset
    }

    #[inline]
    fn sign_extend(&self, bits: u64) -> i64 {
        let unused = 64 - u32::from(self.size);
        ((bits << unused) as i64) >> unused
    }

    #[inline]
    fn raw_as_f64(&self, bits: u64) -> f64 {
        // Tests in the order of how common the kinds are, rather than a
        // `match` the compiler turns into a jump table: an indirect jump per
        // signal was one of the per-frame costs in the profile.
        if self.kind == Kind::Signed {
            self.sign_extend(bits) as f64
        } else if self.kind == Kind::Unsigned {
            bits as f64
        } else if self.kind == Kind::F32 {
            f64::from(f32::from_bits(bits as u32))
        } else {
            f64::from_bits(bits)
        }
    }

    fn physical_to_bits(&self, physical: f64) -> u64 {
        let raw = self.scale.to_raw(physical - self.offset);
        match self.kind {
            // `as` from f64 saturates and maps NaN to 0; the clamp then
            // narrows from the 64-bit range to the signal's own range. The
            // clamp is done on integers because 2^63 - 1 and friends are not
            // representable as f64.
            Kind::Unsigned => (raw.round() as u64).min(self.mask),
            Kind::Signed => {
                let max = (self.mask >> 1) as i64;
                ((raw.round() as i64).clamp(-max - 1, max) as u64) & self.mask
            }
            Kind::F32 => u64::from((raw as f32).to_bits()),
            Kind::F64 => raw.to_bits(),
        }
    }

    fn put_bits(&self, bits: u64, data: &mut [u8; 8]) {
        let field = self.mask << self.shift;
        let word = (self.word(data) & !field) | ((bits << self.shift) & field);
        *data = if self.big_endian {
            word.to_be_bytes()
        } else {
            word.to_le_bytes()
        };
    }
}

/// A frame's 8 data bytes as the two 64-bit words its signals are
/// contiguous in: Intel signals in the little-endian one, Motorola signals
/// in the big-endian one.
#[derive(Clone, Copy, Debug)]
pub struct Words {
    le: u64,
    be: u64,
}

impl Words {
    #[inline]
    pub fn of(data: &[u8; 8]) -> Words {
        let le = u64::from_le_bytes(*data);
        Words {
            le,
            be: le.swap_bytes(),
        }
    }
}

/// One bound signal compiled into a copy of its own: the decoder's
/// per-frame loop reads it without a table lookup or bounds check, from
/// [`Words`] loaded once per frame. The arithmetic is the table's
/// ([`DecodeTable::decode`], [`DecodeTable::decode_bits`],
/// [`DecodeTable::carries`]): the same extractor does both.
#[derive(Clone, Copy, Debug)]
pub struct CompiledSignal {
    x: Extractor,
    /// For an `m<k>` signal: the switch and k.
    switch: Option<(Extractor, u64)>,
}

impl CompiledSignal {
    /// Whether the frame carries the signal (always, unless multiplexed).
    #[inline]
    pub fn carries(&self, w: Words) -> bool {
        match &self.switch {
            None => true,
            Some((switch, value)) => switch.bits_of(w) == *value,
        }
    }

    /// The physical value, as [`DecodeTable::decode`].
    #[inline]
    pub fn decode(&self, w: Words) -> f64 {
        self.x.physical(self.x.bits_of(w))
    }

    /// The bits as on the wire, as [`DecodeTable::decode_bits`].
    #[inline]
    pub fn bits(&self, w: Words) -> u64 {
        self.x.bits_of(w)
    }
}

/// What the frame lookup needs per slot, kept apart from the names so the
/// hot data stays in a few cache lines.
#[derive(Clone, Copy, Debug)]
struct HotMessage {
    id: u32,
    is_extended: bool,
    dlc: u8,
}

#[derive(Clone, Debug)]
struct MessageInfo {
    name: String,
    id: CanId,
    /// Why the message's multiplexing is extended (not decoded), if it is.
    extended_mux: Option<(String, MultiplexIndicator)>,
    signals: Vec<SignalInfo>,
}

#[derive(Clone, Debug)]
struct SignalInfo {
    name: String,
    unit: String,
    indicator: MultiplexIndicator,
    /// Index into `DecodeTable::mux_conditions` for an `m<k>` signal of
    /// simple multiplexing, else `NO_MUX`.
    mux: u32,
    /// The DBC's factor and offset as written, for `chainrig decode`'s
    /// cantools-exact arithmetic (the extractor holds the replay form).
    factor: f64,
    offset: f64,
    /// The signal's value table (`VAL_`): raw value → label, sorted by value.
    labels: Vec<(i64, String)>,
    /// Index into `DecodeTable::extractors`, or why the signal cannot be
    /// decoded. Kept as a reason rather than failing the whole file, so a DBC
    /// shared with other tools (CAN FD frames, odd layouts in messages the rig
    /// never uses) still loads.
    compiled: Result<u32, String>,
}

/// A DBC compiled for decoding. Built once at startup; cheap to share
/// (`&DecodeTable` everywhere, or an `Arc`).
#[derive(Clone, Debug)]
pub struct DecodeTable {
    file: String,
    standard: Box<[u16]>,
    /// Sorted by id for binary search; extended ids are too sparse for an
    /// array and rare on this rig.
    extended: Vec<(u32, u16)>,
    hot: Vec<HotMessage>,
    extractors: Vec<Extractor>,
    /// (switch extractor, mux value) of each bound `m<k>` signal.
    mux_conditions: Vec<(u32, u64)>,
    messages: Vec<MessageInfo>,
}

impl DecodeTable {
    /// Parses `text` and compiles every message. `source` (usually the file
    /// name) is carried into every error.
    pub fn from_dbc_str(text: &str, source: &str) -> Result<DecodeTable, DbcLoadError> {
        let dbc = Dbc::try_from(text).map_err(|e| parse_error(e, source))?;
        compile(&dbc, source)
    }

    /// The DBC file name this table was loaded from.
    pub fn source(&self) -> &str {
        &self.file
    }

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

    pub fn is_extended(&self, sig: SignalRef) -> bool {
        self.hot[usize::from(sig.slot)].is_extended
    }

    /// The message length the DBC declares; a shorter frame does not carry
    /// the signal.
    pub fn expected_dlc(&self, sig: SignalRef) -> u8 {
        self.hot[usize::from(sig.slot)].dlc
    }

    pub fn message_name(&self, sig: SignalRef) -> &str {
        &self.messages[usize::from(sig.slot)].name
    }

    pub fn signal_name(&self, sig: SignalRef) -> &str {
        &self.signal_info(sig).name
    }

    /// The unit string exactly as written in the DBC (e.g. "N.m", "rpm").
    pub fn unit(&self, sig: SignalRef) -> &str {
        &self.signal_info(sig).unit
    }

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

    fn signal_info(&self, sig: SignalRef) -> &SignalInfo {
        self.messages[usize::from(sig.slot)]
            .signals
            .iter()
            .find(|s| s.compiled == Ok(sig.signal))
            .expect("a SignalRef always names a compiled signal of its own table")
    }

    /// Hot path: the message slot for a received frame's id, if the DBC
    /// knows it.
    #[inline]
    pub fn slot(&self, id: u32, is_extended: bool) -> Option<u16> {
        if is_extended {
            let i = self
                .extended
                .binary_search_by_key(&id, |&(ext, _)| ext)
                .ok()?;
            Some(self.extended[i].1)
        } else {
            match self.standard.get(id as usize) {
                Some(&slot) if slot != NO_SLOT => Some(slot),
                _ => None,
            }
        }
    }

    /// Hot path: whether a frame carries the signal: always for a plain
    /// signal, when the switch reads its value for an `m<k>` one.
    #[inline]
    pub fn carries(&self, sig: SignalRef, data: &[u8; 8]) -> bool {
        if sig.mux == NO_MUX {
            return true;
        }
        let (switch, value) = self.mux_conditions[sig.mux as usize];
        self.extractors[switch as usize].bits(data) == value
    }

    /// Hot path: the physical value (`raw * factor + offset`).
    #[inline]
    pub fn decode(&self, sig: SignalRef, data: &[u8; 8]) -> f64 {
        let x = &self.extractors[sig.signal as usize];
        x.physical(x.bits(data))
    }

    /// The signal's own copy of what decoding it takes, for a per-frame
    /// loop that should not look anything up (see [`CompiledSignal`]).
    pub fn compiled(&self, sig: SignalRef) -> CompiledSignal {
        CompiledSignal {
            x: self.extractors[sig.signal as usize],
            switch: (sig.mux != NO_MUX).then(|| {
                let (switch, value) = self.mux_conditions[sig.mux as usize];
                (self.extractors[switch as usize], value)
            }),
        }
    }

    /// The raw value, sign-extended for signed signals.
    #[inline]
    pub fn decode_raw(&self, sig: SignalRef, data: &[u8; 8]) -> RawValue {
        let x = &self.extractors[sig.signal as usize];
        let bits = x.bits(data);
        match x.kind {
            Kind::Unsigned => RawValue::Unsigned(bits),
            Kind::Signed => RawValue::Signed(x.sign_extend(bits)),
            Kind::F32 | Kind::F64 => RawValue::Float(x.raw_as_f64(bits)),
        }
    }

    /// The signal's bits as on the wire, zero-extended. This is what rolling
    /// counters and status bit fields want: no sign, no scaling.
    #[inline]
    pub fn decode_bits(&self, sig: SignalRef, data: &[u8; 8]) -> u64 {
        self.extractors[sig.signal as usize].bits(data)
    }

    /// [`decode`](Self::decode) after checking that `frame` actually carries
    /// the signal: same id and id kind, a data frame, and at least the DLC
    /// the DBC declares. `None` otherwise.
    #[inline]
    pub fn decode_frame(&self, sig: SignalRef, frame: &Frame) -> Option<f64> {
        let hot = &self.hot[usize::from(sig.slot)];
        let carries = !frame.is_rtr
            && !frame.is_error
            && frame.id == hot.id
            && frame.is_extended == hot.is_extended
            && frame.dlc >= hot.dlc
            && self.carries(sig, &frame.data);
        carries.then(|| self.decode(sig, &frame.data))
    }

    /// A zeroed data frame of the signal's message (id, id kind and DLC set),
    /// for the virtual rig to fill with [`encode`](Self::encode).
    pub fn empty_frame(&self, sig: SignalRef, timestamp_ns: u64) -> Frame {
        let hot = &self.hot[usize::from(sig.slot)];
        Frame {
            timestamp_ns,
            id: hot.id,
            is_extended: hot.is_extended,
            dlc: hot.dlc,
            ..Frame::default()
        }
    }

    /// Writes `physical` into the signal's bits of `data`, leaving every
    /// other bit alone.
    ///
    /// Integer signals get the nearest raw value (halves away from zero),
    /// **saturated** to the signal's raw range — an out-of-range setpoint
    /// becomes the largest sendable one rather than wrapping to the opposite
    /// sign; NaN encodes as raw 0. Float signals store `(physical - offset) /
    /// factor` as f32/f64 without saturation (f32 overflow gives ±inf).
    pub fn encode(&self, sig: SignalRef, physical: f64, data: &mut [u8; 8]) {
        let x = &self.extractors[sig.signal as usize];
        x.put_bits(x.physical_to_bits(physical), data);
    }
}

fn parse_error(error: DbcError, file: &str) -> DbcLoadError {
    match error {
        DbcError::Pest(pest) => {
            // can-dbc does not re-export pest's `LineColLocation`, so it
            // cannot be matched without depending on pest ourselves. The
            // rendered error starts with ` --> line:col`; should that format
            // ever change, only the position is lost, not the error.
            let rendered = pest.to_string();
            let (line, column) = rendered
                .lines()
                .find_map(|l| l.trim_start().strip_prefix("--> "))
                .and_then(|pos| {
                    let (rest, col) = pos.rsplit_once(':')?;
                    let line = rest.rsplit(':').next()?;
                    Some((line.trim().parse().ok()?, col.trim().parse().ok()?))
                })
                .map_or((None, None), |(l, c)| (Some(l), Some(c)));
            let mut message = pest.variant.message().into_owned();
            // At the top level pest lists every statement rule; that list
            // helps nobody find a missing colon.
            if message.starts_with("expected EOI") {
                message = "not a valid DBC statement (check the keyword, colons, \
                           quotes and numbers on this line)"
                    .to_string();
            }
            DbcLoadError::Syntax {
                file: file.to_string(),
                line,
                column,
                message,
                text: pest.line().to_string(),
            }
        }
        other => DbcLoadError::Invalid {
            file: file.to_string(),
            message: other.to_string(),
        },
    }
}

fn indicator_text(indicator: MultiplexIndicator) -> Option<String> {
    match indicator {
        MultiplexIndicator::Plain => None,
        MultiplexIndicator::Multiplexor => Some("M".to_string()),
        MultiplexIndicator::MultiplexedSignal(n) => Some(format!("m{n}")),
        MultiplexIndicator::MultiplexorAndMultiplexedSignal(n) => Some(format!("m{n}M")),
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
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../rig-configs/reference-rig.dbc");

    fn reference() -> DecodeTable {
        DecodeTable::from_dbc_str(REFERENCE, "reference-rig.dbc").expect("reference DBC loads")
    }

    fn header() -> String {
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: Node\n\n".to_string()
    }

    /// A DBC with one message `Probe` (0x123) holding the given signal lines.
    fn probe_dbc(dlc: u64, signal_lines: &[String], extra: &str) -> String {
        let mut text = header();
        text.push_str(&format!("BO_ 291 Probe: {dlc} Node\n"));
        for line in signal_lines {
            text.push_str(&format!(" {line}\n"));
        }
        text.push('\n');
        text.push_str(extra);
        text
    }

    fn signal_line(
        name: &str,
        start: u64,
        size: u64,
        motorola: bool,
        signed: bool,
        factor: f64,
        offset: f64,
    ) -> String {
        format!(
            "SG_ {name} : {start}|{size}@{}{} ({factor:?},{offset:?}) [0|0] \"u\" Node",
            if motorola { 0 } else { 1 },
            if signed { '-' } else { '+' },
        )
    }

    // ---- the independent model ----------------------------------------------
    //
    // These helpers follow the DBC bit numbering one bit at a time, the way
    // the format is specified, and share nothing with the decoder's
    // byte-order views and shifts. If both agree on random layouts, the
    // shift/mask arithmetic is right.

    /// The DBC bit numbers a signal occupies, LSB first.
    fn spec_positions(start: u64, size: u64, motorola: bool) -> Vec<u64> {
        if !motorola {
            return (start..start + size).collect();
        }
        let mut msb_first = Vec::new();
        let mut pos = start;
        for _ in 0..size {
            msb_first.push(pos);
            // Down within the byte; from bit 0 on to bit 7 of the next byte.
            pos = if pos.is_multiple_of(8) {
                pos + 15
            } else {
                pos - 1
            };
        }
        msb_first.reverse();
        msb_first
    }

    /// How many bits a signal starting at `start` can have in 8 bytes.
    fn capacity(start: u64, motorola: bool) -> u64 {
        let mut n = 0;
        while spec_positions(start, n + 1, motorola)
            .iter()
            .all(|&p| p < 64)
            && n < 64
        {
            n += 1;
        }
        n
    }

    fn get_bit(data: &[u8; 8], pos: u64) -> u64 {
        u64::from(data[(pos / 8) as usize] >> (pos % 8)) & 1
    }

    fn set_bit(data: &mut [u8; 8], pos: u64, value: u64) {
        let byte = &mut data[(pos / 8) as usize];
        if value & 1 == 1 {
            *byte |= 1 << (pos % 8);
        } else {
            *byte &= !(1 << (pos % 8));
        }
    }

    fn spec_encode(data: &mut [u8; 8], positions: &[u64], raw: u64) {
        for (i, &pos) in positions.iter().enumerate() {
            set_bit(data, pos, raw >> i);
        }
    }

    fn spec_decode(data: &[u8; 8], positions: &[u64]) -> u64 {
        positions
            .iter()
            .enumerate()
            .map(|(i, &pos)| get_bit(data, pos) << i)
            .sum()
    }

    /// Two's complement by arithmetic rather than by shifting.
    fn spec_signed(bits: u64, size: u64) -> i64 {
        if (bits >> (size - 1)) & 1 == 1 {
            (i128::from(bits) - (1i128 << size)) as i64
        } else {
            bits as i64
        }
    }

    fn mask(size: u64) -> u64 {
        if size == 64 {
            u64::MAX
        } else {
            (1 << size) - 1
        }
    }

    #[derive(Clone, Debug)]
    struct Layout {
        start: u64,
        size: u64,
        motorola: bool,
        signed: bool,
    }

    fn layout() -> impl Strategy<Value = Layout> {
        let any_fit =
            (0u64..64, any::<bool>(), any::<bool>()).prop_flat_map(|(start, motorola, signed)| {
                (1..=capacity(start, motorola)).prop_map(move |size| Layout {
                    start,
                    size,
                    motorola,
                    signed,
                })
            });
        // Full-width signals have exactly one start bit per byte order, so
        // uniform sampling would almost never try them.
        let full = (any::<bool>(), any::<bool>()).prop_map(|(motorola, signed)| Layout {
            start: if motorola { 7 } else { 0 },
            size: 64,
            motorola,
            signed,
        });
        prop_oneof![6 => any_fit, 1 => full]
    }

    fn factor() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(1.0),
            Just(0.1),
            Just(0.01),
            Just(0.001),
            Just(0.0001),
            Just(0.0054931640625),
            Just(-0.5),
            1e-6f64..1e3,
            -1e3f64..-1e-6,
        ]
    }

    fn offset() -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), -1e4f64..1e4]
    }

    fn raw_bits() -> impl Strategy<Value = u64> {
        prop_oneof![
            any::<u64>(),
            (-1000i64..1000).prop_map(|v| v as u64),
            Just(0u64),
            Just(u64::MAX),
            // The sign bit alone (most negative value) for every size.
            (1u64..=64).prop_map(|s| 1u64 << (s - 1)),
        ]
    }

    fn bit_differs_outside(a: &[u8; 8], b: &[u8; 8], positions: &[u64]) -> Option<u64> {
        (0..64).find(|p| !positions.contains(p) && get_bit(a, *p) != get_bit(b, *p))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// Independent encoder → decoder gives back the raw value and the
        /// physical value, whatever the other bits hold; the public encoder
        /// writes only the signal's bits and inverts the decoder.
        #[test]
        fn integer_signals_decode_what_the_spec_encodes(
            l in layout(),
            factor in factor(),
            offset in offset(),
            raw in raw_bits(),
            fill in any::<[u8; 8]>(),
            background in any::<[u8; 8]>(),
        ) {
            let line = signal_line("S", l.start, l.size, l.motorola, l.signed, factor, offset);
            let text = probe_dbc(8, &[line], "");
            let table = DecodeTable::from_dbc_str(&text, "prop.dbc").unwrap();
            let sig = table.signal("Probe", "S").unwrap();
            let positions = spec_positions(l.start, l.size, l.motorola);
            let bits = raw & mask(l.size);

            let mut data = fill;
            spec_encode(&mut data, &positions, bits);
            let mut inverted = fill.map(|b| !b);
            spec_encode(&mut inverted, &positions, bits);

            prop_assert_eq!(table.decode_bits(sig, &data), bits);
            prop_assert_eq!(table.decode_bits(sig, &inverted), bits);
            let expected_raw = if l.signed {
                RawValue::Signed(spec_signed(bits, l.size))
            } else {
                RawValue::Unsigned(bits)
            };
            prop_assert_eq!(table.decode_raw(sig, &data), expected_raw);
            prop_assert_eq!(table.decode_raw(sig, &inverted), expected_raw);

            let raw_f = match expected_raw {
                RawValue::Signed(v) => v as f64,
                RawValue::Unsigned(v) => v as f64,
                RawValue::Float(_) => unreachable!(),
            };
            let expected = raw_f * factor + offset;
            let physical = table.decode(sig, &data);
            // The decoder's compiled copy reads the same bits into the same value.
            let compiled = table.compiled(sig);
            for d in [&data, &inverted] {
                prop_assert_eq!(compiled.bits(Words::of(d)), bits);
                prop_assert_eq!(compiled.decode(Words::of(d)).to_bits(), table.decode(sig, d).to_bits());
                prop_assert!(compiled.carries(Words::of(d)));
            }
            let tolerance = 4.0 * f64::EPSILON * ((raw_f * factor).abs() + offset.abs());
            prop_assert!(
                (physical - expected).abs() <= tolerance,
                "decoded {physical}, expected {expected}"
            );
            prop_assert_eq!(table.decode(sig, &inverted).to_bits(), physical.to_bits());

            let mut out = background;
            table.encode(sig, physical, &mut out);
            prop_assert_eq!(bit_differs_outside(&out, &background, &positions), None);
            // Where f64 carries the raw value exactly, encode(decode(x)) == x.
            let exact = raw_f.abs() <= 2f64.powi(40) && (offset / factor).abs() <= 2f64.powi(40);
            if exact {
                prop_assert_eq!(spec_decode(&out, &positions), bits);
                prop_assert_eq!(table.decode(sig, &out).to_bits(), physical.to_bits());
            }
        }

        /// IEEE float and double signals, both byte orders, every start bit
        /// that fits.
        #[test]
        fn float_signals_decode_what_the_spec_encodes(
            (double, motorola, start) in (any::<bool>(), any::<bool>()).prop_flat_map(|(double, motorola)| {
                let size = if double { 64 } else { 32 };
                let starts: Vec<u64> = (0..64).filter(|&s| capacity(s, motorola) >= size).collect();
                (Just(double), Just(motorola), proptest::sample::select(starts))
            }),
            raw in any::<u64>(),
            fill in any::<[u8; 8]>(),
        ) {
            let size = if double { 64 } else { 32 };
            let bits = raw & mask(size);
            let value = if double {
                f64::from_bits(bits)
            } else {
                f64::from(f32::from_bits(bits as u32))
            };
            prop_assume!(!value.is_nan());
            let line = signal_line("F", start, size, motorola, true, 1.0, 0.0);
            let valtype = format!("SIG_VALTYPE_ 291 F : {};\n", if double { 2 } else { 1 });
            let table = DecodeTable::from_dbc_str(&probe_dbc(8, &[line], &valtype), "f.dbc").unwrap();
            let sig = table.signal("Probe", "F").unwrap();
            let positions = spec_positions(start, size, motorola);

            let mut data = fill;
            spec_encode(&mut data, &positions, bits);
            prop_assert_eq!(table.decode(sig, &data).to_bits(), value.to_bits());
            prop_assert_eq!(table.compiled(sig).decode(Words::of(&data)).to_bits(), value.to_bits());
            prop_assert_eq!(table.decode_raw(sig, &data), RawValue::Float(value));

            let mut out = fill.map(|b| !b);
            table.encode(sig, value, &mut out);
            prop_assert_eq!(spec_decode(&out, &positions), bits);
            prop_assert_eq!(bit_differs_outside(&out, &fill.map(|b| !b), &positions), None);
        }

        /// A signal is accepted exactly when every one of its bits lies in
        /// the message's declared bytes, and then decodes from there.
        #[test]
        fn signals_are_accepted_iff_they_fit_the_message(
            start in 0u64..80,
            size in 1u64..=72,
            motorola in any::<bool>(),
            dlc in 0u64..=8,
            raw in any::<u64>(),
            fill in any::<[u8; 8]>(),
        ) {
            let line = signal_line("S", start, size, motorola, false, 1.0, 0.0);
            let table = DecodeTable::from_dbc_str(&probe_dbc(dlc, &[line], ""), "fit.dbc").unwrap();
            let positions = spec_positions(start, size, motorola);
            let fits = size <= 64 && positions.iter().all(|&p| p < 8 * dlc);
            match table.signal("Probe", "S") {
                Ok(sig) => {
                    prop_assert!(fits, "accepted a signal outside the message");
                    prop_assert_eq!(u64::from(table.expected_dlc(sig)), dlc);
                    let bits = raw & mask(size);
                    let mut data = fill;
                    spec_encode(&mut data, &positions, bits);
                    prop_assert_eq!(table.decode_bits(sig, &data), bits);
                }
                Err(DbcLoadError::SignalUnusable { .. }) => prop_assert!(!fits, "refused a signal that fits"),
                Err(other) => prop_assert!(false, "unexpected error {other}"),
            }
        }
    }

    // ---- hand-worked frames -----------------------------------------------

    /// −12.3456 N·m is raw −123456 = 0xFFFE1DC0 (two's complement of
    /// 0x0001E240), little-endian C0 1D FE FF; Counter 200 = 0xC8 in byte 4;
    /// Status 2 (fault) in byte 5.
    const TORQUE_IN_FRAME: [u8; 8] = [0xC0, 0x1D, 0xFE, 0xFF, 0xC8, 0x02, 0x00, 0x00];

    #[test]
    fn torque_in_frame_decodes_exactly() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let counter = t.signal("TorqueIn", "Counter").unwrap();
        let status = t.signal("TorqueIn", "Status").unwrap();

        assert_eq!(t.decode(torque, &TORQUE_IN_FRAME), -12.3456);
        // Why the table divides by 10000 instead of multiplying by 0.0001:
        assert_ne!(-123456.0 * 0.0001, -12.3456);
        assert_eq!(
            t.decode_raw(torque, &TORQUE_IN_FRAME),
            RawValue::Signed(-123456)
        );
        assert_eq!(t.decode(counter, &TORQUE_IN_FRAME), 200.0);
        assert_eq!(t.decode_bits(counter, &TORQUE_IN_FRAME), 200);
        assert_eq!(t.decode(status, &TORQUE_IN_FRAME), 2.0);
        assert_eq!(
            t.decode_bits(status, &TORQUE_IN_FRAME) & 0b10,
            0b10,
            "fault bit"
        );
        assert_eq!(
            t.decode_bits(status, &TORQUE_IN_FRAME) & 0b01,
            0,
            "no overload"
        );
        assert_eq!(t.unit(torque), "N.m");
        assert_eq!(t.message_id(torque), 0x101);
        assert!(!t.is_extended(torque));
        assert_eq!(t.expected_dlc(torque), 8);
        assert_eq!(t.message_name(status), "TorqueIn");
        assert_eq!(t.signal_name(status), "Status");
    }

    #[test]
    fn torque_in_frame_encodes_to_the_hand_worked_bytes() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let mut frame = t.empty_frame(torque, 42);
        t.encode(torque, -12.3456, &mut frame.data);
        t.encode(
            t.signal("TorqueIn", "Counter").unwrap(),
            200.0,
            &mut frame.data,
        );
        t.encode(
            t.signal("TorqueIn", "Status").unwrap(),
            2.0,
            &mut frame.data,
        );
        assert_eq!(frame.data, TORQUE_IN_FRAME);
        assert_eq!((frame.id, frame.is_extended, frame.dlc), (0x101, false, 8));
        assert_eq!(frame.timestamp_ns, 42);
        assert_eq!(t.decode_frame(torque, &frame), Some(-12.3456));
    }

    /// 123.456 rpm is raw 123456 = 0x0001E240 → 40 E2 01 00; 90° is
    /// 90 / (360/65536) = 16384 = 0x4000 → 00 40; Counter 7; Status 0.
    #[test]
    fn speed_in_frame_decodes_exactly() {
        let t = reference();
        let data = [0x40, 0xE2, 0x01, 0x00, 0x00, 0x40, 0x07, 0x00];
        assert_eq!(
            t.decode(t.signal("SpeedIn", "Speed").unwrap(), &data),
            123.456
        );
        assert_eq!(t.decode(t.signal("SpeedIn", "Angle").unwrap(), &data), 90.0);
        assert_eq!(
            t.decode(t.signal("SpeedIn", "Counter").unwrap(), &data),
            7.0
        );
        assert_eq!(t.decode(t.signal("SpeedIn", "Status").unwrap(), &data), 0.0);
        let last_count = [0, 0, 0, 0, 0xFF, 0xFF, 0, 0];
        assert_eq!(
            t.decode(t.signal("SpeedOut", "Angle").unwrap(), &last_count),
            359.9945068359375
        );
    }

    /// 1500 rpm at 0.01 rpm/bit is 150000 = 0x000249F0 → F0 49 02 00;
    /// Enable is bit 0 of byte 4; Counter 3 in byte 6.
    #[test]
    fn drive_command_encodes_to_the_hand_worked_bytes() {
        let t = reference();
        let setpoint = t.signal("DriveCommand", "SpeedSetpoint").unwrap();
        let mut data = [0; 8];
        t.encode(setpoint, 1500.0, &mut data);
        t.encode(t.signal("DriveCommand", "Enable").unwrap(), 1.0, &mut data);
        t.encode(t.signal("DriveCommand", "Counter").unwrap(), 3.0, &mut data);
        assert_eq!(data, [0xF0, 0x49, 0x02, 0x00, 0x01, 0x00, 0x03, 0x00]);
        assert_eq!(t.message_id(setpoint), 0x201);
    }

    #[test]
    fn reference_rig_has_every_message_of_the_protocol_table() {
        let t = reference();
        for (message, signal, id) in [
            ("TorqueIn", "Torque", 0x101),
            ("TorqueOut", "Status", 0x102),
            ("SpeedIn", "Angle", 0x111),
            ("SpeedOut", "Counter", 0x112),
            ("DriveCommand", "Enable", 0x201),
            ("BrakeCommand", "TorqueSetpoint", 0x202),
            ("DriveStatus", "Fault", 0x181),
            ("BrakeStatus", "State", 0x182),
        ] {
            let sig = t.signal(message, signal).unwrap();
            assert_eq!(t.message_id(sig), id, "{message}");
            assert_eq!(t.expected_dlc(sig), 8, "{message}");
            assert_eq!(t.slot(id, false), Some(sig.slot()), "{message}");
        }
    }

    /// Motorola signals worked bit by bit.
    ///
    /// `A : 7|16@0+` has its MSB at byte 0 bit 7, so 0x1234 is 12 34.
    /// `B : 13|12@0- (0.5,0)` starts at byte 1 bit 5: bits 5..0 of byte 1
    /// hold the top six bits, bits 7..2 of byte 2 the low six. −100 in 12-bit
    /// two's complement is 0xF9C = 111110 011100 → byte 1 = 0x3E,
    /// byte 2 = 0b0111_0000 = 0x70; physical −50.
    /// `C : 27|8@0+` straddles bytes 3 and 4: 0xA5 → low nibble of byte 3
    /// = 0xA, high nibble of byte 4 = 0x5.
    #[test]
    fn motorola_signals_decode_the_hand_worked_bytes() {
        let lines = [
            "SG_ A : 7|16@0+ (1,0) [0|0] \"\" Node".to_string(),
            "SG_ B : 13|12@0- (0.5,0) [0|0] \"\" Node".to_string(),
            "SG_ C : 27|8@0+ (1,0) [0|0] \"\" Node".to_string(),
        ];
        let t = DecodeTable::from_dbc_str(&probe_dbc(8, &lines, ""), "moto.dbc").unwrap();
        let a = t.signal("Probe", "A").unwrap();
        let b = t.signal("Probe", "B").unwrap();
        let c = t.signal("Probe", "C").unwrap();

        assert_eq!(
            t.decode(a, &[0x12, 0x34, 0, 0, 0, 0, 0, 0]),
            f64::from(0x1234)
        );
        let b_frame = [0x00, 0x3E, 0x70, 0, 0, 0, 0, 0];
        assert_eq!(t.decode_raw(b, &b_frame), RawValue::Signed(-100));
        assert_eq!(t.decode(b, &b_frame), -50.0);
        assert_eq!(
            t.decode(c, &[0, 0, 0, 0x0A, 0x50, 0, 0, 0]),
            f64::from(0xA5)
        );

        let mut data = [0; 8];
        t.encode(a, f64::from(0x1234), &mut data);
        t.encode(b, -50.0, &mut data);
        t.encode(c, f64::from(0xA5), &mut data);
        assert_eq!(data, [0x12, 0x34 | 0x3E, 0x70, 0x0A, 0x50, 0, 0, 0]);
    }

    /// 1.5f32 is 0x3FC00000; 1.0f64 is 0x3FF0000000000000.
    #[test]
    fn ieee_signals_decode_the_hand_worked_bytes() {
        let lines = [
            "SG_ Le : 0|32@1- (1,0) [0|0] \"\" Node".to_string(),
            "SG_ Be : 39|32@0- (1,0) [0|0] \"\" Node".to_string(),
        ];
        let valtypes = "SIG_VALTYPE_ 291 Le : 1;\nSIG_VALTYPE_ 291 Be : 1;\n";
        let t = DecodeTable::from_dbc_str(&probe_dbc(8, &lines, valtypes), "f.dbc").unwrap();
        let data = [0x00, 0x00, 0xC0, 0x3F, 0x3F, 0xC0, 0x00, 0x00];
        assert_eq!(t.decode(t.signal("Probe", "Le").unwrap(), &data), 1.5);
        assert_eq!(t.decode(t.signal("Probe", "Be").unwrap(), &data), 1.5);

        let line = "SG_ D : 7|64@0- (1,0) [0|0] \"\" Node".to_string();
        let t =
            DecodeTable::from_dbc_str(&probe_dbc(8, &[line], "SIG_VALTYPE_ 291 D : 2;\n"), "d.dbc")
                .unwrap();
        let d = t.signal("Probe", "D").unwrap();
        assert_eq!(t.decode(d, &[0x3F, 0xF0, 0, 0, 0, 0, 0, 0]), 1.0);
    }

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
    fn encode_rounds_and_saturates() {
        let t = reference();
        let counter = t.signal("TorqueIn", "Counter").unwrap();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let enable = t.signal("DriveCommand", "Enable").unwrap();
        let raw_after = |sig, x: f64| {
            let mut data = [0; 8];
            t.encode(sig, x, &mut data);
            t.decode_raw(sig, &data)
        };
        assert_eq!(raw_after(counter, 199.5), RawValue::Unsigned(200));
        assert_eq!(raw_after(counter, 300.0), RawValue::Unsigned(255));
        assert_eq!(raw_after(counter, -5.0), RawValue::Unsigned(0));
        assert_eq!(raw_after(counter, f64::NAN), RawValue::Unsigned(0));
        assert_eq!(raw_after(enable, 0.6), RawValue::Unsigned(1));
        assert_eq!(raw_after(enable, 7.0), RawValue::Unsigned(1));
        assert_eq!(
            raw_after(torque, 1e9),
            RawValue::Signed(i64::from(i32::MAX))
        );
        assert_eq!(
            raw_after(torque, -1e9),
            RawValue::Signed(i64::from(i32::MIN))
        );
        assert_eq!(
            raw_after(torque, f64::INFINITY),
            RawValue::Signed(i64::from(i32::MAX))
        );
        assert_eq!(raw_after(torque, -0.00004), RawValue::Signed(0));
        assert_eq!(raw_after(torque, -0.00005), RawValue::Signed(-1));

        let lines = [
            signal_line("S64", 0, 64, false, true, 1.0, 0.0),
            signal_line("U64", 7, 64, true, false, 1.0, 0.0),
        ];
        let wide = DecodeTable::from_dbc_str(&probe_dbc(8, &lines[..1], ""), "w.dbc").unwrap();
        let s64 = wide.signal("Probe", "S64").unwrap();
        let mut data = [0; 8];
        wide.encode(s64, 1e300, &mut data);
        assert_eq!(wide.decode_raw(s64, &data), RawValue::Signed(i64::MAX));
        wide.encode(s64, -1e300, &mut data);
        assert_eq!(wide.decode_raw(s64, &data), RawValue::Signed(i64::MIN));
        let wide = DecodeTable::from_dbc_str(&probe_dbc(8, &lines[1..], ""), "w.dbc").unwrap();
        let u64_sig = wide.signal("Probe", "U64").unwrap();
        wide.encode(u64_sig, 1e300, &mut data);
        assert_eq!(
            wide.decode_raw(u64_sig, &data),
            RawValue::Unsigned(u64::MAX)
        );

        let line = signal_line("S60", 0, 60, false, true, 1.0, 0.0);
        let t60 = DecodeTable::from_dbc_str(&probe_dbc(8, &[line], ""), "w.dbc").unwrap();
        let s60 = t60.signal("Probe", "S60").unwrap();
        let mut data = [0xFF; 8];
        t60.encode(s60, 1e30, &mut data);
        assert_eq!(t60.decode_raw(s60, &data), RawValue::Signed((1 << 59) - 1));
        assert_eq!(data[7] >> 4, 0xF, "bits above the signal untouched");
    }

    #[test]
    fn frame_lookup_and_frame_checks() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let torque_out = t.signal("TorqueOut", "Torque").unwrap();
        assert_eq!(t.slot(0x101, false), Some(torque.slot()));
        assert_eq!(t.slot(0x102, false), Some(torque_out.slot()));
        assert_ne!(torque.slot(), torque_out.slot());
        assert_eq!(t.slot(0x101, true), None);
        assert_eq!(t.slot(0x7FF, false), None);
        assert_eq!(t.slot(0x800, false), None);
        assert_eq!(t.slot(u32::MAX, false), None);

        let frame = Frame {
            id: 0x101,
            dlc: 8,
            data: TORQUE_IN_FRAME,
            ..Frame::default()
        };
        assert_eq!(t.decode_frame(torque, &frame), Some(-12.3456));
        assert_eq!(t.decode_frame(torque_out, &frame), None, "other id");
        let short = Frame { dlc: 6, ..frame };
        assert_eq!(t.decode_frame(torque, &short), None, "short frame");
        let rtr = Frame {
            is_rtr: true,
            ..frame
        };
        assert_eq!(t.decode_frame(torque, &rtr), None, "remote frame");
        let extended = Frame {
            is_extended: true,
            ..frame
        };
        assert_eq!(t.decode_frame(torque, &extended), None, "extended id");
    }

    #[test]
    fn extended_ids_are_looked_up_separately() {
        // 0x18FEF100 with bit 31 set, as DBC files write extended ids.
        let id = 0x18FE_F100u32;
        let text = format!(
            "{}BO_ {} Ext: 8 Node\n SG_ V : 0|8@1+ (1,0) [0|0] \"\" Node\n\n\
             BO_ 256 Std: 8 Node\n SG_ W : 0|8@1+ (1,0) [0|0] \"\" Node\n",
            header(),
            id | 1 << 31
        );
        let t = DecodeTable::from_dbc_str(&text, "ext.dbc").unwrap();
        let v = t.signal("Ext", "V").unwrap();
        let w = t.signal("Std", "W").unwrap();
        assert_eq!((t.message_id(v), t.is_extended(v)), (id, true));
        assert_eq!(t.slot(id, true), Some(v.slot()));
        assert_eq!(t.slot(id, false), None);
        assert_eq!(t.slot(0x100, true), None);
        assert_eq!(t.slot(0x100, false), Some(w.slot()));
    }

    fn mux_dbc() -> String {
        format!(
            "{}BO_ 257 TorqueIn: 8 Node\n\
             \x20SG_ Mux M : 0|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ X m1 : 8|16@1+ (1,0) [0|0] \"\" Node\n\
             \x20SG_ Plain : 56|8@1+ (1,0) [0|0] \"\" Node\n\n\
             BO_ 258 TorqueOut: 8 Node\n\
             \x20SG_ Torque : 0|32@1- (0.0001,0) [0|0] \"N.m\" Node\n",
            header()
        )
    }

    #[test]
    fn simple_multiplexing_decodes_switch_muxed_and_plain_signals() {
        let t = DecodeTable::from_dbc_str(&mux_dbc(), "mux.dbc").expect("the file itself loads");
        let x = t.signal("TorqueIn", "X").unwrap();
        let mux = t.signal("TorqueIn", "Mux").unwrap();
        let plain = t.signal("TorqueIn", "Plain").unwrap();
        assert!(x.is_multiplexed() && !mux.is_multiplexed() && !plain.is_multiplexed());
        let frame = |switch: u8| Frame {
            id: 0x101,
            dlc: 8,
            // X = 0x1234 little-endian at bit 8, Plain = 0x56 at byte 7.
            data: [switch, 0x34, 0x12, 0, 0, 0, 0, 0x56],
            ..Frame::default()
        };
        assert_eq!(t.decode_frame(x, &frame(1)), Some(f64::from(0x1234)));
        assert_eq!(
            t.decode_frame(x, &frame(2)),
            None,
            "mux value 2 does not carry X"
        );
        assert_eq!(t.decode_frame(mux, &frame(2)), Some(2.0));
        assert_eq!(t.decode_frame(plain, &frame(2)), Some(f64::from(0x56)));
        assert!(t.signal("TorqueOut", "Torque").is_ok());
        // The decoder's compiled copy follows the switch the same way.
        let cx = t.compiled(x);
        assert!(cx.carries(Words::of(&frame(1).data)));
        assert!(!cx.carries(Words::of(&frame(2).data)));
        assert_eq!(cx.decode(Words::of(&frame(1).data)), f64::from(0x1234));
        assert!(t.compiled(plain).carries(Words::of(&frame(2).data)));
    }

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
            "bad.dbc:11:14: DBC syntax error: expected big_endian or little_endian \
             in ` SG_ B : 8|8@2+ (1,0) [0|0] \"\" Node`"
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
}
