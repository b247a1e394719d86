//! The reference rig's CAN protocol (docs/design.md, "Reference rig CAN
//! protocol") by name: which DBC message and signal plays each part. The
//! DBC stays the contract for layout and scaling; these names are the one
//! place the sequencer and the virtual rig agree on what to look up.

use crate::core::dbc::{DbcLoadError, DecodeTable, SignalRef};

pub const DRIVE_COMMAND: &str = "DriveCommand";
pub const BRAKE_COMMAND: &str = "BrakeCommand";
pub const DRIVE_STATUS: &str = "DriveStatus";
pub const BRAKE_STATUS: &str = "BrakeStatus";
pub const TORQUE_IN: &str = "TorqueIn";
pub const TORQUE_OUT: &str = "TorqueOut";
pub const SPEED_IN: &str = "SpeedIn";
pub const SPEED_OUT: &str = "SpeedOut";

/// DriveStatus/BrakeStatus `State`: what the actuator says it is doing.
pub const STATE_DISABLED: u8 = 0;
pub const STATE_ENABLED: u8 = 1;
/// Stopped by its own watchdog: commands stopped for more than 200 ms.
pub const STATE_WATCHDOG: u8 = 2;
pub const STATE_FAULT: u8 = 3;

/// DriveCommand or BrakeCommand.
#[derive(Clone, Copy, Debug)]
pub struct CommandSignals {
    /// SpeedSetpoint (rpm) or TorqueSetpoint (N·m).
    pub setpoint: SignalRef,
    pub enable: SignalRef,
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
    pub state: SignalRef,
    pub fault: SignalRef,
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
    pub drive: CommandSignals,
    pub brake: CommandSignals,
    pub drive_status: StatusSignals,
    pub brake_status: StatusSignals,
}

impl ActuatorSignals {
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
    pub torque: SignalRef,
    pub counter: SignalRef,
    pub status: SignalRef,
}

/// SpeedIn or SpeedOut.
#[derive(Clone, Copy, Debug)]
pub struct SpeedSignals {
    pub speed: SignalRef,
    pub angle: SignalRef,
    pub counter: SignalRef,
    pub status: SignalRef,
}

/// The transducers as the reference protocol sends them: what the virtual
/// rig encodes. The measurement reads them through the config's signal
/// roles instead, so a rig with other transducers needs no code.
#[derive(Clone, Copy, Debug)]
pub struct TransducerSignals {
    /// Input, output.
    pub torque: [TorqueSignals; 2],
    pub speed: [SpeedSignals; 2],
}

impl TransducerSignals {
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
