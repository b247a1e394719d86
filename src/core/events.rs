//! What happens on the rig, as carried on `/rig/events`: the plan sequencer
//! writes these, segmentation reads them back in replay.

use serde::{Deserialize, Serialize};

/// A test condition: one nominal operating point of the plan.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Condition {
    /// Position in the plan; conditions found by steady-state detection are
    /// numbered in order of first appearance.
    pub index: u32,
    pub speed_rpm: f64,
    pub torque_nm: f64,
    /// The lateral offset is set by hand; a recording without events does
    /// not know it.
    pub offset_deg: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum RigEvent {
    PlanStart {
        rig: String,
        conditions: u32,
        repeats: u32,
        run_length_s: f64,
    },
    ConditionStart {
        condition: Condition,
    },
    /// The operator must do something by hand (the offset angle) and confirm.
    Prompt {
        message: String,
    },
    SteadyReached {
        condition: Condition,
    },
    RunStart {
        condition: Condition,
        repeat: u32,
    },
    RunEnd {
        condition: Condition,
        repeat: u32,
    },
    RunAbort {
        condition: Condition,
        repeat: u32,
        reason: String,
    },
    Fault {
        source: String,
        message: String,
    },
    /// Torque zeros the sequencer measured at standstill before motion
    /// (the core takes its own from the same frames; this is the record).
    Tare {
        torque_in_zero_nm: f64,
        torque_out_zero_nm: f64,
        duration_s: f64,
    },
    /// The operator (or `--auto-confirm`) answered a prompt.
    OperatorConfirm {
        by: String,
    },
    Paused,
    Resumed,
    /// Why the plan stopped early; a safe stop follows.
    Abort {
        cause: AbortCause,
        message: String,
    },
    /// The rig reached its safe state: brake at zero, drive ramped down and disabled.
    SafeState,
    /// The CAN interface went down or came back.
    Link {
        up: bool,
    },
    PlanEnd {
        completed: bool,
    },
}

/// Every reason the sequencer stops the rig.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AbortCause {
    SensorFault,
    Overload,
    Stale,
    SpeedRatio,
    DriveFault,
    BrakeFault,
    /// The drive stopped itself: its command watchdog tripped.
    DriveWatchdog,
    BrakeWatchdog,
    /// Our own commands went out late (the daemon stalled).
    CommandGap,
    BusOff,
    Operator,
    Signal,
    Recording,
    SteadyTimeout,
    /// The torque zero at standstill is beyond its limit: a sensor problem.
    ZeroOutOfLimit,
    /// CANopen start-up failed: a node did not boot, an SDO write was
    /// refused or timed out, a value read back differs.
    Startup,
    /// A CANopen node's heartbeat is missing.
    HeartbeatLost,
    /// A CANopen node rebooted or left operational mid-plan.
    NodeReset,
    /// A CANopen emergency message from a transducer.
    Emergency,
}

impl AbortCause {
    pub fn as_str(self) -> &'static str {
        match self {
            AbortCause::SensorFault => "sensor_fault",
            AbortCause::Overload => "overload",
            AbortCause::Stale => "stale",
            AbortCause::SpeedRatio => "speed_ratio",
            AbortCause::DriveFault => "drive_fault",
            AbortCause::BrakeFault => "brake_fault",
            AbortCause::DriveWatchdog => "drive_watchdog",
            AbortCause::BrakeWatchdog => "brake_watchdog",
            AbortCause::CommandGap => "command_gap",
            AbortCause::BusOff => "bus_off",
            AbortCause::Operator => "operator",
            AbortCause::Signal => "signal",
            AbortCause::Recording => "recording",
            AbortCause::SteadyTimeout => "steady_timeout",
            AbortCause::ZeroOutOfLimit => "zero_out_of_limit",
            AbortCause::Startup => "startup",
            AbortCause::HeartbeatLost => "heartbeat_lost",
            AbortCause::NodeReset => "node_reset",
            AbortCause::Emergency => "emergency",
        }
    }
}

/// An event with the time it happened (nanoseconds, the frames' clock).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TimedEvent {
    pub t_ns: u64,
    #[serde(flatten)]
    pub event: RigEvent,
}
