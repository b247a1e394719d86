//! The test-plan sequencer: tare → "fit the chain" prompt (with the first
//! offset) → for each condition (an operator prompt when the offset must be
//! moved by hand) → ramp to the setpoint → wait for steady state → acquire
//! the repeats → next → safe stop.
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
//!
//! One concern a file, as quinn-proto splits its connection: `api` (what
//! goes in and out), `state`, `operator` (commands), `monitor` (frames and
//! the safety checks), `progress` (the plan's course), `prompts` (their
//! words), `remaining` (the time left), `faults`, `canopen`, `tick`
//! (time), `commands` (the command frames), `status`. This file
//! holds the machine itself and its queue.

mod api;
mod block_mean;
mod canopen;
mod commands;
mod faults;
mod monitor;
mod operator;
mod progress;
mod prompts;
mod remaining;
mod state;
mod status;
mod tick;

pub use api::{Command, CommandError, Output, SequencerError};
pub use prompts::{CHAIN_OFF_PROMPT, chain_on_prompt, offset_prompt};
pub use state::{SequencerStatus, Setpoints};

use std::collections::VecDeque;
use std::sync::Arc;

use crate::config::{LoadedConfig, RigConfig};
use crate::core::actuator::Actuators;
use crate::core::analyse::Flag;
use crate::core::campaign::CampaignReport;
use crate::core::canopen::Master;
use crate::core::dbc::DecodeTable;
use crate::core::events::{AbortCause, Condition, RigEvent};
use crate::core::pipeline::{Output as CoreOutput, SegmentMode, SignalPoint};
use crate::core::plan::plan_conditions;
use crate::core::samples::{Decoder, Sample};
use crate::core::session::Session;

use block_mean::BlockMean;
use state::State;

/// The sequencer: a plan's state machine over the rig (see the module's
/// doc), fed frames, ticks and commands; its outputs are drained with
/// [`poll_output`](Self::poll_output).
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
    /// A sequencer for a loaded config, idle; `auto_confirm` answers prompts by
    /// itself (the virtual rig only). Builds one session to surface config errors now.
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
    /// The latest input time so far, `t_ns` included.
    pub(super) fn clock(&mut self, t_ns: u64) -> u64 {
        self.now_ns = self.now_ns.max(t_ns);
        self.now_ns
    }
    /// Watching for stale data: a plan is under way and not already
    /// recovering or stopping.
    pub(super) fn watching(&self) -> bool {
        !matches!(
            self.state,
            State::Idle
                | State::Boot
                | State::Recover { .. }
                | State::Stopping { .. }
                | State::Disabling { .. }
        )
    }
    pub(super) fn active(&self) -> bool {
        !matches!(self.state, State::Idle)
    }
    pub(super) fn event(&mut self, t_ns: u64, e: RigEvent) {
        if let Some(s) = &mut self.session {
            s.handle_event(t_ns, &e);
            self.out.push_back(Output::Event(t_ns, e));
            self.drain_session(t_ns);
        }
    }
    /// What the session made of the last input, to record at `t_ns`.
    pub(super) fn drain_session(&mut self, t_ns: u64) {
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
}
