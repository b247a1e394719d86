//! report.html in a real browser: headless Chromium (Debian's `chromium`),
//! driven over the DevTools protocol on a pipe (`--remote-debugging-pipe`:
//! JSON messages, NUL-terminated, commands on fd 3, replies on fd 4). The
//! pipe needs no port, no WebSocket client and no extra crate; a shell
//! `exec` hands our stdin/stdout to Chromium as fds 3 and 4.
//!
//! The page must load with no console message of level error or warning,
//! no uncaught exception, no browser log error, and no request for anything
//! but the file itself (every `Network.requestWillBeSent` is recorded); all
//! expected plots must be laid out with a size. A control page with an
//! external image and a console error must trip the same detectors, so the
//! checks are shown to be able to fail. A missing or broken Chromium fails
//! the test: it is not skipped.

mod report_support;

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use report_support::*;
use serde_json::{Value, json};

const TIMEOUT: Duration = Duration::from_secs(60);

fn chromium_binary() -> PathBuf {
    let p = std::env::var_os("CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    assert!(
        p.exists(),
        "{} not found: this test needs Debian's chromium (apt-get install -y chromium), \
         or CHROMIUM=/path/to/chromium",
        p.display()
    );
    p
}

struct Browser {
    child: Child,
    stdin: ChildStdin,
    rx: Receiver<Value>,
    next_id: u64,
    /// Every event seen so far, in order.
    events: Vec<Value>,
    _profile: PathBuf,
}

impl Browser {
    fn launch(profile: &Path) -> Browser {
        let _ = std::fs::remove_dir_all(profile);
        std::fs::create_dir_all(profile).unwrap();
        let mut child = Command::new("sh")
            .arg("-c")
            // fd 3 ← our pipe in, fd 4 → our pipe out; Chromium's own
            // stdout joins its stderr.
            .arg("exec \"$0\" \"$@\" 3<&0 4>&1 0</dev/null 1>&2")
            .arg(chromium_binary())
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-quic",
                "--disable-extensions",
                "--remote-debugging-pipe",
                "--hide-scrollbars",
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
            let mut byte = [0u8; 65536];
            loop {
                let n = match r.read(&mut byte) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                buf.extend_from_slice(&byte[..n]);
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
            _profile: profile.to_owned(),
        }
    }

    fn recv(&mut self, deadline: Instant) -> Option<Value> {
        let left = deadline.saturating_duration_since(Instant::now());
        match self.rx.recv_timeout(left) {
            Ok(v) => Some(v),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().ok();
                panic!("chromium closed the DevTools pipe (exit status {status:?})")
            }
        }
    }

    /// Send a command and wait for its reply; events meanwhile are kept.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.stdin
            .write_all(&bytes)
            .and_then(|_| self.stdin.flush())
            .unwrap_or_else(|e| panic!("writing to chromium: {e}"));
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let Some(v) = self.recv(deadline) else {
                panic!("no reply to {method} within {TIMEOUT:?}");
            };
            if v["id"] == json!(id) {
                assert!(v.get("error").is_none(), "{method} failed: {}", v["error"]);
                return v["result"].clone();
            }
            self.events.push(v);
        }
    }

    /// Wait for an event of `method` on `session`.
    fn wait_event(&mut self, session: &str, method: &str) {
        let seen = |e: &Value| e["method"] == method && e["sessionId"] == session;
        if self.events.iter().any(seen) {
            return;
        }
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let Some(v) = self.recv(deadline) else {
                panic!("no {method} within {TIMEOUT:?}");
            };
            let hit = seen(&v);
            self.events.push(v);
            if hit {
                return;
            }
        }
    }

    /// Collect events for a little while (late console messages, lazy loads).
    fn settle(&mut self, d: Duration) {
        let deadline = Instant::now() + d;
        while let Some(v) = self.recv(deadline) {
            self.events.push(v);
        }
    }

    /// A fresh tab with the domains we listen to enabled.
    fn open(&mut self, url: &str) -> String {
        let target = self.call(None, "Target.createTarget", json!({"url": "about:blank"}));
        let session = self.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target["targetId"], "flatten": true}),
        )["sessionId"]
            .as_str()
            .unwrap()
            .to_owned();
        let s = Some(session.as_str());
        for domain in ["Page", "Runtime", "Log", "Network"] {
            self.call(s, &format!("{domain}.enable"), json!({}));
        }
        self.call(
            s,
            "Emulation.setDeviceMetricsOverride",
            json!({"width": 1280, "height": 900, "deviceScaleFactor": 1, "mobile": false}),
        );
        self.call(s, "Page.navigate", json!({"url": url}));
        self.wait_event(&session, "Page.loadEventFired");
        self.settle(Duration::from_millis(500));
        session
    }

    fn eval(&mut self, session: &str, js: &str) -> Value {
        let r = self.call(
            Some(session),
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true}),
        );
        assert!(
            r.get("exceptionDetails").is_none(),
            "{js}: {}",
            r["exceptionDetails"]
        );
        r["result"]["value"].clone()
    }

    /// What the page did wrong: console errors and warnings, exceptions,
    /// log errors, and requests for anything but `allowed_url`.
    fn problems(&self, session: &str, allowed_url: &str) -> (Vec<String>, Vec<String>) {
        let mut messages = Vec::new();
        let mut requests = Vec::new();
        for e in self.events.iter().filter(|e| e["sessionId"] == session) {
            let p = &e["params"];
            match e["method"].as_str().unwrap_or("") {
                "Runtime.consoleAPICalled" => {
                    let t = p["type"].as_str().unwrap_or("");
                    if matches!(t, "error" | "warning" | "assert") {
                        messages.push(format!("console.{t}: {}", p["args"]));
                    }
                }
                "Runtime.exceptionThrown" => {
                    messages.push(format!("exception: {}", p["exceptionDetails"]));
                }
                "Log.entryAdded" => {
                    let level = p["entry"]["level"].as_str().unwrap_or("");
                    if matches!(level, "error" | "warning") {
                        messages.push(format!("log {level}: {}", p["entry"]["text"]));
                    }
                }
                "Network.requestWillBeSent" => {
                    let url = p["request"]["url"].as_str().unwrap_or("").to_owned();
                    if url != allowed_url && !url.starts_with("data:") {
                        requests.push(url);
                    }
                }
                _ => {}
            }
        }
        (messages, requests)
    }

    fn screenshot(&mut self, session: &str, clip: Option<Value>) -> Vec<u8> {
        let mut params = json!({"format": "png", "captureBeyondViewport": true});
        if let Some(c) = clip {
            params["clip"] = c;
        }
        let r = self.call(Some(session), "Page.captureScreenshot", params);
        base64_decode(r["data"].as_str().unwrap())
    }

    fn close(mut self) {
        let _ = self.call(None, "Browser.close", json!({}));
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // On a failed assertion: do not leave a browser behind.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| u32::from(val(c))).collect();
        let n = v.iter().fold(0u32, |acc, x| acc << 6 | x) << (6 * (4 - v.len()));
        out.extend_from_slice(&n.to_be_bytes()[1..v.len()]);
    }
    out
}

/// Width and height from a PNG's IHDR.
fn png_size(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&png[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
    (be(&png[16..20]), be(&png[20..24]))
}

#[test]
fn report_html_renders_in_chromium_without_errors_or_network() {
    // The committed fixtures, side by side, with the fitted model drawn.
    let dir = scratch("report-browser");
    let out = dir.join("out");
    chainrig_ok(&[
        "report",
        "fixtures/speed-sweep.mcap",
        "fixtures/torque-sweep.mcap",
        "--fit",
        "--out",
        s(&out),
    ]);
    let page = out.join("report.html").canonicalize().unwrap();
    let url = format!("file://{}", page.display());

    // A page that does what the report must not: fetch from the network and
    // log an error. The detectors must see both.
    let control = dir.join("control.html");
    std::fs::write(
        &control,
        "<!DOCTYPE html><html><body><img src=\"http://127.0.0.1:9/x.png\">\
         <script>console.error('control error')</script></body></html>",
    )
    .unwrap();
    let control_url = format!("file://{}", control.canonicalize().unwrap().display());

    let mut b = Browser::launch(&dir.join("profile"));
    let session = b.open(&url);
    let (messages, requests) = b.problems(&session, &url);
    assert!(messages.is_empty(), "console/log problems: {messages:#?}");
    assert!(requests.is_empty(), "network requests: {requests:#?}");
    let requested: Vec<&Value> = b
        .events
        .iter()
        .filter(|e| e["sessionId"] == session && e["method"] == "Network.requestWillBeSent")
        .collect();
    assert_eq!(requested.len(), 1, "only the page itself is requested");

    // Every plot is there, titled, and laid out with a size.
    let svgs = b.eval(
        &session,
        "JSON.stringify([...document.querySelectorAll('svg')].map(s => {\
           const r = s.getBoundingClientRect();\
           return [s.id, s.querySelector('title') ? s.querySelector('title').textContent : '',\
                   r.width, r.height, r.top + window.scrollY, r.left + window.scrollX];}))",
    );
    let svgs: Vec<(String, String, f64, f64, f64, f64)> =
        serde_json::from_str(svgs.as_str().unwrap()).unwrap();
    let ids: Vec<&str> = svgs.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(
        ids,
        [
            "eta-speed-5",
            "delta-speed-5",
            "eta-torque-60",
            "delta-torque-60",
            "bearing-1-input",
            "bearing-1-input-residuals",
            "bearing-1-output",
            "bearing-1-output-residuals",
        ]
    );
    for (id, title, w, h, _, _) in &svgs {
        assert!(*w > 400.0 && *h > 150.0, "{id} laid out at {w}×{h}");
        assert!(!title.is_empty(), "{id} has no title");
    }
    assert_eq!(svgs[0].1, "η over speed at 5 N·m");
    assert_eq!(svgs[2].1, "η over torque at 60 rpm");
    assert_eq!(
        svgs[4].1,
        "Bearing loss, input shaft (reference-rig-bearings.toml)"
    );
    // The drawn content came through: text and polylines inside the SVG.
    let inner = b.eval(
        &session,
        "JSON.stringify([document.querySelectorAll('#eta-speed-5 polyline').length,\
           [...document.querySelectorAll('#eta-speed-5 text')].map(t => t.textContent.trim())])",
    );
    let (polylines, texts): (usize, Vec<String>) =
        serde_json::from_str(inner.as_str().unwrap()).unwrap();
    assert!(polylines >= 4, "{polylines} polylines");
    for want in [
        "input speed [rpm]",
        "efficiency η [%]",
        "model γ = 0°",
        "fitted model γ = 2°",
    ] {
        assert!(
            texts.iter().any(|t| t == want),
            "no text '{want}' in {texts:?}"
        );
    }
    let tables = b.eval(&session, "document.querySelectorAll('table').length");
    assert_eq!(
        tables,
        json!(6),
        "campaigns, error ranges, tare, comparison, budget, fit"
    );

    // Screenshots: the whole page, and one plot for the README.
    let full = b.screenshot(&session, None);
    let (fw, fh) = png_size(&full);
    assert_eq!(fw, 1280);
    assert!(fh > 3000, "full page {fw}×{fh}");
    std::fs::write(dir.join("report-full.png"), &full).unwrap();
    let (_, _, w, h, top, left) = svgs[0];
    let plot = b.screenshot(
        &session,
        Some(json!({"x": left, "y": top, "width": w, "height": h, "scale": 1})),
    );
    assert_eq!(png_size(&plot), (w.round() as u32, h.round() as u32));
    std::fs::write(dir.join("report-plot.png"), &plot).unwrap();
    if let Some(p) = std::env::var_os("CHAINRIG_SCREENSHOT_OUT") {
        std::fs::write(&p, &plot).unwrap();
    }

    // The control page trips both detectors.
    let cs = b.open(&control_url);
    let (messages, requests) = b.problems(&cs, &control_url);
    assert!(
        messages.iter().any(|m| m.contains("control error")),
        "console error not detected: {messages:?}"
    );
    assert!(
        requests
            .iter()
            .any(|u| u.starts_with("http://127.0.0.1:9/")),
        "network request not detected: {requests:?}"
    );
    b.close();
}
