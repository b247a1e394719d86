//! The live dashboard in a real browser: headless Chromium (Debian's
//! `chromium`) driven over the DevTools protocol on a pipe
//! (`--remote-debugging-pipe`: NUL-terminated JSON, commands on fd 3,
//! replies on fd 4). The daemon runs a short plan on its in-process virtual
//! rig; the test types the token, clicks Start with the mouse, waits for
//! the operator prompt, clicks Confirm and sees the run count rise. The
//! page must make no request but to the daemon and log no error. A missing
//! Chromium fails the test.

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use chainrig::config::LoadedConfig;
use chainrig::testing::reference_config_path;
use serde_json::{Value, json};

const TIMEOUT: Duration = Duration::from_secs(90);
const TOKEN: &str = "dashboard-test-token-42";

struct Browser {
    child: Child,
    stdin: ChildStdin,
    rx: Receiver<Value>,
    next_id: u64,
    events: Vec<Value>,
}

impl Browser {
    fn launch(profile: &Path) -> Browser {
        let bin = std::env::var_os("CHROMIUM")
            .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
        assert!(
            bin.exists(),
            "{} not found: this test needs Debian's chromium (apt-get install -y chromium), or CHROMIUM=/path",
            bin.display()
        );
        let _ = std::fs::remove_dir_all(profile);
        std::fs::create_dir_all(profile).unwrap();
        let mut child = Command::new("sh")
            .arg("-c")
            .arg("exec \"$0\" \"$@\" 3<&0 4>&1 0</dev/null 1>&2")
            .arg(bin)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-extensions",
                "--remote-debugging-pipe",
                "--window-size=1280,900",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromium starts");
        let stdin = child.stdin.take().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            let mut buf = Vec::new();
            let mut chunk = [0u8; 65536];
            loop {
                let n = match r.read(&mut chunk) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                buf.extend_from_slice(&chunk[..n]);
                while let Some(end) = buf.iter().position(|&b| b == 0) {
                    let msg: Vec<u8> = buf.drain(..=end).collect();
                    if let Ok(v) = serde_json::from_slice::<Value>(&msg[..msg.len() - 1])
                        && tx.send(v).is_err()
                    {
                        return;
                    }
                }
            }
        });
        Browser {
            child,
            stdin,
            rx,
            next_id: 1,
            events: Vec::new(),
        }
    }

    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.stdin.write_all(&bytes).unwrap();
        self.stdin.flush().unwrap();
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let v = match self.rx.recv_timeout(left) {
                Ok(v) => v,
                Err(RecvTimeoutError::Timeout) => panic!("no reply to {method}"),
                Err(RecvTimeoutError::Disconnected) => panic!("chromium closed the pipe"),
            };
            if v["id"] == json!(id) {
                assert!(v.get("error").is_none(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
            self.events.push(v);
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The daemon must not outlive a failed test.
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Page<'a> {
    b: &'a mut Browser,
    session: String,
}

impl Page<'_> {
    fn call(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.b.call(Some(&s), method, params)
    }

    fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "{js}: {r}");
        r["result"]["value"].clone()
    }

    /// A real mouse click in the middle of the element.
    fn click(&mut self, id: &str) {
        let rect = self.eval(&format!(
            "(() => {{ const r = document.getElementById('{id}').getBoundingClientRect(); \
             return [r.x + r.width / 2, r.y + r.height / 2, r.width, r.height]; }})()"
        ));
        let (x, y) = (rect[0].as_f64().unwrap(), rect[1].as_f64().unwrap());
        assert!(rect[2].as_f64().unwrap() > 0.0, "#{id} is not laid out");
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1}),
            );
        }
    }

    fn wait_for(&mut self, what: &str, js: &str) -> Value {
        let end = Instant::now() + TIMEOUT;
        // The page may still be loading: an exception is a "not yet".
        let guarded =
            format!("(() => {{ try {{ return ({js}); }} catch (e) {{ return false; }} }})()");
        loop {
            let v = self.eval(&guarded);
            if v.as_bool() != Some(false) && !v.is_null() {
                return v;
            }
            assert!(Instant::now() < end, "waiting for {what}");
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

#[test]
fn the_dashboard_starts_a_plan_shows_the_prompt_and_counts_runs() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let src = reference_config_path();
    for f in ["reference-rig.dbc", "reference-rig-bearings.toml"] {
        std::fs::copy(src.parent().unwrap().join(f), dir.join(f)).unwrap();
    }
    let mut c = LoadedConfig::load(&src).unwrap().config;
    c.can.transducer_rate_hz = 200.0;
    c.plan.speeds_rpm = vec![40.0];
    c.plan.torques_nm = vec![5.0];
    c.plan.offsets_deg = vec![0.0];
    c.plan.repeats = 2;
    c.plan.run_length_s = 2.0;
    c.plan.settle_s = 0.5;
    c.steady.settle_s = 1.0;
    c.tare.duration_s = 1.0;
    c.daemon.token_file = Some("token".into());
    std::fs::write(dir.join("rig.toml"), toml::to_string(&c).unwrap()).unwrap();
    std::fs::write(dir.join("token"), TOKEN).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = std::fs::File::create(dir.join("daemon.log")).unwrap();
    let daemon = KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_chainrig"))
            .args(["daemon", "--virtual-rig", "--config"])
            .arg(dir.join("rig.toml"))
            .arg("--data-dir")
            .arg(dir.join("data"))
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let end = Instant::now() + TIMEOUT;
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < end, "daemon never listened");
        std::thread::sleep(Duration::from_millis(50));
    }

    let mut browser = Browser::launch(&dir.join("profile"));
    let target = browser.call(None, "Target.createTarget", json!({"url": "about:blank"}));
    let session = browser.call(
        None,
        "Target.attachToTarget",
        json!({"targetId": target["targetId"], "flatten": true}),
    )["sessionId"]
        .as_str()
        .unwrap()
        .to_owned();
    let mut page = Page {
        b: &mut browser,
        session,
    };
    for d in ["Page", "Runtime", "Log", "Network"] {
        page.call(&format!("{d}.enable"), json!({}));
    }
    let url = format!("http://127.0.0.1:{port}/");
    page.call("Page.navigate", json!({"url": url}));
    page.wait_for(
        "the first status",
        "document.getElementById('state').textContent === 'idle'",
    );
    // Start without the token: refused, nothing happens.
    page.click("start");
    page.wait_for(
        "the refusal",
        "document.getElementById('msg').textContent.includes('401') || document.getElementById('msg').textContent.includes('token')",
    );
    assert_eq!(
        page.eval("document.getElementById('state').textContent"),
        "idle"
    );
    page.click("token");
    page.call("Input.insertText", json!({"text": TOKEN}));
    page.eval("document.getElementById('token').dispatchEvent(new Event('change'))");
    page.click("start");
    page.wait_for(
        "the operator prompt",
        "getComputedStyle(document.getElementById('prompt')).display !== 'none'",
    );
    let prompt = page.eval("document.getElementById('prompt-text').textContent");
    assert!(
        prompt.as_str().unwrap().contains("lateral offset"),
        "{prompt}"
    );
    page.click("confirm");
    page.wait_for(
        "the prompt to go",
        "getComputedStyle(document.getElementById('prompt')).display === 'none'",
    );
    page.wait_for(
        "a run counted",
        "Number(document.getElementById('runs').textContent) >= 1",
    );
    assert_eq!(
        page.eval("document.getElementById('runs-total').textContent"),
        "2"
    );
    let live = page.eval("document.getElementById('s-in').textContent");
    let speed: f64 = live.as_str().unwrap().parse().unwrap();
    assert!((speed - 40.0).abs() < 2.0, "live speed {speed}");
    let shot = page.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = base64_decode(shot["data"].as_str().unwrap());
    std::fs::write(dir.join("dashboard.png"), png).unwrap();
    let events = std::mem::take(&mut page.b.events);
    drop(page);
    drop(browser);
    drop(daemon);

    for e in &events {
        if e["method"] == "Network.requestWillBeSent" {
            let u = e["params"]["request"]["url"].as_str().unwrap_or("");
            assert!(
                u.starts_with(&url),
                "the page fetched {u}: no external assets"
            );
        }
        if e["method"] == "Runtime.exceptionThrown" {
            panic!("uncaught exception: {}", e["params"]);
        }
        if e["method"] == "Log.entryAdded" && e["params"]["entry"]["level"] == "error" {
            // The refused start is a 401 on purpose; anything else is a fault.
            let text = e["params"]["entry"]["text"].as_str().unwrap_or("");
            assert!(text.contains("401"), "browser log error: {}", e["params"]);
        }
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= u32::from(val(c)) << (18 - 6 * i);
        }
        for i in 0..chunk.len().saturating_sub(1) {
            out.push((acc >> (16 - 8 * i)) as u8);
        }
    }
    out
}
