//! The drive and the brake behind one protocol-neutral face: the
//! sequencer hands over setpoints and enables and gets back a neutral
//! status (disabled / enabled / watchdog / fault with a code); the rig
//! config says which protocol carries them. The reference protocol's
//! DriveCommand/BrakeCommand and DriveStatus/BrakeStatus, or CiA 402
//! nodes: controlword/statusword through the state machine, the target in
//! the mode the config names, the actual value and error code back, all
//! through the DBC's RPDO and TPDO signals.

use crate::config::{ActuatorProtocol, Cia402Axis, RigConfig, SdoWrite};
use crate::core::canopen::cia402::{self, State402, Want};
use crate::core::dbc::{DbcLoadError, DecodeTable, SignalRef};
use crate::core::frame::Frame;
use crate::core::protocol::{
    ActuatorSignals, STATE_DISABLED, STATE_ENABLED, STATE_FAULT, STATE_WATCHDOG,
};

/// Which actuator: the drive (input shaft speed) or the brake (output torque).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The drive motor on the input shaft, commanded in speed.
    Drive,
    /// The brake on the output shaft, commanded in torque.
    Brake,
}

impl Side {
    /// The side's lower-case name, as messages and the status page spell it.
    pub fn name(self) -> &'static str {
        match self {
            Side::Drive => "drive",
            Side::Brake => "brake",
        }
    }
}

/// What an actuator says, in the reference protocol's terms (its
/// `State` codes) whatever protocol carried it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisStatus {
    /// The actuator's state as a reference-protocol `State` code
    /// (`STATE_DISABLED`, `STATE_ENABLED`, `STATE_WATCHDOG`, `STATE_FAULT`).
    pub state: u8,
    /// 0: none. Reference: its Fault byte; CiA 402: the error code 0x603F.
    pub fault: u16,
}

/// What the sequencer wants of both actuators at one command tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demand {
    /// Drive speed setpoint, rpm.
    pub speed_rpm: f64,
    /// Brake torque setpoint, N·m.
    pub torque_nm: f64,
    /// Enable the drive.
    pub drive_enable: bool,
    /// Enable the brake.
    pub brake_enable: bool,
    /// An abort: the drive stops on its own quick-stop ramp where the
    /// protocol has one; the reference protocol ramps the setpoint.
    pub quick_stop: bool,
}

/// Why the actuators could not be bound to the DBC and the config.
#[derive(Debug, thiserror::Error)]
pub enum ActuatorError {
    /// The DBC lacks a signal of the reference protocol.
    #[error("actuators: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] DbcLoadError),
    /// An `[actuators]` signal name that is not `Message.Signal`.
    #[error("{file}: key `actuators.{side}.{key}`: expected `Message.Signal`, found \"{found}\"")]
    Name {
        /// The config's file name.
        file: String,
        /// `drive` or `brake`.
        side: &'static str,
        /// The `[actuators.<side>]` key (`controlword`, `target`, …).
        key: &'static str,
        /// The value as written.
        found: String,
    },
    /// An `[actuators]` signal the DBC does not have, or cannot carry.
    #[error("{file}: key `actuators.{side}.{key}`: {source}")]
    Signal {
        /// The config's file name.
        file: String,
        /// `drive` or `brake`.
        side: &'static str,
        /// The `[actuators.<side>]` key (`controlword`, `target`, …).
        key: &'static str,
        /// What the DBC lookup found wrong.
        source: DbcLoadError,
    },
}

#[derive(Debug, Clone)]
struct Axis402 {
    side: Side,
    cw: SignalRef,
    target: SignalRef,
    sw: SignalRef,
    err: Option<SignalRef>,
    status_id: u32,
    /// Physical setpoint → the target signal's unit (‰ of rated torque
    /// for a brake; 1 when the DBC carries the unit itself).
    to_target: f64,
    state: State402,
    error_code: u16,
    last_cw: u16,
    /// Fault resets still allowed in this plan's start.
    resets_left: u8,
    /// When its statusword was last received, on the sequencer's clock.
    heard_ns: Option<u64>,
    /// Its node's `heartbeat_timeout_ms`: a statusword older than this
    /// says nothing of the state the axis is in now.
    silent_after_ns: u64,
}

#[derive(Debug, Clone)]
enum Kind {
    Reference {
        sig: ActuatorSignals,
        ids: [u32; 2],
        counters: [u8; 2],
    },
    Cia402 {
        axes: [Axis402; 2],
        fault_reset: bool,
    },
}

/// The drive and the brake behind one neutral face: setpoints and enables
/// in as command frames, status frames out as [`AxisStatus`], whatever
/// protocol (reference or CiA 402) the config names.
#[derive(Debug, Clone)]
pub struct Actuators {
    table: DecodeTable,
    kind: Kind,
}

fn bind(
    table: &DecodeTable,
    file: &str,
    side: &'static str,
    key: &'static str,
    name: &str,
) -> Result<SignalRef, ActuatorError> {
    let (m, s) = name
        .split_once('.')
        .filter(|(m, s)| !m.is_empty() && !s.is_empty())
        .ok_or_else(|| ActuatorError::Name {
            file: file.into(),
            side,
            key,
            found: name.into(),
        })?;
    table.signal(m, s).map_err(|source| ActuatorError::Signal {
        file: file.into(),
        side,
        key,
        source,
    })
}

impl Actuators {
    /// Binds the actuators' signals in the DBC for the config's protocol;
    /// `file` names the config in errors.
    pub fn new(
        table: &DecodeTable,
        config: &RigConfig,
        file: &str,
    ) -> Result<Actuators, ActuatorError> {
        let a = &config.actuators;
        let kind = match a.protocol {
            ActuatorProtocol::Reference => {
                let sig = ActuatorSignals::bind(table)?;
                Kind::Reference {
                    ids: [
                        table.message_id(sig.drive_status.state),
                        table.message_id(sig.brake_status.state),
                    ],
                    sig,
                    counters: [0; 2],
                }
            }
            ActuatorProtocol::Cia402 => {
                let axis = |side: Side, x: &Cia402Axis| -> Result<Axis402, ActuatorError> {
                    let n = side.name();
                    let sw = bind(table, file, n, "statusword", &x.statusword)?;
                    Ok(Axis402 {
                        side,
                        cw: bind(table, file, n, "controlword", &x.controlword)?,
                        target: bind(table, file, n, "target", &x.target)?,
                        sw,
                        err: x
                            .error_code
                            .as_deref()
                            .map(|e| bind(table, file, n, "error_code", e))
                            .transpose()?,
                        status_id: table.message_id(sw),
                        to_target: match (side, x.rated_torque_nm) {
                            (Side::Brake, Some(r)) => 1000.0 / r,
                            _ => 1.0,
                        },
                        state: State402::NotReadyToSwitchOn,
                        error_code: 0,
                        last_cw: 0,
                        resets_left: 0,
                        heard_ns: None,
                        silent_after_ns: config
                            .canopen
                            .as_ref()
                            .and_then(|co| co.node(&x.node))
                            .map_or(u64::MAX, |n| {
                                crate::math::units::ms_to_ns(n.heartbeat_timeout_ms)
                            }),
                    })
                };
                let (d, b) = (
                    a.drive.as_ref().expect("validated with the config"),
                    a.brake.as_ref().expect("validated with the config"),
                );
                // Validated too: `actual` must name a signal.
                bind(table, file, "drive", "actual", &d.actual)?;
                bind(table, file, "brake", "actual", &b.actual)?;
                Kind::Cia402 {
                    axes: [axis(Side::Drive, d)?, axis(Side::Brake, b)?],
                    fault_reset: a.fault_reset,
                }
            }
        };
        Ok(Actuators {
            table: table.clone(),
            kind,
        })
    }

    /// What CiA 402 axes need written at start, per node: the mode, the
    /// drive's own limits, the rated torque, and the heartbeat consumer
    /// watching chainrig. Nothing for the reference protocol.
    pub fn startup_writes(&self, config: &RigConfig) -> Vec<(String, SdoWrite)> {
        let (Kind::Cia402 { axes, .. }, Some(co)) = (&self.kind, &config.canopen) else {
            return Vec::new();
        };
        let a = &config.actuators;
        let mut out = Vec::new();
        for (x, ax) in [
            (a.drive.as_ref().expect("validated"), &axes[0]),
            (a.brake.as_ref().expect("validated"), &axes[1]),
        ] {
            let w = |index: u16, sub: u8, size: u8, value: i64| SdoWrite {
                index,
                sub,
                size,
                value,
                check: true,
            };
            let node = x.node.clone();
            out.push((node.clone(), w(0x6060, 0, 1, i64::from(x.mode.code()))));
            if let Some(v) = x.max_profile_velocity_rpm {
                // In the target signal's increments, as the drive counts them.
                let mut buf = [0u8; 8];
                self.table.encode(ax.target, v, &mut buf);
                let raw = self.table.decode_bits(ax.target, &buf) as i64;
                out.push((node.clone(), w(0x607F, 0, 4, raw)));
            }
            if let Some(p) = x.max_torque_permille {
                out.push((node.clone(), w(0x6072, 0, 2, i64::from(p))));
            }
            if let Some(r) = x.rated_torque_nm {
                out.push((node.clone(), w(0x6076, 0, 4, (r * 1000.0).round() as i64)));
            }
            let consumer =
                (i64::from(co.master_node_id) << 16) | i64::from(x.heartbeat_consumer_ms);
            out.push((node, w(0x1016, 1, 4, consumer)));
        }
        out
    }

    /// A plan begins: a CiA 402 axis found in Fault may be reset (three
    /// tries) if the config allows it.
    pub fn begin_plan(&mut self) {
        if let Kind::Cia402 { axes, fault_reset } = &mut self.kind {
            for a in axes {
                a.resets_left = if *fault_reset { 3 } else { 0 };
            }
        }
    }

    /// The two command frames of one tick: the brake's first where the
    /// order matters (a quick stop releases the brake before the drive).
    pub fn commands(&mut self, now_ns: u64, d: &Demand) -> [Frame; 2] {
        let table = &self.table;
        match &mut self.kind {
            Kind::Reference { sig, counters, .. } => {
                let mut out = [Frame::default(); 2];
                for (k, sigs, value, enable) in [
                    (0, sig.drive, d.speed_rpm, d.drive_enable),
                    (1, sig.brake, d.torque_nm, d.brake_enable),
                ] {
                    counters[k] = counters[k].wrapping_add(1);
                    out[k] = Frame {
                        data: sigs.encode(table, value, enable, counters[k]),
                        ..table.empty_frame(sigs.setpoint, now_ns)
                    };
                }
                out
            }
            Kind::Cia402 { axes, .. } => {
                let mut out = [Frame::default(); 2];
                for (slot, k) in [(0usize, 1usize), (1, 0)] {
                    let a = &mut axes[k];
                    let (enable, value) = match a.side {
                        Side::Drive => (d.drive_enable, d.speed_rpm),
                        Side::Brake => (d.brake_enable, d.torque_nm),
                    };
                    let want = match (enable, d.quick_stop && a.side == Side::Drive) {
                        (true, true) => Want::QuickStop,
                        (true, false) => Want::Enabled,
                        (false, _) => Want::Disabled,
                    };
                    let reset = a.resets_left > 0;
                    let cw = cia402::controlword(a.state, want, reset, a.last_cw);
                    if cw & cia402::CW_FAULT_RESET != 0 {
                        a.resets_left -= 1;
                    }
                    a.last_cw = cw;
                    let target = if want == Want::Enabled && a.state == State402::OperationEnabled {
                        value * a.to_target
                    } else {
                        0.0
                    };
                    let mut f = table.empty_frame(a.cw, now_ns);
                    table.encode(a.cw, f64::from(cw), &mut f.data);
                    table.encode(a.target, target, &mut f.data);
                    out[slot] = f;
                }
                out
            }
        }
    }

    /// A frame that carries an actuator's status, decoded to the neutral
    /// form; `now_ns` is the sequencer's clock.
    pub fn on_frame(&mut self, f: &Frame, now_ns: u64) -> Option<(Side, AxisStatus)> {
        let table = &self.table;
        match &mut self.kind {
            Kind::Reference { sig, ids, .. } => {
                let (side, sigs) = if f.id == ids[0] {
                    (Side::Drive, sig.drive_status)
                } else if f.id == ids[1] {
                    (Side::Brake, sig.brake_status)
                } else {
                    return None;
                };
                let (state, fault) = sigs.decode(table, &f.data);
                Some((
                    side,
                    AxisStatus {
                        state,
                        fault: u16::from(fault),
                    },
                ))
            }
            Kind::Cia402 { axes, .. } => {
                let a = axes.iter_mut().find(|a| a.status_id == f.id)?;
                if f.dlc != table.expected_dlc(a.sw) {
                    return None;
                }
                let sw = table.decode_bits(a.sw, &f.data) as u16;
                a.state = State402::from_statusword(sw);
                a.heard_ns = Some(now_ns);
                if a.state == State402::OperationEnabled {
                    // Reset only what was found at start, never a fault of the plan.
                    a.resets_left = 0;
                }
                a.error_code = a.err.map_or(0, |e| table.decode_bits(e, &f.data) as u16);
                let faulted = matches!(a.state, State402::Fault | State402::FaultReactionActive);
                let status = if faulted && a.resets_left > 0 {
                    // Being reset at plan start: not a fault yet.
                    AxisStatus {
                        state: STATE_DISABLED,
                        fault: 0,
                    }
                } else if faulted && a.error_code == 0x8130 {
                    // Its heartbeat consumer stopped it: chainrig's heartbeat was missing.
                    AxisStatus {
                        state: STATE_WATCHDOG,
                        fault: 0,
                    }
                } else if faulted {
                    AxisStatus {
                        state: STATE_FAULT,
                        fault: if a.error_code == 0 {
                            0xFFFF
                        } else {
                            a.error_code
                        },
                    }
                } else if a.state == State402::OperationEnabled {
                    AxisStatus {
                        state: STATE_ENABLED,
                        fault: 0,
                    }
                } else {
                    AxisStatus {
                        state: STATE_DISABLED,
                        fault: 0,
                    }
                };
                Some((a.side, status))
            }
        }
    }

    /// The abort message for an actuator's fault.
    pub fn fault_text(&self, side: Side, code: u16) -> String {
        match &self.kind {
            Kind::Reference { .. } => format!("{} reports fault code {code}", side.name()),
            Kind::Cia402 { fault_reset, .. } => {
                let what = if code == 0xFFFF {
                    "no error code".to_string()
                } else {
                    format!(
                        "error code {code:#06x} ({})",
                        crate::core::canopen::emcy::code_text(code)
                    )
                };
                format!(
                    "{} reports CiA 402 state fault, {what}{}",
                    side.name(),
                    if *fault_reset {
                        ""
                    } else {
                        " (actuators.fault_reset = false: not reset)"
                    }
                )
            }
        }
    }

    /// The abort message when an actuator stopped itself on its watchdog.
    pub fn watchdog_text(&self, side: Side) -> String {
        match &self.kind {
            Kind::Reference { .. } => format!(
                "{} reports its command watchdog tripped (State {STATE_WATCHDOG})",
                side.name()
            ),
            Kind::Cia402 { .. } => format!(
                "{} stopped by its heartbeat consumer (0x1016, error code 0x8130): chainrig's heartbeat was missing",
                side.name()
            ),
        }
    }

    /// The CiA 402 state of each axis at `now_ns`, for the status page:
    /// "unknown" for an axis not heard from within its node's heartbeat
    /// timeout (its last statusword says nothing of now).
    pub fn states_402(&self, now_ns: u64) -> Option<[&'static str; 2]> {
        match &self.kind {
            Kind::Cia402 { axes, .. } => Some(axes.each_ref().map(|a| match a.heard_ns {
                Some(t) if now_ns.saturating_sub(t) <= a.silent_after_ns => a.state.name(),
                _ => "unknown",
            })),
            Kind::Reference { .. } => None,
        }
    }

    /// Both axes are seen without power on the motor (CiA 402: switch on
    /// disabled, ready to switch on, not ready, or fault), so that their
    /// nodes may leave Operational; always for the reference protocol,
    /// which has no such state machine.
    pub fn all_disabled(&self) -> bool {
        match &self.kind {
            Kind::Cia402 { axes, .. } => axes.iter().all(|a| {
                matches!(
                    a.state,
                    State402::NotReadyToSwitchOn
                        | State402::SwitchOnDisabled
                        | State402::ReadyToSwitchOn
                        | State402::Fault
                )
            }),
            Kind::Reference { .. } => true,
        }
    }
}
