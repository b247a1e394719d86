//! How long the plan has left, worked out from the plan itself: the tare,
//! each condition's ramp at the configured rates and its settling
//! (`plan.settle_s`, `steady.settle_s` judged on `steady.block_s` blocks),
//! its repeats at the run length, and the ramp down at the end. The time the operator takes at a prompt
//! cannot be known; it is left out and the prompts ahead are counted
//! instead. Settling takes at least what the config asks; a rig that is
//! slow to come into band takes longer, so the estimate is a floor that
//! each state corrects as the plan goes on.

use crate::core::sequencer::Sequencer;
use crate::core::sequencer::state::State;
use crate::math::units::ns_to_s;

/// What is left of a plan: the time the rig will take, and the prompts
/// that will wait for the operator on top of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Remaining {
    pub plan_s: f64,
    pub prompts: usize,
}

impl Sequencer {
    /// Seconds left in the run being recorded.
    pub(super) fn run_left_s(&self) -> Option<f64> {
        match self.state {
            State::Run { end_ns, .. } => Some(ns_to_s(end_ns.saturating_sub(self.now_ns))),
            _ => None,
        }
    }

    /// What is left of the plan under way; `None` when none is.
    pub(super) fn plan_left(&self) -> Option<Remaining> {
        let cfg = &self.cfg;
        let now = self.now_ns;
        let since = |t: u64| ns_to_s(now.saturating_sub(t));
        let at = (self.commanded.speed_rpm, self.commanded.torque_nm);
        let tare_s = if cfg.tare.enabled {
            cfg.tare.duration_s
        } else {
            0.0
        };
        let runs = |n: u32| f64::from(n) * self.run_length_s;
        let left = match self.state {
            State::Idle => return None,
            State::Boot => tare_s + self.conditions_from(0, (0.0, 0.0)),
            State::Tare { first_ns } => {
                let tared = first_ns.map_or(0.0, since);
                (tare_s - tared).max(0.0) + self.conditions_from(0, at)
            }
            State::Prompt { cond } => {
                self.ramp_s(at, (0.0, 0.0)) + self.conditions_from(cond, (0.0, 0.0))
            }
            State::Settle {
                cond,
                repeat,
                ramp_done_ns,
                in_band_since_ns,
                ..
            } => {
                let c = self.conditions[cond];
                let settle = match ramp_done_ns {
                    None => self.ramp_s(at, (c.speed_rpm, c.torque_nm)) + self.settle_s(),
                    Some(done) => {
                        let band = match in_band_since_ns {
                            Some(t) => cfg.steady.settle_s - since(t),
                            None => {
                                cfg.steady.settle_s + (cfg.steady.block_s - since(done)).max(0.0)
                            }
                        };
                        (cfg.plan.settle_s - since(done)).max(band).max(0.0)
                    }
                };
                settle + runs(self.repeats - repeat) + self.after(cond)
            }
            State::Run { cond, repeat, .. } => {
                self.run_left_s().unwrap_or(0.0)
                    + runs(self.repeats - repeat - 1)
                    + self.after(cond)
            }
            State::Paused { cond, repeat } | State::Recover { cond, repeat, .. } => {
                let c = self.conditions[cond];
                self.ramp_s(at, (c.speed_rpm, c.torque_nm))
                    + self.settle_s()
                    + runs(self.repeats - repeat)
                    + self.after(cond)
            }
            State::Stopping { cause, .. } => {
                if cause.is_some() {
                    at.0 / cfg.safety.stop_speed_ramp_rpm_per_s
                } else {
                    self.ramp_s(at, (0.0, 0.0))
                }
            }
            State::Disabling { .. } => 0.0,
        };
        let from = match self.state {
            State::Boot | State::Tare { .. } => Some(0),
            State::Prompt { cond } => Some(cond),
            State::Settle { cond, .. }
            | State::Run { cond, .. }
            | State::Paused { cond, .. }
            | State::Recover { cond, .. } => Some(cond + 1),
            _ => None,
        };
        Some(Remaining {
            plan_s: left,
            prompts: from.map_or(0, |i| {
                (i..self.conditions.len())
                    .filter(|&j| self.prompts_before(j))
                    .count()
            }),
        })
    }

    /// The conditions after `cond` and the stop, from its setpoints.
    fn after(&self, cond: usize) -> f64 {
        let c = self.conditions[cond];
        self.conditions_from(cond + 1, (c.speed_rpm, c.torque_nm))
    }

    /// Conditions `first..` and the stop, starting from the setpoints `at`.
    fn conditions_from(&self, first: usize, mut at: (f64, f64)) -> f64 {
        let mut total = 0.0;
        for (j, c) in self.conditions.iter().enumerate().skip(first) {
            if self.prompts_before(j) {
                // At a prompt the rig comes to rest for the operator.
                total += self.ramp_s(at, (0.0, 0.0));
                at = (0.0, 0.0);
            }
            let set = (c.speed_rpm, c.torque_nm);
            total += self.ramp_s(at, set)
                + self.settle_s()
                + f64::from(self.repeats) * self.run_length_s;
            at = set;
        }
        total + self.ramp_s(at, (0.0, 0.0))
    }

    /// Condition `j` waits for the operator first (as `progress` decides).
    fn prompts_before(&self, j: usize) -> bool {
        j == 0
            || (!self.calibration
                && self.conditions[j].offset_deg != self.conditions[j - 1].offset_deg)
    }

    /// The setpoint ramps from `a` to `b` at the plan's rates.
    fn ramp_s(&self, a: (f64, f64), b: (f64, f64)) -> f64 {
        let sf = &self.cfg.safety;
        ((b.0 - a.0).abs() / sf.speed_ramp_rpm_per_s)
            .max((b.1 - a.1).abs() / sf.torque_ramp_nm_per_s)
    }

    /// Settling once the ramp is done: the plan's wait and the time in band
    /// run together, so the longer of the two. The band is judged on whole
    /// blocks, and the block the ramp ends in holds ramp samples, so the
    /// time in band starts a block after the ramp at the earliest.
    fn settle_s(&self) -> f64 {
        let st = &self.cfg.steady;
        self.cfg.plan.settle_s.max(st.settle_s + st.block_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LoadedConfig;
    use crate::core::events::Condition;
    use crate::core::sequencer::Command;

    fn condition(index: u32, speed_rpm: f64, torque_nm: f64, offset_deg: f64) -> Condition {
        Condition {
            index,
            speed_rpm,
            torque_nm,
            offset_deg: Some(offset_deg),
        }
    }

    /// A plan of three conditions, the third at another offset, timed by
    /// hand: each ramp is the slower of speed (60 rpm/s) and torque
    /// (5 N·m/s), settling the longer of plan (4 s) and band (2 s) waits.
    #[test]
    fn a_plan_left_is_its_ramps_settling_runs_and_stop_by_hand() {
        let mut loaded = LoadedConfig::reference();
        let c = &mut loaded.config;
        c.safety.speed_ramp_rpm_per_s = 60.0;
        c.safety.torque_ramp_nm_per_s = 5.0;
        c.plan.settle_s = 4.0;
        c.steady.settle_s = 2.0;
        c.plan.repeats = 3;
        c.plan.run_length_s = 20.0;
        c.tare.enabled = true;
        c.tare.duration_s = 2.0;
        let mut seq = Sequencer::new(&loaded, false).unwrap();
        seq.handle_command(
            1_000_000_000,
            Command::Start {
                recording: "r.mcap".into(),
            },
        )
        .unwrap();
        seq.conditions = vec![
            condition(0, 120.0, 5.0, 0.0),
            condition(1, 60.0, 10.0, 0.0),
            condition(2, 60.0, 10.0, 2.0),
        ];
        let want_run = |_| 3.0 * 20.0;
        // Tare 2; 0 → (120, 5): 2 s; (120, 5) → (60, 10): 1 s;
        // prompt: (60, 10) → 0: 2 s; 0 → (60, 10): 2 s; stop 2 s.
        let want = 2.0
            + (2.0 + 4.0 + want_run(0))
            + (1.0 + 4.0 + want_run(1))
            + 2.0
            + (2.0 + 4.0 + want_run(2))
            + 2.0;
        let left = seq.plan_left().unwrap();
        assert!((left.plan_s - want).abs() < 1e-9, "{left:?} vs {want}");
        assert_eq!(left.prompts, 2, "the chain-on prompt and the offset's");
        assert_eq!(seq.run_left_s(), None);

        // 7.5 s into the second repeat of the second condition.
        seq.state = State::Run {
            cond: 1,
            repeat: 1,
            end_ns: 50_000_000_000,
        };
        seq.commanded.speed_rpm = 60.0;
        seq.commanded.torque_nm = 10.0;
        seq.now_ns = 37_500_000_000;
        assert_eq!(seq.run_left_s(), Some(12.5));
        let want = 12.5 + 20.0 + 2.0 + (2.0 + 4.0 + want_run(2)) + 2.0;
        let left = seq.plan_left().unwrap();
        assert!((left.plan_s - want).abs() < 1e-9, "{left:?} vs {want}");
        assert_eq!(left.prompts, 1);

        // The calibration sweep prompts once, for the chain off.
        seq.calibration = true;
        seq.state = State::Prompt { cond: 0 };
        assert_eq!(seq.plan_left().unwrap().prompts, 1);
        seq.state = State::Idle;
        assert_eq!(seq.plan_left(), None);
    }
}
