//! The Foxglove live server on its own thread: connections admitted under
//! the daemon's accept policy, a handshake that checks Host, Origin, the
//! token and the subprotocol within `daemon.handshake_timeout_s`, and one
//! session per client. What the loop hands over is encoded once and put
//! into one broadcast ring, a batch per element (so a message wakes each
//! session once per batch, not once per message). Each session reads the
//! ring without ever waiting on its client: a message for a client whose
//! buffer is full (its socket's, and `WRITE_BUFFER` of ours) is dropped
//! and counted, so a client that does not read costs a fixed buffer and a
//! look per message; it is told what it lost in a status message, and
//! closed once it has taken nothing we wrote for `daemon.idle_timeout_s`.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll, Waker};

use futures_util::{SinkExt, StreamExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, mpsc};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::{Bytes, Message};

use crate::core::frame::Direction;
use crate::daemon::accept::{Door, Policy, Slot, TimedIo};
use crate::daemon::auth::{Hosts, is_token, query_token};
use crate::daemon::foxglove::feed::{Msg, Stats};
use crate::daemon::foxglove::protocol::{
    self, Channel, ClientMessage, choose_subprotocol, message_data,
};
use crate::io::cdr::encode_frame;

/// Batches the ring holds (of up to 64 messages): about a second of a full
/// bus. A session further behind than this loses the oldest.
const RING: usize = 128;

/// What may wait for a client in our buffer beyond its socket's before its
/// messages are dropped (tungstenite's write buffer: it writes out past
/// this, and takes no more once the socket is full).
const WRITE_BUFFER: usize = 128 << 10;

/// One message as every client gets it, encoded once.
#[derive(Debug)]
struct Published {
    channel: u32,
    log_time_ns: u64,
    payload: Bytes,
}

/// What the sessions share.
pub(super) struct Ctx {
    pub policy: Arc<Policy>,
    pub hosts: Hosts,
    pub token: Option<Arc<String>>,
    pub channels: Vec<Channel>,
    pub iface: String,
    pub stats: Arc<Stats>,
    pub session_id: String,
}

impl Ctx {
    fn channel_of(&self, topic: &str) -> Option<u32> {
        self.channels
            .iter()
            .find(|c| c.topic == topic)
            .map(|c| c.id)
    }
}

/// Serves `listener` and publishes what comes over `rx`, until `rx` closes.
pub(super) async fn run(listener: TcpListener, mut rx: mpsc::Receiver<Vec<Msg>>, ctx: Arc<Ctx>) {
    let (ring, _) = broadcast::channel::<Arc<Vec<Published>>>(RING);
    let accept = {
        let (ring, ctx) = (ring.clone(), Arc::clone(&ctx));
        tokio::spawn(async move {
            loop {
                let stream = ctx.policy.accept(&listener, Door::Foxglove).await;
                let slot = ctx.policy.admit(Door::Foxglove);
                tokio::spawn(session(stream, slot, Arc::clone(&ctx), ring.clone()));
            }
        })
    };
    let (rx_channel, tx_channel) = (
        ctx.channel_of(&format!("/can/{}/rx", ctx.iface)),
        ctx.channel_of(&format!("/can/{}/tx", ctx.iface)),
    );
    let mut buf = Vec::with_capacity(64);
    while let Some(batch) = rx.recv().await {
        if ring.receiver_count() == 0 {
            continue;
        }
        let mut encoded = Vec::with_capacity(batch.len());
        for m in batch {
            let published = match m {
                Msg::Frame(dir, f) => {
                    let channel = match dir {
                        Direction::Rx => rx_channel,
                        Direction::Tx => tx_channel,
                    };
                    buf.clear();
                    encode_frame(&f, &ctx.iface, &mut buf);
                    channel.map(|channel| Published {
                        channel,
                        log_time_ns: f.timestamp_ns,
                        payload: Bytes::copy_from_slice(&buf),
                    })
                }
                Msg::Json(topic, t_ns, data) => ctx.channel_of(topic).map(|channel| Published {
                    channel,
                    log_time_ns: t_ns,
                    payload: Bytes::from(data),
                }),
            };
            encoded.extend(published);
        }
        let _ = ring.send(Arc::new(encoded));
    }
    accept.abort();
}

/// The handshake's checks, in the order a client would want to hear them.
fn check(req: &Request, ctx: &Ctx) -> Result<Option<&'static str>, (StatusCode, String)> {
    let header = |name: &str| req.headers().get(name).and_then(|v| v.to_str().ok());
    if let Some(host) = header("host")
        && !ctx.hosts.host_is_ours(host)
    {
        return Err((
            StatusCode::MISDIRECTED_REQUEST,
            format!(
                "Host `{host}` is not this daemon: expected an IP address, localhost or a name in daemon.allowed_hosts, with port {}",
                ctx.hosts.port
            ),
        ));
    }
    if let Some(origin) = header("origin")
        && !ctx.hosts.origin_is_ours(origin)
    {
        return Err((
            StatusCode::FORBIDDEN,
            format!(
                "Origin `{origin}` is not this daemon's: a page is let in only from an IP address, localhost or a name in daemon.allowed_hosts"
            ),
        ));
    }
    if let Some(token) = &ctx.token
        && !is_token(query_token(req.uri().query()).as_deref(), Some(token))
    {
        return Err((
            StatusCode::UNAUTHORIZED,
            "expected the daemon's token as ws://HOST:PORT/?token=TOKEN (the dashboard shows the address to copy)".into(),
        ));
    }
    let offered = req
        .headers()
        .get_all("sec-websocket-protocol")
        .iter()
        .filter_map(|v| v.to_str().ok());
    match choose_subprotocol(offered) {
        Some(p) => Ok(Some(p)),
        None => Err((
            StatusCode::BAD_REQUEST,
            format!(
                "expected Sec-WebSocket-Protocol {}",
                protocol::SUBPROTOCOLS.join(" or ")
            ),
        )),
    }
}

fn refuse(status: StatusCode, message: String) -> ErrorResponse {
    let mut r = ErrorResponse::new(Some(message));
    *r.status_mut() = status;
    r
}

/// Counts a session among the connected clients while it lives.
struct Connected(Arc<Stats>);

impl Drop for Connected {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Whether `tx` takes a message now, without waiting.
fn ready<S: futures_util::Sink<Message> + Unpin>(tx: &mut S) -> Result<bool, S::Error> {
    match tx.poll_ready_unpin(&mut Context::from_waker(Waker::noop())) {
        Poll::Ready(Ok(())) => Ok(true),
        Poll::Ready(Err(e)) => Err(e),
        Poll::Pending => Ok(false),
    }
}

async fn session(
    stream: TcpStream,
    slot: Slot,
    ctx: Arc<Ctx>,
    ring: broadcast::Sender<Arc<Vec<Published>>>,
) {
    let io = TimedIo::new(stream, ctx.policy.idle_timeout);
    let mut config = WebSocketConfig::default();
    // Bounded per client: what a client may send us, and what may wait
    // for it in our write buffer beyond the kernel's.
    config.max_message_size = Some(64 << 10);
    config.max_frame_size = Some(64 << 10);
    config.write_buffer_size = WRITE_BUFFER;
    config.max_write_buffer_size = 2 * WRITE_BUFFER + (64 << 10);
    let callback = |req: &Request, mut resp: Response| match check(req, &ctx) {
        Ok(Some(p)) => {
            resp.headers_mut()
                .insert("sec-websocket-protocol", HeaderValue::from_static(p));
            Ok(resp)
        }
        Ok(None) => Ok(resp),
        Err((status, message)) => Err(refuse(status, message)),
    };
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(io, callback, Some(config));
    let mut ws = tokio::select! {
        r = tokio::time::timeout(ctx.policy.handshake_timeout, handshake) => match r {
            Ok(Ok(ws)) => ws,
            Ok(Err(_)) => return,
            Err(_) => {
                ctx.policy.timed_out();
                return;
            }
        },
        () = slot.evicted() => return,
    };
    if ctx.token.is_some() {
        ctx.policy.authorise(&slot);
    }
    ctx.stats.clients.fetch_add(1, Ordering::Relaxed);
    let _connected = Connected(Arc::clone(&ctx.stats));
    let mut rx = ring.subscribe();
    let hello = [
        protocol::server_info("chainrig", &ctx.session_id),
        protocol::advertise(&ctx.channels),
    ];
    for t in hello {
        if ws.feed(Message::text(t)).await.is_err() {
            return;
        }
    }
    if ws.flush().await.is_err() {
        return;
    }
    let mut timed_out = false;
    let (mut tx, mut from_client) = ws.split();
    // (channel, subscription) pairs this client asked for.
    let mut subs: Vec<(u32, u32)> = Vec::new();
    let (mut lost, mut lost_told) = (0u64, 0u64);
    let mut flushing = false;
    let lose = |n: u64, lost: &mut u64| {
        *lost += n;
        ctx.stats.client_dropped.fetch_add(n, Ordering::Relaxed);
    };
    loop {
        tokio::select! {
            biased;
            () = slot.evicted() => break,
            r = tx.flush(), if flushing => {
                if let Err(e) = r {
                    timed_out = is_timeout(&e);
                    break;
                }
                flushing = false;
            }
            m = from_client.next() => match m {
                Some(Ok(Message::Text(t))) => {
                    let reply = match protocol::parse_client(&t) {
                        Ok(ClientMessage::Subscribe { subscriptions }) => {
                            for s in subscriptions {
                                if ctx.channels.iter().any(|c| c.id == s.channel_id) {
                                    subs.retain(|&(_, id)| id != s.id);
                                    subs.push((s.channel_id, s.id));
                                }
                            }
                            None
                        }
                        Ok(ClientMessage::Unsubscribe { subscription_ids }) => {
                            subs.retain(|(_, id)| !subscription_ids.contains(id));
                            None
                        }
                        Err(e) => Some(protocol::status(2, &e)),
                    };
                    if let Some(r) = reply {
                        if tx.feed(Message::text(r)).await.is_err() {
                            break;
                        }
                        flushing = true;
                    }
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                // Pings are answered by the library on the next write.
                Some(Ok(_)) => flushing = true,
            },
            r = rx.recv() => {
                let batch = match r {
                    Ok(b) => b,
                    Err(broadcast::error::RecvError::Lagged(k)) => {
                        // Whole batches the ring overwrote: about 64 each.
                        lose(k * 64, &mut lost);
                        continue;
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                };
                let mut failed = false;
                for p in batch.iter() {
                    let Some(&(_, sub)) = subs.iter().find(|(c, _)| *c == p.channel) else {
                        continue;
                    };
                    match ready(&mut tx) {
                        Ok(true) => {
                            let data = message_data(sub, p.log_time_ns, &p.payload);
                            if tx.start_send_unpin(Message::binary(data)).is_err() {
                                failed = true;
                                break;
                            }
                            flushing = true;
                        }
                        Ok(false) => lose(1, &mut lost),
                        Err(_) => {
                            failed = true;
                            break;
                        }
                    }
                }
                if failed {
                    break;
                }
                // Told at most once per thousand lost, so that telling
                // cannot itself become the flood.
                if lost >= lost_told + 1000 && matches!(ready(&mut tx), Ok(true)) {
                    lost_told = lost;
                    let m = format!("this client fell behind and lost {lost} messages so far");
                    if tx.start_send_unpin(Message::text(protocol::status(1, &m))).is_err() {
                        break;
                    }
                }
            }
        }
    }
    if timed_out {
        ctx.policy.timed_out();
    }
}

/// A write that made no progress for `daemon.idle_timeout_s` ([`TimedIo`]).
fn is_timeout(e: &tokio_tungstenite::tungstenite::Error) -> bool {
    matches!(e, tokio_tungstenite::tungstenite::Error::Io(io) if io.kind() == std::io::ErrorKind::TimedOut)
}
