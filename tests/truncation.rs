//! A recording cut at any byte (a power loss) still replays: never a panic,
//! and the runs it reports are a prefix of the full file's runs, bit for bit.

mod common;

use chainrig::record::WriterOptions;
use chainrig::replay::{ReplayOptions, replay_file};
use chainrig::sim::Truth;
use chainrig::simulate::{exact_calibration, simulate_to_mcap};
use common::{Plan, reference, scratch, with_calibration, with_plan};

#[test]
fn cut_recordings_replay_to_a_prefix_of_the_runs() {
    let dir = scratch("truncation");
    let truth = Truth::realistic(41, 100.0);
    let loaded = with_calibration(
        with_plan(
            reference(),
            &Plan {
                speeds: &[50.0, 70.0],
                torques: &[6.0],
                offsets: &[0.0],
                repeats: 3,
                run_length_s: 3.0,
                rate_hz: 100.0,
            },
        ),
        Some(exact_calibration(&truth, "reference-rig")),
    );
    let full_path = dir.join("full.mcap");
    // Small chunks, so that cuts land in many different places.
    let opts = WriterOptions {
        chunk_size_bytes: 16 * 1024,
        ..WriterOptions::default()
    };
    simulate_to_mcap(&loaded, truth, &full_path, opts, "test").unwrap();
    let bytes = std::fs::read(&full_path).unwrap();
    let full = replay_file(&full_path, ReplayOptions::default(), &mut |_| {}).unwrap();
    assert_eq!(full.runs.len(), 6);
    assert!(!full.completeness.truncated);
    let full_runs: Vec<String> = full
        .runs
        .iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();

    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut seen_partial = false;
    for i in 0..60 {
        // xorshift: a deterministic spread of cut points over the whole file.
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let cut = if i == 0 {
            bytes.len() - 1
        } else {
            (x % bytes.len() as u64) as usize
        };
        let path = dir.join("cut.mcap");
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let r = match replay_file(
            &path,
            ReplayOptions {
                config: Some(loaded.clone()),
                threads: 1 + i % 2,
                ..ReplayOptions::default()
            },
            &mut |_| {},
        ) {
            Ok(r) => r,
            // Only a cut inside the magic and header may fail outright, and it must say where.
            Err(e) => {
                assert!(cut < 64, "cut at {cut}: {e}");
                continue;
            }
        };
        assert!(
            r.completeness.truncated,
            "cut at {cut} of {} not reported",
            bytes.len()
        );
        let runs: Vec<String> = r
            .runs
            .iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect();
        assert!(runs.len() <= full_runs.len());
        assert_eq!(
            runs[..],
            full_runs[..runs.len()],
            "cut at {cut}: runs differ from the full file's"
        );
        if !runs.is_empty() && runs.len() < full_runs.len() {
            seen_partial = true;
        }
    }
    assert!(seen_partial, "no cut produced a partial set of runs");
}
