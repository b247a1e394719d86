//! Replay throughput: MCAP read + zstd + CDR + DBC decode + the core, in
//! frames per second, over a 1 kHz recording of more than 5 M frames.
//!
//! Figures are printed as ratios to plain zstd decompression of the same
//! chunks, measured in the same run, because this machine is shared and
//! absolute times drift. Run: `cargo bench --bench replay_throughput`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use chainrig::config::LoadedConfig;
use chainrig::io::mcap::{Compression, Item, RecordError, RecordingReader, WriterOptions};
use chainrig::io::replay::{ReplayOptions, replay_file};
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::simulate_to_mcap;
use chainrig::testing::reference_config_path;

fn recording(compression: Compression, name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let path = dir.join(name);
    if path.exists() {
        return path;
    }
    // The reference plan at 1 kHz: 10 conditions × 7 repeats × 20 s.
    let loaded = LoadedConfig::load(&reference_config_path()).unwrap();
    let t = Instant::now();
    simulate_to_mcap(
        &loaded,
        Truth::realistic(1, 1000.0),
        &path,
        WriterOptions {
            compression,
            ..WriterOptions::default()
        },
        "bench",
    )
    .unwrap();
    eprintln!(
        "generated {} in {:.1} s",
        path.display(),
        t.elapsed().as_secs_f64()
    );
    path
}

fn count_frames(path: &Path) -> u64 {
    let mut n = 0;
    RecordingReader::open(path)
        .unwrap()
        .read(2, |item| -> Result<(), RecordError> {
            if let Item::Frame { .. } = item {
                n += 1;
            }
            Ok(())
        })
        .unwrap();
    n
}

/// The decompression limit: every chunk's bytes through zstd alone, one core.
fn zstd_only(path: &Path) -> f64 {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let data = std::fs::read(path).unwrap();
    let mut reader =
        LinearReader::new_with_options(LinearReaderOptions::default().with_emit_chunks(true));
    let mut chunks: Vec<(Vec<u8>, usize)> = Vec::new();
    let mut pos = 0;
    while let Some(ev) = reader.next_event() {
        match ev.unwrap() {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(data.len() - pos);
                reader.insert(n).copy_from_slice(&data[pos..pos + n]);
                reader.notify_read(n);
                pos += n;
            }
            LinearReadEvent::Record { data, opcode } => {
                if let Ok(mcap::records::Record::Chunk { header, data }) =
                    mcap::parse_record(opcode, data)
                {
                    chunks.push((data.into_owned(), header.uncompressed_size as usize));
                }
            }
        }
    }
    let mut out = Vec::new();
    let mut d = zstd::bulk::Decompressor::new().unwrap();
    let t = Instant::now();
    for (c, n) in &chunks {
        out.clear();
        out.reserve(*n);
        d.decompress_to_buffer(c, &mut out).unwrap();
    }
    t.elapsed().as_secs_f64()
}

fn replay_secs(path: &Path, threads: usize) -> (f64, usize) {
    let t = Instant::now();
    let r = replay_file(
        path,
        ReplayOptions {
            threads,
            ..ReplayOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    (t.elapsed().as_secs_f64(), r.runs.len())
}

fn best(reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..reps).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn main() {
    let path = recording(Compression::Zstd { level: 3 }, "bench-1khz-zstd3.mcap");
    let frames = count_frames(&path);
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(
        frames >= 5_000_000,
        "the benchmark needs at least 5 M frames, has {frames}"
    );
    println!(
        "recording: {frames} frames, {:.1} MB ({:.1} B/frame)",
        size as f64 / 1e6,
        size as f64 / frames as f64
    );
    let mfps = |secs: f64| frames as f64 / secs / 1e6;
    let z = best(3, || zstd_only(&path));
    let (r1, runs) = replay_secs(&path, 1);
    let r1 = r1.min(best(2, || replay_secs(&path, 1).0));
    let r2 = best(3, || replay_secs(&path, 2).0);
    println!(
        "zstd -d of the chunks alone, 1 core: {:6.2} M frames/s",
        mfps(z)
    );
    println!(
        "replay, 1 thread:                    {:6.2} M frames/s  ({:.2} × zstd alone)",
        mfps(r1),
        z / r1
    );
    println!(
        "replay, 2 threads:                   {:6.2} M frames/s  ({:.2} × zstd alone, {:.2} × 1 thread)",
        mfps(r2),
        z / r2,
        r1 / r2
    );
    println!("({runs} runs found)");

    let lz = recording(Compression::Lz4, "bench-1khz-lz4.mcap");
    let lz_size = std::fs::metadata(&lz).unwrap().len();
    let l1 = best(3, || replay_secs(&lz, 1).0);
    let l2 = best(3, || replay_secs(&lz, 2).0);
    println!(
        "lz4 chunks: {:.1} MB ({:.2} × zstd-3 size); replay 1 thread {:.2} M frames/s, 2 threads {:.2} M frames/s",
        lz_size as f64 / 1e6,
        lz_size as f64 / size as f64,
        mfps(l1),
        mfps(l2)
    );
}
