//! The daemon's HTTP API: read-only views for anyone who can reach the
//! port (bound to 127.0.0.1 by default), control only with the bearer token.
//! Handlers never touch the sequencer: they read the snapshot the loop
//! refreshes, and send commands to the loop over a channel.

use std::sync::{Arc, Mutex};

use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, get, post};
use tokio::sync::{mpsc, oneshot};

use crate::daemon::api::{ApiCommand, ApiRequest, Shared};
use crate::daemon::files::FeedState;
use crate::daemon::live::StreamMsg;
use crate::daemon::respond::{error, json};

pub const DASHBOARD_HTML: &str = include_str!("dashboard.html");

#[derive(Clone)]
pub struct AppState {
    pub shared: Arc<Mutex<Shared>>,
    pub api: mpsc::Sender<ApiRequest>,
    pub token: Option<Arc<String>>,
    /// `/stream` subscribes here; the loop publishes.
    pub stream: tokio::sync::broadcast::Sender<StreamMsg>,
    /// What `/files/` serves, read-only.
    pub data_dir: Arc<std::path::PathBuf>,
}

pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(dashboard))
        .route("/status", get(status))
        .route("/results", get(results))
        .route("/metrics", get(metrics))
        .route("/stream", get(crate::daemon::files::stream))
        .route("/files/", get(crate::daemon::files::index))
        .route("/files/{*path}", get(crate::daemon::files::file))
        .route("/plan/start", control_route(ApiCommand::Start))
        .route(
            "/plan/calibration/start",
            control_route(ApiCommand::StartCalibration),
        )
        .route("/plan/pause", control_route(ApiCommand::Pause))
        .route("/plan/resume", control_route(ApiCommand::Resume))
        .route("/plan/abort", control_route(ApiCommand::Abort))
        .route("/prompt/confirm", control_route(ApiCommand::Confirm))
        .with_state(state)
}

impl axum::extract::FromRef<AppState> for FeedState {
    fn from_ref(s: &AppState) -> FeedState {
        FeedState {
            shared: Arc::clone(&s.shared),
            stream: s.stream.clone(),
            data_dir: Arc::clone(&s.data_dir),
        }
    }
}

async fn dashboard() -> Response {
    (
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/html; charset=utf-8"),
            ),
            (
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_str(dashboard_csp()).expect("CSP is ASCII"),
            ),
        ],
        DASHBOARD_HTML,
    )
        .into_response()
}

/// The dashboard's Content-Security-Policy: its one inline script and one
/// inline style by hash, fetches to this origin only, never framed.
pub fn dashboard_csp() -> &'static str {
    static CSP: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    CSP.get_or_init(|| {
        let hash = |open: &str, close: &str| {
            use base64::Engine as _;
            use sha2::Digest as _;
            let start = DASHBOARD_HTML.find(open).expect("dashboard has it") + open.len();
            let len = DASHBOARD_HTML[start..].find(close).expect("closed");
            let digest = sha2::Sha256::digest(&DASHBOARD_HTML.as_bytes()[start..start + len]);
            format!(
                "'sha256-{}'",
                base64::engine::general_purpose::STANDARD.encode(digest)
            )
        };
        format!(
            "default-src 'none'; script-src {}; style-src {}; connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
            hash("<script>", "</script>"),
            hash("<style>", "</style>")
        )
    })
}

async fn status(State(s): State<AppState>) -> Response {
    let body = Arc::clone(&s.shared.lock().expect("shared state").status_json);
    json(StatusCode::OK, body.to_string())
}

async fn results(State(s): State<AppState>) -> Response {
    let body = Arc::clone(&s.shared.lock().expect("shared state").results_json);
    if body.is_empty() {
        return error(StatusCode::NOT_FOUND, "no plan has run yet");
    }
    json(StatusCode::OK, body.to_string())
}

async fn metrics(State(s): State<AppState>) -> Response {
    let body = Arc::clone(&s.shared.lock().expect("shared state").metrics).to_string();
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4"),
        )],
        body,
    )
        .into_response()
}

fn authorised(s: &AppState, headers: &HeaderMap) -> Result<(), Response> {
    let refuse = |message: &str| {
        let mut r = error(StatusCode::UNAUTHORIZED, message);
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            HeaderValue::from_static("Bearer realm=\"chainrig\""),
        );
        r
    };
    let Some(token) = &s.token else {
        return Err(refuse(
            "no token is configured (daemon.token_file): control is disabled",
        ));
    };
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(crate::daemon::auth::bearer);
    match given {
        Some(g) if crate::daemon::auth::same(g.as_bytes(), token.as_bytes()) => Ok(()),
        Some(_) => Err(refuse("wrong token")),
        None => Err(refuse("expected an Authorization: Bearer <token> header")),
    }
}

async fn control(s: AppState, headers: HeaderMap, command: ApiCommand) -> Response {
    if let Err(r) = authorised(&s, &headers) {
        return r;
    }
    let (reply, rx) = oneshot::channel();
    if s.api.send(ApiRequest { command, reply }).await.is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the daemon is shutting down",
        );
    }
    match rx.await {
        Ok(Ok(state)) => json(
            StatusCode::OK,
            serde_json::json!({ "ok": true, "state": state }).to_string(),
        ),
        Ok(Err(message)) => error(StatusCode::CONFLICT, &message),
        Err(_) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the daemon is shutting down",
        ),
    }
}

/// A POST endpoint that sends `command` to the control loop, token first.
fn control_route(command: ApiCommand) -> MethodRouter<AppState> {
    post(move |State(s): State<AppState>, h: HeaderMap| control(s, h, command))
}
