//! Replay throughput: MCAP read + zstd + CDR + DBC decode + the core, in
//! frames per second, over a 1 kHz recording of more than 5 M frames, and
//! over the same frames as another ROS 2 recorder writes them (one topic,
//! frame_id "can0", message indexes, steady-state segmentation).
//!
//! Figures are printed as ratios to plain zstd decompression of the same
//! chunks, measured in the same run, because this machine is shared and
//! absolute times drift. "replay" is what `chainrig replay FILE` does (the
//! results, no per-run series); "replay --out" adds the outputs (the runs'
//! filtered series made and series.csv written as runs finish, on the
//! series thread, then results.json and the CSVs) and prints their cost over
//! the plain replay. zstd on two threads at once (half the chunks each)
//! shows what this machine gives two threads that share nothing. zstd alone,
//! that, and the three replays are timed in interleaved rounds, best of
//! each. Run: `cargo bench --bench replay_throughput`.

#[path = "common/mod.rs"]
mod common;

use std::path::Path;
use std::time::Instant;

use chainrig::config::LoadedConfig;
use chainrig::io::mcap::Compression;
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::report::results::{SeriesThread, write_dir_without_series};
use common::{
    best, count_frames, foreign_recording, recording, reference_config, zstd_only, zstd_two_cores,
};

/// Rounds of the interleaved timings; each figure is the best of its rounds.
const ROUNDS: usize = 5;

fn opts(threads: usize, config: Option<&LoadedConfig>) -> ReplayOptions {
    ReplayOptions {
        threads,
        config: config.cloned(),
        ..ReplayOptions::default()
    }
}

/// What `chainrig replay FILE` does: results, no series.csv.
fn replay_secs(path: &Path, threads: usize, config: Option<&LoadedConfig>) -> (f64, usize) {
    let t = Instant::now();
    let o = ReplayOptions {
        skip_series: true,
        ..opts(threads, config)
    };
    let r = replay_file(path, o, ReplayHooks::default()).unwrap().report;
    (t.elapsed().as_secs_f64(), r.runs.len())
}

/// What `replay --out DIR` does: series.csv made and written as runs finish
/// on its own thread, the rest at the end.
fn replay_out_secs(path: &Path, threads: usize, config: Option<&LoadedConfig>) -> f64 {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench-replay-out");
    std::fs::create_dir_all(&dir).unwrap();
    let t = Instant::now();
    let mut w = SeriesThread::spawn(&dir.join("series.csv")).unwrap();
    let mut on_run = |r: chainrig::core::analyse::RunResult| w.send(r).unwrap();
    let hooks = ReplayHooks {
        on_run: Some(&mut on_run),
        ..ReplayHooks::default()
    };
    let report = replay_file(path, opts(threads, config), hooks)
        .unwrap()
        .report;
    w.finish().unwrap();
    write_dir_without_series(&report, &dir).unwrap();
    t.elapsed().as_secs_f64()
}

fn throughput(label: &str, path: &Path, config: Option<&LoadedConfig>) -> (u64, u64) {
    let frames = count_frames(path);
    let size = std::fs::metadata(path).unwrap().len();
    assert!(
        frames >= 5_000_000,
        "the benchmark needs at least 5 M frames, has {frames}"
    );
    println!(
        "{label}: {frames} frames, {:.1} MB ({:.1} B/frame)",
        size as f64 / 1e6,
        size as f64 / frames as f64
    );
    let mfps = |secs: f64| frames as f64 / secs / 1e6;
    // A pass first: the first decompression of a process runs slower.
    zstd_only(path);
    let (_, runs) = replay_secs(path, 1, config);
    // Every figure is a ratio of two timings and this machine's speed
    // drifts between consecutive runs, so the four are timed in rounds,
    // interleaved, and each keeps its best: a slow spell then costs all of
    // them alike instead of the one that happened to be running.
    let (mut z, mut z2, mut r1, mut r2, mut o2) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::INFINITY,
        f64::INFINITY,
        f64::INFINITY,
    );
    for _ in 0..ROUNDS {
        z = z.min(zstd_only(path));
        z2 = z2.min(zstd_two_cores(path));
        r1 = r1.min(replay_secs(path, 1, config).0);
        r2 = r2.min(replay_secs(path, 2, config).0);
        o2 = o2.min(replay_out_secs(path, 2, config));
    }
    println!(
        "  zstd -d of the chunks alone, 1 core: {:6.2} M frames/s",
        mfps(z)
    );
    println!(
        "  zstd -d alone, 2 threads:            {:6.2} M frames/s  ({:.2} × one core: what two busy threads get here)",
        mfps(z2),
        z / z2
    );
    println!(
        "  replay, 1 thread:                    {:6.2} M frames/s  ({:.2} × zstd alone)",
        mfps(r1),
        z / r1
    );
    println!(
        "  replay, 2 threads:                   {:6.2} M frames/s  ({:.2} × zstd alone, {:.2} × 1 thread, {:.2} × zstd on 2 threads)",
        mfps(r2),
        z / r2,
        r1 / r2,
        z2 / r2
    );
    println!(
        "  replay --out, 2 threads:             {:6.2} M frames/s  (outputs cost {:+.1} % of the replay)",
        mfps(o2),
        (o2 / r2 - 1.0) * 100.0
    );
    println!("  ({runs} runs found)");
    (frames, size)
}

fn main() {
    let ours = recording(Compression::Zstd { level: 3 }, "bench-1khz-zstd3.mcap");
    let (frames, size) = throughput("ours (1 kHz, zstd-3)", &ours, None);
    let foreign = foreign_recording(&ours, "bench-1khz-foreign.mcap");
    throughput(
        "foreign-style (/from_can_bus, frame_id can0, message indexes)",
        &foreign,
        Some(&reference_config()),
    );

    let lz = recording(Compression::Lz4, "bench-1khz-lz4.mcap");
    let lz_size = std::fs::metadata(&lz).unwrap().len();
    let mfps = |secs: f64| frames as f64 / secs / 1e6;
    let l1 = best(3, || replay_secs(&lz, 1, None).0);
    let l2 = best(3, || replay_secs(&lz, 2, None).0);
    println!(
        "lz4 chunks: {:.1} MB ({:.2} × zstd-3 size); replay 1 thread {:.2} M frames/s, 2 threads {:.2} M frames/s",
        lz_size as f64 / 1e6,
        lz_size as f64 / size as f64,
        mfps(l1),
        mfps(l2)
    );
}
