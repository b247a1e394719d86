//! What goes into the sequencer and what comes out: operator commands and
//! why one was refused, the outputs the caller must act on in order, and
//! the errors of building one from a config.

use crate::core::analyse::RunResult;
use crate::core::campaign::CampaignReport;
use crate::core::events::RigEvent;
use crate::core::frame::Frame;
use crate::core::pipeline::SignalPoint;
use crate::core::session::SessionError;

/// Why a sequencer could not be built from a loaded config.
#[derive(Debug, thiserror::Error)]
pub enum SequencerError {
    /// The plan's session (pipeline, filter, calibration) could not be built.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The DBC lacks a signal of the reference protocol.
    #[error("sequencer: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    /// The config's signal roles cannot be bound to the DBC.
    #[error("sequencer: signal roles: {0}")]
    Bind(#[from] crate::core::samples::BindError),
    /// The actuators cannot be bound to the DBC and the config.
    #[error("sequencer: {0}")]
    Actuators(#[from] crate::core::actuator::ActuatorError),
}

/// Why an operator command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// Start while a plan runs; the state it is in.
    #[error("a plan is already running ({0})")]
    Busy(&'static str),
    /// Abort with no plan running.
    #[error("no plan is running")]
    NotRunning,
    /// A command the state does not take: (the command, the state).
    #[error("nothing to {0} in state {1}")]
    WrongState(&'static str, &'static str),
    /// Confirm while the input shaft still turns; its speed, rpm.
    #[error("the rig is still moving ({0:.1} rpm); confirm at standstill")]
    Moving(f64),
}

/// An operator command, from the API or the dashboard.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Start the plan; `recording` is the file name the caller records it to.
    Start {
        /// File name the caller records the plan to.
        recording: String,
    },
    /// Start the chain-off bearing-calibration plan (`[calibration]`).
    StartCalibration {
        /// File name the caller records the sweep to.
        recording: String,
    },
    /// Pause the plan: the run in progress is given up, setpoints go to zero.
    Pause,
    /// Resume a paused plan: the condition settles again.
    Resume,
    /// Abort the plan: the rig is stopped safely.
    Abort,
    /// Confirm the prompt (at standstill), and go on with the plan.
    Confirm,
}

/// What the caller must do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A plan begins: open its recording (attachments first).
    PlanStarted {
        /// File name the caller records the plan to.
        recording: String,
        /// When the plan began, ns on the frames' clock.
        t_ns: u64,
    },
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
