//! The plan's course on each complete transducer cycle: tare, settle
//! until steady, the runs of a condition, the next condition or its
//! prompt, recovery after the link came back, and the plan's end.

use std::sync::Arc;

use crate::core::events::{AbortCause, RigEvent};
use crate::core::protocol::STATE_WATCHDOG;
use crate::core::samples::Sample;
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::api::Output;
use crate::core::sequencer::block_mean::BlockMean;
use crate::core::sequencer::state::State;
use crate::math::units::{NS_PER_S, ns_to_s};

impl Sequencer {
    pub(super) fn enter_prompt(&mut self, now_ns: u64, cond: usize) {
        let message = self.prompt_message(cond);
        self.event(now_ns, RigEvent::Prompt { message });
        self.target = (0.0, 0.0);
        self.state = State::Prompt { cond };
    }
    pub(super) fn enter_settle(&mut self, now_ns: u64, cond: usize, repeat: u32) {
        let c = self.conditions[cond];
        if repeat == 0 {
            self.event(now_ns, RigEvent::ConditionStart { condition: c });
        }
        self.target = (c.speed_rpm, c.torque_nm);
        self.steady_block = BlockMean::default();
        self.state = State::Settle {
            cond,
            repeat,
            started_ns: now_ns,
            ramp_done_ns: None,
            in_band_since_ns: None,
        };
    }
    pub(super) fn run_abort(&mut self, t_ns: u64, cond: usize, repeat: u32, reason: &str) {
        let condition = self.conditions[cond];
        self.event(
            t_ns,
            RigEvent::RunAbort {
                condition,
                repeat,
                reason: reason.into(),
            },
        );
    }
    pub(super) fn advance_on_sample(&mut self, s: &Sample) {
        let t = s.t_ns;
        let cfg = Arc::clone(&self.cfg);
        let still = s.speed_in_rpm.abs() < cfg.steady.standstill_rpm
            && s.speed_out_rpm.abs() < cfg.steady.standstill_rpm;
        match self.state {
            State::Tare { first_ns } => {
                if !still {
                    self.tare_sum = (0.0, 0.0, 0);
                    self.state = State::Tare { first_ns: None };
                    return;
                }
                let first = first_ns.unwrap_or(t);
                self.tare_sum.0 += s.torque_in_nm;
                self.tare_sum.1 += s.torque_out_nm;
                self.tare_sum.2 += 1;
                self.state = State::Tare {
                    first_ns: Some(first),
                };
                let duration_s = ns_to_s(t - first);
                if duration_s >= cfg.tare.duration_s {
                    let n = self.tare_sum.2 as f64;
                    self.zero = (self.tare_sum.0 / n, self.tare_sum.1 / n);
                    self.event(
                        t,
                        RigEvent::Tare {
                            torque_in_zero_nm: self.zero.0,
                            torque_out_zero_nm: self.zero.1,
                            duration_s,
                        },
                    );
                    let max = cfg.tare.max_zero_nm;
                    if self.zero.0.abs() > max || self.zero.1.abs() > max {
                        // Refuse to start: a zero this large is a sensor problem, not an offset.
                        self.abort(
                            t,
                            AbortCause::ZeroOutOfLimit,
                            format!(
                                "torque zero {:.4} N·m (input) / {:.4} N·m (output) beyond tare.max_zero_nm = {max} N·m",
                                self.zero.0, self.zero.1
                            ),
                        );
                        return;
                    }
                    self.enter_prompt(t, 0);
                }
            }
            State::Settle {
                cond,
                repeat,
                started_ns,
                ramp_done_ns,
                in_band_since_ns,
            } => {
                if ns_to_s(t.saturating_sub(started_ns)) > cfg.safety.steady_timeout_s {
                    self.abort(
                        t,
                        AbortCause::SteadyTimeout,
                        format!(
                            "condition {cond} not steady after {} s",
                            cfg.safety.steady_timeout_s
                        ),
                    );
                    return;
                }
                let Some(done) = ramp_done_ns else {
                    return;
                };
                let block_ns = (cfg.steady.block_s * NS_PER_S).round() as u64;
                let Some((speed, torque)) = self.steady_block.add(
                    t,
                    s.speed_in_rpm,
                    s.torque_out_nm - self.zero.1,
                    block_ns,
                ) else {
                    return;
                };
                let c = self.conditions[cond];
                let in_band = (speed - c.speed_rpm).abs() <= cfg.steady.speed_band(c.speed_rpm)
                    && (torque - c.torque_nm).abs() <= cfg.steady.torque_band(c.torque_nm);
                let since = if in_band {
                    Some(in_band_since_ns.unwrap_or(t.saturating_sub(block_ns)))
                } else {
                    None
                };
                self.state = State::Settle {
                    cond,
                    repeat,
                    started_ns,
                    ramp_done_ns,
                    in_band_since_ns: since,
                };
                if let Some(since) = since
                    && ns_to_s(t - since) >= cfg.steady.settle_s
                    && ns_to_s(t.saturating_sub(done)) >= cfg.plan.settle_s
                {
                    if repeat == 0 {
                        self.event(t, RigEvent::SteadyReached { condition: c });
                    }
                    self.start_run(t, cond, repeat);
                }
            }
            State::Run {
                cond,
                repeat,
                end_ns,
            } => {
                if t < end_ns {
                    return;
                }
                let condition = self.conditions[cond];
                self.event(t, RigEvent::RunEnd { condition, repeat });
                if repeat + 1 < self.repeats {
                    self.start_run(t, cond, repeat + 1);
                } else if cond + 1 < self.conditions.len() {
                    if !self.calibration
                        && self.conditions[cond + 1].offset_deg != condition.offset_deg
                    {
                        self.enter_prompt(t, cond + 1);
                    } else {
                        self.enter_settle(t, cond + 1, 0);
                    }
                } else {
                    self.target = (0.0, 0.0);
                    self.state = State::Stopping {
                        cause: None,
                        ramp_done_ns: None,
                    };
                }
            }
            State::Recover {
                cond,
                repeat,
                link_up: true,
            } => {
                // Both actuators must have spoken since the outage (their
                // status is forgotten when the link goes down), and one whose
                // watchdog tripped meanwhile restarts only on a fresh enable:
                // a disabled command first.
                let heard = self.drive_status.is_some() && self.brake_status.is_some();
                let tripped =
                    |st: Option<(u8, u16)>| st.is_some_and(|(state, _)| state == STATE_WATCHDOG);
                if !heard || tripped(self.drive_status) || tripped(self.brake_status) {
                    self.commanded.speed_rpm = 0.0;
                    self.commanded.torque_nm = 0.0;
                    return;
                }
                self.commanded.speed_rpm = s.speed_in_rpm.max(0.0);
                self.commanded.torque_nm = 0.0;
                self.enter_settle(t, cond, repeat);
            }
            _ => {}
        }
    }
    pub(super) fn start_run(&mut self, t: u64, cond: usize, repeat: u32) {
        let condition = self.conditions[cond];
        self.event(t, RigEvent::RunStart { condition, repeat });
        let len_ns = (self.run_length_s * NS_PER_S).round() as u64;
        self.state = State::Run {
            cond,
            repeat,
            end_ns: t + len_ns,
        };
    }
    pub(super) fn finish_plan(&mut self, now_ns: u64, cause: Option<AbortCause>) {
        self.commanded.drive_enable = false;
        self.commanded.brake_enable = false;
        self.commanded.speed_rpm = 0.0;
        self.commanded.torque_nm = 0.0;
        self.commanded.quick_stop = false;
        // The disabled command goes out before the plan's end is recorded,
        // so the recording shows the rig safe.
        self.send_commands(now_ns);
        if self.master.is_some() && !self.act.all_disabled() {
            self.state = State::Disabling {
                cause,
                since_ns: now_ns,
            };
            return;
        }
        self.end_plan(now_ns, cause);
    }
    /// The actuators are disabled: the nodes stopped, the plan's end recorded.
    pub(super) fn end_plan(&mut self, now_ns: u64, cause: Option<AbortCause>) {
        if let Some(m) = &mut self.master {
            m.stop(now_ns);
            self.drain_master(now_ns);
        }
        self.event(now_ns, RigEvent::SafeState);
        self.event(
            now_ns,
            RigEvent::PlanEnd {
                completed: cause.is_none(),
            },
        );
        self.state = State::Idle;
        if let Some(session) = self.session.take() {
            let mut report = session.finish();
            report.recording = self.recording.clone();
            report.config = Some(self.loaded.source.clone());
            self.last_report = Some(report.clone());
            self.out.push_back(Output::PlanFinished(Box::new(report)));
        }
    }
}
