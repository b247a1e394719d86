//! What the sequencer shows: its state, the plan's progress and the
//! report so far, the last sample and signal, and the prompt's text.

use crate::core::campaign::CampaignReport;
use crate::core::pipeline::SignalPoint;
use crate::core::samples::Sample;
use crate::core::sequencer::Sequencer;
use crate::core::sequencer::prompts::{CHAIN_OFF_PROMPT, chain_on_prompt, offset_prompt};
use crate::core::sequencer::state::{SequencerStatus, State};

/// Faults kept for the status page; older ones are counted by the
/// daemon's fault history.
pub(super) const MAX_FAULTS_SHOWN: usize = 16;

impl Sequencer {
    /// No plan is running.
    pub fn is_idle(&self) -> bool {
        self.state == State::Idle
    }
    /// The state's name, as `/status` shows it.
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
    /// The last complete transducer cycle, raw (before tare).
    pub fn last_sample(&self) -> Option<&Sample> {
        self.last_sample.as_ref()
    }
    /// The last live signal point.
    pub fn last_signal(&self) -> Option<&SignalPoint> {
        self.last_signal.as_ref()
    }
    /// Frame statistics of everything received (counters, lost, unknown IDs).
    pub fn frame_stats(&self) -> crate::core::samples::FrameStats {
        self.monitor.stats()
    }
    /// The sequencer's view for `/status`.
    pub fn status(&self) -> SequencerStatus {
        let (cond, repeat) = match self.state {
            State::Prompt { cond } => (Some(cond), None),
            State::Settle { cond, repeat, .. }
            | State::Run { cond, repeat, .. }
            | State::Paused { cond, repeat }
            | State::Recover { cond, repeat, .. } => (Some(cond), Some(repeat)),
            _ => (None, None),
        };
        let left = self.plan_left();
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
            run_left_s: self.run_left_s(),
            plan_left_s: left.map(|l| l.plan_s),
            prompts_left: left.map_or(0, |l| l.prompts),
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
    pub(super) fn prompt_message(&self, cond: usize) -> String {
        let offset_deg = self.conditions[cond].offset_deg.unwrap_or(0.0);
        if self.calibration {
            CHAIN_OFF_PROMPT.to_string()
        } else if cond == 0 {
            chain_on_prompt(offset_deg)
        } else {
            offset_prompt(offset_deg)
        }
    }
}
