//! How punctual the control loop is. The sequencer's `command_gap` abort
//! says *that* the commands stopped; this says why: each deadline handled
//! later than one command period is logged with the loop's longest step
//! since the deadline before, so a slow step of ours (busy) is told apart
//! from a loop that was not running at all (the thread not scheduled, the
//! process stopped, a page being read). `/status` `control_timing` keeps
//! the worst of both since the daemon started.

use std::time::Duration;

use serde::Serialize;

use crate::daemon::log::log;
use crate::math::units::MS_PER_NS;

/// `/status` `control_timing`.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct TimingStatus {
    /// The latest a control deadline was handled after it fell due.
    pub late_max_ms: f64,
    /// Deadlines handled more than one command period late.
    pub late_count: u64,
    /// The longest the loop spent on one wake-up (its handling and the
    /// sends and records that followed).
    pub busy_max_ms: f64,
    /// What that wake-up was.
    pub busy_max_in: &'static str,
}

pub struct LoopTiming {
    period_ms: f64,
    status: TimingStatus,
    busy_count: u64,
    /// The longest step since the last deadline, and what it was.
    since_deadline: (f64, &'static str),
    /// Every step since the last deadline: (wake-ups, ms in total).
    total_since_deadline: (u64, f64),
}

/// The first few of a kind are logged, then only the 2^k-th: a guest or a
/// PC that is late all the time must not flood the log.
fn worth_logging(n: u64) -> bool {
    n <= 10 || n.is_power_of_two()
}

impl LoopTiming {
    pub fn new(period_ms: f64) -> LoopTiming {
        LoopTiming {
            period_ms,
            status: TimingStatus::default(),
            busy_count: 0,
            since_deadline: (0.0, "nothing"),
            total_since_deadline: (0, 0.0),
        }
    }

    /// A control deadline handled `late_ns` after it fell due.
    pub fn deadline(&mut self, late_ns: u64) {
        let late_ms = late_ns as f64 * MS_PER_NS;
        self.status.late_max_ms = self.status.late_max_ms.max(late_ms);
        if late_ms > self.period_ms {
            self.status.late_count += 1;
            if worth_logging(self.status.late_count) {
                let (step_ms, what) = self.since_deadline;
                let (steps, total_ms) = self.total_since_deadline;
                let why = if total_ms > 0.5 * late_ms {
                    "the loop was busy"
                } else {
                    "the loop was not running (its thread not scheduled, the process stopped, or a page being read)"
                };
                log!(
                    "chainrig: control deadline handled {late_ms:.0} ms late (more than one {:.0} ms command period; {} so far): {why}: since the last deadline {steps} wake-ups took {total_ms:.1} ms, the longest {step_ms:.1} ms ({what})",
                    self.period_ms,
                    self.status.late_count
                );
            }
        }
        self.since_deadline = (0.0, "nothing");
        self.total_since_deadline = (0, 0.0);
    }

    /// One wake-up of the loop took `took`, handling `what`.
    pub fn busy(&mut self, what: &'static str, took: Duration) {
        let ms = took.as_secs_f64() * 1e3;
        self.total_since_deadline.0 += 1;
        self.total_since_deadline.1 += ms;
        if ms > self.since_deadline.0 {
            self.since_deadline = (ms, what);
        }
        if ms > self.status.busy_max_ms {
            self.status.busy_max_ms = ms;
            self.status.busy_max_in = what;
        }
        if ms > self.period_ms {
            self.busy_count += 1;
            if worth_logging(self.busy_count) {
                log!(
                    "chainrig: the control loop spent {ms:.0} ms handling {what} (more than one {:.0} ms command period)",
                    self.period_ms
                );
            }
        }
    }

    pub fn status(&self) -> TimingStatus {
        self.status
    }
}
