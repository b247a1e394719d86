//! The HTTP server's accept loop, in place of `axum::serve`, which has no
//! connection limit and no timeouts. Connections are admitted under the
//! daemon's one accept policy (`accept`): accepted at once, the oldest
//! anonymous one closed past the cap, a request that shows the token
//! moving its connection to the authorised slots, headers within
//! `daemon.handshake_timeout_s` (which also closes idle keep-alive
//! connections: hyper restarts that timer before each request), and a
//! client that takes none of a response for `daemon.idle_timeout_s` (a
//! `/stream` nobody reads) closed. A request whose Host is not this daemon
//! is refused before it reaches a handler (DNS rebinding), and every
//! response carries the anti-framing headers.

use std::convert::Infallible;
use std::sync::Arc;

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderValue, Request, Response, StatusCode, header};
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::{TcpListener, TcpStream};
use tower_service::Service;

use crate::daemon::accept::{Door, Policy, Slot, TimedIo};
use crate::daemon::auth::{Hosts, bearer, is_token, query_token};

/// What the HTTP door checks besides the policy.
#[derive(Debug, Clone)]
pub struct Limits {
    pub hosts: Hosts,
    /// The bearer token, to tell an authorised connection.
    pub token: Option<Arc<String>>,
}

/// Serves `app` on `listener` until the task is dropped.
pub async fn serve(listener: TcpListener, app: Router, policy: Arc<Policy>, limits: Limits) {
    let limits = Arc::new(limits);
    loop {
        let stream = policy.accept(&listener, Door::Http).await;
        let slot = Arc::new(policy.admit(Door::Http));
        tokio::spawn(connection(
            stream,
            app.clone(),
            Arc::clone(&limits),
            Arc::clone(&policy),
            slot,
        ));
    }
}

async fn connection(
    stream: TcpStream,
    app: Router,
    limits: Arc<Limits>,
    policy: Arc<Policy>,
    slot: Arc<Slot>,
) {
    let l = Arc::clone(&limits);
    let (p, sl) = (Arc::clone(&policy), Arc::clone(&slot));
    let svc = hyper::service::service_fn(move |req: Request<Incoming>| {
        let app = app.clone();
        let l = Arc::clone(&l);
        if shows_token(&req, l.token.as_deref().map(String::as_str)) {
            p.authorise(&sl);
        }
        async move { Ok::<_, Infallible>(handle(app, &l, req).await) }
    });
    let conn = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(policy.handshake_timeout)
        .serve_connection(TokioIo::new(TimedIo::new(stream, policy.idle_timeout)), svc);
    tokio::pin!(conn);
    tokio::select! {
        r = conn.as_mut() => {
            if r.is_err_and(|e| e.is_timeout() || timed_out(&e)) {
                policy.timed_out();
            }
        }
        // Evicted: dropping the connection closes the socket.
        () = slot.evicted() => {}
    }
}

/// The connection ended on a write that made no progress ([`TimedIo`]).
fn timed_out(e: &hyper::Error) -> bool {
    let mut source: Option<&(dyn std::error::Error + 'static)> = std::error::Error::source(e);
    while let Some(s) = source {
        if let Some(io) = s.downcast_ref::<std::io::Error>() {
            return io.kind() == std::io::ErrorKind::TimedOut;
        }
        source = s.source();
    }
    false
}

/// The request carries the token, as a bearer header or a `token` query.
fn shows_token(req: &Request<Incoming>, token: Option<&str>) -> bool {
    let header = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer);
    is_token(header, token) || is_token(query_token(req.uri().query()).as_deref(), token)
}

async fn handle(mut app: Router, limits: &Limits, req: Request<Incoming>) -> Response<Body> {
    let mut resp = match check_host(&req, limits) {
        Ok(()) => match app.call(req.map(Body::new)).await {
            Ok(r) => r,
            Err(never) => match never {},
        },
        Err(r) => r,
    };
    let h = resp.headers_mut();
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    // The dashboard sets its own, fuller policy.
    h.entry(header::CONTENT_SECURITY_POLICY)
        .or_insert(HeaderValue::from_static(
            "default-src 'none'; frame-ancestors 'none'",
        ));
    resp
}

fn check_host(req: &Request<Incoming>, limits: &Limits) -> Result<(), Response<Body>> {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned)
        .or_else(|| req.uri().authority().map(|a| a.to_string()));
    let refuse = |status: StatusCode, message: String| {
        let body = serde_json::json!({ "error": message }).to_string();
        let mut r = Response::new(Body::from(body));
        *r.status_mut() = status;
        r.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        r
    };
    match host {
        None => Err(refuse(
            StatusCode::BAD_REQUEST,
            "expected a Host header".into(),
        )),
        Some(h) if limits.hosts.host_is_ours(&h) => Ok(()),
        Some(h) => Err(refuse(
            StatusCode::MISDIRECTED_REQUEST,
            format!(
                "Host `{h}` is not this daemon: expected an IP address, localhost or a name in daemon.allowed_hosts, with port {} (a page that resolved its own name to this machine is refused)",
                limits.hosts.port
            ),
        )),
    }
}
