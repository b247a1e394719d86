//! What the control loop hands the Foxglove thread, and the counters both
//! sides keep.

use std::sync::atomic::{AtomicU64, AtomicUsize};

use crate::core::frame::{Direction, Frame};

/// One message for the live channels, as the recording gets it.
pub(super) enum Msg {
    Frame(Direction, Frame),
    Json(&'static str, u64, Vec<u8>),
}

/// Counters shared by the loop's side and the server.
#[derive(Default)]
pub(super) struct Stats {
    pub(super) clients: AtomicUsize,
    /// Messages the server's thread could not take in time.
    pub(super) dropped: AtomicU64,
    /// Messages clients lost by falling behind the ring, all together.
    pub(super) client_dropped: AtomicU64,
}
