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
//!
//! One concern a file, as quinn-proto splits its connection: `error` (what
//! can go wrong, in words for the operator), `compile` (the parsed DBC into
//! the table), `extract` (a signal's shift, mask and scaling), `bind` (a
//! role's signal bound by name), `hot` (the per-frame path), `catalogue`
//! (what `chainrig decode` reads besides it). This file holds the table.

mod bind;
mod catalogue;
mod compile;
mod error;
mod extract;
mod hot;
#[cfg(test)]
mod spec_tests;
#[cfg(test)]
mod test_dbc;

pub use bind::SignalRef;
pub use error::{CanId, DbcLoadError};
pub use extract::{CompiledSignal, RawValue, Words};

use can_dbc::{Dbc, MultiplexIndicator};

use compile::compile;
use error::parse_error;
use extract::Extractor;

/// Marks an unused entry in the standard-id lookup array.
const NO_SLOT: u16 = u16::MAX;
/// Every 11-bit identifier gets an array entry: 4 KiB buys a lookup with one
/// bounds check and no hashing for the 1 kHz-per-sensor traffic.
const STANDARD_IDS: usize = 1 << 11;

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
}
