//! The daemon (and rig-sim) as child processes of the built binary, run
//! from a [`RigDir`], and a bare HTTP/1.1 client for its API.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::cli::EXE;
use super::rig::RigDir;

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

impl From<Child> for Proc {
    fn from(c: Child) -> Proc {
        Proc(c)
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

/// The binary with `args`, its stdout and stderr both into `dir/log`.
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

/// The daemon on CAN interface `iface`, logging to `daemon.log`.
pub fn daemon(r: &RigDir, iface: &str, port: u16, extra: &[&str]) -> Proc {
    daemon_with(r, &["--iface", iface], port, extra)
}

/// The daemon on its in-process virtual rig.
pub fn virtual_daemon(r: &RigDir, port: u16) -> Proc {
    daemon_with(r, &["--virtual-rig"], port, &[])
}

/// The daemon on its in-process virtual rig, with `extra` arguments.
pub fn virtual_daemon_with(r: &RigDir, port: u16, extra: &[&str]) -> Proc {
    daemon_with(r, &["--virtual-rig"], port, extra)
}

fn daemon_with(r: &RigDir, bus: &[&str], port: u16, extra: &[&str]) -> Proc {
    let listen = format!("127.0.0.1:{port}");
    let mut args = vec!["daemon", "--config", r.config.to_str().unwrap()];
    args.extend_from_slice(bus);
    args.extend_from_slice(&["--data-dir", r.data.to_str().unwrap(), "--listen", &listen]);
    args.extend_from_slice(extra);
    spawn(&r.dir, "daemon.log", &args)
}

/// A child's log file of [`spawn`], empty if there is none yet.
pub fn log(r: &RigDir, name: &str) -> String {
    std::fs::read_to_string(r.dir.join(name)).unwrap_or_default()
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Until the daemon accepts connections on `port`.
pub fn wait_listening(r: &RigDir, port: u16, patience: Duration) {
    let end = Instant::now() + patience;
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < end,
            "daemon never listened:\n{}",
            log(r, "daemon.log")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A bare HTTP/1.1 request: (status, body).
pub fn http(port: u16, method: &str, path: &str, token: Option<&str>) -> (u16, String) {
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let (status, _, body) = try_http(port, method, path, &auth).unwrap();
    (status, body)
}

/// A request with `headers` (each ending in CRLF): (status, head, body),
/// or the error that kept it from an answer.
pub fn try_http(
    port: u16,
    method: &str,
    path: &str,
    headers: &str,
) -> std::io::Result<(u16, String, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let host = if headers.to_ascii_lowercase().contains("host:") {
        ""
    } else {
        "Host: localhost\r\n"
    };
    write!(
        s,
        "{method} {path} HTTP/1.1\r\n{host}{headers}Content-Length: 0\r\nConnection: close\r\n\r\n"
    )?;
    let mut resp = String::new();
    s.read_to_string(&mut resp)?;
    let status = resp
        .get(9..12)
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| std::io::Error::other(format!("not an HTTP response: {resp:?}")))?;
    let (head, body) = resp.split_once("\r\n\r\n").unwrap_or((&resp, ""));
    Ok((status, head.to_string(), body.to_string()))
}

/// The operator at the stand: confirms each prompt of the daemon on `port`
/// through the API, as `--auto-confirm` may only do on the virtual rig.
/// Ends once the daemon has stopped answering.
pub fn confirm_prompts(port: u16, token: &'static str) {
    std::thread::spawn(move || {
        let auth = format!("Authorization: Bearer {token}\r\n");
        let end = Instant::now() + Duration::from_secs(900);
        let mut answered = false;
        let mut failures = 0;
        while Instant::now() < end && failures < 50 {
            std::thread::sleep(Duration::from_millis(100));
            match try_http(port, "GET", "/status", "") {
                Ok((200, _, body)) => {
                    answered = true;
                    failures = 0;
                    let s: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
                    if !s["plan"]["prompt"].is_null() {
                        let _ = try_http(port, "POST", "/prompt/confirm", &auth);
                    }
                }
                _ if answered => failures += 1,
                _ => {}
            }
        }
    });
}
