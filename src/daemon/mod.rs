//! `chainrig daemon`: the rig PC's service. `run` starts it: the control
//! loop (`control`) drives the sans-IO sequencer from the CAN interface and
//! a 50 Hz tick on the main thread, real-time, with a runtime nothing else
//! uses; the recorder thread (`recorder`) owns the MCAP file; the HTTP API
//! (`http`, served by `serve` on a thread and runtime of its own) and
//! Foxglove live (`foxglove`) share one accept policy (`accept`, `auth`),
//! read the loop's snapshot and send it commands (`api`); log lines go
//! through a thread (`log`); systemd hears from the loop itself (`notify`).
//! This file only declares the modules.

mod accept;
mod api;
mod auth;
mod control;
mod counters;
mod error;
mod files;
mod foxglove;
mod http;
mod live;
mod log;
mod metrics;
mod notify;
mod options;
pub mod recorder;
mod reports;
mod respond;
mod run;
mod serve;
mod setup;
mod timing;

pub use control::FRAME_BATCH;
pub use error::DaemonError;
pub use options::DaemonOptions;
pub use run::{VirtualRigFactory, run};
