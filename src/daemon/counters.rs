//! The bus counters the control loop keeps, for `/status` and `/metrics`.

use serde::Serialize;

use crate::io::can::KernelDrops;

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct BusCounters {
    pub frames_rx: u64,
    pub frames_tx: u64,
    pub error_frames: u64,
    pub tx_failed: u64,
    pub frames_per_s: f64,
    pub bus_load_percent: f64,
    pub kernel_drops: KernelDrops,
    pub kernel_drops_since_start: u64,
}

/// Estimated bits on the wire of a classic data frame with `dlc` bytes:
/// 47 bits of framing plus data, plus worst-case-ish stuffing of 1 in 5.
pub fn frame_bits(dlc: u8) -> f64 {
    let raw = 47.0 + 8.0 * f64::from(dlc);
    raw + (raw - 13.0) / 5.0
}
