//! CiA 402 (drives and motion control): the statusword's states and the
//! controlword that moves the state machine one step towards where
//! chainrig wants it. Chainrig's side only; the virtual drive has its own.

/// The power state machine's states, from the statusword.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State402 {
    /// Not ready to switch on: the device is initialising.
    NotReadyToSwitchOn,
    /// Switch on disabled: waiting for a shutdown command.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on: power stage on, not following the target.
    SwitchedOn,
    /// Operation enabled: following the target.
    OperationEnabled,
    /// Quick stop active: decelerating on the drive's own ramp.
    QuickStopActive,
    /// Fault reaction active: the drive is reacting to a fault.
    FaultReactionActive,
    /// Fault: stopped, power off, until a fault reset.
    Fault,
}

impl State402 {
    /// CiA 402 table 30: bits 0–3, 5 and 6 of the statusword.
    pub fn from_statusword(sw: u16) -> State402 {
        match sw & 0x6F {
            0x00 | 0x20 => State402::NotReadyToSwitchOn,
            0x40 | 0x60 => State402::SwitchOnDisabled,
            0x21 => State402::ReadyToSwitchOn,
            0x23 => State402::SwitchedOn,
            0x27 => State402::OperationEnabled,
            0x07 => State402::QuickStopActive,
            0x0F | 0x2F => State402::FaultReactionActive,
            0x08 | 0x28 => State402::Fault,
            _ => {
                if sw & 0x08 != 0 {
                    State402::Fault
                } else {
                    State402::NotReadyToSwitchOn
                }
            }
        }
    }

    /// The statusword a device in this state sends (bit 4 voltage
    /// enabled and bit 9 remote set where they apply).
    pub fn statusword(self) -> u16 {
        let base = match self {
            State402::NotReadyToSwitchOn => 0x00,
            State402::SwitchOnDisabled => 0x40,
            State402::ReadyToSwitchOn => 0x21,
            State402::SwitchedOn => 0x23,
            State402::OperationEnabled => 0x27,
            State402::QuickStopActive => 0x07,
            State402::FaultReactionActive => 0x0F,
            State402::Fault => 0x08,
        };
        let voltage = if matches!(
            self,
            State402::SwitchedOn | State402::OperationEnabled | State402::QuickStopActive
        ) {
            0x10
        } else {
            0
        };
        base | voltage | 0x200
    }

    /// The state's name as CiA 402 writes it, for messages and `/status`.
    pub fn name(self) -> &'static str {
        match self {
            State402::NotReadyToSwitchOn => "not ready to switch on",
            State402::SwitchOnDisabled => "switch on disabled",
            State402::ReadyToSwitchOn => "ready to switch on",
            State402::SwitchedOn => "switched on",
            State402::OperationEnabled => "operation enabled",
            State402::QuickStopActive => "quick stop active",
            State402::FaultReactionActive => "fault reaction active",
            State402::Fault => "fault",
        }
    }
}

/// Controlword commands (CiA 402 table 28).
pub const CW_DISABLE_VOLTAGE: u16 = 0x0000;
/// Quick stop.
pub const CW_QUICK_STOP: u16 = 0x0002;
/// Shutdown: to ready to switch on.
pub const CW_SHUTDOWN: u16 = 0x0006;
/// Switch on: to switched on.
pub const CW_SWITCH_ON: u16 = 0x0007;
/// Enable operation: to operation enabled.
pub const CW_ENABLE_OPERATION: u16 = 0x000F;
/// Fault reset, on the rising edge of bit 7.
pub const CW_FAULT_RESET: u16 = 0x0080;

/// What chainrig asks of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Want {
    /// Power off (after a quick stop or a finished ramp).
    Disabled,
    /// Operation enabled, following the target.
    Enabled,
    /// Decelerate on the drive's own quick-stop ramp.
    QuickStop,
}

/// The controlword that takes an axis in `state` one step towards `want`.
/// A fault is reset only when `reset` allows it (plan start), and then
/// only on the rising edge of bit 7: `last` is the controlword sent before.
pub fn controlword(state: State402, want: Want, reset: bool, last: u16) -> u16 {
    use State402::*;
    match (state, want) {
        (Fault, _) if reset && want == Want::Enabled => {
            if last & CW_FAULT_RESET != 0 {
                CW_DISABLE_VOLTAGE
            } else {
                CW_FAULT_RESET
            }
        }
        (Fault | FaultReactionActive, _) => CW_DISABLE_VOLTAGE,
        (_, Want::Disabled) => CW_DISABLE_VOLTAGE,
        (OperationEnabled | QuickStopActive, Want::QuickStop) => CW_QUICK_STOP,
        (_, Want::QuickStop) => CW_DISABLE_VOLTAGE,
        (NotReadyToSwitchOn | SwitchOnDisabled | QuickStopActive, Want::Enabled) => CW_SHUTDOWN,
        (ReadyToSwitchOn, Want::Enabled) => CW_SWITCH_ON,
        (SwitchedOn | OperationEnabled, Want::Enabled) => CW_ENABLE_OPERATION,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuswords_round_trip_through_their_states() {
        use State402::*;
        for s in [
            NotReadyToSwitchOn,
            SwitchOnDisabled,
            ReadyToSwitchOn,
            SwitchedOn,
            OperationEnabled,
            QuickStopActive,
            FaultReactionActive,
            Fault,
        ] {
            assert_eq!(State402::from_statusword(s.statusword()), s, "{s:?}");
        }
        // CiA 402 examples: 0x0250 switch on disabled, 0x0237 operation enabled.
        assert_eq!(State402::from_statusword(0x0250), SwitchOnDisabled);
        assert_eq!(State402::from_statusword(0x0237), OperationEnabled);
        assert_eq!(State402::from_statusword(0x0218), Fault);
    }

    #[test]
    fn the_enable_sequence_is_shutdown_switch_on_enable_operation() {
        use State402::*;
        let seq: Vec<u16> = [
            SwitchOnDisabled,
            ReadyToSwitchOn,
            SwitchedOn,
            OperationEnabled,
        ]
        .iter()
        .map(|&s| controlword(s, Want::Enabled, false, 0))
        .collect();
        assert_eq!(seq, [0x06, 0x07, 0x0F, 0x0F]);
        // A fault stays a fault unless the config allows a reset; the reset is an edge.
        assert_eq!(controlword(Fault, Want::Enabled, false, 0), 0x00);
        assert_eq!(controlword(Fault, Want::Enabled, true, 0x00), 0x80);
        assert_eq!(controlword(Fault, Want::Enabled, true, 0x80), 0x00);
        assert_eq!(
            controlword(OperationEnabled, Want::QuickStop, false, 0x0F),
            0x02
        );
        assert_eq!(
            controlword(OperationEnabled, Want::Disabled, false, 0x0F),
            0x00
        );
    }
}
