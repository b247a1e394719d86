//! Shared by the vcan test binaries: vcan interfaces, a capture socket,
//! the daemon and rig-sim as processes, a bare HTTP client.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use chainrig::config::{LoadedConfig, RigConfig};
use chainrig::core::dbc::DecodeTable;
use chainrig::core::events::TimedEvent;
use chainrig::core::frame::Frame;
use chainrig::io::can::{from_socketcan, open_blocking, system_time_ns};
use chainrig::io::mcap::layout::EVENTS_TOPIC;
use chainrig::io::mcap::{Item, RecordError, RecordingReader};
use chainrig::testing::reference_config_path;
use socketcan::{CanInterface, Socket};

pub const EXE: &str = env!("CARGO_BIN_EXE_chainrig");
pub const TOKEN: &str = "vcan-suite-token-0123456789";
pub const RATE_HZ: f64 = 200.0;
/// Emulated guests are slow: waits are long, assertions are on timestamps.
pub const PATIENCE: Duration = Duration::from_secs(240);

/// One test at a time: a guest has one or two CPUs, and timing is what we measure.
pub static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

pub struct Vcan {
    pub name: String,
    iface: Option<CanInterface>,
}

impl Vcan {
    pub fn new() -> Vcan {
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
    pub fn down(&self) {
        self.iface.as_ref().unwrap().bring_down().unwrap();
    }
    pub fn up(&self) {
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
pub struct Capture {
    frames: Arc<Mutex<Vec<Frame>>>,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Capture {
    pub fn start(iface: &str) -> Capture {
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
    pub fn finish(mut self) -> Vec<Frame> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.take().unwrap().join().unwrap();
        std::mem::take(&mut *self.frames.lock().unwrap())
    }
}

pub struct Rig {
    pub dir: PathBuf,
    pub config: PathBuf,
    pub data: PathBuf,
    pub table: DecodeTable,
}

/// A test's directory with a config for a short plan (2 conditions × 2
/// repeats × 2 s), its DBC, bearings and the token.
pub fn rig(name: &str, edit: impl FnOnce(&mut RigConfig)) -> Rig {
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

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child process that does not outlive a failed test.
pub struct Proc(Child);

impl std::ops::Deref for Proc {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Proc {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

pub fn spawn(dir: &Path, log: &str, args: &[&str]) -> Proc {
    let out = std::fs::File::create(dir.join(log)).unwrap();
    Proc(
        Command::new(EXE)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .unwrap(),
    )
}

pub fn rig_sim(r: &Rig, iface: &str, faults: &[&str]) -> Proc {
    let mut extra = Vec::new();
    for f in faults {
        extra.push("--fault");
        extra.push(f);
    }
    rig_sim_with(r, iface, &extra)
}

pub fn rig_sim_with(r: &Rig, iface: &str, extra: &[&str]) -> Proc {
    let mut args = vec![
        "rig-sim",
        "--iface",
        iface,
        "--config",
        r.config.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    spawn(&r.dir, "rig-sim.log", &args)
}

pub fn daemon(r: &Rig, iface: &str, port: u16, extra: &[&str]) -> Proc {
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

pub fn log(r: &Rig, name: &str) -> String {
    std::fs::read_to_string(r.dir.join(name)).unwrap_or_default()
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

pub fn wait_exit(r: &Rig, child: &mut Child, what: &str) -> std::process::ExitStatus {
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
pub fn http(port: u16, method: &str, path: &str, token: Option<&str>) -> (u16, String) {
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

pub fn wait_http(r: &Rig, port: u16) {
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

pub fn status(port: u16) -> serde_json::Value {
    let (code, body) = http(port, "GET", "/status", None);
    assert_eq!(code, 200);
    serde_json::from_str(&body).unwrap()
}

pub fn wait_status(r: &Rig, port: u16, what: &str, f: impl Fn(&serde_json::Value) -> bool) {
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

pub fn recording(r: &Rig) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&r.data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "one recording per plan: {files:?}");
    files.pop().unwrap()
}

pub fn events_of(path: &Path) -> Vec<TimedEvent> {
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

pub struct Decoded<'a> {
    pub table: &'a DecodeTable,
}

impl Decoded<'_> {
    pub fn get(&self, f: &Frame, msg: &str, sig: &str) -> f64 {
        self.table
            .decode(self.table.signal(msg, sig).unwrap(), &f.data)
    }
}

/// From the capture: the first BrakeCommand after `t_ns` must release the
/// brake within 200 ms, the drive must then only ramp down and end
/// disabled, and the rig must end at standstill.
pub fn assert_safe_after(r: &Rig, cap: &[Frame], t_ns: u64, what: &str) {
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
        f64::from(chainrig::core::protocol::STATE_ENABLED),
        "{what}: the drive ends disabled"
    );
    eprintln!("{what}: brake released {ms:.1} ms after the fault");
}
