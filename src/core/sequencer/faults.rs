//! Everything that stops the rig: aborts from the edges and the rig,
//! faults recorded while stopping (each cause once), the link, the
//! controller's error states, the actuators' own faults and watchdogs,
//! and our own command gap.

use crate::core::actuator::{AxisStatus, Side};
use crate::core::events::{AbortCause, RigEvent};
use crate::core::frame::{
    CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED, Frame,
};
use crate::core::protocol::{STATE_DISABLED, STATE_FAULT, STATE_WATCHDOG};
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::state::State;
use crate::core::sequencer::status::MAX_FAULTS_SHOWN;
use crate::math::units::{MS_PER_NS, ms_to_ns};

impl Sequencer {
    pub(super) fn fault(&mut self, t_ns: u64, source: &str, message: String) {
        if self.faults.len() == MAX_FAULTS_SHOWN {
            self.faults.remove(0);
        }
        self.faults.push(format!("{source}: {message}"));
        self.event(
            t_ns,
            RigEvent::Fault {
                source: source.into(),
                message,
            },
        );
    }
    /// An abort from the edges (a signal, the recorder failing): stop the
    /// rig safely, as for any other cause.
    pub fn handle_abort(&mut self, t_ns: u64, cause: AbortCause, message: String) {
        let now = self.clock(t_ns);
        self.abort(now, cause, message);
    }
    /// Stop the rig safely: brake to zero now, drive ramped down then
    /// disabled, the reason recorded. A second cause while stopping is
    /// recorded as a fault.
    pub(super) fn abort(&mut self, t_ns: u64, cause: AbortCause, message: String) {
        match self.state {
            State::Idle => return,
            State::Stopping { cause: Some(_), .. } | State::Disabling { .. } => {
                if !self.stop_causes.contains(&cause) {
                    self.stop_causes.push(cause);
                    self.fault(t_ns, cause.as_str(), message);
                }
                return;
            }
            State::Run { cond, repeat, .. } => self.run_abort(t_ns, cond, repeat, cause.as_str()),
            _ => {}
        }
        self.stop_causes.clear();
        self.stop_causes.push(cause);
        self.last_abort = Some((cause, message.clone()));
        let booting = self.state == State::Boot;
        self.event(t_ns, RigEvent::Abort { cause, message });
        if booting {
            // Nothing was started, nothing moves: safe as it stands.
            self.finish_plan(t_ns, Some(cause));
            return;
        }
        self.target = (0.0, 0.0);
        self.commanded.torque_nm = 0.0;
        self.commanded.brake_enable = false;
        self.state = State::Stopping {
            cause: Some(cause),
            ramp_done_ns: None,
        };
        self.command_now = true;
    }
    /// The interface went down (`up == false`) or is back.
    pub fn handle_link(&mut self, t_ns: u64, up: bool) {
        let t_ns = self.clock(t_ns);
        self.link(t_ns, up);
    }
    pub(super) fn link(&mut self, t_ns: u64, up: bool) {
        if self.link_up == up {
            return;
        }
        self.link_up = up;
        if !up {
            // What the actuators said before the outage says nothing now.
            self.drive_status = None;
            self.brake_status = None;
        }
        if !self.active() {
            return;
        }
        self.event(t_ns, RigEvent::Link { up });
        match self.state {
            State::Run { cond, repeat, .. } if !up => {
                self.run_abort(t_ns, cond, repeat, "interface down");
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: false,
                };
                self.target = (0.0, 0.0);
            }
            State::Settle { cond, repeat, .. } | State::Paused { cond, repeat } if !up => {
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: false,
                };
                self.target = (0.0, 0.0);
            }
            State::Recover { cond, repeat, .. } => {
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: up,
                };
            }
            _ => {}
        }
    }
    /// Something the edges saw (kernel drops, controller state): recorded
    /// during a plan, shown on the status either way.
    pub fn handle_fault(&mut self, t_ns: u64, source: &str, message: String) {
        let t_ns = self.clock(t_ns);
        self.fault(t_ns, source, message);
    }
    /// The controller reports error-passive (from netlink).
    pub fn handle_error_passive(&mut self, t_ns: u64) {
        let t_ns = self.clock(t_ns);
        if !self.error_passive {
            self.error_passive = true;
            self.fault(t_ns, "can", "controller error-passive".into());
        }
    }
    /// The controller reports bus-off (from netlink, when the error frame
    /// did not get through).
    pub fn handle_bus_off(&mut self, t_ns: u64) {
        let t_ns = self.clock(t_ns);
        if !self.bus_off {
            self.bus_off = true;
            self.abort(t_ns, AbortCause::BusOff, "CAN controller is bus-off".into());
            self.flush_commands(t_ns);
        }
    }
    pub(super) fn on_error_frame(&mut self, frame: &Frame) {
        let t = frame.timestamp_ns;
        let class = frame.id;
        if class & CAN_ERR_BUSOFF != 0 {
            self.bus_off = true;
            self.abort(
                t,
                AbortCause::BusOff,
                "error frame: CAN controller bus-off".into(),
            );
        }
        if class & CAN_ERR_CRTL != 0
            && frame.data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0
            && !self.error_passive
        {
            self.error_passive = true;
            self.fault(t, "can", "controller error-passive".into());
        }
        if class & CAN_ERR_RESTARTED != 0 {
            self.bus_off = false;
            self.error_passive = false;
            self.fault(t, "can", "controller restarted".into());
        }
    }
    pub(super) fn on_status(&mut self, t: u64, side: Side, st: AxisStatus) {
        let drive = side == Side::Drive;
        let AxisStatus { state, fault } = st;
        let slot = if drive {
            &mut self.drive_status
        } else {
            &mut self.brake_status
        };
        let was = *slot;
        *slot = Some((state, fault));
        if !self.active() {
            return;
        }
        let who = if drive { "drive" } else { "brake" };
        let (fault_cause, watchdog_cause) = if drive {
            (AbortCause::DriveFault, AbortCause::DriveWatchdog)
        } else {
            (AbortCause::BrakeFault, AbortCause::BrakeWatchdog)
        };
        let (was_state, was_fault) = was.unwrap_or((STATE_DISABLED, 0));
        if fault != 0 && was_fault == 0 {
            let message = self.act.fault_text(side, fault);
            self.abort(t, fault_cause, message);
        } else if state == STATE_WATCHDOG && matches!(self.state, State::Recover { .. }) {
            // Expected with the link down: recovery re-arms it.
            if was_state != STATE_WATCHDOG {
                self.fault(
                    t,
                    who,
                    "command watchdog tripped while the interface was down".into(),
                );
            }
        } else if state == STATE_WATCHDOG && was_state != STATE_WATCHDOG {
            self.abort(t, watchdog_cause, self.act.watchdog_text(side));
        } else if state == STATE_FAULT && was_state != STATE_FAULT {
            self.abort(
                t,
                fault_cause,
                format!("{who} reports State {STATE_FAULT} (fault)"),
            );
        }
    }
    /// Our own commands are late beyond `safety.command_gap_abort_ms`: the
    /// caller stalled. Judged on every input, so the first frame stamped
    /// after the gap catches it, before the actuators' watchdogs do.
    pub(super) fn check_command_gap(&mut self, now_ns: u64) {
        let Some(last) = self.last_cmd_ns else { return };
        if self.gap_reported_for == Some(last) {
            return;
        }
        let limit_ns = ms_to_ns(self.cfg.safety.command_gap_abort_ms);
        if now_ns > last + limit_ns && self.active() {
            self.gap_reported_for = Some(last);
            let ms = (now_ns - last) as f64 * MS_PER_NS;
            self.abort(
                now_ns,
                AbortCause::CommandGap,
                format!(
                    "no command sent for {ms:.0} ms (limit safety.command_gap_abort_ms = {} ms): the control loop stalled",
                    self.cfg.safety.command_gap_abort_ms
                ),
            );
        }
    }
}
