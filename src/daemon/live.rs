//! The operator's view, as the control loop feeds it: the live points the
//! dashboard's strip charts draw, the fault history, and how long a prompt
//! has waited. The loop pushes into a broadcast channel (a send never
//! waits: a client that falls behind loses points, the loop never does)
//! and into the bounded history a new client starts from.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use tokio::sync::broadcast;

use crate::core::events::AbortCause;
use crate::core::sequencer::SequencerStatus;

/// The strip charts' span, at the 10 Hz housekeeping rate.
pub const HISTORY_POINTS: usize = 600;
/// Faults kept until the daemon restarts; older ones are counted, not kept.
pub const FAULT_HISTORY_MAX: usize = 1000;

/// One message of `/stream`: its SSE event name and JSON data.
#[derive(Debug, Clone)]
pub struct StreamMsg {
    pub event: &'static str,
    pub data: Arc<str>,
}

/// One point of the strip charts.
#[derive(Debug, Clone, Serialize)]
pub struct LivePoint {
    /// Seconds on the daemon's clock (UNIX time), so that points of two
    /// plans and a reconnecting page line up.
    pub t_unix_s: f64,
    pub speed_in_rpm: f64,
    pub speed_out_rpm: f64,
    pub torque_in_nm: f64,
    pub torque_out_nm: f64,
    /// Shaft powers of the same readings (torque × speed, as the Live
    /// table shows them), W.
    pub power_in_w: f64,
    pub power_out_w: f64,
    /// The 10 Hz efficiency signal, during a plan.
    pub efficiency: Option<f64>,
    /// The set-points, and the steady-state bands around them
    /// (`[segmentation.steady]`), when a condition is being held.
    pub set_speed_rpm: Option<f64>,
    pub set_torque_nm: Option<f64>,
    pub speed_band_rpm: Option<f64>,
    pub torque_band_nm: Option<f64>,
    /// A run is being recorded at this point.
    pub in_run: bool,
}

/// One abort or fault, with the wall-clock time the daemon saw it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FaultEntry {
    /// UTC, RFC 3339.
    pub time: String,
    /// "test" or "calibration".
    pub plan: &'static str,
    /// The plan's recording, when there was one.
    pub recording: Option<String>,
    /// An abort's cause (`AbortCause`), or "fault" for a fault that did not
    /// stop the plan by itself.
    pub kind: String,
    pub message: String,
}

/// Every abort and fault since the daemon started.
#[derive(Debug, Default)]
pub struct FaultHistory {
    pub entries: VecDeque<FaultEntry>,
    /// Entries dropped from the front past [`FAULT_HISTORY_MAX`].
    pub dropped: u64,
    last_abort: Option<(AbortCause, String)>,
    faults_seen: usize,
}

impl FaultHistory {
    /// Notes what is new in `status` since the last call. Faults reset when
    /// a plan starts; an abort is new when it differs from the last one.
    pub fn observe(&mut self, status: &SequencerStatus, time: impl Fn() -> String) {
        if status.faults.len() < self.faults_seen {
            self.faults_seen = 0;
        }
        for f in &status.faults[self.faults_seen..] {
            self.push(FaultEntry {
                time: time(),
                plan: status.plan,
                recording: status.recording.clone(),
                kind: "fault".into(),
                message: f.clone(),
            });
        }
        self.faults_seen = status.faults.len();
        if status.last_abort != self.last_abort {
            if let Some((cause, message)) = &status.last_abort {
                self.push(FaultEntry {
                    time: time(),
                    plan: status.plan,
                    recording: status.recording.clone(),
                    kind: serde_json::to_value(cause)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_else(|| format!("{cause:?}")),
                    message: message.clone(),
                });
            }
            self.last_abort = status.last_abort.clone();
        }
    }

    fn push(&mut self, e: FaultEntry) {
        if self.entries.len() == FAULT_HISTORY_MAX {
            self.entries.pop_front();
            self.dropped += 1;
        }
        self.entries.push_back(e);
    }
}

/// Since when the current prompt has waited for the operator.
#[derive(Debug, Default)]
pub struct PromptClock {
    since: Option<(String, Instant)>,
}

impl PromptClock {
    /// Seconds the prompt in `status` has waited, restarting for a new one.
    pub fn waiting_s(&mut self, prompt: Option<&str>, now: Instant) -> Option<f64> {
        match prompt {
            None => {
                self.since = None;
                None
            }
            Some(p) => {
                if self.since.as_ref().is_none_or(|(q, _)| q != p) {
                    self.since = Some((p.to_string(), now));
                }
                self.since
                    .as_ref()
                    .map(|(_, t)| now.duration_since(*t).as_secs_f64())
            }
        }
    }
}

/// The sending side of `/stream`, and the charts' history.
pub struct LiveFeed {
    pub tx: broadcast::Sender<StreamMsg>,
}

impl LiveFeed {
    pub fn new() -> LiveFeed {
        // Room for a few seconds of messages per client before it lags.
        let (tx, _) = broadcast::channel(256);
        LiveFeed { tx }
    }

    /// To every connected client; nobody listening is not an error.
    pub fn publish(&self, event: &'static str, data: Arc<str>) {
        let _ = self.tx.send(StreamMsg { event, data });
    }
}

impl Default for LiveFeed {
    fn default() -> Self {
        LiveFeed::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(faults: &[&str], abort: Option<(AbortCause, &str)>) -> SequencerStatus {
        SequencerStatus {
            state: "idle",
            plan: "test",
            recording: Some("r.mcap".into()),
            condition: None,
            condition_index: None,
            conditions: 0,
            repeat: None,
            repeats: 0,
            runs_done: 0,
            runs_total: 0,
            run_left_s: None,
            plan_left_s: None,
            prompts_left: 0,
            prompt: None,
            last_abort: abort.map(|(c, m)| (c, m.to_string())),
            faults: faults.iter().map(|s| s.to_string()).collect(),
            commanded: Default::default(),
            drive_state: None,
            drive_fault: None,
            brake_state: None,
            brake_fault: None,
            cia402: None,
            link_up: true,
            bus_off: false,
            error_passive: false,
        }
    }

    #[test]
    fn faults_and_aborts_are_kept_once_each_across_plans() {
        let mut h = FaultHistory::default();
        let t = || "T".to_string();
        h.observe(&status(&["a"], None), t);
        h.observe(&status(&["a", "b"], None), t);
        h.observe(&status(&["a", "b"], Some((AbortCause::Operator, "x"))), t);
        h.observe(&status(&["a", "b"], Some((AbortCause::Operator, "x"))), t);
        // The next plan: its faults start again from none.
        h.observe(&status(&[], Some((AbortCause::Operator, "x"))), t);
        h.observe(&status(&["c"], Some((AbortCause::Overload, "y"))), t);
        let got: Vec<(String, String)> = h
            .entries
            .iter()
            .map(|e| (e.kind.clone(), e.message.clone()))
            .collect();
        let want = [
            ("fault", "a"),
            ("fault", "b"),
            ("operator", "x"),
            ("fault", "c"),
            ("overload", "y"),
        ];
        assert_eq!(
            got,
            want.map(|(k, m)| (k.to_string(), m.to_string())).to_vec()
        );
    }

    #[test]
    fn the_history_is_bounded_and_counts_what_it_dropped() {
        let mut h = FaultHistory::default();
        let many: Vec<String> = (0..FAULT_HISTORY_MAX + 5).map(|i| i.to_string()).collect();
        let refs: Vec<&str> = many.iter().map(String::as_str).collect();
        h.observe(&status(&refs, None), || "T".into());
        assert_eq!(h.entries.len(), FAULT_HISTORY_MAX);
        assert_eq!(h.dropped, 5);
        assert_eq!(h.entries.front().unwrap().message, "5");
    }

    #[test]
    fn a_prompt_waits_from_when_it_appeared_and_a_new_one_restarts() {
        let mut c = PromptClock::default();
        let t0 = Instant::now();
        assert_eq!(c.waiting_s(None, t0), None);
        assert_eq!(c.waiting_s(Some("a"), t0), Some(0.0));
        let t1 = t0 + std::time::Duration::from_secs(3);
        assert_eq!(c.waiting_s(Some("a"), t1), Some(3.0));
        assert_eq!(c.waiting_s(Some("b"), t1), Some(0.0));
        assert_eq!(c.waiting_s(None, t1), None);
    }
}
