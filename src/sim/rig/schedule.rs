//! The plan's course when the rig runs one itself: tare, each condition's
//! settling and repeats, the ramp down; the events each step emits, and the
//! truth recorded for each run.

use crate::core::events::RigEvent;
use crate::core::sequencer::{CHAIN_OFF_PROMPT, chain_on_prompt, offset_prompt};
use crate::math::units::{NS_PER_S, S_PER_NS};
use crate::sim::rig::error::SimError;
use crate::sim::rig::item::SimItem;
use crate::sim::rig::phase::Phase;
use crate::sim::rig::state::VirtualRig;
use crate::sim::rig::truth::RunTruth;

impl VirtualRig {
    fn enter(&mut self, phase: Phase, out: &mut Vec<SimItem>) -> Result<(), SimError> {
        let now = self.now_ns();
        self.phase = phase;
        match phase {
            Phase::Tare | Phase::Done | Phase::Follow => {}
            Phase::Settle { cond } => {
                let c = self.conditions[cond];
                let prev = self.target;
                let offset_deg = c.offset_deg.unwrap_or(0.0);
                let prompt = if self.truth.chain_off {
                    (cond == 0).then(|| CHAIN_OFF_PROMPT.to_string())
                } else if cond == 0 {
                    Some(chain_on_prompt(offset_deg))
                } else {
                    (self.conditions[cond - 1].offset_deg != c.offset_deg)
                        .then(|| offset_prompt(offset_deg))
                };
                if let Some(message) = prompt {
                    out.push(SimItem::Event(now, RigEvent::Prompt { message }));
                }
                out.push(SimItem::Event(
                    now,
                    RigEvent::ConditionStart { condition: c },
                ));
                self.target = (c.speed_rpm, c.torque_nm);
                let ramp_s = ((c.speed_rpm - prev.0).abs() / self.truth.speed_ramp_rpm_per_s)
                    .max((c.torque_nm - prev.1).abs() / self.truth.torque_ramp_nm_per_s);
                self.phase_end_ns = now + (ramp_s * NS_PER_S) as u64 + self.settle_ns;
            }
            Phase::Run { cond, repeat } => {
                let c = self.conditions[cond];
                if repeat == 0 {
                    out.push(SimItem::Event(
                        now,
                        RigEvent::SteadyReached { condition: c },
                    ));
                }
                self.mu_run = self.truth.mu * (1.0 + self.truth.repeat_sd * self.normal());
                let (efficiency, _) = if self.truth.chain_off {
                    (f64::NAN, f64::NAN)
                } else {
                    self.condition_efficiency(&c, self.mu_run)?
                };
                self.report.runs.push(RunTruth {
                    condition_index: c.index,
                    repeat,
                    mu: self.mu_run,
                    efficiency,
                });
                out.push(SimItem::Event(
                    now,
                    RigEvent::RunStart {
                        condition: c,
                        repeat,
                    },
                ));
                self.phase_end_ns = now + self.run_len_ns;
            }
            Phase::RampDown => {
                self.target = (0.0, 0.0);
                out.push(SimItem::Event(now, RigEvent::PlanEnd { completed: true }));
                let ramp_s = (self.speed_set_rpm / self.truth.speed_ramp_rpm_per_s)
                    .max(self.torque_set_nm / self.truth.torque_ramp_nm_per_s);
                // Then stand still, settled, as long as the tare did: the zero re-check.
                self.phase_end_ns = now + ((ramp_s + 3.0 + self.truth.tare_s) * NS_PER_S) as u64;
            }
        }
        Ok(())
    }

    /// Advance one transducer period. Returns false when the plan is done.
    pub fn step(&mut self, out: &mut Vec<SimItem>) -> Result<bool, SimError> {
        let now = self.now_ns();
        if self.phase == Phase::Follow {
            self.fault_active = self.follow.sensor_fault;
            self.physics();
            self.emit(now, out)?;
            self.tick += 1;
            return Ok(true);
        }
        if self.tick == 0 {
            out.push(SimItem::Event(
                now,
                RigEvent::PlanStart {
                    rig: self.rig_name.clone(),
                    conditions: self.conditions.len() as u32,
                    repeats: self.repeats,
                    run_length_s: self.run_len_ns as f64 * S_PER_NS,
                },
            ));
        }
        if now >= self.phase_end_ns {
            match self.phase {
                Phase::Tare => self.enter(Phase::Settle { cond: 0 }, out)?,
                Phase::Settle { cond } => self.enter(Phase::Run { cond, repeat: 0 }, out)?,
                Phase::Run { cond, repeat } => {
                    let c = self.conditions[cond];
                    out.push(SimItem::Event(
                        now,
                        RigEvent::RunEnd {
                            condition: c,
                            repeat,
                        },
                    ));
                    if repeat + 1 < self.repeats {
                        self.enter(
                            Phase::Run {
                                cond,
                                repeat: repeat + 1,
                            },
                            out,
                        )?;
                    } else if cond + 1 < self.conditions.len() {
                        self.enter(Phase::Settle { cond: cond + 1 }, out)?;
                    } else {
                        self.enter(Phase::RampDown, out)?;
                    }
                }
                Phase::RampDown => {
                    self.enter(Phase::Done, out)?;
                    return Ok(false);
                }
                Phase::Done | Phase::Follow => return Ok(false),
            }
        }
        self.fault_active = match (self.phase, self.truth.fault_run) {
            (Phase::Run { cond, repeat }, Some((fc, fr))) => {
                let mid = self.phase_end_ns - self.run_len_ns / 2;
                cond as u32 == fc && repeat == fr && now >= mid && now < mid + 100_000_000
            }
            _ => false,
        };
        self.physics();
        self.emit(now, out)?;
        self.tick += 1;
        Ok(true)
    }
}
