//! The daemon's per-frame work without the socket: the sequencer (its
//! monitor decoder and the plan's session) and the recorder thread writing
//! zstd MCAP, fed 60 s of a full bus (the virtual rig at 2 kHz per
//! transducer, ~8,100 frames/s) as fast as they take it. Prints CPU time
//! (both threads, getrusage) per frame and per 1,000 frames/s of real time,
//! and, in the same run, its floor on this machine: the loop's own work
//! with no recording open, and zstd alone compressing the chunks just
//! recorded (the recorder's compressor, the same level).
//! The syscall per received frame comes on top; `scripts/vcan-load` measures
//! the whole daemon on a vcan bus. Then the first 6 s again at the rig's
//! own pace, which is what a full bus costs the daemon in share of a core
//! (the recorder catches up and waits between frames, as it does on a rig),
//! and once more with no recording open, which splits that share into
//! writing the recording and the rest: five interleaved rounds, printed as
//! median and range, and the pacing's own cost, which they leave out.
//! Run: `cargo bench --bench daemon_path` (`DAEMON_PATH_BURST_MS=5` paces
//! in 5 ms bursts instead of 1 ms).

#[path = "common/mod.rs"]
mod common;

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use chainrig::config::LoadedConfig;
use chainrig::core::dbc::DecodeTable;
use chainrig::core::frame::{Direction, Frame};
use chainrig::core::sequencer::{Command, Output, Sequencer};
use chainrig::daemon::recorder::{RecMsg, Recorder, json_of};
use chainrig::io::mcap::attachments::recording_metadata;
use chainrig::io::mcap::{Compression, WriterOptions};
use chainrig::sim::rig::{SimItem, Truth, VirtualRig};
use chainrig::testing::reference_config_path;

const RATE_HZ: f64 = 2000.0;

enum Input {
    Frame(Frame),
    Tick(u64),
}

fn cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

fn main() {
    let mut loaded = chainrig::io::config_files::load_config(&reference_config_path()).unwrap();
    let c = &mut loaded.config;
    c.can.transducer_rate_hz = RATE_HZ;
    c.plan.speeds_rpm = vec![60.0];
    c.plan.offsets_deg = vec![0.0];
    c.plan.repeats = 3;
    c.plan.run_length_s = 20.0;
    loaded.text = toml::to_string(&loaded.config).unwrap();

    // Pass 1: the closed loop (rig ↔ sequencer), to get the frames a real
    // plan produces and the ticks between them.
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
    let mut rig =
        VirtualRig::follower(&loaded.config, table, Truth::realistic(3, RATE_HZ)).unwrap();
    let mut seq = Sequencer::new(&loaded, true).unwrap();
    let t0 = rig.now_ns();
    seq.handle_command(
        t0,
        Command::Start {
            recording: "bench.mcap".into(),
        },
    )
    .unwrap();
    let (mut inputs, mut items) = (Vec::new(), Vec::new());
    let mut next_tick = t0;
    let mut done = false;
    while !done {
        let now = rig.now_ns();
        items.clear();
        rig.step(&mut items).unwrap();
        let f = rig.follow_mut();
        f.drive_state = u8::from(f.drive_enable);
        f.brake_state = u8::from(f.brake_enable);
        for it in &items {
            if let SimItem::Frame(_, fr) = it {
                seq.handle_frame(fr);
                inputs.push(Input::Frame(*fr));
            }
        }
        if now >= next_tick {
            next_tick += 20_000_000;
            seq.handle_timeout(now);
            inputs.push(Input::Tick(now));
        }
        while let Some(o) = seq.poll_output() {
            match &o {
                Output::Send(f) => {
                    rig.on_command(f);
                }
                Output::PlanFinished(_) => done = true,
                _ => {}
            }
        }
    }
    let frames = inputs
        .iter()
        .filter(|i| matches!(i, Input::Frame(_)))
        .count();
    let span_s = (rig.now_ns() - t0) as f64 * 1e-9;

    // Pass 2, timed: what the daemon does with those inputs, as fast as it
    // takes them.
    let (wall, cpu, size) = daemon(&loaded, t0, &inputs, false, true);
    let per_frame_us = cpu / frames as f64 * 1e6;
    println!(
        "daemon path: {frames} frames ({:.0} frames/s of rig time, {span_s:.1} s) in {wall:.2} s wall, \
         {cpu:.2} s CPU = {per_frame_us:.2} µs/frame = {:.2} % of one core per 1,000 frames/s; \
         {:.1} MB recorded",
        frames as f64 / span_s,
        per_frame_us * 1000.0 / 1e6 * 100.0,
        size as f64 / 1e6
    );

    // The floor of that on this machine, in the same run: the loop's own
    // work with no recording open, and zstd alone compressing the chunks
    // just recorded, as the writer does when a chunk closes.
    let level = match WriterOptions::default().compression {
        Compression::Zstd { level } => level as i32,
        other => panic!("the daemon records with zstd, not {other:?}"),
    };
    let (z_cpu, z_bytes) = common::zstd_compress_only(&recording_path(), level);
    let (_, bare_cpu, _) = daemon(&loaded, t0, &inputs, false, false);
    let us = |cpu: f64| cpu / frames as f64 * 1e6;
    let share = |cpu: f64| us(cpu) * frames as f64 / span_s * 1e-4;
    println!(
        "  flat out, the loop's own work (no recording open): {:.2} µs/frame = {:.2} % of one core at this rate; \
         the recording: {:.2} µs/frame = {:.2} %, of which zstd level {level} alone on its {:.1} MB of chunks: \
         {:.2} µs/frame = {:.2} % ({:.0} MB/s)",
        us(bare_cpu),
        share(bare_cpu),
        us(cpu - bare_cpu),
        share(cpu - bare_cpu),
        z_bytes as f64 / 1e6,
        us(z_cpu),
        share(z_cpu),
        z_bytes as f64 / z_cpu / 1e6
    );

    // Passes 3 and 4, in PACED_ROUNDS interleaved rounds: the first
    // PACED_S s at the rig's own pace, as the daemon meets a full bus (the
    // recorder then catches up and waits between frames, which flat out it
    // never does), with a recording open and with none (the recorder thread
    // takes the messages and drops them), which splits the share into the
    // recording (CDR, the mcap crate's writes, zstd) and the rest (sequencer,
    // its two decodes, the channel, the wake-ups' cold caches). CPU over
    // wall time is the share of a core; the same pacing with no work, timed
    // in the same round, is subtracted. One pass is some 0.2 s of CPU in
    // 10 s, so single passes swung by a factor of two (1.0-1.9 %); the
    // rounds' median and range are printed.
    let end_ns = t0 + (PACED_S * 1e9) as u64;
    let n = inputs
        .iter()
        .position(|i| input_ns(i) >= end_ns)
        .unwrap_or(inputs.len());
    let first = &inputs[..n];
    let paced_frames = first
        .iter()
        .filter(|i| matches!(i, Input::Frame(_)))
        .count();
    let (mut shares, mut bares, mut wakes) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..PACED_ROUNDS {
        let (idle_wall, idle_cpu) = pace_only(t0, first);
        wakes.push(idle_cpu / idle_wall * 100.0);
        let share_of =
            |(wall, cpu, _): (f64, f64, u64)| (cpu - idle_cpu * wall / idle_wall) / wall * 100.0;
        shares.push(share_of(daemon(&loaded, t0, first, true, true)));
        bares.push(share_of(daemon(&loaded, t0, first, true, false)));
    }
    let recording: Vec<f64> = shares.iter().zip(&bares).map(|(s, b)| s - b).collect();
    println!(
        "daemon at the rig's pace ({paced_frames} frames in {PACED_S} s, {PACED_ROUNDS} rounds): \
         {} of one core",
        median_range(&shares)
    );
    println!(
        "  of which writing the recording: {}; the rest (no recording open): {}",
        median_range(&recording),
        median_range(&bares)
    );
    println!(
        "  not counted above: the pacing itself, a sleep and a wake-up every {} ms with no work, {} of one core \
         (a reader woken for each burst pays it too)",
        burst_ms(),
        median_range(&wakes)
    );
}

fn recording_path() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("daemon-path.mcap")
}

/// "median % (min-max)" of a few shares of a core.
fn median_range(v: &[f64]) -> String {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    format!(
        "{:.2} % ({:.2}-{:.2})",
        v[v.len() / 2],
        v[0],
        v[v.len() - 1]
    )
}

/// Interleaved rounds of the paced passes.
const PACED_ROUNDS: usize = 5;

/// Rig time covered by the paced pass.
const PACED_S: f64 = 6.0;

/// The paced passes' burst: 1 ms, or `DAEMON_PATH_BURST_MS`. Longer
/// bursts show how much of the paced share comes with each wake-up.
fn burst_ms() -> u64 {
    std::env::var("DAEMON_PATH_BURST_MS").map_or(1, |v| {
        v.parse()
            .unwrap_or_else(|e| panic!("DAEMON_PATH_BURST_MS={v:?}: not a whole number of ms: {e}"))
    })
}

/// Waits until `t_ns` of rig time, counted from `t0` at `start`, in steps of
/// at least [`burst_ms`], as a socket reader gets its frames in bursts.
fn pace(start: Instant, t0: u64, t_ns: u64, next_ns: &mut u64) {
    if t_ns < *next_ns {
        return;
    }
    *next_ns = t_ns + burst_ms() * 1_000_000;
    let due = Duration::from_nanos(t_ns - t0);
    if let Some(wait) = due.checked_sub(start.elapsed()) {
        std::thread::sleep(wait);
    }
}

fn input_ns(i: &Input) -> u64 {
    match i {
        Input::Frame(f) => f.timestamp_ns,
        Input::Tick(t) => *t,
    }
}

/// The pacing of pass 3 alone: (wall s, CPU s).
fn pace_only(t0: u64, inputs: &[Input]) -> (f64, f64) {
    let (wall0, cpu0) = (Instant::now(), cpu_s());
    let mut next_ns = 0;
    for i in inputs {
        pace(wall0, t0, input_ns(i), &mut next_ns);
        black_box(i);
    }
    (wall0.elapsed().as_secs_f64(), cpu_s() - cpu0)
}

/// The sequencer and the recorder over `inputs`, flat out or at the rig's
/// pace, with a recording open or none: (wall s, CPU s, bytes recorded).
fn daemon(
    loaded: &LoadedConfig,
    t0: u64,
    inputs: &[Input],
    paced: bool,
    recording: bool,
) -> (f64, f64, u64) {
    let path = recording_path();
    // The recorder never overwrites a recording.
    let _ = std::fs::remove_file(&path);
    let mut rec = Recorder::spawn("can0".into(), 1 << 16, WriterOptions::default(), |_| {});
    let mut seq = Sequencer::new(loaded, true).unwrap();
    let loaded = std::sync::Arc::new(loaded.clone());
    let (wall0, cpu0) = (Instant::now(), cpu_s());
    seq.handle_command(
        t0,
        Command::Start {
            recording: "bench.mcap".into(),
        },
    )
    .unwrap();
    let record = |seq: &mut Sequencer, rec: &mut Recorder| {
        while let Some(o) = seq.poll_output() {
            match &o {
                Output::PlanStarted { t_ns, .. } if recording => rec.send(RecMsg::Open {
                    path: path.clone(),
                    loaded: loaded.clone(),
                    t_ns: *t_ns,
                    metadata: recording_metadata("bench", "bench"),
                }),
                Output::Send(f) => rec.send(RecMsg::Frame(Direction::Tx, *f)),
                Output::RecordRx(f) => rec.send(RecMsg::Frame(Direction::Rx, *f)),
                Output::PlanFinished(_) => {
                    let drops = rec.drops();
                    rec.send(RecMsg::Close(drops));
                }
                o => {
                    if let Some((topic, t, data)) = json_of(o) {
                        rec.send(RecMsg::Json(topic, t, data));
                    }
                }
            }
        }
    };
    let (mut next_ns, mut ticks) = (0, 0u32);
    for i in inputs {
        if paced {
            pace(wall0, t0, input_ns(i), &mut next_ns);
        }
        match i {
            Input::Frame(f) => seq.handle_frame(f),
            Input::Tick(t) => {
                seq.handle_timeout(*t);
                // The daemon's 10 Hz housekeeping hands a partial batch over.
                ticks += 1;
                if ticks % 5 == 0 {
                    rec.pump();
                }
            }
        }
        record(&mut seq, &mut rec);
    }
    rec.shutdown();
    let (wall, cpu) = (wall0.elapsed().as_secs_f64(), cpu_s() - cpu0);
    let size = std::fs::metadata(&path).map_or(0, |m| m.len());
    (wall, cpu, size)
}
