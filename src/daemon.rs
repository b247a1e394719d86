//! `chainrig daemon`: the rig PC's service. One tokio loop reads the CAN
//! interface with kernel receive timestamps, feeds the sans-IO sequencer
//! (frames, a 50 Hz tick, operator commands, signals), sends the commands it
//! emits and hands everything to be recorded to the recorder thread. The
//! HTTP API runs on the same runtime and talks to the loop over channels.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{mpsc, oneshot};

use crate::can::{self, KernelDrops};
use crate::config::{ConfigError, LoadedConfig};
use crate::record::WriterOptions;
use crate::recorder::{RecMsg, RecNotice, Recorder, json_of, recording_metadata};
use crate::results::CampaignReport;
use crate::sequencer::{Command, Output, Sequencer, SequencerError, SequencerStatus};

#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Sequencer(#[from] SequencerError),
    #[error(transparent)]
    Can(#[from] can::CanOpenError),
    #[error("token file {file} (from {origin}): {message}")]
    Token {
        file: String,
        origin: String,
        message: String,
    },
    #[error("data directory {dir} (from {origin}): {message}")]
    DataDir {
        dir: String,
        origin: String,
        message: String,
    },
    #[error("cannot listen on {addr} (from {origin}): {source}")]
    Listen {
        addr: String,
        origin: String,
        source: std::io::Error,
    },
    #[error(
        "{file}: key `can.interfaces`: the daemon drives one interface, found {found}; pass --iface to choose"
    )]
    Interfaces { file: String, found: usize },
    #[error("virtual rig: {0}")]
    Sim(crate::sim::SimError),
    #[error("tokio runtime: {0}")]
    Runtime(std::io::Error),
}

pub struct DaemonOptions {
    pub config: PathBuf,
    pub data_dir: Option<PathBuf>,
    pub listen: Option<SocketAddr>,
    pub iface: Option<String>,
    pub token_file: Option<PathBuf>,
    /// Start the plan at once instead of waiting for POST /plan/start.
    pub start: bool,
    /// With `start`: the bearing-calibration plan instead of the test plan.
    pub calibration: bool,
    /// Confirm operator prompts by itself (unattended runs on the virtual rig).
    pub auto_confirm: bool,
    /// Exit once a plan has ended (tests, one-shot campaigns).
    pub exit_after_plan: bool,
    /// Drive the in-process virtual rig instead of a CAN interface (a demo
    /// and the dashboard test; the vcan suite uses `rig-sim` on a real socket).
    pub virtual_rig: bool,
    pub command_line: String,
}

/// Where frames come from and commands go.
pub enum Bus {
    Can(socketcan::tokio::CanSocket),
    Virtual(Box<VirtualBus>),
}

impl Bus {
    /// The next received frame with its receive timestamp.
    async fn recv(&mut self) -> std::io::Result<crate::frame::Frame> {
        match self {
            Bus::Can(sock) => {
                let (f, ts) = sock.read_frame_with_timestamp().await?;
                Ok(can::from_socketcan(&f, can::system_time_ns(ts)))
            }
            Bus::Virtual(v) => Ok(v.recv().await),
        }
    }

    fn send(&mut self, f: &crate::frame::Frame) -> std::io::Result<()> {
        match self {
            Bus::Can(sock) => sock.try_write_frame(can::to_socketcan(f)),
            Bus::Virtual(v) => {
                v.send(f);
                Ok(())
            }
        }
    }
}

/// The follower virtual rig stepped in real time inside the daemon, with
/// the same watchdogs as `rig-sim`; frames are stamped with the wall clock
/// as the kernel would stamp them.
pub struct VirtualBus {
    rig: crate::sim::VirtualRig,
    watchdogs: crate::rigsim::Watchdogs,
    queue: std::collections::VecDeque<crate::frame::Frame>,
    items: Vec<crate::sim::SimItem>,
    next: tokio::time::Instant,
    dt: Duration,
    last_ns: u64,
}

impl VirtualBus {
    /// `chain_off`: the in-process rig's chain is off (for the calibration
    /// plan; there is no operator to take it off mid-run).
    pub fn new(loaded: &LoadedConfig, chain_off: bool) -> Result<VirtualBus, crate::sim::SimError> {
        let table = crate::dbc::DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
        let rate = loaded.config.can.transducer_rate_hz;
        let mut truth = crate::sim::Truth::realistic(1, rate);
        truth.start_ns = can::now_ns();
        truth.chain_off = chain_off;
        Ok(VirtualBus {
            rig: crate::sim::VirtualRig::follower(&loaded.config, table, truth)?,
            watchdogs: Default::default(),
            queue: Default::default(),
            items: Vec::with_capacity(16),
            next: tokio::time::Instant::now(),
            dt: Duration::from_secs_f64(1.0 / rate),
            last_ns: 0,
        })
    }

    /// Cancel-safe: a step, once begun, completes before anything awaits.
    async fn recv(&mut self) -> crate::frame::Frame {
        loop {
            if let Some(f) = self.queue.pop_front() {
                return f;
            }
            tokio::time::sleep_until(self.next).await;
            let now = tokio::time::Instant::now();
            self.next = if self.next + Duration::from_millis(50) < now {
                now + self.dt
            } else {
                self.next + self.dt
            };
            self.watchdogs
                .apply(&mut self.rig, std::time::Instant::now());
            self.items.clear();
            let base = self.rig.now_ns();
            if self.rig.step(&mut self.items).is_err() {
                continue;
            }
            let wall = can::now_ns();
            for item in &self.items {
                if let crate::sim::SimItem::Frame(_, f) = item {
                    let mut f = *f;
                    f.timestamp_ns = (wall + (f.timestamp_ns - base)).max(self.last_ns);
                    self.last_ns = f.timestamp_ns;
                    self.queue.push_back(f);
                }
            }
        }
    }

    fn send(&mut self, f: &crate::frame::Frame) {
        if let Some(a) = self.rig.on_command(f) {
            self.watchdogs.on_command(a, std::time::Instant::now());
        }
    }
}

/// Shortest token accepted: a guessable token is no token.
pub const MIN_TOKEN_LEN: usize = 16;

/// Reads a bearer token: one line, surrounding whitespace ignored.
pub fn load_token(path: &Path, origin: &str) -> Result<String, DaemonError> {
    let err = |message: String| DaemonError::Token {
        file: path.display().to_string(),
        origin: origin.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let token = text.trim();
    if token.is_empty() {
        return Err(err(format!(
            "is empty; expected one line holding the token (at least {MIN_TOKEN_LEN} characters, e.g. from `openssl rand -hex 32`)"
        )));
    }
    if token.lines().count() > 1 {
        return Err(err("expected one line, found several".into()));
    }
    if token.len() < MIN_TOKEN_LEN || token.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(err(format!(
            "expected a token of at least {MIN_TOKEN_LEN} printable characters without spaces, found {} characters",
            token.chars().count()
        )));
    }
    Ok(token.to_string())
}

/// Creates the data directory if needed and proves it writable.
pub fn prepare_data_dir(dir: &Path, origin: &str) -> Result<(), DaemonError> {
    let err = |message: String| DaemonError::DataDir {
        dir: dir.display().to_string(),
        origin: origin.into(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create: {e}")))?;
    let probe = dir.join(".chainrig-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        err(format!(
            "not writable: {e}; expected a directory the daemon may write recordings to"
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// UTC date and time of a Unix time, as `YYYYMMDDTHHMMSSZ`.
pub fn utc_stamp(t_ns: u64) -> String {
    let secs = (t_ns / 1_000_000_000) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = crate::units::civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// What the API reads: refreshed by the loop, never computed by a handler.
#[derive(Default)]
pub struct Shared {
    pub status_json: String,
    pub results_json: String,
    pub metrics: String,
}

#[derive(Debug)]
pub struct ApiRequest {
    pub command: ApiCommand,
    pub reply: oneshot::Sender<Result<String, String>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ApiCommand {
    Start,
    StartCalibration,
    Pause,
    Resume,
    Abort,
    Confirm,
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
struct BusCounters {
    frames_rx: u64,
    frames_tx: u64,
    error_frames: u64,
    tx_failed: u64,
    frames_per_s: f64,
    bus_load_percent: f64,
    kernel_drops: KernelDrops,
    kernel_drops_since_start: u64,
}

#[derive(Serialize)]
struct Live {
    t_s: Option<f64>,
    torque_in_nm: f64,
    torque_out_nm: f64,
    speed_in_rpm: f64,
    speed_out_rpm: f64,
    power_in_w: f64,
    power_out_w: f64,
    /// Causal 10 Hz Butterworth of the powers (during a plan).
    efficiency: Option<f64>,
}

#[derive(Serialize)]
struct StatusDoc<'a> {
    rig: &'a str,
    iface: &'a str,
    plan: SequencerStatus,
    live: Option<Live>,
    bus: BusCounters,
    lost_frames: u64,
    recording: Option<String>,
    recorder_error: Option<String>,
    shutting_down: bool,
}

/// Estimated bits on the wire of a classic data frame with `dlc` bytes:
/// 47 bits of framing plus data, plus worst-case-ish stuffing of 1 in 5.
fn frame_bits(dlc: u8) -> f64 {
    let raw = 47.0 + 8.0 * f64::from(dlc);
    raw + (raw - 13.0) / 5.0
}

struct Loop {
    loaded: Arc<LoadedConfig>,
    iface: String,
    data_dir: PathBuf,
    seq: Sequencer,
    recorder: Recorder,
    shared: Arc<Mutex<Shared>>,
    bus: BusCounters,
    bits_window: f64,
    frames_window: u64,
    window_start_ns: u64,
    drops_at_start: Option<KernelDrops>,
    recording: Option<PathBuf>,
    recorder_error: Option<String>,
    shutting_down: bool,
    plans_finished: u32,
    command_line: String,
    outs: Vec<Output>,
    link_down: bool,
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

    fn command(&mut self, cmd: ApiCommand) -> Result<String, String> {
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
        self.seq.command(now, c).map_err(|e| e.to_string())?;
        Ok(self.seq.state_name().to_string())
    }

    /// Hand the sequencer's outputs to the socket and the recorder, in order.
    fn process(&mut self, bus: &mut Bus) {
        loop {
            self.seq.take_outputs(&mut self.outs);
            if self.outs.is_empty() {
                break;
            }
            let outs = std::mem::take(&mut self.outs);
            for o in &outs {
                match o {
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
                                    self.seq.link(f.timestamp_ns, true);
                                }
                            }
                            Err(e) => {
                                self.bus.tx_failed += 1;
                                if can::is_link_down(&e) && !self.link_down {
                                    eprintln!("chainrig: {}: {e}", self.iface);
                                    self.link_down = true;
                                    self.seq.link(f.timestamp_ns, false);
                                }
                            }
                        }
                        if self.recording.is_some() {
                            self.recorder
                                .send(RecMsg::Frame(crate::frame::Direction::Tx, *f));
                        }
                    }
                    Output::RecordRx(f) => {
                        self.recorder
                            .send(RecMsg::Frame(crate::frame::Direction::Rx, *f));
                    }
                    Output::Event(..) | Output::Run(..) | Output::Signal(..) => {
                        if let Output::Event(t, e) = o {
                            let line = serde_json::to_string(e).unwrap_or_default();
                            eprintln!("chainrig: event t={t} {line}");
                        }
                        if let Some((topic, t, data)) = json_of(o) {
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
            self.outs = outs;
        }
    }

    fn write_results(&mut self, report: &CampaignReport) {
        self.shared.lock().expect("shared state").results_json = report.to_json();
        if let Some(rec) = &self.recording {
            let dir = rec.with_extension("results");
            match report.write_dir(&dir) {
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

    fn on_frame(&mut self, f: &crate::frame::Frame) {
        self.bus.frames_rx += 1;
        if f.is_error {
            self.bus.error_frames += 1;
        } else {
            self.count_bits(f.dlc);
        }
        self.seq.on_frame(f);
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
                self.seq.abort(
                    can::now_ns(),
                    crate::events::AbortCause::Recording,
                    format!("recording {} failed: {message}", path.display()),
                );
            }
        }
    }

    /// Once a second: rates, kernel drop counters, controller state.
    fn each_second(&mut self, now: u64) {
        let span_s = (now.saturating_sub(self.window_start_ns)) as f64 * 1e-9;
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
                self.seq.report_fault(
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
                socketcan::nl::CanState::BusOff => self.seq.bus_off(now),
                socketcan::nl::CanState::ErrorPassive => {
                    self.seq.report_error_passive(now);
                }
                _ => {}
            }
        }
    }

    fn refresh_shared(&mut self) {
        let stats = self.seq.frame_stats();
        let lost: u64 = stats.by_id.values().map(|s| s.lost).sum();
        let live = self.seq.last_sample().map(|s| {
            let w_in = crate::units::rpm_to_rad_s(s.speed_in_rpm);
            let w_out = crate::units::rpm_to_rad_s(s.speed_out_rpm);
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
        let metrics = self.metrics(lost, &doc.plan);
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

    fn metrics(&self, lost: u64, plan: &SequencerStatus) -> String {
        use std::fmt::Write as _;
        let mut m = String::with_capacity(2048);
        let i = &self.iface;
        let mut metric = |name: &str, kind: &str, help: &str, labels: &str, v: f64| {
            let _ = writeln!(m, "# HELP {name} {help}\n# TYPE {name} {kind}");
            let _ = writeln!(m, "{name}{{iface=\"{i}\"{labels}}} {v}");
        };
        let b = &self.bus;
        metric(
            "chainrig_frames_received_total",
            "counter",
            "CAN frames received.",
            "",
            b.frames_rx as f64,
        );
        metric(
            "chainrig_frames_sent_total",
            "counter",
            "Command frames sent.",
            "",
            b.frames_tx as f64,
        );
        metric(
            "chainrig_send_failures_total",
            "counter",
            "Command frames the interface refused.",
            "",
            b.tx_failed as f64,
        );
        metric(
            "chainrig_error_frames_total",
            "counter",
            "CAN error frames received.",
            "",
            b.error_frames as f64,
        );
        metric(
            "chainrig_lost_frames_total",
            "counter",
            "Transducer frames missing by rolling counter.",
            "",
            lost as f64,
        );
        metric(
            "chainrig_kernel_dropped_frames_total",
            "counter",
            "Received frames the kernel dropped since the daemon started (sysfs).",
            "",
            b.kernel_drops_since_start as f64,
        );
        metric(
            "chainrig_bus_load_ratio",
            "gauge",
            "Estimated bus load over the last second.",
            "",
            b.bus_load_percent / 100.0,
        );
        metric(
            "chainrig_frames_per_second",
            "gauge",
            "Frames per second over the last second.",
            "",
            b.frames_per_s,
        );
        metric(
            "chainrig_runs_completed",
            "gauge",
            "Runs completed in the current or last plan.",
            "",
            plan.runs_done as f64,
        );
        metric(
            "chainrig_link_up",
            "gauge",
            "1 while the interface passes frames.",
            "",
            f64::from(u8::from(plan.link_up)),
        );
        metric(
            "chainrig_recorder_backpressure_total",
            "counter",
            "Times the recorder's queue was full.",
            "",
            self.recorder.backpressure as f64,
        );
        metric(
            "chainrig_plan_state",
            "gauge",
            "The sequencer's state.",
            &format!(",state=\"{}\"", plan.state),
            1.0,
        );
        m
    }
}

/// Runs the daemon until SIGTERM/SIGINT (or, with `exit_after_plan`, the
/// plan's end), stopping the rig safely first.
pub fn run(opts: DaemonOptions) -> Result<(), DaemonError> {
    let loaded = LoadedConfig::load(&opts.config)?;
    let file = opts.config.display().to_string();
    let config_dir = opts
        .config
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let iface = match &opts.iface {
        Some(i) => i.clone(),
        None => {
            if loaded.config.can.interfaces.len() != 1 {
                return Err(DaemonError::Interfaces {
                    file,
                    found: loaded.config.can.interfaces.len(),
                });
            }
            loaded.config.can.interfaces[0].clone()
        }
    };
    let iface_origin = if opts.iface.is_some() {
        "--iface".to_string()
    } else {
        format!("{file}: can.interfaces[0]")
    };
    let token = match (&opts.token_file, &loaded.config.daemon.token_file) {
        (Some(p), _) => Some(load_token(p, "--token-file")?),
        (None, Some(rel)) => Some(load_token(
            &config_dir.join(rel),
            &format!("{file}: daemon.token_file"),
        )?),
        (None, None) => None,
    };
    let (data_dir, dir_origin) = match &opts.data_dir {
        Some(d) => (d.clone(), "--data-dir".to_string()),
        None => (
            config_dir.join(&loaded.config.daemon.data_dir),
            format!("{file}: daemon.data_dir"),
        ),
    };
    prepare_data_dir(&data_dir, &dir_origin)?;
    let (listen, listen_origin) = match opts.listen {
        Some(a) => (a, "--listen".to_string()),
        None => (
            loaded
                .config
                .daemon
                .listen
                .parse()
                .expect("validated with the config"),
            format!("{file}: daemon.listen"),
        ),
    };
    let seq = Sequencer::new(&loaded, opts.auto_confirm)?;
    let virtual_bus = if opts.virtual_rig {
        Some(VirtualBus::new(&loaded, opts.calibration).map_err(DaemonError::Sim)?)
    } else {
        None
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(DaemonError::Runtime)?;
    rt.block_on(async move {
        let mut bus = match virtual_bus {
            Some(v) => Bus::Virtual(Box::new(v)),
            None => Bus::Can(can::open_async(&iface, &iface_origin)?),
        };
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .map_err(|source| DaemonError::Listen {
                addr: listen.to_string(),
                origin: listen_origin,
                source,
            })?;
        let bound = listener.local_addr().map_err(DaemonError::Runtime)?;
        if token.is_none() {
            eprintln!(
                "chainrig: no daemon.token_file configured: the control endpoints refuse every request"
            );
        }
        let shared = Arc::new(Mutex::new(Shared::default()));
        let (api_tx, api_rx) = mpsc::channel::<ApiRequest>(16);
        let app = crate::http::router(crate::http::AppState {
            shared: Arc::clone(&shared),
            api: api_tx,
            token: token.map(Arc::new),
        });
        tokio::spawn(async move {
            if let Err(e) = axum::serve(listener, app).await {
                eprintln!("chainrig: HTTP server stopped: {e}");
            }
        });
        eprintln!("chainrig: daemon on {iface}, HTTP on http://{bound}/, data in {}", data_dir.display());
        let (note_tx, note_rx) = mpsc::unbounded_channel::<RecNotice>();
        let recorder = Recorder::spawn(iface.clone(), 1 << 16, WriterOptions::default(), move |n| {
            let _ = note_tx.send(n);
        });
        let mut lp = Loop {
            loaded: Arc::new(loaded),
            iface,
            data_dir,
            seq,
            recorder,
            shared,
            bus: BusCounters::default(),
            bits_window: 0.0,
            frames_window: 0,
            window_start_ns: can::now_ns(),
            drops_at_start: None,
            recording: None,
            recorder_error: None,
            shutting_down: false,
            plans_finished: 0,
            command_line: opts.command_line.clone(),
            outs: Vec::with_capacity(32),
            link_down: false,
        };
        lp.refresh_shared();
        let first = if opts.calibration {
            ApiCommand::StartCalibration
        } else {
            ApiCommand::Start
        };
        if opts.start
            && let Err(e) = lp.command(first)
        {
            eprintln!("chainrig: cannot start the plan: {e}");
        }
        let result = main_loop(&mut lp, &mut bus, api_rx, note_rx, opts.exit_after_plan).await;
        let Loop { recorder, .. } = lp;
        recorder.shutdown();
        result
    })
}

async fn main_loop(
    lp: &mut Loop,
    bus: &mut Bus,
    mut api_rx: mpsc::Receiver<ApiRequest>,
    mut note_rx: mpsc::UnboundedReceiver<RecNotice>,
    exit_after_plan: bool,
) -> Result<(), DaemonError> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut sigterm = signal(SignalKind::terminate()).map_err(DaemonError::Runtime)?;
    let mut sigint = signal(SignalKind::interrupt()).map_err(DaemonError::Runtime)?;
    let rate = lp.loaded.config.safety.command_rate_hz;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let ticks_per_refresh = (rate / 10.0).round().max(1.0) as u64;
    let ticks_per_second = rate.round().max(1.0) as u64;
    let mut n_tick: u64 = 0;
    let mut read_errors: u32 = 0;
    lp.process(bus);
    loop {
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
                            lp.seq.link(can::now_ns(), false);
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
            _ = tick.tick() => {
                let now = can::now_ns();
                lp.seq.on_tick(now);
                n_tick += 1;
                if n_tick.is_multiple_of(ticks_per_second) {
                    lp.each_second(now);
                }
                if n_tick.is_multiple_of(ticks_per_refresh) {
                    lp.refresh_shared();
                }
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
        self.seq.abort(
            can::now_ns(),
            crate::events::AbortCause::Signal,
            format!("{signal} received"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("chainrig-daemon-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn utc_stamps_are_calendar_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(1_767_225_600_000_000_000), "20260101T000000Z");
        assert_eq!(
            utc_stamp(951_782_400_000_000_000 + 3_723_000_000_000),
            "20000229T010203Z"
        );
    }

    #[test]
    fn bad_token_files_are_refused_with_the_file_and_what_was_expected() {
        let d = scratch("token");
        let missing = load_token(&d.join("nope"), "cfg.toml: daemon.token_file").unwrap_err();
        let m = missing.to_string();
        assert!(
            m.contains("nope") && m.contains("daemon.token_file") && m.contains("cannot read"),
            "{m}"
        );
        std::fs::write(d.join("empty"), "\n  \n").unwrap();
        let m = load_token(&d.join("empty"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("empty") && m.contains("expected one line"),
            "{m}"
        );
        std::fs::write(d.join("short"), "abc\n").unwrap();
        let m = load_token(&d.join("short"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(m.contains("at least 16"), "{m}");
        std::fs::write(d.join("two"), "0123456789abcdef\n0123456789abcdef\n").unwrap();
        let m = load_token(&d.join("two"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(m.contains("one line"), "{m}");
        std::fs::write(d.join("good"), "  0123456789abcdef0123\n").unwrap();
        assert_eq!(
            load_token(&d.join("good"), "--token-file").unwrap(),
            "0123456789abcdef0123"
        );
    }

    #[test]
    fn an_unwritable_data_dir_is_refused_naming_it() {
        let d = scratch("datadir");
        let file = d.join("a-file");
        std::fs::write(&file, "x").unwrap();
        let m = prepare_data_dir(&file.join("sub"), "--data-dir")
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("a-file/sub") && m.contains("--data-dir") && m.contains("cannot create"),
            "{m}"
        );
        prepare_data_dir(&d.join("fresh/dir"), "--data-dir").unwrap();
        assert!(d.join("fresh/dir").is_dir());
    }
}
