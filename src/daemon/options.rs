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
    /// The token was made at start-up (the virtual rig without a token file).
    pub token_made: bool,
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
        let mut token_made = false;
        let token = match (&opts.token_file, &loaded.config.daemon.token_file) {
            (Some(p), _) => Some(load_token(p, "--token-file")?),
            (None, Some(rel)) => Some(load_token(
                &config_dir.join(rel),
                &format!("{file}: daemon.token_file"),
            )?),
            // The demo is driven from its own dashboard: a token made now
            // and printed with the address, as Jupyter does.
            (None, None) if opts.virtual_rig => {
                token_made = true;
                Some(new_token()?)
            }
            (None, None) => None,
        };
        let (data_dir, dir_origin) = match &opts.data_dir {
            Some(d) => (d.clone(), "--data-dir".to_string()),
            // The virtual rig on the compiled-in config records where the
            // user stands, never into the real rig's system folder.
            None if opts.virtual_rig && opts.config.is_none() => (
                user_state_dir().join("virtual-rig"),
                "--virtual-rig: the user's state directory".to_string(),
            ),
            None => (
                config_dir.join(&loaded.config.daemon.data_dir),
                format!("{file}: daemon.data_dir"),
            ),
        };
        let data_dir = match prepare_data_dir(&data_dir, &dir_origin) {
            Ok(()) => data_dir,
            // A demo with a config whose folder is the system's: the user's
            // own, said so; a real rig's recordings never move silently.
            Err(e) if opts.virtual_rig && opts.data_dir.is_none() => {
                let own = user_state_dir().join("virtual-rig");
                prepare_data_dir(&own, "--virtual-rig: the user's state directory")?;
                crate::daemon::log::line(format!(
                    "chainrig: {e}; the virtual rig records in {} instead",
                    own.display()
                ));
                own
            }
            Err(e) => return Err(e),
        };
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
            token_made,
            data_dir,
            listen,
            listen_origin,
        })
    }
}

/// `$XDG_STATE_HOME/chainrig`, else `~/.local/state/chainrig`, else
/// `./chainrig-state` (no home at all).
fn user_state_dir() -> PathBuf {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    env("XDG_STATE_HOME")
        .filter(|p| p.is_absolute())
        .or_else(|| env("HOME").map(|h| h.join(".local/state")))
        .map_or_else(|| PathBuf::from("chainrig-state"), |d| d.join("chainrig"))
}

/// 32 bytes from the kernel's random source, as hex.
fn new_token() -> Result<String, DaemonError> {
    use std::io::Read;
    let mut bytes = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(|e| DaemonError::Token {
            file: "/dev/urandom".into(),
            origin: "--virtual-rig without a token file".into(),
            message: format!("cannot make a token: {e}"),
        })?;
    Ok(crate::core::digest::hex(&bytes))
}
