//! report.html in a real browser: headless Chromium (Debian's `chromium`),
//! driven over the DevTools pipe (`support::browser`).
//!
//! The page must load with no console message of level error or warning,
//! no uncaught exception, no browser log error, and no request for anything
//! but the file itself (every `Network.requestWillBeSent` is recorded); all
//! expected plots must be laid out with a size. A control page with an
//! external image and a console error must trip the same detectors, so the
//! checks are shown to be able to fail. A missing or broken Chromium fails
//! the test: it is not skipped.

mod support;

use std::time::Duration;

use serde_json::json;
use support::browser::{Browser, Page, png_size};
use support::cli::{FIXTURE_PLOTS, report_on_fixtures, scratch};

const TIMEOUT: Duration = Duration::from_secs(60);

/// Requests for anything but `url` itself (or inline data).
fn foreign_requests(page: &Page, url: &str) -> Vec<String> {
    page.requests()
        .into_iter()
        .filter(|u| u != url && !u.starts_with("data:"))
        .collect()
}

#[test]
fn report_html_renders_in_chromium_without_errors_or_network() {
    // The committed fixtures, side by side, with the fitted model drawn.
    let dir = scratch("report-browser");
    let out = dir.join("out");
    report_on_fixtures(&out);
    let file = out.join("report.html").canonicalize().unwrap();
    let url = format!("file://{}", file.display());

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

    let mut b = Browser::launch(&dir.join("profile"), TIMEOUT);
    let mut page = b.open(&url);
    let messages = page.problems();
    let requests = foreign_requests(&page, &url);
    assert!(messages.is_empty(), "console/log problems: {messages:#?}");
    assert!(requests.is_empty(), "network requests: {requests:#?}");
    let requested = page.requests();
    assert_eq!(requested.len(), 1, "only the page itself is requested");

    // Every plot is there, titled, and laid out with a size.
    let svgs = page.eval(
        "JSON.stringify([...document.querySelectorAll('svg')].map(s => {\
           const r = s.getBoundingClientRect();\
           return [s.id, s.querySelector('title') ? s.querySelector('title').textContent : '',\
                   r.width, r.height, r.top + window.scrollY, r.left + window.scrollX];}))",
    );
    let svgs: Vec<(String, String, f64, f64, f64, f64)> =
        serde_json::from_str(svgs.as_str().unwrap()).unwrap();
    let ids: Vec<&str> = svgs.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(ids, FIXTURE_PLOTS);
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
    let inner = page.eval(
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
    let tables = page.eval("document.querySelectorAll('table').length");
    assert_eq!(
        tables,
        json!(6),
        "campaigns, error ranges, tare, comparison, budget, fit"
    );

    // Screenshots: the whole page, and one plot for the README.
    let full = page.screenshot(None);
    let (fw, fh) = png_size(&full);
    assert_eq!(fw, 1280);
    assert!(fh > 3000, "full page {fw}×{fh}");
    std::fs::write(dir.join("report-full.png"), &full).unwrap();
    let (_, _, w, h, top, left) = svgs[0];
    let plot = page.screenshot(Some(
        json!({"x": left, "y": top, "width": w, "height": h, "scale": 1}),
    ));
    assert_eq!(png_size(&plot), (w.round() as u32, h.round() as u32));
    std::fs::write(dir.join("report-plot.png"), &plot).unwrap();
    if let Some(p) = std::env::var_os("CHAINRIG_SCREENSHOT_OUT") {
        std::fs::write(&p, &plot).unwrap();
    }

    // The control page trips both detectors.
    let control_page = b.open(&control_url);
    let messages = control_page.problems();
    let requests = foreign_requests(&control_page, &control_url);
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
