//! Time passing: the command gap, the CANopen master's timers, stale
//! transducer data, an automatic confirm, the stop and the CiA 402
//! disabling at the plan's end, and the next command when it falls due.

use std::sync::Arc;

use crate::core::events::AbortCause;
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::state::State;
use crate::math::units::{MS_PER_NS, ms_to_ns, ns_to_s};

impl Sequencer {
    /// Time has passed (see [`poll_timeout`](Self::poll_timeout)):
    /// commands at their rate, stale data, the stop sequence. Calls a
    /// little early or late are fine.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        let now_ns = self.clock(now_ns);
        self.check_command_gap(now_ns);
        if let Some(m) = &mut self.master {
            m.handle_timeout(now_ns);
            self.drain_master(now_ns);
        }
        let cfg = Arc::clone(&self.cfg);
        let stale_ns = ms_to_ns(cfg.safety.stale_abort_ms);
        if self.watching() {
            let last = self.last_sample_ns.unwrap_or(self.plan_start_ns);
            let last = last.max(self.plan_start_ns);
            if now_ns > last + stale_ns {
                let ms = (now_ns - last) as f64 * MS_PER_NS;
                let held = if self.held_stale {
                    " (a send-on-change value is older than its stale_timeout_ms)"
                } else {
                    ""
                };
                self.abort(
                    now_ns,
                    AbortCause::Stale,
                    format!("no complete transducer cycle for {ms:.0} ms{held}"),
                );
            }
        }
        if let State::Prompt { cond } = self.state
            && self.auto_confirm
        {
            let _ = self.confirm(now_ns, cond, "auto");
        }
        if let State::Stopping {
            cause,
            ramp_done_ns: Some(done),
        } = self.state
        {
            let still = self
                .last_sample
                .is_some_and(|s| s.speed_in_rpm.abs() < cfg.steady.standstill_rpm);
            if still || ns_to_s(now_ns.saturating_sub(done)) >= cfg.safety.stop_timeout_s {
                self.finish_plan(now_ns, cause);
            }
        }
        if let State::Disabling { cause, since_ns } = self.state {
            let waited_ms = now_ns.saturating_sub(since_ns) as f64 * MS_PER_NS;
            if self.act.all_disabled() {
                self.end_plan(now_ns, cause);
            } else if waited_ms >= cfg.safety.disable_timeout_ms {
                let states = self.act.states_402(now_ns).unwrap_or_default();
                self.fault(
                    now_ns,
                    "canopen",
                    format!(
                        "the drive ({}) and brake ({}) were commanded disable voltage {waited_ms:.0} ms ago (safety.disable_timeout_ms = {} ms) and are not both seen disabled: stopping the nodes anyway",
                        states[0], states[1], cfg.safety.disable_timeout_ms
                    ),
                );
                self.end_plan(now_ns, cause);
            }
        }
        if now_ns >= self.next_cmd_ns {
            self.command_now = true;
        }
        self.flush_commands(now_ns);
    }
}
