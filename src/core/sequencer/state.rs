//! The plan's states, the setpoints as last commanded, and the view of
//! both that `/status` shows.

use serde::Serialize;

use crate::core::events::{AbortCause, Condition};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum State {
    Idle,
    /// CANopen start-up: NMT reset, boot-up wait, SDO configuration and
    /// read-back, NMT start (the master's work); then the tare.
    Boot,
    Tare {
        first_ns: Option<u64>,
    },
    Prompt {
        cond: usize,
    },
    Settle {
        cond: usize,
        repeat: u32,
        started_ns: u64,
        ramp_done_ns: Option<u64>,
        in_band_since_ns: Option<u64>,
    },
    Run {
        cond: usize,
        repeat: u32,
        end_ns: u64,
    },
    Paused {
        cond: usize,
        repeat: u32,
    },
    /// The interface went down: the run in progress is given up; when
    /// frames flow again, the repeat is done again.
    Recover {
        cond: usize,
        repeat: u32,
        link_up: bool,
    },
    Stopping {
        cause: Option<AbortCause>,
        ramp_done_ns: Option<u64>,
    },
    /// CiA 402 at the plan's end: disable voltage is commanded until both
    /// axes' statuswords show them disabled (or `safety.disable_timeout_ms`
    /// has passed), and only then are the nodes stopped (NMT): a drive that
    /// leaves Operational while enabled faults.
    Disabling {
        cause: Option<AbortCause>,
        since_ns: u64,
    },
}

impl State {
    pub(super) fn name(&self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Boot => "startup",
            State::Tare { .. } => "tare",
            State::Prompt { .. } => "prompt",
            State::Settle { .. } => "settle",
            State::Run { .. } => "run",
            State::Paused { .. } => "paused",
            State::Recover { .. } => "recover",
            State::Stopping { .. } | State::Disabling { .. } => "stopping",
        }
    }
}

/// Command setpoints, as last sent.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Setpoints {
    /// Drive speed setpoint, rpm.
    pub speed_rpm: f64,
    /// Brake torque setpoint, N·m.
    pub torque_nm: f64,
    /// Drive enabled.
    pub drive_enable: bool,
    /// Brake enabled.
    pub brake_enable: bool,
    /// A safe stop after an abort: the drive's own quick stop where its
    /// protocol has one.
    pub quick_stop: bool,
}

/// The sequencer's view for `/status`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SequencerStatus {
    /// The sequencer's state: `idle`, `startup`, `tare`, `prompt`, `settle`,
    /// `run`, `paused`, `recover` or `stopping`.
    pub state: &'static str,
    /// "test" or "calibration": the plan running, or the last one.
    pub plan: &'static str,
    /// File name of the plan's recording (the running plan's, or the last one's).
    pub recording: Option<String>,
    /// The condition being prompted for, settled or run.
    pub condition: Option<Condition>,
    /// Its position in the plan, from 0.
    pub condition_index: Option<usize>,
    /// Conditions in the plan.
    pub conditions: usize,
    /// The repeat being settled or run, from 0.
    pub repeat: Option<u32>,
    /// Repeats per condition.
    pub repeats: u32,
    /// Runs finished so far in this plan.
    pub runs_done: usize,
    /// Runs in the whole plan (conditions × repeats).
    pub runs_total: usize,
    /// Seconds left in the run being recorded.
    pub run_left_s: Option<f64>,
    /// Seconds the plan under way has left, worked out from the plan (the
    /// tare, each condition's ramps and settling, its runs, the stop),
    /// without the operator's time at the prompts ahead.
    pub plan_left_s: Option<f64>,
    /// Prompts the plan has still to pass, the one waiting included.
    pub prompts_left: usize,
    /// What the operator is asked to do, while a prompt waits.
    pub prompt: Option<String>,
    /// Why the last plan stopped early, and the message, if it did.
    pub last_abort: Option<(AbortCause, String)>,
    /// The latest faults, `source: message`, at most 16, oldest first.
    pub faults: Vec<String>,
    /// The setpoints as last sent.
    pub commanded: Setpoints,
    /// The drive's last reported State code (`protocol::STATE_*`).
    pub drive_state: Option<u8>,
    /// The drive's last reported fault code, 0 for none.
    pub drive_fault: Option<u16>,
    /// The brake's last reported State code (`protocol::STATE_*`).
    pub brake_state: Option<u8>,
    /// The brake's last reported fault code, 0 for none.
    pub brake_fault: Option<u16>,
    /// CiA 402 states (drive, brake), when the actuators speak CiA 402.
    pub cia402: Option<[&'static str; 2]>,
    /// The CAN interface is up.
    pub link_up: bool,
    /// The CAN controller is bus-off.
    pub bus_off: bool,
    /// The CAN controller is error-passive.
    pub error_passive: bool,
}
