//! The operator's commands: start (a test plan or the chain-off
//! calibration), pause, resume, abort and confirming a prompt.

use crate::core::events::{AbortCause, RigEvent};
use crate::core::pipeline::SegmentMode;
use crate::core::plan::{plan_conditions, sweep_conditions};
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::api::{Command, CommandError, Output};
use crate::core::sequencer::state::State;
use crate::core::session::Session;

impl Sequencer {
    /// An operator command. Refused ones change nothing.
    pub fn handle_command(&mut self, now_ns: u64, cmd: Command) -> Result<(), CommandError> {
        let now_ns = self.clock(now_ns);
        match cmd {
            Command::Start { recording } => {
                if self.active() {
                    return Err(CommandError::Busy(self.state.name()));
                }
                self.start(now_ns, recording, false);
            }
            Command::StartCalibration { recording } => {
                if self.active() {
                    return Err(CommandError::Busy(self.state.name()));
                }
                self.start(now_ns, recording, true);
            }
            Command::Abort => {
                if !self.active() {
                    return Err(CommandError::NotRunning);
                }
                self.abort(now_ns, AbortCause::Operator, "operator abort".into());
            }
            Command::Pause => match self.state {
                State::Settle { cond, repeat, .. } | State::Run { cond, repeat, .. } => {
                    if let State::Run { .. } = self.state {
                        self.run_abort(now_ns, cond, repeat, "paused");
                    }
                    self.event(now_ns, RigEvent::Paused);
                    self.state = State::Paused { cond, repeat };
                    self.target = (0.0, 0.0);
                }
                s => return Err(CommandError::WrongState("pause", s.name())),
            },
            Command::Resume => match self.state {
                State::Paused { cond, repeat } => {
                    self.event(now_ns, RigEvent::Resumed);
                    self.enter_settle(now_ns, cond, repeat);
                }
                s => return Err(CommandError::WrongState("resume", s.name())),
            },
            Command::Confirm => match self.state {
                State::Prompt { cond } => self.confirm(now_ns, cond, "operator")?,
                s => return Err(CommandError::WrongState("confirm", s.name())),
            },
        }
        self.flush_commands(now_ns);
        Ok(())
    }
    pub(super) fn confirm(
        &mut self,
        now_ns: u64,
        cond: usize,
        by: &str,
    ) -> Result<(), CommandError> {
        let speed = self.last_sample.map_or(0.0, |s| s.speed_in_rpm.abs());
        if speed >= self.loaded.config.steady.standstill_rpm {
            return Err(CommandError::Moving(speed));
        }
        self.event(now_ns, RigEvent::OperatorConfirm { by: by.into() });
        self.enter_settle(now_ns, cond, 0);
        Ok(())
    }
    pub(super) fn start(&mut self, now_ns: u64, recording: String, calibration: bool) {
        let cfg = &self.loaded.config;
        self.calibration = calibration;
        if calibration {
            let c = &cfg.calibration;
            self.conditions = sweep_conditions(&c.speeds_rpm, c.up_and_down);
            self.repeats = 1;
            self.run_length_s = c.hold_s;
        } else {
            self.conditions = plan_conditions(cfg);
            self.repeats = cfg.plan.repeats;
            self.run_length_s = cfg.plan.run_length_s;
        }
        let session = Session::new(&self.loaded, SegmentMode::Auto, true)
            .expect("the session was built once already from this config");
        self.session = Some(session);
        self.recording = Some(recording.clone());
        self.out.push_back(Output::PlanStarted {
            recording,
            t_ns: now_ns,
        });
        self.runs_done = 0;
        self.last_abort = None;
        self.faults.clear();
        self.last_signal = None;
        self.plan_start_ns = now_ns;
        self.last_sample_ns = None;
        self.tare_sum = (0.0, 0.0, 0);
        self.zero = (0.0, 0.0);
        let e = RigEvent::PlanStart {
            rig: self.loaded.config.rig.name.clone(),
            conditions: self.conditions.len() as u32,
            repeats: self.repeats,
            run_length_s: self.run_length_s,
        };
        self.event(now_ns, e);
        self.target = (0.0, 0.0);
        self.act.begin_plan();
        if let Some(m) = &mut self.master {
            m.start(now_ns);
            self.state = State::Boot;
            self.drain_master(now_ns);
        } else {
            self.enter_tare(now_ns);
        }
    }
    pub(super) fn enter_tare(&mut self, now_ns: u64) {
        // Stale data is judged from here: the transducers only now send.
        self.plan_start_ns = now_ns;
        self.last_sample_ns = None;
        self.state = State::Tare { first_ns: None };
        if !self.loaded.config.tare.enabled {
            self.enter_prompt(now_ns, 0);
        }
    }
}
