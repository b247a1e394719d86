//! The dashboard's feeds beside the JSON API: `/stream`, Server-Sent
//! Events of the loop's status, chart points and results, and `/files/`,
//! the data directory read-only (recordings, results, reports). Both run
//! on the HTTP thread; the loop only publishes into a broadcast channel.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use axum::body::{Body, Bytes};
use axum::extract::{Path as UrlPath, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::stream::{self, Stream, StreamExt};
use tokio::sync::broadcast::error::RecvError;

use crate::daemon::api::Shared;
use crate::daemon::live::StreamMsg;
use crate::daemon::respond::{error, json};

/// What these handlers read (a part of the HTTP API's state).
#[derive(Clone)]
pub struct FeedState {
    pub shared: Arc<std::sync::Mutex<Shared>>,
    pub stream: tokio::sync::broadcast::Sender<StreamMsg>,
    pub data_dir: Arc<PathBuf>,
}

/// A read of `/files/` streams in pieces of this size.
const CHUNK_BYTES: usize = 256 * 1024;

fn event(m: &StreamMsg) -> Event {
    Event::default().event(m.event).data(&*m.data)
}

/// `/stream`: first the last minute of chart points and the current status
/// and results, then everything the loop publishes. A client that falls
/// behind is told how many messages it lost and carries on.
pub async fn stream(
    State(s): State<FeedState>,
) -> Sse<impl Stream<Item = Result<Event, std::convert::Infallible>>> {
    let rx = s.stream.subscribe();
    // Pointers under the lock, the events' copies after it.
    let (history, status, results) = {
        let sh = s.shared.lock().expect("shared state");
        let history: Vec<Arc<str>> = sh.history.iter().cloned().collect();
        (
            history,
            Arc::clone(&sh.status_json),
            Arc::clone(&sh.results_json),
        )
    };
    let mut first: Vec<Event> = history
        .iter()
        .map(|p| Event::default().event("point").data(&**p))
        .collect();
    if !status.is_empty() {
        first.push(Event::default().event("status").data(&*status));
    }
    if !results.is_empty() {
        first.push(Event::default().event("results").data(&*results));
    }
    let live = stream::unfold(rx, |mut rx| async move {
        match rx.recv().await {
            Ok(m) => Some((event(&m), rx)),
            Err(RecvError::Lagged(n)) => {
                let e = Event::default().event("lagged").data(n.to_string());
                Some((e, rx))
            }
            Err(RecvError::Closed) => None,
        }
    });
    Sse::new(stream::iter(first).chain(live).map(Ok)).keep_alive(KeepAlive::default())
}

/// A `/files/` path, checked: one or two parts (a file of the data
/// directory, or of a plan's `<stem>.results` directory), each of letters,
/// digits, `.`, `_` and `-`, not starting with a dot.
pub fn checked(rel: &str) -> Result<Vec<&str>, String> {
    let parts: Vec<&str> = rel.split('/').collect();
    if parts.is_empty() || parts.len() > 2 {
        return Err(format!(
            "{rel:?}: expected NAME or PLAN.results/NAME under the data directory"
        ));
    }
    for p in &parts {
        let ok = !p.is_empty()
            && !p.starts_with('.')
            && p.bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
        if !ok {
            return Err(format!(
                "{rel:?}: {p:?} is not a file name (letters, digits, '.', '_', '-'; not starting with '.')"
            ));
        }
    }
    if parts.len() == 2 && !parts[0].ends_with(".results") {
        return Err(format!(
            "{rel:?}: only a plan's results directory (NAME.results) has files below it"
        ));
    }
    Ok(parts)
}

fn content_type(name: &str) -> &'static str {
    match name.rsplit_once('.').map(|(_, e)| e) {
        Some("html") => "text/html; charset=utf-8",
        Some("md") => "text/markdown; charset=utf-8",
        Some("csv") => "text/csv; charset=utf-8",
        Some("json") => "application/json",
        Some("svg") => "image/svg+xml",
        Some("toml") | Some("txt") | Some("dbc") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// The file `rel` names inside `data_dir`, refusing anything that leaves it
/// (a symbolic link included) or is not a regular file.
fn resolve(data_dir: &Path, rel: &str) -> Result<PathBuf, (StatusCode, String)> {
    let parts = checked(rel).map_err(|m| (StatusCode::BAD_REQUEST, m))?;
    let not_found = || (StatusCode::NOT_FOUND, format!("{rel}: no such file"));
    let root = data_dir.canonicalize().map_err(|_| not_found())?;
    let p = parts.iter().fold(root.clone(), |p, part| p.join(part));
    let real = p.canonicalize().map_err(|_| not_found())?;
    if !real.starts_with(&root) || !real.is_file() {
        return Err(not_found());
    }
    Ok(real)
}

/// `GET /files/PATH`: a file of the data directory, streamed.
pub async fn file(State(s): State<FeedState>, UrlPath(rel): UrlPath<String>) -> Response {
    let path = match resolve(&s.data_dir, &rel) {
        Ok(p) => p,
        Err((code, m)) => return error(code, &m),
    };
    let f = match std::fs::File::open(&path) {
        Ok(f) => f,
        Err(e) => return error(StatusCode::NOT_FOUND, &format!("{rel}: {e}")),
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let (tx, rx) = tokio::sync::mpsc::channel::<std::io::Result<Bytes>>(4);
    // The disk is read on the blocking pool, never on the HTTP thread.
    tokio::task::spawn_blocking(move || {
        let mut f = f;
        loop {
            let mut buf = vec![0u8; CHUNK_BYTES];
            match f.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => {
                    buf.truncate(n);
                    if tx.blocking_send(Ok(Bytes::from(buf))).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    let _ = tx.blocking_send(Err(e));
                    return;
                }
            }
        }
    });
    let body = Body::from_stream(stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|c| (c, rx))
    }));
    let name = rel.rsplit('/').next().unwrap_or(&rel);
    let mut r = (StatusCode::OK, body).into_response();
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(content_type(name)),
    );
    h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
    // A report is a document, not part of the dashboard: it runs no script
    // and gets an origin of its own, so it can never reach the token.
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'none'; style-src 'unsafe-inline'; img-src data:; sandbox",
        ),
    );
    if content_type(name) == "application/octet-stream"
        && let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\""))
    {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    r
}

/// `GET /files/`: the data directory's recordings and results directories.
pub async fn index(State(s): State<FeedState>) -> Response {
    let dir = Arc::clone(&s.data_dir);
    let listed = tokio::task::spawn_blocking(move || -> std::io::Result<Vec<serde_json::Value>> {
        let mut v = Vec::new();
        for e in std::fs::read_dir(&*dir)? {
            let e = e?;
            let name = e.file_name().to_string_lossy().into_owned();
            if checked(&name).is_err() {
                continue;
            }
            let m = e.metadata()?;
            if m.is_file() {
                v.push(serde_json::json!({"name": name, "bytes": m.len(), "path": format!("/files/{name}")}));
            } else if m.is_dir() && name.ends_with(".results") {
                let mut files: Vec<String> = std::fs::read_dir(e.path())?
                    .filter_map(|f| f.ok())
                    .map(|f| f.file_name().to_string_lossy().into_owned())
                    .filter(|f| checked(f).is_ok())
                    .collect();
                files.sort();
                let paths: Vec<String> = files.iter().map(|f| format!("/files/{name}/{f}")).collect();
                v.push(serde_json::json!({"name": name, "files": paths}));
            }
        }
        v.sort_by(|a, b| a["name"].as_str().cmp(&b["name"].as_str()));
        Ok(v)
    })
    .await;
    match listed {
        Ok(Ok(v)) => json(StatusCode::OK, serde_json::Value::Array(v).to_string()),
        Ok(Err(e)) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            &format!("{}: {e}", s.data_dir.display()),
        ),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, &e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_in_the_data_directory_or_a_results_directory_pass() {
        assert_eq!(checked("a-1.mcap").unwrap(), ["a-1.mcap"]);
        assert_eq!(
            checked("a-1.results/report.html").unwrap(),
            ["a-1.results", "report.html"]
        );
        for bad in [
            "",
            "..",
            "../x",
            "a/../../etc/passwd",
            ".hidden",
            "a.results/.x",
            "dir/x.html",
            "a.results/b/c",
            "a%2e%2e",
            "a b",
            "a.results/",
        ] {
            assert!(checked(bad).is_err(), "{bad:?} passed");
        }
    }
}
