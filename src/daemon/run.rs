//! `run`, step by step: the settings resolved, the HTTP port bound on a
//! runtime of its own, Foxglove live started under the same accept
//! policy, then the control loop on this thread with a runtime nothing
//! else uses, real-time and with its pages locked once every other thread
//! is up. The HTTP server starts serving only once the loop has published
//! its first status, so no client ever reads an empty document.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::runtime::Runtime;
use tokio::sync::mpsc;

use crate::config::LoadedConfig;
use crate::core::sequencer::Sequencer;
use crate::daemon::accept::{Policy, PolicyConfig};
use crate::daemon::api::{ApiCommand, ApiRequest, Shared};
use crate::daemon::control::{Loop, LoopParts, main_loop};
use crate::daemon::error::DaemonError;
use crate::daemon::foxglove::FoxgloveLive;
use crate::daemon::log::log;
use crate::daemon::options::{DaemonOptions, Settings};
use crate::daemon::recorder::{RecNotice, Recorder};
use crate::io::bus::{CanBus, FrameBus};
use crate::io::mcap::WriterOptions;

/// Makes the in-process virtual rig (`--virtual-rig`) from the config and
/// whether its chain is off, inside the control loop's runtime. The binary
/// wires it in; the daemon itself knows only [`FrameBus`].
pub type VirtualRigFactory =
    Box<dyn FnOnce(&LoadedConfig, bool) -> Result<Box<dyn FrameBus>, String>>;

/// Runs the daemon until SIGTERM, SIGINT, SIGHUP or SIGQUIT (or, with
/// `exit_after_plan`, the plan's end), stopping the rig safely first.
/// `virtual_rig` is what `--virtual-rig` drives instead of the interface.
pub fn run(opts: DaemonOptions, virtual_rig: Option<VirtualRigFactory>) -> Result<(), DaemonError> {
    let virtual_rig = match (opts.virtual_rig, virtual_rig) {
        (true, Some(f)) => Some(f),
        (true, None) => return Err(DaemonError::NoVirtualRig),
        (false, _) => None,
    };
    let settings = Settings::resolve(&opts)?;
    let seq = Sequencer::new(&settings.loaded, opts.auto_confirm)?;
    crate::daemon::log::start();
    if settings.token.is_none() {
        log!(
            "chainrig: no daemon.token_file configured: the control endpoints refuse every request"
        );
    }
    let (http_rt, listener, bound) = bind_http(settings.listen, &settings.listen_origin)?;
    let d = &settings.loaded.config.daemon;
    let policy = Policy::new(&PolicyConfig {
        max_connections: d.max_connections as usize,
        authorised_connections: d.authorised_connections as usize,
        handshake_timeout: Duration::from_secs_f64(d.handshake_timeout_s),
        idle_timeout: Duration::from_secs_f64(d.idle_timeout_s),
        fd_reserve: u64::from(d.fd_reserve),
    });
    let token = settings.token.clone().map(Arc::new);
    let foxglove = match opts.foxglove {
        Some(a) => Some(start_foxglove(a, &settings, &policy, token.clone())?),
        None => None,
    };
    let shared = Arc::new(Mutex::new(Shared::default()));
    let (api_tx, api_rx) = mpsc::channel::<ApiRequest>(16);
    let live = crate::daemon::live::LiveFeed::new();
    let app = crate::daemon::http::router(crate::daemon::http::AppState {
        shared: Arc::clone(&shared),
        api: api_tx,
        token: token.clone(),
        stream: live.tx.clone(),
        data_dir: Arc::new(settings.data_dir.clone()),
    });
    let limits = crate::daemon::serve::Limits {
        hosts: crate::daemon::auth::Hosts {
            allowed: d.allowed_hosts.clone(),
            port: bound.port(),
        },
        token,
    };
    let http_go = serve_http_when_told(http_rt, listener, app, Arc::clone(&policy), limits)?;
    // Control: this thread, and a runtime nothing else uses.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(DaemonError::Runtime)?;
    let result = rt.block_on(async move {
        let mut bus: Box<dyn FrameBus> = match virtual_rig {
            Some(make) => {
                make(&settings.loaded, opts.calibration).map_err(DaemonError::VirtualRig)?
            }
            None => Box::new(CanBus::open(&settings.iface, &settings.iface_origin)?),
        };
        log!(
            "chainrig: daemon on {}, HTTP on http://{bound}/, data in {}",
            settings.iface,
            settings.data_dir.display()
        );
        if let (true, Some(t)) = (settings.token_made, &settings.token) {
            // The fragment never leaves the browser: the page reads the
            // token from it and forgets the address.
            log!(
                "chainrig: no token file: made one for this run; open the dashboard at \
                 http://{bound}/#token={t}"
            );
        }
        let (note_tx, note_rx) = mpsc::unbounded_channel::<RecNotice>();
        let report_tx = note_tx.clone();
        let recorder = Recorder::spawn(
            settings.iface.clone(),
            1 << 16,
            WriterOptions::default(),
            move |n| {
                let _ = note_tx.send(n);
            },
        );
        let reporter = crate::daemon::reports::spawn(move |n| {
            let _ = report_tx.send(RecNotice::Report(n));
        });
        let (memory_lock_error, realtime) = lock_and_raise(&settings);
        let mut lp = Loop::new(LoopParts {
            memory_locked: settings.loaded.config.daemon.lock_memory && memory_lock_error.is_none(),
            memory_lock_error,
            realtime,
            policy,
            loaded: Arc::new(settings.loaded),
            iface: settings.iface,
            data_dir: settings.data_dir,
            seq,
            recorder,
            shared,
            live,
            reporter,
            foxglove,
            command_line: opts.command_line.clone(),
        });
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
        lp.into_recorder().shutdown();
        result
    });
    crate::daemon::log::flush(Duration::from_secs(2));
    result
}

/// The HTTP port bound, on the runtime that will serve it: clients queue
/// in its backlog until the server starts.
fn bind_http(
    listen: SocketAddr,
    origin: &str,
) -> Result<(Runtime, TcpListener, SocketAddr), DaemonError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(DaemonError::Runtime)?;
    let listener = rt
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
        .map_err(|source| DaemonError::Listen {
            addr: listen.to_string(),
            origin: origin.to_string(),
            source,
        })?;
    let bound = listener.local_addr().map_err(DaemonError::Runtime)?;
    Ok((rt, listener, bound))
}

/// The HTTP server on a thread and runtime of its own, so no request,
/// however slow or many, is ever scheduled ahead of control. It serves
/// once told (the loop's first status is out); if it never is (the
/// interface cannot be opened), the thread ends without serving.
fn serve_http_when_told(
    rt: Runtime,
    listener: TcpListener,
    app: axum::Router,
    policy: Arc<Policy>,
    limits: crate::daemon::serve::Limits,
) -> Result<std::sync::mpsc::Sender<()>, DaemonError> {
    let (go, wait) = std::sync::mpsc::channel::<()>();
    std::thread::Builder::new()
        .name("chainrig-http".into())
        .spawn(move || {
            if wait.recv().is_ok() {
                rt.block_on(crate::daemon::serve::serve(listener, app, policy, limits));
            }
        })
        .map_err(DaemonError::Runtime)?;
    Ok(go)
}

fn start_foxglove(
    addr: SocketAddr,
    settings: &Settings,
    policy: &Arc<Policy>,
    token: Option<Arc<String>>,
) -> Result<FoxgloveLive, DaemonError> {
    let open = token.is_none();
    let f = FoxgloveLive::start(
        addr,
        &settings.iface,
        Arc::clone(policy),
        settings.loaded.config.daemon.allowed_hosts.clone(),
        token,
    )?;
    if open {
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
    Ok(f)
}

/// Every other thread is up: the pages locked in now, before any plan runs
/// (see io::memlock), and this thread alone made real-time
/// (SCHED_RESET_ON_FORK keeps any started later at normal priority).
fn lock_and_raise(settings: &Settings) -> (Option<String>, crate::io::realtime::RealtimeStatus) {
    let (file, d) = (&settings.file, &settings.loaded.config.daemon);
    let memory_lock_error = if d.lock_memory {
        crate::io::memlock::lock_current_pages()
            .err()
            .map(|e| format!("{file}: daemon.lock_memory: {e}"))
    } else {
        None
    };
    match &memory_lock_error {
        Some(e) => log!("chainrig: {e}"),
        None if d.lock_memory => log!("chainrig: memory locked (daemon.lock_memory)"),
        None => {}
    }
    let realtime = crate::io::realtime::request(d.realtime_priority);
    match &realtime.error {
        Some(e) => log!("chainrig: {file}: daemon.realtime_priority: {e}"),
        None if realtime.granted => log!(
            "chainrig: control loop at SCHED_FIFO priority {} (daemon.realtime_priority)",
            realtime.priority
        ),
        None => {}
    }
    (memory_lock_error, realtime)
}
