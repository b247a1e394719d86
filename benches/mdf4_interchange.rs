//! MDF 4 export and import of a campaign of 56 M frames (the reference
//! plan at 1 kHz, repeated with its times shifted until it holds that many),
//! beside the MCAP replay of the same campaign in the same run: each is the
//! `chainrig` binary in a child process, timed on the wall clock, its peak
//! RSS read from `wait4`. Printed: frames/s, the ratio to replay's, and the
//! peak RSS, which must stay within 64 MB. Run:
//! `cargo bench --bench mdf4_interchange` (`MDF4_BENCH_FRAMES=N` for a
//! smaller campaign, `MDF4_BENCH_EXE=PATH` for another binary).

#[path = "common/mod.rs"]
mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use chainrig::io::mcap::{
    Compression, Item, RecordError, RecordingReader, RecordingWriter, WriterOptions,
};
use common::{count_frames, recording};

/// The binary measured: cargo's, or `MDF4_BENCH_EXE` (a copy that a
/// build in the shared target dir cannot replace mid-run).
fn exe() -> String {
    std::env::var("MDF4_BENCH_EXE").unwrap_or_else(|_| env!("CARGO_BIN_EXE_chainrig").to_string())
}
const RSS_LIMIT_MB: f64 = 64.0;

/// `base` repeated, each pass shifted by its span, until `frames` frames.
fn campaign(base: &Path, frames: u64) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-mdf4-{frames}.mcap"));
    if path.exists() {
        return path;
    }
    let t = Instant::now();
    let tmp = path.with_extension("partial");
    let mut w = RecordingWriter::create(
        &tmp,
        WriterOptions {
            compression: Compression::Zstd { level: 3 },
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut written = 0u64;
    let mut pass = 0u64;
    let mut shift = 0u64;
    while written < frames {
        let mut json = Vec::new();
        RecordingReader::open(base)
            .unwrap()
            .read(2, |item| -> Result<(), RecordError> {
                match item {
                    Item::Frame { iface, dir, frame } if written < frames => {
                        first = first.min(frame.timestamp_ns);
                        last = last.max(frame.timestamp_ns);
                        let mut f = frame;
                        f.timestamp_ns += shift;
                        w.write_frame(iface, dir, &f)?;
                        written += 1;
                    }
                    Item::Json {
                        topic,
                        log_time_ns,
                        data,
                    } => {
                        // Event times inside the JSON move with the frames.
                        let mut v: serde_json::Value = serde_json::from_slice(data).unwrap();
                        if let Some(t) = v.get_mut("t_ns").and_then(|t| t.as_u64()) {
                            v["t_ns"] = (t + shift).into();
                        }
                        json.clear();
                        serde_json::to_writer(&mut json, &v).unwrap();
                        w.write_json(topic, log_time_ns + shift, &json)?;
                    }
                    Item::Attachment {
                        name,
                        media_type,
                        log_time_ns,
                        data,
                    } if pass == 0 => w.attach(name, media_type, log_time_ns, data)?,
                    _ => {}
                }
                Ok(())
            })
            .unwrap();
        pass += 1;
        shift = pass * (last - first + 1_000_000_000);
    }
    w.finish().unwrap();
    std::fs::rename(&tmp, &path).unwrap();
    eprintln!(
        "generated {} ({written} frames, {pass} passes) in {:.1} s",
        path.display(),
        t.elapsed().as_secs_f64()
    );
    path
}

/// Runs chainrig with `args`; (wall seconds, peak RSS in MB).
fn run(args: &[&str]) -> (f64, f64) {
    let t = Instant::now();
    // Reaped by wait4 below, which also gives its rusage; Child::wait cannot.
    #[allow(clippy::zombie_processes)]
    let mut child = Command::new(exe())
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    // Read to the end (the child's exit) before reaping it with wait4.
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let mut status = 0;
    // SAFETY: wait4 fills the status and the struct we pass.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(r, pid);
    assert!(
        libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        "chainrig {args:?} failed: {err}"
    );
    (secs, usage.ru_maxrss as f64 / 1024.0)
}

fn main() {
    let frames: u64 = std::env::var("MDF4_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(56_000_000);
    let base = recording(Compression::Zstd { level: 3 }, "bench-1khz-zstd3.mcap");
    let big = campaign(&base, frames);
    let n = count_frames(&big);
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-mdf4");
    std::fs::create_dir_all(&dir).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (mf4, raw, back) = (
        dir.join("c.mf4"),
        dir.join("raw.mf4"),
        dir.join("back.mcap"),
    );
    let big_s = s(&big);
    let cases: [(&str, Vec<String>, &Path); 5] = [
        (
            "MCAP replay",
            vec![
                "replay".into(),
                big_s.clone(),
                "--quiet".into(),
                "--threads".into(),
                "2".into(),
            ],
            &big,
        ),
        (
            "export mdf4 (bus + signals)",
            vec![
                "export".into(),
                big_s.clone(),
                "--out".into(),
                s(&mf4),
                "--threads".into(),
                "2".into(),
            ],
            &mf4,
        ),
        (
            "export mdf4 --raw-only",
            vec![
                "export".into(),
                big_s.clone(),
                "--out".into(),
                s(&raw),
                "--raw-only".into(),
                "--threads".into(),
                "2".into(),
            ],
            &raw,
        ),
        (
            "import mdf4 (bus + signals)",
            vec!["import".into(), s(&mf4), "--out".into(), s(&back)],
            &back,
        ),
        (
            "decode mdf4 --signals TorqueIn.Torque",
            vec![
                "decode".into(),
                s(&raw),
                "--dbc".into(),
                concat!(env!("CARGO_MANIFEST_DIR"), "/rig-configs/reference-rig.dbc").into(),
                "--signals".into(),
                "TorqueIn.Torque".into(),
                "--out".into(),
                s(&dir.join("t.parquet")),
            ],
            &raw,
        ),
    ];
    println!(
        "{n} frames, MCAP {:.0} MB",
        std::fs::metadata(&big).unwrap().len() as f64 / 1e6
    );
    let mut replay_rate = 0.0;
    let mut over = Vec::new();
    for (label, args, file) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (secs, rss) = run(&args);
        let rate = n as f64 / secs;
        if replay_rate == 0.0 {
            replay_rate = rate;
        }
        println!(
            "{label:40} {secs:7.1} s {:6.2} M frames/s  {:5.2} × replay  peak RSS {rss:5.1} MB  file {:6.0} MB",
            rate / 1e6,
            rate / replay_rate,
            std::fs::metadata(file).map_or(0.0, |m| m.len() as f64 / 1e6)
        );
        if rss > RSS_LIMIT_MB {
            over.push(format!("{label}: {rss:.1} MB"));
        }
    }
    let back_frames = count_frames(&back);
    assert_eq!(back_frames, n, "the import keeps every frame");
    assert!(over.is_empty(), "peak RSS over {RSS_LIMIT_MB} MB: {over:?}");
}
