//! One accept policy for every listener (HTTP with its `/stream`, and
//! Foxglove live): a table of the connections held, shared by their
//! threads, under one file-descriptor budget.
//!
//! - Every connection is accepted at once, so the kernel's backlog never
//!   fills and the operator's request is never queued behind a flood.
//!   Past the cap, the oldest anonymous connection of the listener that
//!   holds the most is closed: a flood on one port evicts its own, not the
//!   other port's few.
//! - A connection that shows the bearer token moves to the authorised
//!   slots, which no number of anonymous clients can take: the operator's
//!   dashboard stream and control requests stay.
//! - The cap is also held under `RLIMIT_NOFILE`, less
//!   `daemon.fd_reserve` for the CAN socket, the recorder's files, the
//!   reports and the log; an accept that fails for want of descriptors
//!   (another process's flood on the same limit) makes room and goes on,
//!   so a listener never dies of it.
//! - A client must complete its request headers or handshake within
//!   `daemon.handshake_timeout_s`; one that takes nothing we write for
//!   `daemon.idle_timeout_s` is closed ([`TimedIo`]), and what waits for
//!   it in the kernel is bounded by its send buffer.

use std::collections::BTreeMap;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use serde::Serialize;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;

use crate::daemon::log::log;

/// The kernel's send buffer per connection (it doubles what is asked).
const SEND_BUFFER_BYTES: usize = 128 << 10;

/// Which door a connection came in by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Door {
    Http,
    Foxglove,
}

impl Door {
    fn name(self) -> &'static str {
        match self {
            Door::Http => "HTTP",
            Door::Foxglove => "Foxglove",
        }
    }
}

/// What the config asks, before the descriptor budget.
#[derive(Debug, Clone)]
pub struct PolicyConfig {
    pub max_connections: usize,
    pub authorised_connections: usize,
    pub handshake_timeout: Duration,
    pub idle_timeout: Duration,
    pub fd_reserve: u64,
}

/// The caps in force, for `/status` `connections`.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Caps {
    /// Anonymous connections held at most, all doors together.
    pub anonymous: usize,
    /// Slots kept for clients that showed the token.
    pub authorised: usize,
    /// `RLIMIT_NOFILE` as found at start.
    pub fd_limit: u64,
    /// Descriptors open when the listeners started.
    pub fds_at_start: u64,
}

/// `/status` `connections`: what each door holds now and has had to do.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ConnStats {
    pub caps: Caps,
    pub http_anonymous: usize,
    pub http_authorised: usize,
    pub foxglove_anonymous: usize,
    pub foxglove_authorised: usize,
    /// Closed to make room for a newer one, since the daemon started.
    pub evicted: u64,
    /// Closed for not finishing their handshake or not taking our writes.
    pub timed_out: u64,
    /// Accepts that failed (out of descriptors, say), since the start.
    pub accept_errors: u64,
}

struct Held {
    door: Door,
    authorised: bool,
    close: Arc<Notify>,
}

#[derive(Default)]
struct Inner {
    held: BTreeMap<u64, Held>,
    next_id: u64,
}

/// The shared table; [`Policy::admit`] gives each connection its [`Slot`].
pub struct Policy {
    pub caps: Caps,
    pub handshake_timeout: Duration,
    pub idle_timeout: Duration,
    inner: Mutex<Inner>,
    evicted: AtomicU64,
    timed_out: AtomicU64,
    accept_errors: AtomicU64,
}

/// The number of descriptors this process has open now.
pub fn open_fds() -> u64 {
    std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count() as u64)
}

impl Policy {
    /// The caps from `config`, held under the descriptor limit found now.
    pub fn new(config: &PolicyConfig) -> Arc<Policy> {
        let fd_limit = nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE)
            .map_or(1024, |(soft, _)| soft);
        let fds_at_start = open_fds();
        let budget = fd_limit
            .saturating_sub(fds_at_start)
            .saturating_sub(config.fd_reserve) as usize;
        let total = (config.max_connections + config.authorised_connections).min(budget);
        let authorised = config.authorised_connections.min(total / 2);
        let caps = Caps {
            anonymous: total - authorised,
            authorised,
            fd_limit,
            fds_at_start,
        };
        if total < config.max_connections + config.authorised_connections {
            log!(
                "chainrig: connections capped at {} anonymous and {} authorised: the descriptor limit is {fd_limit} with {fds_at_start} open and daemon.fd_reserve = {} kept back",
                caps.anonymous,
                caps.authorised,
                config.fd_reserve
            );
        }
        Arc::new(Policy {
            caps,
            handshake_timeout: config.handshake_timeout,
            idle_timeout: config.idle_timeout,
            inner: Mutex::new(Inner::default()),
            evicted: AtomicU64::new(0),
            timed_out: AtomicU64::new(0),
            accept_errors: AtomicU64::new(0),
        })
    }

    /// A new connection by `door`: held, anonymous; the oldest anonymous
    /// one of the door holding the most is closed first if the cap is met.
    pub fn admit(self: &Arc<Self>, door: Door) -> Slot {
        let close = Arc::new(Notify::new());
        let mut inner = self.inner.lock().expect("connection table");
        let anonymous = |i: &Inner| i.held.values().filter(|h| !h.authorised).count();
        while anonymous(&inner) >= self.caps.anonymous.max(1) {
            if !evict_one(&mut inner, false) {
                break;
            }
            self.evicted.fetch_add(1, Ordering::Relaxed);
        }
        let id = inner.next_id;
        inner.next_id += 1;
        inner.held.insert(
            id,
            Held {
                door,
                authorised: false,
                close: Arc::clone(&close),
            },
        );
        Slot {
            policy: Arc::clone(self),
            id,
            close,
        }
    }

    /// `slot` showed the token: it moves to the authorised slots (the
    /// oldest authorised one closed if they are all taken).
    pub fn authorise(&self, slot: &Slot) {
        let mut inner = self.inner.lock().expect("connection table");
        if inner.held.get(&slot.id).is_none_or(|h| h.authorised) {
            return;
        }
        let authorised = inner.held.values().filter(|h| h.authorised).count();
        if authorised >= self.caps.authorised.max(1) && evict_one(&mut inner, true) {
            self.evicted.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(h) = inner.held.get_mut(&slot.id) {
            h.authorised = true;
        }
    }

    fn release(&self, id: u64) {
        self.inner
            .lock()
            .expect("connection table")
            .held
            .remove(&id);
    }

    /// Counts a connection closed for its handshake or for not reading.
    pub fn timed_out(&self) {
        self.timed_out.fetch_add(1, Ordering::Relaxed);
    }

    pub fn stats(&self) -> ConnStats {
        let inner = self.inner.lock().expect("connection table");
        let count = |door: Door, authorised: bool| {
            inner
                .held
                .values()
                .filter(|h| h.door == door && h.authorised == authorised)
                .count()
        };
        ConnStats {
            caps: self.caps,
            http_anonymous: count(Door::Http, false),
            http_authorised: count(Door::Http, true),
            foxglove_anonymous: count(Door::Foxglove, false),
            foxglove_authorised: count(Door::Foxglove, true),
            evicted: self.evicted.load(Ordering::Relaxed),
            timed_out: self.timed_out.load(Ordering::Relaxed),
            accept_errors: self.accept_errors.load(Ordering::Relaxed),
        }
    }

    /// The next connection on `listener`, whatever the accept errors: out
    /// of descriptors, the oldest anonymous connections are closed to make
    /// room, and the listener goes on (never spinning).
    pub async fn accept(&self, listener: &TcpListener, door: Door) -> TcpStream {
        loop {
            match listener.accept().await {
                Ok((stream, _)) => {
                    let _ = stream.set_nodelay(true);
                    // What the kernel holds for a client that does not read
                    // is part of its bound too.
                    let _ = nix::sys::socket::setsockopt(
                        &stream,
                        nix::sys::socket::sockopt::SndBuf,
                        &SEND_BUFFER_BYTES,
                    );
                    return stream;
                }
                Err(e) => {
                    let n = self.accept_errors.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_power_of_two() {
                        log!(
                            "chainrig: {} accept: {e} ({n} times); closing the oldest anonymous connections",
                            door.name()
                        );
                    }
                    {
                        let mut inner = self.inner.lock().expect("connection table");
                        for _ in 0..16 {
                            if !evict_one(&mut inner, false) {
                                break;
                            }
                            self.evicted.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            }
        }
    }
}

/// Closes the oldest connection of the kind asked for, from the door that
/// holds the most of that kind. Whether there was one.
fn evict_one(inner: &mut Inner, authorised: bool) -> bool {
    let mut per_door: BTreeMap<Door, usize> = BTreeMap::new();
    for h in inner.held.values().filter(|h| h.authorised == authorised) {
        *per_door.entry(h.door).or_default() += 1;
    }
    let Some((&door, _)) = per_door.iter().max_by_key(|(_, n)| **n) else {
        return false;
    };
    let oldest = inner
        .held
        .iter()
        .find(|(_, h)| h.door == door && h.authorised == authorised)
        .map(|(&id, _)| id);
    match oldest.and_then(|id| inner.held.remove(&id)) {
        Some(h) => {
            h.close.notify_one();
            true
        }
        None => false,
    }
}

/// One connection's place in the table, released when dropped.
pub struct Slot {
    policy: Arc<Policy>,
    id: u64,
    close: Arc<Notify>,
}

impl Slot {
    /// Resolves when the policy closes this connection for a newer one.
    pub async fn evicted(&self) {
        self.close.notified().await;
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.policy.release(self.id);
    }
}

/// A connection whose writes time out: a peer that takes nothing for
/// `idle` (its receive window full, its process stopped) gets a
/// `TimedOut` error, which ends the connection. Reads are not timed here;
/// the handshake and header timeouts cover a silent sender.
pub struct TimedIo<T> {
    inner: T,
    idle: Duration,
    stalled: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl<T> TimedIo<T> {
    pub fn new(inner: T, idle: Duration) -> TimedIo<T> {
        TimedIo {
            inner,
            idle,
            stalled: None,
        }
    }

    /// A write made no progress: its deadline, started at the first such.
    fn poll_stalled(&mut self, cx: &mut Context<'_>) -> Poll<io::Error> {
        let idle = self.idle;
        let sleep = self
            .stalled
            .get_or_insert_with(|| Box::pin(tokio::time::sleep(idle)));
        match sleep.as_mut().poll(cx) {
            Poll::Ready(()) => Poll::Ready({
                io::Error::new(
                    io::ErrorKind::TimedOut,
                    "the client took nothing we wrote for daemon.idle_timeout_s",
                )
            }),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for TimedIo<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for TimedIo<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        match Pin::new(&mut self.inner).poll_write(cx, buf) {
            Poll::Ready(r) => {
                self.stalled = None;
                Poll::Ready(r)
            }
            Poll::Pending => self.poll_stalled(cx).map(Err),
        }
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match Pin::new(&mut self.inner).poll_flush(cx) {
            Poll::Ready(r) => {
                self.stalled = None;
                Poll::Ready(r)
            }
            Poll::Pending => self.poll_stalled(cx).map(Err),
        }
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        match Pin::new(&mut self.inner).poll_write_vectored(cx, bufs) {
            Poll::Ready(r) => {
                self.stalled = None;
                Poll::Ready(r)
            }
            Poll::Pending => self.poll_stalled(cx).map(Err),
        }
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}
