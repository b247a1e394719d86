//! The live dashboard in a real browser: headless Chromium (Debian's
//! `chromium`) driven over the DevTools pipe (`support::browser`). The
//! daemon runs a short plan on its in-process virtual rig; the operator
//! types the token, tries the bearing calibration with the chain still on
//! (the chain-off prompt, then the abort and its fault), clicks Start, sees
//! the chain-on prompt banner and how long it has waited, confirms, watches
//! the strip charts (speed, torque, power, η) draw and move with the steady
//! band and the run window and the time left count down, sees the results
//! table gain its row when a run ends, and at the plan's end opens the
//! report from the page; at 400 px wide the page still fits and shows
//! every column. The page must make no request but to the daemon and log
//! no error. A missing Chromium fails the test. Screenshots go to
//! `target/screenshots/` (the ones in `docs/` are copies).

mod support;

use std::path::PathBuf;
use std::time::Duration;

use chainrig::core::sequencer::{CHAIN_OFF_PROMPT, chain_on_prompt};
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

/// The whole page from its top (a click may have scrolled it, and the
/// sticky banner would then sit mid-page), into `target/screenshots/`.
fn shot(page: &mut Page, name: &str) {
    page.eval("window.scrollTo(0, 0)");
    std::fs::write(screenshots().join(name), page.screenshot(None)).unwrap();
}

fn get(port: u16, path: &str) -> (u16, String, String) {
    try_http(port, "GET", path, "").unwrap()
}

const SPEED_IN: [u8; 3] = [0x1f, 0x77, 0xb4];
/// The band's edge lines (its fill is mostly under the traces).
const BAND: [u8; 3] = [0x5a, 0xa5, 0x5a];
const RUN: [u8; 3] = [0xdb, 0xe9, 0xf7];
const ETA: [u8; 3] = [0x2c, 0xa0, 0x2c];
/// The marks of values beyond a chart's scale.
const CLIPPED: [u8; 3] = [0xd6, 0x27, 0x28];
const CHARTS: [&str; 4] = ["c-speed", "c-torque", "c-power", "c-eta"];

/// Every chart's axis as last drawn: round ticks (a 1, 2 or 5 × 10^n step,
/// each tick a whole number of steps, at least three), tick labels of at
/// least 10 CSS px and no label cut by the canvas's edge.
fn assert_axes_readable(page: &mut Page, when: &str) {
    for id in CHARTS {
        let a = page.eval(&format!("window.chainrig.axes['{id}']"));
        let step = a["step"].as_f64().unwrap();
        let mag = 10f64.powf(step.log10().floor());
        let m = step / mag;
        assert!(
            [1.0, 2.0, 5.0, 10.0].iter().any(|k| (m - k).abs() < 1e-9),
            "{when}, {id}: step {step} is not 1, 2 or 5 × 10^n: {a}"
        );
        let ticks: Vec<f64> = a["ticks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap().parse().unwrap())
            .collect();
        assert!(ticks.len() >= 3, "{when}, {id}: {a}");
        for (i, t) in ticks.iter().enumerate() {
            let k = t / step;
            assert!((k - k.round()).abs() < 1e-6, "{when}, {id}: tick {t}: {a}");
            if i > 0 {
                assert!(
                    (t - ticks[i - 1] - step).abs() < step * 1e-6,
                    "{when}, {id}: {a}"
                );
            }
        }
        // Labels (x from, x to, y) inside the canvas, none over another.
        let width = a["width"].as_f64().unwrap();
        let boxes: Vec<[f64; 3]> = a["boxes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| [0, 1, 2].map(|i| b[i].as_f64().unwrap()))
            .collect();
        for (i, [x0, x1, y]) in boxes.iter().enumerate() {
            assert!(
                *x0 >= 0.0 && *x1 <= width,
                "{when}, {id}: a label at {x0}..{x1} px cut by the edge (0..{width}): {a}"
            );
            for [u0, u1, v] in &boxes[i + 1..] {
                assert!(
                    v != y || u1 <= x0 || u0 >= x1,
                    "{when}, {id}: labels at {x0}..{x1} and {u0}..{u1} overlap: {a}"
                );
            }
        }
        // The font the canvas drew the labels in, in CSS pixels.
        let css_px = page.eval(&format!(
            "(() => {{ const c = document.getElementById('{id}');              const px = parseFloat(/([0-9.]+)px/.exec(c.getContext('2d').font)[1]);              return px * c.clientWidth / c.width; }})()"
        ));
        assert!(
            css_px.as_f64().unwrap() >= 10.0,
            "{when}, {id}: tick labels {css_px} CSS px"
        );
    }
}

/// Seconds from the page's "12 s" or "1 min 05 s".
fn seconds(text: &Value) -> f64 {
    let t = text.as_str().unwrap();
    let mut s = 0.0;
    let words: Vec<&str> = t.split_whitespace().collect();
    for w in words.chunks(2) {
        let n: f64 = w[0].parse().unwrap_or_else(|_| panic!("{t}"));
        s += n * match w.get(1).copied() {
            Some("h") => 3600.0,
            Some("min") => 60.0,
            Some("s") => 1.0,
            _ => panic!("not a duration: {t}"),
        };
    }
    s
}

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

    // The bearing calibration with the chain still on: the chain-off
    // prompt, then the plan stops and the fault stays on the page.
    page.click("calibrate");
    page.wait_for(
        "the chain-off prompt",
        &format!(
            "document.getElementById('prompt-text').textContent === {}",
            json!(CHAIN_OFF_PROMPT)
        ),
    );
    page.wait_for(
        "the time left with its prompt",
        "document.getElementById('plan-left').textContent.endsWith(' + 1 prompt')",
    );
    page.click("confirm");
    page.wait_for(
        "the chain-still-on fault",
        "document.getElementById('faults').textContent.includes('is the chain still on?') \
         && document.getElementById('state').textContent.startsWith('idle')",
    );
    assert_eq!(
        page.eval("document.getElementById('plan-left').textContent"),
        "–",
        "no plan, no time left"
    );
    page.click("start");

    // The banner: on top of the page, with the offset and the time waited.
    page.wait_for(
        "the operator prompt",
        "getComputedStyle(document.getElementById('prompt')).display !== 'none'",
    );
    // After the sweep (and before any test plan) the chain goes on again.
    let prompt = page.wait_for(
        "the chain-on prompt",
        "document.getElementById('prompt-text').textContent.startsWith('Fit the chain') \
         && document.getElementById('prompt-text').textContent",
    );
    assert_eq!(prompt, chain_on_prompt(0.0), "{prompt}");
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
    shot(&mut page, "dashboard-prompt.png");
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
    // The stream's points are on the daemon's UNIX clock (its status's
    // time_ns), the status's live values on the plan's own clock.
    let t_unix = t.last().copied().unwrap();
    let status_unix = s["time_ns"].as_f64().unwrap() * 1e-9;
    assert!(
        (t_unix - status_unix).abs() < 60.0,
        "{t_unix} vs {status_unix}"
    );
    let t_session = s["live"]["t_session_s"].as_f64().unwrap();
    assert!(t_session > 0.0 && t_session < 600.0, "{s}");

    // Time left, from the plan: this run's 5 s count down, and the plan
    // has the other repeat and the 1 s stop ramp (5 N·m at 5 N·m/s, which
    // is longer than 40 rpm at 60 rpm/s) beyond it.
    let p = &s["plan"];
    let run_left = p["run_left_s"].as_f64().unwrap();
    let plan_left = p["plan_left_s"].as_f64().unwrap();
    assert!(run_left > 0.0 && run_left <= 5.0, "{p}");
    let repeat = p["repeat"].as_f64().unwrap();
    let want = run_left + (1.0 - repeat) * 5.0 + 1.0;
    assert!(
        (plan_left - want).abs() < 1e-6,
        "{plan_left} s, want {want}: {p}"
    );
    assert_eq!(p["prompts_left"], 0, "{p}");
    let page_run_left = seconds(&page.eval("document.getElementById('run-left').textContent"));
    assert!(
        (page_run_left - run_left).abs() <= 1.5,
        "page {page_run_left} s, daemon {run_left} s"
    );
    let page_plan_left = seconds(&page.eval("document.getElementById('plan-left').textContent"));
    assert!(
        (page_plan_left - plan_left).abs() <= 1.5,
        "page {page_plan_left} s, daemon {plan_left} s"
    );

    // Power on the stream: each point's torque × speed; in the run the
    // brake's 5 N·m at 40 rpm (20.94 W), the input that over η.
    let powers = page.eval(
        "window.chainrig.buffer.filter(p => p.in_run).map(p => \
         [p.torque_in_nm, p.speed_in_rpm, p.power_in_w, p.torque_out_nm, p.speed_out_rpm, p.power_out_w])",
    );
    let powers = powers.as_array().unwrap();
    assert!(powers.len() >= 10, "{} points in the run", powers.len());
    let f = |v: &Value, i: usize| v[i].as_f64().unwrap();
    for v in powers {
        for (t, w, p) in [(0, 1, 2), (3, 4, 5)] {
            let want = f(v, t) * f(v, w) * std::f64::consts::PI / 30.0;
            assert!((f(v, p) - want).abs() <= 1e-9 * want.abs().max(1.0), "{v}");
        }
    }
    let mean = |i: usize| powers.iter().map(|v| f(v, i)).sum::<f64>() / powers.len() as f64;
    let p_set = 5.0 * 40.0 * std::f64::consts::PI / 30.0;
    assert!(
        (mean(5) - p_set).abs() < 0.05 * p_set,
        "output {} W, set {p_set} W",
        mean(5)
    );
    assert!(
        mean(2) > mean(5) && mean(5) / mean(2) > 0.85,
        "input {} W, output {} W",
        mean(2),
        mean(5)
    );
    assert!(
        pixels(&mut page, "c-power", SPEED_IN) > 0,
        "no input power trace"
    );
    assert_eq!(page.eval("window.chainrig.axes['c-power'].unit"), "W");
    assert_axes_readable(&mut page, "1280 px, in the run");
    shot(&mut page, "dashboard-run.png");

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
    // One valid run: no spread, so no interval and no U; the daemon sends
    // null for them, and the page shows "–" (never 0.000).
    let shown = page.eval(
        "(() => { const r = window.chainrig.lastResults.conditions[0]; \
         const cells = Array.from(document.querySelectorAll('#results tbody tr')[0].cells).map(c => c.textContent); \
         return [r.runs_valid, r.expanded_uncertainty, r.ci95_low, cells]; })()",
    );
    // (The second run takes another 5 s: the row is read long before.)
    assert_eq!(shown[0], 1, "{shown}");
    assert!(shown[1].is_null() && shown[2].is_null(), "{shown}");
    assert_eq!(shown[3][6], "–", "{shown}");
    assert_eq!(shown[3][7], "–", "{shown}");
    assert!(
        !page
            .eval("document.getElementById('results').textContent")
            .as_str()
            .unwrap()
            .contains("NaN"),
        "NaN on the page"
    );

    // η is scaled to the run, not to the settling transients: the run's
    // efficiency (the daemon's result) within a few points' scale that
    // holds the run's signal, the transients beyond it marked at the edge.
    let run_eta = 100.0 * results["runs"][0]["efficiency"].as_f64().unwrap();
    let a = page.eval("window.chainrig.axes['c-eta']");
    let (lo, hi) = (a["lo"].as_f64().unwrap(), a["hi"].as_f64().unwrap());
    assert!(lo < run_eta && run_eta < hi, "η {run_eta} % on {a}");
    assert!(
        hi - lo <= 5.0,
        "η scale {lo}..{hi} %: the run would be a flat line"
    );
    let held = page.eval(
        "window.chainrig.buffer.filter(p => p.eta_percent !== null).map(p => [p.in_run, p.eta_percent])",
    );
    let held = held.as_array().unwrap();
    let in_run: Vec<f64> = held
        .iter()
        .filter(|v| v[0] == true)
        .map(|v| v[1].as_f64().unwrap())
        .collect();
    let inside = in_run.iter().filter(|&&v| v >= lo && v <= hi).count();
    assert!(
        inside * 100 >= in_run.len() * 98,
        "{inside} of {} run points inside {lo}..{hi}",
        in_run.len()
    );
    let beyond = held
        .iter()
        .filter(|v| {
            let e = v[1].as_f64().unwrap();
            e < lo || e > hi
        })
        .count();
    assert!(
        beyond > 0,
        "no settling transient beyond the scale: {held:?}"
    );
    assert!(
        a["clipped"].as_u64().unwrap() > 0 && pixels(&mut page, "c-eta", CLIPPED) > 0,
        "{beyond} values beyond the scale, not marked: {a}"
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
    shot(&mut page, "dashboard-done.png");
    assert_axes_readable(&mut page, "1280 px, done");

    // A phone's width: the page is no wider than the screen, every column
    // of the results is on it, and the long fault wraps inside its card.
    page.set_viewport(400, 900);
    page.wait_for(
        "the charts redrawn at 400 px",
        "window.innerWidth === 400 && window.chainrig.axes['c-eta'].width <= 400",
    );
    let width = page.eval("document.documentElement.scrollWidth");
    assert!(
        width.as_f64().unwrap() <= 400.0,
        "the page is {width} px wide at 400"
    );
    let off = page.eval(
        "(() => { const out = []; \
         for (const el of document.querySelectorAll('#results td, #files-links a, #faults li, canvas, section')) { \
           if (!el.getClientRects().length) continue; \
           const r = el.getBoundingClientRect(); \
           if (r.left < 0 || r.right > 400 || el.scrollWidth > el.clientWidth + 1) \
             out.push([el.tagName, el.id, el.textContent.slice(0, 40), r.left, r.right, el.scrollWidth, el.clientWidth]); } \
         return out; })()",
    );
    assert_eq!(off, json!([]), "off the screen or overflowing at 400 px");
    let labelled = page.eval(
        "Array.from(document.querySelectorAll('#results tbody tr')[0].cells).map(c => [c.dataset.label, c.textContent])",
    );
    assert_eq!(labelled.as_array().unwrap().len(), 9, "{labelled}");
    assert_eq!(labelled[7][0], "U, k=2 (points)", "{labelled}");
    let fault = page.eval(
        "(() => { const li = Array.from(document.querySelectorAll('#faults li')).find(l => l.textContent.includes('chain still on')); \
         const card = li.closest('section').getBoundingClientRect(), r = li.getBoundingClientRect(); \
         return [r.right <= card.right, r.height > 30]; })()",
    );
    assert_eq!(
        fault,
        json!([true, true]),
        "the fault wraps inside its card"
    );
    assert_axes_readable(&mut page, "400 px");
    shot(&mut page, "dashboard-narrow.png");
    page.set_viewport(1280, 900);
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
