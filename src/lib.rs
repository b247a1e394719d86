//! chainrig: data acquisition and comparison for a roller-chain efficiency
//! test stand. See ARCHITECTURE.md for the map.

// Errors here are on cold paths and carry the file, key and text a user
// needs; boxing them all to shave bytes off `Result` would buy nothing.
#![allow(clippy::result_large_err)]
// `unsafe` only where ARCHITECTURE.md names it, each with `allow(unsafe_code)`.
#![deny(unsafe_code)]

pub mod config;
pub mod core;
pub mod daemon;
pub mod io;
pub mod math;
pub mod model;
pub mod report;
pub mod sim;
#[doc(hidden)]
pub mod testing;
