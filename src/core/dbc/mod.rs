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
//! can go wrong, in words for the operator), `compile` (the DBC text into
//! the table), `extract` (a signal's shift, mask and scaling), `bind` (a
//! role's signal bound by name), `hot` (the per-frame path), `catalogue`
//! (what `chainrig decode` reads besides it), `table` (the table itself).
//! This file only names them, so the files import each other one way.

mod bind;
mod catalogue;
mod compile;
mod error;
mod extract;
mod hot;
#[cfg(test)]
mod spec_tests;
mod table;
#[cfg(test)]
mod test_dbc;

pub use bind::SignalRef;
pub use error::{CanId, DbcLoadError};
pub use extract::{CompiledSignal, RawValue, Words};
pub use table::DecodeTable;
