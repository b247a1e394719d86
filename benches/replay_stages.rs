//! Replay's cost per frame, stage by stage, on one thread: zstd alone, the
//! chunk walk (records iterated, no CDR), CDR parsing, DBC decode with the
//! per-id counters, and the pipeline (tare, bearing correction,
//! segmentation, revolution snapshots; what `chainrig replay FILE` runs),
//! in ns per frame; then the whole replay on one thread for what the stages
//! leave out (channel lookup, the hand-over, events, results); and on top,
//! the runs' filtered series (`--out`) and the daemon's live signals. On chainrig's own
//! 1 kHz campaign and on the same frames as another ROS 2 recorder writes
//! them (`/from_can_bus`, frame_id "can0", message indexes).
//!
//! Each stage after zstd is timed over what the one before produced (the
//! walk and CDR include the decompression, which is subtracted), so the
//! stages add up to what one thread does. Absolute times drift on this
//! shared machine, so every stage is timed once per round, in interleaved
//! rounds, and keeps its best; compare the stages within one run. Run:
//! `cargo bench --bench replay_stages`.

#[path = "common/mod.rs"]
mod common;

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use chainrig::config::LoadedConfig;
use chainrig::core::dbc::DecodeTable;
use chainrig::core::frame::{Direction, Frame};
use chainrig::core::pipeline::SegmentMode;
use chainrig::core::samples::Decoder;
use chainrig::core::session::Session;
use chainrig::io::cdr::decode_frame;
use chainrig::io::mcap::{Compression, Item, RecordError, RecordingReader};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use common::{chunks, decompress_each, foreign_recording, recording, reference_config};

/// Rounds of the interleaved timings; each stage is the best of its rounds.
const ROUNDS: usize = 7;

/// MCAP record framing: opcode, u64 length; a message's head before its data.
const OP_MESSAGE: u8 = 0x05;
const MESSAGE_HEAD: usize = 2 + 4 + 8 + 8;

/// Every record of a decompressed chunk: (opcode, body).
fn records(chunk: &[u8], mut each: impl FnMut(u8, &[u8])) {
    let mut at = 0;
    while at + 9 <= chunk.len() {
        let op = chunk[at];
        let len = u64::from_le_bytes(chunk[at + 1..at + 9].try_into().unwrap()) as usize;
        let body = &chunk[at + 9..at + 9 + len];
        each(op, body);
        at += 9 + len;
    }
}

enum Input {
    Frame(Frame),
    Event(u64, Vec<u8>),
}

/// The frames and run events of a recording, in order, in memory.
fn inputs(path: &Path) -> Vec<Input> {
    let mut v = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(2, |item| -> Result<(), RecordError> {
            match item {
                Item::Frame {
                    dir: Direction::Rx,
                    frame,
                    ..
                } => v.push(Input::Frame(frame)),
                Item::Json {
                    topic,
                    log_time_ns,
                    data,
                } if topic == chainrig::io::mcap::layout::EVENTS_TOPIC => {
                    v.push(Input::Event(log_time_ns, data.to_vec()))
                }
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    v
}

fn session_secs(
    loaded: &LoadedConfig,
    inputs: &[Input],
    emit_signals: bool,
    series: bool,
) -> (f64, usize) {
    let mut s = Session::new(loaded, SegmentMode::Auto, emit_signals).unwrap();
    s.stream_series();
    if !series {
        s.without_series();
    }
    let t = Instant::now();
    for i in inputs {
        match i {
            Input::Frame(f) => s.handle_frame(Direction::Rx, f),
            Input::Event(t, data) => s.handle_event_json(*t, data),
        }
        while let Some(o) = s.poll_output() {
            black_box(&o);
        }
    }
    let r = s.finish();
    (t.elapsed().as_secs_f64(), r.runs.len())
}

fn stages(label: &str, path: &Path, loaded: &LoadedConfig, config_given: bool) {
    let c = chunks(path);
    let ins = inputs(path);
    let frames: Vec<Frame> = ins
        .iter()
        .filter_map(|i| match i {
            Input::Frame(f) => Some(*f),
            Input::Event(..) => None,
        })
        .collect();
    let n = frames.len() as f64;
    let ns = |secs: f64| secs * 1e9 / n;
    let mut messages = 0u64;
    // One pass first: the first decompression of a process ran ~1.6 × slower
    // here (page faults, clock ramp), which made the walk come out negative.
    decompress_each(&c, |_| {});
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
    let walk = |messages: &mut u64| {
        *messages = 0;
        decompress_each(&c, |chunk| {
            records(chunk, |op, body| {
                if op == OP_MESSAGE {
                    *messages += 1;
                    black_box(&body[..MESSAGE_HEAD]);
                }
            })
        })
    };
    let cdr_parse = || {
        decompress_each(&c, |chunk| {
            records(chunk, |op, body| {
                if op == OP_MESSAGE
                    && let Ok((f, id)) = decode_frame(&body[MESSAGE_HEAD..])
                {
                    black_box((f, id));
                }
            })
        })
    };
    let decode = || {
        let mut d = Decoder::new(table.clone(), &loaded.config, "bench").unwrap();
        let t = Instant::now();
        for f in &frames {
            black_box(d.on_frame(f));
        }
        t.elapsed().as_secs_f64()
    };
    let whole_replay = || {
        let t = Instant::now();
        replay_file(
            path,
            ReplayOptions {
                threads: 1,
                config: config_given.then(|| loaded.clone()),
                skip_series: true,
                ..ReplayOptions::default()
            },
            ReplayHooks::default(),
        )
        .unwrap();
        t.elapsed().as_secs_f64()
    };
    // The stages are differences of timings, so they are timed in rounds,
    // interleaved, each keeping its best: a slow spell of this shared
    // machine then hits every stage of a round, not the one running.
    let mut runs = 0;
    let mut best = [f64::INFINITY; 8];
    for _ in 0..ROUNDS {
        let (sess, r) = session_secs(loaded, &ins, false, false);
        runs = r;
        let round = [
            decompress_each(&c, |_| {}),
            walk(&mut messages),
            cdr_parse(),
            decode(),
            sess,
            session_secs(loaded, &ins, false, true).0,
            session_secs(loaded, &ins, true, false).0,
            whole_replay(),
        ];
        for (b, t) in best.iter_mut().zip(round) {
            *b = b.min(t);
        }
    }
    let [z, w, cdr, dec, sess, with_series, live, whole] = best;
    let stages = cdr + sess;
    println!(
        "{label}: {:.1} M frames ({messages} messages), {runs} runs",
        n / 1e6
    );
    println!("  zstd alone                       {:6.1} ns/frame", ns(z));
    println!(
        "  chunk walk (records, no CDR)     {:6.1} ns/frame",
        ns(w - z)
    );
    println!(
        "  CDR parse                        {:6.1} ns/frame",
        ns(cdr - w)
    );
    println!(
        "  DBC decode + counters            {:6.1} ns/frame",
        ns(dec)
    );
    println!(
        "  pipeline (tare … series)         {:6.1} ns/frame",
        ns(sess - dec)
    );
    println!(
        "  sum of the stages                {:6.1} ns/frame",
        ns(stages)
    );
    println!(
        "  whole replay, 1 thread           {:6.1} ns/frame  (rest: channels, hand-over, events: {:.1})",
        ns(whole),
        ns(whole - stages)
    );
    println!(
        "  + the runs' filtered series (--out) {:5.1} ns/frame",
        ns(with_series - sess)
    );
    println!(
        "  + live signals (daemon)          {:6.1} ns/frame",
        ns(live - sess)
    );
}

fn main() {
    let ours = recording(Compression::Zstd { level: 3 }, "bench-1khz-zstd3.mcap");
    let foreign = foreign_recording(&ours, "bench-1khz-foreign.mcap");
    let loaded = reference_config();
    stages("ours (1 kHz, /can/can0/rx, events)", &ours, &loaded, false);
    stages(
        "foreign-style (/from_can_bus, frame_id can0, message indexes, steady state)",
        &foreign,
        &loaded,
        true,
    );
}
