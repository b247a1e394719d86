//! Load benchmark: rig-sim at 2 kHz per transducer — about 8,100 frames/s,
//! a full 1 Mbit/s classic CAN bus — for 60 s of runs, with the daemon
//! recording. Asserts that no frame is lost (the recording holds every frame
//! the capture socket saw, rolling counters show no gap, the kernel dropped
//! none) and prints the daemon's CPU per 1,000 frames/s.
//!
//! Run by `scripts/vcan-load` (natively or in the qemu guest; figures from
//! an emulated guest are upper bounds for real hardware).

mod support;

use std::time::Instant;

use chainrig::core::frame::{Direction, Frame};
use chainrig::io::mcap::{Item, RecordError, RecordingReader};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use support::daemon::signal;
use support::rig::{Plan, SHORT};
use support::vcan::*;

/// utime + stime of a process, in seconds.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command name, which is in parentheses.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    // SAFETY: sysconf has no preconditions.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn the_daemon_holds_a_full_bus_for_60_s_without_losing_a_frame() {
    let _g = serial();
    let rate_hz: f64 = std::env::var("CHAINRIG_LOAD_RATE_HZ")
        .ok()
        .map_or(2000.0, |v| v.parse().unwrap());
    let bus = Vcan::new();
    let plan = Plan {
        speeds: &[60.0],
        repeats: 3,
        run_length_s: 20.0,
        rate_hz,
        ..SHORT
    };
    let r = rig_of("load", &plan, |c| c.safety.stale_abort_ms = 300.0);
    let cap = Capture::start(&bus.name);
    // Noise-free: the realistic rig also drops 1e-4 of its frames on purpose.
    let sim = rig_sim_with(&r, &bus.name, &["--noise", "none"]);
    let (mut d, port) = unattended(&r, &bus.name, &[]);
    wait_first_run(&r, port);
    let (t0, cpu0, sim0) = (Instant::now(), cpu_s(d.id()), cpu_s(sim.id()));
    let f0 = status(port)["bus"]["frames_rx"].as_u64().unwrap();
    wait_status(&r, port, "the end of the plan", |s| {
        s["plan"]["state"] == "idle" && s["plan"]["runs_done"] == 3
    });
    let (wall, cpu, sim_cpu) = (
        t0.elapsed().as_secs_f64(),
        cpu_s(d.id()) - cpu0,
        cpu_s(sim.id()) - sim0,
    );
    let st = status(port);
    let frames = st["bus"]["frames_rx"].as_u64().unwrap() - f0;
    let kernel_drops = st["bus"]["kernel_drops_since_start"].as_u64().unwrap();
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d, "daemon").success());
    stop_sim(sim);
    let captured = cap.finish();

    let path = recording(&r);
    let mut rx: Vec<Frame> = Vec::new();
    RecordingReader::open(&path)
        .unwrap()
        .read(2, |item| -> Result<(), RecordError> {
            if let Item::Frame {
                dir: Direction::Rx,
                frame,
                ..
            } = item
            {
                rx.push(frame);
            }
            Ok(())
        })
        .unwrap();
    let (a, b) = (rx[0].timestamp_ns, rx.last().unwrap().timestamp_ns);
    let on_bus: Vec<&Frame> = captured
        .iter()
        .filter(|f| f.timestamp_ns >= a && f.timestamp_ns <= b && f.id != 0x201 && f.id != 0x202)
        .collect();
    let span_s = (b - a) as f64 * 1e-9;
    let fps = frames as f64 / wall;
    let cpu_pct = 100.0 * cpu / wall;
    eprintln!(
        "load: {} frames recorded over {span_s:.1} s ({:.0} frames/s on the bus); \
         daemon CPU {cpu_pct:.1} % of one core = {:.2} % per 1,000 frames/s; \
         rig-sim CPU {:.1} %; kernel drops {kernel_drops}",
        rx.len(),
        on_bus.len() as f64 / span_s,
        cpu_pct / (fps / 1000.0),
        100.0 * sim_cpu / wall
    );
    assert!(span_s >= 60.0, "{span_s} s recorded");
    assert_eq!(rx.len(), on_bus.len(), "every frame on the bus is recorded");
    assert!(rx.iter().zip(&on_bus).all(|(x, y)| x == *y));
    assert_eq!(kernel_drops, 0);
    let rep = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    let lost: u64 = rep.summary.frames.by_id.values().map(|s| s.lost).sum();
    assert_eq!(lost, 0, "rolling counters show no gap");
    assert_eq!(rep.runs.len(), 3);
    // A full bus is ~8,100 frames/s. An emulated guest on a busy host may
    // not generate that much; scripts/vcan-load says how much to demand.
    let min_fps: f64 = std::env::var("CHAINRIG_LOAD_MIN_FPS")
        .ok()
        .map_or(7500.0, |v| v.parse().unwrap());
    assert!(
        on_bus.len() as f64 / span_s >= min_fps,
        "the bus carried {:.0} frames/s, less than {min_fps}",
        on_bus.len() as f64 / span_s
    );
}
