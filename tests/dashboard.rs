//! The live dashboard in a real browser: headless Chromium (Debian's
//! `chromium`) driven over the DevTools pipe (`support::browser`). The
//! daemon runs a short plan on its in-process virtual rig; the operator
//! types the token and clicks Start, sees the prompt banner and how long it
//! has waited, confirms, watches the strip charts draw and move with the
//! steady band and the run window, sees the results table gain its row
//! when a run ends, and at the plan's end opens the report from the page.
//! The page must make no request but to the daemon and log no error. A
//! missing Chromium fails the test. Screenshots go to
//! `target/screenshots/` (the ones in `docs/` are copies).

mod support;

use std::path::PathBuf;
use std::time::Duration;

use serde_json::{Value, json};
use support::browser::{Browser, Page};
use support::cli::{EXE, scratch};
use support::daemon::{free_port, try_http, virtual_daemon, wait_listening};
use support::rig::{Plan, SHORT};

const TIMEOUT: Duration = Duration::from_secs(120);
const TOKEN: &str = "dashboard-test-token-42";

/// JS: how many pixels of canvas `id` have the colour `rgb` (exactly).
fn count_js(id: &str, rgb: [u8; 3]) -> String {
    format!(
        "(() => {{ const c = document.getElementById('{id}'); \
         const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
         let n = 0; for (let i = 0; i < d.length; i += 4) \
         if (d[i] === {} && d[i+1] === {} && d[i+2] === {}) n++; return n; }})()",
        rgb[0], rgb[1], rgb[2]
    )
}

fn pixels(page: &mut Page, id: &str, rgb: [u8; 3]) -> u64 {
    page.eval(&count_js(id, rgb)).as_u64().unwrap()
}

fn canvas_image(page: &mut Page, id: &str) -> String {
    page.eval(&format!("document.getElementById('{id}').toDataURL()"))
        .as_str()
        .unwrap()
        .to_string()
}

fn screenshots() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("screenshots");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn get(port: u16, path: &str) -> (u16, String, String) {
    try_http(port, "GET", path, "").unwrap()
}

const SPEED_IN: [u8; 3] = [0x1f, 0x77, 0xb4];
/// The band's edge lines (its fill is mostly under the traces).
const BAND: [u8; 3] = [0x5a, 0xa5, 0x5a];
const RUN: [u8; 3] = [0xdb, 0xe9, 0xf7];
const ETA: [u8; 3] = [0x2c, 0xa0, 0x2c];

#[test]
fn an_operator_runs_a_plan_from_the_dashboard_alone_and_opens_its_report() {
    let r = Plan {
        speeds: &[40.0],
        run_length_s: 5.0,
        ..SHORT
    }
    .rig_dir(scratch("dashboard"), TOKEN, |_| {});
    let port = free_port();
    let daemon = virtual_daemon(&r, port);
    wait_listening(&r, port, TIMEOUT);

    let mut browser = Browser::launch(&r.dir.join("profile"), TIMEOUT);
    let url = format!("http://127.0.0.1:{port}/");
    let mut page = browser.open(&url);
    page.wait_for(
        "the first status",
        "document.getElementById('state').textContent === 'idle'",
    );
    // The charts draw from the stream before any plan: the rig at rest.
    page.wait_for("points at rest", "window.chainrig.points >= 5");
    assert!(pixels(&mut page, "c-speed", SPEED_IN) > 0, "no speed trace");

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

    // The banner: on top of the page, with the offset and the time waited.
    page.wait_for(
        "the operator prompt",
        "getComputedStyle(document.getElementById('prompt')).display !== 'none'",
    );
    let prompt = page.eval("document.getElementById('prompt-text').textContent");
    assert!(
        prompt.as_str().unwrap().contains("lateral offset to 0°"),
        "{prompt}"
    );
    let banner = page.eval(
        "(() => { const r = document.getElementById('prompt').getBoundingClientRect(); \
         return [r.top, r.width, getComputedStyle(document.getElementById('prompt')).position]; })()",
    );
    assert_eq!(banner[0].as_f64(), Some(0.0), "banner at the top: {banner}");
    assert!(
        banner[1].as_f64().unwrap() >= 1200.0,
        "full width: {banner}"
    );
    assert_eq!(banner[2], "sticky", "{banner}");
    page.wait_for(
        "the waiting time to count",
        "/waiting [2-9] s/.test(document.getElementById('prompt-wait').textContent)",
    );
    assert!(
        page.eval("document.title")
            .as_str()
            .unwrap()
            .contains("lateral offset"),
        "the tab's title carries the prompt"
    );
    std::fs::write(
        screenshots().join("dashboard-prompt.png"),
        page.screenshot(None),
    )
    .unwrap();
    page.click("confirm");
    page.wait_for(
        "the prompt to go",
        "getComputedStyle(document.getElementById('prompt')).display === 'none'",
    );

    // The steady band while settling, then the run window while recording.
    page.wait_for(
        "the run",
        "document.getElementById('state').textContent === 'run'",
    );
    assert_eq!(
        page.eval("document.querySelectorAll('#results tbody tr').length"),
        0,
        "no result before the first run ends"
    );
    for (id, rgb, what) in [
        ("c-speed", RUN, "the run window on speed"),
        ("c-eta", RUN, "the run window on η"),
        ("c-speed", BAND, "the speed band"),
        ("c-torque", BAND, "the torque band"),
    ] {
        page.wait_for(what, &format!("{} > 20", count_js(id, rgb)));
    }
    assert!(pixels(&mut page, "c-eta", ETA) > 0, "no η trace");
    // The charts move: the same canvas a second later is another picture.
    let before = canvas_image(&mut page, "c-speed");
    let points_before = page.eval("window.chainrig.points").as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let after = canvas_image(&mut page, "c-speed");
    let points_after = page.eval("window.chainrig.points").as_u64().unwrap();
    assert_ne!(before, after, "the speed chart did not move");
    assert!(points_after > points_before, "no new points");
    // At least 5 updates a second, by the daemon's own timestamps.
    let times = page.eval("window.chainrig.times");
    let t: Vec<f64> = times
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(t.len() >= 20, "{times}");
    let mut gaps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    assert!(
        median > 0.0 && median <= 0.2,
        "median gap {median} s between points: {times}"
    );
    let (_, _, status) = get(port, "/status");
    let s: Value = serde_json::from_str(&status).unwrap();
    assert_eq!(s["plan"]["state"], "run", "{s}");
    std::fs::write(
        screenshots().join("dashboard-run.png"),
        page.screenshot(None),
    )
    .unwrap();

    // The results table gains its row when the first run ends.
    page.wait_for(
        "a row in the results table",
        "document.querySelectorAll('#results tbody tr').length === 1",
    );
    let (_, _, results) = get(port, "/results");
    let results: Value = serde_json::from_str(&results).unwrap();
    let c = &results["conditions"][0];
    let row = page.eval(
        "Array.from(document.querySelectorAll('#results tbody tr')[0].cells).map(c => c.textContent)",
    );
    assert_eq!(row[1], "40.0", "{row}");
    assert_eq!(row[2], "5.00", "{row}");
    assert_eq!(
        row[4],
        format!("{} / {}", c["runs_valid"], c["runs_total"]),
        "{row}"
    );
    let eta_page: f64 = row[5].as_str().unwrap().parse().unwrap();
    let eta_daemon = 100.0 * c["efficiency_mean"].as_f64().unwrap();
    assert!(
        (eta_page - eta_daemon).abs() <= 0.0005,
        "{eta_page} vs {eta_daemon}"
    );

    // The plan ends; the page links the recording, the results and the report.
    page.wait_for(
        "the plan's end",
        "document.getElementById('state').textContent === 'idle' && Number(document.getElementById('runs').textContent) === 2",
    );
    let report_href = page
        .wait_for(
            "the report link",
            "document.getElementById('file-report') && document.getElementById('file-report').getAttribute('href')",
        )
        .as_str()
        .unwrap()
        .to_string();
    let rows = page.eval("document.querySelectorAll('#results tbody tr').length");
    assert_eq!(rows, 1, "one condition");
    let valid = page.eval("document.querySelectorAll('#results tbody tr')[0].cells[4].textContent");
    assert_eq!(valid, "2 / 2");
    std::fs::write(
        screenshots().join("dashboard-done.png"),
        page.screenshot(None),
    )
    .unwrap();
    for u in page.requests() {
        assert!(
            u.starts_with(&url),
            "the page fetched {u}: no external assets"
        );
    }
    for m in page.problems() {
        // The test's own pixel reads make Chrome suggest willReadFrequently.
        if m.contains("willReadFrequently") {
            continue;
        }
        // The refused start is a 401 on purpose; anything else is a fault.
        assert!(
            m.starts_with("log error: ") && m.contains("401"),
            "browser problem: {m}"
        );
    }
    drop(page);

    // The report the daemon wrote is the one `chainrig report` makes from
    // the recording it links.
    let recording_href = page_files(port)["recording"].as_str().unwrap().to_string();
    let recording = r.data.join(recording_href.strip_prefix("/files/").unwrap());
    assert!(recording.is_file(), "{}", recording.display());
    let out = r.dir.join("cli-report");
    let st = std::process::Command::new(EXE)
        .args(["report", recording.to_str().unwrap(), "--config"])
        .arg(&r.config)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let dir = report_href.rsplit_once('/').unwrap().0;
    for name in ["report.html", "report.md", "comparison.csv"] {
        let (code, head, body) = get(port, &format!("{dir}/{name}"));
        assert_eq!(code, 200, "{name}: {head}");
        let cli = std::fs::read_to_string(out.join(name)).unwrap();
        assert!(
            body == cli,
            "{name}: the daemon's differs from `chainrig report`'s"
        );
    }

    // Opened from the page, the report is a report.
    let mut rep = browser.open(&format!("http://127.0.0.1:{port}{report_href}"));
    let svgs = rep
        .eval("document.querySelectorAll('svg').length")
        .as_u64()
        .unwrap();
    assert!(svgs >= 2, "{svgs} plots");
    let h1 = rep.eval("document.querySelector('h1').textContent");
    assert!(
        h1.as_str().unwrap().contains("Roller-chain efficiency"),
        "{h1}"
    );
    assert!(rep.problems().is_empty(), "{:?}", rep.problems());
    drop(rep);
    browser.close();
    drop(daemon);
}

fn page_files(port: u16) -> Value {
    let (_, _, s) = get(port, "/status");
    let s: Value = serde_json::from_str(&s).unwrap();
    s["files"].clone()
}

/// `/files/` serves the data directory read-only and nothing outside it:
/// no `..`, no hidden names, no symbolic link out, no directory listing
/// but its own index; a report gets a sandboxing CSP.
#[test]
fn files_are_served_read_only_and_confined_to_the_data_directory() {
    let r = Plan {
        speeds: &[40.0],
        ..SHORT
    }
    .rig_dir(scratch("dashboard-files"), TOKEN, |_| {});
    let port = free_port();
    let daemon = virtual_daemon(&r, port);
    wait_listening(&r, port, TIMEOUT);
    std::fs::create_dir_all(r.data.join("a.results")).unwrap();
    std::fs::write(r.data.join("a.mcap"), "MCAP0 (not really)").unwrap();
    std::fs::write(r.data.join("a.results/report.html"), "<h1>r</h1>").unwrap();
    std::fs::write(r.data.join(".secret"), "no").unwrap();
    std::fs::write(r.dir.join("outside.txt"), "outside").unwrap();
    std::os::unix::fs::symlink(r.dir.join("outside.txt"), r.data.join("link.txt")).unwrap();

    let (code, head, body) = get(port, "/files/a.results/report.html");
    assert_eq!(code, 200);
    assert_eq!(body, "<h1>r</h1>");
    let lower = head.to_ascii_lowercase();
    assert!(lower.contains("content-type: text/html"), "{head}");
    assert!(lower.contains("sandbox"), "{head}");
    let (code, head, body) = get(port, "/files/a.mcap");
    assert_eq!((code, body.as_str()), (200, "MCAP0 (not really)"));
    assert!(head.to_ascii_lowercase().contains("attachment"), "{head}");

    for (path, want) in [
        ("/files/..%2Frig.toml", 400),
        ("/files/../rig.toml", 400),
        ("/files/a.results/..%2F..%2Frig.toml", 400),
        ("/files/.secret", 400),
        ("/files/link.txt", 404),
        ("/files/nothing.mcap", 404),
        ("/files/a.results", 404),
        ("/files/x/report.html", 400),
    ] {
        let (code, _, body) = get(port, path);
        assert_eq!(code, want, "{path}: {body}");
        if want == 400 {
            assert!(
                body.contains("expected")
                    || body.contains("not a file name")
                    || body.contains("only a plan"),
                "{path}: {body}"
            );
        }
        assert!(!body.contains("outside"), "{path} leaked: {body}");
    }
    let (code, _, body) = get(port, "/files/");
    assert_eq!(code, 200);
    let index: Value = serde_json::from_str(&body).unwrap();
    let names: Vec<&str> = index
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"a.mcap") && names.contains(&"a.results"),
        "{names:?}"
    );
    assert!(!names.contains(&".secret"), "{names:?}");
    // Read-only: no method but GET.
    let (code, _, _) = try_http(port, "POST", "/files/a.mcap", "").unwrap();
    assert_eq!(code, 405);
    drop(daemon);
}
