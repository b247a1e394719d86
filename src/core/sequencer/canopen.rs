//! The CANopen master's part: what it has to send, its start-up reaching
//! the tare, its aborts, and emergencies mapped to the cause they mean.

use crate::core::canopen::MasterEvent;
use crate::core::events::AbortCause;
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::api::Output;
use crate::core::sequencer::state::State;

impl Sequencer {
    /// What the CANopen master has to send and to say.
    pub(super) fn drain_master(&mut self, now_ns: u64) {
        let Some(m) = &mut self.master else {
            return;
        };
        while let Some(f) = m.poll_transmit() {
            self.out.push_back(Output::Send(f));
        }
        let mut events = Vec::new();
        while let Some(e) = m.poll_event() {
            events.push(e);
        }
        for e in events {
            match e {
                MasterEvent::Ready => {
                    if self.state == State::Boot {
                        self.enter_tare(now_ns);
                    }
                }
                MasterEvent::Abort { cause, message } => self.abort(now_ns, cause, message),
                MasterEvent::Emergency { node, emcy } => {
                    let a = &self.loaded.config.actuators;
                    let is = |x: &Option<crate::config::Cia402Axis>| {
                        x.as_ref().is_some_and(|x| x.node == node)
                    };
                    // 0x8130 from an actuator: its heartbeat consumer stopped
                    // it, the CANopen form of the command watchdog.
                    let watchdog = emcy.code == 0x8130;
                    let cause = match (is(&a.drive), is(&a.brake), watchdog) {
                        (true, _, true) => AbortCause::DriveWatchdog,
                        (true, _, false) => AbortCause::DriveFault,
                        (_, true, true) => AbortCause::BrakeWatchdog,
                        (_, true, false) => AbortCause::BrakeFault,
                        _ => AbortCause::Emergency,
                    };
                    let why = if watchdog && cause != AbortCause::Emergency {
                        " (its heartbeat consumer: chainrig's heartbeat was missing)"
                    } else {
                        ""
                    };
                    let message = format!("node {} ({node}): {}{why}", emcy.node, emcy.describe());
                    if self.active() {
                        self.abort(now_ns, cause, message);
                    } else {
                        self.fault(now_ns, "canopen", message);
                    }
                }
            }
        }
        if let Some(m) = &mut self.master {
            while let Some(f) = m.poll_transmit() {
                self.out.push_back(Output::Send(f));
            }
        }
    }
}
