//! The daemon's recorder: a dedicated thread that owns the (synchronous)
//! MCAP writer, fed through a bounded channel, in batches, so the
//! acquisition loop never waits on the disk. One file per plan execution. Chunks are closed at
//! least twice a second of wall time, so a crash loses at most about that.
//!
//! Back-pressure never blocks the caller. When the disk falls behind,
//! `/rig/signals` (the 10 Hz live view, recomputable from the frames) is
//! dropped first and counted; frames, events and results wait in an
//! overflow queue in memory. The caller watches [`Recorder::stalled_for`]
//! and stops the plan safely when the disk has taken nothing for too long.
//! Only past the overflow's bound is anything else dropped, and then it is
//! counted, reported, and written into the recording's metadata.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::LoadedConfig;
use crate::core::campaign::CampaignReport;
use crate::core::events::TimedEvent;
use crate::core::frame::{Direction, Frame};
use crate::core::sequencer::Output;
use crate::io::mcap::attachments::{RECORDING_METADATA, write_attachments};
use crate::io::mcap::layout::{EVENTS_TOPIC, RESULTS_TOPIC, SIGNALS_TOPIC};
use crate::io::mcap::{RecordError, RecordingWriter, WriteStats, WriterOptions};

/// Wall-clock bound on how long a chunk stays open.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// How long the writer sleeps when the channel is empty. It sleeps rather
/// than block on the channel: a receiver blocked there turns each send into
/// a futex wake-up, which at a full bus is one per frame (perf of
/// `benches/daemon_path`: the wake-ups were the recorder's largest cost
/// after zstd itself). 50 ms of frames (some 400 at a full bus) wait in the
/// channel instead, far inside its capacity and the 500 ms flush.
/// `benches/daemon_path` at the rig's pace, share of a core: blocking cost
/// the most, each longer poll less, and with zstd at level 1 the bench could
/// not tell 50 ms from 20 ms (figures: benches/README.md).
const IDLE_POLL: Duration = Duration::from_millis(50);

/// Empty polls in a row after which the writer blocks on the channel
/// again (100 ms of nothing to record: no plan is running), so an idle rig
/// PC does not wake 20 times a second for nothing. The first message after
/// that costs one wake-up, and polling resumes.
const IDLE_POLLS_BEFORE_BLOCKING: u32 = 2;

/// Messages between the writer's clock reads (flush deadline, progress
/// stamp), besides one at every idle poll.
const CLOCK_EVERY: u32 = 64;

/// Frames and JSON messages handed over together. One `try_send` per
/// message was the acquisition loop's largest cost after the pipeline
/// (perf of `benches/daemon_path`: the channel's `start_send`, `try_send`
/// and our `send`/`pump`), and the writer only looks every `IDLE_POLL`
/// anyway. Batched, the loop's own CPU per frame fell (flat-out passes,
/// interleaved, `RUSAGE_THREAD`; figures: benches/README.md). At a full bus
/// a batch fills in some 8 ms; the loop's 10 Hz housekeeping (`pump`) hands
/// over a partial one, and Open, Close and Results go at once, with what
/// precedes them.
const BATCH: usize = 64;

/// The recording's metadata record of what the recorder had to drop.
pub const RECORDER_METADATA: &str = "chainrig.recorder";

/// Messages held in memory beyond the channel while the disk is behind:
/// about four minutes of a full reference-rig bus, some 100 MB.
pub const OVERFLOW_MAX: usize = 1 << 20;

/// What the control loop hands the writer thread, in order.
pub enum RecMsg {
    /// Start a recording: create the file, attach the config's files, write the
    /// producer's metadata.
    Open {
        /// Where the recording goes.
        path: PathBuf,
        /// The config whose files are attached.
        loaded: Arc<LoadedConfig>,
        /// The plan's start, ns on the frames' clock: the attachments' log time.
        t_ns: u64,
        /// The producer's metadata record (program, command line).
        metadata: BTreeMap<String, String>,
    },
    /// A frame to record on `/can/<iface>/rx` or `/tx`.
    Frame(Direction, Frame),
    /// A JSON message: (topic, log time ns, bytes).
    Json(&'static str, u64, Vec<u8>),
    /// Finish the file; what had to be dropped goes into its metadata.
    Close(Drops),
    /// After the file is closed: the plan's results directory.
    Results(PathBuf, Box<CampaignReport>),
}

impl RecMsg {
    /// Only the live signals may go: a replay recomputes them from the frames.
    fn droppable(&self) -> bool {
        matches!(self, RecMsg::Json(topic, ..) if *topic == SIGNALS_TOPIC)
    }

    /// Frames and JSON wait for a full batch; the rest is handed over at once.
    fn batched(&self) -> bool {
        matches!(self, RecMsg::Frame(..) | RecMsg::Json(..))
    }
}

/// What the recorder had to drop from one recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Drops {
    /// `/rig/signals` messages, dropped first when the disk falls behind.
    pub signals: u64,
    /// Anything else (frames, events, results): only past the overflow bound.
    pub messages: u64,
}

/// What the writer thread tells the acquisition loop.
#[derive(Debug)]
pub enum RecNotice {
    /// The recording was created.
    Opened(PathBuf),
    /// The recording was finished, with what was written.
    Closed(PathBuf, WriteStats),
    /// Writing failed (disk full, permissions): the plan must stop. What was
    /// written up to the last whole chunk stays readable.
    Failed(PathBuf, String),
    /// The plan's results files were written: (directory, runs).
    ResultsWritten(PathBuf, usize),
    /// The plan's results files could not be written: (directory, error).
    ResultsFailed(PathBuf, String),
    /// From the report thread, through the same channel.
    Report(crate::daemon::reports::ReportNotice),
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

/// The recorder's state for `/status` and `/metrics`.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RecorderStats {
    /// Messages handed over and not yet taken by the writer.
    pub queued: u64,
    /// Of those, waiting in memory beyond the channel.
    pub overflow: u64,
    /// Since the daemon started.
    pub signals_dropped: u64,
    /// Frames, events and results dropped since the daemon started (past the overflow bound).
    pub messages_dropped: u64,
    /// How long the writer has been stuck on one message while others wait.
    pub stalled_ms: u64,
}

/// Written by the writer thread, read by the loop: progress, lock-free.
#[derive(Default)]
struct Progress {
    taken: AtomicU64,
    /// Wall time (ns since `epoch`) the writer last finished a message.
    last_done_ns: AtomicU64,
}

/// What the writer thread tells the loop with, shared by every thread
/// the recorder starts.
type Notify = Arc<dyn Fn(RecNotice) + Send + Sync>;

/// The recorder: a writer thread behind a bounded channel that never
/// blocks the control loop; signals are dropped first when the disk falls behind.
pub struct Recorder {
    iface: String,
    opts: WriterOptions,
    notify: Notify,
    tx: Option<SyncSender<Vec<RecMsg>>>,
    handle: Option<JoinHandle<()>>,
    /// In messages.
    capacity: u64,
    sent: u64,
    /// The batch being filled, not yet handed over.
    batch: Vec<RecMsg>,
    /// Batches waiting beyond the channel, in order, after the channel's
    /// and before `batch`; `overflowed` messages in all. Kept as batches so
    /// that a try against a full channel moves none.
    overflow: VecDeque<Vec<RecMsg>>,
    overflowed: usize,
    progress: Arc<Progress>,
    epoch: Instant,
    /// An Open was sent and no Close after it.
    open: bool,
    /// For the recording open now (reset at each Open).
    drops: Drops,
    total: Drops,
}

impl Recorder {
    /// `notify` is called from the writer thread.
    pub fn spawn(
        iface: String,
        capacity: usize,
        opts: WriterOptions,
        notify: impl Fn(RecNotice) + Send + Sync + 'static,
    ) -> Recorder {
        let notify: Notify = Arc::new(notify);
        let (tx, handle, progress, epoch) = Self::start(&iface, capacity, &opts, &notify);
        Recorder {
            iface,
            opts,
            notify,
            tx: Some(tx),
            handle: Some(handle),
            capacity: capacity as u64,
            sent: 0,
            batch: Vec::with_capacity(BATCH),
            overflow: VecDeque::new(),
            overflowed: 0,
            open: false,
            progress,
            epoch,
            drops: Drops::default(),
            total: Drops::default(),
        }
    }

    /// A writer thread behind a channel of `capacity` messages (in batches).
    fn start(
        iface: &str,
        capacity: usize,
        opts: &WriterOptions,
        notify: &Notify,
    ) -> (
        SyncSender<Vec<RecMsg>>,
        JoinHandle<()>,
        Arc<Progress>,
        Instant,
    ) {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.div_ceil(BATCH));
        let progress = Arc::new(Progress::default());
        let epoch = Instant::now();
        let p = Arc::clone(&progress);
        let (iface, opts, notify) = (iface.to_string(), opts.clone(), Arc::clone(notify));
        let handle = std::thread::Builder::new()
            .name("chainrig-recorder".into())
            .spawn(move || writer_thread(rx, iface, opts, move |n| notify(n), &p, epoch))
            .expect("spawning the recorder thread");
        (tx, handle, progress, epoch)
    }

    /// The writer thread ended without being asked to (it panicked): why,
    /// once. What it had written up to its last whole chunk stays readable;
    /// what waited for it is gone.
    pub fn died(&mut self) -> Option<String> {
        if self.tx.is_none() || !self.handle.as_ref().is_some_and(JoinHandle::is_finished) {
            return None;
        }
        let why = match self.handle.take().map(JoinHandle::join) {
            Some(Err(payload)) => payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".into()),
            _ => "it ended by itself".into(),
        };
        Some(why)
    }

    /// A new writer thread after [`died`](Self::died): an empty channel,
    /// nothing open, the totals kept.
    pub fn restart(&mut self) {
        let capacity = self.capacity as usize;
        let (tx, handle, progress, epoch) =
            Self::start(&self.iface, capacity, &self.opts, &self.notify);
        let lost = self.waiting();
        self.total.messages += lost;
        self.tx = Some(tx);
        self.handle = Some(handle);
        self.progress = progress;
        self.epoch = epoch;
        self.sent = 0;
        self.batch.clear();
        self.overflow.clear();
        self.overflowed = 0;
        self.open = false;
    }

    /// Handed over and not yet taken by the writer.
    fn queued(&self) -> u64 {
        self.sent - self.progress.taken.load(Ordering::Acquire)
    }

    /// Not yet written: handed over, waiting beyond the channel, or in the
    /// batch being filled.
    fn waiting(&self) -> u64 {
        self.queued() + self.overflowed as u64 + self.batch.len() as u64
    }

    /// Hands `msg` to the writer without ever waiting.
    pub fn send(&mut self, msg: RecMsg) {
        if self.tx.is_none() {
            return;
        }
        match msg {
            RecMsg::Open { .. } => {
                self.drops = Drops::default();
                self.open = true;
            }
            RecMsg::Close(_) => self.open = false,
            // No file to put it in: the writer would drop it, and handing
            // it over would only keep `queued` from ever reading 0 between
            // plans (the 50 Hz commands go on).
            RecMsg::Frame(..) | RecMsg::Json(..) if !self.open => return,
            _ => {}
        }
        // Half the channel full: the disk is behind; the live view goes first.
        if msg.droppable() && self.waiting() >= self.capacity / 2 {
            self.drops.signals += 1;
            self.total.signals += 1;
            return;
        }
        let at_once = !msg.batched();
        if self.overflow.is_empty() {
            self.batch.push(msg);
        } else {
            // Behind already: in order, after what waits.
            self.drain_overflow();
            if self.overflow.is_empty() {
                self.batch.push(msg);
            } else {
                self.hold(msg);
            }
        }
        if at_once || self.batch.len() >= BATCH {
            self.hand_over_batch();
        }
    }

    /// The batch into the channel, or behind the overflow if the channel
    /// is full.
    fn hand_over_batch(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
        if !self.overflow.is_empty() {
            self.hold_batch(batch);
            return;
        }
        let n = batch.len() as u64;
        match self.tx.as_ref().map(|tx| tx.try_send(batch)) {
            Some(Ok(())) => self.sent += n,
            Some(Err(TrySendError::Full(batch))) => self.hold_batch(batch),
            Some(Err(TrySendError::Disconnected(_))) | None => {}
        }
    }

    /// A batch behind the overflow: what may be dropped is, what fits is kept.
    fn hold_batch(&mut self, mut batch: Vec<RecMsg>) {
        let before = batch.len();
        batch.retain(|m| !m.droppable());
        let signals = (before - batch.len()) as u64;
        self.drops.signals += signals;
        self.total.signals += signals;
        let room = OVERFLOW_MAX.saturating_sub(self.overflowed);
        if batch.len() > room {
            let lost = (batch.len() - room) as u64;
            batch.truncate(room);
            self.drops.messages += lost;
            self.total.messages += lost;
        }
        if !batch.is_empty() {
            self.overflowed += batch.len();
            self.overflow.push_back(batch);
        }
    }

    fn hold(&mut self, msg: RecMsg) {
        if msg.droppable() {
            self.drops.signals += 1;
            self.total.signals += 1;
        } else if self.overflowed >= OVERFLOW_MAX {
            self.drops.messages += 1;
            self.total.messages += 1;
        } else {
            self.overflowed += 1;
            match self.overflow.back_mut() {
                Some(last) if last.len() < BATCH => last.push(msg),
                _ => self.overflow.push_back(vec![msg]),
            }
        }
    }

    /// Moves what the channel has room for from the overflow, in order.
    fn drain_overflow(&mut self) {
        let Some(tx) = &self.tx else { return };
        while let Some(batch) = self.overflow.pop_front() {
            let n = batch.len();
            match tx.try_send(batch) {
                Ok(()) => {
                    self.sent += n as u64;
                    self.overflowed -= n;
                }
                Err(TrySendError::Full(batch)) => {
                    self.overflow.push_front(batch);
                    return;
                }
                Err(TrySendError::Disconnected(_)) => {
                    self.overflow.clear();
                    self.overflowed = 0;
                    return;
                }
            }
        }
    }

    /// Hands over what waits beyond the channel and the partial batch.
    /// Called by the loop's housekeeping.
    pub fn pump(&mut self) {
        self.drain_overflow();
        self.hand_over_batch();
    }

    /// Messages are waiting and the writer has finished none for this long
    /// (a stalled disk); zero when it keeps up.
    pub fn stalled_for(&self) -> Duration {
        // The batch being filled is not waiting on the disk.
        if self.queued() == 0 && self.overflow.is_empty() {
            return Duration::ZERO;
        }
        let done_ns = self.progress.last_done_ns.load(Ordering::Acquire);
        let now_ns = self.epoch.elapsed().as_nanos() as u64;
        Duration::from_nanos(now_ns.saturating_sub(done_ns))
    }

    /// What the open recording has had dropped so far.
    pub fn drops(&self) -> Drops {
        self.drops
    }

    /// The recorder's state for `/status` and `/metrics`.
    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            queued: self.waiting(),
            overflow: self.overflowed as u64,
            signals_dropped: self.total.signals,
            messages_dropped: self.total.messages,
            stalled_ms: self.stalled_for().as_millis() as u64,
        }
    }

    /// Finishes any open file (after all that is queued) and waits for the thread.
    pub fn shutdown(mut self) {
        self.drain_overflow();
        let rest: Vec<RecMsg> = self
            .overflow
            .drain(..)
            .flatten()
            .chain(self.batch.drain(..))
            .collect();
        if let Some(tx) = self.tx.take()
            && !rest.is_empty()
        {
            let _ = tx.send(rest);
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn writer_thread(
    rx: Receiver<Vec<RecMsg>>,
    iface: String,
    opts: WriterOptions,
    notify: impl Fn(RecNotice),
    progress: &Progress,
    epoch: Instant,
) {
    let mut open: Option<(RecordingWriter, PathBuf)> = None;
    let mut last_flush = Instant::now();
    let fail = |open: &mut Option<(RecordingWriter, PathBuf)>, e: RecordError| {
        if let Some((w, path)) = open.take() {
            // Dropping writes nothing after a failed write (the file's end
            // is unknown); the chunks already written stay readable.
            drop(w);
            notify(RecNotice::Failed(path, e.to_string()));
        }
    };
    let done = || {
        progress
            .last_done_ns
            .store(epoch.elapsed().as_nanos() as u64, Ordering::Release);
    };
    let (mut since_clock, mut idle_polls) = (0, 0);
    let mut batch = Vec::new().into_iter();
    loop {
        let msg = match batch.next() {
            Some(m) => Ok(m),
            None => {
                let got = match rx.try_recv() {
                    Ok(b) => Ok(b),
                    Err(TryRecvError::Empty) if idle_polls >= IDLE_POLLS_BEFORE_BLOCKING => {
                        done();
                        rx.recv_timeout(FLUSH_EVERY / 4)
                    }
                    Err(TryRecvError::Empty) => {
                        // Caught up: stamped before the sleep, so the frames
                        // that arrive during it do not look like a stall.
                        done();
                        std::thread::sleep(IDLE_POLL);
                        rx.try_recv().map_err(|e| match e {
                            TryRecvError::Empty => RecvTimeoutError::Timeout,
                            TryRecvError::Disconnected => RecvTimeoutError::Disconnected,
                        })
                    }
                    Err(TryRecvError::Disconnected) => Err(RecvTimeoutError::Disconnected),
                };
                match got {
                    Ok(b) => {
                        batch = b.into_iter();
                        match batch.next() {
                            Some(m) => Ok(m),
                            None => continue,
                        }
                    }
                    Err(e) => Err(e),
                }
            }
        };
        idle_polls = if msg.is_err() {
            idle_polls.saturating_add(1)
        } else {
            0
        };
        // A busy writer reads the clock once per CLOCK_EVERY messages; an
        // idle one at each poll, so `stalled_for` never sees an old stamp.
        since_clock += 1;
        let read_clock = since_clock >= CLOCK_EVERY || msg.is_err();
        if read_clock {
            since_clock = 0;
        }
        if msg.is_ok() {
            progress.taken.fetch_add(1, Ordering::AcqRel);
        }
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
                let created = RecordingWriter::create_new(&path, opts.clone()).and_then(|mut w| {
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
            Ok(RecMsg::Close(drops)) => {
                if let Some((mut w, path)) = open.take() {
                    let noted = if drops == Drops::default() {
                        Ok(())
                    } else {
                        w.write_metadata(
                            RECORDER_METADATA,
                            BTreeMap::from([
                                ("signals_dropped".to_string(), drops.signals.to_string()),
                                ("messages_dropped".to_string(), drops.messages.to_string()),
                            ]),
                        )
                    };
                    match noted.and_then(|()| w.finish()) {
                        Ok(stats) => notify(RecNotice::Closed(path, stats)),
                        Err(e) => notify(RecNotice::Failed(path, e.to_string())),
                    }
                }
            }
            Ok(RecMsg::Results(dir, report)) => {
                match crate::report::results::write_dir(&report, &dir) {
                    Ok(()) => notify(RecNotice::ResultsWritten(dir, report.runs.len())),
                    Err(e) => notify(RecNotice::ResultsFailed(dir, e.to_string())),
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
        if read_clock {
            if last_flush.elapsed() >= FLUSH_EVERY {
                last_flush = Instant::now();
                if let Some((w, _)) = &mut open
                    && let Err(e) = w.flush_chunk()
                {
                    fail(&mut open, e);
                }
            }
            done();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::mcap::{Item, RecordingReader};

    fn frame(i: u64) -> Frame {
        Frame {
            timestamp_ns: 1_000_000 + i,
            id: 0x101,
            dlc: 8,
            data: i.to_le_bytes(),
            ..Frame::default()
        }
    }

    /// A fresh directory of this test's own, and `name` in it.
    fn scratch(dir: &str, name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("{dir}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// Opens a recording and waits until the writer has taken the Open.
    fn open_recording(rec: &mut Recorder, path: &std::path::Path) {
        let loaded = Arc::new(LoadedConfig::reference());
        rec.send(RecMsg::Open {
            path: path.to_owned(),
            loaded,
            t_ns: 1_000_000,
            metadata: BTreeMap::new(),
        });
        while rec.queued() > 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The frames of a recording (their data, as `frame` made them) and its
    /// metadata records.
    fn read_back(path: &std::path::Path) -> (Vec<u64>, BTreeMap<String, BTreeMap<String, String>>) {
        let (mut frames, mut meta) = (Vec::new(), BTreeMap::new());
        RecordingReader::open(path)
            .unwrap()
            .read(1, |item| -> Result<(), RecordError> {
                match item {
                    Item::Frame { frame, .. } => frames.push(u64::from_le_bytes(frame.data)),
                    Item::Metadata { name, map } => {
                        meta.insert(name.to_string(), map.clone());
                    }
                    _ => {}
                }
                Ok(())
            })
            .unwrap();
        (frames, meta)
    }

    /// Frames wait in a batch until it is full, the loop's housekeeping
    /// (`pump`) hands it over, or a Close follows them; each way they reach
    /// the file, in order.
    #[test]
    fn a_partial_batch_is_handed_over_by_pump_and_by_close() {
        let path = scratch("chainrig-batch", "batch.mcap");
        let (closed_tx, closed) = std::sync::mpsc::channel();
        let mut rec = Recorder::spawn("can0".into(), 1 << 10, WriterOptions::default(), {
            move |n| {
                if let RecNotice::Closed(..) | RecNotice::Failed(..) = n {
                    let _ = closed_tx.send(format!("{n:?}"));
                }
            }
        });
        open_recording(&mut rec, &path);
        let first = BATCH as u64 / 4;
        for i in 0..first {
            rec.send(RecMsg::Frame(Direction::Rx, frame(i)));
        }
        // Held here, not in the channel: nothing for the writer yet.
        assert_eq!(rec.stats().queued, first);
        assert_eq!(rec.queued(), 0);
        rec.pump();
        assert_eq!(rec.queued(), first, "pump hands the partial batch over");
        let deadline = Instant::now() + Duration::from_secs(30);
        while rec.stats().queued > 0 {
            assert!(Instant::now() < deadline, "the writer never took the batch");
            std::thread::sleep(Duration::from_millis(5));
        }
        for i in first..first + 5 {
            rec.send(RecMsg::Frame(Direction::Rx, frame(i)));
        }
        rec.send(RecMsg::Close(Drops::default()));
        let said = closed.recv_timeout(Duration::from_secs(30)).unwrap();
        assert!(said.starts_with("Closed"), "{said}");
        // Between plans the commands go on; nothing waits for a file.
        rec.send(RecMsg::Frame(Direction::Tx, frame(99)));
        rec.send(RecMsg::Json(SIGNALS_TOPIC, 1, b"{}".to_vec()));
        assert_eq!(rec.stats().queued, 0);
        rec.shutdown();
        assert_eq!(read_back(&path).0, (0..first + 5).collect::<Vec<_>>());
    }

    /// A writer stuck (here: in its notice of the open file, as it would be
    /// in a write to a stalled disk) never blocks the sender: the live
    /// signals are dropped and counted, frames wait in order, and once the
    /// writer moves again every frame reaches the file, with the drops in
    /// its metadata.
    #[test]
    fn a_stuck_writer_drops_only_signals_and_loses_no_frame() {
        let path = scratch("chainrig-recorder", "stuck.mcap");
        let (release, hold) = std::sync::mpsc::channel::<()>();
        let hold = std::sync::Mutex::new(hold);
        let (closed_tx, closed) = std::sync::mpsc::channel();
        let mut rec = Recorder::spawn(
            "can0".into(),
            8,
            WriterOptions::default(),
            move |n| match n {
                RecNotice::Opened(_) => {
                    let _ = hold.lock().unwrap().recv();
                }
                RecNotice::Closed(..) | RecNotice::Failed(..) => {
                    let _ = closed_tx.send(format!("{n:?}"));
                }
                _ => {}
            },
        );
        // The writer takes the Open and gets stuck.
        open_recording(&mut rec, &path);
        let n_frames = 1000;
        for i in 0..n_frames {
            rec.send(RecMsg::Frame(Direction::Rx, frame(i)));
            rec.send(RecMsg::Json(SIGNALS_TOPIC, 1_000_000 + i, b"{}".to_vec()));
        }
        let st = rec.stats();
        assert_eq!(st.messages_dropped, 0);
        // At most half the channel of signals got in before the rest were dropped.
        assert!(
            st.signals_dropped >= n_frames - 4,
            "{} signals dropped",
            st.signals_dropped
        );
        assert_eq!(
            st.queued,
            n_frames + (n_frames - st.signals_dropped),
            "{st:?}"
        );
        std::thread::sleep(Duration::from_millis(30));
        assert!(rec.stalled_for() >= Duration::from_millis(30));
        release.send(()).unwrap();
        let drops = rec.drops();
        rec.send(RecMsg::Close(drops));
        while rec.stats().queued > 0 {
            rec.pump();
            std::thread::sleep(Duration::from_millis(1));
        }
        let said = closed.recv_timeout(Duration::from_secs(30)).unwrap();
        assert!(said.starts_with("Closed"), "{said}");
        assert_eq!(rec.stalled_for(), Duration::ZERO);
        rec.shutdown();
        let (got, meta) = read_back(&path);
        let meta = &meta[RECORDER_METADATA];
        assert_eq!(
            got,
            (0..n_frames).collect::<Vec<_>>(),
            "every frame, in order"
        );
        assert_eq!(meta["signals_dropped"], drops.signals.to_string());
        assert_eq!(meta["messages_dropped"], "0");
    }
}
