//! The daemon and `rig-sim` as separate processes on real vcan interfaces:
//! a plan end to end, replay equality, every abort cause, SIGKILL, the
//! interface going down and up, a wrong token, a full disk.
//!
//! Needs a kernel with vcan (root): `scripts/vcan-tests` runs this natively
//! or in a qemu guest. Safety is judged on kernel timestamps of a capture
//! socket on the same bus (candump-like), not on the wall clock, because the
//! guest may be several times slower than real hardware.

mod support;

use std::time::Duration;

use chainrig::core::events::{AbortCause, RigEvent};
use chainrig::core::frame::{Direction, Frame};
use chainrig::io::mcap::{Item, RecordError, RecordingReader};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use support::cli::{chainrig_ok, s};
use support::daemon::{confirm_prompts, daemon, free_port, http, log, signal};
use support::recording::{events_of, replay_finished};
use support::rig::{RATE_HZ, assert_fit_recovers, bench_points};
use support::vcan::*;

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn a_short_plan_completes_and_replays_to_the_same_bytes_and_a_wrong_token_changes_nothing() {
    attempts("plan", |_| {
        let bus = Vcan::new();
        let r = rig("plan", |_| {});
        let cap = Capture::start(&bus.name);
        let sim = rig_sim(&r, &bus.name, &[]);
        let port = free_port();
        let mut d = daemon(&r, &bus.name, port, &[]);
        wait_http(&r, port);
        wait_status(&r, port, "live values", |s| !s["live"].is_null());
        for token in [None, Some("wrong-token-wrong-token")] {
            let (code, body) = http(port, "POST", "/plan/start", token);
            assert_eq!(code, 401, "{body}");
        }
        std::thread::sleep(Duration::from_millis(300));
        let s = status(port);
        assert_eq!(
            s["plan"]["state"], "idle",
            "a refused start changed nothing"
        );
        assert!(!r.data.exists() || std::fs::read_dir(&r.data).unwrap().count() == 0);
        assert_eq!(http(port, "GET", "/results", None).0, 404);
        assert_eq!(http(port, "POST", "/plan/start", Some(TOKEN)).0, 200);
        assert_eq!(http(port, "POST", "/plan/start", Some(TOKEN)).0, 409);
        wait_status(&r, port, "the prompt", |s| !s["plan"]["prompt"].is_null());
        assert_eq!(
            http(port, "POST", "/prompt/confirm", Some("nope-nope-nope-nope")).0,
            401
        );
        assert_eq!(http(port, "POST", "/prompt/confirm", Some(TOKEN)).0, 200);
        wait_status(&r, port, "the end of the plan", |s| {
            s["plan"]["state"] == "idle" && s["plan"]["runs_done"] == 4
        });
        let (code, live) = http(port, "GET", "/results", None);
        assert_eq!(code, 200);
        let (code, metrics) = http(port, "GET", "/metrics", None);
        assert_eq!(code, 200);
        assert!(
            metrics.contains("chainrig_frames_received_total{iface="),
            "{metrics}"
        );
        assert!(metrics.contains("chainrig_runs_completed{iface=") && metrics.contains("} 4"));
        signal(&d, libc::SIGTERM);
        assert!(wait_exit(&r, &mut d, "daemon").success());
        stop_sim(sim);
        let frames = cap.finish();

        let path = recording(&r);
        let replayed = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        assert_eq!(replayed.runs.len(), 4);
        assert!(replayed.runs.iter().all(|r| r.valid), "{:?}", replayed.runs);
        assert!(!replayed.completeness.truncated);
        assert_eq!(
            replayed.to_json(),
            live,
            "live results = replayed results, byte for byte"
        );
        // The recording: every frame on the bus during the plan, with its kernel
        // timestamp; events, results and signals; the config and DBC attached.
        let mut rx = Vec::new();
        let (mut tx, mut results, mut signals, mut attachments) = (0, 0, 0, Vec::new());
        let report = RecordingReader::open(&path)
            .unwrap()
            .read(1, |item| -> Result<(), RecordError> {
                match item {
                    Item::Frame { iface, dir, frame } => {
                        assert_eq!(iface, bus.name);
                        match dir {
                            Direction::Rx => rx.push(frame),
                            Direction::Tx => tx += 1,
                        }
                    }
                    Item::Json {
                        topic: "/rig/results",
                        ..
                    } => results += 1,
                    Item::Json {
                        topic: "/rig/signals",
                        ..
                    } => signals += 1,
                    Item::Attachment { media_type, .. } => attachments.push(media_type.to_string()),
                    _ => {}
                }
                Ok(())
            })
            .unwrap();
        let chunks = report.chunks_read;
        assert_eq!(results, 4);
        assert!(signals > 100);
        assert!(attachments.iter().any(|m| m.contains("rig-config")));
        assert!(attachments.iter().any(|m| m == "text/x-dbc"));
        let (t0, t1) = (rx[0].timestamp_ns, rx.last().unwrap().timestamp_ns);
        let span_s = (t1 - t0) as f64 * 1e-9;
        assert!(
            chunks as f64 >= span_s,
            "{chunks} chunks over {span_s:.1} s"
        );
        let on_bus: Vec<&Frame> = frames
            .iter()
            .filter(|f| {
                f.timestamp_ns >= t0 && f.timestamp_ns <= t1 && f.id != 0x201 && f.id != 0x202
            })
            .collect();
        assert_eq!(
            rx.len(),
            on_bus.len(),
            "the recording has every frame on the bus"
        );
        for (a, b) in rx.iter().zip(&on_bus) {
            assert_eq!(a, *b, "same frames, same kernel timestamps");
        }
        let sent = frames
            .iter()
            .filter(|f| {
                (f.id == 0x201 || f.id == 0x202) && f.timestamp_ns >= t0 && f.timestamp_ns <= t1
            })
            .count();
        assert!(tx >= sent, "{tx} commands recorded, {sent} seen on the bus");
        eprintln!(
            "plan: {} frames over {span_s:.1} s in {chunks} chunks",
            rx.len()
        );
    });
}

/// What brings an abort case about once the first run is going.
#[derive(Clone, Copy)]
enum Trigger {
    /// rig-sim's `--fault KIND@IN_FIRST_RUN`.
    Fault(&'static str),
    /// `POST /plan/abort`, after a wrong token is refused.
    Operator,
    /// A signal to the daemon.
    Signal(i32),
    /// The daemon stopped (SIGSTOP) for this many milliseconds.
    Stall(u64),
}

/// rig-sim faults are timed from the drive's first enable: 3 s is inside
/// the first run of this plan.
const IN_FIRST_RUN: &str = "3.2";

/// How long the stall cases stop the daemon: longer than its command gap,
/// natively (400 ms) and in the emulated guest (1 s).
const STALL_MS: u64 = 2000;

/// After a stall, `/status` answers with a document the loop made after it
/// ran again, within one housekeeping period (100 ms) and the time this
/// machine was stalled; in the emulated guest, within the guest's bound
/// for the rig's safe stop.
fn assert_status_resumes(port: u16, resumed_ns: u64, what: &str) {
    let limit_ms = if emulated() { safe_within_ms() } else { 100.0 };
    loop {
        let s = status(port);
        let made = s["time_ns"].as_u64().expect("time_ns in /status");
        if made > resumed_ns {
            let ms = (made - resumed_ns) as f64 * 1e-6;
            let stalled = support::stalls::StallWatch::get().stalled_ms(resumed_ns, made);
            assert!(
                ms - stalled <= limit_ms,
                "{what}: the first status after the stall was made {ms:.0} ms after it ({stalled:.0} ms of it stalled; limit {limit_ms} ms)"
            );
            eprintln!("{what}: /status made again {ms:.0} ms after the stall");
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// After a stall that ended at `resumed_ns`, the frames `ids` (commands,
/// heartbeat) go out again: the first within [`safe_within_ms`] (less this
/// machine's stalls), then never further apart than their period and 10 ms
/// of scheduling jitter (twice the period in the emulated guest), until
/// the capture ends.
fn assert_commands_resume(cap: &[Frame], resumed_ns: u64, ids: &[u32], what: &str) {
    let watch = support::stalls::StallWatch::get();
    for &id in ids {
        let after: Vec<u64> = cap
            .iter()
            .filter(|f| f.id == id && f.timestamp_ns >= resumed_ns)
            .map(|f| f.timestamp_ns)
            .collect();
        assert!(
            after.len() > 10,
            "{what}: {id:#x} sent {} times after the stall",
            after.len()
        );
        let first_ms = (after[0] - resumed_ns) as f64 * 1e-6;
        let stalled = watch.stalled_ms(resumed_ns, after[0]);
        assert!(
            first_ms - stalled <= safe_within_ms(),
            "{what}: {id:#x} first sent {first_ms:.0} ms after the stall"
        );
        let period_ms = if id == 0x77F { 50.0 } else { 20.0 };
        let allowed = if emulated() {
            2.0 * period_ms
        } else {
            period_ms + 10.0
        };
        for w in after.windows(2) {
            let gap = (w[1] - w[0]) as f64 * 1e-6;
            let stalled = watch.stalled_ms(w[0], w[1]);
            assert!(
                gap - stalled <= allowed,
                "{what}: {id:#x} sent {gap:.1} ms apart after the stall ({stalled:.0} ms of it stalled; allowed {allowed} ms)\n{}",
                watch.describe(w[0], w[1])
            );
        }
        eprintln!(
            "{what}: {id:#x} again {first_ms:.0} ms after the stall, then {} times",
            after.len()
        );
    }
}

/// The recording's plan ended in one abort of `cause`, whose message holds
/// `message`, then the safe state and an unfinished plan end; the abort's
/// time. Both rigs' abort cases check this.
fn assert_aborted_safely(
    r: &support::rig::RigDir,
    path: &std::path::Path,
    name: &str,
    cause: AbortCause,
    message: &str,
) -> u64 {
    let events = events_of(path);
    let (c, said, t_ns) = events
        .iter()
        .find_map(|e| match &e.event {
            RigEvent::Abort { cause: c, message } => Some((*c, message.clone(), e.t_ns)),
            _ => None,
        })
        .unwrap_or_else(|| {
            panic!(
                "{name}: no abort recorded: {events:?}\n--- daemon ---\n{}",
                log(r, "daemon.log")
            )
        });
    assert_eq!(
        c,
        cause,
        "{name}: {said}\n--- daemon ---\n{}",
        log(r, "daemon.log")
    );
    assert!(
        said.contains(message),
        "{name}: the abort says «{said}», not «{message}»"
    );
    assert!(events.iter().any(|e| e.event == RigEvent::SafeState));
    assert!(matches!(
        events.last().unwrap().event,
        RigEvent::PlanEnd { completed: false }
    ));
    t_ns
}

/// One abort case: rig-sim (with the case's fault) and the daemon started
/// at once, the trigger pulled in the first run; the abort must have
/// `cause`, say `message`, leave the rig safe and the recording finished.
fn abort_case(name: &str, trigger: Trigger, cause: AbortCause, message: &str) {
    attempts(name, |_| abort_attempt(name, trigger, cause, message));
}

/// One attempt at [`abort_case`].
fn abort_attempt(name: &str, trigger: Trigger, cause: AbortCause, message: &str) {
    let bus = Vcan::new();
    let r = rig(name, |_| {});
    let cap = Capture::start(&bus.name);
    let fault = match trigger {
        Trigger::Fault(kind) => Some(format!("{kind}@{IN_FIRST_RUN}")),
        _ => None,
    };
    let sim = rig_sim(&r, &bus.name, fault.as_deref().as_slice());
    let (mut d, port) = unattended(&r, &bus.name, &["--exit-after-plan"]);
    wait_first_run(&r, port);
    let t_trigger = match trigger {
        Trigger::Fault(_) => None,
        Trigger::Operator => {
            let t = chainrig::io::can::now_ns();
            assert_eq!(
                http(port, "POST", "/plan/abort", Some("bad-bad-bad-bad-bad")).0,
                401
            );
            assert_eq!(http(port, "POST", "/plan/abort", Some(TOKEN)).0, 200);
            Some(t)
        }
        Trigger::Signal(sig) => {
            let t = chainrig::io::can::now_ns();
            signal(&d, sig);
            Some(t)
        }
        Trigger::Stall(ms) => {
            signal(&d, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(ms));
            // Safe within safe_within_ms of running again.
            let t = chainrig::io::can::now_ns();
            signal(&d, libc::SIGCONT);
            Some(t)
        }
    };
    let status = wait_exit(&r, &mut d, "daemon");
    assert!(
        status.success(),
        "{name}: daemon {status}\n{}",
        log(&r, "daemon.log")
    );
    // Let the capture see the rig come to rest.
    std::thread::sleep(Duration::from_millis(800));
    stop_sim(sim);
    let frames = cap.finish();
    let path = recording(&r);
    let t_abort_ns = assert_aborted_safely(&r, &path, name, cause, message);
    let d = Decoded { table: &r.table };
    // The fault as the bus shows it, else the trigger's own time.
    let t_fault = match cause {
        AbortCause::SensorFault | AbortCause::Overload => frames
            .iter()
            .find(|f| f.id == 0x101 && d.get(f, "TorqueIn", "Status") != 0.0)
            .map(|f| f.timestamp_ns),
        AbortCause::DriveFault => frames
            .iter()
            .find(|f| f.id == 0x181 && d.get(f, "DriveStatus", "Fault") != 0.0)
            .map(|f| f.timestamp_ns),
        AbortCause::BrakeFault => frames
            .iter()
            .find(|f| f.id == 0x182 && d.get(f, "BrakeStatus", "Fault") != 0.0)
            .map(|f| f.timestamp_ns),
        AbortCause::DriveWatchdog => frames
            .iter()
            .find(|f| {
                f.id == 0x181
                    && d.get(f, "DriveStatus", "State")
                        == f64::from(chainrig::core::protocol::STATE_WATCHDOG)
            })
            .map(|f| f.timestamp_ns),
        AbortCause::BusOff => frames.iter().find(|f| f.is_error).map(|f| f.timestamp_ns),
        AbortCause::SpeedRatio => {
            let mut speed_in = 0.0;
            frames
                .iter()
                .find(|f| {
                    if f.id == 0x111 {
                        speed_in = d.get(f, "SpeedIn", "Speed");
                    }
                    f.id == 0x112
                        && speed_in > 10.0
                        && d.get(f, "SpeedOut", "Speed") < 0.9 * speed_in
                })
                .map(|f| f.timestamp_ns)
        }
        AbortCause::Stale => {
            // Detection needs stale_abort_ms without data; safe within
            // safe_within_ms of the detection.
            let last = frames
                .iter()
                .rfind(|f| f.id == 0x111 && f.timestamp_ns < t_abort_ns)
                .map(|f| f.timestamp_ns);
            last.map(|t| t + (stale_ms() * 1e6) as u64)
        }
        _ => t_trigger,
    }
    .unwrap_or_else(|| panic!("{name}: the fault is not on the bus"));
    assert_safe_after(&r, &frames, t_fault, name);
    let rep = replay_finished(&path, name);
    assert!(
        rep.runs
            .iter()
            .any(|r| r.flags.contains(&chainrig::core::analyse::Flag::Aborted)),
        "{name}: the interrupted run is kept, flagged"
    );
}

/// The abort table: one test per row, which runs its cases in turn. A
/// case is (its rig directory's name, which failures also name; trigger;
/// cause; a part of the abort's message).
macro_rules! abort_cases {
    ($($test:ident: $(($name:literal, $trigger:expr, $cause:ident, $message:literal)),+;)+) => {
        $(
            #[test]
            #[ignore = "needs vcan: scripts/vcan-tests runs it"]
            fn $test() {
                $(abort_case($name, $trigger, AbortCause::$cause, $message);)+
            }
        )+
    };
}

abort_cases! {
    a_transducer_fault_leaves_the_rig_safe:
        ("sensor", Trigger::Fault("sensor"), SensorFault, "transducer reports a fault");
    an_overload_leaves_the_rig_safe:
        ("overload", Trigger::Fault("overload"), Overload, "transducer reports overload");
    stale_data_leaves_the_rig_safe:
        ("stale", Trigger::Fault("stale"), Stale, "no complete transducer cycle");
    a_chain_skip_leaves_the_rig_safe:
        ("chain", Trigger::Fault("chain-skip"), SpeedRatio, "(chain skip or snap)");
    a_drive_fault_leaves_the_rig_safe:
        ("drive", Trigger::Fault("drive-fault"), DriveFault, "drive reports fault code 7");
    a_brake_fault_leaves_the_rig_safe:
        ("brake", Trigger::Fault("brake-fault"), BrakeFault, "brake reports fault code 9");
    a_drive_watchdog_trip_leaves_the_rig_safe_and_the_drive_stays_stopped:
        ("drivewd", Trigger::Fault("drive-watchdog"), DriveWatchdog,
         "drive reports its command watchdog tripped");
    a_stalled_daemon_aborts_on_its_command_gap_and_leaves_the_rig_safe:
        ("stall", Trigger::Stall(STALL_MS), CommandGap, "limit safety.command_gap_abort_ms");
    a_bus_off_leaves_the_rig_safe:
        ("busoff", Trigger::Fault("bus-off"), BusOff, "bus-off");
    an_operator_abort_leaves_the_rig_safe:
        ("operator", Trigger::Operator, Operator, "operator abort");
    sigterm_sigint_sighup_and_sigquit_leave_the_rig_safe_and_the_recording_finished:
        ("sigterm", Trigger::Signal(libc::SIGTERM), Signal, "SIGTERM received"),
        ("sigint", Trigger::Signal(libc::SIGINT), Signal, "SIGINT received"),
        ("sighup", Trigger::Signal(libc::SIGHUP), Signal, "SIGHUP received"),
        ("sigquit", Trigger::Signal(libc::SIGQUIT), Signal, "SIGQUIT received");
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn sigkill_leaves_a_readable_recording_and_the_rig_stops_on_its_watchdog() {
    attempts("sigkill", |_| {
        let bus = Vcan::new();
        let r = rig("sigkill", |_| {});
        let cap = Capture::start(&bus.name);
        let sim = rig_sim(&r, &bus.name, &[]);
        let (mut d, port) = unattended(&r, &bus.name, &[]);
        wait_http(&r, port);
        wait_status(&r, port, "the second run", |s| {
            s["plan"]["state"] == "run" && s["plan"]["repeat"] == 1
        });
        // Past the recorder's next wall-clock chunk close: the first run's end is on disk.
        std::thread::sleep(chainrig::daemon::recorder::FLUSH_EVERY * 2);
        d.kill().unwrap();
        let _ = d.wait();
        // Its watchdog trips after watchdog_ms, then it coasts to rest.
        std::thread::sleep(Duration::from_millis(watchdog_ms() as u64 + 1500));
        stop_sim(sim);
        let frames = cap.finish();
        let dec = Decoded { table: &r.table };
        let last_cmd = frames.iter().rfind(|f| f.id == 0x201).unwrap().timestamp_ns;
        let tripped = frames
            .iter()
            .find(|f| {
                f.id == 0x181
                    && f.timestamp_ns > last_cmd
                    && dec.get(f, "DriveStatus", "State")
                        == f64::from(chainrig::core::protocol::STATE_WATCHDOG)
            })
            .expect("the drive's watchdog tripped");
        let after_ms = (tripped.timestamp_ns - last_cmd) as f64 * 1e-6;
        let stalled = support::stalls::StallWatch::get().stalled_ms(last_cmd, tripped.timestamp_ns);
        let wd = watchdog_ms();
        assert!(
            after_ms >= wd && after_ms - stalled < wd + 800.0,
            "watchdog ({wd} ms in this rig) tripped {after_ms:.0} ms after the last command ({stalled:.0} ms of it stalled)"
        );
        let speed = frames
            .iter()
            .rev()
            .find(|f| f.id == 0x111)
            .map(|f| dec.get(f, "SpeedIn", "Speed"))
            .unwrap();
        assert!(
            speed.abs() < 1.0,
            "the drive coasted to a stop: {speed} rpm"
        );
        let path = recording(&r);
        let rep = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        assert!(rep.completeness.truncated, "no footer after SIGKILL");
        assert!(
            rep.completeness.lost_after_s.is_some(),
            "{:?}",
            rep.completeness
        );
        assert!(rep.summary.frames.frames > 1000);
        assert!(
            !rep.runs.is_empty(),
            "the first run survived: {:?}",
            rep.completeness
        );
        eprintln!(
            "sigkill: watchdog after {after_ms:.0} ms; replay: {} runs, {:?}",
            rep.runs.len(),
            rep.completeness
        );
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn the_interface_going_down_and_up_flags_the_run_and_the_plan_recovers() {
    attempts("linkdown", |_| {
        let bus = Vcan::new();
        let r = rig("linkdown", |_| {});
        let sim = rig_sim(&r, &bus.name, &[]);
        let (mut d, port) = unattended(&r, &bus.name, &["--exit-after-plan"]);
        wait_first_run(&r, port);
        std::thread::sleep(Duration::from_millis(500));
        bus.down();
        std::thread::sleep(Duration::from_millis(800));
        bus.up();
        let status = wait_exit(&r, &mut d, "daemon");
        stop_sim(sim);
        assert!(status.success(), "{}", log(&r, "daemon.log"));
        let path = recording(&r);
        let rep = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        let flagged: Vec<_> = rep.runs.iter().filter(|r| !r.valid).collect();
        assert_eq!(flagged.len(), 1, "{:?}", rep.runs);
        assert!(
            flagged[0]
                .flags
                .contains(&chainrig::core::analyse::Flag::Aborted)
        );
        assert_eq!(
            rep.runs.iter().filter(|r| r.valid).count(),
            4,
            "all repeats done after recovery\n--- daemon ---\n{}\n--- rig-sim ---\n{}",
            log(&r, "daemon.log"),
            log(&r, "rig-sim.log")
        );
        let events = events_of(&path);
        assert!(
            events
                .iter()
                .any(|e| e.event == RigEvent::Link { up: false })
        );
        assert!(
            events
                .iter()
                .any(|e| e.event == RigEvent::Link { up: true })
        );
        assert!(matches!(
            events.last().unwrap().event,
            RigEvent::PlanEnd { completed: true }
        ));
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn a_full_disk_stops_the_plan_safely_and_keeps_what_was_written() {
    attempts("diskfull", |_| {
        let bus = Vcan::new();
        let r = rig("diskfull", |_| {});
        let disk = Tmpfs::mount(&r.data, c"size=96k");
        let cap = Capture::start(&bus.name);
        let sim = rig_sim(&r, &bus.name, &[]);
        let (mut d, _) = unattended(&r, &bus.name, &["--exit-after-plan"]);
        let status = wait_exit(&r, &mut d, "daemon");
        std::thread::sleep(Duration::from_millis(800));
        stop_sim(sim);
        let frames = cap.finish();
        let dlog = log(&r, "daemon.log");
        assert!(status.success(), "{dlog}");
        assert!(dlog.contains("No space left on device"), "{dlog}");
        let path = recording(&r);
        let rep = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        assert!(
            rep.summary.frames.frames > 0,
            "what was written is readable"
        );
        // The abort is not in the full file; the bus shows the safe stop.
        let t_abort = dlog
            .lines()
            .find(|l| l.contains("\"type\":\"abort\"") && l.contains("recording"))
            .and_then(|l| l.split("t=").nth(1))
            .and_then(|l| l.split_whitespace().next())
            .and_then(|t| t.parse::<u64>().ok())
            .unwrap_or_else(|| panic!("no recording abort in the log:\n{dlog}"));
        assert_safe_after(&r, &frames, t_abort, "full disk");
        drop(disk);
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn once_a_full_disk_is_freed_the_next_plan_starts_and_status_said_what_failed() {
    attempts("diskfreed", |_| {
        let bus = Vcan::new();
        let r = rig("diskfreed", |_| {});
        let disk = Tmpfs::mount(&r.data, c"size=96k");
        let sim = rig_sim(&r, &bus.name, &[]);
        let (mut d, port) = unattended(&r, &bus.name, &[]);
        wait_http(&r, port);
        wait_status(&r, port, "the abort for the full disk", |s| {
            s["plan"]["state"] == "idle" && s["plan"]["last_abort"][0] == "recording"
        });
        let s = status(port);
        let said = s["recorder_error"].as_str().unwrap_or_default();
        assert!(said.contains("No space left on device"), "{s}");
        // The operator frees the disk (here: a bigger tmpfs) and starts again.
        disk.remount(c"size=64m");
        let (code, body) = http(port, "POST", "/plan/start", Some(TOKEN));
        assert_eq!(code, 200, "the start after the fix: {body}");
        wait_status(&r, port, "the second plan's first run", |s| {
            s["plan"]["state"] == "run"
        });
        assert!(
            status(port)["recorder_error"].is_null(),
            "cleared by the new plan"
        );
        assert_eq!(http(port, "POST", "/plan/abort", Some(TOKEN)).0, 200);
        wait_status(&r, port, "the second plan's end", |s| {
            s["plan"]["state"] == "idle"
        });
        signal(&d, libc::SIGTERM);
        assert!(wait_exit(&r, &mut d, "daemon").success());
        stop_sim(sim);
        let mut files: Vec<_> = std::fs::read_dir(&r.data)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        files.sort();
        assert_eq!(files.len(), 2, "{files:?}");
        let rep = replay_finished(&files[1], "the second plan's recording");
        assert!(rep.summary.frames.frames > 1000);
        let events = events_of(&files[1]);
        assert!(events.iter().any(|e| matches!(
            &e.event,
            RigEvent::Abort {
                cause: AbortCause::Operator,
                ..
            }
        )));
        drop(disk);
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn an_unknown_interface_is_refused_naming_it() {
    attempts("noiface", |_| {
        let r = rig("noiface", |_| {});
        let mut d = daemon(&r, "nosuchcan7", free_port(), &[]);
        let status = wait_exit(&r, &mut d, "daemon");
        assert!(!status.success());
        let l = log(&r, "daemon.log");
        assert!(
            l.contains("CAN interface `nosuchcan7` (from --iface)")
                && l.contains("no such interface"),
            "{l}"
        );
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn the_daemon_runs_the_calibration_plan_and_calibrate_fits_its_recording() {
    attempts("calibration", |_| {
        let bus = Vcan::new();
        let r = rig("calibration", |c| {
            c.calibration.speeds_rpm = vec![50.0, 126.7, 203.3, 280.0];
            c.calibration.hold_s = 2.0;
        });
        let sim = rig_sim_with(&r, &bus.name, &["--chain-off"]);
        let port = free_port();
        let mut d = daemon(&r, &bus.name, port, &["--exit-after-plan"]);
        confirm_prompts(port, TOKEN);
        wait_http(&r, port);
        wait_status(&r, port, "live values", |s| !s["live"].is_null());
        assert_eq!(
            http(port, "POST", "/plan/calibration/start", None).0,
            401,
            "control needs the token"
        );
        let (code, body) = http(port, "POST", "/plan/calibration/start", Some(TOKEN));
        assert_eq!(code, 200, "{body}");
        wait_status(&r, port, "the calibration plan", |s| {
            s["plan"]["plan"] == "calibration"
        });
        let (code, body) = http(port, "POST", "/plan/start", Some(TOKEN));
        assert_eq!(
            code,
            409,
            "a start during the calibration plan: {body}\n--- daemon ---\n{}\n--- rig-sim ---\n{}",
            log(&r, "daemon.log"),
            log(&r, "rig-sim.log")
        );
        assert!(wait_exit(&r, &mut d, "daemon").success());
        stop_sim(sim);

        let path = recording(&r);
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        assert!(name.contains("bearing-sweep"), "{name}");
        let events = events_of(&path);
        assert!(events.iter().any(|e| matches!(&e.event,
            RigEvent::Prompt { message } if message == chainrig::core::sequencer::CHAIN_OFF_PROMPT)));
        assert!(
            events
                .iter()
                .any(|e| matches!(e.event, RigEvent::PlanEnd { completed: true })),
            "{}",
            log(&r, "daemon.log")
        );
        // The output shaft cannot be spun with the chain off: its points come
        // from a bench measurement, here rig-sim's own drag law.
        let truth = chainrig::sim::rig::Truth::realistic(1, RATE_HZ);
        let mut csv = String::from("speed_rpm,drag_nm\n");
        for (speed, drag, _) in bench_points(&truth.bearing_out, &[50.0, 126.7, 203.3, 280.0]) {
            csv += &format!("{speed},{drag}\n");
        }
        let bench = r.dir.join("bench.csv");
        std::fs::write(&bench, csv).unwrap();
        let out = r.dir.join("cal.toml");
        chainrig_ok(&[
            "calibrate",
            s(&path),
            "--output-csv",
            s(&bench),
            "--out",
            s(&out),
        ]);
        let cal = chainrig::config::BearingCalibration::from_toml_str(
            &std::fs::read_to_string(&out).unwrap(),
            "cal.toml",
        )
        .unwrap();
        assert_eq!(cal.rig, "reference-rig");
        // 4 speeds up, 3 down. A hold the guest starved of frames (its
        // counters or timestamps say so) is flagged and left out of the
        // fit, never fitted: the points are exactly the clean holds.
        let holds = replay_file(
            &path,
            ReplayOptions {
                mode: chainrig::core::pipeline::SegmentMode::Events,
                threads: 1,
                ..ReplayOptions::default()
            },
            ReplayHooks::default(),
        )
        .unwrap()
        .report
        .runs;
        assert_eq!(holds.len(), 7, "4 speeds up, 3 down");
        let (clean, left_out) = chainrig::core::calibration::points_from_runs(&holds, false);
        let starved: Vec<_> = holds
            .iter()
            .filter(|h| {
                h.flags
                    .iter()
                    .any(|f| matches!(f.as_str(), "lost_frames" | "stale"))
            })
            .collect();
        for h in &starved {
            eprintln!(
                "calibration: hold at {:.1} rpm left out, flagged {:?}",
                h.condition.speed_rpm, h.flags
            );
        }
        let starved = starved.len();
        assert_eq!(left_out, starved, "only starved holds are left out");
        assert!(left_out <= 2, "{left_out} of 7 holds starved of frames");
        assert_eq!(cal.input.points.len(), clean.len());
        assert!(cal.source.contains(&name), "{}", cal.source);
        // The standard errors are scaled by the residuals of 5 to 7 points
        // (3 to 5 degrees of freedom), and the guest's timing is not
        // reproducible: |t| > 5 has a chance of 0.4 % to 1.5 %.
        assert_fit_recovers(&cal.input, &truth.bearing_in, 5.0, "daemon on vcan, input");
    });
}

// ---- The CANopen rig: rig-sim --canopen and the daemon on canopen-rig.toml.

/// The drive's and brake's heartbeat consumer time (0x1016): above the
/// daemon's command gap, as the config check demands, like rig-sim's
/// reference-protocol watchdogs ([`watchdog_ms`]).
fn consumer_ms() -> u16 {
    watchdog_ms() as u16
}

/// The CANopen nodes' own heartbeat timeouts as the daemon watches them:
/// the shipped 350 ms natively, above the guest's stalls under emulation.
fn node_heartbeat_timeout_ms() -> Option<f64> {
    emulated().then_some(1000.0)
}

/// A test's directory with the [`SHORT`](support::rig::SHORT) plan on the CANopen rig.
fn canopen_rig(name: &str) -> support::rig::RigDir {
    let dir = support::cli::fresh(
        std::env::temp_dir().join(format!("chainrig-vcan-co-{name}-{}", std::process::id())),
    );
    support::rig::SHORT.canopen_rig_dir(dir, &format!("{TOKEN}\n"), |c| {
        emulation_allowances(c);
        // The CANopen rig's own watchdogs and staleness, scaled the same
        // (on a rig: 200 ms consumers, 50 ms stale).
        for axis in [&mut c.actuators.drive, &mut c.actuators.brake]
            .into_iter()
            .flatten()
        {
            axis.heartbeat_consumer_ms = consumer_ms();
        }
        if let (Some(t), Some(co)) = (node_heartbeat_timeout_ms(), c.canopen.as_mut()) {
            for n in &mut co.nodes {
                n.heartbeat_timeout_ms = t;
            }
        }
        c.validity.stale_timeout_ms = stale_ms();
    })
}

/// rig-sim --canopen on `iface`, once its devices have powered up (their
/// boot-up messages are on the bus): a master that resets nodes nobody
/// runs yet would wait for boot-ups in vain.
fn canopen_sim(
    r: &support::rig::RigDir,
    cap: &Capture,
    iface: &str,
    faults: &[String],
) -> support::daemon::Proc {
    let mut args = vec!["--canopen".to_string()];
    for f in faults {
        args.push("--fault".into());
        args.push(f.clone());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let sim = rig_sim_with(r, iface, &args);
    cap.wait_for_or(
        "the virtual devices' boot-ups",
        |f| f.id == 0x706 && f.data[0] == 0,
        || format!("--- rig-sim ---\n{}", log(r, "rig-sim.log")),
    );
    sim
}

/// From the capture, on the CANopen rig: after `t_ns` the brake's first
/// RPDO releases it (controlword 0, target 0) within [`safe_within_ms`]; the drive
/// gets only quick stop or disable voltage, its target never rises, it
/// ends disabled; the output shaft ends at rest.
fn assert_safe_402_after(r: &support::rig::RigDir, cap: &[Frame], t_ns: u64, what: &str) {
    let d = Decoded { table: &r.table };
    let brake = cap
        .iter()
        .find(|f| {
            f.id == 0x206 && f.timestamp_ns >= t_ns && d.get(f, "BrakeRpdo1", "Controlword") == 0.0
        })
        .unwrap_or_else(|| panic!("{what}: no brake release after the fault"));
    assert_eq!(d.get(brake, "BrakeRpdo1", "TargetTorque"), 0.0, "{what}");
    released_ms(t_ns, brake.timestamp_ns, what);
    let drive: Vec<&Frame> = cap
        .iter()
        .filter(|f| f.id == 0x205 && f.timestamp_ns >= brake.timestamp_ns)
        .collect();
    for f in &drive {
        let cw = d.get(f, "DriveRpdo1", "Controlword");
        assert!(
            cw == 2.0 || cw == 0.0,
            "{what}: drive controlword {cw} while stopping"
        );
    }
    for w in drive.windows(2) {
        assert!(
            d.get(w[1], "DriveRpdo1", "TargetVelocity")
                <= d.get(w[0], "DriveRpdo1", "TargetVelocity"),
            "{what}: drive target rose during the safe stop"
        );
    }
    let last = drive
        .last()
        .unwrap_or_else(|| panic!("{what}: no drive command after the fault"));
    assert_eq!(
        d.get(last, "DriveRpdo1", "Controlword"),
        0.0,
        "{what}: ends disabled"
    );
    let speed = cap
        .iter()
        .rev()
        .find(|f| f.id == 0x184)
        .map_or(0.0, |f| d.get(f, "EncoderOutTpdo1", "Speed"));
    assert!(speed.abs() < 1.0, "{what}: still at {speed} rpm");
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn a_plan_on_the_canopen_rig_completes_and_replays_to_the_same_bytes() {
    attempts("canopen-plan", |_| {
        let bus = Vcan::new();
        let r = canopen_rig("plan");
        let cap = Capture::start(&bus.name);
        let sim = canopen_sim(&r, &cap, &bus.name, &[]);
        let (mut d, port) = unattended(&r, &bus.name, &[]);
        wait_http(&r, port);
        wait_status(&r, port, "the end of the plan", |s| {
            s["plan"]["state"] == "idle" && s["plan"]["runs_done"] == 4
        });
        let (code, live) = http(port, "GET", "/results", None);
        assert_eq!(code, 200);
        signal(&d, libc::SIGTERM);
        assert!(wait_exit(&r, &mut d, "daemon").success());
        stop_sim(sim);
        let frames = cap.finish();
        let path = recording(&r);
        let replayed = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        assert_eq!(replayed.runs.len(), 4);
        assert!(replayed.runs.iter().all(|r| r.valid), "{:?}", replayed.runs);
        assert_eq!(
            replayed.to_json(),
            live,
            "live results = replayed results, byte for byte"
        );
        // The start-up on the bus: NMT reset of each node, their boot-ups, the
        // SDO configuration, NMT start; NMT stop at the end.
        let nmt: Vec<(u8, u8)> = frames
            .iter()
            .filter(|f| f.id == 0)
            .map(|f| (f.data[0], f.data[1]))
            .collect();
        let expect: Vec<(u8, u8)> = [0x81u8, 0x01, 0x02]
            .iter()
            .flat_map(|&c| (1..=6).map(move |n| (c, n)))
            .collect();
        assert_eq!(nmt, expect);
        let reset = frames
            .iter()
            .find(|f| f.id == 0 && f.data[0] == 0x81)
            .unwrap()
            .timestamp_ns;
        assert_eq!(
            frames
                .iter()
                .filter(|f| f.timestamp_ns > reset
                    && (0x701..=0x706).contains(&f.id)
                    && f.dlc == 1
                    && f.data[0] == 0)
                .count(),
            6,
            "one boot-up per node after the reset"
        );
        assert!(frames.iter().any(|f| f.id == 0x080), "SYNC");
        assert!(
            frames.iter().any(|f| f.id == 0x585),
            "the drive answers SDO"
        );
        let events = events_of(&path);
        assert!(
            matches!(
                events.last().unwrap().event,
                RigEvent::PlanEnd { completed: true }
            ),
            "the last events: {:?}\n--- daemon ---\n{}",
            &events[events.len().saturating_sub(4)..],
            log(&r, "daemon.log")
        );
    });
}

/// What brings a CANopen abort about: a rig-sim fault in the first run,
/// or at start-up.
fn canopen_abort_case(name: &str, fault: &str, cause: AbortCause, message: &str) {
    attempts(name, |_| canopen_abort_attempt(name, fault, cause, message));
}

fn canopen_abort_attempt(name: &str, fault: &str, cause: AbortCause, message: &str) {
    let bus = Vcan::new();
    let r = canopen_rig(name);
    let cap = Capture::start(&bus.name);
    let sim = canopen_sim(&r, &cap, &bus.name, &[format!("{fault}@{IN_FIRST_RUN}")]);
    let (mut d, _) = unattended(&r, &bus.name, &["--exit-after-plan"]);
    let status = wait_exit(&r, &mut d, "daemon");
    assert!(
        status.success(),
        "{name}: daemon {status}\n{}",
        log(&r, "daemon.log")
    );
    std::thread::sleep(Duration::from_millis(1500));
    stop_sim(sim);
    let frames = cap.finish();
    let path = recording(&r);
    let t_abort_ns = assert_aborted_safely(&r, &path, name, cause, message);
    let emcy = |node: u32, code: u16| {
        frames
            .iter()
            .find(|f| f.id == 0x080 + node && f.data[..2] == code.to_le_bytes())
            .map(|f| f.timestamp_ns)
    };
    let started = frames
        .iter()
        .rfind(|f| f.id == 0 && f.data[0] == 0x01)
        .map_or(0, |f| f.timestamp_ns);
    let t_fault = match fault {
        "emcy" => emcy(1, 0x5000),
        "overspeed" => emcy(5, 0x8400),
        "reboot" => frames
            .iter()
            .find(|f| f.id == 0x703 && f.data[0] == 0 && f.timestamp_ns > started)
            .map(|f| f.timestamp_ns),
        // Detected only once its timeout is over.
        _ => Some(t_abort_ns),
    }
    .unwrap_or_else(|| panic!("{name}: the fault is not on the bus"));
    if fault == "sdo-abort" {
        assert!(
            frames.iter().any(|f| f.id == 0x585 && f.data[0] == 0x80),
            "{name}: the drive's SDO abort is on the bus"
        );
        let dec = Decoded { table: &r.table };
        assert!(
            frames.iter().filter(|f| f.id == 0x205).all(|f| dec.get(
                f,
                "DriveRpdo1",
                "Controlword"
            ) == 0.0),
            "{name}: the drive was never enabled"
        );
        assert!(
            !frames.iter().any(|f| f.id == 0 && f.data[0] == 0x01),
            "{name}: no node started"
        );
    } else {
        assert_safe_402_after(&r, &frames, t_fault, name);
    }
    replay_finished(&path, name);
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn canopen_faults_leave_the_rig_safe_with_their_own_reasons() {
    for (name, fault, cause, message) in [
        (
            "emcy",
            "emcy",
            AbortCause::Emergency,
            "node 1 (torque_in): EMCY 0x5000 (device hardware)",
        ),
        (
            "hbloss",
            "heartbeat-loss",
            AbortCause::HeartbeatLost,
            "node 4 (encoder_out): no heartbeat for",
        ),
        (
            "reboot",
            "reboot",
            AbortCause::NodeReset,
            "node 3 (encoder_in) rebooted mid-plan",
        ),
        (
            "overspeed",
            "overspeed",
            AbortCause::DriveFault,
            "node 5 (drive): EMCY 0x8400",
        ),
        (
            "sdoabort",
            "sdo-abort",
            AbortCause::Startup,
            "node 5 (drive): writing 0x2bf20 to 0x607F:00 refused: SDO abort 0x06090031",
        ),
    ] {
        canopen_abort_case(name, fault, cause, message);
    }
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn sigkill_on_the_canopen_rig_and_the_drive_stops_by_its_heartbeat_consumer() {
    attempts("canopen-sigkill", |_| {
        let bus = Vcan::new();
        let r = canopen_rig("sigkill");
        let cap = Capture::start(&bus.name);
        let sim = canopen_sim(&r, &cap, &bus.name, &[]);
        let (mut d, port) = unattended(&r, &bus.name, &[]);
        wait_http(&r, port);
        wait_status(&r, port, "the second run", |s| {
            s["plan"]["state"] == "run" && s["plan"]["repeat"] == 1
        });
        d.kill().unwrap();
        let _ = d.wait();
        std::thread::sleep(Duration::from_millis(u64::from(consumer_ms()) + 1500));
        stop_sim(sim);
        let frames = cap.finish();
        let last_hb = frames.iter().rfind(|f| f.id == 0x77F).unwrap().timestamp_ns;
        let tripped = frames
            .iter()
            .find(|f| f.id == 0x085 && f.timestamp_ns > last_hb && f.data[..2] == [0x30, 0x81])
            .expect("the drive's heartbeat consumer tripped (EMCY 0x8130)");
        let after_ms = (tripped.timestamp_ns - last_hb) as f64 * 1e-6;
        let consumer_ms = f64::from(consumer_ms());
        let stalled = support::stalls::StallWatch::get().stalled_ms(last_hb, tripped.timestamp_ns);
        assert!(
            after_ms >= consumer_ms && after_ms - stalled < consumer_ms + 800.0,
            "the drive stopped {after_ms:.0} ms after chainrig's last heartbeat ({stalled:.0} ms of it stalled; consumer time {consumer_ms} ms)"
        );
        let dec = Decoded { table: &r.table };
        let speed = frames
            .iter()
            .rev()
            .find(|f| f.id == 0x183)
            .map(|f| dec.get(f, "EncoderInTpdo1", "Speed"))
            .unwrap();
        assert!(speed.abs() < 1.0, "the drive stopped itself: {speed} rpm");
        eprintln!(
            "canopen sigkill: drive stopped itself {after_ms:.0} ms after the last heartbeat"
        );
    });
}

/// The daemon stopped for [`STALL_MS`] mid-run (SIGSTOP, SIGCONT) on either
/// rig, rig-sim running on: it aborts once on its command gap with the
/// stall's length, `/status` is made again within a housekeeping period,
/// the commands (and on CANopen its heartbeat) go out again at once and
/// then at their period, the rig is brought to its safe state, no cause is
/// recorded twice, and the recording is finished.
fn stall_case(name: &str, canopen: bool) {
    attempts(name, |_| {
        let bus = Vcan::new();
        let r = if canopen {
            canopen_rig(name)
        } else {
            rig(name, |_| {})
        };
        let cap = Capture::start(&bus.name);
        let sim = if canopen {
            canopen_sim(&r, &cap, &bus.name, &[])
        } else {
            rig_sim(&r, &bus.name, &[])
        };
        let (mut d, port) = unattended(&r, &bus.name, &[]);
        wait_first_run(&r, port);
        signal(&d, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(STALL_MS));
        let t = chainrig::io::can::now_ns();
        signal(&d, libc::SIGCONT);
        assert_status_resumes(port, t, name);
        wait_status(&r, port, "the safe stop", |s| {
            s["plan"]["state"] == "idle" && s["plan"]["last_abort"][0] == "command_gap"
        });
        // Idle and in control: the commands (disabled) and heartbeat go on.
        std::thread::sleep(Duration::from_millis(1000));
        signal(&d, libc::SIGTERM);
        assert!(wait_exit(&r, &mut d, "daemon").success());
        std::thread::sleep(Duration::from_millis(300));
        stop_sim(sim);
        let frames = cap.finish();
        let path = recording(&r);
        let events = events_of(&path);
        let aborts: Vec<&String> = events
            .iter()
            .filter_map(|e| match &e.event {
                RigEvent::Abort { message, .. } => Some(message),
                _ => None,
            })
            .collect();
        assert_eq!(aborts.len(), 1, "{name}: {aborts:?}");
        let said_ms: f64 = aborts[0]
            .strip_prefix("no command sent for ")
            .and_then(|m| m.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{name}: the abort says «{}»", aborts[0]));
        assert!(
            said_ms >= STALL_MS as f64 * 0.9,
            "{name}: the abort says {said_ms} ms for a {STALL_MS} ms stall"
        );
        let mut sources: Vec<&str> = events
            .iter()
            .filter_map(|e| match &e.event {
                RigEvent::Fault { source, .. } => Some(source.as_str()),
                _ => None,
            })
            .collect();
        let n = sources.len();
        sources.sort();
        sources.dedup();
        assert_eq!(
            sources.len(),
            n,
            "{name}: a cause recorded twice: {events:?}"
        );
        if canopen {
            assert_safe_402_after(&r, &frames, t, name);
            assert_commands_resume(&frames, t, &[0x205, 0x206, 0x77F], name);
        } else {
            assert_safe_after(&r, &frames, t, name);
            assert_commands_resume(&frames, t, &[0x201, 0x202], name);
        }
        replay_finished(&path, name);
    });
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn a_stall_of_its_own_leaves_the_daemon_in_control_of_the_reference_rig() {
    stall_case("stall-own", false);
}

#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn a_stall_of_its_own_leaves_the_daemon_in_control_of_the_canopen_rig() {
    stall_case("co-stall-own", true);
}

/// What the retries of [`attempts`] rest on, checked on a real stop of
/// this very process: every CPU's watcher sees it, about as long as it was.
#[test]
#[ignore = "needs vcan: scripts/vcan-tests runs it"]
fn the_stall_watch_sees_a_stop_of_this_process() {
    attempts("stall-watch", |_| {
        let watch = support::stalls::StallWatch::get();
        std::thread::sleep(Duration::from_millis(100));
        let t0 = chainrig::io::can::now_ns();
        let pid = std::process::id();
        let st = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("kill -STOP {pid}; sleep 0.4; kill -CONT {pid}"))
            .status()
            .unwrap();
        assert!(st.success());
        std::thread::sleep(Duration::from_millis(100));
        let t1 = chainrig::io::can::now_ns();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let seen = watch.within(t0, t1);
        for cpu in 0..cpus {
            let longest = seen
                .iter()
                .filter(|s| s.cpu == cpu)
                .map(|s| s.ms())
                .fold(0.0, f64::max);
            assert!(
                (350.0..2000.0).contains(&longest),
                "CPU {cpu}: longest stall {longest:.0} ms for a 400 ms stop\n{}",
                watch.describe(t0, t1)
            );
        }
        eprintln!(
            "stall watch: {}; real-time watchers: {}",
            watch.describe(t0, t1),
            watch.realtime()
        );
    });
}
