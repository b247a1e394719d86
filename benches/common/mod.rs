//! What the replay benches share: the 1 kHz campaign (built on the fly and
//! kept under the target dir), the same frames as another recorder writes
//! them, and plain zstd over a file's chunks, the yardstick every figure is
//! divided by.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use chainrig::config::LoadedConfig;
use chainrig::core::frame::Direction;
use chainrig::io::cdr::{FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT, encode_frame};
use chainrig::io::mcap::{Compression, Item, RecordError, RecordingReader, WriterOptions};
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::simulate_to_mcap;
use chainrig::testing::reference_config_path;

/// The reference plan at 1 kHz: 10 conditions × 7 repeats × 20 s, with
/// chainrig's own layout (topic /can/can0/rx, events, config attached).
pub fn recording(compression: Compression, name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    if path.exists() {
        return path;
    }
    let loaded = chainrig::io::config_files::load_config(&reference_config_path()).unwrap();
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

/// The received frames of `ours` as another ROS 2 recorder writes them: one
/// topic `/from_can_bus`, `frame_id` "can0", the mcap crate's default chunks
/// (zstd) with message indexes, no events and no attachments (replay needs
/// `--config` and finds the runs by steady-state detection).
pub fn foreign_recording(ours: &Path, name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    if path.exists() {
        return path;
    }
    let t = Instant::now();
    let tmp = path.with_extension("partial");
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(&tmp).unwrap(),
        ))
        .unwrap();
    let schema = w
        .add_schema(FRAME_SCHEMA_NAME, "ros2msg", FRAME_SCHEMA_TEXT.as_bytes())
        .unwrap();
    let channel = w
        .add_channel(schema, "/from_can_bus", "cdr", &Default::default())
        .unwrap();
    let mut buf = Vec::new();
    let mut sequence = 0u32;
    RecordingReader::open(ours)
        .unwrap()
        .read(2, |item| -> Result<(), RecordError> {
            if let Item::Frame {
                dir: Direction::Rx,
                frame,
                ..
            } = item
            {
                buf.clear();
                encode_frame(&frame, "can0", &mut buf);
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence,
                        log_time: frame.timestamp_ns,
                        publish_time: frame.timestamp_ns,
                    },
                    &buf,
                )
                .unwrap();
                sequence = sequence.wrapping_add(1);
            }
            Ok(())
        })
        .unwrap();
    w.finish().unwrap();
    drop(w);
    std::fs::rename(&tmp, &path).unwrap();
    eprintln!(
        "generated {} in {:.1} s",
        path.display(),
        t.elapsed().as_secs_f64()
    );
    path
}

/// The reference config, as `--config` gives it to a foreign recording.
pub fn reference_config() -> LoadedConfig {
    chainrig::io::config_files::load_config(&reference_config_path()).unwrap()
}

pub fn count_frames(path: &Path) -> u64 {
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

/// Every chunk of the file, compressed, with its uncompressed size.
pub fn chunks(path: &Path) -> Vec<(Vec<u8>, usize)> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let data = std::fs::read(path).unwrap();
    let mut reader =
        LinearReader::new_with_options(LinearReaderOptions::default().with_emit_chunks(true));
    let mut chunks = Vec::new();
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
                    assert_eq!(header.compression, "zstd");
                    chunks.push((data.into_owned(), header.uncompressed_size as usize));
                }
            }
        }
    }
    chunks
}

/// Decompress every chunk on this thread, handing each to `each`; seconds.
pub fn decompress_each(chunks: &[(Vec<u8>, usize)], mut each: impl FnMut(&[u8])) -> f64 {
    let mut out = Vec::new();
    let mut d = zstd::bulk::Decompressor::new().unwrap();
    let t = Instant::now();
    for (c, n) in chunks {
        out.clear();
        out.reserve(*n);
        d.decompress_to_buffer(c, &mut out).unwrap();
        each(&out);
    }
    t.elapsed().as_secs_f64()
}

/// The recorder's floor: every chunk of `path`, decompressed beforehand,
/// compressed again at `level` by one reused `zstd::bulk::Compressor`, as
/// the writer does when a chunk closes; (CPU seconds of this thread, bytes
/// in).
pub fn zstd_compress_only(path: &Path, level: i32) -> (f64, usize) {
    let mut d = zstd::bulk::Decompressor::new().unwrap();
    let plain: Vec<Vec<u8>> = chunks(path)
        .iter()
        .map(|(c, n)| d.decompress(c, *n).unwrap())
        .collect();
    let mut z = zstd::bulk::Compressor::new(level).unwrap();
    let mut out = Vec::new();
    let t = thread_cpu_s();
    for p in &plain {
        out.clear();
        out.reserve(zstd::zstd_safe::compress_bound(p.len()));
        z.compress_to_buffer(p, &mut out).unwrap();
        std::hint::black_box(&out);
    }
    (thread_cpu_s() - t, plain.iter().map(Vec::len).sum())
}

/// CPU time of the calling thread, seconds.
pub fn thread_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// The decompression limit: every chunk's bytes through zstd alone, one core.
pub fn zstd_only(path: &Path) -> f64 {
    let c = chunks(path);
    decompress_each(&c, |_| {})
}

/// The same over two threads at once, each decompressing every other
/// chunk; wall seconds. Against [`zstd_only`], what this machine gives two
/// busy threads that share nothing: the ceiling of any two-thread figure,
/// so that a replay short of it is short by its own hand-over.
pub fn zstd_two_cores(path: &Path) -> f64 {
    let (mut even, mut odd) = (Vec::new(), Vec::new());
    for (i, c) in chunks(path).into_iter().enumerate() {
        if i % 2 == 0 {
            even.push(c)
        } else {
            odd.push(c)
        }
    }
    let barrier = std::sync::Barrier::new(3);
    std::thread::scope(|s| {
        for part in [&even, &odd] {
            let barrier = &barrier;
            s.spawn(move || {
                barrier.wait();
                decompress_each(part, |_| {})
            });
        }
        barrier.wait();
        Instant::now()
    })
    // The scope has joined both threads by now.
    .elapsed()
    .as_secs_f64()
}

pub fn best(reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..reps).map(|_| f()).fold(f64::INFINITY, f64::min)
}
