//! Replay of MCAP recordings end to end: determinism, agreement with what
//! was computed live, lost frames, sensor faults, steady-state segmentation.

mod support;

use std::path::Path;

use chainrig::core::analyse::Flag;
use chainrig::core::pipeline::SegmentMode;
use chainrig::io::mcap::layout::RESULTS_TOPIC;
use chainrig::io::mcap::{Item, RecordError, RecordingReader, RecordingWriter, WriterOptions};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::sim::rig::Truth;
use support::cli::{chainrig_err, chainrig_ok, fixture, s, scratch};
use support::recording::count_frames;
use support::rig::{Plan, SMALL, record};

/// 3 speeds × 5 N·m × 2 offsets, 3 repeats of 4 s.
const PLAN: Plan = Plan {
    torques: &[5.0],
    run_length_s: 4.0,
    ..SMALL
};

fn record_campaign(dir: &Path, truth: Truth) -> std::path::PathBuf {
    let loaded = PLAN.calibrated(&truth);
    let path = dir.join("campaign.mcap");
    record(&loaded, truth, &path);
    path
}

fn replay(path: &Path, mode: SegmentMode) -> chainrig::core::campaign::CampaignReport {
    replay_file(
        path,
        ReplayOptions {
            mode,
            threads: 2,
            ..ReplayOptions::default()
        },
        ReplayHooks::default(),
    )
    .unwrap()
    .report
}

#[test]
fn replay_is_byte_identical_and_equals_the_live_results() {
    let dir = scratch("replay-determinism");
    let path = record_campaign(&dir, Truth::realistic(11, 200.0));
    let a = replay(&path, SegmentMode::Auto);
    chainrig::report::results::write_dir(&a, &dir.join("a")).unwrap();
    let b = replay_file(
        &path,
        ReplayOptions {
            threads: 1,
            ..ReplayOptions::default()
        },
        ReplayHooks::default(),
    )
    .unwrap()
    .report;
    chainrig::report::results::write_dir(&b, &dir.join("b")).unwrap();
    for f in ["results.json", "runs.csv", "conditions.csv", "series.csv"] {
        let x = std::fs::read(dir.join("a").join(f)).unwrap();
        let y = std::fs::read(dir.join("b").join(f)).unwrap();
        assert!(!x.is_empty());
        assert_eq!(x, y, "{f} differs between two replays");
    }
    assert_eq!(a.runs.len(), 18);
    // What the recorder computed live, message for message.
    let mut live = Vec::new();
    RecordingReader::open(&path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Json { topic, data, .. } = item
                && topic == RESULTS_TOPIC
            {
                live.push(String::from_utf8(data.to_vec()).unwrap());
            }
            Ok(())
        })
        .unwrap();
    let replayed: Vec<String> = a
        .runs
        .iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();
    assert_eq!(live, replayed);
}

/// A replay that streams each run as it finishes (how `replay --out` keeps
/// memory flat) hands over what its series is made from, and the series
/// made from it (as the writer thread makes it) is exactly the series a
/// replay that keeps them holds, in run order; its report keeps none; the
/// CLI's series.csv equals the one written from the kept series.
#[test]
fn streamed_series_equal_the_kept_ones_and_the_report_keeps_none() {
    let dir = scratch("replay-streamed-series");
    let path = record_campaign(&dir, Truth::realistic(12, 200.0));
    let kept = replay(&path, SegmentMode::Auto);
    let mut streamed = Vec::new();
    let mut maker = chainrig::core::analyse::SeriesMaker::new();
    let mut on_run = |r: chainrig::core::analyse::RunResult| {
        assert!(r.series.is_empty());
        let samples = r
            .series_samples
            .expect("a streamed run carries its samples");
        // One per sample of the run: its whole-revolution window and more.
        assert!(
            r.samples > 0 && samples.powers.len() as u64 >= r.samples,
            "{} samples, window {}",
            samples.powers.len(),
            r.samples
        );
        let mut series = Vec::new();
        maker.make(&samples, &mut series);
        streamed.push((r.condition.index, r.repeat, series));
    };
    let report = replay_file(
        &path,
        ReplayOptions {
            threads: 2,
            ..ReplayOptions::default()
        },
        ReplayHooks {
            on_run: Some(&mut on_run),
            ..ReplayHooks::default()
        },
    )
    .unwrap()
    .report;
    assert_eq!(kept.runs.len(), 18);
    assert_eq!(streamed.len(), kept.runs.len());
    for ((c, rep, series), k) in streamed.iter().zip(&kept.runs) {
        assert_eq!((*c, *rep), (k.condition.index, k.repeat));
        // From the run's start over at least its whole-revolution window.
        assert!((series[0].0 - k.t_start_s).abs() < 0.011);
        let last = series.last().unwrap().0;
        assert!(
            last >= k.t_end_s - 0.02,
            "{last} s, window ends {}",
            k.t_end_s
        );
        // The first sample at or after each 10 ms step (200 Hz samples, jittered).
        for p in series.windows(2) {
            let d = p[1].0 - p[0].0;
            assert!((0.01 - 1e-6..0.0175).contains(&d), "{p:?}");
        }
        assert_eq!(series, &k.series);
    }
    assert!(
        report
            .runs
            .iter()
            .all(|r| r.series.is_empty() && r.series_samples.is_none())
    );
    let mut without = kept.clone();
    for r in &mut without.runs {
        r.series.clear();
    }
    assert_eq!(report, without);
    // Without series at all (replay without --out, report, calibrate), every
    // other result is the same.
    let skipped = replay_file(
        &path,
        ReplayOptions {
            threads: 2,
            skip_series: true,
            ..ReplayOptions::default()
        },
        ReplayHooks::default(),
    )
    .unwrap()
    .report;
    assert_eq!(skipped, without);

    chainrig::report::results::write_dir(&kept, &dir.join("kept")).unwrap();
    chainrig_ok(&["replay", s(&path), "--quiet", "--out", s(&dir.join("cli"))]);
    for f in ["results.json", "runs.csv", "conditions.csv", "series.csv"] {
        let x = std::fs::read(dir.join("kept").join(f)).unwrap();
        let y = std::fs::read(dir.join("cli").join(f)).unwrap();
        assert_eq!(x, y, "{f}: the CLI's differs from write_dir's");
    }
    let names: Vec<_> = std::fs::read_dir(dir.join("cli"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names.len(), 4, "{names:?}");
}

/// series.csv is written while the replay runs; a replay that fails leaves
/// no output folder it created, and no partial file in one that existed.
#[test]
fn a_failed_replay_with_out_leaves_nothing_behind() {
    let dir = scratch("replay-failed-out");
    let foreign = fixture("foreign-ros2.mcap");
    let out = dir.join("new");
    let err = chainrig_err(&["replay", s(&foreign), "--out", s(&out)]);
    assert!(err.contains("no rig config attachment"), "{err}");
    assert!(!out.exists(), "{} was left behind", out.display());
    let existing = dir.join("existing");
    std::fs::create_dir_all(&existing).unwrap();
    chainrig_err(&["replay", s(&foreign), "--out", s(&existing)]);
    assert_eq!(std::fs::read_dir(&existing).unwrap().count(), 0);
}

/// series.csv is made and written on a thread of its own: when that
/// thread's writes fail (here the disk is full: the partial file is
/// /dev/full), the replay fails with the error, naming the file, and leaves
/// nothing behind.
#[test]
fn a_series_write_error_fails_the_replay_and_names_the_file() {
    let dir = scratch("replay-series-disk-full");
    let path = record_campaign(&dir, Truth::realistic(13, 200.0));
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let partial = out.join("series.csv.partial");
    std::os::unix::fs::symlink("/dev/full", &partial).unwrap();
    for threads in ["1", "2"] {
        let err = chainrig_err(&[
            "replay",
            s(&path),
            "--quiet",
            "--threads",
            threads,
            "--out",
            s(&out),
        ]);
        assert!(
            err.contains(&format!("{}: ", partial.display())) && err.contains("No space left"),
            "{err}"
        );
        let left: Vec<_> = std::fs::read_dir(&out).unwrap().collect();
        assert!(left.is_empty(), "{left:?} left behind");
        std::os::unix::fs::symlink("/dev/full", &partial).unwrap();
    }
}

/// Copy a recording, dropping the frames `drop` picks.
fn copy_without(
    src: &Path,
    dst: &Path,
    mut drop: impl FnMut(&chainrig::core::frame::Frame) -> bool,
) -> u64 {
    let mut w = RecordingWriter::create(dst, WriterOptions::default()).unwrap();
    let mut registered = Vec::<String>::new();
    let mut dropped = 0;
    RecordingReader::open(src)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            match item {
                Item::Frame { iface, dir, frame } => {
                    if drop(&frame) {
                        dropped += 1;
                    } else {
                        w.write_frame(iface, dir, &frame)?;
                    }
                }
                Item::Json {
                    topic,
                    log_time_ns,
                    data,
                } => {
                    if !registered.iter().any(|t| t == topic) {
                        registered.push(topic.to_string());
                        let _ = w.register_json_topic(topic, "chainrig.Json", "{}");
                    }
                    w.write_json(topic, log_time_ns, data)?;
                }
                Item::Attachment {
                    name,
                    media_type,
                    log_time_ns,
                    data,
                } => w.attach(name, media_type, log_time_ns, data)?,
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    w.finish().unwrap();
    dropped
}

#[test]
fn removed_frames_are_counted_and_flag_only_their_run() {
    let dir = scratch("replay-lost");
    let path = record_campaign(&dir, Truth::noise_free(12, 200.0));
    let full = replay(&path, SegmentMode::Auto);
    assert!(full.runs.iter().all(|r| r.valid && r.lost_frames == 0));
    // Remove 3 % of TorqueIn frames inside the fifth run only.
    let r = &full.runs[4];
    let origin = full.summary.origin_ns.unwrap();
    let (t0, t1) = (
        origin + (r.t_start_s * 1e9) as u64 + 500_000_000,
        origin + (r.t_start_s * 1e9) as u64 + 3_500_000_000,
    );
    let mut k = 0;
    let cut = dir.join("cut.mcap");
    let dropped = copy_without(&path, &cut, |f| {
        if f.id == 0x101 && f.timestamp_ns >= t0 && f.timestamp_ns < t1 {
            k += 1;
            k % 33 == 0
        } else {
            false
        }
    });
    assert!(dropped >= 15, "dropped {dropped}");
    let rep = replay(&cut, SegmentMode::Auto);
    let by_id = &rep.summary.frames.by_id["0x101"];
    assert_eq!(by_id.lost, dropped, "lost frames by counter");
    assert_eq!(rep.runs[4].lost_frames, dropped);
    assert!(rep.runs[4].flags.contains(&Flag::LostFrames));
    for (i, r) in rep.runs.iter().enumerate() {
        assert_eq!(r.valid, i != 4, "run {i}: {:?}", r.flags);
    }
}

#[test]
fn sensor_fault_invalidates_exactly_the_affected_run() {
    let dir = scratch("replay-fault");
    let mut truth = Truth::noise_free(13, 200.0);
    truth.fault_run = Some((4, 1));
    let path = record_campaign(&dir, truth);
    let rep = replay(&path, SegmentMode::Auto);
    assert_eq!(rep.runs.len(), 18);
    for r in &rep.runs {
        let hit = r.condition.index == 4 && r.repeat == 1;
        assert_eq!(
            r.flags.contains(&Flag::SensorFault),
            hit,
            "{:?} #{}",
            r.condition,
            r.repeat
        );
        assert_eq!(r.valid, !hit);
    }
    let c = &rep.conditions[4];
    assert_eq!((c.runs_valid, c.runs_total), (2, 3));
}

#[test]
fn recording_without_events_is_segmented_by_steady_state() {
    let dir = scratch("replay-steady");
    let truth = Truth::noise_free(14, 200.0);
    let path = record_campaign(&dir, truth.clone());
    let events = replay(&path, SegmentMode::Auto);
    let steady = replay(&path, SegmentMode::SteadyState);
    assert_eq!(
        steady.summary.segmentation,
        Some(chainrig::core::analyse::Segmentation::SteadyState)
    );
    // Offsets are set by hand and not in the frames: both offsets' plateaus
    // at one speed and torque fall into one condition.
    assert_eq!(steady.conditions.len(), 3);
    for c in &steady.conditions {
        assert!(
            c.runs_valid >= 5,
            "{:?}: {}/{}",
            c.condition,
            c.runs_valid,
            c.runs_total
        );
        // Same speed and torque: compare with the event-driven means at both offsets.
        let at: Vec<f64> = events
            .conditions
            .iter()
            .filter(|e| e.condition.speed_rpm == c.condition.speed_rpm)
            .map(|e| e.efficiency_mean)
            .collect();
        let (lo, hi) = (
            at.iter().cloned().fold(1.0, f64::min),
            at.iter().cloned().fold(0.0, f64::max),
        );
        assert!(
            c.efficiency_mean > lo - 2e-4 && c.efficiency_mean < hi + 2e-4,
            "{:?}: steady-state mean {} outside the event-driven range {lo}..{hi}",
            c.condition,
            c.efficiency_mean
        );
    }
}

#[test]
fn a_chunk_cut_off_by_a_crash_reads_as_truncation_after_the_whole_chunks() {
    let dir = scratch("replay-crash");
    let path = record_campaign(&dir, Truth::noise_free(15, 200.0));
    let bytes = std::fs::read(&path).unwrap();
    // Keep the magic and records up to the end of the second chunk, then
    // append what the writer leaves behind mid-chunk: a chunk record whose
    // length is still the u64::MAX placeholder.
    let mut pos = 8;
    let mut chunks = 0;
    while chunks < 2 {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if bytes[pos] == 0x06 {
            chunks += 1;
        }
        pos += 9 + len;
    }
    let mut cut = bytes[..pos].to_vec();
    cut.push(0x06);
    cut.extend_from_slice(&u64::MAX.to_le_bytes());
    cut.extend_from_slice(&[0x5a; 300]);
    let cut_path = dir.join("crashed.mcap");
    std::fs::write(&cut_path, &cut).unwrap();
    let (frames, report) = count_frames(&cut_path);
    let t = report.truncated.expect("reported as truncated");
    assert_eq!(t.at_byte, pos as u64);
    assert!(
        t.message.contains("a chunk still being written"),
        "{}",
        t.message
    );
    assert!(frames > 0 && report.chunks_read == 2, "{frames} frames");
    let rep = replay(&cut_path, SegmentMode::Auto);
    // Relative to the first frame: two whole chunks are a few seconds.
    let lost_after = rep.completeness.lost_after_s.unwrap();
    assert!(lost_after > 0.0 && lost_after < 60.0, "{lost_after}");
    assert!(
        rep.completeness.truncated && rep.completeness.lost_after_s.is_some(),
        "{:?}",
        rep.completeness
    );
}
