//! The daemon and `rig-sim` as separate processes on real vcan interfaces:
//! a plan end to end, replay equality, every abort cause, SIGKILL, the
//! interface going down and up, a wrong token, a full disk.
//!
//! Needs a kernel with vcan (root): `scripts/vcan-tests` runs this natively
//! or in a qemu guest. Safety is judged on kernel timestamps of a capture
//! socket on the same bus (candump-like), not on the wall clock, because the
//! guest may be several times slower than real hardware.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use chainrig::can::{from_socketcan, open_blocking, system_time_ns};
use chainrig::config::{LoadedConfig, RigConfig, reference_config_path};
use chainrig::dbc::DecodeTable;
use chainrig::events::{AbortCause, EVENTS_TOPIC, RigEvent, TimedEvent};
use chainrig::frame::{Direction, Frame};
use chainrig::record::{Item, RecordError, RecordingReader};
use chainrig::replay::{ReplayOptions, replay_file};
use socketcan::{CanInterface, Socket};

const EXE: &str = env!("CARGO_BIN_EXE_chainrig");
const TOKEN: &str = "vcan-suite-token-0123456789";
const RATE_HZ: f64 = 200.0;
/// Emulated guests are slow: waits are long, assertions are on timestamps.
const PATIENCE: Duration = Duration::from_secs(240);

/// One test at a time: a guest has one or two CPUs, and timing is what we measure.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

struct Vcan {
    name: String,
    iface: Option<CanInterface>,
}

impl Vcan {
    fn new() -> Vcan {
        static N: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "vct{}x{}",
            std::process::id() % 10_000,
            N.fetch_add(1, Ordering::SeqCst)
        );
        let iface = CanInterface::create_vcan(&name, None).unwrap_or_else(|e| {
            panic!("creating vcan {name} (needs root and the vcan module): {e}")
        });
        iface.bring_up().expect("bringing the vcan up");
        Vcan {
            name,
            iface: Some(iface),
        }
    }
    fn down(&self) {
        self.iface.as_ref().unwrap().bring_down().unwrap();
    }
    fn up(&self) {
        self.iface.as_ref().unwrap().bring_up().unwrap();
    }
}

impl Drop for Vcan {
    fn drop(&mut self) {
        if let Some(i) = self.iface.take() {
            let _ = i.delete();
        }
    }
}

/// Every frame on the bus with its kernel receive timestamp.
struct Capture {
    frames: Arc<Mutex<Vec<Frame>>>,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Capture {
    fn start(iface: &str) -> Capture {
        let sock = open_blocking(iface, "test capture").unwrap();
        sock.set_read_timeout(Duration::from_millis(50)).unwrap();
        let frames = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (f, s) = (Arc::clone(&frames), Arc::clone(&stop));
        let handle = std::thread::spawn(move || {
            while !s.load(Ordering::SeqCst) {
                // Errors (timeouts, the interface going down) just mean no frame.
                if let Ok((frame, ts)) = sock.read_frame_with_timestamp() {
                    f.lock()
                        .unwrap()
                        .push(from_socketcan(&frame, system_time_ns(ts)));
                }
            }
        });
        Capture {
            frames,
            stop,
            handle: Some(handle),
        }
    }
    fn finish(mut self) -> Vec<Frame> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.take().unwrap().join().unwrap();
        std::mem::take(&mut *self.frames.lock().unwrap())
    }
}

struct Rig {
    dir: PathBuf,
    config: PathBuf,
    data: PathBuf,
    table: DecodeTable,
}

/// A test's directory with a config for a short plan (2 conditions × 2
/// repeats × 2 s), its DBC, bearings and the token.
fn rig(name: &str, edit: impl FnOnce(&mut RigConfig)) -> Rig {
    let dir = std::env::temp_dir().join(format!("chainrig-vcan-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let src = reference_config_path();
    let src_dir = src.parent().unwrap();
    for f in ["reference-rig.dbc", "reference-rig-bearings.toml"] {
        std::fs::copy(src_dir.join(f), dir.join(f)).unwrap();
    }
    let loaded = LoadedConfig::load(&src).unwrap();
    let mut c = loaded.config.clone();
    c.can.transducer_rate_hz = RATE_HZ;
    c.plan.speeds_rpm = vec![40.0, 60.0];
    c.plan.torques_nm = vec![5.0];
    c.plan.offsets_deg = vec![0.0];
    c.plan.repeats = 2;
    c.plan.run_length_s = 2.0;
    c.plan.settle_s = 0.5;
    c.steady.settle_s = 1.0;
    c.tare.duration_s = 1.0;
    // Guests under emulation miss a tick now and then.
    c.safety.stale_abort_ms = 150.0;
    c.daemon.token_file = Some("token".into());
    edit(&mut c);
    let config = dir.join("rig.toml");
    std::fs::write(&config, toml::to_string(&c).unwrap()).unwrap();
    std::fs::write(dir.join("token"), format!("{TOKEN}\n")).unwrap();
    let data = dir.join("data");
    Rig {
        table: DecodeTable::from_dbc_str(&loaded.dbc_text, "dbc").unwrap(),
        dir,
        config,
        data,
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn spawn(dir: &Path, log: &str, args: &[&str]) -> Child {
    let out = std::fs::File::create(dir.join(log)).unwrap();
    Command::new(EXE)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out.try_clone().unwrap())
        .stderr(out)
        .spawn()
        .unwrap()
}

fn rig_sim(r: &Rig, iface: &str, faults: &[&str]) -> Child {
    let mut args = vec![
        "rig-sim",
        "--iface",
        iface,
        "--config",
        r.config.to_str().unwrap(),
    ];
    for f in faults {
        args.push("--fault");
        args.push(f);
    }
    spawn(&r.dir, "rig-sim.log", &args)
}

fn daemon(r: &Rig, iface: &str, port: u16, extra: &[&str]) -> Child {
    let listen = format!("127.0.0.1:{port}");
    let mut args = vec![
        "daemon",
        "--config",
        r.config.to_str().unwrap(),
        "--iface",
        iface,
        "--data-dir",
        r.data.to_str().unwrap(),
        "--listen",
        &listen,
    ];
    args.extend_from_slice(extra);
    spawn(&r.dir, "daemon.log", &args)
}

fn log(r: &Rig, name: &str) -> String {
    std::fs::read_to_string(r.dir.join(name)).unwrap_or_default()
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

fn wait_exit(r: &Rig, child: &mut Child, what: &str) -> std::process::ExitStatus {
    let end = Instant::now() + PATIENCE;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!(
                "{what} did not exit\n--- daemon ---\n{}\n--- rig-sim ---\n{}",
                log(r, "daemon.log"),
                log(r, "rig-sim.log")
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A bare HTTP/1.1 request: (status, body).
fn http(port: u16, method: &str, path: &str, token: Option<&str>) -> (u16, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let status = resp[9..12].parse().unwrap();
    let body = resp.split_once("\r\n\r\n").map_or("", |x| x.1).to_string();
    (status, body)
}

fn wait_http(r: &Rig, port: u16) {
    let end = Instant::now() + PATIENCE;
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < end,
            "daemon never listened:\n{}",
            log(r, "daemon.log")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn status(port: u16) -> serde_json::Value {
    let (code, body) = http(port, "GET", "/status", None);
    assert_eq!(code, 200);
    serde_json::from_str(&body).unwrap()
}

fn wait_status(r: &Rig, port: u16, what: &str, f: impl Fn(&serde_json::Value) -> bool) {
    let end = Instant::now() + PATIENCE;
    loop {
        let s = status(port);
        if f(&s) {
            return;
        }
        assert!(
            Instant::now() < end,
            "waiting for {what}; last status {s}\n--- daemon ---\n{}",
            log(r, "daemon.log")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn recording(r: &Rig) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&r.data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "one recording per plan: {files:?}");
    files.pop().unwrap()
}

fn events_of(path: &Path) -> Vec<TimedEvent> {
    let mut events = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Json { topic, data, .. } = item
                && topic == EVENTS_TOPIC
            {
                events.push(serde_json::from_slice(data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    events
}

struct Decoded<'a> {
    table: &'a DecodeTable,
}

impl Decoded<'_> {
    fn get(&self, f: &Frame, msg: &str, sig: &str) -> f64 {
        self.table
            .decode(self.table.signal(msg, sig).unwrap(), &f.data)
    }
}

/// From the capture: the first BrakeCommand after `t_ns` must release the
/// brake within 200 ms, the drive must then only ramp down and end
/// disabled, and the rig must end at standstill.
fn assert_safe_after(r: &Rig, cap: &[Frame], t_ns: u64, what: &str) {
    let d = Decoded { table: &r.table };
    let brake = cap
        .iter()
        .filter(|f| f.id == 0x202 && f.timestamp_ns >= t_ns)
        .find(|f| d.get(f, "BrakeCommand", "TorqueSetpoint") == 0.0)
        .unwrap_or_else(|| panic!("{what}: no brake release after the fault"));
    assert_eq!(d.get(brake, "BrakeCommand", "Enable"), 0.0, "{what}");
    let ms = (brake.timestamp_ns - t_ns) as f64 * 1e-6;
    assert!(
        ms <= 200.0,
        "{what}: brake released {ms:.1} ms after the fault"
    );
    let drive: Vec<&Frame> = cap
        .iter()
        .filter(|f| f.id == 0x201 && f.timestamp_ns >= brake.timestamp_ns)
        .collect();
    for w in drive.windows(2) {
        assert!(
            d.get(w[1], "DriveCommand", "SpeedSetpoint")
                <= d.get(w[0], "DriveCommand", "SpeedSetpoint"),
            "{what}: drive setpoint rose during the safe stop"
        );
    }
    let last = drive
        .last()
        .unwrap_or_else(|| panic!("{what}: no drive command after the fault"));
    assert_eq!(d.get(last, "DriveCommand", "Enable"), 0.0, "{what}");
    // SpeedOut: a stale-data case silences SpeedIn.
    let speed = cap
        .iter()
        .rev()
        .find(|f| f.id == 0x112)
        .map_or(0.0, |f| d.get(f, "SpeedOut", "Speed"));
    assert!(speed.abs() < 1.0, "{what}: still at {speed} rpm");
    let drive = cap.iter().rev().find(|f| f.id == 0x181).unwrap();
    assert_ne!(
        d.get(drive, "DriveStatus", "State"),
        f64::from(chainrig::rigsim::STATE_ENABLED),
        "{what}: the drive ends disabled"
    );
    eprintln!("{what}: brake released {ms:.1} ms after the fault");
}

#[test]
fn a_short_plan_completes_and_replays_to_the_same_bytes_and_a_wrong_token_changes_nothing() {
    let _g = serial();
    let bus = Vcan::new();
    let r = rig("plan", |_| {});
    let cap = Capture::start(&bus.name);
    let mut sim = rig_sim(&r, &bus.name, &[]);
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
    sim.kill().unwrap();
    let _ = sim.wait();
    let frames = cap.finish();

    let path = recording(&r);
    let replayed = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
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
        .filter(|f| f.timestamp_ns >= t0 && f.timestamp_ns <= t1 && f.id != 0x201 && f.id != 0x202)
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
}

/// One abort case: rig-sim with `faults`, the daemon started at once;
/// `trigger` may act on the running daemon (HTTP, signals).
fn abort_case(
    name: &str,
    cause: AbortCause,
    faults: &[&str],
    trigger: impl FnOnce(&Rig, u16, &Child) -> Option<u64>,
) {
    let _g = serial();
    let bus = Vcan::new();
    let r = rig(name, |_| {});
    let cap = Capture::start(&bus.name);
    let mut sim = rig_sim(&r, &bus.name, faults);
    let port = free_port();
    let mut d = daemon(
        &r,
        &bus.name,
        port,
        &["--start", "--auto-confirm", "--exit-after-plan"],
    );
    wait_http(&r, port);
    wait_status(&r, port, "the first run", |s| s["plan"]["state"] == "run");
    let t_trigger = trigger(&r, port, &d);
    let status = wait_exit(&r, &mut d, "daemon");
    assert!(
        status.success(),
        "{name}: daemon {status}\n{}",
        log(&r, "daemon.log")
    );
    // Let the capture see the rig come to rest.
    std::thread::sleep(Duration::from_millis(800));
    sim.kill().unwrap();
    let _ = sim.wait();
    let frames = cap.finish();
    let path = recording(&r);
    let events = events_of(&path);
    let abort = events
        .iter()
        .find_map(|e| match &e.event {
            RigEvent::Abort { cause: c, message } => Some((*c, message.clone(), e.t_ns)),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{name}: no abort recorded: {events:?}"));
    assert_eq!(abort.0, cause, "{name}: {}", abort.1);
    assert!(events.iter().any(|e| e.event == RigEvent::SafeState));
    assert!(matches!(
        events.last().unwrap().event,
        RigEvent::PlanEnd { completed: false }
    ));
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
            // 200 ms of the detection.
            let last = frames
                .iter()
                .rfind(|f| f.id == 0x111 && f.timestamp_ns < abort.2)
                .map(|f| f.timestamp_ns);
            last.map(|t| t + 150_000_000)
        }
        _ => t_trigger,
    }
    .unwrap_or_else(|| panic!("{name}: the fault is not on the bus"));
    assert_safe_after(&r, &frames, t_fault, name);
    let rep = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
    assert!(
        rep.runs
            .iter()
            .any(|r| r.flags.contains(&chainrig::analyse::Flag::Aborted)),
        "{name}: the interrupted run is kept, flagged"
    );
}

/// rig-sim faults are timed from the drive's first enable: 3 s is inside
/// the first run of this plan.
const IN_FIRST_RUN: &str = "3.2";

#[test]
fn a_transducer_fault_leaves_the_rig_safe() {
    abort_case(
        "sensor",
        AbortCause::SensorFault,
        &[&format!("sensor@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn an_overload_leaves_the_rig_safe() {
    abort_case(
        "overload",
        AbortCause::Overload,
        &[&format!("overload@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn stale_data_leaves_the_rig_safe() {
    abort_case(
        "stale",
        AbortCause::Stale,
        &[&format!("stale@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn a_chain_skip_leaves_the_rig_safe() {
    abort_case(
        "chain",
        AbortCause::SpeedRatio,
        &[&format!("chain-skip@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn a_drive_fault_leaves_the_rig_safe() {
    abort_case(
        "drive",
        AbortCause::DriveFault,
        &[&format!("drive-fault@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn a_bus_off_leaves_the_rig_safe() {
    abort_case(
        "busoff",
        AbortCause::BusOff,
        &[&format!("bus-off@{IN_FIRST_RUN}")],
        |_, _, _| None,
    );
}

#[test]
fn an_operator_abort_leaves_the_rig_safe() {
    abort_case("operator", AbortCause::Operator, &[], |_, port, _| {
        let t = chainrig::can::now_ns();
        assert_eq!(
            http(port, "POST", "/plan/abort", Some("bad-bad-bad-bad-bad")).0,
            401
        );
        assert_eq!(http(port, "POST", "/plan/abort", Some(TOKEN)).0, 200);
        Some(t)
    });
}

#[test]
fn sigterm_and_sigint_leave_the_rig_safe_and_the_recording_finished() {
    for (name, sig) in [("sigterm", libc::SIGTERM), ("sigint", libc::SIGINT)] {
        abort_case(name, AbortCause::Signal, &[], |_, _, d| {
            let t = chainrig::can::now_ns();
            signal(d, sig);
            Some(t)
        });
    }
}

#[test]
fn sigkill_leaves_a_readable_recording_and_the_rig_stops_on_its_watchdog() {
    let _g = serial();
    let bus = Vcan::new();
    let r = rig("sigkill", |_| {});
    let cap = Capture::start(&bus.name);
    let mut sim = rig_sim(&r, &bus.name, &[]);
    let port = free_port();
    let mut d = daemon(&r, &bus.name, port, &["--start", "--auto-confirm"]);
    wait_http(&r, port);
    wait_status(&r, port, "the second run", |s| {
        s["plan"]["state"] == "run" && s["plan"]["repeat"] == 1
    });
    // Past the recorder's next wall-clock chunk close: the first run's end is on disk.
    std::thread::sleep(chainrig::recorder::FLUSH_EVERY * 2);
    d.kill().unwrap();
    let _ = d.wait();
    std::thread::sleep(Duration::from_millis(1500));
    sim.kill().unwrap();
    let _ = sim.wait();
    let frames = cap.finish();
    let dec = Decoded { table: &r.table };
    let last_cmd = frames.iter().rfind(|f| f.id == 0x201).unwrap().timestamp_ns;
    let tripped = frames
        .iter()
        .find(|f| {
            f.id == 0x181
                && f.timestamp_ns > last_cmd
                && dec.get(f, "DriveStatus", "State") == f64::from(chainrig::rigsim::STATE_WATCHDOG)
        })
        .expect("the drive's watchdog tripped");
    let after_ms = (tripped.timestamp_ns - last_cmd) as f64 * 1e-6;
    assert!(
        (200.0..1000.0).contains(&after_ms),
        "watchdog tripped {after_ms:.0} ms after the last command"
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
    let rep = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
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
}

#[test]
fn the_interface_going_down_and_up_flags_the_run_and_the_plan_recovers() {
    let _g = serial();
    let bus = Vcan::new();
    let r = rig("linkdown", |_| {});
    let mut sim = rig_sim(&r, &bus.name, &[]);
    let port = free_port();
    let mut d = daemon(
        &r,
        &bus.name,
        port,
        &["--start", "--auto-confirm", "--exit-after-plan"],
    );
    wait_http(&r, port);
    wait_status(&r, port, "the first run", |s| s["plan"]["state"] == "run");
    std::thread::sleep(Duration::from_millis(500));
    bus.down();
    std::thread::sleep(Duration::from_millis(800));
    bus.up();
    let status = wait_exit(&r, &mut d, "daemon");
    sim.kill().unwrap();
    let _ = sim.wait();
    assert!(status.success(), "{}", log(&r, "daemon.log"));
    let path = recording(&r);
    let rep = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
    let flagged: Vec<_> = rep.runs.iter().filter(|r| !r.valid).collect();
    assert_eq!(flagged.len(), 1, "{:?}", rep.runs);
    assert!(flagged[0].flags.contains(&chainrig::analyse::Flag::Aborted));
    assert_eq!(
        rep.runs.iter().filter(|r| r.valid).count(),
        4,
        "all repeats done after recovery"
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
}

#[test]
fn a_full_disk_stops_the_plan_safely_and_keeps_what_was_written() {
    let _g = serial();
    let bus = Vcan::new();
    let r = rig("diskfull", |_| {});
    std::fs::create_dir_all(&r.data).unwrap();
    let target = std::ffi::CString::new(r.data.to_str().unwrap()).unwrap();
    // SAFETY: plain mount(2) of a tiny tmpfs on our own directory.
    let rc = unsafe {
        libc::mount(
            c"tmpfs".as_ptr(),
            target.as_ptr(),
            c"tmpfs".as_ptr(),
            0,
            c"size=96k".as_ptr().cast(),
        )
    };
    assert_eq!(
        rc,
        0,
        "mounting a small tmpfs: {}",
        std::io::Error::last_os_error()
    );
    let cap = Capture::start(&bus.name);
    let mut sim = rig_sim(&r, &bus.name, &[]);
    let port = free_port();
    let mut d = daemon(
        &r,
        &bus.name,
        port,
        &["--start", "--auto-confirm", "--exit-after-plan"],
    );
    let status = wait_exit(&r, &mut d, "daemon");
    std::thread::sleep(Duration::from_millis(800));
    sim.kill().unwrap();
    let _ = sim.wait();
    let frames = cap.finish();
    let dlog = log(&r, "daemon.log");
    assert!(status.success(), "{dlog}");
    assert!(dlog.contains("No space left on device"), "{dlog}");
    let path = recording(&r);
    let rep = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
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
    // SAFETY: unmounting what this test mounted.
    unsafe { libc::umount(target.as_ptr()) };
}

#[test]
fn an_unknown_interface_is_refused_naming_it() {
    let _g = serial();
    let r = rig("noiface", |_| {});
    let mut d = daemon(&r, "nosuchcan7", free_port(), &[]);
    let status = wait_exit(&r, &mut d, "daemon");
    assert!(!status.success());
    let l = log(&r, "daemon.log");
    assert!(
        l.contains("CAN interface `nosuchcan7` (from --iface)") && l.contains("no such interface"),
        "{l}"
    );
}
