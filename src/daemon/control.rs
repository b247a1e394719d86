//! The control loop: one tokio current-thread loop reads the CAN interface
//! with kernel receive timestamps, feeds the sans-IO sequencer (frames, a
//! 50 Hz tick, operator commands, signals), sends the commands it emits and
//! hands everything to be recorded to the recorder thread.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;

use crate::config::LoadedConfig;
use crate::core::campaign::CampaignReport;
use crate::core::sequencer::{Command, Output, Sequencer};
use crate::daemon::DaemonError;
use crate::daemon::api::{ApiCommand, ApiRequest, Live, Shared, StatusDoc};
use crate::daemon::metrics::{self, BusCounters, frame_bits};
use crate::daemon::recorder::{RecMsg, RecNotice, Recorder, json_of};
use crate::io::can::{self, KernelDrops};
use crate::io::mcap::attachments::recording_metadata;
use crate::math::dates::utc_stamp;
use crate::math::units::S_PER_NS;
use crate::sim::virtual_bus::VirtualBus;

/// Where frames come from and commands go.
pub enum Bus {
    Can(socketcan::tokio::CanSocket),
    Virtual(Box<VirtualBus>),
}

impl Bus {
    /// The next received frame with its receive timestamp.
    async fn recv(&mut self) -> std::io::Result<crate::core::frame::Frame> {
        match self {
            Bus::Can(sock) => {
                let (f, ts) = sock.read_frame_with_timestamp().await?;
                Ok(can::from_socketcan(&f, can::system_time_ns(ts)))
            }
            Bus::Virtual(v) => Ok(v.recv().await),
        }
    }

    fn send(&mut self, f: &crate::core::frame::Frame) -> std::io::Result<()> {
        match self {
            Bus::Can(sock) => sock.try_write_frame(can::to_socketcan(f)),
            Bus::Virtual(v) => {
                v.send(f);
                Ok(())
            }
        }
    }
}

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
}

impl Loop {
    fn new_recording_name(&self, t_ns: u64, suffix: &str) -> String {
        let base = format!(
            "{}-{}{suffix}",
            self.loaded.config.rig.name,
            utc_stamp(t_ns)
        );
        let mut name = format!("{base}.mcap");
        let mut n = 2;
        while self.data_dir.join(&name).exists() {
            name = format!("{base}-{n}.mcap");
            n += 1;
        }
        name
    }

    pub(super) fn command(&mut self, cmd: ApiCommand) -> Result<String, String> {
        let now = can::now_ns();
        let c = match cmd {
            ApiCommand::Start | ApiCommand::StartCalibration => {
                if self.recorder_error.is_some() && self.recording.is_some() {
                    return Err("the recorder failed; see recorder_error".into());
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
                    self.recorder_error = None;
                    self.recorder.send(RecMsg::Open {
                        path: path.clone(),
                        loaded: Arc::clone(&self.loaded),
                        t_ns: *t_ns,
                        metadata: recording_metadata(
                            &format!("chainrig daemon on {}", self.iface),
                            &self.command_line,
                        ),
                    });
                    eprintln!("chainrig: plan started, recording {}", path.display());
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
                                eprintln!("chainrig: {}: {e}", self.iface);
                                self.link_down = true;
                                self.seq.handle_link(f.timestamp_ns, false);
                            }
                        }
                    }
                    if self.recording.is_some() {
                        self.recorder
                            .send(RecMsg::Frame(crate::core::frame::Direction::Tx, *f));
                    }
                }
                Output::RecordRx(f) => {
                    self.recorder
                        .send(RecMsg::Frame(crate::core::frame::Direction::Rx, *f));
                }
                Output::Event(..) | Output::Run(..) | Output::Signal(..) => {
                    if let Output::Event(t, e) = &o {
                        let line = serde_json::to_string(e).unwrap_or_default();
                        eprintln!("chainrig: event t={t} {line}");
                    }
                    if let Some((topic, t, data)) = json_of(&o) {
                        self.recorder.send(RecMsg::Json(topic, t, data));
                    }
                }
                Output::PlanFinished(report) => {
                    self.recorder.send(RecMsg::Close);
                    self.plans_finished += 1;
                    self.write_results(report);
                }
            }
        }
    }

    fn write_results(&mut self, report: &CampaignReport) {
        self.shared.lock().expect("shared state").results_json = report.to_json();
        if let Some(rec) = &self.recording {
            let dir = rec.with_extension("results");
            match crate::report::results::write_dir(report, &dir) {
                Ok(()) => eprintln!(
                    "chainrig: plan ended: {} runs; results in {}",
                    report.runs.len(),
                    dir.display()
                ),
                Err(e) => eprintln!("chainrig: writing results: {e}"),
            }
        }
    }

    fn count_bits(&mut self, dlc: u8) {
        self.bits_window += frame_bits(dlc);
        self.frames_window += 1;
    }

    fn on_frame(&mut self, f: &crate::core::frame::Frame) {
        self.bus.frames_rx += 1;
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
            RecNotice::Closed(path, stats) => eprintln!(
                "chainrig: recording {} closed: {} frames, {} messages, {} chunks",
                path.display(),
                stats.frames,
                stats.json_messages,
                stats.chunks
            ),
            RecNotice::Failed(path, message) => {
                eprintln!("chainrig: recording {} failed: {message}", path.display());
                self.recorder_error = Some(format!("{}: {message}", path.display()));
                self.seq.handle_abort(
                    can::now_ns(),
                    crate::core::events::AbortCause::Recording,
                    format!("recording {} failed: {message}", path.display()),
                );
            }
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
        let doc = StatusDoc {
            rig: &self.loaded.config.rig.name,
            iface: &self.iface,
            plan: self.seq.status(),
            live,
            bus: self.bus,
            lost_frames: lost,
            recording: self
                .recording
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned()),
            recorder_error: self.recorder_error.clone(),
            shutting_down: self.shutting_down,
        };
        let status_json = serde_json::to_string(&doc).expect("status serialises");
        let metrics = metrics::prometheus(
            &self.iface,
            &self.bus,
            lost,
            &doc.plan,
            self.recorder.backpressure,
        );
        let results = if self.seq.is_idle() {
            None
        } else {
            self.seq.report().map(|r| r.to_json())
        };
        let mut sh = self.shared.lock().expect("shared state");
        sh.status_json = status_json;
        sh.metrics = metrics;
        if let Some(r) = results {
            sh.results_json = r;
        }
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
    // Housekeeping at 10 Hz: the API snapshot, and once a second the
    // rates and kernel counters. The sequencer's own deadline drives control.
    let mut housekeeping = tokio::time::interval(Duration::from_millis(100));
    housekeeping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut n_house: u64 = 0;
    let control = tokio::time::sleep_until(tokio::time::Instant::now());
    tokio::pin!(control);
    let mut control_due_ns: Option<u64> = None;
    let mut read_errors: u32 = 0;
    lp.process(bus);
    loop {
        let due = lp.seq.poll_timeout();
        if due != control_due_ns {
            control_due_ns = due;
            let now = can::now_ns();
            let wait = Duration::from_nanos(due.map_or(u64::MAX / 4, |d| d.saturating_sub(now)));
            control.as_mut().reset(tokio::time::Instant::now() + wait);
        }
        tokio::select! {
            biased;
            r = bus.recv() => match r {
                Ok(frame) => {
                    read_errors = 0;
                    if lp.link_down {
                        lp.link_down = false;
                    }
                    lp.on_frame(&frame);
                }
                Err(e) => {
                    if can::is_link_down(&e) {
                        if !lp.link_down {
                            eprintln!("chainrig: {}: {e}", lp.iface);
                            lp.link_down = true;
                            lp.seq.handle_link(can::now_ns(), false);
                        }
                    } else {
                        read_errors += 1;
                        if read_errors <= 3 {
                            eprintln!("chainrig: {}: read: {e}", lp.iface);
                        }
                    }
                    // Do not spin on a persistent error.
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
            },
            Some(n) = note_rx.recv() => lp.on_notice(n),
            _ = sigterm.recv() => lp.shutdown("SIGTERM"),
            _ = sigint.recv() => lp.shutdown("SIGINT"),
            Some(req) = api_rx.recv() => {
                let r = lp.command(req.command);
                let _ = req.reply.send(r);
            }
            () = &mut control => {
                lp.seq.handle_timeout(can::now_ns());
                // Re-arm even if the due time did not move (nothing was sent).
                control_due_ns = None;
            }
            _ = housekeeping.tick() => {
                n_house += 1;
                if n_house.is_multiple_of(10) {
                    lp.each_second(can::now_ns());
                }
                lp.refresh_shared();
            }
        }
        lp.process(bus);
        if lp.seq.is_idle() && (lp.shutting_down || (exit_after_plan && lp.plans_finished > 0)) {
            lp.refresh_shared();
            eprintln!("chainrig: rig safe, exiting");
            return Ok(());
        }
    }
}

impl Loop {
    fn shutdown(&mut self, signal: &str) {
        eprintln!("chainrig: {signal}: stopping the rig safely");
        self.shutting_down = true;
        self.seq.handle_abort(
            can::now_ns(),
            crate::core::events::AbortCause::Signal,
            format!("{signal} received"),
        );
    }
}
