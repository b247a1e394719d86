//! Foxglove live: the daemon serves Foxglove's WebSocket protocol through
//! the official `foxglove` crate and publishes the recording's channels
//! (frames on `/can/<iface>/rx|tx` as ROS 2 `can_msgs/msg/Frame` CDR,
//! `/rig/events`, `/rig/results`, `/rig/signals` as JSON with their
//! schemas), so a layout made for recordings plots the rig live. It runs on
//! a thread and runtime of its own; the control loop only `try_send`s into
//! a bounded queue, and what does not fit is dropped and counted.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use foxglove::{ChannelBuilder, Context, RawChannel, Schema, WebSocketServer};
use tokio::sync::mpsc;

use crate::core::frame::{Direction, Frame};
use crate::daemon::DaemonError;
use crate::io::cdr::{FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT, encode_frame};
use crate::io::mcap::layout::{
    EVENTS_JSON_SCHEMA, EVENTS_SCHEMA_NAME, EVENTS_TOPIC, FRAME_MESSAGE_ENCODING,
    FRAME_SCHEMA_ENCODING, JSON_MESSAGE_ENCODING, JSON_SCHEMA_ENCODING, RESULTS_JSON_SCHEMA,
    RESULTS_SCHEMA_NAME, RESULTS_TOPIC, SIGNALS_JSON_SCHEMA, SIGNALS_SCHEMA_NAME, SIGNALS_TOPIC,
};

/// Room for about a second of frames at 4 kHz before anything is dropped.
const QUEUE: usize = 4096;

enum Msg {
    Frame(Direction, Frame),
    Json(&'static str, u64, Vec<u8>),
}

/// The sending side, held by the control loop.
pub struct FoxgloveLive {
    tx: mpsc::Sender<Msg>,
    dropped: Arc<AtomicU64>,
    pub addr: SocketAddr,
}

impl FoxgloveLive {
    /// Binds `addr` and starts serving; the port is bound when this returns.
    pub fn start(addr: SocketAddr, iface: &str) -> Result<FoxgloveLive, DaemonError> {
        let (tx, mut rx) = mpsc::channel::<Msg>(QUEUE);
        let (bound_tx, bound_rx) = std::sync::mpsc::channel::<Result<SocketAddr, String>>();
        let iface = iface.to_string();
        std::thread::Builder::new()
            .name("chainrig-foxglove".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_io()
                    .enable_time()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = bound_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                rt.block_on(async move {
                    let ctx = Context::new();
                    let channels = match Channels::new(&ctx, &iface) {
                        Ok(c) => c,
                        Err(e) => {
                            let _ = bound_tx.send(Err(e));
                            return;
                        }
                    };
                    let server = WebSocketServer::new()
                        .name("chainrig")
                        .bind(addr.ip().to_string(), addr.port())
                        .context(&ctx)
                        .tokio_runtime(&tokio::runtime::Handle::current())
                        .start()
                        .await;
                    let handle = match server {
                        Ok(h) => h,
                        Err(e) => {
                            let _ = bound_tx.send(Err(e.to_string()));
                            return;
                        }
                    };
                    let _ = bound_tx.send(Ok(SocketAddr::new(addr.ip(), handle.port())));
                    let mut buf = Vec::with_capacity(128);
                    while let Some(m) = rx.recv().await {
                        channels.log(m, &iface, &mut buf);
                    }
                    handle.stop().wait().await;
                });
            })
            .map_err(DaemonError::Runtime)?;
        let bound = bound_rx
            .recv()
            .map_err(|_| "the Foxglove thread ended before binding".to_string())
            .and_then(|r| r)
            .map_err(|message| DaemonError::Foxglove {
                addr: addr.to_string(),
                message,
            })?;
        Ok(FoxgloveLive {
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
            addr: bound,
        })
    }

    fn offer(&self, m: Msg) {
        if self.tx.try_send(m).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn frame(&self, dir: Direction, f: &Frame) {
        self.offer(Msg::Frame(dir, *f));
    }

    pub fn json(&self, topic: &'static str, t_ns: u64, data: Vec<u8>) {
        self.offer(Msg::Json(topic, t_ns, data));
    }

    /// Messages the Foxglove thread could not take in time.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

struct Channels {
    rx: Arc<RawChannel>,
    tx: Arc<RawChannel>,
    json: Vec<(&'static str, Arc<RawChannel>)>,
}

impl Channels {
    fn new(ctx: &Arc<Context>, iface: &str) -> Result<Channels, String> {
        let frames = |dir: &str| {
            ChannelBuilder::new(format!("/can/{iface}/{dir}"))
                .context(ctx)
                .message_encoding(FRAME_MESSAGE_ENCODING)
                .schema(Schema::new(
                    FRAME_SCHEMA_NAME,
                    FRAME_SCHEMA_ENCODING,
                    FRAME_SCHEMA_TEXT.as_bytes(),
                ))
                .build_raw()
                .map_err(|e| e.to_string())
        };
        let mut json = Vec::new();
        for (topic, name, schema) in [
            (EVENTS_TOPIC, EVENTS_SCHEMA_NAME, EVENTS_JSON_SCHEMA),
            (RESULTS_TOPIC, RESULTS_SCHEMA_NAME, RESULTS_JSON_SCHEMA),
            (SIGNALS_TOPIC, SIGNALS_SCHEMA_NAME, SIGNALS_JSON_SCHEMA),
        ] {
            let c = ChannelBuilder::new(topic)
                .context(ctx)
                .message_encoding(JSON_MESSAGE_ENCODING)
                .schema(Schema::new(name, JSON_SCHEMA_ENCODING, schema.as_bytes()))
                .build_raw()
                .map_err(|e| e.to_string())?;
            json.push((topic, c));
        }
        Ok(Channels {
            rx: frames(Direction::Rx.as_str())?,
            tx: frames(Direction::Tx.as_str())?,
            json,
        })
    }

    fn log(&self, m: Msg, iface: &str, buf: &mut Vec<u8>) {
        match m {
            Msg::Frame(dir, f) => {
                let c = if dir == Direction::Rx {
                    &self.rx
                } else {
                    &self.tx
                };
                if c.has_sinks() {
                    buf.clear();
                    encode_frame(&f, iface, buf);
                    c.log_with_meta(
                        buf,
                        foxglove::PartialMetadata {
                            log_time: Some(f.timestamp_ns),
                        },
                    );
                }
            }
            Msg::Json(topic, t_ns, data) => {
                if let Some((_, c)) = self.json.iter().find(|(t, _)| *t == topic) {
                    c.log_with_meta(
                        &data,
                        foxglove::PartialMetadata {
                            log_time: Some(t_ns),
                        },
                    );
                }
            }
        }
    }
}
