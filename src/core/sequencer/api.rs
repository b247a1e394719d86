//! What goes into the sequencer and what comes out: operator commands and
//! why one was refused, the outputs the caller must act on in order, and
//! the errors of building one from a config.

use crate::core::analyse::RunResult;
use crate::core::campaign::CampaignReport;
use crate::core::events::RigEvent;
use crate::core::frame::Frame;
use crate::core::pipeline::SignalPoint;
use crate::core::session::SessionError;

#[derive(Debug, thiserror::Error)]
pub enum SequencerError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("sequencer: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error("sequencer: signal roles: {0}")]
    Bind(#[from] crate::core::samples::BindError),
    #[error("sequencer: {0}")]
    Actuators(#[from] crate::core::actuator::ActuatorError),
}

/// Why an operator command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("a plan is already running ({0})")]
    Busy(&'static str),
    #[error("no plan is running")]
    NotRunning,
    #[error("nothing to {0} in state {1}")]
    WrongState(&'static str, &'static str),
    #[error("the rig is still moving ({0:.1} rpm); confirm at standstill")]
    Moving(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Start the plan; `recording` is the file name the caller records it to.
    Start {
        recording: String,
    },
    /// Start the chain-off bearing-calibration plan (`[calibration]`).
    StartCalibration {
        recording: String,
    },
    Pause,
    Resume,
    Abort,
    Confirm,
}

/// What the caller must do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A plan begins: open its recording (attachments first).
    PlanStarted { recording: String, t_ns: u64 },
    /// Send this command frame, and record it on `/can/<iface>/tx`.
    Send(Frame),
    /// Record this received frame on `/can/<iface>/rx` (the session has it).
    RecordRx(Frame),
    /// Record on `/rig/events` (the session has it).
    Event(u64, RigEvent),
    /// Record on `/rig/results`.
    Run(u64, Box<RunResult>),
    /// Record on `/rig/signals`.
    Signal(u64, SignalPoint),
    /// The plan is over and recorded: close the recording. The report is
    /// what a replay of that recording gives.
    PlanFinished(Box<CampaignReport>),
}
