//! The daemon under faults, as the real process on its in-process virtual
//! rig: a disk that takes 3 s per write, a flood of idle connections under
//! a 1024-descriptor limit, its own stall, SIGHUP and SIGQUIT, and the
//! exposure checks (listen address, Host, framing, token, --auto-confirm).
//! The cases where the CAN bus matters (the drive's watchdog, a full disk
//! that is then freed) are in tests/vcan.rs.

mod support;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::process::CommandExt;
use std::process::Command;
use std::time::{Duration, Instant};

use chainrig::core::events::{AbortCause, RigEvent};
use chainrig::core::frame::Direction;
use chainrig::io::mcap::{Item, RecordError, RecordingReader};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use support::cli::{EXE, scratch};
use support::daemon::{
    Proc, free_port, log, signal, try_http, virtual_daemon_with, wait_listening,
};
use support::recording::{events_of, replay_finished};
use support::rig::{Plan, RigDir, SHORT};
use support::vcan::{recording, status, wait_status};

const TOKEN: &str = "daemon-faults-token-0123456";
const PATIENCE: Duration = Duration::from_secs(120);

/// A plan long enough to be interrupted: one condition, runs of 60 s.
fn rig(name: &str) -> RigDir {
    Plan {
        speeds: &[40.0],
        run_length_s: 60.0,
        ..SHORT
    }
    .rig_dir(scratch(name), &format!("{TOKEN}\n"), |_| {})
}

fn auth() -> String {
    format!("Authorization: Bearer {TOKEN}\r\n")
}

/// The daemon on the virtual rig, its plan started and in its first run.
fn running(r: &RigDir, extra: &[&str]) -> (Proc, u16) {
    let port = free_port();
    let mut args = vec!["--start", "--auto-confirm"];
    args.extend_from_slice(extra);
    let d = virtual_daemon_with(r, port, &args);
    wait_listening(r, port, PATIENCE);
    wait_status(r, port, "the first run", |s| s["plan"]["state"] == "run");
    (d, port)
}

/// `chainrig daemon` on the virtual rig of `r` at `listen`, with `extra`.
fn daemon_args<'a>(r: &'a RigDir, listen: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "daemon",
        "--config",
        r.config.to_str().unwrap(),
        "--virtual-rig",
    ];
    args.extend_from_slice(&["--data-dir", r.data.to_str().unwrap(), "--listen", listen]);
    args.extend_from_slice(extra);
    args
}

/// `cmd` with its stdout and stderr in `daemon.log`.
fn spawn_logged(r: &RigDir, mut cmd: Command) -> Proc {
    let out = std::fs::File::create(r.dir.join("daemon.log")).unwrap();
    Proc::from(
        cmd.stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .unwrap(),
    )
}

fn wait_exit(r: &RigDir, d: &mut Proc) -> std::process::ExitStatus {
    let end = Instant::now() + PATIENCE;
    loop {
        if let Some(s) = d.try_wait().unwrap() {
            return s;
        }
        assert!(
            Instant::now() < end,
            "the daemon did not exit:\n{}",
            log(r, "daemon.log")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The recorder thread's id (the kernel keeps 15 bytes of its name).
fn recorder_tid(pid: u32) -> u32 {
    for e in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let e = e.unwrap();
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if comm.trim_end() == "chainrig-record" {
            return e.file_name().to_str().unwrap().parse().unwrap();
        }
    }
    panic!("no chainrig-recorder thread in {pid}");
}

/// The abort's cause and message, from `/status`.
fn last_abort(s: &serde_json::Value) -> Option<(String, String)> {
    let a = s["plan"]["last_abort"].as_array()?;
    Some((a[0].as_str()?.to_string(), a[1].as_str()?.to_string()))
}

/// Every recorded received frame, in order, and the largest gap between two.
fn rx_frames_and_largest_gap_ms(path: &std::path::Path) -> (u64, f64) {
    let mut last: Option<u64> = None;
    let mut n = 0;
    let mut gap_ns = 0;
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Frame {
                dir: Direction::Rx,
                frame: f,
                ..
            } = item
                && !f.is_error
            {
                n += 1;
                if let Some(l) = last {
                    gap_ns = gap_ns.max(f.timestamp_ns.saturating_sub(l));
                }
                last = Some(f.timestamp_ns);
            }
            Ok(())
        })
        .unwrap();
    (n, gap_ns as f64 * 1e-6)
}

#[test]
fn a_disk_that_takes_3_s_per_write_never_stalls_control_and_the_plan_stops_safely() {
    let r = rig("slow-disk");
    let (mut d, port) = running(&r, &[]);
    let tid = recorder_tid(d.id());
    // Every write(2) of the recorder thread (and only its) waits 3 s.
    let mut strace = Proc::from(
        Command::new("strace")
            .args(["-qq", "-o", "/dev/null", "-p", &tid.to_string()])
            .args(["-e", "trace=write,writev,pwrite64"])
            .args(["-e", "inject=write,writev,pwrite64:delay_enter=3000000"])
            .spawn()
            .expect("strace (scripts/test installs it)"),
    );
    let t0 = Instant::now();
    let mut samples: Vec<(Duration, u64, serde_json::Value)> = Vec::new();
    let mut slowest = Duration::ZERO;
    loop {
        let asked = Instant::now();
        let (code, _, body) = try_http(port, "GET", "/status", "").unwrap();
        let took = asked.elapsed();
        slowest = slowest.max(took);
        assert_eq!(code, 200);
        assert!(
            took < Duration::from_secs(1),
            "/status took {took:?} with the disk stalled"
        );
        let s: serde_json::Value = serde_json::from_str(&body).unwrap();
        samples.push((t0.elapsed(), s["bus"]["frames_tx"].as_u64().unwrap(), s));
        let s = &samples.last().unwrap().2;
        if s["plan"]["state"] == "idle" && last_abort(s).is_some() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no safe stop 30 s into the stall: {s}\n{}",
            log(&r, "daemon.log")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let stopped_after = t0.elapsed();
    let s = &samples.last().unwrap().2;
    let (cause, message) = last_abort(s).unwrap();
    assert_eq!(cause, "recording", "{s}");
    assert!(
        message.contains("the disk has taken no message for")
            && message.contains("daemon.recorder_stall_abort_ms"),
        "{message}"
    );
    assert!(
        s["recorder_error"].as_str().unwrap().contains("stalled"),
        "{s}"
    );
    assert!(
        stopped_after < Duration::from_secs(15),
        "safe stop {stopped_after:?} into the stall"
    );
    // Commands went out throughout: every 0.3 s the count of sent frames rose.
    for w in samples.windows(4) {
        assert!(
            w[3].1 > w[0].1,
            "no command sent between {:?} and {:?}",
            w[0].0,
            w[3].0
        );
    }
    let commanded = &s["plan"]["commanded"];
    assert_eq!(commanded["drive_enable"], false, "{s}");
    assert_eq!(commanded["brake_enable"], false, "{s}");
    // The disk recovers: what was queued is written, the file is finished.
    strace.kill().unwrap();
    let _ = strace.wait();
    wait_status(&r, port, "the recorder to catch up", |s| {
        s["recorder"]["queued"] == 0
    });
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
    let path = recording(&r);
    replay_finished(&path, "the slow disk's recording");
    let events = events_of(&path);
    assert!(events.iter().any(|e| matches!(
        &e.event,
        RigEvent::Abort {
            cause: AbortCause::Recording,
            ..
        }
    )));
    assert!(events.iter().any(|e| e.event == RigEvent::SafeState));
    assert_eq!(
        events.last().unwrap().event,
        RigEvent::PlanEnd { completed: false }
    );
    // No frame was dropped while the disk was stalled.
    let (n, gap_ms) = rx_frames_and_largest_gap_ms(&path);
    assert!(n > 2000, "{n} frames");
    assert!(gap_ms < 100.0, "a {gap_ms:.0} ms hole in the recording");
    eprintln!(
        "slow disk: safe stop {stopped_after:?} into the stall; slowest /status {slowest:?}; {n} frames, largest gap {gap_ms:.1} ms"
    );
}

/// Opens `n` connections, half of them silent, half with half a request.
fn flood(port: u16, n: usize) -> Vec<TcpStream> {
    (0..n)
        .map(|i| {
            let mut c = TcpStream::connect(("127.0.0.1", port)).unwrap();
            if i % 2 == 1 {
                let _ = c.write_all(b"GET /status HTTP/1.1\r\nHost: localhost\r\nX-Slow: ");
            }
            c
        })
        .collect()
}

/// Floods of idle connections on both doors, HTTP and Foxglove live, under
/// a 1024-descriptor limit: the operator's authorised abort gets through,
/// no accept runs out of descriptors, every idle connection is closed, and
/// once the flood is gone both doors take new clients.
#[test]
fn a_flood_of_idle_connections_under_a_1024_descriptor_limit_cannot_lock_the_operator_out() {
    // The test itself holds 1100 sockets.
    let want = libc::rlimit {
        rlim_cur: 8192,
        rlim_max: 8192,
    };
    // SAFETY: setrlimit(2) on this process with a valid struct.
    assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &want) }, 0);
    let r = Plan {
        speeds: &[40.0],
        run_length_s: 60.0,
        ..SHORT
    }
    .rig_dir(scratch("flood"), &format!("{TOKEN}\n"), |c| {
        c.daemon.handshake_timeout_s = 2.0;
    });
    let port = free_port();
    let fx = free_port();
    let listen = format!("127.0.0.1:{port}");
    let fx_addr = format!("127.0.0.1:{fx}");
    let mut cmd = Command::new("prlimit");
    cmd.arg("--nofile=1024:1024").arg(EXE).args(daemon_args(
        &r,
        &listen,
        &["--start", "--auto-confirm", "--foxglove", &fx_addr],
    ));
    let mut d = spawn_logged(&r, cmd);
    wait_listening(&r, port, PATIENCE);
    wait_status(&r, port, "the first run", |s| s["plan"]["state"] == "run");
    let mut conns = flood(fx, 600);
    conns.extend(flood(port, 600));
    let asked = Instant::now();
    let (code, _, body) = try_http(port, "POST", "/plan/abort", &auth()).unwrap();
    let took = asked.elapsed();
    assert_eq!(code, 200, "{body}");
    assert!(
        took < Duration::from_secs(2),
        "the abort took {took:?} behind 1100 idle connections"
    );
    wait_status(&r, port, "the safe stop", |s| s["plan"]["state"] == "idle");
    let s = status(port);
    let (cause, _) = last_abort(&s).unwrap();
    assert_eq!(cause, "operator", "not 'Too many open files': {s}");
    // A new plan starts and runs meanwhile: no descriptor is missing.
    let (code, _, body) = try_http(port, "POST", "/plan/start", &auth()).unwrap();
    assert_eq!(code, 200, "{body}");
    wait_status(&r, port, "the second plan's first run", |s| {
        s["plan"]["state"] == "run"
    });
    // Every idle connection is closed: evicted, or timed out after 2 s.
    let end = Instant::now() + Duration::from_secs(10);
    let mut open = 0;
    for mut c in conns {
        c.set_read_timeout(Some(
            end.saturating_duration_since(Instant::now())
                .max(Duration::from_millis(1)),
        ))
        .unwrap();
        let mut buf = [0u8; 512];
        // EOF, a reset, or a 408 then EOF: closed by the daemon.
        let closed = loop {
            match c.read(&mut buf) {
                Ok(0) => break true,
                Ok(_) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break false,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => break false,
                Err(_) => break true,
            }
        };
        if !closed {
            open += 1;
        }
    }
    assert_eq!(open, 0, "{open} idle connections still open after 10 s");
    // Both doors take new clients once the flood has gone.
    let (code, _, _) = try_http(port, "GET", "/status", "").unwrap();
    assert_eq!(code, 200);
    let mut s = TcpStream::connect(("127.0.0.1", fx)).expect("the Foxglove door is open");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET /?token={TOKEN} HTTP/1.1\r\nHost: {fx_addr}\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    )
    .unwrap();
    let mut head = [0u8; 64];
    let n = s.read(&mut head).unwrap();
    assert!(
        head[..n].starts_with(b"HTTP/1.1 101"),
        "{}",
        String::from_utf8_lossy(&head[..n])
    );
    let c = &status(port)["connections"];
    assert!(c["evicted"].as_u64().unwrap() > 0, "{c}");
    eprintln!(
        "flood: the abort got through in {took:?} behind 1200 idle connections on both doors; {c}"
    );
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
    assert!(
        !log(&r, "daemon.log").contains("Too many open files"),
        "{}",
        log(&r, "daemon.log")
    );
}

/// A client that connects while the daemon is still starting waits in the
/// listen backlog and then gets a whole status document: never a 200 with
/// an empty body, which a monitoring script would fail to parse. Every
/// thread start of the daemon is slowed by 500 ms so that the start-up
/// takes long enough for the poller to be early.
#[test]
fn a_client_polling_from_the_first_moment_only_ever_gets_whole_status_documents() {
    let r = rig("early-poll");
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let mut cmd = Command::new("strace");
    // setpriv makes the daemon die with strace, and strace dies with this
    // test's thread: a test killed from outside (a timeout, ^C) leaves no
    // daemon behind holding its port and inherited descriptors.
    cmd.args(["-f", "-qq", "-o", "/dev/null"])
        .args(["-e", "trace=clone,clone3"])
        .args(["-e", "inject=clone,clone3:delay_enter=500000"])
        .args(["setpriv", "--pdeathsig", "KILL", "--"])
        .arg(EXE)
        .args(daemon_args(&r, &listen, &[]));
    // SAFETY: prctl(2) only, between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut d = spawn_logged(&r, cmd);
    let daemon = StraceChild::of(&d);
    let end = Instant::now() + PATIENCE;
    let mut documents = 0;
    while documents < 20 {
        assert!(
            Instant::now() < end,
            "no status documents:\n{}",
            log(&r, "daemon.log")
        );
        match try_http(port, "GET", "/status", "") {
            Ok((code, _, body)) => {
                assert_eq!(code, 200, "{body}");
                let s: serde_json::Value = serde_json::from_str(&body).unwrap_or_else(|e| {
                    panic!("/status answered 200 with {body:?}, not a document: {e}")
                });
                assert_eq!(s["plan"]["state"], "idle", "{s}");
                assert!(s["rig"].is_string() && s["bus"].is_object(), "{s}");
                documents += 1;
            }
            // Not bound yet: the process is still being exec'd under strace.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
            Err(e) => panic!("/status: {e}\n{}", log(&r, "daemon.log")),
        }
    }
    daemon.signal(libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
}

/// The daemon strace started: strace 6.1 leaves it running when strace
/// itself is killed, so a failed test kills it here.
struct StraceChild(i32);

impl StraceChild {
    /// strace's child running our binary. strace also forks short-lived
    /// children of its own at start-up (to probe ptrace), so the first child
    /// is not necessarily the daemon: it is the one whose executable is
    /// ours, once setpriv has exec'd it.
    fn of(strace: &Proc) -> StraceChild {
        let end = Instant::now() + PATIENCE;
        let ours = std::fs::canonicalize(EXE).unwrap();
        loop {
            let path = format!("/proc/{0}/task/{0}/children", strace.id());
            let children = std::fs::read_to_string(path).unwrap_or_default();
            for pid in children.split_whitespace() {
                let exe = std::fs::read_link(format!("/proc/{pid}/exe"));
                if exe.is_ok_and(|e| e == ours) {
                    return StraceChild(pid.parse().unwrap());
                }
            }
            assert!(Instant::now() < end, "strace started no daemon");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our child's own child, which is alive until
        // strace (our child) has been reaped.
        assert_eq!(unsafe { libc::kill(self.0, sig) }, 0);
    }
}

impl Drop for StraceChild {
    fn drop(&mut self) {
        // SAFETY: as in `signal`; ESRCH once it has exited is fine.
        unsafe { libc::kill(self.0, libc::SIGKILL) };
    }
}

/// The daemon stopped for 1.5 s mid-run and let go: `/status` is made
/// again within one housekeeping period, the commands go out again at once
/// and then every period, the plan stops safely on one command-gap abort
/// that names the stall, and the loop's own account says it was not
/// runnable (stopped) rather than busy or starved of a CPU.
fn stall_case(r: &RigDir) -> (Proc, u16) {
    const STALL_MS: u64 = 1500;
    let (d, port) = running(r, &[]);
    let watch = support::stalls::StallWatch::get();
    signal(&d, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(STALL_MS));
    let t = chainrig::io::can::now_ns();
    signal(&d, libc::SIGCONT);
    loop {
        let s = status(port);
        let made = s["time_ns"].as_u64().unwrap();
        if made > t {
            let ms = (made - t) as f64 * 1e-6;
            let stalled = watch.stalled_ms(t, made);
            assert!(
                ms - stalled <= 100.0,
                "the first status after the stall was made {ms:.0} ms after it ({stalled:.0} ms of this machine's stalls)"
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    wait_status(r, port, "the safe stop", |s| {
        s["plan"]["state"] == "idle" && last_abort(s).is_some()
    });
    let s = status(port);
    let (cause, message) = last_abort(&s).unwrap();
    assert_eq!(cause, "command_gap", "{message}");
    let said_ms: f64 = message
        .strip_prefix("no command sent for ")
        .and_then(|m| m.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{message}"));
    assert!(
        said_ms >= STALL_MS as f64 - 20.0 && message.contains("command_gap_abort_ms"),
        "{message}"
    );
    // The loop's own account: a deadline handled at least the stop's
    // length less one command period late, and the thread not runnable.
    let timing = &s["control_timing"];
    assert!(
        timing["late_max_ms"].as_f64().unwrap() >= STALL_MS as f64 - 20.0,
        "{timing}"
    );
    assert!(
        timing["late_not_runnable"].as_u64().unwrap() >= 1,
        "{timing}"
    );
    let daemon_log = log(r, "daemon.log");
    assert!(
        daemon_log
            .lines()
            .any(|l| l.contains("control deadline handled") && l.contains("was not runnable")),
        "{daemon_log}"
    );
    // Idle for a while, in control: the commands go on at their period.
    std::thread::sleep(Duration::from_millis(500));
    (d, port)
}

/// The command frames the recording holds after `t_ns`: every one within
/// a period and a half (and this machine's stalls) of the one before.
fn assert_commands_every_period(path: &std::path::Path, id: u32, after_ns: u64) {
    let mut sent = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Frame {
                dir: Direction::Tx,
                frame: f,
                ..
            } = item
                && f.id == id
                && f.timestamp_ns >= after_ns
            {
                sent.push(f.timestamp_ns);
            }
            Ok(())
        })
        .unwrap();
    assert!(
        sent.len() >= 2,
        "{id:#x}: {} commands after the stall",
        sent.len()
    );
    let watch = support::stalls::StallWatch::get();
    for w in sent.windows(2) {
        let gap = (w[1] - w[0]) as f64 * 1e-6;
        let stalled = watch.stalled_ms(w[0], w[1]);
        // A period, and the scheduling jitter of a loaded machine that the
        // stall watch does not count (wake-ups under 5 ms late).
        assert!(
            gap - stalled <= 30.0,
            "{id:#x}: commands {gap:.1} ms apart after the stall ({stalled:.0} ms of this machine's stalls)"
        );
    }
}

#[test]
fn a_stall_of_the_daemon_itself_on_the_canopen_rig_leaves_it_in_control() {
    let r = Plan {
        speeds: &[40.0],
        run_length_s: 60.0,
        ..SHORT
    }
    .canopen_rig_dir(scratch("stall-canopen"), &format!("{TOKEN}\n"), |_| {});
    let t0 = chainrig::io::can::now_ns();
    let (mut d, _) = stall_case(&r);
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
    let path = recording(&r);
    let events = events_of(&path);
    let stop = events
        .iter()
        .find(|e| matches!(e.event, RigEvent::Abort { .. }))
        .unwrap()
        .t_ns;
    assert!(stop > t0);
    // Drive and brake commands, and chainrig's heartbeat, at their periods.
    for id in [0x205, 0x206] {
        assert_commands_every_period(&path, id, stop);
    }
    replay_finished(&path, "the CANopen stall's recording");
}

#[test]
fn a_stall_of_the_daemon_itself_aborts_on_the_command_gap() {
    let r = rig("stall");
    let (mut d, port) = stall_case(&r);
    // The fault history keeps it, with its time, across the next plan.
    let (code, _, body) = try_http(port, "POST", "/plan/start", &auth()).unwrap();
    assert_eq!(code, 200, "{body}");
    wait_status(&r, port, "the second plan's run", |s| {
        s["plan"]["state"] == "run"
    });
    let (code, _, body) = try_http(port, "POST", "/plan/abort", &auth()).unwrap();
    assert_eq!(code, 200, "{body}");
    wait_status(&r, port, "the second abort", |s| {
        s["plan"]["state"] == "idle" && last_abort(s).is_some_and(|(c, _)| c == "operator")
    });
    let s = status(port);
    let history: Vec<(String, String, String)> = s["fault_history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["kind"].as_str().unwrap().to_string(),
                e["time"].as_str().unwrap().to_string(),
                e["recording"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    // The aborts, in order; between them the drive's own watchdog, which
    // the stall tripped (its limit is 200 ms), is kept as a fault.
    let aborts: Vec<&(String, String, String)> =
        history.iter().filter(|h| h.0 != "fault").collect();
    let kinds: Vec<&str> = aborts.iter().map(|h| h.0.as_str()).collect();
    assert_eq!(kinds, ["command_gap", "operator"], "{s}");
    for f in s["fault_history"].as_array().unwrap() {
        if f["kind"] == "fault" {
            assert!(f["message"].as_str().unwrap().contains("watchdog"), "{f}");
        }
    }
    // Times are RFC 3339 UTC and in order; each names its own plan's recording.
    for h in &history {
        assert!(h.1.ends_with('Z') && h.1.len() == 24, "{history:?}");
    }
    assert!(history.windows(2).all(|w| w[0].1 <= w[1].1), "{history:?}");
    assert_ne!(aborts[0].2, aborts[1].2, "{history:?}");
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success());
}

fn signal_case(sig: i32, name: &str) {
    let r = rig(&format!("signal-{name}"));
    let (mut d, _) = running(&r, &[]);
    signal(&d, sig);
    let st = wait_exit(&r, &mut d);
    let dlog = log(&r, "daemon.log");
    assert!(st.success(), "{name}: {st:?}\n{dlog}");
    assert!(
        dlog.contains(&format!("{name}: stopping the rig safely")),
        "{dlog}"
    );
    let path = recording(&r);
    replay_finished(&path, name);
    let events = events_of(&path);
    assert!(events.iter().any(|e| e.event
        == RigEvent::Abort {
            cause: AbortCause::Signal,
            message: format!("{name} received"),
        }));
    assert!(events.iter().any(|e| e.event == RigEvent::SafeState));
}

#[test]
fn sighup_from_a_closed_session_stops_the_rig_safely_and_finishes_the_recording() {
    signal_case(libc::SIGHUP, "SIGHUP");
}

#[test]
fn sigquit_stops_the_rig_safely_and_finishes_the_recording() {
    signal_case(libc::SIGQUIT, "SIGQUIT");
}

/// `chainrig daemon` with `args` that must be refused: its stderr.
fn refused(r: &RigDir, args: &[&str]) -> String {
    let mut all = vec![
        "daemon",
        "--config",
        r.config.to_str().unwrap(),
        "--data-dir",
        r.data.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    if !args.contains(&"--listen") {
        all.extend_from_slice(&["--listen", "127.0.0.1:0"]);
    }
    let out = Command::new(EXE).args(&all).output().unwrap();
    assert!(!out.status.success(), "{args:?} was accepted");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The interface is opened after the HTTP port is bound and its thread
/// waits; failing there must end the daemon with the error, not a panic
/// from tearing that thread's runtime down in the wrong place.
#[test]
fn an_interface_that_cannot_be_opened_is_refused_cleanly() {
    let r = rig("no-iface");
    let e = refused(&r, &["--iface", "nosuchcan7"]);
    assert!(
        e.contains("CAN interface `nosuchcan7` (from --iface)"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn auto_confirm_is_refused_on_a_real_rig() {
    let r = rig("auto-confirm");
    let e = refused(&r, &["--iface", "can0", "--auto-confirm", "--start"]);
    assert!(
        e.contains("--auto-confirm needs --virtual-rig") && e.contains("POST /prompt/confirm"),
        "{e}"
    );
}

#[test]
fn a_remote_listen_address_needs_allow_remote_and_then_warns() {
    let r = rig("remote");
    let e = refused(&r, &["--virtual-rig", "--listen", "0.0.0.0:0"]);
    assert!(
        e.contains("refusing to listen on 0.0.0.0:0 (from --listen)")
            && e.contains("plain HTTP")
            && e.contains("--allow-remote"),
        "{e}"
    );
    let port = free_port();
    let listen = format!("0.0.0.0:{port}");
    let mut cmd = Command::new(EXE);
    cmd.args(daemon_args(&r, &listen, &["--allow-remote"]));
    let mut d = spawn_logged(&r, cmd);
    wait_listening(&r, port, PATIENCE);
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success());
    let dlog = log(&r, "daemon.log");
    assert!(
        dlog.contains("warning: listening on 0.0.0.0") && dlog.contains("unencrypted"),
        "{dlog}"
    );
}

#[test]
fn a_token_file_others_can_read_is_refused_with_the_chmod() {
    let r = rig("token-mode");
    let token = r.dir.join("token");
    std::fs::set_permissions(&token, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let e = refused(&r, &["--virtual-rig"]);
    assert!(
        e.contains(&format!("chmod 600 {}", token.display())) && e.contains("mode 0644"),
        "{e}"
    );
}

#[test]
fn a_rig_name_that_escapes_the_data_directory_is_refused() {
    let r = Plan { ..SHORT }.rig_dir(scratch("rig-name"), &format!("{TOKEN}\n"), |c| {
        c.rig.name = "../../x".into();
    });
    let e = refused(&r, &["--virtual-rig"]);
    assert!(
        e.contains("rig.toml") && e.contains("rig.name") && e.contains("file-name stem"),
        "{e}"
    );
}

#[test]
fn foreign_hosts_are_refused_the_dashboard_cannot_be_framed_and_the_scheme_is_case_insensitive() {
    let r = rig("exposure");
    let port = free_port();
    let mut d = virtual_daemon_with(&r, port, &[]);
    wait_listening(&r, port, PATIENCE);
    // DNS rebinding: a page on evil.example resolved to 127.0.0.1.
    for path in ["/status", "/results", "/metrics", "/"] {
        let host = format!("Host: evil.example:{port}\r\n");
        let (code, _, body) = try_http(port, "GET", path, &host).unwrap();
        assert_eq!(code, 421, "{path}: {body}");
        assert!(body.contains("is not this daemon"), "{body}");
    }
    let host = format!("Host: 127.0.0.1:{port}\r\n");
    let (code, head, body) = try_http(port, "GET", "/", &host).unwrap();
    assert_eq!(code, 200);
    assert!(body.contains("<script>"));
    let head = head.to_ascii_lowercase();
    assert!(head.contains("x-frame-options: deny"), "{head}");
    let csp = head
        .lines()
        .find_map(|l| l.strip_prefix("content-security-policy: "))
        .expect("a CSP on the dashboard");
    assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
    assert!(csp.contains("script-src 'sha256-"), "{csp}");
    assert!(!csp.contains("unsafe-inline"), "{csp}");
    let (code, head, _) = try_http(port, "GET", "/status", &host).unwrap();
    assert_eq!(code, 200);
    assert!(head.to_ascii_lowercase().contains("frame-ancestors 'none'"));
    // RFC 7235: "bearer" as well as "Bearer".
    for scheme in ["bearer", "BEARER", "Bearer"] {
        let h = format!("Authorization: {scheme} {TOKEN}\r\n");
        let (code, _, body) = try_http(port, "POST", "/plan/pause", &h).unwrap();
        assert_eq!(
            code, 409,
            "{scheme}: authorised, and nothing to pause: {body}"
        );
    }
    let (code, _, _) =
        try_http(port, "POST", "/plan/pause", "Authorization: Basic eDp5\r\n").unwrap();
    assert_eq!(code, 401);
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success());
}

#[test]
fn systemd_hears_ready_watchdog_keep_alives_and_stopping_from_the_daemon() {
    let r = rig("sd-notify");
    let sock_path = r.dir.join("notify.sock");
    let sock = std::os::unix::net::UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(60)))
        .unwrap();
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let mut cmd = Command::new(EXE);
    cmd.args(daemon_args(&r, &listen, &[]))
        .env("NOTIFY_SOCKET", &sock_path);
    let mut d = spawn_logged(&r, cmd);
    let mut buf = [0u8; 256];
    let mut next = |what: &str| -> String {
        let n = sock
            .recv(&mut buf)
            .unwrap_or_else(|e| panic!("waiting for {what}: {e}\n{}", log(&r, "daemon.log")));
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    assert_eq!(next("READY"), "READY=1");
    // The keep-alives come at the loop's 10 Hz housekeeping.
    let t = Instant::now();
    for _ in 0..5 {
        assert_eq!(next("WATCHDOG"), "WATCHDOG=1");
    }
    assert!(t.elapsed() < Duration::from_secs(5));
    signal(&d, libc::SIGTERM);
    let mut said = Vec::new();
    loop {
        let m = next("STOPPING");
        if m == "STOPPING=1" {
            break;
        }
        said.push(m);
    }
    assert!(said.iter().all(|m| m == "WATCHDOG=1"), "{said:?}");
    assert!(wait_exit(&r, &mut d).success());
}

/// The executable's code mapping of process `pid`, as the kernel keeps it
/// in /proc/PID/smaps: (size KiB, resident KiB, locked). Resident, not
/// `Locked:`, which is proportional: it halves while another process (a
/// test running in parallel) maps the same executable.
fn code_mapping(pid: u32) -> (u64, u64, bool) {
    let exe = std::fs::canonicalize(EXE).unwrap();
    let smaps = std::fs::read_to_string(format!("/proc/{pid}/smaps")).unwrap();
    let (mut size, mut rss, mut locked, mut inside) = (0, 0, true, false);
    for line in smaps.lines() {
        let mut f = line.split_whitespace();
        match f.next() {
            Some(range) if range.contains('-') && !range.ends_with(':') => {
                let perms = f.next().unwrap_or("");
                let path = line.split_whitespace().nth(5).unwrap_or("");
                inside = perms.starts_with("r-x") && std::path::Path::new(path) == exe;
            }
            Some("Size:") if inside => size += f.next().unwrap().parse::<u64>().unwrap(),
            Some("Rss:") if inside => rss += f.next().unwrap().parse::<u64>().unwrap(),
            Some("VmFlags:") if inside => locked &= f.any(|flag| flag == "lo"),
            _ => {}
        }
    }
    (size, rss, locked && size > 0)
}

/// `daemon.lock_memory`: before any plan runs, every page of the daemon's
/// code is resident and locked (the kernel's count), so no first-time code
/// path mid-plan waits on a page read. Where RLIMIT_MEMLOCK forbids it, the
/// daemon still runs and /status and the log say why, naming the key.
#[test]
fn the_daemon_locks_its_code_in_memory_or_says_why_it_cannot() {
    // SAFETY: geteuid(2) cannot fail.
    let root = unsafe { libc::geteuid() } == 0;
    let r = rig("memlock");
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let mut cmd = Command::new(EXE);
    cmd.args(daemon_args(&r, &listen, &[]));
    let mut d = spawn_logged(&r, cmd);
    wait_listening(&r, port, PATIENCE);
    let s = status(port);
    let (size, rss, locked) = code_mapping(d.id());
    assert!(size > 1024, "the code mapping is {size} KiB");
    if s["memory_locked"] == true {
        assert!(s["memory_lock_error"].is_null(), "{s}");
        assert!(locked, "the code mapping is not VM_LOCKED");
        // All resident but the mapping's tail past the file's end.
        assert!(
            rss + 8 >= size,
            "{rss} KiB of the {size} KiB code mapping resident"
        );
    } else {
        // Only an unprivileged user with a small RLIMIT_MEMLOCK gets here.
        assert!(!root, "root can always lock: {}", s["memory_lock_error"]);
        assert!(!locked);
    }
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success());

    // 1 MiB of lockable memory and, for root, no CAP_IPC_LOCK.
    let r = rig("memlock-refused");
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let mut cmd = if root {
        let mut c = Command::new("setpriv");
        c.args(["--inh-caps=-ipc_lock", "--bounding-set=-ipc_lock", "--"])
            .arg(EXE);
        c
    } else {
        Command::new(EXE)
    };
    cmd.args(daemon_args(&r, &listen, &[]));
    // SAFETY: setrlimit(2) only, between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: 1 << 20,
                rlim_max: 1 << 20,
            };
            if libc::setrlimit(libc::RLIMIT_MEMLOCK, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut d = spawn_logged(&r, cmd);
    wait_listening(&r, port, PATIENCE);
    let s = status(port);
    assert_eq!(s["memory_locked"], false, "{s}");
    let why = s["memory_lock_error"].as_str().unwrap_or_default();
    for part in [
        "daemon.lock_memory",
        "RLIMIT_MEMLOCK is 1024 KiB",
        "LimitMEMLOCK=infinity",
    ] {
        assert!(why.contains(part), "«{why}» lacks «{part}»");
    }
    assert!(log(&r, "daemon.log").contains(why));
    // Unlocked, and serving.
    let (_, _, locked) = code_mapping(d.id());
    assert!(!locked, "the code mapping is VM_LOCKED");
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success());
}

/// The recorder thread dies (every write of its fails, the one that wakes
/// the control loop too, which panics it): the plan stops safely, `/status`
/// says why, a new recorder thread takes the next plan, and the recording
/// written before the death stays readable.
#[test]
fn a_dead_recorder_thread_stops_the_plan_safely_and_a_new_one_records_the_next() {
    let r = rig("recorder-dies");
    let (mut d, port) = running(&r, &[]);
    // Past a chunk flush, so the first recording holds something.
    std::thread::sleep(chainrig::daemon::recorder::FLUSH_EVERY * 2);
    let tid = recorder_tid(d.id());
    let mut strace = Proc::from(
        Command::new("strace")
            .args(["-qq", "-o", "/dev/null", "-p", &tid.to_string()])
            .args(["-e", "trace=write,writev,pwrite64"])
            .args(["-e", "inject=write,writev,pwrite64:error=EIO"])
            .spawn()
            .expect("strace (scripts/test installs it)"),
    );
    wait_status(&r, port, "the recorder's death", |s| {
        s["recorder_restarts"].as_u64() >= Some(1) && s["plan"]["state"] == "idle"
    });
    strace.kill().unwrap();
    let _ = strace.wait();
    let s = status(port);
    let said = s["recorder_error"].as_str().unwrap_or_default();
    assert!(said.contains("the recorder thread died"), "{s}");
    let (cause, _) = last_abort(&s).unwrap();
    assert_eq!(cause, "recording", "{s}");
    let commanded = &s["plan"]["commanded"];
    assert_eq!(commanded["drive_enable"], false, "{s}");
    assert_eq!(commanded["brake_enable"], false, "{s}");
    let first: Vec<std::path::PathBuf> = mcap_files(&r);
    assert_eq!(first.len(), 1, "{first:?}");
    // The next plan, on the new recorder thread.
    let (code, _, body) = try_http(port, "POST", "/plan/start", &auth()).unwrap();
    assert_eq!(code, 200, "{body}");
    wait_status(&r, port, "the second plan's run", |s| {
        s["plan"]["state"] == "run"
    });
    assert!(status(port)["recorder_error"].is_null());
    std::thread::sleep(chainrig::daemon::recorder::FLUSH_EVERY * 2);
    let (code, _, body) = try_http(port, "POST", "/plan/abort", &auth()).unwrap();
    assert_eq!(code, 200, "{body}");
    wait_status(&r, port, "the second plan's end", |s| {
        s["plan"]["state"] == "idle"
    });
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
    let mut all = mcap_files(&r);
    all.sort();
    assert_eq!(all.len(), 2, "{all:?}");
    let dead = replay_file(&first[0], ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert!(
        dead.summary.frames.frames > 1000,
        "the recording before the death is readable: {:?}",
        dead.completeness
    );
    let second = all.iter().find(|p| **p != first[0]).unwrap();
    replay_finished(second, "the new recorder's recording");
    assert!(events_of(second).iter().any(|e| matches!(
        &e.event,
        RigEvent::Abort {
            cause: AbortCause::Operator,
            ..
        }
    )));
}

fn mcap_files(r: &RigDir) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(&r.data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect()
}

/// The operator's dashboard stream shows the token (`/stream?token=`), so
/// it holds one of the authorised slots: a flood of anonymous `/stream`
/// clients that never read, past the anonymous cap, evicts only its own
/// kind, and the operator's stream keeps receiving the loop's status.
#[test]
fn anonymous_stream_clients_never_evict_the_operators_dashboard() {
    let r = rig("stream-flood");
    let (mut d, port) = running(&r, &[]);
    let open_stream = |query: &str| {
        let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
        write!(
            s,
            "GET /stream{query} HTTP/1.1\r\nHost: localhost\r\nAccept: text/event-stream\r\n\r\n"
        )
        .unwrap();
        s
    };
    let mut operator = open_stream(&format!("?token={TOKEN}"));
    operator
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    // More anonymous streams than the cap (256), none of them reading.
    let flood: Vec<TcpStream> = (0..400).map(|_| open_stream("")).collect();
    // The daemon accepts at its own pace: the connects above return once the
    // kernel queued them, so wait for the evictions rather than read once.
    wait_status(&r, port, "the flood's evictions", |s| {
        s["connections"]["evicted"].as_u64() >= Some(400 - 256)
    });
    let c = &status(port)["connections"];
    assert!(c["http_authorised"].as_u64() >= Some(1), "{c}");
    // The operator's stream still gets status events, well after the flood.
    let mut buf = vec![0u8; 1 << 16];
    let end = Instant::now() + Duration::from_secs(5);
    let mut statuses = 0;
    while Instant::now() < end {
        let n = operator
            .read(&mut buf)
            .expect("the operator's stream stays open");
        assert!(n > 0, "the operator's stream was closed");
        statuses += String::from_utf8_lossy(&buf[..n])
            .matches("event: status")
            .count();
    }
    assert!(statuses >= 20, "{statuses} status events in 5 s");
    drop(flood);
    signal(&d, libc::SIGTERM);
    assert!(wait_exit(&r, &mut d).success(), "{}", log(&r, "daemon.log"));
}
