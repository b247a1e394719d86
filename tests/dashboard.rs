//! The live dashboard in a real browser: headless Chromium (Debian's
//! `chromium`) driven over the DevTools pipe (`support::browser`). The
//! daemon runs a short plan on its in-process virtual rig; the test types
//! the token, clicks Start with the mouse, waits for the operator prompt,
//! clicks Confirm and sees the run count rise. The page must make no
//! request but to the daemon and log no error. A missing Chromium fails
//! the test.

mod support;

use std::time::Duration;

use serde_json::json;
use support::browser::Browser;
use support::cli::scratch;
use support::daemon::{free_port, virtual_daemon, wait_listening};
use support::rig::{Plan, SHORT};

const TIMEOUT: Duration = Duration::from_secs(90);
const TOKEN: &str = "dashboard-test-token-42";

#[test]
fn the_dashboard_starts_a_plan_shows_the_prompt_and_counts_runs() {
    let r = Plan {
        speeds: &[40.0],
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
    let png = page.screenshot(None);
    std::fs::write(r.dir.join("dashboard.png"), png).unwrap();

    for u in page.requests() {
        assert!(
            u.starts_with(&url),
            "the page fetched {u}: no external assets"
        );
    }
    for m in page.problems() {
        // The refused start is a 401 on purpose; anything else is a fault.
        assert!(
            m.starts_with("log error: ") && m.contains("401"),
            "browser problem: {m}"
        );
    }
    browser.close();
    drop(daemon);
}
