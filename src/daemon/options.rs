//! The daemon's command line, and what it and the config's `[daemon]`
//! section resolve to, each value with where it came from (for messages).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use crate::config::LoadedConfig;
use crate::daemon::error::DaemonError;
use crate::daemon::setup::{check_listen, load_token, prepare_data_dir};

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

/// The options and the config, resolved and checked: what `run` starts.
pub struct Settings {
    pub loaded: LoadedConfig,
    /// The config as messages name it (its path, or "… (compiled in)").
    pub file: String,
    pub iface: String,
    pub iface_origin: String,
    pub token: Option<String>,
    pub data_dir: PathBuf,
    pub listen: SocketAddr,
    pub listen_origin: String,
}

impl Settings {
    /// The config loaded, the interface, token, data directory and listen
    /// address chosen (the command line first), each checked.
    pub fn resolve(opts: &DaemonOptions) -> Result<Settings, DaemonError> {
        if opts.auto_confirm && !opts.virtual_rig {
            return Err(DaemonError::AutoConfirm);
        }
        let (loaded, file, config_dir) = match &opts.config {
            Some(p) => (
                crate::io::config_files::load_config(p)?,
                p.display().to_string(),
                p.parent().map(Path::to_path_buf).unwrap_or_default(),
            ),
            None => {
                let loaded = LoadedConfig::reference();
                let file = format!("{} (compiled in)", loaded.source);
                (loaded, file, PathBuf::new())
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
        Ok(Settings {
            loaded,
            file,
            iface,
            iface_origin,
            token,
            data_dir,
            listen,
            listen_origin,
        })
    }
}
