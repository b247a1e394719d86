//! A received frame: to the plan's session and the recording, the CANopen
//! master and the actuators' status, and each complete cycle through the
//! safety checks (transducer faults, the speed ratio, the chain-off
//! standstill) before the plan moves on.

use std::sync::Arc;

use crate::core::events::AbortCause;
use crate::core::frame::{Direction, Frame};
use crate::core::samples::{FAULT, OVERLOAD, STALE, Sample};
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::api::Output;
use crate::core::sequencer::block_mean::BlockMean;
use crate::core::sequencer::state::State;
use crate::math::units::NS_PER_MS;

impl Sequencer {
    /// A received frame with its kernel timestamp.
    pub fn handle_frame(&mut self, frame: &Frame) {
        let t = frame.timestamp_ns;
        let now = self.clock(t);
        if let Some(s) = &mut self.session {
            s.handle_frame(Direction::Rx, frame);
            self.out.push_back(Output::RecordRx(*frame));
            self.drain_session(t);
        }
        self.check_command_gap(now);
        if frame.is_error {
            self.on_error_frame(frame);
        } else if !frame.is_rtr && !frame.is_extended {
            if let Some(m) = &mut self.master {
                m.handle_frame(frame);
                self.drain_master(t);
            }
            if let Some((side, st)) = self.act.on_frame(frame, now) {
                self.on_status(t, side, st);
                if let State::Disabling { cause, .. } = self.state
                    && self.act.all_disabled()
                {
                    self.end_plan(now, cause);
                }
            }
            if let Some(sample) = self.monitor.on_frame(frame) {
                // A held value gone stale: not a complete cycle.
                self.held_stale = sample.status & STALE != 0;
                if !self.held_stale {
                    self.on_sample(&sample);
                }
            }
        }
        if !self.link_up {
            self.link(t, true);
        }
        self.flush_commands(now);
    }
    pub(super) fn on_sample(&mut self, s: &Sample) {
        let t = s.t_ns;
        self.last_sample = Some(*s);
        self.last_sample_ns = Some(t);
        if !self.active() {
            return;
        }
        let cfg = Arc::clone(&self.cfg);
        if s.status & FAULT != 0 {
            self.abort(
                t,
                AbortCause::SensorFault,
                "transducer reports a fault".into(),
            );
        } else if s.status & OVERLOAD != 0 {
            self.abort(
                t,
                AbortCause::Overload,
                "transducer reports overload".into(),
            );
        }
        let sf = &cfg.safety;
        if self.calibration {
            // With the chain off the output shaft must stand still; if it
            // turns, the chain is on and the sweep would measure it too.
            if s.speed_in_rpm.abs() > sf.ratio_min_speed_rpm
                && let Some((w, _)) = self.ratio_block.add(
                    t,
                    s.speed_out_rpm,
                    0.0,
                    (sf.ratio_block_ms * NS_PER_MS) as u64,
                )
                && w.abs() > cfg.steady.standstill_rpm
            {
                self.abort(
                    t,
                    AbortCause::SpeedRatio,
                    format!(
                        "the output shaft turns at {w:.1} rpm during the chain-off calibration (steady.standstill_rpm = {}): is the chain still on?",
                        cfg.steady.standstill_rpm
                    ),
                );
            }
        } else if s.speed_in_rpm.abs() > sf.ratio_min_speed_rpm
            && let Some((r, _)) = self.ratio_block.add(
                t,
                s.speed_out_rpm / s.speed_in_rpm,
                0.0,
                (sf.ratio_block_ms * NS_PER_MS) as u64,
            )
        {
            let dev = (r / cfg.speed_ratio() - 1.0).abs();
            if dev * 100.0 > sf.ratio_abort_percent {
                self.abort(
                    t,
                    AbortCause::SpeedRatio,
                    format!(
                        "speed ratio {r:.4} departs {:.1} % from the tooth ratio {:.4} (chain skip or snap)",
                        dev * 100.0,
                        cfg.speed_ratio()
                    ),
                );
            }
        } else if s.speed_in_rpm.abs() <= sf.ratio_min_speed_rpm {
            self.ratio_block = BlockMean::default();
        }
        self.advance_on_sample(s);
    }
}
