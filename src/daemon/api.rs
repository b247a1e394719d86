//! What the HTTP API and the control loop exchange: the snapshot the loop
//! refreshes for the read-only views, and the operator commands it is sent.

use serde::Serialize;
use tokio::sync::oneshot;

use crate::core::sequencer::SequencerStatus;
use crate::daemon::counters::BusCounters;
use crate::daemon::live::FaultEntry;
use crate::daemon::recorder::RecorderStats;
use crate::daemon::reports::PlanFiles;

/// What the API reads: refreshed by the loop, never computed by a handler.
/// Every field is an `Arc`, so whoever holds the lock only swaps or clones
/// pointers: a handler copies its body after letting go, and the control
/// loop, which takes the lock at every refresh, never waits behind a copy
/// (or behind a handler's thread descheduled mid-copy).
#[derive(Default)]
pub struct Shared {
    /// Made once per refresh; `/status` and `/stream` share it.
    pub status_json: std::sync::Arc<str>,
    pub results_json: std::sync::Arc<str>,
    pub metrics: std::sync::Arc<str>,
    /// The strip charts' last minute of points (JSON), oldest first.
    pub history: std::collections::VecDeque<std::sync::Arc<str>>,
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

#[derive(Serialize)]
pub struct Live {
    /// The last live signal's time, s since the plan's first frame.
    pub t_session_s: Option<f64>,
    pub torque_in_nm: f64,
    pub torque_out_nm: f64,
    pub speed_in_rpm: f64,
    pub speed_out_rpm: f64,
    pub power_in_w: f64,
    pub power_out_w: f64,
    /// Causal 10 Hz Butterworth of the powers (during a plan).
    pub efficiency: Option<f64>,
}

#[derive(Serialize)]
pub struct StatusDoc<'a> {
    /// When the loop made this document (ns since the UNIX epoch): how
    /// fresh it is, for a monitor that must tell a live daemon from one
    /// that stopped refreshing.
    pub time_ns: u64,
    pub rig: &'a str,
    pub iface: &'a str,
    pub plan: SequencerStatus,
    pub live: Option<Live>,
    pub bus: BusCounters,
    pub lost_frames: u64,
    pub recording: Option<String>,
    /// What failed in the current (or last) plan's recording, if anything;
    /// cleared when the next plan starts.
    pub recorder_error: Option<String>,
    pub recorder: RecorderStats,
    pub shutting_down: bool,
    /// How late the control deadlines were handled, and the loop's
    /// longest step, since the daemon started.
    pub control_timing: crate::daemon::timing::TimingStatus,
    /// The control thread's real-time scheduling (`daemon.realtime_priority`).
    pub realtime: &'a crate::io::realtime::RealtimeStatus,
    /// Times the recorder thread died and a new one was started.
    pub recorder_restarts: u32,
    /// The process's pages are locked in RAM (`daemon.lock_memory`).
    pub memory_locked: bool,
    /// Why they are not, when the config asked for it.
    pub memory_lock_error: Option<&'a str>,
    /// How long the prompt in `plan.prompt` has waited for the operator.
    pub prompt_waiting_s: Option<f64>,
    /// Every abort and fault since the daemon started, oldest first.
    pub fault_history: &'a std::collections::VecDeque<FaultEntry>,
    pub fault_history_dropped: u64,
    /// The last finished plan's recording, results and report.
    pub files: Option<&'a PlanFiles>,
    pub foxglove: Option<crate::daemon::foxglove::FoxgloveStatus>,
    /// What each door (HTTP, Foxglove) holds under the accept policy.
    pub connections: crate::daemon::accept::ConnStats,
}
