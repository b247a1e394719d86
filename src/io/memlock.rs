//! Keeping the process's pages in RAM (`mlockall(2)`), for the processes
//! that keep time on the bus: the daemon's control loop and rig-sim.
//!
//! A code path run for the first time (the first condition, the first
//! fault) faults its pages in from the executable. From a local disk that
//! costs a seek or two; from a network file system or a cold cache it can
//! cost hundreds of milliseconds, and the 50 Hz commands and the CANopen
//! heartbeat stop meanwhile: the drive's heartbeat consumer trips and the
//! plan aborts on `command_gap`. Locking every page mapped at start-up
//! reads the whole executable once, before any plan runs.
//!
//! Only the pages mapped now are locked (`MCL_CURRENT`), not later ones:
//! with `MCL_FUTURE` an allocation past `RLIMIT_MEMLOCK` fails, which would
//! turn a long plan's growing buffers into a crash. Later heap pages are
//! anonymous memory, which costs no disk read unless the PC swaps.

use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::sys::resource::{RLIM_INFINITY, Resource, getrlimit};

/// Why the pages could not be locked, in the operator's terms.
#[derive(Debug, thiserror::Error)]
#[error(
    "could not lock the process's memory (mlockall: {errno}): RLIMIT_MEMLOCK is {limit} and this process maps more: raise it (LimitMEMLOCK=infinity in the systemd unit, `ulimit -l unlimited` in a shell) or grant CAP_IPC_LOCK; first-time code paths may stall the control loop"
)]
pub struct MemlockError {
    errno: nix::errno::Errno,
    limit: String,
}

/// Lock every page mapped now into RAM, reading the executable in.
pub fn lock_current_pages() -> Result<(), MemlockError> {
    mlockall(MlockAllFlags::MCL_CURRENT).map_err(|errno| MemlockError {
        errno,
        limit: match getrlimit(Resource::RLIMIT_MEMLOCK) {
            Ok((soft, _)) if soft != RLIM_INFINITY => format!("{} KiB", soft / 1024),
            Ok(_) => "unlimited".into(),
            Err(e) => format!("unknown ({e})"),
        },
    })
}
