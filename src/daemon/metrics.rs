//! `/metrics` in the Prometheus text format, and the bus counters behind it.

use serde::Serialize;

use crate::core::sequencer::SequencerStatus;
use crate::daemon::recorder::RecorderStats;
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

/// The Prometheus text exposition of `/metrics`.
pub fn prometheus(
    iface: &str,
    b: &BusCounters,
    lost: u64,
    plan: &SequencerStatus,
    rec: &RecorderStats,
) -> String {
    use std::fmt::Write as _;
    let mut m = String::with_capacity(2048);
    let i = iface;
    let mut metric = |name: &str, kind: &str, help: &str, labels: &str, v: f64| {
        let _ = writeln!(m, "# HELP {name} {help}\n# TYPE {name} {kind}");
        let _ = writeln!(m, "{name}{{iface=\"{i}\"{labels}}} {v}");
    };
    metric(
        "chainrig_frames_received_total",
        "counter",
        "CAN frames received.",
        "",
        b.frames_rx as f64,
    );
    metric(
        "chainrig_frames_sent_total",
        "counter",
        "Command frames sent.",
        "",
        b.frames_tx as f64,
    );
    metric(
        "chainrig_send_failures_total",
        "counter",
        "Command frames the interface refused.",
        "",
        b.tx_failed as f64,
    );
    metric(
        "chainrig_error_frames_total",
        "counter",
        "CAN error frames received.",
        "",
        b.error_frames as f64,
    );
    metric(
        "chainrig_lost_frames_total",
        "counter",
        "Transducer frames missing by rolling counter.",
        "",
        lost as f64,
    );
    metric(
        "chainrig_kernel_dropped_frames_total",
        "counter",
        "Received frames the kernel dropped since the daemon started (sysfs).",
        "",
        b.kernel_drops_since_start as f64,
    );
    metric(
        "chainrig_bus_load_ratio",
        "gauge",
        "Estimated bus load over the last second.",
        "",
        b.bus_load_percent / 100.0,
    );
    metric(
        "chainrig_frames_per_second",
        "gauge",
        "Frames per second over the last second.",
        "",
        b.frames_per_s,
    );
    metric(
        "chainrig_runs_completed",
        "gauge",
        "Runs completed in the current or last plan.",
        "",
        plan.runs_done as f64,
    );
    metric(
        "chainrig_link_up",
        "gauge",
        "1 while the interface passes frames.",
        "",
        f64::from(u8::from(plan.link_up)),
    );
    metric(
        "chainrig_recorder_queued",
        "gauge",
        "Messages handed to the recorder and not yet written.",
        "",
        rec.queued as f64,
    );
    metric(
        "chainrig_recorder_signals_dropped_total",
        "counter",
        "/rig/signals messages dropped because the disk fell behind.",
        "",
        rec.signals_dropped as f64,
    );
    metric(
        "chainrig_recorder_messages_dropped_total",
        "counter",
        "Frames, events or results dropped past the recorder's memory bound.",
        "",
        rec.messages_dropped as f64,
    );
    metric(
        "chainrig_recorder_stalled_seconds",
        "gauge",
        "How long the disk has taken no message while some wait.",
        "",
        rec.stalled_ms as f64 * 1e-3,
    );
    metric(
        "chainrig_plan_state",
        "gauge",
        "The sequencer's state.",
        &format!(",state=\"{}\"", plan.state),
        1.0,
    );
    m
}
