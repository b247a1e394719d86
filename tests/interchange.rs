//! candump interoperability: a recording exported to a `candump -l` log and
//! imported back keeps every frame, and measures the same.

mod support;

use chainrig::core::pipeline::SegmentMode;
use chainrig::io::candump::files::{export, import};
use support::cli::scratch;
use support::recording::replay_segmented;
use support::rig::{reference, two_condition_recording};

#[test]
fn candump_round_trip_keeps_frames_and_results() {
    let dir = scratch("candump-roundtrip");
    let rec = dir.join("rec.mcap");
    let loaded = two_condition_recording(21, 3, 4.0, &rec);
    let log = dir.join("rec.log");
    let n = export(&rec, &log).unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(text.lines().count() as u64, n);
    assert!(
        text.lines()
            .all(|l| l.starts_with('(') && l.contains(" can0 "))
    );

    let back = dir.join("back.mcap");
    assert_eq!(import(&log, &loaded, &back).unwrap(), n);
    let log2 = dir.join("back.log");
    assert_eq!(export(&back, &log2).unwrap(), n);
    assert_eq!(
        text,
        std::fs::read_to_string(&log2).unwrap(),
        "export ∘ import is the identity on logs"
    );

    // The log has no run events: both sides are cut by steady-state detection.
    let a = replay_segmented(&rec, SegmentMode::SteadyState);
    let b = replay_segmented(&back, SegmentMode::Auto);
    // candump has no direction: our commands come back as received frames
    // of IDs that carry no role, and are counted as such.
    assert_eq!(b.summary.frames.frames, n);
    assert_eq!(
        b.summary.frames.unbound - a.summary.frames.unbound,
        n - a.summary.frames.frames
    );
    assert_eq!(a.runs.len(), b.runs.len());
    assert!(a.runs.len() >= 4);
    for (x, y) in a.runs.iter().zip(&b.runs) {
        // candump keeps microseconds; the recording had nanoseconds.
        assert!(
            (x.efficiency - y.efficiency).abs() < 1e-6,
            "{} vs {}",
            x.efficiency,
            y.efficiency
        );
    }
}

#[test]
fn import_refuses_bad_logs_with_file_and_line() {
    let dir = scratch("candump-bad");
    let loaded = reference();
    let log = dir.join("bad.log");
    std::fs::write(&log, "(1.000000) can0 101#00\n(0.500000) can0 101#00\n").unwrap();
    let e = import(&log, &loaded, &dir.join("x.mcap"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.log:2: timestamp goes back by 500000 µs"),
        "{e}"
    );
    std::fs::write(&log, "(1.000000) can0 101#00\n(1.000001) can0 101##1aa\n").unwrap();
    let e = import(&log, &loaded, &dir.join("y.mcap"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.log:2: CAN FD"), "{e}");
}
