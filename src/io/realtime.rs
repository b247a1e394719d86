//! Real-time scheduling for the threads that keep the rig's time: the
//! daemon's control loop and rig-sim's bus loop. A rig PC also runs a
//! browser, a report, a backup; at normal priority a burst of their work
//! delays the 50 Hz commands past the command-gap limit. `SCHED_FIFO`
//! puts the thread ahead of every normal one, and the kernel's real-time
//! throttling (`sched_rt_runtime_us`) still keeps a share for the rest.
//!
//! `unsafe` here: `sched_setscheduler` and `sched_getscheduler`
//! (ARCHITECTURE.md lists every file allowed `unsafe`).
#![allow(unsafe_code)]

use nix::sys::resource::{Resource, getrlimit};
use serde::Serialize;

/// What the daemon asked for and got, for `/status` `realtime`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RealtimeStatus {
    /// The `SCHED_FIFO` priority asked for; 0: not asked.
    pub priority: u8,
    /// The control thread runs at it.
    pub granted: bool,
    /// Why not, when it was asked for and refused.
    pub error: Option<String>,
}

/// `SCHED_FIFO` was refused, with the limit the process has and how to grant it.
#[derive(Debug, thiserror::Error)]
#[error(
    "SCHED_FIFO priority {priority} refused: {source}; the process may use real-time priorities up to {limit} (RLIMIT_RTPRIO). Grant it with LimitRTPRIO={priority} in the systemd unit (deploy/chainrig.service does), `ulimit -r {priority}`, or CAP_SYS_NICE; the control loop runs at normal priority meanwhile"
)]
pub struct RealtimeError {
    /// The priority asked for.
    pub priority: u8,
    /// `RLIMIT_RTPRIO`'s soft limit (`any` when unlimited).
    pub limit: String,
    /// The error `sched_setscheduler` gave.
    pub source: std::io::Error,
}

/// Puts the calling thread under `SCHED_FIFO` at `priority`, with
/// `SCHED_RESET_ON_FORK`, so that no thread it starts later (a runtime's
/// worker, a helper) inherits the policy: only this thread is real-time.
pub fn make_current_thread_realtime(priority: u8) -> Result<(), RealtimeError> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pid 0 is the calling thread; `param` outlives the call.
    let rc = unsafe {
        libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param)
    };
    if rc == 0 {
        return Ok(());
    }
    let source = std::io::Error::last_os_error();
    let limit = match getrlimit(Resource::RLIMIT_RTPRIO) {
        Ok((soft, _)) if soft == libc::RLIM_INFINITY => "any".to_string(),
        Ok((soft, _)) => soft.to_string(),
        Err(e) => format!("unknown ({e})"),
    };
    Err(RealtimeError {
        priority,
        limit,
        source,
    })
}

/// The calling thread's policy is `SCHED_FIFO`.
pub fn current_thread_is_realtime() -> bool {
    // SAFETY: pid 0 is the calling thread.
    let policy = unsafe { libc::sched_getscheduler(0) };
    policy >= 0 && policy & !libc::SCHED_RESET_ON_FORK == libc::SCHED_FIFO
}

/// Asks for `priority` (0: nothing) on the calling thread and says how it went.
pub fn request(priority: u8) -> RealtimeStatus {
    if priority == 0 {
        return RealtimeStatus::default();
    }
    match make_current_thread_realtime(priority) {
        Ok(()) => RealtimeStatus {
            priority,
            granted: true,
            error: None,
        },
        Err(e) => RealtimeStatus {
            priority,
            granted: false,
            error: Some(e.to_string()),
        },
    }
}
