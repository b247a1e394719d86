//! The sequencer and either personality of the virtual rig, wired with no
//! delay in simulated time: the reference protocol (the follower rig with
//! its 200 ms command watchdog) or CANopen (the CANopen devices answering
//! NMT, SDO, SYNC and RPDOs). The same code drives both: what differs is
//! the rig config alone.

use std::collections::VecDeque;

use chainrig::config::LoadedConfig;
use chainrig::core::analyse::RunResult;
use chainrig::core::events::RigEvent;
use chainrig::core::frame::Frame;
use chainrig::core::sequencer::{Command, Output, Sequencer};
use chainrig::sim::canopen::CanopenRig;
use chainrig::sim::rig::{SimItem, Truth, TruthReport, VirtualRig};

pub enum Rig {
    Reference {
        rig: Box<VirtualRig>,
        last_cmd_ns: u64,
    },
    Canopen(Box<CanopenRig>),
}

pub struct Stand {
    pub rig: Rig,
    pub seq: Sequencer,
    pub recorded: Vec<Output>,
    pub finished: bool,
    /// chainrig is alive: its frames reach the rig and it gets its ticks.
    pub alive: bool,
    /// chainrig is stopped (SIGSTOP): what the rig sends waits here, as in
    /// the kernel's receive buffer, and no tick comes.
    held: Option<Vec<Frame>>,
    items: Vec<SimItem>,
    answers: Vec<Frame>,
    queue: VecDeque<Frame>,
    dt_ns: u64,
}

impl Stand {
    /// The personality the config asks for: CANopen when it has `[canopen]`.
    pub fn new(loaded: &LoadedConfig, truth: Truth) -> Stand {
        let dt_ns = (1e9 / truth.rate_hz).round() as u64;
        let rig = if loaded.config.canopen.is_some() {
            Rig::Canopen(Box::new(
                CanopenRig::new(&loaded.config, truth, "rig.toml").unwrap(),
            ))
        } else {
            let table =
                chainrig::core::dbc::DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)
                    .unwrap();
            let rig = VirtualRig::follower(&loaded.config, table, truth).unwrap();
            let t0 = rig.now_ns();
            Rig::Reference {
                rig: Box::new(rig),
                last_cmd_ns: t0,
            }
        };
        Stand {
            rig,
            seq: Sequencer::new(loaded, true).unwrap(),
            recorded: Vec::new(),
            finished: false,
            alive: true,
            held: None,
            items: Vec::new(),
            answers: Vec::new(),
            queue: VecDeque::new(),
            dt_ns,
        }
    }

    pub fn now(&self) -> u64 {
        match &self.rig {
            Rig::Reference { rig, .. } => rig.now_ns(),
            Rig::Canopen(r) => r.now_ns(),
        }
    }

    pub fn speed_in_rpm(&self) -> f64 {
        match &self.rig {
            Rig::Reference { rig, .. } => rig.speed_in_rpm(),
            Rig::Canopen(r) => r.speed_in_rpm(),
        }
    }

    pub fn truth(&mut self) -> TruthReport {
        match &mut self.rig {
            Rig::Reference { rig, .. } => rig.report().clone(),
            Rig::Canopen(r) => r.physics().report().clone(),
        }
    }

    pub fn canopen(&mut self) -> &mut CanopenRig {
        match &mut self.rig {
            Rig::Canopen(r) => r,
            Rig::Reference { .. } => panic!("not the CANopen personality"),
        }
    }

    /// The sequencer's outputs: recorded, and what it sends delivered to
    /// the rig, whose answers come straight back.
    fn drain(&mut self) {
        loop {
            while let Some(o) = self.seq.poll_output() {
                match &o {
                    Output::Send(f) if self.alive => match &mut self.rig {
                        Rig::Reference { rig, last_cmd_ns } => {
                            if rig.on_command(f).is_some() {
                                *last_cmd_ns = f.timestamp_ns;
                            }
                        }
                        Rig::Canopen(r) => {
                            self.answers.clear();
                            r.on_frame(f, &mut self.answers);
                            self.queue.extend(self.answers.drain(..));
                        }
                    },
                    Output::PlanFinished(_) => self.finished = true,
                    _ => {}
                }
                self.recorded.push(o);
            }
            let Some(f) = self.queue.pop_front() else {
                return;
            };
            self.seq.handle_frame(&f);
        }
    }

    /// One transducer period of the rig, then the sequencer's timer if due.
    pub fn step(&mut self) {
        let now = self.now();
        self.items.clear();
        match &mut self.rig {
            Rig::Reference { rig, last_cmd_ns } => {
                // The actuators' own 200 ms watchdogs.
                let f = rig.follow_mut();
                if now.saturating_sub(*last_cmd_ns) > 200_000_000 {
                    f.drive_enable = false;
                    f.brake_enable = false;
                }
                f.drive_state = u8::from(f.drive_enable);
                f.brake_state = u8::from(f.brake_enable);
                rig.step(&mut self.items).unwrap();
            }
            Rig::Canopen(r) => r.step(&mut self.items).unwrap(),
        }
        for item in std::mem::take(&mut self.items) {
            if let SimItem::Frame(_, frame) = item {
                if let Some(held) = &mut self.held {
                    held.push(frame);
                    continue;
                }
                self.seq.handle_frame(&frame);
                self.drain();
            }
        }
        // Late in the period, after the transducers' frames, before the next.
        let tick = now + self.dt_ns * 3 / 4;
        if self.alive && self.held.is_none() && self.seq.poll_timeout().is_some_and(|t| t <= tick) {
            self.seq.handle_timeout(tick);
            self.drain();
        }
    }

    /// chainrig stopped for `ms` of rig time (SIGSTOP, SIGCONT): the rig
    /// runs on and its frames wait. Then as the daemon's loop resumes: the
    /// overdue deadline first, then the backlog in batches of
    /// `FRAME_BATCH`, the deadline served between batches whenever due.
    /// Returns the time it resumed.
    pub fn stall(&mut self, ms: u64) -> u64 {
        let end = self.now() + ms * 1_000_000;
        self.held = Some(Vec::new());
        while self.now() < end {
            self.step();
        }
        let backlog = self.held.take().unwrap();
        let resumed = self.now();
        self.seq.handle_timeout(resumed);
        self.drain();
        for batch in backlog.chunks(chainrig::daemon::FRAME_BATCH) {
            for f in batch {
                self.seq.handle_frame(f);
                self.drain();
            }
            if self.seq.poll_timeout().is_some_and(|t| t <= resumed) {
                self.seq.handle_timeout(resumed);
                self.drain();
            }
        }
        resumed
    }

    pub fn command(&mut self, c: Command) {
        let now = self.now();
        self.seq.handle_command(now, c).unwrap();
        self.drain();
    }

    pub fn start(&mut self) {
        self.command(Command::Start {
            recording: "plan.mcap".into(),
        });
    }

    pub fn run_until(&mut self, limit_s: f64, mut done: impl FnMut(&Stand) -> bool) {
        let end = self.now() + (limit_s * 1e9) as u64;
        while !done(self) {
            assert!(self.now() < end, "not done after {limit_s} s of rig time");
            self.step();
        }
    }

    pub fn events(&self) -> Vec<(u64, RigEvent)> {
        self.recorded
            .iter()
            .filter_map(|o| match o {
                Output::Event(t, e) => Some((*t, e.clone())),
                _ => None,
            })
            .collect()
    }

    pub fn runs(&self) -> Vec<RunResult> {
        self.recorded
            .iter()
            .filter_map(|o| match o {
                Output::Run(_, r) => Some((**r).clone()),
                _ => None,
            })
            .collect()
    }

    pub fn sent(&self) -> impl Iterator<Item = &Frame> {
        self.recorded.iter().filter_map(|o| match o {
            Output::Send(f) => Some(f),
            _ => None,
        })
    }

    pub fn received(&self) -> impl Iterator<Item = &Frame> {
        self.recorded.iter().filter_map(|o| match o {
            Output::RecordRx(f) => Some(f),
            _ => None,
        })
    }
}
