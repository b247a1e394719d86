//! Foxglove live: the daemon serves Foxglove's WebSocket protocol and
//! publishes the recording's channels (frames on `/can/<iface>/rx|tx` as
//! ROS 2 `can_msgs/msg/Frame` CDR, `/rig/events`, `/rig/results`,
//! `/rig/signals` as JSON with their schemas), so a layout made for
//! recordings plots the rig live.
//!
//! Behind the same door as HTTP: the one accept policy (`accept`), the
//! Host and Origin checks and the bearer token (`?token=` on the URL).
//! The `foxglove` crate's server binds and accepts by itself, with no
//! connection cap, timeouts, token or Origin check, so the protocol's few
//! messages are written here (`protocol`) and served by `server`.
//!
//! Between plans, when the pipeline makes no signals, `/rig/signals` carries
//! the last raw transducer cycle at housekeeping's 10 Hz (`idle`), so a
//! layout's plots do not stand empty.
//!
//! The control loop's side costs it a push per message, and nothing at all
//! while no client is connected: batches go to the server's thread with a
//! `try_send`, and what does not fit is dropped and counted.

mod feed;
mod idle;
mod protocol;
mod server;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use serde::Serialize;
use tokio::sync::mpsc;

use crate::core::frame::{Direction, Frame};
use crate::core::samples::Sample;
use crate::daemon::accept::Policy;
use crate::daemon::auth::Hosts;
use crate::daemon::error::DaemonError;
use crate::daemon::foxglove::feed::{Msg, Stats};
use crate::daemon::foxglove::idle::IdleSignals;
use crate::io::cdr::{FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT};
use crate::io::mcap::layout::{
    FRAME_MESSAGE_ENCODING, FRAME_SCHEMA_ENCODING, JSON_MESSAGE_ENCODING, JSON_SCHEMA_ENCODING,
    SIGNALS_TOPIC, json_topics,
};

/// Messages handed to the server's thread at once; the loop's 10 Hz
/// housekeeping hands over a partial batch ([`FoxgloveLive::pump`]).
const BATCH: usize = 64;

/// Batches waiting for the server's thread: about a second of a full bus.
const QUEUE: usize = 128;

/// `/status` `foxglove`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FoxgloveStatus {
    pub addr: String,
    pub clients: usize,
    /// Messages the Foxglove thread could not take in time.
    pub dropped: u64,
    /// Messages subscribers lost by not reading fast enough.
    pub client_dropped: u64,
}

/// The sending side, held by the control loop.
pub struct FoxgloveLive {
    tx: mpsc::Sender<Vec<Msg>>,
    batch: Vec<Msg>,
    stats: Arc<Stats>,
    idle: IdleSignals,
    pub addr: SocketAddr,
}

/// The channels, numbered as every client sees them.
fn channels(iface: &str) -> Vec<protocol::Channel> {
    let frames = |id: u32, dir: Direction| protocol::Channel {
        id,
        topic: format!("/can/{iface}/{}", dir.as_str()),
        encoding: FRAME_MESSAGE_ENCODING,
        schema_name: FRAME_SCHEMA_NAME,
        schema: FRAME_SCHEMA_TEXT,
        schema_encoding: FRAME_SCHEMA_ENCODING,
    };
    let json = (3..).zip(json_topics()).map(|(id, t)| protocol::Channel {
        id,
        topic: t.topic.into(),
        encoding: JSON_MESSAGE_ENCODING,
        schema_name: t.schema_name,
        schema: t.schema.as_str(),
        schema_encoding: JSON_SCHEMA_ENCODING,
    });
    [frames(1, Direction::Rx), frames(2, Direction::Tx)]
        .into_iter()
        .chain(json)
        .collect()
}

impl FoxgloveLive {
    /// Binds `addr` and starts serving on a thread and runtime of its own;
    /// the port is bound when this returns.
    pub fn start(
        addr: SocketAddr,
        iface: &str,
        policy: Arc<Policy>,
        allowed_hosts: Vec<String>,
        token: Option<Arc<String>>,
    ) -> Result<FoxgloveLive, DaemonError> {
        let fail = |message: String| DaemonError::Foxglove {
            addr: addr.to_string(),
            message,
        };
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(|e| fail(e.to_string()))?;
        let listener = rt
            .block_on(async {
                let sock = if addr.is_ipv4() {
                    tokio::net::TcpSocket::new_v4()
                } else {
                    tokio::net::TcpSocket::new_v6()
                }?;
                sock.set_reuseaddr(true)?;
                sock.bind(addr)?;
                sock.listen(1024)
            })
            .map_err(|e| fail(e.to_string()))?;
        let bound = listener.local_addr().map_err(|e| fail(e.to_string()))?;
        let (tx, rx) = mpsc::channel::<Vec<Msg>>(QUEUE);
        let stats = Arc::new(Stats::default());
        let ctx = Arc::new(server::Ctx {
            policy,
            hosts: Hosts {
                allowed: allowed_hosts,
                port: bound.port(),
            },
            token,
            channels: channels(iface),
            iface: iface.to_string(),
            stats: Arc::clone(&stats),
            session_id: crate::math::dates::utc_rfc3339(crate::io::can::now_ns()),
        });
        std::thread::Builder::new()
            .name("chainrig-foxglove".into())
            .spawn(move || rt.block_on(server::run(listener, rx, ctx)))
            .map_err(DaemonError::Runtime)?;
        Ok(FoxgloveLive {
            tx,
            batch: Vec::with_capacity(BATCH),
            stats,
            idle: IdleSignals::default(),
            addr: bound,
        })
    }

    fn offer(&mut self, m: Msg) {
        self.batch.push(m);
        if self.batch.len() >= BATCH {
            self.pump();
        }
    }

    /// Whether anything is worth handing over: a client is connected.
    pub fn wanted(&self) -> bool {
        self.stats.clients.load(Ordering::Relaxed) > 0
    }

    pub fn frame(&mut self, dir: Direction, f: &Frame) {
        if self.wanted() {
            self.offer(Msg::Frame(dir, *f));
        }
    }

    pub fn json(&mut self, topic: &'static str, t_ns: u64, data: Vec<u8>) {
        if self.wanted() {
            self.offer(Msg::Json(topic, t_ns, data));
        }
    }

    /// Between plans, the last transducer cycle on `/rig/signals` (the
    /// loop's housekeeping calls this while no plan runs).
    pub fn idle_signal(&mut self, last: Option<&Sample>) {
        if !self.wanted() {
            return;
        }
        if let Some(s) = last
            && let Some(p) = self.idle.point(s)
        {
            let data = serde_json::to_vec(&p).expect("signals serialise");
            self.offer(Msg::Json(SIGNALS_TOPIC, s.t_ns, data));
        }
    }

    /// Hands the partial batch over (the loop's housekeeping).
    pub fn pump(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
        let n = batch.len() as u64;
        if self.tx.try_send(batch).is_err() {
            self.stats.dropped.fetch_add(n, Ordering::Relaxed);
        }
    }

    pub fn status(&self) -> FoxgloveStatus {
        FoxgloveStatus {
            addr: self.addr.to_string(),
            clients: self.stats.clients.load(Ordering::Relaxed),
            dropped: self.stats.dropped.load(Ordering::Relaxed),
            client_dropped: self.stats.client_dropped.load(Ordering::Relaxed),
        }
    }
}
