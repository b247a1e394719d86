//! chainrig: data acquisition and comparison for a roller-chain efficiency
//! test stand. See ARCHITECTURE.md for the map.

// Errors here carry the file, key and expected value so every message is
// actionable; they are returned on cold paths, so their size costs nothing.
#![allow(clippy::result_large_err)]

pub mod analyse;
pub mod bearing;
pub mod campaign;
pub mod can;
pub mod cdr;
pub mod config;
pub mod daemon;
pub mod dbc;
pub mod decode;
pub mod events;
pub mod filter;
pub mod frame;
pub mod http;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod recorder;
pub mod replay;
pub mod results;
pub mod rigsim;
pub mod segment;
pub mod sequencer;
pub mod session;
pub mod sim;
pub mod simulate;
pub mod units;
