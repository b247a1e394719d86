//! Headless Chromium (Debian's `chromium`, or `CHROMIUM=/path`) driven over
//! the DevTools protocol on a pipe (`--remote-debugging-pipe`: JSON
//! messages, NUL-terminated, commands on fd 3, replies on fd 4). The pipe
//! needs no port, no WebSocket client and no extra crate; a shell `exec`
//! hands our stdin/stdout to Chromium as fds 3 and 4.
//!
//! Every event is kept, so that a test can judge afterwards what a page
//! logged and requested. A missing or broken Chromium fails the test: it
//! is not skipped.

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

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

pub struct Browser {
    child: Child,
    stdin: ChildStdin,
    rx: Receiver<Value>,
    next_id: u64,
    /// How long a reply, an event or a condition of [`Page::wait_for`] may take.
    timeout: Duration,
    /// Every event seen so far, in order.
    events: Vec<Value>,
}

impl Browser {
    /// A browser on a fresh profile in `profile`, at 1280×900.
    pub fn launch(profile: &Path, timeout: Duration) -> Browser {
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
            timeout,
            events: Vec::new(),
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
    pub fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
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
        let deadline = Instant::now() + self.timeout;
        loop {
            let Some(v) = self.recv(deadline) else {
                panic!("no reply to {method} within {:?}", self.timeout);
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
        let deadline = Instant::now() + self.timeout;
        loop {
            let Some(v) = self.recv(deadline) else {
                panic!("no {method} within {:?}", self.timeout);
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

    /// A fresh tab with the domains we listen to enabled, loaded from `url`.
    pub fn open(&mut self, url: &str) -> Page<'_> {
        let target = self.call(None, "Target.createTarget", json!({"url": "about:blank"}));
        let session = self.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target["targetId"], "flatten": true}),
        )["sessionId"]
            .as_str()
            .unwrap()
            .to_owned();
        let mut page = Page { b: self, session };
        for domain in ["Page", "Runtime", "Log", "Network"] {
            page.call(&format!("{domain}.enable"), json!({}));
        }
        page.set_viewport(1280, 900);
        page.call("Page.navigate", json!({"url": url}));
        page.b.wait_event(&page.session, "Page.loadEventFired");
        page.b.settle(Duration::from_millis(500));
        page
    }

    pub fn close(mut self) {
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

/// One tab of a [`Browser`].
pub struct Page<'a> {
    b: &'a mut Browser,
    session: String,
}

impl Page<'_> {
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        self.b.call(Some(&self.session), method, params)
    }

    pub fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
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

    /// The viewport's size in CSS pixels (one device pixel each), as a
    /// window or phone of that size would lay the page out.
    pub fn set_viewport(&mut self, width: u32, height: u32) {
        self.call(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
        );
    }

    /// A real mouse click in the middle of the element, scrolled into view
    /// first (a click outside the viewport reaches nothing).
    pub fn click(&mut self, id: &str) {
        let rect = self.eval(&format!(
            "(() => {{ const e = document.getElementById('{id}'); \
             e.scrollIntoView({{block: 'center', inline: 'center'}}); \
             const r = e.getBoundingClientRect(); \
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

    /// Until `js` gives something other than false or null.
    pub fn wait_for(&mut self, what: &str, js: &str) -> Value {
        let end = Instant::now() + self.b.timeout;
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

    fn events(&self) -> impl Iterator<Item = &Value> {
        self.b
            .events
            .iter()
            .filter(|e| e["sessionId"] == self.session.as_str())
    }

    /// What the page did wrong so far: console errors and warnings,
    /// uncaught exceptions, browser log errors and warnings.
    pub fn problems(&self) -> Vec<String> {
        let mut messages = Vec::new();
        for e in self.events() {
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
                _ => {}
            }
        }
        messages
    }

    /// Every URL the page requested so far, in order (the page itself first).
    pub fn requests(&self) -> Vec<String> {
        self.events()
            .filter(|e| e["method"] == "Network.requestWillBeSent")
            .map(|e| {
                e["params"]["request"]["url"]
                    .as_str()
                    .unwrap_or("")
                    .to_owned()
            })
            .collect()
    }

    /// A PNG of the whole page, or of `clip` ({x, y, width, height, scale}).
    pub fn screenshot(&mut self, clip: Option<Value>) -> Vec<u8> {
        let mut params = json!({"format": "png", "captureBeyondViewport": true});
        if let Some(c) = clip {
            params["clip"] = c;
        }
        let r = self.call("Page.captureScreenshot", params);
        base64_decode(r["data"].as_str().unwrap())
    }
}

pub fn base64_decode(s: &str) -> Vec<u8> {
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
pub fn png_size(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&png[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
    (be(&png[16..20]), be(&png[20..24]))
}
