//! What happens on the rig, as carried on `/rig/events`: the plan sequencer
//! writes these, segmentation reads them back in replay.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A test condition: one nominal operating point of the plan.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct Condition {
    /// Position in the plan; conditions found by steady-state detection are
    /// numbered in order of first appearance.
    pub index: u32,
    /// Nominal input shaft speed, rpm (the set point, or the rounded steady speed).
    pub speed_rpm: f64,
    /// Nominal brake torque, N·m (the set point, or the rounded steady torque).
    pub torque_nm: f64,
    /// The lateral offset is set by hand; a recording without events does
    /// not know it.
    pub offset_deg: Option<f64>,
}

/// One thing that happened on the rig, as a JSON message on `/rig/events`
/// (tagged by `type`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum RigEvent {
    /// A plan began.
    PlanStart {
        /// The rig's name (`[rig] name`).
        rig: String,
        /// Conditions in the plan.
        conditions: u32,
        /// Runs per condition.
        repeats: u32,
        /// Length of each run's acquisition, s.
        run_length_s: f64,
    },
    /// The sequencer moved to a new condition's set points.
    ConditionStart {
        /// The condition now commanded.
        condition: Condition,
    },
    /// The operator must do something by hand (the offset angle) and confirm.
    Prompt {
        /// What the operator is asked to do.
        message: String,
    },
    /// The condition's speed and torque have settled in their bands.
    SteadyReached {
        /// The condition that settled.
        condition: Condition,
    },
    /// A run's acquisition began.
    RunStart {
        /// The run's condition.
        condition: Condition,
        /// Repeat number within the condition.
        repeat: u32,
    },
    /// A run's acquisition ended normally.
    RunEnd {
        /// The run's condition.
        condition: Condition,
        /// Repeat number within the condition.
        repeat: u32,
    },
    /// A run was cut short; segmentation keeps it, flagged `aborted`.
    RunAbort {
        /// The run's condition.
        condition: Condition,
        /// Repeat number within the condition.
        repeat: u32,
        /// Why it was cut short.
        reason: String,
    },
    /// A fault recorded for the operator: one the edges saw (kernel drops,
    /// the controller's state), a CANopen problem, or a second cause while
    /// the rig is already stopping.
    Fault {
        /// What reported it (`can`, `canopen`, an abort cause's name, …).
        source: String,
        /// What happened.
        message: String,
    },
    /// Torque zeros the sequencer measured at standstill before motion
    /// (the core takes its own from the same frames; this is the record).
    Tare {
        /// Input torque zero offset, N·m.
        torque_in_zero_nm: f64,
        /// Output torque zero offset, N·m.
        torque_out_zero_nm: f64,
        /// Length of the standstill averaged, s.
        duration_s: f64,
    },
    /// The operator (or `--auto-confirm`) answered a prompt.
    OperatorConfirm {
        /// Who answered: `operator` or `auto`.
        by: String,
    },
    /// The operator paused the plan.
    Paused,
    /// The operator resumed the plan.
    Resumed,
    /// Why the plan stopped early; a safe stop follows.
    Abort {
        /// The cause.
        cause: AbortCause,
        /// What happened, in words, with its numbers.
        message: String,
    },
    /// The rig reached its safe state: brake at zero, drive ramped down and disabled.
    SafeState,
    /// The CAN interface went down or came back.
    Link {
        /// Whether the link is up.
        up: bool,
    },
    /// The plan finished or stopped.
    PlanEnd {
        /// True when every run was done; false after an abort.
        completed: bool,
    },
}

/// Every reason the sequencer stops the rig.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum AbortCause {
    /// A transducer's status reports a fault.
    SensorFault,
    /// A transducer's status reports overload.
    Overload,
    /// No complete transducer cycle for `safety.stale_abort_ms`.
    Stale,
    /// A block mean of ω_out/ω_in left the tooth ratio by
    /// `safety.ratio_abort_percent` (chain skip or snap),
    /// or the output shaft turned during the chain-off calibration.
    SpeedRatio,
    /// The drive reports a fault.
    DriveFault,
    /// The brake reports a fault.
    BrakeFault,
    /// The drive stopped itself: its command watchdog tripped.
    DriveWatchdog,
    /// The brake stopped itself: its command watchdog tripped.
    BrakeWatchdog,
    /// Our own commands went out late (the daemon stalled).
    CommandGap,
    /// The CAN controller went bus-off.
    BusOff,
    /// The operator aborted the plan.
    Operator,
    /// The daemon received a signal (TERM, INT, …).
    Signal,
    /// The recorder failed, stalled or died: the plan cannot be recorded.
    Recording,
    /// A condition did not become steady within `safety.steady_timeout_s`.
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
    /// The cause's snake-case name, as events and results spell it.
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
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct TimedEvent {
    /// When it happened: ns since the Unix epoch, on the frames' clock.
    pub t_ns: u64,
    /// What happened.
    #[serde(flatten)]
    pub event: RigEvent,
}
