//! Stalls of the machine the tests run on, measured, so that timing is
//! judged on what the processes under test were given, not on a wall
//! clock that ran while they could not. An emulated guest on a shared host
//! is sometimes not run at all for 0.5–0.8 s (one vCPU or all of them); a
//! loaded native machine can stall too.
//!
//! One watcher thread per CPU, pinned to it and real-time where the system
//! allows, wakes every millisecond; a wake-up more than
//! [`stall_min_ms`] late is a stall of that CPU from when it should have
//! woken to when it did, on the realtime clock (the clock of the kernel's
//! frame timestamps). A stall of any CPU counts: the process under test
//! may have been on it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

/// Wake-ups later than this are stalls: 5 ms natively (a real-time
/// watcher's own jitter is well under one), 15 ms in the emulated guest.
pub fn stall_min_ms() -> f64 {
    if emulated() { 15.0 } else { 5.0 }
}

fn emulated() -> bool {
    std::env::var("CHAINRIG_VCAN_EMULATED").is_ok_and(|v| v == "1")
}

/// How often a watcher wakes: natively every millisecond; in the emulated
/// guest, where each wake-up costs tens of microseconds of emulation, every 5.
fn tick() -> Duration {
    if emulated() {
        Duration::from_millis(5)
    } else {
        Duration::from_millis(1)
    }
}

/// A stall: (start, end) in ns of the realtime clock, and the CPU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stall {
    pub start_ns: u64,
    pub end_ns: u64,
    pub cpu: usize,
}

impl Stall {
    pub fn ms(&self) -> f64 {
        (self.end_ns - self.start_ns) as f64 * 1e-6
    }
}

pub struct StallWatch {
    stalls: Arc<Mutex<Vec<Stall>>>,
    _stop: Arc<AtomicBool>,
    realtime: bool,
}

fn now_ns() -> u64 {
    chainrig::io::can::now_ns()
}

/// Pins the calling thread to `cpu` and asks for SCHED_FIFO 90 (above
/// the daemon's 20): whether it got the priority.
fn pin_and_raise(cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is empty; CPU_SET on an index below
    // CPU_SETSIZE; sched_setaffinity/sched_setscheduler on this thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        let p = libc::sched_param { sched_priority: 90 };
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0
    }
}

impl StallWatch {
    /// The process's one watch, started at its first use.
    pub fn get() -> &'static StallWatch {
        static W: OnceLock<StallWatch> = OnceLock::new();
        W.get_or_init(StallWatch::start)
    }

    fn start() -> StallWatch {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let stalls = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel();
        for cpu in 0..cpus {
            let (stalls, stop, tx) = (Arc::clone(&stalls), Arc::clone(&stop), tx.clone());
            std::thread::Builder::new()
                .name(format!("stall-watch-{cpu}"))
                .spawn(move || {
                    let _ = tx.send(pin_and_raise(cpu));
                    let tick = tick();
                    let tick_ns = tick.as_nanos() as u64;
                    let mut due = now_ns() + tick_ns;
                    while !stop.load(Ordering::Relaxed) {
                        std::thread::sleep(tick);
                        let t = now_ns();
                        if t > due + (stall_min_ms() * 1e6) as u64 {
                            stalls.lock().unwrap().push(Stall {
                                start_ns: due,
                                end_ns: t,
                                cpu,
                            });
                        }
                        due = t + tick_ns;
                    }
                })
                .expect("a stall-watch thread");
        }
        drop(tx);
        let realtime = rx.iter().take(cpus).all(|r| r);
        StallWatch {
            stalls,
            _stop: stop,
            realtime,
        }
    }

    /// Whether every watcher runs at real-time priority (else a busy
    /// machine delays the watchers too, which counts as a stall).
    pub fn realtime(&self) -> bool {
        self.realtime
    }

    /// The stalls that overlap `[t0_ns, t1_ns]`.
    pub fn within(&self, t0_ns: u64, t1_ns: u64) -> Vec<Stall> {
        self.stalls
            .lock()
            .unwrap()
            .iter()
            .filter(|s| s.end_ns > t0_ns && s.start_ns < t1_ns)
            .copied()
            .collect()
    }

    /// How much of `[t0_ns, t1_ns]` some CPU was stalled, in ms (the
    /// union of the stalls, clipped to the interval).
    pub fn stalled_ms(&self, t0_ns: u64, t1_ns: u64) -> f64 {
        let mut spans: Vec<(u64, u64)> = self
            .within(t0_ns, t1_ns)
            .iter()
            .map(|s| (s.start_ns.max(t0_ns), s.end_ns.min(t1_ns)))
            .collect();
        spans.sort();
        let mut total = 0u64;
        let mut cur: Option<(u64, u64)> = None;
        for (a, b) in spans {
            cur = match cur {
                Some((ca, cb)) if a <= cb => Some((ca, cb.max(b))),
                Some((ca, cb)) => {
                    total += cb - ca;
                    Some((a, b))
                }
                None => Some((a, b)),
            };
        }
        if let Some((a, b)) = cur {
            total += b - a;
        }
        total as f64 * 1e-6
    }

    /// The longest stall overlapping the interval, in ms (0 if none).
    pub fn longest_ms(&self, t0_ns: u64, t1_ns: u64) -> f64 {
        self.within(t0_ns, t1_ns)
            .iter()
            .map(Stall::ms)
            .fold(0.0, f64::max)
    }

    /// The stalls of the interval as one line each, for a failure message.
    pub fn describe(&self, t0_ns: u64, t1_ns: u64) -> String {
        let v = self.within(t0_ns, t1_ns);
        if v.is_empty() {
            return "no stall of this machine was measured".into();
        }
        v.iter()
            .map(|s| {
                format!(
                    "CPU {} stalled {:.0} ms, {:.3} s into the interval",
                    s.cpu,
                    s.ms(),
                    s.start_ns.saturating_sub(t0_ns) as f64 * 1e-9
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}
