//! What the integration tests share, one module per concern. Every test
//! binary says `mod support;` and uses the part it needs, so the rest is
//! dead code there.
//!
//! - `rig`: the reference rig with a plan of the test's choosing
//!   ([`rig::Plan`]), calibrations, simulated recordings, the directory a
//!   daemon runs from.
//! - `cli`: the built binary, scratch directories, CSV output, the
//!   official Python MCAP reader.
//! - `daemon`: the daemon as a child process and a bare HTTP client.
//! - `multibody`: the multibody model's stage checks both link models run.
//! - `recording`: reading recordings back with our own reader.
//! - `browser`: headless Chromium driven over the DevTools pipe.
//! - `stalls`: stalls of this machine, measured per CPU, so that timing is
//!   judged on what the processes under test were given.
//! - `stand`: the sequencer and either personality of the virtual rig
//!   (reference protocol or CANopen) wired together in simulated time.
//! - `vcan`: vcan interfaces, a capture socket, rig-sim, and the waits and
//!   safety checks of the vcan suite.
#![allow(dead_code)]

pub mod browser;
pub mod cli;
pub mod daemon;
pub mod multibody;
pub mod recording;
pub mod rig;
pub mod stalls;
pub mod stand;
pub mod vcan;
