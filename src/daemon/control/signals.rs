//! Signals: TERM, INT, HUP and QUIT listened for from the start, and the
//! safe stop each one begins (systemd told, the plan aborted, the daemon
//! exiting once the rig is idle). Apart because a signal outranks every
//! other wake-up.

use tokio::signal::unix::{Signal, SignalKind, signal};

use crate::core::events::AbortCause;
use crate::daemon::control::state::Loop;
use crate::daemon::error::DaemonError;
use crate::daemon::log::log;
use crate::io::can;

/// The signals the loop stops the rig for.
pub(super) struct Signals {
    pub(super) term: Signal,
    pub(super) int: Signal,
    pub(super) hup: Signal,
    pub(super) quit: Signal,
}

impl Signals {
    pub(super) fn listen() -> Result<Signals, DaemonError> {
        let term = signal(SignalKind::terminate()).map_err(DaemonError::Runtime)?;
        let int = signal(SignalKind::interrupt()).map_err(DaemonError::Runtime)?;
        // A closed SSH session (SIGHUP) or Ctrl-\ (SIGQUIT) must not kill a
        // running plan mid-run: both stop the rig safely like SIGTERM.
        let hup = signal(SignalKind::hangup()).map_err(DaemonError::Runtime)?;
        let quit = signal(SignalKind::quit()).map_err(DaemonError::Runtime)?;
        Ok(Signals {
            term,
            int,
            hup,
            quit,
        })
    }
}

impl Loop {
    pub(super) fn shutdown(&mut self, signal: &str) {
        log!("chainrig: {signal}: stopping the rig safely");
        if !self.shutting_down
            && let Some(n) = &self.notifier
        {
            n.send("STOPPING=1");
        }
        self.shutting_down = true;
        self.seq.handle_abort(
            can::now_ns(),
            AbortCause::Signal,
            format!("{signal} received"),
        );
    }
}
