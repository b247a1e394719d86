//! The daemon's recorder: a dedicated thread that owns the (synchronous)
//! MCAP writer, fed through a bounded channel so the acquisition loop never
//! waits on the disk. One file per plan execution. Chunks are closed at
//! least twice a second of wall time, so a crash loses at most about that.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::config::LoadedConfig;
use crate::core::events::TimedEvent;
use crate::core::frame::{Direction, Frame};
use crate::core::sequencer::Output;
use crate::io::mcap::attachments::{RECORDING_METADATA, write_attachments};
use crate::io::mcap::layout::{EVENTS_TOPIC, RESULTS_TOPIC, SIGNALS_TOPIC};
use crate::io::mcap::{RecordError, RecordingWriter, WriteStats, WriterOptions};

/// Wall-clock bound on how long a chunk stays open.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

pub enum RecMsg {
    Open {
        path: PathBuf,
        loaded: Arc<LoadedConfig>,
        t_ns: u64,
        metadata: BTreeMap<String, String>,
    },
    Frame(Direction, Frame),
    Json(&'static str, u64, Vec<u8>),
    Close,
}

/// What the writer thread tells the acquisition loop.
#[derive(Debug)]
pub enum RecNotice {
    Opened(PathBuf),
    Closed(PathBuf, WriteStats),
    /// Writing failed (disk full, permissions): the plan must stop. What was
    /// written up to the last whole chunk stays readable.
    Failed(PathBuf, String),
}

/// The JSON message an output is recorded as, if any.
pub fn json_of(o: &Output) -> Option<(&'static str, u64, Vec<u8>)> {
    let (topic, t, v) = match o {
        Output::Event(t, e) => (
            EVENTS_TOPIC,
            *t,
            serde_json::to_vec(&TimedEvent {
                t_ns: *t,
                event: e.clone(),
            }),
        ),
        Output::Run(t, r) => (RESULTS_TOPIC, *t, serde_json::to_vec(r)),
        Output::Signal(t, s) => (SIGNALS_TOPIC, *t, serde_json::to_vec(s)),
        _ => return None,
    };
    Some((topic, t, v.expect("events, results and signals serialise")))
}

pub struct Recorder {
    tx: Option<SyncSender<RecMsg>>,
    handle: Option<JoinHandle<()>>,
    /// Messages that found the channel full and had to wait.
    pub backpressure: u64,
}

impl Recorder {
    /// `notify` is called from the writer thread.
    pub fn spawn(
        iface: String,
        capacity: usize,
        opts: WriterOptions,
        notify: impl Fn(RecNotice) + Send + 'static,
    ) -> Recorder {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity);
        let handle = std::thread::Builder::new()
            .name("chainrig-recorder".into())
            .spawn(move || writer_thread(rx, iface, opts, notify))
            .expect("spawning the recorder thread");
        Recorder {
            tx: Some(tx),
            handle: Some(handle),
            backpressure: 0,
        }
    }

    pub fn send(&mut self, msg: RecMsg) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(msg) {
            Ok(()) => {}
            Err(TrySendError::Full(msg)) => {
                // The disk is slower than the bus for a moment: wait rather
                // than lose a frame; the kernel's socket buffer holds the bus.
                self.backpressure += 1;
                let _ = tx.send(msg);
            }
            Err(TrySendError::Disconnected(_)) => {}
        }
    }

    /// Finishes any open file and waits for the thread.
    pub fn shutdown(mut self) {
        self.tx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn writer_thread(
    rx: Receiver<RecMsg>,
    iface: String,
    opts: WriterOptions,
    notify: impl Fn(RecNotice),
) {
    let mut open: Option<(RecordingWriter, PathBuf)> = None;
    let mut last_flush = Instant::now();
    let fail = |open: &mut Option<(RecordingWriter, PathBuf)>, e: RecordError| {
        if let Some((w, path)) = open.take() {
            // Dropping finishes what it can; a full disk may refuse even that,
            // and the chunks already written stay readable.
            drop(w);
            notify(RecNotice::Failed(path, e.to_string()));
        }
    };
    loop {
        let msg = rx.recv_timeout(FLUSH_EVERY / 4);
        match msg {
            Ok(RecMsg::Open {
                path,
                loaded,
                t_ns,
                metadata,
            }) => {
                if let Some((w, p)) = open.take() {
                    let _ = w.finish();
                    notify(RecNotice::Failed(p, "superseded by a new plan".into()));
                }
                let created = RecordingWriter::create(&path, opts.clone()).and_then(|mut w| {
                    write_attachments(&mut w, &loaded, t_ns)?;
                    w.write_metadata(RECORDING_METADATA, metadata)?;
                    Ok(w)
                });
                match created {
                    Ok(w) => {
                        notify(RecNotice::Opened(path.clone()));
                        open = Some((w, path));
                    }
                    Err(e) => notify(RecNotice::Failed(path, e.to_string())),
                }
                last_flush = Instant::now();
            }
            Ok(RecMsg::Frame(dir, f)) => {
                if let Some((w, _)) = &mut open
                    && let Err(e) = w.write_frame(&iface, dir, &f)
                {
                    fail(&mut open, e);
                }
            }
            Ok(RecMsg::Json(topic, t, data)) => {
                if let Some((w, _)) = &mut open
                    && let Err(e) = w.write_json(topic, t, &data)
                {
                    fail(&mut open, e);
                }
            }
            Ok(RecMsg::Close) => {
                if let Some((w, path)) = open.take() {
                    match w.finish() {
                        Ok(stats) => notify(RecNotice::Closed(path, stats)),
                        Err(e) => notify(RecNotice::Failed(path, e.to_string())),
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                if let Some((w, path)) = open.take() {
                    match w.finish() {
                        Ok(stats) => notify(RecNotice::Closed(path, stats)),
                        Err(e) => notify(RecNotice::Failed(path, e.to_string())),
                    }
                }
                return;
            }
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            last_flush = Instant::now();
            if let Some((w, _)) = &mut open
                && let Err(e) = w.flush_chunk()
            {
                fail(&mut open, e);
            }
        }
    }
}
