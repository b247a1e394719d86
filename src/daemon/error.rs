//! Why the daemon would not start or had to stop, each naming the file,
//! key or option it came from.

use crate::config::ConfigError;
use crate::core::sequencer::SequencerError;
use crate::io::can;

/// Why the daemon would not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The config, its DBC or calibration could not be used.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The sequencer could not be built from the config.
    #[error(transparent)]
    Sequencer(#[from] SequencerError),
    /// The CAN interface could not be opened.
    #[error(transparent)]
    Can(#[from] can::CanOpenError),
    /// The bearer token file is unreadable, open to other users, or holds no usable token.
    #[error("token file {file} (from {origin}): {message}")]
    Token {
        /// The token file's path.
        file: String,
        /// Where the path came from (`--token-file` or the config's key).
        origin: String,
        /// What is wrong with it.
        message: String,
    },
    /// The data directory cannot be created or written.
    #[error("data directory {dir} (from {origin}): {message}")]
    DataDir {
        /// The directory's path.
        dir: String,
        /// Where the path came from (`--data-dir` or the config's key).
        origin: String,
        /// What is wrong with it.
        message: String,
    },
    /// The HTTP address cannot be bound.
    #[error("cannot listen on {addr} (from {origin}): {source}")]
    Listen {
        /// The address.
        addr: String,
        /// Where it came from (`--listen` or the config's key).
        origin: String,
        /// The IO error binding it.
        source: std::io::Error,
    },
    /// The config names several CAN interfaces and `--iface` chose none.
    #[error(
        "{file}: key `can.interfaces`: the daemon drives one interface, found {found}; pass --iface to choose"
    )]
    Interfaces {
        /// The config's file name.
        file: String,
        /// Interfaces the config names.
        found: usize,
    },
    /// The virtual rig could not be built; its error, in words.
    #[error("virtual rig: {0}")]
    VirtualRig(String),
    /// `--virtual-rig` in a build that has no virtual rig to wire in.
    #[error("--virtual-rig was given, but this build wires no virtual rig in")]
    NoVirtualRig,
    /// The recorder thread died too often; why, in words.
    #[error(
        "{0}: the plan was stopped safely; exiting for the service manager to start the daemon afresh"
    )]
    RecorderDead(String),
    /// A listen address off loopback without `--allow-remote`.
    #[error(
        "refusing to listen on {addr} (from {origin}): not a loopback address, and the API is plain HTTP, so the bearer token would cross the network readable by anyone on it; pass --allow-remote to accept that (an isolated rig network), or keep 127.0.0.1 and tunnel with `ssh -L 8080:127.0.0.1:8080 rig-pc`"
    )]
    Remote {
        /// The address.
        addr: String,
        /// Where it came from (`--listen` or the config's key).
        origin: String,
    },
    /// `--auto-confirm` without `--virtual-rig`.
    #[error(
        "--auto-confirm needs --virtual-rig: it answers the chain-off and offset prompts by itself, which on a real rig only a person at the stand may do; confirm with POST /prompt/confirm or the dashboard instead"
    )]
    AutoConfirm,
    /// A tokio runtime or signal handler could not be set up.
    #[error("tokio runtime: {0}")]
    Runtime(std::io::Error),
    /// Foxglove live could not start on its address.
    #[error("Foxglove live on {addr} (from --foxglove): {message}")]
    Foxglove {
        /// The address.
        addr: String,
        /// Why.
        message: String,
    },
}
