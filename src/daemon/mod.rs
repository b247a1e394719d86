//! `chainrig daemon`: the rig PC's service. The control loop (`control`)
//! drives the sans-IO sequencer from the CAN interface and a 50 Hz tick on
//! the main thread, with a runtime nothing else uses; the recorder thread
//! (`recorder`) owns the MCAP file; the HTTP API (`http`, served by
//! `serve` on a thread and runtime of its own) reads the loop's snapshot
//! and sends it commands (`api`); log lines go through a thread (`log`);
//! systemd hears from the loop itself (`notify`).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use tokio::sync::mpsc;

use crate::config::{ConfigError, LoadedConfig};
use crate::core::sequencer::{Sequencer, SequencerError};
use crate::daemon::api::{ApiCommand, ApiRequest, Shared};
use crate::daemon::control::{Loop, main_loop};
use crate::daemon::counters::BusCounters;
use crate::daemon::log::log;
use crate::daemon::recorder::{RecNotice, Recorder};
use crate::daemon::setup::{check_listen, load_token, prepare_data_dir};
use crate::io::bus::{CanBus, FrameBus};
use crate::io::can;
use crate::io::mcap::WriterOptions;

mod accept;
mod api;
mod auth;
mod control;
mod counters;
mod files;
mod foxglove;
mod http;
mod live;
mod log;
mod metrics;
mod notify;
pub mod recorder;
mod reports;
mod respond;
mod serve;
mod setup;
mod timing;

pub use control::FRAME_BATCH;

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
    VirtualRig(String),
    #[error("--virtual-rig was given, but this build wires no virtual rig in")]
    NoVirtualRig,
    #[error(
        "{0}: the plan was stopped safely; exiting for the service manager to start the daemon afresh"
    )]
    RecorderDead(String),
    #[error(
        "refusing to listen on {addr} (from {origin}): not a loopback address, and the API is plain HTTP, so the bearer token would cross the network readable by anyone on it; pass --allow-remote to accept that (an isolated rig network), or keep 127.0.0.1 and tunnel with `ssh -L 8080:127.0.0.1:8080 rig-pc`"
    )]
    Remote { addr: String, origin: String },
    #[error(
        "--auto-confirm needs --virtual-rig: it answers the chain-off and offset prompts by itself, which on a real rig only a person at the stand may do; confirm with POST /prompt/confirm or the dashboard instead"
    )]
    AutoConfirm,
    #[error("tokio runtime: {0}")]
    Runtime(std::io::Error),
    #[error("Foxglove live on {addr} (from --foxglove): {message}")]
    Foxglove { addr: String, message: String },
}

/// The daemon's command line (`chainrig daemon --help`); the config's
/// `[daemon]` section fills what is not given.
#[derive(clap::Args)]
pub struct DaemonOptions {
    /// Rig config; with --virtual-rig it defaults to the compiled-in
    /// reference rig (relative paths in it are then relative to the
    /// working directory).
    #[arg(long, required_unless_present = "virtual_rig")]
    pub config: Option<PathBuf>,
    /// Where recordings go (default: daemon.data_dir of the config).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// HTTP address (default: daemon.listen of the config, 127.0.0.1:8080).
    /// Loopback only, unless --allow-remote.
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// Accept a non-loopback listen address. The API is plain HTTP: the
    /// token crosses the network unencrypted.
    #[arg(long)]
    pub allow_remote: bool,
    /// CAN interface (default: the config's can.interfaces).
    #[arg(long)]
    pub iface: Option<String>,
    /// Bearer token file (default: daemon.token_file of the config).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Start the plan at once instead of waiting for POST /plan/start.
    #[arg(long)]
    pub start: bool,
    /// With --start: the chain-off bearing-calibration plan ([calibration])
    /// instead of the test plan (also POST /plan/calibration/start).
    #[arg(long, requires = "start")]
    pub calibration: bool,
    /// Confirm operator prompts automatically (with --virtual-rig only).
    #[arg(long)]
    pub auto_confirm: bool,
    /// Exit once a plan has ended (tests, one-shot campaigns).
    #[arg(long)]
    pub exit_after_plan: bool,
    /// Serve Foxglove's WebSocket protocol here (e.g. 127.0.0.1:8765) with
    /// the recording's channels, live. Loopback only, unless --allow-remote.
    #[arg(long)]
    pub foxglove: Option<SocketAddr>,
    /// Drive the in-process virtual rig instead of the CAN interface (a demo
    /// and the dashboard test; the vcan suite uses `rig-sim` on a real socket).
    #[arg(long)]
    pub virtual_rig: bool,
    /// The command line, recorded in each recording's metadata.
    #[arg(skip)]
    pub command_line: String,
}

/// Makes the in-process virtual rig (`--virtual-rig`) from the config and
/// whether its chain is off, inside the control loop's runtime. The binary
/// wires it in; the daemon itself knows only [`FrameBus`].
pub type VirtualRigFactory =
    Box<dyn FnOnce(&LoadedConfig, bool) -> Result<Box<dyn FrameBus>, String>>;

/// Runs the daemon until SIGTERM, SIGINT, SIGHUP or SIGQUIT (or, with
/// `exit_after_plan`, the plan's end), stopping the rig safely first.
/// `virtual_rig` is what `--virtual-rig` drives instead of the interface.
pub fn run(opts: DaemonOptions, virtual_rig: Option<VirtualRigFactory>) -> Result<(), DaemonError> {
    if opts.auto_confirm && !opts.virtual_rig {
        return Err(DaemonError::AutoConfirm);
    }
    let virtual_rig = match (opts.virtual_rig, virtual_rig) {
        (true, Some(f)) => Some(f),
        (true, None) => return Err(DaemonError::NoVirtualRig),
        (false, _) => None,
    };
    let (loaded, file, config_dir) = match &opts.config {
        Some(p) => (
            LoadedConfig::load(p)?,
            p.display().to_string(),
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
        ),
        None => {
            let loaded = LoadedConfig::reference();
            let file = format!("{} (compiled in)", loaded.source);
            (loaded, file, std::path::PathBuf::new())
        }
    };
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
    check_listen(listen, &listen_origin, opts.allow_remote)?;
    if let Some(a) = opts.foxglove {
        check_listen(a, "--foxglove", opts.allow_remote)?;
    }
    let seq = Sequencer::new(&loaded, opts.auto_confirm)?;
    log::start();
    if token.is_none() {
        log!(
            "chainrig: no daemon.token_file configured: the control endpoints refuse every request"
        );
    }
    // The HTTP server: a thread and a runtime of its own, so no request,
    // however slow or many, is ever scheduled ahead of control.
    let http_rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(DaemonError::Runtime)?;
    let listen_err = |source| DaemonError::Listen {
        addr: listen.to_string(),
        origin: listen_origin.clone(),
        source,
    };
    let listener = http_rt
        .block_on(async {
            let sock = if listen.is_ipv4() {
                tokio::net::TcpSocket::new_v4()
            } else {
                tokio::net::TcpSocket::new_v6()
            }?;
            sock.set_reuseaddr(true)?;
            sock.bind(listen)?;
            // Room for a burst of connections; the accept loop drains it.
            sock.listen(1024)
        })
        .map_err(listen_err)?;
    let bound = listener.local_addr().map_err(DaemonError::Runtime)?;
    let shared = Arc::new(Mutex::new(Shared::default()));
    let (api_tx, api_rx) = mpsc::channel::<ApiRequest>(16);
    let live = crate::daemon::live::LiveFeed::new();
    let token = token.map(Arc::new);
    let app = crate::daemon::http::router(crate::daemon::http::AppState {
        shared: Arc::clone(&shared),
        api: api_tx,
        token: token.clone(),
        stream: live.tx.clone(),
        data_dir: Arc::new(data_dir.clone()),
    });
    let d = &loaded.config.daemon;
    let policy = crate::daemon::accept::Policy::new(&crate::daemon::accept::PolicyConfig {
        max_connections: d.max_connections as usize,
        authorised_connections: d.authorised_connections as usize,
        handshake_timeout: std::time::Duration::from_secs_f64(d.handshake_timeout_s),
        idle_timeout: std::time::Duration::from_secs_f64(d.idle_timeout_s),
        fd_reserve: u64::from(d.fd_reserve),
    });
    let limits = crate::daemon::serve::Limits {
        hosts: crate::daemon::auth::Hosts {
            allowed: d.allowed_hosts.clone(),
            port: bound.port(),
        },
        token: token.clone(),
    };
    let foxglove = match opts.foxglove {
        Some(a) => {
            let f = crate::daemon::foxglove::FoxgloveLive::start(
                a,
                &iface,
                Arc::clone(&policy),
                d.allowed_hosts.clone(),
                token.clone(),
            )?;
            if token.is_none() {
                log!(
                    "chainrig: Foxglove live on ws://{}: no daemon.token_file, so any local client may read it",
                    f.addr
                );
            } else {
                log!(
                    "chainrig: Foxglove live on ws://{}/?token=… (the dashboard shows the address)",
                    f.addr
                );
            }
            Some(f)
        }
        None => None,
    };
    let http_policy = Arc::clone(&policy);
    // The port is bound now, so clients queue in its backlog; the server
    // starts only once the loop has published a first status, so no
    // request ever sees an empty document. If the loop never gets there
    // (the interface cannot be opened), the thread ends without serving.
    let (http_go, http_wait) = std::sync::mpsc::channel::<()>();
    std::thread::Builder::new()
        .name("chainrig-http".into())
        .spawn(move || {
            if http_wait.recv().is_ok() {
                http_rt.block_on(crate::daemon::serve::serve(
                    listener,
                    app,
                    http_policy,
                    limits,
                ));
            }
        })
        .map_err(DaemonError::Runtime)?;
    let stall_limit = std::time::Duration::from_secs_f64(d.recorder_stall_abort_ms * 1e-3);
    // Control: this thread, and a runtime nothing else uses.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(DaemonError::Runtime)?;
    let result = rt.block_on(async move {
        let mut bus: Box<dyn FrameBus> = match virtual_rig {
            Some(make) => make(&loaded, opts.calibration).map_err(DaemonError::VirtualRig)?,
            None => Box::new(CanBus::open(&iface, &iface_origin)?),
        };
        log!(
            "chainrig: daemon on {iface}, HTTP on http://{bound}/, data in {}",
            data_dir.display()
        );
        let (note_tx, note_rx) = mpsc::unbounded_channel::<RecNotice>();
        let report_tx = note_tx.clone();
        let recorder =
            Recorder::spawn(iface.clone(), 1 << 16, WriterOptions::default(), move |n| {
                let _ = note_tx.send(n);
            });
        let reporter = crate::daemon::reports::spawn(move |n| {
            let _ = report_tx.send(RecNotice::Report(n));
        });
        // Every thread is up: lock their stacks and the executable in now,
        // before any plan runs (see io::memlock).
        let memory_lock_error = if loaded.config.daemon.lock_memory {
            crate::io::memlock::lock_current_pages()
                .err()
                .map(|e| format!("{file}: daemon.lock_memory: {e}"))
        } else {
            None
        };
        match &memory_lock_error {
            Some(e) => log!("chainrig: {e}"),
            None if loaded.config.daemon.lock_memory => {
                log!("chainrig: memory locked (daemon.lock_memory)")
            }
            None => {}
        }
        let period_ms = 1e3 / loaded.config.safety.command_rate_hz;
        // Every other thread is up: only this one becomes real-time, and
        // SCHED_RESET_ON_FORK keeps any started later at normal priority.
        let realtime = crate::io::realtime::request(loaded.config.daemon.realtime_priority);
        match &realtime.error {
            Some(e) => log!("chainrig: {file}: daemon.realtime_priority: {e}"),
            None if realtime.granted => log!(
                "chainrig: control loop at SCHED_FIFO priority {} (daemon.realtime_priority)",
                realtime.priority
            ),
            None => {}
        }
        let mut lp = Loop {
            policy,
            realtime,
            recorder_deaths: 0,
            recorder_given_up: None,
            timing: crate::daemon::timing::LoopTiming::new(period_ms),
            memory_locked: loaded.config.daemon.lock_memory && memory_lock_error.is_none(),
            memory_lock_error,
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
            link_down: false,
            stall_limit,
            stall_aborted: false,
            messages_dropped_seen: 0,
            notifier: crate::daemon::notify::Notifier::from_env(),
            used_names: Default::default(),
            live,
            fault_history: Default::default(),
            prompt_clock: Default::default(),
            reporter,
            pending_report: None,
            plan_files: None,
            results_key: None,
            foxglove,
        };
        lp.refresh_shared();
        let _ = http_go.send(());
        let first = if opts.calibration {
            ApiCommand::StartCalibration
        } else {
            ApiCommand::Start
        };
        if opts.start
            && let Err(e) = lp.command(first)
        {
            log!("chainrig: cannot start the plan: {e}");
        }
        let result = main_loop(&mut lp, &mut *bus, api_rx, note_rx, opts.exit_after_plan).await;
        let Loop { recorder, .. } = lp;
        recorder.shutdown();
        result
    });
    log::flush(std::time::Duration::from_secs(2));
    result
}
