//! The follower virtual rig stepped in real time inside the daemon
//! (`chainrig daemon --virtual-rig`), with the same watchdogs as `rig-sim`.

use std::time::Duration;

use crate::config::LoadedConfig;
use crate::core::dbc::DecodeTable;
use crate::core::frame::Frame;
use crate::io::can;
use crate::sim::rig::{Actuator, SimError, SimItem, Truth, VirtualRig};
use crate::sim::rigsim::Watchdogs;

/// The follower virtual rig stepped in real time inside the daemon, with
/// the same watchdogs as `rig-sim`; frames are stamped with the wall clock
/// as the kernel would stamp them.
pub struct VirtualBus {
    rig: VirtualRig,
    watchdogs: Watchdogs,
    queue: std::collections::VecDeque<Frame>,
    items: Vec<SimItem>,
    next: tokio::time::Instant,
    dt: Duration,
    last_ns: u64,
}

impl VirtualBus {
    /// `chain_off`: the in-process rig's chain is off (for the calibration
    /// plan; there is no operator to take it off mid-run).
    pub fn new(loaded: &LoadedConfig, chain_off: bool) -> Result<VirtualBus, SimError> {
        let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
        let rate = loaded.config.can.transducer_rate_hz;
        let mut truth = Truth::realistic(1, rate);
        truth.start_ns = can::now_ns();
        truth.chain_off = chain_off;
        Ok(VirtualBus {
            rig: VirtualRig::follower(&loaded.config, table, truth)?,
            watchdogs: Default::default(),
            queue: Default::default(),
            items: Vec::with_capacity(16),
            next: tokio::time::Instant::now(),
            dt: Duration::from_secs_f64(1.0 / rate),
            last_ns: 0,
        })
    }

    /// Cancel-safe: a step, once begun, completes before anything awaits.
    pub async fn recv(&mut self) -> Frame {
        loop {
            if let Some(f) = self.queue.pop_front() {
                return f;
            }
            tokio::time::sleep_until(self.next).await;
            let now = tokio::time::Instant::now();
            self.next = if self.next + Duration::from_millis(50) < now {
                now + self.dt
            } else {
                self.next + self.dt
            };
            self.watchdogs
                .apply(&mut self.rig, std::time::Instant::now());
            self.items.clear();
            let base = self.rig.now_ns();
            if self.rig.step(&mut self.items).is_err() {
                continue;
            }
            let wall = can::now_ns();
            for item in &self.items {
                if let SimItem::Frame(_, f) = item {
                    let mut f = *f;
                    f.timestamp_ns = (wall + (f.timestamp_ns - base)).max(self.last_ns);
                    self.last_ns = f.timestamp_ns;
                    self.queue.push_back(f);
                }
            }
        }
    }

    pub fn send(&mut self, f: &Frame) {
        if let Some(a) = self.rig.on_command(f) {
            let enable = match a {
                Actuator::Drive => self.rig.follow().drive_enable,
                Actuator::Brake => self.rig.follow().brake_enable,
            };
            self.watchdogs
                .on_command(a, enable, std::time::Instant::now());
        }
    }
}
