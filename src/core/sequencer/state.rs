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
    pub speed_rpm: f64,
    pub torque_nm: f64,
    pub drive_enable: bool,
    pub brake_enable: bool,
    /// A safe stop after an abort: the drive's own quick stop where its
    /// protocol has one.
    pub quick_stop: bool,
}

/// The sequencer's view for `/status`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SequencerStatus {
    pub state: &'static str,
    /// "test" or "calibration": the plan running, or the last one.
    pub plan: &'static str,
    pub recording: Option<String>,
    pub condition: Option<Condition>,
    pub condition_index: Option<usize>,
    pub conditions: usize,
    pub repeat: Option<u32>,
    pub repeats: u32,
    pub runs_done: usize,
    pub runs_total: usize,
    pub prompt: Option<String>,
    pub last_abort: Option<(AbortCause, String)>,
    pub faults: Vec<String>,
    pub commanded: Setpoints,
    pub drive_state: Option<u8>,
    pub drive_fault: Option<u16>,
    pub brake_state: Option<u8>,
    pub brake_fault: Option<u16>,
    /// CiA 402 states (drive, brake), when the actuators speak CiA 402.
    pub cia402: Option<[&'static str; 2]>,
    pub link_up: bool,
    pub bus_off: bool,
    pub error_passive: bool,
}
