//! A recording cut at any byte (a power loss) still replays: never a panic,
//! and the runs it reports are a prefix of the full file's runs, bit for bit.

mod support;

use chainrig::io::mcap::WriterOptions;
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::simulate_to_mcap;
use support::cli::{interop, scratch};
use support::recording::count_frames;
use support::rig::{Plan, SMALL};

/// Two conditions of `repeats` short runs, recorded in small chunks so
/// that damage lands in many different places.
fn small_campaign(
    dir: &std::path::Path,
    seed: u64,
    repeats: u32,
) -> (chainrig::config::LoadedConfig, std::path::PathBuf) {
    let truth = Truth::realistic(seed, 100.0);
    let loaded = Plan {
        speeds: &[50.0, 70.0],
        torques: &[6.0],
        offsets: &[0.0],
        repeats,
        run_length_s: 3.0,
        rate_hz: 100.0,
        ..SMALL
    }
    .calibrated(&truth);
    let path = dir.join("full.mcap");
    let opts = WriterOptions {
        chunk_size_bytes: 16 * 1024,
        ..WriterOptions::default()
    };
    simulate_to_mcap(&loaded, truth, &path, opts, "test").unwrap();
    (loaded, path)
}

#[test]
fn cut_recordings_replay_to_a_prefix_of_the_runs() {
    let dir = scratch("truncation");
    let (loaded, full_path) = small_campaign(&dir, 41, 3);
    let bytes = std::fs::read(&full_path).unwrap();
    let full = replay_file(&full_path, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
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
            ReplayHooks::default(),
        ) {
            Ok(r) => r.report,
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

#[test]
fn recover_rewrites_a_damaged_file_that_the_official_reader_accepts() {
    let dir = scratch("recover");
    let (_, full) = small_campaign(&dir, 42, 2);
    let mut bytes = std::fs::read(&full).unwrap();
    // A power loss at 70 %, and one flipped byte in the middle of the data.
    bytes.truncate(bytes.len() * 7 / 10);
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    let damaged = dir.join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let fixed = dir.join("fixed.mcap");
    let r = chainrig::io::recover::recover(&damaged, &fixed).unwrap();
    assert!(r.read.truncated.is_some());
    assert!(r.frames > 1000);
    assert_eq!(r.attachments, 3, "config, DBC and calibration survive");

    // Our reader: complete, with a summary, and the same frames again.
    let (again, report) = count_frames(&fixed);
    assert!(report.truncated.is_none() && report.skipped.is_empty());
    assert!(report.summary_present && report.footer_present);
    assert_eq!(again, r.frames);

    // The official Python reader and ROS 2 decoder read every message.
    let out = interop([
        "check",
        fixed.to_str().unwrap(),
        "--expect-frames",
        &r.frames.to_string(),
    ]);
    assert!(
        out.status.success(),
        "official reader refused the recovered file:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    // Replay of the recovered file equals replay of the damaged one.
    let a = replay_file(&damaged, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    let b = replay_file(&fixed, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert_eq!(
        serde_json::to_string(&a.runs).unwrap(),
        serde_json::to_string(&b.runs).unwrap()
    );
}
