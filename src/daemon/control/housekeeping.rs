//! Housekeeping: its 10 Hz timer, and the chores it runs (the recorder
//! watched, systemd's keep-alive, Foxglove pumped (with `/rig/signals`
//! between plans), the snapshot refreshed;
//! once a second the frame rate, bus load, kernel drop counters and the
//! controller's error state). Apart from the control deadline, which it
//! must never delay.

use std::time::Duration;

use crate::daemon::control::state::Loop;
use crate::io::can;
use crate::math::units::{NS_PER_MS, S_PER_NS};

/// Housekeeping's timer, when the clock says it is next due, and how many
/// times it has run.
pub(super) struct HouseTimer {
    pub(super) interval: tokio::time::Interval,
    pub(super) next_ns: u64,
    pub(super) count: u64,
}

impl HouseTimer {
    /// Started on the loop's runtime.
    pub(super) fn start() -> HouseTimer {
        // Housekeeping at 10 Hz: the API snapshot, and once a second the
        // rates and kernel counters. The sequencer's own deadline drives control.
        let mut housekeeping = tokio::time::interval(Duration::from_millis(100));
        housekeeping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let next_house_ns = can::now_ns() + 100 * NS_PER_MS as u64;
        HouseTimer {
            interval: housekeeping,
            next_ns: next_house_ns,
            count: 0,
        }
    }
}

impl Loop {
    /// Ten times a second: the recorder watched, systemd's keep-alive, the
    /// API snapshot; once a second the rates and kernel counters.
    pub(super) fn housekeeping(&mut self, n_house: u64) {
        self.watch_recorder(can::now_ns());
        // The keep-alive comes from this loop, so a stalled loop is what
        // systemd's watchdog sees.
        if let Some(n) = &self.notifier {
            n.send("WATCHDOG=1");
        }
        if let Some(fx) = &mut self.foxglove {
            if self.seq.is_idle() {
                fx.idle_signal(self.seq.last_sample());
            }
            fx.pump();
        }
        if n_house.is_multiple_of(10) {
            self.each_second(can::now_ns());
        }
        self.refresh_shared();
    }

    /// Once a second: rates, kernel drop counters, controller state.
    fn each_second(&mut self, now: u64) {
        let span_s = (now.saturating_sub(self.window_start_ns)) as f64 * S_PER_NS;
        if span_s > 0.0 {
            self.bus.frames_per_s = self.frames_window as f64 / span_s;
            self.bus.bus_load_percent =
                100.0 * self.bits_window / span_s / self.loaded.config.daemon.bitrate_bit_s;
        }
        self.frames_window = 0;
        self.bits_window = 0.0;
        self.window_start_ns = now;
        if let Some(d) = can::kernel_drops(&self.iface) {
            let base = *self.drops_at_start.get_or_insert(d);
            let since = d.total_rx().saturating_sub(base.total_rx());
            if since > self.bus.kernel_drops_since_start {
                self.seq.handle_fault(
                    now,
                    "kernel",
                    format!(
                        "{}: the kernel dropped {} received frames (rx_dropped {}, rx_over_errors {}, rx_fifo_errors {})",
                        self.iface,
                        since - self.bus.kernel_drops_since_start,
                        d.rx_dropped,
                        d.rx_over_errors,
                        d.rx_fifo_errors
                    ),
                );
            }
            self.bus.kernel_drops = d;
            self.bus.kernel_drops_since_start = since;
        }
        if let Ok(ci) = socketcan::CanInterface::open(&self.iface)
            && let Ok(Some(state)) = ci.state()
        {
            match state {
                socketcan::nl::CanState::BusOff => self.seq.handle_bus_off(now),
                socketcan::nl::CanState::ErrorPassive => {
                    self.seq.handle_error_passive(now);
                }
                _ => {}
            }
        }
    }
}
