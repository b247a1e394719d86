//! The recorder watched ten times a second: a dead recorder thread started
//! again (up to [`RECORDER_RESTARTS`] times, then the daemon gives up once
//! the rig is safe), a stalled disk stopping the plan safely, dropped
//! messages reported as a fault. Apart from the notices: these are the
//! loop's own checks, made whether or not the recorder says anything.

use crate::core::events::AbortCause;
use crate::daemon::control::state::Loop;
use crate::daemon::log::log;

/// Recorder threads started again after dying, before the daemon gives up
/// and exits for systemd to restart it.
const RECORDER_RESTARTS: u32 = 3;

impl Loop {
    /// Ten times a second: the recorder keeps up, or the plan stops safely
    /// within `daemon.recorder_stall_abort_ms` of the disk's last progress.
    pub(super) fn watch_recorder(&mut self, now: u64) {
        if let Some(why) = self.recorder.died() {
            self.recorder_deaths += 1;
            let message = format!(
                "the recorder thread died ({why}): stopping the plan safely; the recording written so far stays readable"
            );
            log!("chainrig: recorder: {message}");
            self.recorder_error = Some(message.clone());
            self.seq.handle_abort(now, AbortCause::Recording, message);
            if self.recorder_deaths > RECORDER_RESTARTS {
                self.recorder_given_up = Some(format!(
                    "the recorder thread died {} times",
                    self.recorder_deaths
                ));
            } else {
                self.recorder.restart();
                log!(
                    "chainrig: recorder: a new recorder thread is running ({} of {RECORDER_RESTARTS} restarts)",
                    self.recorder_deaths
                );
            }
        }
        self.recorder.pump();
        let stalled = self.recorder.stalled_for();
        if stalled >= self.stall_limit && !self.seq.is_idle() && !self.stall_aborted {
            self.stall_aborted = true;
            let st = self.recorder.stats();
            let message = format!(
                "the disk has taken no message for {} ms ({} waiting; limit daemon.recorder_stall_abort_ms = {} ms): stopping the plan safely; what is queued is still written",
                stalled.as_millis(),
                st.queued,
                self.stall_limit.as_millis()
            );
            log!("chainrig: recorder: {message}");
            self.recorder_error = Some(format!("recorder stalled: {message}"));
            self.seq.handle_abort(now, AbortCause::Recording, message);
        }
        let dropped = self.recorder.stats().messages_dropped;
        if dropped > self.messages_dropped_seen {
            self.seq.handle_fault(
                now,
                "recorder",
                format!(
                    "{} messages dropped: the disk fell more than {} messages behind",
                    dropped - self.messages_dropped_seen,
                    crate::daemon::recorder::OVERFLOW_MAX
                ),
            );
            self.messages_dropped_seen = dropped;
        }
    }
}
