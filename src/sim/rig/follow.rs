//! The actuators' state when the rig follows commands from outside (the
//! real-time `rig-sim`), and the faults injected into it.

/// One of the rig's two actuators; the discriminant indexes per-actuator arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actuator {
    /// The drive motor on the input shaft.
    Drive = 0,
    /// The brake on the output shaft.
    Brake = 1,
}

/// The virtual drive's own acceleration limit (follower mode): well above
/// the plan's ramps, so it only shows when the drive restarts.
pub const DRIVE_ACCEL_RPM_PER_S: f64 = 600.0;

/// The actuators' state when the rig follows DriveCommand and BrakeCommand
/// (the real-time `rig-sim`), and the faults injected into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowState {
    /// DriveCommand Enable, as last received.
    pub drive_enable: bool,
    /// DriveCommand SpeedSetpoint, as last received, rpm.
    pub speed_setpoint_rpm: f64,
    /// BrakeCommand Enable, as last received.
    pub brake_enable: bool,
    /// BrakeCommand TorqueSetpoint, as last received, N·m.
    pub torque_setpoint_nm: f64,
    /// DriveStatus/BrakeStatus `State` as sent (see `rig-sim`'s codes).
    pub drive_state: u8,
    /// BrakeStatus `State` as sent.
    pub brake_state: u8,
    /// DriveStatus `Fault` code, 0 for none (fault injection).
    pub drive_fault: u8,
    /// BrakeStatus `Fault` code, 0 for none (fault injection).
    pub brake_fault: u8,
    /// TorqueIn status bit 1 (fault).
    pub sensor_fault: bool,
    /// TorqueIn status bit 0 (overload).
    pub sensor_overload: bool,
    /// SpeedIn frames stop.
    pub stale_speed_in: bool,
    /// ω_out/(ω_in·ratio): 1 normally; less when the chain skips or snaps.
    pub output_speed_factor: f64,
    /// The lateral offset the rig is set to, degrees.
    pub offset_deg: f64,
    /// Transducer frames lost on top of the truth's noise.
    pub extra_drop_probability: f64,
}

impl Default for FollowState {
    fn default() -> Self {
        FollowState {
            drive_enable: false,
            speed_setpoint_rpm: 0.0,
            brake_enable: false,
            torque_setpoint_nm: 0.0,
            drive_state: 0,
            brake_state: 0,
            drive_fault: 0,
            brake_fault: 0,
            sensor_fault: false,
            sensor_overload: false,
            stale_speed_in: false,
            output_speed_factor: 1.0,
            offset_deg: 0.0,
            extra_drop_probability: 0.0,
        }
    }
}
