//! How punctual the control loop is. The sequencer's `command_gap` abort
//! says *that* the commands stopped; this says why. At every deadline the
//! loop's thread reads its own CPU time (`RUSAGE_THREAD`) and the time it
//! spent runnable but waiting for a CPU (`/proc/thread-self/schedstat`),
//! so a deadline handled more than one command period late is told as
//! one of three:
//!
//! - **waiting for a CPU**: the thread was runnable and other programs
//!   had the CPUs (what a real-time priority cures);
//! - **busy**: its own work took the time (the longest step is named);
//! - **not runnable**: stopped (SIGSTOP), or waiting in the kernel on
//!   something else (a page being read, a lock).
//!
//! Each is logged (the first few, then every 2^k-th) and counted in
//! `/status` `control_timing`, with the worst lateness since the start.

use std::fs::File;
use std::os::unix::fs::FileExt;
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
    /// Of those: the thread was runnable and waited for a CPU.
    pub late_waiting_for_cpu: u64,
    /// Of those: its own work took the time.
    pub late_busy: u64,
    /// Of those: it was not runnable (stopped, or waiting in the kernel).
    pub late_not_runnable: u64,
    /// The longest the loop spent on one wake-up (its handling and the
    /// sends and records that followed).
    pub busy_max_ms: f64,
    /// What that wake-up was.
    pub busy_max_in: &'static str,
}

/// The thread's own clocks: CPU time and run-queue wait, in ns.
#[derive(Debug, Clone, Copy, Default)]
struct ThreadClocks {
    cpu_ns: u64,
    wait_ns: u64,
}

/// Reads the calling thread's clocks; `schedstat` is its
/// `/proc/thread-self/schedstat`, opened by that thread.
fn read_clocks(schedstat: Option<&File>) -> ThreadClocks {
    let cpu_ns =
        nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_THREAD).map_or(0, |u| {
            let t = |tv: nix::sys::time::TimeVal| {
                tv.tv_sec() as u64 * 1_000_000_000 + tv.tv_usec() as u64 * 1000
            };
            t(u.user_time()) + t(u.system_time())
        });
    // "time on the CPU, time waiting on a run queue, time slices", in ns.
    let wait_ns = schedstat
        .and_then(|f| {
            let mut buf = [0u8; 96];
            let n = f.read_at(&mut buf, 0).ok()?;
            let text = std::str::from_utf8(&buf[..n]).ok()?;
            text.split_whitespace().nth(1)?.parse().ok()
        })
        .unwrap_or(0);
    ThreadClocks { cpu_ns, wait_ns }
}

pub struct LoopTiming {
    period_ms: f64,
    status: TimingStatus,
    busy_count: u64,
    /// The longest step since the last deadline, and what it was.
    since_deadline: (f64, &'static str),
    schedstat: Option<File>,
    at_deadline: ThreadClocks,
}

/// The first few of a kind are logged, then only the 2^k-th: a guest or a
/// PC that is late all the time must not flood the log.
fn worth_logging(n: u64) -> bool {
    n <= 10 || n.is_power_of_two()
}

impl LoopTiming {
    /// Made on the control thread: its clocks are the ones read.
    pub fn new(period_ms: f64) -> LoopTiming {
        let schedstat = File::open("/proc/thread-self/schedstat").ok();
        let at_deadline = read_clocks(schedstat.as_ref());
        LoopTiming {
            period_ms,
            status: TimingStatus::default(),
            busy_count: 0,
            since_deadline: (0.0, "nothing"),
            schedstat,
            at_deadline,
        }
    }

    /// A control deadline handled `late_ns` after it fell due.
    pub fn deadline(&mut self, late_ns: u64) {
        let late_ms = late_ns as f64 * MS_PER_NS;
        let now = read_clocks(self.schedstat.as_ref());
        let cpu_ms = now.cpu_ns.saturating_sub(self.at_deadline.cpu_ns) as f64 * MS_PER_NS;
        let wait_ms = now.wait_ns.saturating_sub(self.at_deadline.wait_ns) as f64 * MS_PER_NS;
        self.at_deadline = now;
        self.status.late_max_ms = self.status.late_max_ms.max(late_ms);
        if late_ms > self.period_ms {
            self.status.late_count += 1;
            // Since the last deadline the thread ran, waited on a run
            // queue, or neither; the lateness is whichever took most of it.
            let lost_ms = late_ms + self.period_ms;
            let why = if wait_ms >= 0.5 * late_ms {
                self.status.late_waiting_for_cpu += 1;
                format!(
                    "the thread was runnable and waited {wait_ms:.0} ms for a CPU that other programs had (see daemon.realtime_priority)"
                )
            } else if cpu_ms >= 0.5 * late_ms {
                self.status.late_busy += 1;
                let (step_ms, what) = self.since_deadline;
                format!(
                    "the loop was busy: {cpu_ms:.0} ms of its own CPU, the longest step {step_ms:.1} ms ({what})"
                )
            } else {
                self.status.late_not_runnable += 1;
                format!(
                    "the thread was not runnable for {:.0} ms (stopped, or waiting in the kernel: a page being read, a lock); it ran {cpu_ms:.0} ms and waited {wait_ms:.0} ms for a CPU",
                    (lost_ms - cpu_ms - wait_ms).max(0.0)
                )
            };
            if worth_logging(self.status.late_count) {
                log!(
                    "chainrig: control deadline handled {late_ms:.0} ms late (more than one {:.0} ms command period; {} so far): {why}",
                    self.period_ms,
                    self.status.late_count
                );
            }
        }
        self.since_deadline = (0.0, "nothing");
    }

    /// One wake-up of the loop took `took`, handling `what`.
    pub fn busy(&mut self, what: &'static str, took: Duration) {
        let ms = took.as_secs_f64() * 1e3;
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
