//! chainrig: data acquisition and comparison for a roller-chain efficiency
//! test stand. See ARCHITECTURE.md for the map.

// Errors here are on cold paths and carry the file, key and text a user
// needs; boxing them all to shave bytes off `Result` would buy nothing.
#![allow(clippy::result_large_err)]

pub mod analyse;
pub mod bearing;
pub mod calibrate;
pub mod campaign;
pub mod can;
pub mod candump;
pub mod cdr;
pub mod compare;
pub mod config;
pub mod daemon;
pub mod dbc;
pub mod decode;
pub mod events;
pub mod filter;
pub mod fit;
pub mod frame;
pub mod grid;
pub mod http;
pub mod inputs;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod recorder;
pub mod recover;
pub mod replay;
pub mod report;
pub mod results;
pub mod rigsim;
pub mod segment;
pub mod sequencer;
pub mod session;
pub mod sim;
pub mod simulate;
pub mod units;
