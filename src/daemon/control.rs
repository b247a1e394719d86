//! The control loop: one tokio current-thread loop, on a thread of its own,
//! reads the CAN interface with kernel receive timestamps, feeds the
//! sans-IO sequencer (frames, a 50 Hz tick, operator commands, signals),
//! sends the commands it emits and hands everything to be recorded to the
//! recorder thread. Nothing here waits on the disk, the HTTP server or
//! stderr: the recorder and the log take messages without blocking, the
//! results files are written by the recorder thread, and the HTTP server
//! runs on another thread and only exchanges messages with this one.
//!
//! Nothing starves the deadline either. Each wake-up serves, in this
//! order, a signal, the control deadline, an API command, a recorder
//! notice, housekeeping, and only then frames, at most [`FRAME_BATCH`] of
//! them; after a batch the deadline is checked against the clock before
//! anything else. A backlog after a stall (the kernel holds seconds of
//! frames) is worked through between 50 Hz commands, never instead of them.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;

use crate::config::LoadedConfig;
use crate::core::events::AbortCause;
use crate::core::sequencer::{Command, Output, Sequencer};
use crate::daemon::api::{ApiCommand, ApiRequest, Live, Shared, StatusDoc};
use crate::daemon::counters::{BusCounters, frame_bits};
use crate::daemon::error::DaemonError;
use crate::daemon::live::{FaultHistory, HISTORY_POINTS, LiveFeed, LivePoint, PromptClock};
use crate::daemon::log::log;
use crate::daemon::metrics;
use crate::daemon::notify::Notifier;
use crate::daemon::recorder::{RecMsg, RecNotice, Recorder, json_of};
use crate::daemon::reports::{PlanFiles, ReportJob, ReportNotice};
use crate::io::bus::{FrameBus, recv_batch};
use crate::io::can::{self, KernelDrops};
use crate::io::mcap::attachments::recording_metadata;
use crate::math::dates::utc_stamp;
use crate::math::units::{NS_PER_MS, S_PER_NS};

/// Frames handled between two looks at the deadline, the signals and the
/// API. At a full bus some 8 ms of frames; worked through in well under a
/// millisecond, so the deadline is never late by a batch.
pub const FRAME_BATCH: usize = 64;

/// Where frames come from and commands go.
pub type Bus = dyn FrameBus;

pub(crate) struct Loop {
    pub(super) loaded: Arc<LoadedConfig>,
    pub(super) iface: String,
    pub(super) data_dir: PathBuf,
    pub(super) seq: Sequencer,
    pub(super) recorder: Recorder,
    pub(super) shared: Arc<Mutex<Shared>>,
    pub(super) bus: BusCounters,
    pub(super) bits_window: f64,
    pub(super) frames_window: u64,
    pub(super) window_start_ns: u64,
    pub(super) drops_at_start: Option<KernelDrops>,
    pub(super) recording: Option<PathBuf>,
    pub(super) recorder_error: Option<String>,
    pub(super) shutting_down: bool,
    pub(super) plans_finished: u32,
    pub(super) command_line: String,
    pub(super) link_down: bool,
    /// `daemon.recorder_stall_abort_ms`.
    pub(super) stall_limit: Duration,
    /// The plan running was already stopped for a stalled recorder.
    pub(super) stall_aborted: bool,
    pub(super) messages_dropped_seen: u64,
    pub(super) notifier: Option<Notifier>,
    /// Recording names this process gave out (two plans in one second).
    pub(super) used_names: BTreeSet<String>,
    pub(super) live: LiveFeed,
    pub(super) fault_history: FaultHistory,
    pub(super) prompt_clock: PromptClock,
    /// The report thread's queue; a send never waits.
    pub(super) reporter: std::sync::mpsc::Sender<ReportJob>,
    /// The finished plan's results, until its results directory exists.
    pub(super) pending_report: Option<Box<crate::core::campaign::CampaignReport>>,
    /// The last finished plan's files, for the dashboard's links.
    pub(super) plan_files: Option<PlanFiles>,
    /// (runs done, state, plans finished) when the results were last sent:
    /// the results JSON is made again only when one of them moves.
    pub(super) results_key: Option<(usize, &'static str, u32)>,
    /// `--foxglove`: everything the recording gets, offered live.
    pub(super) foxglove: Option<crate::daemon::foxglove::FoxgloveLive>,
    /// How punctual the loop has been since the daemon started.
    pub(super) timing: crate::daemon::timing::LoopTiming,
    /// `daemon.lock_memory` took effect; else why not (when asked for).
    pub(super) memory_locked: bool,
    pub(super) memory_lock_error: Option<String>,
    /// `daemon.realtime_priority`: asked for, granted, or why not.
    pub(super) realtime: crate::io::realtime::RealtimeStatus,
    /// Times the recorder thread died and was started again.
    pub(super) recorder_deaths: u32,
    /// The accept policy every listener shares, for `/status`.
    pub(super) policy: Arc<crate::daemon::accept::Policy>,
    /// Set when the recorder died too often: the daemon exits non-zero
    /// once the rig is safe, for systemd to start it afresh.
    pub(super) recorder_given_up: Option<String>,
}

/// Recorder threads started again after dying, before the daemon gives up
/// and exits for systemd to restart it.
const RECORDER_RESTARTS: u32 = 3;

/// What [`Loop::new`] is made of; the rest starts empty.
pub(super) struct LoopParts {
    pub loaded: Arc<LoadedConfig>,
    pub iface: String,
    pub data_dir: PathBuf,
    pub seq: Sequencer,
    pub recorder: Recorder,
    pub shared: Arc<Mutex<Shared>>,
    pub live: LiveFeed,
    pub reporter: std::sync::mpsc::Sender<ReportJob>,
    pub foxglove: Option<crate::daemon::foxglove::FoxgloveLive>,
    pub policy: Arc<crate::daemon::accept::Policy>,
    pub command_line: String,
    pub memory_locked: bool,
    pub memory_lock_error: Option<String>,
    pub realtime: crate::io::realtime::RealtimeStatus,
}

impl Loop {
    /// Made on the control thread, whose clocks its timing account reads.
    pub(super) fn new(p: LoopParts) -> Loop {
        let d = &p.loaded.config.daemon;
        let stall_limit = Duration::from_secs_f64(d.recorder_stall_abort_ms * 1e-3);
        let period_ms = 1e3 / p.loaded.config.safety.command_rate_hz;
        Loop {
            timing: crate::daemon::timing::LoopTiming::new(period_ms),
            stall_limit,
            loaded: p.loaded,
            iface: p.iface,
            data_dir: p.data_dir,
            seq: p.seq,
            recorder: p.recorder,
            shared: p.shared,
            live: p.live,
            reporter: p.reporter,
            foxglove: p.foxglove,
            policy: p.policy,
            command_line: p.command_line,
            memory_locked: p.memory_locked,
            memory_lock_error: p.memory_lock_error,
            realtime: p.realtime,
            bus: BusCounters::default(),
            bits_window: 0.0,
            frames_window: 0,
            window_start_ns: can::now_ns(),
            drops_at_start: None,
            recording: None,
            recorder_error: None,
            shutting_down: false,
            plans_finished: 0,
            link_down: false,
            stall_aborted: false,
            messages_dropped_seen: 0,
            notifier: crate::daemon::notify::Notifier::from_env(),
            used_names: Default::default(),
            fault_history: Default::default(),
            prompt_clock: Default::default(),
            pending_report: None,
            plan_files: None,
            results_key: None,
            recorder_deaths: 0,
            recorder_given_up: None,
        }
    }

    /// The recorder, to finish its file once the loop has ended.
    pub(super) fn into_recorder(self) -> Recorder {
        self.recorder
    }

    fn new_recording_name(&mut self, t_ns: u64, suffix: &str) -> String {
        let base = format!(
            "{}-{}{suffix}",
            self.loaded.config.rig.name,
            utc_stamp(t_ns)
        );
        let mut name = format!("{base}.mcap");
        let mut n = 2;
        // The recorder creates it with O_EXCL, so a recording is never
        // overwritten; this only picks a free name.
        while self.used_names.contains(&name) || self.data_dir.join(&name).exists() {
            name = format!("{base}-{n}.mcap");
            n += 1;
        }
        self.used_names.insert(name.clone());
        name
    }

    pub(super) fn command(&mut self, cmd: ApiCommand) -> Result<String, String> {
        let now = can::now_ns();
        let c = match cmd {
            ApiCommand::Start | ApiCommand::StartCalibration => {
                let stalled = self.recorder.stalled_for();
                if stalled >= self.stall_limit {
                    return Err(format!(
                        "the recorder is {} messages behind: the disk has taken nothing for {} ms; start again once it has caught up (see recorder in /status)",
                        self.recorder.stats().queued,
                        stalled.as_millis()
                    ));
                }
                if cmd == ApiCommand::Start {
                    Command::Start {
                        recording: self.new_recording_name(now, ""),
                    }
                } else {
                    Command::StartCalibration {
                        recording: self.new_recording_name(now, "-bearing-sweep"),
                    }
                }
            }
            ApiCommand::Pause => Command::Pause,
            ApiCommand::Resume => Command::Resume,
            ApiCommand::Abort => Command::Abort,
            ApiCommand::Confirm => Command::Confirm,
        };
        self.seq.handle_command(now, c).map_err(|e| e.to_string())?;
        Ok(self.seq.state_name().to_string())
    }

    /// Hand the sequencer's outputs to the socket and the recorder, in order.
    fn process(&mut self, bus: &mut Bus) {
        while let Some(o) = self.seq.poll_output() {
            match &o {
                Output::PlanStarted { recording, t_ns } => {
                    let path = self.data_dir.join(recording);
                    // A new plan, a new file: an earlier failure does not carry over.
                    self.recorder_error = None;
                    self.stall_aborted = false;
                    self.recorder.send(RecMsg::Open {
                        path: path.clone(),
                        loaded: Arc::clone(&self.loaded),
                        t_ns: *t_ns,
                        metadata: recording_metadata(
                            &format!("chainrig daemon on {}", self.iface),
                            &self.command_line,
                        ),
                    });
                    log!("chainrig: plan started, recording {}", path.display());
                    self.recording = Some(path);
                }
                Output::Send(f) => {
                    match bus.send(f) {
                        Ok(()) => {
                            self.bus.frames_tx += 1;
                            self.count_bits(f.dlc);
                            if self.link_down {
                                self.link_down = false;
                                self.seq.handle_link(f.timestamp_ns, true);
                            }
                        }
                        Err(e) => {
                            self.bus.tx_failed += 1;
                            if can::is_link_down(&e) && !self.link_down {
                                log!("chainrig: {}: {e}", self.iface);
                                self.link_down = true;
                                self.seq.handle_link(f.timestamp_ns, false);
                            }
                        }
                    }
                    if self.recording.is_some() {
                        self.recorder
                            .send(RecMsg::Frame(crate::core::frame::Direction::Tx, *f));
                    }
                    if let Some(fx) = &mut self.foxglove {
                        fx.frame(crate::core::frame::Direction::Tx, f);
                    }
                }
                Output::RecordRx(f) => {
                    self.recorder
                        .send(RecMsg::Frame(crate::core::frame::Direction::Rx, *f));
                }
                Output::Event(..) | Output::Run(..) | Output::Signal(..) => {
                    if let Output::Event(t, e) = &o {
                        let line = serde_json::to_string(e).unwrap_or_default();
                        log!("chainrig: event t={t} {line}");
                    }
                    if let Some((topic, t, data)) = json_of(&o) {
                        if let Some(fx) = &mut self.foxglove
                            && fx.wanted()
                        {
                            fx.json(topic, t, data.clone());
                        }
                        self.recorder.send(RecMsg::Json(topic, t, data));
                    }
                }
                Output::PlanFinished(report) => {
                    let drops = self.recorder.drops();
                    self.recorder.send(RecMsg::Close(drops));
                    self.plans_finished += 1;
                    let json: Arc<str> = report.to_json().into();
                    self.shared.lock().expect("shared state").results_json = json;
                    if let Some(rec) = &self.recording {
                        let dir = rec.with_extension("results");
                        self.recorder.send(RecMsg::Results(dir, report.clone()));
                        self.plan_files = Some(PlanFiles {
                            recording: files_path(&self.data_dir, rec),
                            results: None,
                            report_html: None,
                            report_md: None,
                            comparison_csv: None,
                            report_error: None,
                        });
                        self.pending_report = Some(report.clone());
                    }
                }
            }
        }
    }

    fn count_bits(&mut self, dlc: u8) {
        self.bits_window += frame_bits(dlc);
        self.frames_window += 1;
    }

    fn on_frame(&mut self, f: &crate::core::frame::Frame) {
        self.bus.frames_rx += 1;
        if let Some(fx) = &mut self.foxglove {
            fx.frame(crate::core::frame::Direction::Rx, f);
        }
        if f.is_error {
            self.bus.error_frames += 1;
        } else {
            self.count_bits(f.dlc);
        }
        self.seq.handle_frame(f);
    }

    fn on_notice(&mut self, n: RecNotice) {
        match n {
            RecNotice::Opened(_) => {}
            RecNotice::Closed(path, stats) => log!(
                "chainrig: recording {} closed: {} frames, {} messages, {} chunks",
                path.display(),
                stats.frames,
                stats.json_messages,
                stats.chunks
            ),
            RecNotice::Failed(path, message) => {
                log!("chainrig: recording {} failed: {message}", path.display());
                self.recorder_error = Some(format!("{}: {message}", path.display()));
                self.seq.handle_abort(
                    can::now_ns(),
                    AbortCause::Recording,
                    format!("recording {} failed: {message}", path.display()),
                );
            }
            RecNotice::ResultsWritten(dir, runs) => {
                log!(
                    "chainrig: plan ended: {runs} runs; results in {}",
                    dir.display()
                );
                if let Some(f) = &mut self.plan_files {
                    f.results = Some(files_path(&self.data_dir, &dir.join("results.json")));
                }
                if let (Some(report), Some(rec)) = (self.pending_report.take(), &self.recording) {
                    let recording = rec
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    let _ = self.reporter.send(ReportJob {
                        dir,
                        recording,
                        report,
                        loaded: Arc::clone(&self.loaded),
                    });
                }
            }
            RecNotice::Report(ReportNotice::Written(dir)) => {
                log!("chainrig: report written to {}", dir.display());
                if let Some(f) = &mut self.plan_files {
                    f.report_html = Some(files_path(&self.data_dir, &dir.join("report.html")));
                    f.report_md = Some(files_path(&self.data_dir, &dir.join("report.md")));
                    f.comparison_csv =
                        Some(files_path(&self.data_dir, &dir.join("comparison.csv")));
                }
            }
            RecNotice::Report(ReportNotice::Failed(dir, message)) => {
                log!("chainrig: report in {}: {message}", dir.display());
                if let Some(f) = &mut self.plan_files {
                    f.report_error = Some(message);
                }
            }
            RecNotice::ResultsFailed(dir, message) => {
                log!("chainrig: writing results to {}: {message}", dir.display());
                self.recorder_error = Some(format!("{}: {message}", dir.display()));
            }
        }
    }

    /// Ten times a second: the recorder keeps up, or the plan stops safely
    /// within `daemon.recorder_stall_abort_ms` of the disk's last progress.
    fn watch_recorder(&mut self, now: u64) {
        if let Some(why) = self.recorder.died() {
            self.recorder_deaths += 1;
            let message = format!(
                "the recorder thread died ({why}): stopping the plan safely; the recording written so far stays readable"
            );
            log!("chainrig: recorder: {message}");
            self.recorder_error = Some(message.clone());
            self.seq.handle_abort(now, AbortCause::Recording, message);
            if self.recorder_deaths > RECORDER_RESTARTS {
                self.recorder_given_up = Some(format!(
                    "the recorder thread died {} times",
                    self.recorder_deaths
                ));
            } else {
                self.recorder.restart();
                log!(
                    "chainrig: recorder: a new recorder thread is running ({} of {RECORDER_RESTARTS} restarts)",
                    self.recorder_deaths
                );
            }
        }
        self.recorder.pump();
        let stalled = self.recorder.stalled_for();
        if stalled >= self.stall_limit && !self.seq.is_idle() && !self.stall_aborted {
            self.stall_aborted = true;
            let st = self.recorder.stats();
            let message = format!(
                "the disk has taken no message for {} ms ({} waiting; limit daemon.recorder_stall_abort_ms = {} ms): stopping the plan safely; what is queued is still written",
                stalled.as_millis(),
                st.queued,
                self.stall_limit.as_millis()
            );
            log!("chainrig: recorder: {message}");
            self.recorder_error = Some(format!("recorder stalled: {message}"));
            self.seq.handle_abort(now, AbortCause::Recording, message);
        }
        let dropped = self.recorder.stats().messages_dropped;
        if dropped > self.messages_dropped_seen {
            self.seq.handle_fault(
                now,
                "recorder",
                format!(
                    "{} messages dropped: the disk fell more than {} messages behind",
                    dropped - self.messages_dropped_seen,
                    crate::daemon::recorder::OVERFLOW_MAX
                ),
            );
            self.messages_dropped_seen = dropped;
        }
    }

    /// Once a second: rates, kernel drop counters, controller state.
    fn each_second(&mut self, now: u64) {
        let span_s = (now.saturating_sub(self.window_start_ns)) as f64 * S_PER_NS;
        if span_s > 0.0 {
            self.bus.frames_per_s = self.frames_window as f64 / span_s;
            self.bus.bus_load_percent =
                100.0 * self.bits_window / span_s / self.loaded.config.daemon.bitrate_bit_s;
        }
        self.frames_window = 0;
        self.bits_window = 0.0;
        self.window_start_ns = now;
        if let Some(d) = can::kernel_drops(&self.iface) {
            let base = *self.drops_at_start.get_or_insert(d);
            let since = d.total_rx().saturating_sub(base.total_rx());
            if since > self.bus.kernel_drops_since_start {
                self.seq.handle_fault(
                    now,
                    "kernel",
                    format!(
                        "{}: the kernel dropped {} received frames (rx_dropped {}, rx_over_errors {}, rx_fifo_errors {})",
                        self.iface,
                        since - self.bus.kernel_drops_since_start,
                        d.rx_dropped,
                        d.rx_over_errors,
                        d.rx_fifo_errors
                    ),
                );
            }
            self.bus.kernel_drops = d;
            self.bus.kernel_drops_since_start = since;
        }
        if let Ok(ci) = socketcan::CanInterface::open(&self.iface)
            && let Ok(Some(state)) = ci.state()
        {
            match state {
                socketcan::nl::CanState::BusOff => self.seq.handle_bus_off(now),
                socketcan::nl::CanState::ErrorPassive => {
                    self.seq.handle_error_passive(now);
                }
                _ => {}
            }
        }
    }

    pub(super) fn refresh_shared(&mut self) {
        let stats = self.seq.frame_stats();
        let lost: u64 = stats.by_id.values().map(|s| s.lost).sum();
        let live = self.seq.last_sample().map(|s| {
            let w_in = crate::math::units::rpm_to_rad_s(s.speed_in_rpm);
            let w_out = crate::math::units::rpm_to_rad_s(s.speed_out_rpm);
            Live {
                t_s: self.seq.last_signal().map(|p| p.t_s),
                torque_in_nm: s.torque_in_nm,
                torque_out_nm: s.torque_out_nm,
                speed_in_rpm: s.speed_in_rpm,
                speed_out_rpm: s.speed_out_rpm,
                power_in_w: s.torque_in_nm * w_in,
                power_out_w: s.torque_out_nm * w_out,
                efficiency: self.seq.last_signal().map(|p| p.efficiency),
            }
        });
        let plan = self.seq.status();
        self.fault_history
            .observe(&plan, || crate::math::dates::utc_rfc3339(can::now_ns()));
        let prompt_waiting_s = self
            .prompt_clock
            .waiting_s(plan.prompt.as_deref(), std::time::Instant::now());
        let point = live.as_ref().map(|l| {
            let holding =
                plan.condition.is_some() && matches!(plan.state, "settle" | "run" | "recover");
            let steady = &self.loaded.config.steady;
            let set = plan.commanded;
            LivePoint {
                t_s: can::now_ns() as f64 * S_PER_NS,
                speed_in_rpm: l.speed_in_rpm,
                speed_out_rpm: l.speed_out_rpm,
                torque_in_nm: l.torque_in_nm,
                torque_out_nm: l.torque_out_nm,
                efficiency: l.efficiency,
                set_speed_rpm: holding.then_some(set.speed_rpm),
                set_torque_nm: holding.then_some(set.torque_nm),
                speed_band_rpm: holding.then(|| steady.speed_band(set.speed_rpm)),
                torque_band_nm: holding.then(|| steady.torque_band(set.torque_nm)),
                in_run: plan.state == "run",
            }
        });
        let key = (plan.runs_done, plan.state, self.plans_finished);
        let results = if self.results_key == Some(key) {
            None
        } else {
            self.results_key = Some(key);
            if self.seq.is_idle() {
                // The finished plan's results were set at PlanFinished.
                Some(None)
            } else {
                Some(self.seq.report_json().map(Arc::<str>::from))
            }
        };
        let doc = StatusDoc {
            time_ns: can::now_ns(),
            rig: &self.loaded.config.rig.name,
            iface: &self.iface,
            plan,
            prompt_waiting_s,
            live,
            bus: self.bus,
            lost_frames: lost,
            recording: self
                .recording
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned()),
            recorder_error: self.recorder_error.clone(),
            recorder: self.recorder.stats(),
            shutting_down: self.shutting_down,
            control_timing: self.timing.status(),
            realtime: &self.realtime,
            recorder_restarts: self.recorder_deaths,
            memory_locked: self.memory_locked,
            memory_lock_error: self.memory_lock_error.as_deref(),
            foxglove: self.foxglove.as_ref().map(|f| f.status()),
            connections: self.policy.stats(),
            fault_history: &self.fault_history.entries,
            fault_history_dropped: self.fault_history.dropped,
            files: self.plan_files.as_ref(),
        };
        let status_json: Arc<str> = serde_json::to_string(&doc)
            .expect("status serialises")
            .into();
        let metrics: Arc<str> = metrics::prometheus(&doc).into();
        let point_json: Option<Arc<str>> =
            point.map(|p| serde_json::to_string(&p).expect("point serialises").into());
        let results_arc = {
            let mut sh = self.shared.lock().expect("shared state");
            sh.status_json = Arc::clone(&status_json);
            sh.metrics = metrics;
            if let Some(p) = &point_json {
                if sh.history.len() == HISTORY_POINTS {
                    sh.history.pop_front();
                }
                sh.history.push_back(Arc::clone(p));
            }
            match results {
                Some(Some(r)) => {
                    sh.results_json = r;
                    Some(Arc::clone(&sh.results_json))
                }
                Some(None) if !sh.results_json.is_empty() => Some(Arc::clone(&sh.results_json)),
                _ => None,
            }
        };
        self.live.publish("status", status_json);
        if let Some(p) = point_json {
            self.live.publish("point", p);
        }
        if let Some(r) = results_arc {
            self.live.publish("results", r);
        }
    }
}

/// The `/files/` path of a file in the data directory.
fn files_path(data_dir: &std::path::Path, p: &std::path::Path) -> String {
    let rel = p.strip_prefix(data_dir).unwrap_or(p);
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    format!("/files/{}", parts.join("/"))
}

/// What woke the loop.
enum Woke {
    Frames(std::io::Result<()>),
    Notice(RecNotice),
    Signal(&'static str),
    Api(ApiRequest),
    Control,
    Housekeeping,
}

/// The sequencer's next deadline as the loop's timer keeps it.
struct Deadline {
    /// What the sequencer asked for, on the frames' clock.
    due_ns: Option<u64>,
    /// When that was armed: a deadline already past then (the sequencer
    /// asks for "now") is late only from that moment on.
    armed_ns: u64,
}

impl Deadline {
    /// How late handling it at `now_ns` is.
    fn late_ns(&self, now_ns: u64) -> u64 {
        self.due_ns
            .map_or(0, |d| now_ns.saturating_sub(d.max(self.armed_ns)))
    }

    fn is_due(&self, now_ns: u64) -> bool {
        self.due_ns.is_some_and(|d| now_ns >= d)
    }
}

impl Loop {
    /// The sequencer's deadline, handled: commands, staleness, the stop
    /// sequence, the CANopen master's heartbeat and SYNC.
    fn on_deadline(&mut self, deadline: &mut Deadline) {
        let now = can::now_ns();
        if deadline.due_ns.is_some() {
            self.timing.deadline(deadline.late_ns(now));
        }
        self.seq.handle_timeout(now);
        // Re-armed even if the due time did not move (nothing was sent).
        deadline.due_ns = None;
    }
}

pub(super) async fn main_loop(
    lp: &mut Loop,
    bus: &mut Bus,
    mut api_rx: mpsc::Receiver<ApiRequest>,
    mut note_rx: mpsc::UnboundedReceiver<RecNotice>,
    exit_after_plan: bool,
) -> Result<(), DaemonError> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut sigterm = signal(SignalKind::terminate()).map_err(DaemonError::Runtime)?;
    let mut sigint = signal(SignalKind::interrupt()).map_err(DaemonError::Runtime)?;
    // A closed SSH session (SIGHUP) or Ctrl-\ (SIGQUIT) must not kill a
    // running plan mid-run: both stop the rig safely like SIGTERM.
    let mut sighup = signal(SignalKind::hangup()).map_err(DaemonError::Runtime)?;
    let mut sigquit = signal(SignalKind::quit()).map_err(DaemonError::Runtime)?;
    if let Some(n) = &lp.notifier {
        n.send("READY=1");
    }
    // Housekeeping at 10 Hz: the API snapshot, and once a second the
    // rates and kernel counters. The sequencer's own deadline drives control.
    let mut housekeeping = tokio::time::interval(Duration::from_millis(100));
    housekeeping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut next_house_ns = can::now_ns() + 100 * NS_PER_MS as u64;
    let mut n_house: u64 = 0;
    let control = tokio::time::sleep_until(tokio::time::Instant::now());
    tokio::pin!(control);
    let mut deadline = Deadline {
        due_ns: None,
        armed_ns: 0,
    };
    let mut read_errors: u32 = 0;
    let mut frames: Vec<crate::core::frame::Frame> = Vec::with_capacity(FRAME_BATCH);
    lp.process(bus);
    loop {
        let due = lp.seq.poll_timeout();
        if due != deadline.due_ns {
            let now = can::now_ns();
            deadline = Deadline {
                due_ns: due,
                armed_ns: now,
            };
            let wait = Duration::from_nanos(due.map_or(u64::MAX / 4, |d| d.saturating_sub(now)));
            control.as_mut().reset(tokio::time::Instant::now() + wait);
        }
        let woke = tokio::select! {
            biased;
            _ = sigterm.recv() => Woke::Signal("SIGTERM"),
            _ = sigint.recv() => Woke::Signal("SIGINT"),
            _ = sighup.recv() => Woke::Signal("SIGHUP"),
            _ = sigquit.recv() => Woke::Signal("SIGQUIT"),
            () = &mut control => Woke::Control,
            Some(req) = api_rx.recv() => Woke::Api(req),
            Some(n) = note_rx.recv() => Woke::Notice(n),
            _ = housekeeping.tick() => Woke::Housekeeping,
            r = recv_batch(bus, &mut frames, FRAME_BATCH) => Woke::Frames(r),
        };
        let woke_at = std::time::Instant::now();
        let mut took_frames = false;
        let what = match woke {
            Woke::Frames(Ok(())) => {
                read_errors = 0;
                if lp.link_down {
                    lp.link_down = false;
                }
                for f in frames.drain(..) {
                    lp.on_frame(&f);
                    lp.process(bus);
                }
                took_frames = true;
                "received frames"
            }
            Woke::Frames(Err(e)) => {
                frames.clear();
                if can::is_link_down(&e) {
                    if !lp.link_down {
                        log!("chainrig: {}: {e}", lp.iface);
                        lp.link_down = true;
                        lp.seq.handle_link(can::now_ns(), false);
                    }
                } else {
                    read_errors += 1;
                    if read_errors <= 3 {
                        log!("chainrig: {}: read: {e}", lp.iface);
                    }
                }
                // Do not spin on a persistent error; the deadline still
                // comes first on the next turn.
                tokio::time::sleep(Duration::from_millis(5)).await;
                "a read error"
            }
            Woke::Notice(n) => {
                lp.on_notice(n);
                "a recorder notice"
            }
            Woke::Signal(name) => {
                lp.shutdown(name);
                "a signal"
            }
            Woke::Api(req) => {
                let r = lp.command(req.command);
                let _ = req.reply.send(r);
                "an API command"
            }
            Woke::Control => {
                lp.on_deadline(&mut deadline);
                "the control deadline"
            }
            Woke::Housekeeping => {
                next_house_ns = can::now_ns() + 100 * NS_PER_MS as u64;
                n_house += 1;
                lp.housekeeping(n_house);
                "housekeeping"
            }
        };
        lp.process(bus);
        lp.timing.busy(what, woke_at.elapsed());
        if took_frames {
            // Tokio fires its timers only between polls: after a batch the
            // clock says whether the deadline or housekeeping is due,
            // whatever the timer has yet to notice.
            let now = can::now_ns();
            if deadline.is_due(now) {
                let t = std::time::Instant::now();
                lp.on_deadline(&mut deadline);
                lp.process(bus);
                lp.timing.busy("the control deadline", t.elapsed());
            }
            if now >= next_house_ns {
                let t = std::time::Instant::now();
                housekeeping.reset();
                next_house_ns = now + 100 * NS_PER_MS as u64;
                n_house += 1;
                lp.housekeeping(n_house);
                lp.process(bus);
                lp.timing.busy("housekeeping", t.elapsed());
            }
        }
        if lp.seq.is_idle() {
            let timing = || serde_json::to_string(&lp.timing.status()).unwrap_or_default();
            if let Some(why) = lp.recorder_given_up.clone() {
                log!("chainrig: control timing since the start: {}", timing());
                lp.refresh_shared();
                log!("chainrig: rig safe, exiting: {why}");
                return Err(DaemonError::RecorderDead(why));
            }
            if lp.shutting_down || (exit_after_plan && lp.plans_finished > 0) {
                log!("chainrig: control timing since the start: {}", timing());
                lp.refresh_shared();
                log!("chainrig: rig safe, exiting");
                return Ok(());
            }
        }
    }
}

impl Loop {
    /// Ten times a second: the recorder watched, systemd's keep-alive, the
    /// API snapshot; once a second the rates and kernel counters.
    fn housekeeping(&mut self, n_house: u64) {
        self.watch_recorder(can::now_ns());
        // The keep-alive comes from this loop, so a stalled loop is what
        // systemd's watchdog sees.
        if let Some(n) = &self.notifier {
            n.send("WATCHDOG=1");
        }
        if let Some(fx) = &mut self.foxglove {
            fx.pump();
        }
        if n_house.is_multiple_of(10) {
            self.each_second(can::now_ns());
        }
        self.refresh_shared();
    }
}

impl Loop {
    fn shutdown(&mut self, signal: &str) {
        log!("chainrig: {signal}: stopping the rig safely");
        if !self.shutting_down
            && let Some(n) = &self.notifier
        {
            n.send("STOPPING=1");
        }
        self.shutting_down = true;
        self.seq.handle_abort(
            can::now_ns(),
            AbortCause::Signal,
            format!("{signal} received"),
        );
    }
}
