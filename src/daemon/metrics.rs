//! `/metrics` in the Prometheus text format, from the status document.

use crate::daemon::api::StatusDoc;

/// The Prometheus text exposition of `/metrics`, from the status document.
pub fn prometheus(doc: &StatusDoc<'_>) -> String {
    use std::fmt::Write as _;
    let (b, lost, plan, rec) = (&doc.bus, doc.lost_frames, &doc.plan, &doc.recorder);
    let mut m = String::with_capacity(4096);
    let i = doc.iface;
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
    let t = &doc.control_timing;
    metric(
        "chainrig_control_late_max_seconds",
        "gauge",
        "The latest a control deadline was handled after it fell due, since the start.",
        "",
        t.late_max_ms * 1e-3,
    );
    metric(
        "chainrig_control_late_total",
        "counter",
        "Control deadlines handled more than one command period late.",
        "",
        t.late_count as f64,
    );
    metric(
        "chainrig_control_realtime",
        "gauge",
        "1 if the control thread runs at its SCHED_FIFO priority.",
        "",
        f64::from(u8::from(doc.realtime.granted)),
    );
    metric(
        "chainrig_recorder_restarts_total",
        "counter",
        "Recorder threads that died and were started again.",
        "",
        f64::from(doc.recorder_restarts),
    );
    let c = &doc.connections;
    for (door, anonymous, authorised) in [
        ("http", c.http_anonymous, c.http_authorised),
        ("foxglove", c.foxglove_anonymous, c.foxglove_authorised),
    ] {
        for (kind, n) in [("anonymous", anonymous), ("authorised", authorised)] {
            metric(
                "chainrig_connections",
                "gauge",
                "Connections held, by door and kind.",
                &format!(",door=\"{door}\",kind=\"{kind}\""),
                n as f64,
            );
        }
    }
    metric(
        "chainrig_connections_evicted_total",
        "counter",
        "Connections closed to make room for newer ones.",
        "",
        c.evicted as f64,
    );
    metric(
        "chainrig_connections_timed_out_total",
        "counter",
        "Connections closed for a handshake not finished or writes not taken in time.",
        "",
        c.timed_out as f64,
    );
    if let Some(f) = &doc.foxglove {
        metric(
            "chainrig_foxglove_clients",
            "gauge",
            "Foxglove live clients connected.",
            "",
            f.clients as f64,
        );
        metric(
            "chainrig_foxglove_dropped_total",
            "counter",
            "Messages the Foxglove thread could not take in time.",
            "",
            f.dropped as f64,
        );
        metric(
            "chainrig_foxglove_client_dropped_total",
            "counter",
            "Messages Foxglove subscribers lost by not reading fast enough.",
            "",
            f.client_dropped as f64,
        );
    }
    m
}
