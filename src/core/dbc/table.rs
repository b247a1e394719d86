//! The compiled table itself: the id lookup, the hot per-slot data, the
//! extractors and the names, laid out for the per-frame path. The other
//! files of the folder fill it (`compile`), bind names in it (`bind`) and
//! read it per frame (`hot`).

use can_dbc::MultiplexIndicator;

use crate::core::dbc::error::CanId;
use crate::core::dbc::extract::Extractor;

/// Marks an unused entry in the standard-id lookup array.
pub(super) const NO_SLOT: u16 = u16::MAX;
/// Every 11-bit identifier gets an array entry: 4 KiB buys a lookup with one
/// bounds check and no hashing for the 1 kHz-per-sensor traffic.
pub(super) const STANDARD_IDS: usize = 1 << 11;

/// What the frame lookup needs per slot, kept apart from the names so the
/// hot data stays in a few cache lines.
#[derive(Clone, Copy, Debug)]
pub(super) struct HotMessage {
    pub(super) id: u32,
    pub(super) is_extended: bool,
    pub(super) dlc: u8,
}

#[derive(Clone, Debug)]
pub(super) struct MessageInfo {
    pub(super) name: String,
    pub(super) id: CanId,
    /// Why the message's multiplexing is extended (not decoded), if it is.
    pub(super) extended_mux: Option<(String, MultiplexIndicator)>,
    pub(super) signals: Vec<SignalInfo>,
}

#[derive(Clone, Debug)]
pub(super) struct SignalInfo {
    pub(super) name: String,
    pub(super) unit: String,
    pub(super) indicator: MultiplexIndicator,
    /// Index into `DecodeTable::mux_conditions` for an `m<k>` signal of
    /// simple multiplexing, else `NO_MUX`.
    pub(super) mux: u32,
    /// The DBC's factor and offset as written, for `chainrig decode`'s
    /// cantools-exact arithmetic (the extractor holds the replay form).
    pub(super) factor: f64,
    pub(super) offset: f64,
    /// The signal's value table (`VAL_`): raw value → label, sorted by value.
    pub(super) labels: Vec<(i64, String)>,
    /// Index into `DecodeTable::extractors`, or why the signal cannot be
    /// decoded. Kept as a reason rather than failing the whole file, so a DBC
    /// shared with other tools (CAN FD frames, odd layouts in messages the rig
    /// never uses) still loads.
    pub(super) compiled: Result<u32, String>,
}

/// A DBC compiled for decoding. Built once at startup; cheap to share
/// (`&DecodeTable` everywhere, or an `Arc`).
#[derive(Clone, Debug)]
pub struct DecodeTable {
    pub(super) file: String,
    pub(super) standard: Box<[u16]>,
    /// Sorted by id for binary search; extended ids are too sparse for an
    /// array and rare on this rig.
    pub(super) extended: Vec<(u32, u16)>,
    pub(super) hot: Vec<HotMessage>,
    pub(super) extractors: Vec<Extractor>,
    /// (switch extractor, mux value) of each bound `m<k>` signal.
    pub(super) mux_conditions: Vec<(u32, u64)>,
    pub(super) messages: Vec<MessageInfo>,
}

impl DecodeTable {
    /// The DBC file name this table was loaded from.
    pub fn source(&self) -> &str {
        &self.file
    }
}
