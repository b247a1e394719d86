//! The command frames: the setpoint ramps at their rates and the limits,
//! enables by state, and sending on a fixed grid at the command rate.

use crate::core::actuator::Demand;
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::api::Output;
use crate::core::sequencer::state::State;
use crate::math::units::{NS_PER_S, ns_to_s};

impl Sequencer {
    pub(super) fn flush_commands(&mut self, now_ns: u64) {
        if self.command_now {
            self.command_now = false;
            self.advance_ramps(now_ns);
            self.send_commands(now_ns);
        }
    }
    pub(super) fn advance_ramps(&mut self, now_ns: u64) {
        let sf = &self.loaded.config.safety;
        let lim = &self.loaded.config.limits;
        let dt = self
            .last_cmd_ns
            .map_or(0.0, |l| ns_to_s(now_ns.saturating_sub(l)))
            .min(0.1);
        let (speed_rate, torque_rate) = match self.state {
            State::Stopping { cause: Some(_), .. } => (sf.stop_speed_ramp_rpm_per_s, f64::INFINITY),
            _ => (sf.speed_ramp_rpm_per_s, sf.torque_ramp_nm_per_s),
        };
        let step = |v: f64, target: f64, rate: f64| {
            let d = rate * dt;
            v + (target - v).clamp(-d, d)
        };
        let c = &mut self.commanded;
        let target = (
            self.target.0.clamp(0.0, lim.max_speed_rpm),
            self.target.1.clamp(0.0, lim.max_torque_nm),
        );
        c.speed_rpm = step(c.speed_rpm, target.0, speed_rate).clamp(0.0, lim.max_speed_rpm);
        c.torque_nm = if torque_rate.is_infinite() {
            target.1
        } else {
            step(c.torque_nm, target.1, torque_rate)
        }
        .clamp(0.0, lim.max_torque_nm);
        let ramp_done = c.speed_rpm == target.0 && c.torque_nm == target.1;
        let (drive, brake) = match self.state {
            State::Idle | State::Boot | State::Tare { .. } => (false, false),
            State::Prompt { .. } | State::Paused { .. } | State::Recover { .. } => {
                (c.speed_rpm > 0.0, c.torque_nm > 0.0)
            }
            // The chain-off sweep measures the bearings alone: no brake.
            State::Settle { .. } | State::Run { .. } => (true, !self.calibration),
            State::Stopping { cause, .. } => (true, cause.is_none() && c.torque_nm > 0.0),
            State::Disabling { .. } => (false, false),
        };
        c.drive_enable = drive;
        c.brake_enable = brake;
        c.quick_stop = matches!(self.state, State::Stopping { cause: Some(_), .. });
        match &mut self.state {
            State::Settle { ramp_done_ns, .. } | State::Stopping { ramp_done_ns, .. }
                if ramp_done && ramp_done_ns.is_none() =>
            {
                *ramp_done_ns = Some(now_ns);
            }
            _ => {}
        }
    }
    pub(super) fn send_commands(&mut self, now_ns: u64) {
        let period_ns = (NS_PER_S / self.loaded.config.safety.command_rate_hz) as u64;
        // A regular command moves the grid on by a period; one sent out of
        // turn (an abort's) leaves it. More than a period behind (a stall),
        // the grid starts again from now rather than sending a burst.
        if now_ns >= self.next_cmd_ns {
            let due = match self.cmd_due_ns {
                Some(d) if now_ns < d + period_ns => d,
                _ => now_ns,
            };
            self.cmd_due_ns = Some(due + period_ns);
            self.next_cmd_ns = due + period_ns - period_ns / 4;
        }
        self.last_cmd_ns = Some(now_ns);
        let c = self.commanded;
        let demand = Demand {
            speed_rpm: c.speed_rpm,
            torque_nm: c.torque_nm,
            drive_enable: c.drive_enable,
            brake_enable: c.brake_enable,
            quick_stop: c.quick_stop,
        };
        for frame in self.act.commands(now_ns, &demand) {
            self.out.push_back(Output::Send(frame));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LoadedConfig;
    use crate::core::frame::Frame;
    use crate::core::sequencer::api::Output;

    fn sent(seq: &mut Sequencer) -> Vec<Frame> {
        std::iter::from_fn(|| seq.poll_output())
            .filter_map(|o| match o {
                Output::Send(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn commands_fall_due_on_a_fixed_grid_at_the_command_rate() {
        let loaded = LoadedConfig::reference();
        let mut seq = Sequencer::new(&loaded, false).unwrap();
        // Nothing sent yet: due at once.
        assert_eq!(seq.poll_timeout(), Some(0));
        let t0 = 1_767_225_600_000_000_000;
        seq.handle_timeout(t0);
        let f = sent(&mut seq);
        // docs/design.md: DriveCommand 0x201 and BrakeCommand 0x202 at 50 Hz.
        assert_eq!(
            f.iter().map(|f| (f.id, f.timestamp_ns)).collect::<Vec<_>>(),
            [(0x201, t0), (0x202, t0)]
        );
        assert_eq!(seq.poll_timeout(), Some(t0 + 20_000_000));
        // A timer firing early by up to a quarter period still sends, so
        // jitter does not halve the rate; earlier than that it waits.
        seq.handle_timeout(t0 + 14_000_000);
        assert!(sent(&mut seq).is_empty());
        assert_eq!(seq.poll_timeout(), Some(t0 + 20_000_000));
        seq.handle_timeout(t0 + 16_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        // On the 20 ms grid: a tick early or late does not move it.
        assert_eq!(seq.poll_timeout(), Some(t0 + 40_000_000));
        seq.handle_timeout(t0 + 43_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        assert_eq!(seq.poll_timeout(), Some(t0 + 60_000_000));
        // More than a period behind: the grid starts again from then.
        seq.handle_timeout(t0 + 100_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        assert_eq!(seq.poll_timeout(), Some(t0 + 120_000_000));
    }
}
