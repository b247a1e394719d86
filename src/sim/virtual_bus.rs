//! The follower virtual rig stepped in real time inside the daemon
//! (`chainrig daemon --virtual-rig`), with the same watchdogs as `rig-sim`,
//! or its CANopen personality when the config has `[canopen]` nodes.

use std::time::Duration;

use crate::config::LoadedConfig;
use crate::core::dbc::DecodeTable;
use crate::core::frame::Frame;
use crate::io::can;
use crate::sim::canopen::{CanopenRig, CanopenSimError};
use crate::sim::rig::{Actuator, SimError, SimItem, Truth, VirtualRig};
use crate::sim::rigsim::Watchdogs;

enum Rig {
    Reference {
        rig: Box<VirtualRig>,
        watchdogs: Watchdogs,
    },
    Canopen(Box<CanopenRig>),
}

/// The follower virtual rig stepped in real time inside the daemon, with
/// the same watchdogs as `rig-sim`; frames are stamped with the wall clock
/// as the kernel would stamp them.
pub struct VirtualBus {
    rig: Rig,
    queue: std::collections::VecDeque<Frame>,
    items: Vec<SimItem>,
    answers: Vec<Frame>,
    next: tokio::time::Instant,
    dt: Duration,
    last_ns: u64,
}

impl VirtualBus {
    /// `chain_off`: the in-process rig's chain is off (for the calibration
    /// plan; there is no operator to take it off mid-run).
    pub fn new(loaded: &LoadedConfig, chain_off: bool) -> Result<VirtualBus, CanopenSimError> {
        let rate = loaded.config.can.transducer_rate_hz;
        let mut truth = Truth::realistic(1, rate);
        truth.start_ns = can::now_ns();
        truth.chain_off = chain_off;
        let rig = if loaded.config.canopen.is_some() {
            Rig::Canopen(Box::new(CanopenRig::new(
                &loaded.config,
                truth,
                &loaded.source,
            )?))
        } else {
            let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)
                .map_err(SimError::from)?;
            Rig::Reference {
                rig: Box::new(VirtualRig::follower(&loaded.config, table, truth)?),
                watchdogs: Default::default(),
            }
        };
        Ok(VirtualBus {
            rig,
            queue: Default::default(),
            items: Vec::with_capacity(16),
            answers: Vec::new(),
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
            self.items.clear();
            let (base, stepped) = match &mut self.rig {
                Rig::Reference { rig, watchdogs } => {
                    watchdogs.apply(rig, std::time::Instant::now());
                    let base = rig.now_ns();
                    (base, rig.step(&mut self.items).is_ok())
                }
                Rig::Canopen(rig) => {
                    let base = rig.now_ns();
                    (base, rig.step(&mut self.items).is_ok())
                }
            };
            if !stepped {
                continue;
            }
            let wall = can::now_ns();
            for item in &self.items {
                if let SimItem::Frame(_, f) = item {
                    let mut f = *f;
                    f.timestamp_ns = (wall + f.timestamp_ns.saturating_sub(base)).max(self.last_ns);
                    self.last_ns = f.timestamp_ns;
                    self.queue.push_back(f);
                }
            }
        }
    }

    pub fn send(&mut self, f: &Frame) {
        match &mut self.rig {
            Rig::Reference { rig, watchdogs } => {
                if let Some(a) = rig.on_command(f) {
                    let enable = match a {
                        Actuator::Drive => rig.follow().drive_enable,
                        Actuator::Brake => rig.follow().brake_enable,
                    };
                    watchdogs.on_command(a, enable, std::time::Instant::now());
                }
            }
            Rig::Canopen(rig) => {
                let sim_frame = Frame {
                    timestamp_ns: rig.now_ns(),
                    ..*f
                };
                self.answers.clear();
                rig.on_frame(&sim_frame, &mut self.answers);
                let wall = can::now_ns().max(self.last_ns);
                for a in &self.answers {
                    self.last_ns = wall;
                    self.queue.push_back(Frame {
                        timestamp_ns: wall,
                        ..*a
                    });
                }
            }
        }
    }
}
