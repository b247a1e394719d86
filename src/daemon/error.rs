//! Why the daemon would not start or had to stop, each naming the file,
//! key or option it came from.

use crate::config::ConfigError;
use crate::core::sequencer::SequencerError;
use crate::io::can;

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
