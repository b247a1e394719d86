//! The sequencer's deadline on the loop's timer: armed again whenever
//! `poll_timeout` moves, how late it was handled (for the timing account),
//! and its handling. Apart because it is the one wake-up the loop exists
//! for: commands at 50 Hz, staleness, the stop sequence, SYNC.

use std::pin::Pin;
use std::time::Duration;

use tokio::time::Sleep;

use crate::daemon::control::state::Loop;
use crate::io::can;

/// The sequencer's next deadline as the loop's timer keeps it.
pub(super) struct Deadline {
    /// What the sequencer asked for, on the frames' clock.
    due_ns: Option<u64>,
    /// When that was armed: a deadline already past then (the sequencer
    /// asks for "now") is late only from that moment on.
    armed_ns: u64,
}

impl Deadline {
    /// None yet: the first turn arms it.
    pub(super) fn unarmed() -> Deadline {
        Deadline {
            due_ns: None,
            armed_ns: 0,
        }
    }

    /// Armed again, and the loop's timer with it, when the sequencer's
    /// deadline moved.
    pub(super) fn arm(&mut self, due: Option<u64>, control: Pin<&mut Sleep>) {
        if due != self.due_ns {
            let now = can::now_ns();
            *self = Deadline {
                due_ns: due,
                armed_ns: now,
            };
            let wait = Duration::from_nanos(due.map_or(u64::MAX / 4, |d| d.saturating_sub(now)));
            control.reset(tokio::time::Instant::now() + wait);
        }
    }

    /// How late handling it at `now_ns` is.
    fn late_ns(&self, now_ns: u64) -> u64 {
        self.due_ns
            .map_or(0, |d| now_ns.saturating_sub(d.max(self.armed_ns)))
    }

    pub(super) fn is_due(&self, now_ns: u64) -> bool {
        self.due_ns.is_some_and(|d| now_ns >= d)
    }
}

impl Loop {
    /// The sequencer's deadline, handled: commands, staleness, the stop
    /// sequence, the CANopen master's heartbeat and SYNC.
    pub(super) fn on_deadline(&mut self, deadline: &mut Deadline) {
        let now = can::now_ns();
        if deadline.due_ns.is_some() {
            self.timing.deadline(deadline.late_ns(now));
        }
        self.seq.handle_timeout(now);
        // Re-armed even if the due time did not move (nothing was sent).
        deadline.due_ns = None;
    }
}
