//! The HTTP server's accept loop, in place of `axum::serve`, which has no
//! connection limit and no timeouts. Every connection is accepted at once,
//! so the kernel's backlog never fills and an operator's request is never
//! queued behind a flood; past `daemon.http_max_connections` the oldest
//! connection is closed instead. Headers must arrive within
//! `daemon.http_header_timeout_s`, which also closes idle keep-alive
//! connections (hyper restarts that timer before each request). A request
//! whose Host is not this daemon is refused before it reaches a handler
//! (DNS rebinding), and every response carries the anti-framing headers.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderValue, Request, Response, StatusCode, header};
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;
use tower_service::Service;

use crate::daemon::log::log;

/// What the server enforces, from `[daemon]`.
#[derive(Debug, Clone)]
pub struct Limits {
    pub max_connections: usize,
    pub header_timeout: Duration,
    /// Names besides IP literals and `localhost` that Host may carry.
    pub allowed_hosts: Vec<String>,
    /// The bound port: a Host with another port is not for us.
    pub port: u16,
}

type Open = Arc<Mutex<BTreeMap<u64, Arc<Notify>>>>;

/// Serves `app` on `listener` until the task is dropped.
pub async fn serve(listener: TcpListener, app: Router, limits: Limits) {
    let limits = Arc::new(limits);
    let open: Open = Arc::default();
    let mut next_id: u64 = 0;
    let mut accept_errors: u64 = 0;
    loop {
        let stream = match listener.accept().await {
            Ok((stream, _)) => stream,
            Err(e) => {
                accept_errors += 1;
                if accept_errors.is_power_of_two() {
                    log!(
                        "chainrig: HTTP accept: {e} ({accept_errors} times); closing the oldest connections"
                    );
                }
                // Out of descriptors: make room rather than spin.
                evict(&open, 16);
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        };
        let close = Arc::new(Notify::new());
        let id = next_id;
        next_id += 1;
        {
            let mut o = open.lock().expect("connection table");
            while o.len() >= limits.max_connections {
                if let Some((_, c)) = o.pop_first() {
                    c.notify_one();
                }
            }
            o.insert(id, Arc::clone(&close));
        }
        let _ = stream.set_nodelay(true);
        tokio::spawn(connection(
            stream,
            app.clone(),
            Arc::clone(&limits),
            close,
            Arc::clone(&open),
            id,
        ));
    }
}

fn evict(open: &Open, n: usize) {
    let mut o = open.lock().expect("connection table");
    for _ in 0..n {
        match o.pop_first() {
            Some((_, c)) => c.notify_one(),
            None => break,
        }
    }
}

async fn connection(
    stream: TcpStream,
    app: Router,
    limits: Arc<Limits>,
    close: Arc<Notify>,
    open: Open,
    id: u64,
) {
    let l = Arc::clone(&limits);
    let svc = hyper::service::service_fn(move |req: Request<Incoming>| {
        let app = app.clone();
        let l = Arc::clone(&l);
        async move { Ok::<_, Infallible>(handle(app, &l, req).await) }
    });
    let conn = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        .serve_connection(TokioIo::new(stream), svc);
    tokio::pin!(conn);
    tokio::select! {
        _ = conn.as_mut() => {}
        // Evicted: dropping the connection closes the socket.
        () = close.notified() => {}
    }
    open.lock().expect("connection table").remove(&id);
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
        Some(h) if host_is_ours(&h, limits) => Ok(()),
        Some(h) => Err(refuse(
            StatusCode::MISDIRECTED_REQUEST,
            format!(
                "Host `{h}` is not this daemon: expected an IP address, localhost or a name in daemon.allowed_hosts, with port {} (a page that resolved its own name to this machine is refused)",
                limits.port
            ),
        )),
    }
}

/// An IP literal (a rebinding page cannot make the browser send one),
/// `localhost`, or a configured name; with our port or none.
pub fn host_is_ours(host: &str, limits: &Limits) -> bool {
    let (name, port) = if let Some(rest) = host.strip_prefix('[') {
        match rest.split_once(']') {
            Some((v6, tail)) => (v6, tail.strip_prefix(':')),
            None => return false,
        }
    } else {
        match host.rsplit_once(':') {
            Some((n, p)) => (n, Some(p)),
            None => (host, None),
        }
    };
    let port_ok = port.is_none_or(|p| p.parse::<u16>().is_ok_and(|p| p == limits.port));
    let name_ok = name.parse::<IpAddr>().is_ok()
        || name.eq_ignore_ascii_case("localhost")
        || limits
            .allowed_hosts
            .iter()
            .any(|a| a.eq_ignore_ascii_case(name));
    port_ok && name_ok
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            max_connections: 8,
            header_timeout: Duration::from_secs(1),
            allowed_hosts: vec!["rig-pc.lab".into()],
            port: 8080,
        }
    }

    #[test]
    fn only_ip_literals_localhost_and_configured_names_on_our_port_are_ours() {
        let l = limits();
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "10.0.0.5:8080",
            "rig-pc.lab:8080",
            "Rig-PC.lab",
        ] {
            assert!(host_is_ours(ok, &l), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "127.0.0.1.evil.example:8080",
            "localhost:8081",
            "[::1:8080",
            "rig-pc.lab.evil:8080",
            "localhost:http",
        ] {
            assert!(!host_is_ours(bad, &l), "{bad}");
        }
    }
}
