//! The test-plan sequencer: tare → for each condition (an operator prompt
//! when the offset must be moved by hand) → ramp to the setpoint → wait for
//! steady state → acquire the repeats → next → safe stop.
//!
//! The bearing-calibration plan runs in the same states: tare → "take the
//! chain off" prompt → the input shaft held at each speed of
//! `[calibration]` (up, then down) until steady, then recorded for `hold_s`
//! with the brake disabled → safe stop. Its recording is what `chainrig
//! calibrate` fits. Instead of the speed-ratio check it watches that the
//! output shaft really stands still.
//!
//! Sans-IO like the rest of the core: received frames, time ticks and
//! operator commands go in; command frames to send, what to record, events,
//! run results and the final report come out. It never reads a clock: the
//! daemon feeds it kernel receive timestamps and its timer's time, and a
//! test feeds it a simulated rig. It owns the plan's measurement `Session`
//! and says exactly what to record, in the order it fed the session, which
//! is why a replay of the recording reproduces the live results to the bit.

use std::collections::VecDeque;
use std::sync::Arc;

use serde::Serialize;

use crate::config::{LoadedConfig, RigConfig};

use crate::core::actuator::{Actuators, AxisStatus, Demand, Side};
use crate::core::analyse::{Flag, RunResult};
use crate::core::campaign::CampaignReport;
use crate::core::canopen::{Master, MasterEvent};
use crate::core::dbc::DecodeTable;
use crate::core::decode::{Decoder, FAULT, OVERLOAD, STALE, Sample};
use crate::core::events::{AbortCause, Condition, RigEvent};
use crate::core::frame::{
    CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED, Direction, Frame,
};
use crate::core::pipeline::{Output as CoreOutput, SegmentMode, SignalPoint};
use crate::core::plan::{plan_conditions, sweep_conditions};
use crate::core::protocol::{STATE_DISABLED, STATE_FAULT, STATE_WATCHDOG};
use crate::core::session::{Session, SessionError};
use crate::math::units::{MS_PER_NS, NS_PER_MS, NS_PER_S, ms_to_ns, ns_to_s};

#[derive(Debug, thiserror::Error)]
pub enum SequencerError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("sequencer: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error("sequencer: signal roles: {0}")]
    Bind(#[from] crate::core::decode::BindError),
    #[error("sequencer: {0}")]
    Actuators(#[from] crate::core::actuator::ActuatorError),
}

/// Why an operator command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("a plan is already running ({0})")]
    Busy(&'static str),
    #[error("no plan is running")]
    NotRunning,
    #[error("nothing to {0} in state {1}")]
    WrongState(&'static str, &'static str),
    #[error("the rig is still moving ({0:.1} rpm); confirm at standstill")]
    Moving(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Start the plan; `recording` is the file name the caller records it to.
    Start {
        recording: String,
    },
    /// Start the chain-off bearing-calibration plan (`[calibration]`).
    StartCalibration {
        recording: String,
    },
    Pause,
    Resume,
    Abort,
    Confirm,
}

/// What the caller must do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A plan begins: open its recording (attachments first).
    PlanStarted { recording: String, t_ns: u64 },
    /// Send this command frame, and record it on `/can/<iface>/tx`.
    Send(Frame),
    /// Record this received frame on `/can/<iface>/rx` (the session has it).
    RecordRx(Frame),
    /// Record on `/rig/events` (the session has it).
    Event(u64, RigEvent),
    /// Record on `/rig/results`.
    Run(u64, Box<RunResult>),
    /// Record on `/rig/signals`.
    Signal(u64, SignalPoint),
    /// The plan is over and recorded: close the recording. The report is
    /// what a replay of that recording gives.
    PlanFinished(Box<CampaignReport>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Idle,
    /// CANopen start-up: NMT reset, boot-up wait, SDO configuration and
    /// read-back, NMT start (the master's work); then the tare.
    Boot,
    Tare {
        first_ns: Option<u64>,
    },
    Prompt {
        cond: usize,
    },
    Settle {
        cond: usize,
        repeat: u32,
        started_ns: u64,
        ramp_done_ns: Option<u64>,
        in_band_since_ns: Option<u64>,
    },
    Run {
        cond: usize,
        repeat: u32,
        end_ns: u64,
    },
    Paused {
        cond: usize,
        repeat: u32,
    },
    /// The interface went down: the run in progress is given up; when
    /// frames flow again, the repeat is done again.
    Recover {
        cond: usize,
        repeat: u32,
        link_up: bool,
    },
    Stopping {
        cause: Option<AbortCause>,
        ramp_done_ns: Option<u64>,
    },
    /// CiA 402 at the plan's end: disable voltage is commanded until both
    /// axes' statuswords show them disabled (or `safety.disable_timeout_ms`
    /// has passed), and only then are the nodes stopped (NMT): a drive that
    /// leaves Operational while enabled faults.
    Disabling {
        cause: Option<AbortCause>,
        since_ns: u64,
    },
}

impl State {
    fn name(&self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Boot => "startup",
            State::Tare { .. } => "tare",
            State::Prompt { .. } => "prompt",
            State::Settle { .. } => "settle",
            State::Run { .. } => "run",
            State::Paused { .. } => "paused",
            State::Recover { .. } => "recover",
            State::Stopping { .. } | State::Disabling { .. } => "stopping",
        }
    }
}

/// Command setpoints, as last sent.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Setpoints {
    pub speed_rpm: f64,
    pub torque_nm: f64,
    pub drive_enable: bool,
    pub brake_enable: bool,
    /// A safe stop after an abort: the drive's own quick stop where its
    /// protocol has one.
    pub quick_stop: bool,
}

/// The sequencer's view for `/status`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SequencerStatus {
    pub state: &'static str,
    /// "test" or "calibration": the plan running, or the last one.
    pub plan: &'static str,
    pub recording: Option<String>,
    pub condition: Option<Condition>,
    pub condition_index: Option<usize>,
    pub conditions: usize,
    pub repeat: Option<u32>,
    pub repeats: u32,
    pub runs_done: usize,
    pub runs_total: usize,
    pub prompt: Option<String>,
    pub last_abort: Option<(AbortCause, String)>,
    pub faults: Vec<String>,
    pub commanded: Setpoints,
    pub drive_state: Option<u8>,
    pub drive_fault: Option<u16>,
    pub brake_state: Option<u8>,
    pub brake_fault: Option<u16>,
    /// CiA 402 states (drive, brake), when the actuators speak CiA 402.
    pub cia402: Option<[&'static str; 2]>,
    pub link_up: bool,
    pub bus_off: bool,
    pub error_passive: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct BlockMean {
    start_ns: u64,
    n: u64,
    a: f64,
    b: f64,
}

impl BlockMean {
    /// Adds a pair; returns the means when the block of `len_ns` is complete.
    fn add(&mut self, t_ns: u64, a: f64, b: f64, len_ns: u64) -> Option<(f64, f64)> {
        if self.n == 0 {
            self.start_ns = t_ns;
        }
        self.n += 1;
        self.a += a;
        self.b += b;
        if t_ns.saturating_sub(self.start_ns) + 1 < len_ns {
            return None;
        }
        let n = self.n as f64;
        let m = (self.a / n, self.b / n);
        *self = BlockMean::default();
        Some(m)
    }
}

const MAX_FAULTS_SHOWN: usize = 16;

/// The calibration plan's prompt (the virtual rig's sweep says the same).
pub const CHAIN_OFF_PROMPT: &str = "Take the chain off and confirm: bearing calibration sweep";

pub struct Sequencer {
    loaded: LoadedConfig,
    cfg: Arc<RigConfig>,
    act: Actuators,
    /// The CANopen master, when the rig has `[canopen]` nodes.
    master: Option<Master>,
    monitor: Decoder,
    conditions: Vec<Condition>,
    /// The plan running (or last run) is the bearing calibration.
    calibration: bool,
    repeats: u32,
    run_length_s: f64,
    session: Option<Session>,
    recording: Option<String>,
    state: State,
    auto_confirm: bool,
    out: VecDeque<Output>,
    // Commands.
    commanded: Setpoints,
    target: (f64, f64),
    last_cmd_ns: Option<u64>,
    /// From this time a tick sends the next regular command (a quarter
    /// period before it is due, so timer jitter does not halve the rate).
    next_cmd_ns: u64,
    /// When the next regular command is due: a fixed grid at the command
    /// rate, so a tick that comes a little late is made up by the next and
    /// the rate is the configured one on average.
    cmd_due_ns: Option<u64>,
    command_now: bool,
    // Monitoring.
    last_sample: Option<Sample>,
    last_sample_ns: Option<u64>,
    plan_start_ns: u64,
    tare_sum: (f64, f64, u64),
    zero: (f64, f64),
    steady_block: BlockMean,
    ratio_block: BlockMean,
    drive_status: Option<(u8, u16)>,
    brake_status: Option<(u8, u16)>,
    /// The last cycle was held back: a send-on-change value had gone stale.
    held_stale: bool,
    link_up: bool,
    bus_off: bool,
    error_passive: bool,
    runs_done: usize,
    last_signal: Option<SignalPoint>,
    last_abort: Option<(AbortCause, String)>,
    faults: Vec<String>,
    last_report: Option<CampaignReport>,
    /// The latest time of any input (frames, ticks, commands): the clock
    /// commands are timed by. A backlog read after a stall carries older
    /// kernel timestamps than the tick that came before it; timing
    /// commands by those would make the last command look older than it is.
    now_ns: u64,
    /// The command gap was reported for the command sent at this time: a
    /// gap is one abort, not one per input until the next command.
    gap_reported_for: Option<u64>,
    /// The causes already recorded during this stop: a condition that
    /// persists (a transducer's fault bit in every sample) is one event.
    stop_causes: Vec<AbortCause>,
}

impl Sequencer {
    pub fn new(loaded: &LoadedConfig, auto_confirm: bool) -> Result<Sequencer, SequencerError> {
        let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
        let act = Actuators::new(&table, &loaded.config, &loaded.source)?;
        let master = loaded
            .config
            .canopen
            .as_ref()
            .map(|co| Master::new(co, &act.startup_writes(&loaded.config)));
        let monitor = Decoder::new(table.clone(), &loaded.config, &loaded.source)?;
        // Each plan builds its session at start; any config error shows here, once.
        Session::new(loaded, SegmentMode::Auto, true)?;
        Ok(Sequencer {
            cfg: Arc::new(loaded.config.clone()),
            conditions: plan_conditions(&loaded.config),
            calibration: false,
            repeats: loaded.config.plan.repeats,
            run_length_s: loaded.config.plan.run_length_s,
            loaded: loaded.clone(),
            act,
            master,
            monitor,
            session: None,
            recording: None,
            state: State::Idle,
            auto_confirm,
            out: VecDeque::with_capacity(16),
            commanded: Setpoints::default(),
            target: (0.0, 0.0),
            last_cmd_ns: None,
            next_cmd_ns: 0,
            cmd_due_ns: None,
            command_now: false,
            last_sample: None,
            last_sample_ns: None,
            plan_start_ns: 0,
            tare_sum: (0.0, 0.0, 0),
            zero: (0.0, 0.0),
            steady_block: BlockMean::default(),
            ratio_block: BlockMean::default(),
            drive_status: None,
            brake_status: None,
            held_stale: false,
            link_up: true,
            bus_off: false,
            error_passive: false,
            runs_done: 0,
            last_signal: None,
            last_abort: None,
            faults: Vec::new(),
            last_report: None,
            now_ns: 0,
            gap_reported_for: None,
            stop_causes: Vec::new(),
        })
    }

    /// The next thing the caller must do, in order: send a frame, record
    /// something, open or close a recording.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.out.pop_front()
    }

    /// When [`handle_timeout`](Self::handle_timeout) is next due, in the
    /// frames' clock: the next command frame at `safety.command_rate_hz`.
    /// Stale data and the stop sequence are checked on the same call, so
    /// they are judged within one command period.
    pub fn poll_timeout(&self) -> Option<u64> {
        let cmd = self.cmd_due_ns.unwrap_or(0);
        let master = self.master.as_ref().and_then(|m| m.poll_timeout());
        Some(master.map_or(cmd, |m| m.min(cmd)))
    }

    /// Watching for stale data: a plan is under way and not already
    /// recovering or stopping.
    fn watching(&self) -> bool {
        !matches!(
            self.state,
            State::Idle
                | State::Boot
                | State::Recover { .. }
                | State::Stopping { .. }
                | State::Disabling { .. }
        )
    }

    pub fn is_idle(&self) -> bool {
        self.state == State::Idle
    }

    pub fn state_name(&self) -> &'static str {
        self.state.name()
    }

    /// The plan's report so far (live), or the last finished plan's.
    pub fn report(&self) -> Option<CampaignReport> {
        match &self.session {
            Some(s) => {
                let mut r = s.report_so_far();
                r.recording = self.recording.clone();
                r.config = Some(self.loaded.source.clone());
                Some(r)
            }
            None => self.last_report.clone(),
        }
    }

    /// [`report`](Self::report) as results.json, without cloning its runs:
    /// what the daemon refreshes its results view with, in the control loop.
    pub fn report_json(&self) -> Option<String> {
        match &self.session {
            Some(s) => {
                Some(s.report_json_so_far(self.recording.as_deref(), Some(&self.loaded.source)))
            }
            None => self.last_report.as_ref().map(CampaignReport::to_json),
        }
    }

    pub fn last_sample(&self) -> Option<&Sample> {
        self.last_sample.as_ref()
    }

    pub fn last_signal(&self) -> Option<&SignalPoint> {
        self.last_signal.as_ref()
    }

    /// Frame statistics of everything received (counters, lost, unknown IDs).
    pub fn frame_stats(&self) -> crate::core::decode::FrameStats {
        self.monitor.stats()
    }

    pub fn status(&self) -> SequencerStatus {
        let (cond, repeat) = match self.state {
            State::Prompt { cond } => (Some(cond), None),
            State::Settle { cond, repeat, .. }
            | State::Run { cond, repeat, .. }
            | State::Paused { cond, repeat }
            | State::Recover { cond, repeat, .. } => (Some(cond), Some(repeat)),
            _ => (None, None),
        };
        SequencerStatus {
            state: self.state.name(),
            plan: if self.calibration {
                "calibration"
            } else {
                "test"
            },
            recording: self.recording.clone(),
            condition: cond.map(|c| self.conditions[c]),
            condition_index: cond,
            conditions: self.conditions.len(),
            repeat,
            repeats: self.repeats,
            runs_done: self.runs_done,
            runs_total: self.conditions.len() * self.repeats as usize,
            prompt: match self.state {
                State::Prompt { cond } => Some(self.prompt_message(cond)),
                _ => None,
            },
            last_abort: self.last_abort.clone(),
            faults: self.faults.clone(),
            commanded: self.commanded,
            drive_state: self.drive_status.map(|s| s.0),
            drive_fault: self.drive_status.map(|s| s.1),
            brake_state: self.brake_status.map(|s| s.0),
            brake_fault: self.brake_status.map(|s| s.1),
            cia402: self.act.states_402(self.now_ns),
            link_up: self.link_up,
            bus_off: self.bus_off,
            error_passive: self.error_passive,
        }
    }

    fn prompt_message(&self, cond: usize) -> String {
        if self.calibration {
            return CHAIN_OFF_PROMPT.to_string();
        }
        format!(
            "Set the lateral offset to {}° and confirm",
            self.conditions[cond].offset_deg.unwrap_or(0.0)
        )
    }

    fn active(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    fn event(&mut self, t_ns: u64, e: RigEvent) {
        if let Some(s) = &mut self.session {
            s.handle_event(t_ns, &e);
            self.out.push_back(Output::Event(t_ns, e));
            self.drain_session(t_ns);
        }
    }

    /// What the session made of the last input, to record at `t_ns`.
    fn drain_session(&mut self, t_ns: u64) {
        let Some(s) = &mut self.session else {
            return;
        };
        while let Some(o) = s.poll_output() {
            match o {
                CoreOutput::Run(r) => {
                    if !r.flags.contains(&Flag::Aborted) {
                        self.runs_done += 1;
                    }
                    self.out.push_back(Output::Run(t_ns, Box::new(r)));
                }
                CoreOutput::Signal(p) => {
                    self.last_signal = Some(p);
                    self.out.push_back(Output::Signal(t_ns, p));
                }
            }
        }
    }

    fn fault(&mut self, t_ns: u64, source: &str, message: String) {
        if self.faults.len() == MAX_FAULTS_SHOWN {
            self.faults.remove(0);
        }
        self.faults.push(format!("{source}: {message}"));
        self.event(
            t_ns,
            RigEvent::Fault {
                source: source.into(),
                message,
            },
        );
    }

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

    fn confirm(&mut self, now_ns: u64, cond: usize, by: &str) -> Result<(), CommandError> {
        let speed = self.last_sample.map_or(0.0, |s| s.speed_in_rpm.abs());
        if speed >= self.loaded.config.steady.standstill_rpm {
            return Err(CommandError::Moving(speed));
        }
        self.event(now_ns, RigEvent::OperatorConfirm { by: by.into() });
        self.enter_settle(now_ns, cond, 0);
        Ok(())
    }

    fn start(&mut self, now_ns: u64, recording: String, calibration: bool) {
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

    fn enter_tare(&mut self, now_ns: u64) {
        // Stale data is judged from here: the transducers only now send.
        self.plan_start_ns = now_ns;
        self.last_sample_ns = None;
        self.state = State::Tare { first_ns: None };
        if !self.loaded.config.tare.enabled {
            self.enter_prompt(now_ns, 0);
        }
    }

    /// What the CANopen master has to send and to say.
    fn drain_master(&mut self, now_ns: u64) {
        let Some(m) = &mut self.master else {
            return;
        };
        while let Some(f) = m.poll_transmit() {
            self.out.push_back(Output::Send(f));
        }
        let mut events = Vec::new();
        while let Some(e) = m.poll_event() {
            events.push(e);
        }
        for e in events {
            match e {
                MasterEvent::Ready => {
                    if self.state == State::Boot {
                        self.enter_tare(now_ns);
                    }
                }
                MasterEvent::Abort { cause, message } => self.abort(now_ns, cause, message),
                MasterEvent::Emergency { node, emcy } => {
                    let a = &self.loaded.config.actuators;
                    let is = |x: &Option<crate::config::Cia402Axis>| {
                        x.as_ref().is_some_and(|x| x.node == node)
                    };
                    // 0x8130 from an actuator: its heartbeat consumer stopped
                    // it, the CANopen form of the command watchdog.
                    let watchdog = emcy.code == 0x8130;
                    let cause = match (is(&a.drive), is(&a.brake), watchdog) {
                        (true, _, true) => AbortCause::DriveWatchdog,
                        (true, _, false) => AbortCause::DriveFault,
                        (_, true, true) => AbortCause::BrakeWatchdog,
                        (_, true, false) => AbortCause::BrakeFault,
                        _ => AbortCause::Emergency,
                    };
                    let why = if watchdog && cause != AbortCause::Emergency {
                        " (its heartbeat consumer: chainrig's heartbeat was missing)"
                    } else {
                        ""
                    };
                    let message = format!("node {} ({node}): {}{why}", emcy.node, emcy.describe());
                    if self.active() {
                        self.abort(now_ns, cause, message);
                    } else {
                        self.fault(now_ns, "canopen", message);
                    }
                }
            }
        }
        if let Some(m) = &mut self.master {
            while let Some(f) = m.poll_transmit() {
                self.out.push_back(Output::Send(f));
            }
        }
    }

    fn enter_prompt(&mut self, now_ns: u64, cond: usize) {
        let message = self.prompt_message(cond);
        self.event(now_ns, RigEvent::Prompt { message });
        self.target = (0.0, 0.0);
        self.state = State::Prompt { cond };
    }

    fn enter_settle(&mut self, now_ns: u64, cond: usize, repeat: u32) {
        let c = self.conditions[cond];
        if repeat == 0 {
            self.event(now_ns, RigEvent::ConditionStart { condition: c });
        }
        self.target = (c.speed_rpm, c.torque_nm);
        self.steady_block = BlockMean::default();
        self.state = State::Settle {
            cond,
            repeat,
            started_ns: now_ns,
            ramp_done_ns: None,
            in_band_since_ns: None,
        };
    }

    fn run_abort(&mut self, t_ns: u64, cond: usize, repeat: u32, reason: &str) {
        let condition = self.conditions[cond];
        self.event(
            t_ns,
            RigEvent::RunAbort {
                condition,
                repeat,
                reason: reason.into(),
            },
        );
    }

    /// An abort from the edges (a signal, the recorder failing): stop the
    /// rig safely, as for any other cause.
    pub fn handle_abort(&mut self, t_ns: u64, cause: AbortCause, message: String) {
        let now = self.clock(t_ns);
        self.abort(now, cause, message);
    }

    /// The latest input time so far, `t_ns` included.
    fn clock(&mut self, t_ns: u64) -> u64 {
        self.now_ns = self.now_ns.max(t_ns);
        self.now_ns
    }

    /// Stop the rig safely: brake to zero now, drive ramped down then
    /// disabled, the reason recorded. A second cause while stopping is
    /// recorded as a fault.
    fn abort(&mut self, t_ns: u64, cause: AbortCause, message: String) {
        match self.state {
            State::Idle => return,
            State::Stopping { cause: Some(_), .. } | State::Disabling { .. } => {
                if !self.stop_causes.contains(&cause) {
                    self.stop_causes.push(cause);
                    self.fault(t_ns, cause.as_str(), message);
                }
                return;
            }
            State::Run { cond, repeat, .. } => self.run_abort(t_ns, cond, repeat, cause.as_str()),
            _ => {}
        }
        self.stop_causes.clear();
        self.stop_causes.push(cause);
        self.last_abort = Some((cause, message.clone()));
        let booting = self.state == State::Boot;
        self.event(t_ns, RigEvent::Abort { cause, message });
        if booting {
            // Nothing was started, nothing moves: safe as it stands.
            self.finish_plan(t_ns, Some(cause));
            return;
        }
        self.target = (0.0, 0.0);
        self.commanded.torque_nm = 0.0;
        self.commanded.brake_enable = false;
        self.state = State::Stopping {
            cause: Some(cause),
            ramp_done_ns: None,
        };
        self.command_now = true;
    }

    /// The interface went down (`up == false`) or is back.
    pub fn handle_link(&mut self, t_ns: u64, up: bool) {
        let t_ns = self.clock(t_ns);
        self.link(t_ns, up);
    }

    fn link(&mut self, t_ns: u64, up: bool) {
        if self.link_up == up {
            return;
        }
        self.link_up = up;
        if !up {
            // What the actuators said before the outage says nothing now.
            self.drive_status = None;
            self.brake_status = None;
        }
        if !self.active() {
            return;
        }
        self.event(t_ns, RigEvent::Link { up });
        match self.state {
            State::Run { cond, repeat, .. } if !up => {
                self.run_abort(t_ns, cond, repeat, "interface down");
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: false,
                };
                self.target = (0.0, 0.0);
            }
            State::Settle { cond, repeat, .. } | State::Paused { cond, repeat } if !up => {
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: false,
                };
                self.target = (0.0, 0.0);
            }
            State::Recover { cond, repeat, .. } => {
                self.state = State::Recover {
                    cond,
                    repeat,
                    link_up: up,
                };
            }
            _ => {}
        }
    }

    /// Something the edges saw (kernel drops, controller state): recorded
    /// during a plan, shown on the status either way.
    pub fn handle_fault(&mut self, t_ns: u64, source: &str, message: String) {
        let t_ns = self.clock(t_ns);
        self.fault(t_ns, source, message);
    }

    /// The controller reports error-passive (from netlink).
    pub fn handle_error_passive(&mut self, t_ns: u64) {
        let t_ns = self.clock(t_ns);
        if !self.error_passive {
            self.error_passive = true;
            self.fault(t_ns, "can", "controller error-passive".into());
        }
    }

    /// The controller reports bus-off (from netlink, when the error frame
    /// did not get through).
    pub fn handle_bus_off(&mut self, t_ns: u64) {
        let t_ns = self.clock(t_ns);
        if !self.bus_off {
            self.bus_off = true;
            self.abort(t_ns, AbortCause::BusOff, "CAN controller is bus-off".into());
            self.flush_commands(t_ns);
        }
    }

    /// A received frame with its kernel timestamp.
    pub fn handle_frame(&mut self, frame: &Frame) {
        let t = frame.timestamp_ns;
        let now = self.clock(t);
        if let Some(s) = &mut self.session {
            s.handle_frame(Direction::Rx, frame);
            self.out.push_back(Output::RecordRx(*frame));
            self.drain_session(t);
        }
        self.check_command_gap(now);
        if frame.is_error {
            self.on_error_frame(frame);
        } else if !frame.is_rtr && !frame.is_extended {
            if let Some(m) = &mut self.master {
                m.handle_frame(frame);
                self.drain_master(t);
            }
            if let Some((side, st)) = self.act.on_frame(frame, now) {
                self.on_status(t, side, st);
                if let State::Disabling { cause, .. } = self.state
                    && self.act.all_disabled()
                {
                    self.end_plan(now, cause);
                }
            }
            if let Some(sample) = self.monitor.on_frame(frame) {
                // A held value gone stale: not a complete cycle.
                self.held_stale = sample.status & STALE != 0;
                if !self.held_stale {
                    self.on_sample(&sample);
                }
            }
        }
        if !self.link_up {
            self.link(t, true);
        }
        self.flush_commands(now);
    }

    fn on_error_frame(&mut self, frame: &Frame) {
        let t = frame.timestamp_ns;
        let class = frame.id;
        if class & CAN_ERR_BUSOFF != 0 {
            self.bus_off = true;
            self.abort(
                t,
                AbortCause::BusOff,
                "error frame: CAN controller bus-off".into(),
            );
        }
        if class & CAN_ERR_CRTL != 0
            && frame.data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0
            && !self.error_passive
        {
            self.error_passive = true;
            self.fault(t, "can", "controller error-passive".into());
        }
        if class & CAN_ERR_RESTARTED != 0 {
            self.bus_off = false;
            self.error_passive = false;
            self.fault(t, "can", "controller restarted".into());
        }
    }

    fn on_status(&mut self, t: u64, side: Side, st: AxisStatus) {
        let drive = side == Side::Drive;
        let AxisStatus { state, fault } = st;
        let slot = if drive {
            &mut self.drive_status
        } else {
            &mut self.brake_status
        };
        let was = *slot;
        *slot = Some((state, fault));
        if !self.active() {
            return;
        }
        let who = if drive { "drive" } else { "brake" };
        let (fault_cause, watchdog_cause) = if drive {
            (AbortCause::DriveFault, AbortCause::DriveWatchdog)
        } else {
            (AbortCause::BrakeFault, AbortCause::BrakeWatchdog)
        };
        let (was_state, was_fault) = was.unwrap_or((STATE_DISABLED, 0));
        if fault != 0 && was_fault == 0 {
            let message = self.act.fault_text(side, fault);
            self.abort(t, fault_cause, message);
        } else if state == STATE_WATCHDOG && matches!(self.state, State::Recover { .. }) {
            // Expected with the link down: recovery re-arms it.
            if was_state != STATE_WATCHDOG {
                self.fault(
                    t,
                    who,
                    "command watchdog tripped while the interface was down".into(),
                );
            }
        } else if state == STATE_WATCHDOG && was_state != STATE_WATCHDOG {
            self.abort(t, watchdog_cause, self.act.watchdog_text(side));
        } else if state == STATE_FAULT && was_state != STATE_FAULT {
            self.abort(
                t,
                fault_cause,
                format!("{who} reports State {STATE_FAULT} (fault)"),
            );
        }
    }

    /// Our own commands are late beyond `safety.command_gap_abort_ms`: the
    /// caller stalled. Judged on every input, so the first frame stamped
    /// after the gap catches it, before the actuators' watchdogs do.
    fn check_command_gap(&mut self, now_ns: u64) {
        let Some(last) = self.last_cmd_ns else { return };
        if self.gap_reported_for == Some(last) {
            return;
        }
        let limit_ns = ms_to_ns(self.cfg.safety.command_gap_abort_ms);
        if now_ns > last + limit_ns && self.active() {
            self.gap_reported_for = Some(last);
            let ms = (now_ns - last) as f64 * MS_PER_NS;
            self.abort(
                now_ns,
                AbortCause::CommandGap,
                format!(
                    "no command sent for {ms:.0} ms (limit safety.command_gap_abort_ms = {} ms): the control loop stalled",
                    self.cfg.safety.command_gap_abort_ms
                ),
            );
        }
    }

    fn on_sample(&mut self, s: &Sample) {
        let t = s.t_ns;
        self.last_sample = Some(*s);
        self.last_sample_ns = Some(t);
        if !self.active() {
            return;
        }
        let cfg = Arc::clone(&self.cfg);
        if s.status & FAULT != 0 {
            self.abort(
                t,
                AbortCause::SensorFault,
                "transducer reports a fault".into(),
            );
        } else if s.status & OVERLOAD != 0 {
            self.abort(
                t,
                AbortCause::Overload,
                "transducer reports overload".into(),
            );
        }
        let sf = &cfg.safety;
        if self.calibration {
            // With the chain off the output shaft must stand still; if it
            // turns, the chain is on and the sweep would measure it too.
            if s.speed_in_rpm.abs() > sf.ratio_min_speed_rpm
                && let Some((w, _)) = self.ratio_block.add(
                    t,
                    s.speed_out_rpm,
                    0.0,
                    (sf.ratio_block_ms * NS_PER_MS) as u64,
                )
                && w.abs() > cfg.steady.standstill_rpm
            {
                self.abort(
                    t,
                    AbortCause::SpeedRatio,
                    format!(
                        "the output shaft turns at {w:.1} rpm during the chain-off calibration (steady.standstill_rpm = {}): is the chain still on?",
                        cfg.steady.standstill_rpm
                    ),
                );
            }
        } else if s.speed_in_rpm.abs() > sf.ratio_min_speed_rpm
            && let Some((r, _)) = self.ratio_block.add(
                t,
                s.speed_out_rpm / s.speed_in_rpm,
                0.0,
                (sf.ratio_block_ms * NS_PER_MS) as u64,
            )
        {
            let dev = (r / cfg.speed_ratio() - 1.0).abs();
            if dev * 100.0 > sf.ratio_abort_percent {
                self.abort(
                    t,
                    AbortCause::SpeedRatio,
                    format!(
                        "speed ratio {r:.4} departs {:.1} % from the tooth ratio {:.4} (chain skip or snap)",
                        dev * 100.0,
                        cfg.speed_ratio()
                    ),
                );
            }
        } else if s.speed_in_rpm.abs() <= sf.ratio_min_speed_rpm {
            self.ratio_block = BlockMean::default();
        }
        self.advance_on_sample(s);
    }

    fn advance_on_sample(&mut self, s: &Sample) {
        let t = s.t_ns;
        let cfg = Arc::clone(&self.cfg);
        let still = s.speed_in_rpm.abs() < cfg.steady.standstill_rpm
            && s.speed_out_rpm.abs() < cfg.steady.standstill_rpm;
        match self.state {
            State::Tare { first_ns } => {
                if !still {
                    self.tare_sum = (0.0, 0.0, 0);
                    self.state = State::Tare { first_ns: None };
                    return;
                }
                let first = first_ns.unwrap_or(t);
                self.tare_sum.0 += s.torque_in_nm;
                self.tare_sum.1 += s.torque_out_nm;
                self.tare_sum.2 += 1;
                self.state = State::Tare {
                    first_ns: Some(first),
                };
                let duration_s = ns_to_s(t - first);
                if duration_s >= cfg.tare.duration_s {
                    let n = self.tare_sum.2 as f64;
                    self.zero = (self.tare_sum.0 / n, self.tare_sum.1 / n);
                    self.event(
                        t,
                        RigEvent::Tare {
                            torque_in_zero_nm: self.zero.0,
                            torque_out_zero_nm: self.zero.1,
                            duration_s,
                        },
                    );
                    let max = cfg.tare.max_zero_nm;
                    if self.zero.0.abs() > max || self.zero.1.abs() > max {
                        // Refuse to start: a zero this large is a sensor problem, not an offset.
                        self.abort(
                            t,
                            AbortCause::ZeroOutOfLimit,
                            format!(
                                "torque zero {:.4} N·m (input) / {:.4} N·m (output) beyond tare.max_zero_nm = {max} N·m",
                                self.zero.0, self.zero.1
                            ),
                        );
                        return;
                    }
                    self.enter_prompt(t, 0);
                }
            }
            State::Settle {
                cond,
                repeat,
                started_ns,
                ramp_done_ns,
                in_band_since_ns,
            } => {
                if ns_to_s(t.saturating_sub(started_ns)) > cfg.safety.steady_timeout_s {
                    self.abort(
                        t,
                        AbortCause::SteadyTimeout,
                        format!(
                            "condition {cond} not steady after {} s",
                            cfg.safety.steady_timeout_s
                        ),
                    );
                    return;
                }
                let Some(done) = ramp_done_ns else {
                    return;
                };
                let block_ns = (cfg.steady.block_s * NS_PER_S).round() as u64;
                let Some((speed, torque)) = self.steady_block.add(
                    t,
                    s.speed_in_rpm,
                    s.torque_out_nm - self.zero.1,
                    block_ns,
                ) else {
                    return;
                };
                let c = self.conditions[cond];
                let in_band = (speed - c.speed_rpm).abs() <= cfg.steady.speed_band(c.speed_rpm)
                    && (torque - c.torque_nm).abs() <= cfg.steady.torque_band(c.torque_nm);
                let since = if in_band {
                    Some(in_band_since_ns.unwrap_or(t.saturating_sub(block_ns)))
                } else {
                    None
                };
                self.state = State::Settle {
                    cond,
                    repeat,
                    started_ns,
                    ramp_done_ns,
                    in_band_since_ns: since,
                };
                if let Some(since) = since
                    && ns_to_s(t - since) >= cfg.steady.settle_s
                    && ns_to_s(t.saturating_sub(done)) >= cfg.plan.settle_s
                {
                    if repeat == 0 {
                        self.event(t, RigEvent::SteadyReached { condition: c });
                    }
                    self.start_run(t, cond, repeat);
                }
            }
            State::Run {
                cond,
                repeat,
                end_ns,
            } => {
                if t < end_ns {
                    return;
                }
                let condition = self.conditions[cond];
                self.event(t, RigEvent::RunEnd { condition, repeat });
                if repeat + 1 < self.repeats {
                    self.start_run(t, cond, repeat + 1);
                } else if cond + 1 < self.conditions.len() {
                    if !self.calibration
                        && self.conditions[cond + 1].offset_deg != condition.offset_deg
                    {
                        self.enter_prompt(t, cond + 1);
                    } else {
                        self.enter_settle(t, cond + 1, 0);
                    }
                } else {
                    self.target = (0.0, 0.0);
                    self.state = State::Stopping {
                        cause: None,
                        ramp_done_ns: None,
                    };
                }
            }
            State::Recover {
                cond,
                repeat,
                link_up: true,
            } => {
                // Both actuators must have spoken since the outage (their
                // status is forgotten when the link goes down), and one whose
                // watchdog tripped meanwhile restarts only on a fresh enable:
                // a disabled command first.
                let heard = self.drive_status.is_some() && self.brake_status.is_some();
                let tripped =
                    |st: Option<(u8, u16)>| st.is_some_and(|(state, _)| state == STATE_WATCHDOG);
                if !heard || tripped(self.drive_status) || tripped(self.brake_status) {
                    self.commanded.speed_rpm = 0.0;
                    self.commanded.torque_nm = 0.0;
                    return;
                }
                self.commanded.speed_rpm = s.speed_in_rpm.max(0.0);
                self.commanded.torque_nm = 0.0;
                self.enter_settle(t, cond, repeat);
            }
            _ => {}
        }
    }

    fn start_run(&mut self, t: u64, cond: usize, repeat: u32) {
        let condition = self.conditions[cond];
        self.event(t, RigEvent::RunStart { condition, repeat });
        let len_ns = (self.run_length_s * NS_PER_S).round() as u64;
        self.state = State::Run {
            cond,
            repeat,
            end_ns: t + len_ns,
        };
    }

    /// Time has passed (see [`poll_timeout`](Self::poll_timeout)):
    /// commands at their rate, stale data, the stop sequence. Calls a
    /// little early or late are fine.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        let now_ns = self.clock(now_ns);
        self.check_command_gap(now_ns);
        if let Some(m) = &mut self.master {
            m.handle_timeout(now_ns);
            self.drain_master(now_ns);
        }
        let cfg = Arc::clone(&self.cfg);
        let stale_ns = ms_to_ns(cfg.safety.stale_abort_ms);
        if self.watching() {
            let last = self.last_sample_ns.unwrap_or(self.plan_start_ns);
            let last = last.max(self.plan_start_ns);
            if now_ns > last + stale_ns {
                let ms = (now_ns - last) as f64 * MS_PER_NS;
                let held = if self.held_stale {
                    " (a send-on-change value is older than its stale_timeout_ms)"
                } else {
                    ""
                };
                self.abort(
                    now_ns,
                    AbortCause::Stale,
                    format!("no complete transducer cycle for {ms:.0} ms{held}"),
                );
            }
        }
        if let State::Prompt { cond } = self.state
            && self.auto_confirm
        {
            let _ = self.confirm(now_ns, cond, "auto");
        }
        if let State::Stopping {
            cause,
            ramp_done_ns: Some(done),
        } = self.state
        {
            let still = self
                .last_sample
                .is_some_and(|s| s.speed_in_rpm.abs() < cfg.steady.standstill_rpm);
            if still || ns_to_s(now_ns.saturating_sub(done)) >= cfg.safety.stop_timeout_s {
                self.finish_plan(now_ns, cause);
            }
        }
        if let State::Disabling { cause, since_ns } = self.state {
            let waited_ms = now_ns.saturating_sub(since_ns) as f64 * MS_PER_NS;
            if self.act.all_disabled() {
                self.end_plan(now_ns, cause);
            } else if waited_ms >= cfg.safety.disable_timeout_ms {
                let states = self.act.states_402(now_ns).unwrap_or_default();
                self.fault(
                    now_ns,
                    "canopen",
                    format!(
                        "the drive ({}) and brake ({}) were commanded disable voltage {waited_ms:.0} ms ago (safety.disable_timeout_ms = {} ms) and are not both seen disabled: stopping the nodes anyway",
                        states[0], states[1], cfg.safety.disable_timeout_ms
                    ),
                );
                self.end_plan(now_ns, cause);
            }
        }
        if now_ns >= self.next_cmd_ns {
            self.command_now = true;
        }
        self.flush_commands(now_ns);
    }

    fn finish_plan(&mut self, now_ns: u64, cause: Option<AbortCause>) {
        self.commanded.drive_enable = false;
        self.commanded.brake_enable = false;
        self.commanded.speed_rpm = 0.0;
        self.commanded.torque_nm = 0.0;
        self.commanded.quick_stop = false;
        // The disabled command goes out before the plan's end is recorded,
        // so the recording shows the rig safe.
        self.send_commands(now_ns);
        if self.master.is_some() && !self.act.all_disabled() {
            self.state = State::Disabling {
                cause,
                since_ns: now_ns,
            };
            return;
        }
        self.end_plan(now_ns, cause);
    }

    /// The actuators are disabled: the nodes stopped, the plan's end recorded.
    fn end_plan(&mut self, now_ns: u64, cause: Option<AbortCause>) {
        if let Some(m) = &mut self.master {
            m.stop(now_ns);
            self.drain_master(now_ns);
        }
        self.event(now_ns, RigEvent::SafeState);
        self.event(
            now_ns,
            RigEvent::PlanEnd {
                completed: cause.is_none(),
            },
        );
        self.state = State::Idle;
        if let Some(session) = self.session.take() {
            let mut report = session.finish();
            report.recording = self.recording.clone();
            report.config = Some(self.loaded.source.clone());
            self.last_report = Some(report.clone());
            self.out.push_back(Output::PlanFinished(Box::new(report)));
        }
    }

    fn flush_commands(&mut self, now_ns: u64) {
        if self.command_now {
            self.command_now = false;
            self.advance_ramps(now_ns);
            self.send_commands(now_ns);
        }
    }

    fn advance_ramps(&mut self, now_ns: u64) {
        let sf = &self.loaded.config.safety;
        let lim = &self.loaded.config.limits;
        let dt = self
            .last_cmd_ns
            .map_or(0.0, |l| ns_to_s(now_ns.saturating_sub(l)))
            .min(0.1);
        let (speed_rate, torque_rate) = match self.state {
            State::Stopping { cause: Some(_), .. } => (sf.stop_speed_ramp_rpm_per_s, f64::INFINITY),
            _ => (sf.speed_ramp_rpm_per_s, sf.torque_ramp_nm_per_s),
        };
        let step = |v: f64, target: f64, rate: f64| {
            let d = rate * dt;
            v + (target - v).clamp(-d, d)
        };
        let c = &mut self.commanded;
        let target = (
            self.target.0.clamp(0.0, lim.max_speed_rpm),
            self.target.1.clamp(0.0, lim.max_torque_nm),
        );
        c.speed_rpm = step(c.speed_rpm, target.0, speed_rate).clamp(0.0, lim.max_speed_rpm);
        c.torque_nm = if torque_rate.is_infinite() {
            target.1
        } else {
            step(c.torque_nm, target.1, torque_rate)
        }
        .clamp(0.0, lim.max_torque_nm);
        let ramp_done = c.speed_rpm == target.0 && c.torque_nm == target.1;
        let (drive, brake) = match self.state {
            State::Idle | State::Boot | State::Tare { .. } => (false, false),
            State::Prompt { .. } | State::Paused { .. } | State::Recover { .. } => {
                (c.speed_rpm > 0.0, c.torque_nm > 0.0)
            }
            // The chain-off sweep measures the bearings alone: no brake.
            State::Settle { .. } | State::Run { .. } => (true, !self.calibration),
            State::Stopping { cause, .. } => (true, cause.is_none() && c.torque_nm > 0.0),
            State::Disabling { .. } => (false, false),
        };
        c.drive_enable = drive;
        c.brake_enable = brake;
        c.quick_stop = matches!(self.state, State::Stopping { cause: Some(_), .. });
        match &mut self.state {
            State::Settle { ramp_done_ns, .. } | State::Stopping { ramp_done_ns, .. }
                if ramp_done && ramp_done_ns.is_none() =>
            {
                *ramp_done_ns = Some(now_ns);
            }
            _ => {}
        }
    }

    fn send_commands(&mut self, now_ns: u64) {
        let period_ns = (NS_PER_S / self.loaded.config.safety.command_rate_hz) as u64;
        // A regular command moves the grid on by a period; one sent out of
        // turn (an abort's) leaves it. More than a period behind (a stall),
        // the grid starts again from now rather than sending a burst.
        if now_ns >= self.next_cmd_ns {
            let due = match self.cmd_due_ns {
                Some(d) if now_ns < d + period_ns => d,
                _ => now_ns,
            };
            self.cmd_due_ns = Some(due + period_ns);
            self.next_cmd_ns = due + period_ns - period_ns / 4;
        }
        self.last_cmd_ns = Some(now_ns);
        let c = self.commanded;
        let demand = Demand {
            speed_rpm: c.speed_rpm,
            torque_nm: c.torque_nm,
            drive_enable: c.drive_enable,
            brake_enable: c.brake_enable,
            quick_stop: c.quick_stop,
        };
        for frame in self.act.commands(now_ns, &demand) {
            self.out.push_back(Output::Send(frame));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(seq: &mut Sequencer) -> Vec<Frame> {
        std::iter::from_fn(|| seq.poll_output())
            .filter_map(|o| match o {
                Output::Send(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn commands_fall_due_on_a_fixed_grid_at_the_command_rate() {
        let loaded = LoadedConfig::reference();
        let mut seq = Sequencer::new(&loaded, false).unwrap();
        // Nothing sent yet: due at once.
        assert_eq!(seq.poll_timeout(), Some(0));
        let t0 = 1_767_225_600_000_000_000;
        seq.handle_timeout(t0);
        let f = sent(&mut seq);
        // DESIGN.md: DriveCommand 0x201 and BrakeCommand 0x202 at 50 Hz.
        assert_eq!(
            f.iter().map(|f| (f.id, f.timestamp_ns)).collect::<Vec<_>>(),
            [(0x201, t0), (0x202, t0)]
        );
        assert_eq!(seq.poll_timeout(), Some(t0 + 20_000_000));
        // A timer firing early by up to a quarter period still sends, so
        // jitter does not halve the rate; earlier than that it waits.
        seq.handle_timeout(t0 + 14_000_000);
        assert!(sent(&mut seq).is_empty());
        assert_eq!(seq.poll_timeout(), Some(t0 + 20_000_000));
        seq.handle_timeout(t0 + 16_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        // On the 20 ms grid: a tick early or late does not move it.
        assert_eq!(seq.poll_timeout(), Some(t0 + 40_000_000));
        seq.handle_timeout(t0 + 43_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        assert_eq!(seq.poll_timeout(), Some(t0 + 60_000_000));
        // More than a period behind: the grid starts again from then.
        seq.handle_timeout(t0 + 100_000_000);
        assert_eq!(sent(&mut seq).len(), 2);
        assert_eq!(seq.poll_timeout(), Some(t0 + 120_000_000));
    }
}
