//! The vcan suite's stand: vcan interfaces, a capture socket, rig-sim on
//! the bus, the daemon's status, and the check that a stop left the rig
//! safe, judged on kernel timestamps.

use std::path::PathBuf;
use std::process::Child;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use chainrig::config::RigConfig;
use chainrig::core::dbc::DecodeTable;
use chainrig::core::frame::Frame;
use chainrig::io::can::{from_socketcan, open_blocking, system_time_ns};
use socketcan::{CanInterface, Socket};

use super::cli::fresh;
use super::daemon::{Proc, confirm_prompts, daemon, free_port, http, log, spawn, wait_listening};
use super::rig::{Plan, RigDir, SHORT};
use super::stalls::StallWatch;

pub const TOKEN: &str = "vcan-suite-token-0123456789";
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
    /// Until a frame that `pred` accepts has been captured.
    pub fn wait_for(&self, what: &str, pred: impl Fn(&Frame) -> bool) {
        self.wait_for_or(what, pred, String::new);
    }

    /// [`wait_for`](Self::wait_for), with `context` (a log, say) in the
    /// failure's message.
    pub fn wait_for_or(
        &self,
        what: &str,
        pred: impl Fn(&Frame) -> bool,
        context: impl Fn() -> String,
    ) {
        let end = Instant::now() + PATIENCE;
        while !self.frames.lock().unwrap().iter().any(&pred) {
            assert!(
                Instant::now() < end,
                "waiting for {what} on the bus\n{}",
                context()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn finish(mut self) -> Vec<Frame> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.take().unwrap().join().unwrap();
        std::mem::take(&mut *self.frames.lock().unwrap())
    }
}

impl Drop for Capture {
    // A case given up (a retried one, a failed one) must not leave its
    // reader spinning on a deleted interface.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// A test's directory with the [`SHORT`] plan (2 conditions × 2 repeats ×
/// 2 s), its DBC, bearings and the token; `edit` may change the config.
pub fn rig(name: &str, edit: impl FnOnce(&mut RigConfig)) -> RigDir {
    rig_of(name, &SHORT, edit)
}

/// [`rig`] with another plan.
pub fn rig_of(name: &str, plan: &Plan, edit: impl FnOnce(&mut RigConfig)) -> RigDir {
    // Not under the target dir: the guest shares the repository read-only.
    let dir =
        fresh(std::env::temp_dir().join(format!("chainrig-vcan-{name}-{}", std::process::id())));
    plan.rig_dir(dir, &format!("{TOKEN}\n"), |c| {
        emulation_allowances(c);
        edit(c);
    })
}

/// A process on a shared machine stops for tens to hundreds of ms now and
/// then, and the emulated guest (TCG) is sometimes not run at all for
/// 0.5–0.8 s. Every vcan rig's limits are scaled so that such a stall
/// trips no check of its own (on a rig: 100 ms stale, 200 ms watchdog,
/// 100 ms gap); a longer stall fails the attempt, which [`attempts`] then
/// runs again because it measured the stall.
pub fn emulation_allowances(c: &mut RigConfig) {
    c.safety.stale_abort_ms = stale_ms();
    c.safety.actuator_watchdog_ms = watchdog_ms();
    c.safety.command_gap_abort_ms = command_gap_ms();
}

/// Whether the suite runs in scripts/vcan-run.sh's qemu guest (TCG on
/// this kind of host: no KVM), as scripts/vcan-tests says.
pub fn emulated() -> bool {
    std::env::var("CHAINRIG_VCAN_EMULATED").is_ok_and(|v| v == "1")
}

/// The transducer staleness the vcan rigs abort on: 150 ms on a kernel
/// with vcan; in the emulated guest 1 s, above the guest's usual stalls.
pub fn stale_ms() -> f64 {
    if emulated() { 1000.0 } else { 150.0 }
}

/// The daemon's own command-gap abort (`safety.command_gap_abort_ms`).
pub fn command_gap_ms() -> f64 {
    if emulated() { 1000.0 } else { 400.0 }
}

/// rig-sim's drive and brake watchdogs (`safety.actuator_watchdog_ms`).
pub fn watchdog_ms() -> f64 {
    if emulated() { 1500.0 } else { 600.0 }
}

/// A vcan case, up to three attempts. An attempt that fails while this
/// machine was measured to stall ([`StallWatch`]) for at least
/// [`STALL_EXCUSE_MS`] is the machine's doing (a daemon that was not run
/// for longer than its limits allow stops the rig safely, as it must, and
/// the case has not had its go): it is run again, and said so with the
/// stalls and the failure. Any other failure fails at once.
pub fn attempts(name: &str, mut case: impl FnMut(u32)) {
    let _g = serial();
    let watch = StallWatch::get();
    const ATTEMPTS: u32 = 3;
    for attempt in 1..=ATTEMPTS {
        let t0 = chainrig::io::can::now_ns();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| case(attempt)));
        let t1 = chainrig::io::can::now_ns();
        let longest = watch.longest_ms(t0, t1);
        match r {
            Ok(()) => {
                if attempt > 1 || longest >= STALL_EXCUSE_MS {
                    eprintln!(
                        "{name}: passed on attempt {attempt}; the machine's longest stall in it {longest:.0} ms"
                    );
                }
                return;
            }
            Err(p) if longest >= STALL_EXCUSE_MS && attempt < ATTEMPTS => {
                eprintln!(
                    "{name}: attempt {attempt} failed while this machine stalled for up to {longest:.0} ms; again. The failure: {}\nThe stalls:\n{}",
                    panic_text(&p),
                    watch.describe(t0, t1)
                );
            }
            Err(p) => {
                eprintln!(
                    "{name}: attempt {attempt} failed; the machine's stalls in it:\n{}",
                    watch.describe(t0, t1)
                );
                std::panic::resume_unwind(p);
            }
        }
    }
}

/// A stall this long in an attempt excuses its failure (see [`attempts`]):
/// under the limits above no check trips for less, so a failure with only
/// shorter stalls is the code's.
pub const STALL_EXCUSE_MS: f64 = 250.0;

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "(a panic without a message)".into())
}

/// How soon after a fault the brake must be released (docs/design.md:
/// 200 ms), not counting the time this machine was stalled. In the
/// emulated guest the daemon's own steps are slow (a code path run for the
/// first time is translated first: its loop was seen 130–380 ms busy), so
/// there the bound is doubled; on a kernel with vcan it is the rig's.
pub fn safe_within_ms() -> f64 {
    if emulated() { 400.0 } else { 200.0 }
}

/// rig-sim on `iface` with a `--fault` for each of `faults`.
pub fn rig_sim(r: &RigDir, iface: &str, faults: &[&str]) -> Proc {
    let mut extra = Vec::new();
    for f in faults {
        extra.push("--fault");
        extra.push(f);
    }
    rig_sim_with(r, iface, &extra)
}

pub fn rig_sim_with(r: &RigDir, iface: &str, extra: &[&str]) -> Proc {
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

/// rig-sim is stopped by the test: it has no end of its own.
pub fn stop_sim(mut sim: Proc) {
    sim.kill().unwrap();
    let _ = sim.wait();
}

pub fn wait_exit(r: &RigDir, child: &mut Child, what: &str) -> std::process::ExitStatus {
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

pub fn wait_http(r: &RigDir, port: u16) {
    wait_listening(r, port, PATIENCE);
}

/// The daemon on `iface` and a free port, starting the plan at once, with
/// an operator confirming its prompts through the API; `extra` arguments
/// after those.
pub fn unattended(r: &RigDir, iface: &str, extra: &[&str]) -> (Proc, u16) {
    let port = free_port();
    let mut args = vec!["--start"];
    args.extend_from_slice(extra);
    let d = daemon(r, iface, port, &args);
    confirm_prompts(port, TOKEN);
    (d, port)
}

/// Until the daemon on `port` is in the plan's first run.
pub fn wait_first_run(r: &RigDir, port: u16) {
    wait_http(r, port);
    wait_status(r, port, "the first run", |s| s["plan"]["state"] == "run");
}

pub fn status(port: u16) -> serde_json::Value {
    let (code, body) = http(port, "GET", "/status", None);
    assert_eq!(code, 200);
    serde_json::from_str(&body).unwrap()
}

/// Until `/status` satisfies `f`; the daemon's log in the failure.
pub fn wait_status(r: &RigDir, port: u16, what: &str, f: impl Fn(&serde_json::Value) -> bool) {
    let end = Instant::now() + PATIENCE;
    loop {
        let s = match super::daemon::try_http(port, "GET", "/status", "") {
            Ok((200, _, body)) => serde_json::from_str(&body)
                .unwrap_or_else(|e| panic!("waiting for {what}: /status gave {body:?}: {e}")),
            other => panic!(
                "waiting for {what}: /status gave {other:?}\n--- daemon ---\n{}",
                log(r, "daemon.log")
            ),
        };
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

pub fn recording(r: &RigDir) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&r.data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "one recording per plan: {files:?}");
    files.pop().unwrap()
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
/// brake within [`safe_within_ms`], the drive must then only ramp down and end
/// disabled, and the rig must end at standstill.
pub fn assert_safe_after(r: &RigDir, cap: &[Frame], t_ns: u64, what: &str) {
    let d = Decoded { table: &r.table };
    let brake = cap
        .iter()
        .filter(|f| f.id == 0x202 && f.timestamp_ns >= t_ns)
        .find(|f| d.get(f, "BrakeCommand", "TorqueSetpoint") == 0.0)
        .unwrap_or_else(|| panic!("{what}: no brake release after the fault"));
    assert_eq!(d.get(brake, "BrakeCommand", "Enable"), 0.0, "{what}");
    released_ms(t_ns, brake.timestamp_ns, what);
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
}

/// From the fault at `t_ns` to the brake's release at `released_ns`, less
/// the time this machine was stalled between them: within
/// [`safe_within_ms`], or the assertion names both.
pub fn released_ms(t_ns: u64, released_ns: u64, what: &str) -> f64 {
    let ms = (released_ns - t_ns) as f64 * 1e-6;
    let stalled = StallWatch::get().stalled_ms(t_ns, released_ns);
    assert!(
        ms - stalled <= safe_within_ms(),
        "{what}: brake released {ms:.1} ms after the fault, {stalled:.0} ms of it with this machine stalled (limit {} ms)\n{}",
        safe_within_ms(),
        StallWatch::get().describe(t_ns, released_ns)
    );
    eprintln!(
        "{what}: brake released {ms:.1} ms after the fault ({stalled:.0} ms of it stalled; limit {} ms)",
        safe_within_ms()
    );
    ms
}

/// A small tmpfs on `dir` (the guest runs the suite as root): a disk that
/// fills up. Unmounted when dropped.
pub struct Tmpfs {
    target: std::ffi::CString,
}

impl Tmpfs {
    pub fn mount(dir: &std::path::Path, options: &std::ffi::CStr) -> Tmpfs {
        std::fs::create_dir_all(dir).unwrap();
        let target = std::ffi::CString::new(dir.to_str().unwrap()).unwrap();
        Tmpfs::call(&target, 0, options, "mounting a small tmpfs");
        Tmpfs { target }
    }

    /// Another size, what was written kept: the disk freed.
    pub fn remount(&self, options: &std::ffi::CStr) {
        Tmpfs::call(&self.target, libc::MS_REMOUNT, options, "remounting");
    }

    fn call(target: &std::ffi::CStr, flags: libc::c_ulong, options: &std::ffi::CStr, what: &str) {
        // SAFETY: mount(2) of a tmpfs on the test's own directory.
        let rc = unsafe {
            libc::mount(
                c"tmpfs".as_ptr(),
                target.as_ptr(),
                c"tmpfs".as_ptr(),
                flags,
                options.as_ptr().cast(),
            )
        };
        assert_eq!(rc, 0, "{what}: {}", std::io::Error::last_os_error());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        // SAFETY: unmounting what this value mounted.
        unsafe { libc::umount(self.target.as_ptr()) };
    }
}
