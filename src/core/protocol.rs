//! The reference rig's CAN protocol (docs/design.md, "Reference rig CAN
//! protocol") by name: which DBC message and signal plays each part. The
//! DBC stays the contract for layout and scaling; these names are the one
//! place the sequencer and the virtual rig agree on what to look up.

use crate::core::dbc::{DbcLoadError, DecodeTable, SignalRef};

/// The drive's command message: speed setpoint (rpm), enable, counter.
pub const DRIVE_COMMAND: &str = "DriveCommand";
/// The brake's command message: torque setpoint (N·m), enable, counter.
pub const BRAKE_COMMAND: &str = "BrakeCommand";
/// The drive's status message: State, Fault, counter.
pub const DRIVE_STATUS: &str = "DriveStatus";
/// The brake's status message: State, Fault, counter.
pub const BRAKE_STATUS: &str = "BrakeStatus";
/// The input torque transducer's message: torque (N·m), counter, status.
pub const TORQUE_IN: &str = "TorqueIn";
/// The output torque transducer's message: torque (N·m), counter, status.
pub const TORQUE_OUT: &str = "TorqueOut";
/// The input encoder's message: speed (rpm), angle (degrees), counter, status.
pub const SPEED_IN: &str = "SpeedIn";
/// The output encoder's message: speed (rpm), angle (degrees), counter, status.
pub const SPEED_OUT: &str = "SpeedOut";

/// DriveStatus/BrakeStatus `State`: what the actuator says it is doing.
pub const STATE_DISABLED: u8 = 0;
/// Enabled and following its setpoint.
pub const STATE_ENABLED: u8 = 1;
/// Stopped by its own watchdog: commands stopped for more than 200 ms.
pub const STATE_WATCHDOG: u8 = 2;
/// Stopped on a fault; the status's Fault byte says which.
pub const STATE_FAULT: u8 = 3;

/// DriveCommand or BrakeCommand.
#[derive(Clone, Copy, Debug)]
pub struct CommandSignals {
    /// SpeedSetpoint (rpm) or TorqueSetpoint (N·m).
    pub setpoint: SignalRef,
    /// Enable: 1 enables the actuator.
    pub enable: SignalRef,
    /// Rolling counter, one step per command frame.
    pub counter: SignalRef,
}

impl CommandSignals {
    fn bind(table: &DecodeTable, message: &str, setpoint: &str) -> Result<Self, DbcLoadError> {
        Ok(CommandSignals {
            setpoint: table.signal(message, setpoint)?,
            enable: table.signal(message, "Enable")?,
            counter: table.signal(message, "Counter")?,
        })
    }

    /// The payload of one command frame.
    pub fn encode(&self, table: &DecodeTable, setpoint: f64, enable: bool, counter: u8) -> [u8; 8] {
        let mut data = [0u8; 8];
        table.encode(self.setpoint, setpoint, &mut data);
        table.encode(self.enable, if enable { 1.0 } else { 0.0 }, &mut data);
        table.encode(self.counter, f64::from(counter), &mut data);
        data
    }
}

/// DriveStatus or BrakeStatus.
#[derive(Clone, Copy, Debug)]
pub struct StatusSignals {
    /// State: one of the `STATE_*` codes.
    pub state: SignalRef,
    /// Fault: the actuator's fault code, 0 for none.
    pub fault: SignalRef,
    /// Rolling counter, one step per status frame.
    pub counter: SignalRef,
}

impl StatusSignals {
    fn bind(table: &DecodeTable, message: &str) -> Result<Self, DbcLoadError> {
        Ok(StatusSignals {
            state: table.signal(message, "State")?,
            fault: table.signal(message, "Fault")?,
            counter: table.signal(message, "Counter")?,
        })
    }

    /// (State, Fault) as sent.
    pub fn decode(&self, table: &DecodeTable, data: &[u8; 8]) -> (u8, u8) {
        (
            table.decode_bits(self.state, data) as u8,
            table.decode_bits(self.fault, data) as u8,
        )
    }

    /// The payload of one status frame (the virtual rig's side).
    pub fn encode(&self, table: &DecodeTable, state: u8, fault: u8, counter: u8) -> [u8; 8] {
        let mut data = [0u8; 8];
        table.encode(self.state, f64::from(state), &mut data);
        table.encode(self.fault, f64::from(fault), &mut data);
        table.encode(self.counter, f64::from(counter), &mut data);
        data
    }
}

/// The drive and the brake: what chainrig commands and what they report.
#[derive(Clone, Copy, Debug)]
pub struct ActuatorSignals {
    /// DriveCommand.
    pub drive: CommandSignals,
    /// BrakeCommand.
    pub brake: CommandSignals,
    /// DriveStatus.
    pub drive_status: StatusSignals,
    /// BrakeStatus.
    pub brake_status: StatusSignals,
}

impl ActuatorSignals {
    /// Binds the four actuator messages' signals by their reference-protocol names.
    pub fn bind(table: &DecodeTable) -> Result<Self, DbcLoadError> {
        Ok(ActuatorSignals {
            drive: CommandSignals::bind(table, DRIVE_COMMAND, "SpeedSetpoint")?,
            brake: CommandSignals::bind(table, BRAKE_COMMAND, "TorqueSetpoint")?,
            drive_status: StatusSignals::bind(table, DRIVE_STATUS)?,
            brake_status: StatusSignals::bind(table, BRAKE_STATUS)?,
        })
    }
}

/// TorqueIn or TorqueOut.
#[derive(Clone, Copy, Debug)]
pub struct TorqueSignals {
    /// Torque, N·m.
    pub torque: SignalRef,
    /// Rolling counter.
    pub counter: SignalRef,
    /// Status bits (overload, fault).
    pub status: SignalRef,
}

/// SpeedIn or SpeedOut.
#[derive(Clone, Copy, Debug)]
pub struct SpeedSignals {
    /// Shaft speed, rpm.
    pub speed: SignalRef,
    /// Shaft angle, degrees.
    pub angle: SignalRef,
    /// Rolling counter.
    pub counter: SignalRef,
    /// Status bits (overload, fault).
    pub status: SignalRef,
}

/// The transducers as the reference protocol sends them: what the virtual
/// rig encodes. The measurement reads them through the config's signal
/// roles instead, so a rig with other transducers needs no code.
#[derive(Clone, Copy, Debug)]
pub struct TransducerSignals {
    /// Input, output.
    pub torque: [TorqueSignals; 2],
    /// Input, output.
    pub speed: [SpeedSignals; 2],
}

impl TransducerSignals {
    /// Binds the four transducer messages' signals by their reference-protocol names.
    pub fn bind(table: &DecodeTable) -> Result<Self, DbcLoadError> {
        let torque = |m: &str| -> Result<TorqueSignals, DbcLoadError> {
            Ok(TorqueSignals {
                torque: table.signal(m, "Torque")?,
                counter: table.signal(m, "Counter")?,
                status: table.signal(m, "Status")?,
            })
        };
        let speed = |m: &str| -> Result<SpeedSignals, DbcLoadError> {
            Ok(SpeedSignals {
                speed: table.signal(m, "Speed")?,
                angle: table.signal(m, "Angle")?,
                counter: table.signal(m, "Counter")?,
                status: table.signal(m, "Status")?,
            })
        };
        Ok(TransducerSignals {
            torque: [torque(TORQUE_IN)?, torque(TORQUE_OUT)?],
            speed: [speed(SPEED_IN)?, speed(SPEED_OUT)?],
        })
    }
}
