//! The follower virtual rig stepped in real time inside the daemon
//! (`chainrig daemon --virtual-rig`), with the same watchdogs as `rig-sim`,
//! or its CANopen personality when the config has `[canopen]` nodes.

use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use crate::config::LoadedConfig;
use crate::core::dbc::DecodeTable;
use crate::core::frame::Frame;
use crate::io::bus::FrameBus;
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
    /// Fires at `next`, the rig's next step; made at the first poll, inside
    /// the runtime that polls it.
    timer: Option<Pin<Box<tokio::time::Sleep>>>,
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
                watchdogs: Watchdogs::of(&loaded.config),
            }
        };
        Ok(VirtualBus {
            rig,
            queue: Default::default(),
            items: Vec::with_capacity(16),
            answers: Vec::new(),
            next: tokio::time::Instant::now(),
            timer: None,
            dt: Duration::from_secs_f64(1.0 / rate),
            last_ns: 0,
        })
    }

    /// One step of the rig, when its time has come: its frames queued,
    /// stamped with the wall clock as the kernel would stamp them.
    fn step(&mut self) {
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
            return;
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

    fn deliver(&mut self, f: &Frame) {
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

impl FrameBus for VirtualBus {
    fn poll_recv(
        &mut self,
        cx: &mut Context<'_>,
        out: &mut Vec<Frame>,
        max: usize,
    ) -> Poll<std::io::Result<()>> {
        loop {
            if !self.queue.is_empty() {
                let n = self.queue.len().min(max);
                out.extend(self.queue.drain(..n));
                return Poll::Ready(Ok(()));
            }
            let next = self.next;
            let timer = self
                .timer
                .get_or_insert_with(|| Box::pin(tokio::time::sleep_until(next)));
            if timer.as_mut().poll(cx).is_pending() {
                return Poll::Pending;
            }
            self.step();
            let next = self.next;
            if let Some(t) = &mut self.timer {
                t.as_mut().reset(next);
            }
        }
    }

    fn send(&mut self, f: &Frame) -> std::io::Result<()> {
        self.deliver(f);
        Ok(())
    }
}
