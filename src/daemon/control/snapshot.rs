//! The snapshot the read-only views read, made ten times a second: the
//! status document and its Prometheus text, the strip charts' point and,
//! when they moved, the results; stored in `Shared` for HTTP and published
//! to `/stream`. Apart because it is all that HTTP and `/stream` see of
//! the loop.

use std::sync::Arc;

use crate::core::sequencer::SequencerStatus;
use crate::daemon::api::{Live, StatusDoc};
use crate::daemon::control::state::Loop;
use crate::daemon::live::{HISTORY_POINTS, LivePoint};
use crate::daemon::metrics;
use crate::io::can;
use crate::math::units::S_PER_NS;

impl Loop {
    /// The status, the chart point and the results, stored and published.
    pub(in crate::daemon) fn refresh_shared(&mut self) {
        let stats = self.seq.frame_stats();
        let lost: u64 = stats.by_id.values().map(|s| s.lost).sum();
        let live = self.live_values();
        let plan = self.seq.status();
        self.fault_history
            .observe(&plan, || crate::math::dates::utc_rfc3339(can::now_ns()));
        let prompt_waiting_s = self
            .prompt_clock
            .waiting_s(plan.prompt.as_deref(), std::time::Instant::now());
        let point = live.as_ref().map(|l| self.live_point(&plan, l));
        let results = self.results_update(&plan);
        let doc = StatusDoc {
            time_ns: can::now_ns(),
            rig: &self.loaded.config.rig.name,
            iface: &self.iface,
            plan,
            prompt_waiting_s,
            live,
            bus: self.bus,
            lost_frames: lost,
            recording: self
                .recording
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned()),
            recorder_error: self.recorder_error.clone(),
            recorder: self.recorder.stats(),
            shutting_down: self.shutting_down,
            control_timing: self.timing.status(),
            realtime: &self.realtime,
            recorder_restarts: self.recorder_deaths,
            memory_locked: self.memory_locked,
            memory_lock_error: self.memory_lock_error.as_deref(),
            foxglove: self.foxglove.as_ref().map(|f| f.status()),
            connections: self.policy.stats(),
            fault_history: &self.fault_history.entries,
            fault_history_dropped: self.fault_history.dropped,
            files: self.plan_files.as_ref(),
        };
        let status_json: Arc<str> = serde_json::to_string(&doc)
            .expect("status serialises")
            .into();
        let metrics: Arc<str> = metrics::prometheus(&doc).into();
        let point_json: Option<Arc<str>> =
            point.map(|p| serde_json::to_string(&p).expect("point serialises").into());
        let results_arc = {
            let mut sh = self.shared.lock().expect("shared state");
            sh.status_json = Arc::clone(&status_json);
            sh.metrics = metrics;
            if let Some(p) = &point_json {
                if sh.history.len() == HISTORY_POINTS {
                    sh.history.pop_front();
                }
                sh.history.push_back(Arc::clone(p));
            }
            match results {
                Some(Some(r)) => {
                    sh.results_json = r;
                    Some(Arc::clone(&sh.results_json))
                }
                Some(None) if !sh.results_json.is_empty() => Some(Arc::clone(&sh.results_json)),
                _ => None,
            }
        };
        self.live.publish("status", status_json);
        if let Some(p) = point_json {
            self.live.publish("point", p);
        }
        if let Some(r) = results_arc {
            self.live.publish("results", r);
        }
    }

    /// The last sample, its powers and the filtered efficiency.
    fn live_values(&self) -> Option<Live> {
        self.seq.last_sample().map(|s| {
            let w_in = crate::math::units::rpm_to_rad_s(s.speed_in_rpm);
            let w_out = crate::math::units::rpm_to_rad_s(s.speed_out_rpm);
            Live {
                t_session_s: self.seq.last_signal().map(|p| p.t_session_s),
                torque_in_nm: s.torque_in_nm,
                torque_out_nm: s.torque_out_nm,
                speed_in_rpm: s.speed_in_rpm,
                speed_out_rpm: s.speed_out_rpm,
                power_in_w: s.torque_in_nm * w_in,
                power_out_w: s.torque_out_nm * w_out,
                efficiency: self.seq.last_signal().map(|p| p.efficiency),
            }
        })
    }

    /// The strip charts' point: the live values, and the set point and its
    /// steady-state bands while a condition is held.
    fn live_point(&self, plan: &SequencerStatus, l: &Live) -> LivePoint {
        let holding =
            plan.condition.is_some() && matches!(plan.state, "settle" | "run" | "recover");
        let steady = &self.loaded.config.steady;
        let set = plan.commanded;
        LivePoint {
            t_unix_s: can::now_ns() as f64 * S_PER_NS,
            speed_in_rpm: l.speed_in_rpm,
            speed_out_rpm: l.speed_out_rpm,
            torque_in_nm: l.torque_in_nm,
            torque_out_nm: l.torque_out_nm,
            power_in_w: l.power_in_w,
            power_out_w: l.power_out_w,
            efficiency: l.efficiency,
            set_speed_rpm: holding.then_some(set.speed_rpm),
            set_torque_nm: holding.then_some(set.torque_nm),
            speed_band_rpm: holding.then(|| steady.speed_band(set.speed_rpm)),
            torque_band_nm: holding.then(|| steady.torque_band(set.torque_nm)),
            in_run: plan.state == "run",
        }
    }

    /// The results JSON when the runs done, the state or the plans finished
    /// moved (`Some(None)`: the finished plan's, stored already); `None`
    /// when none did.
    fn results_update(&mut self, plan: &SequencerStatus) -> Option<Option<Arc<str>>> {
        let key = (plan.runs_done, plan.state, self.plans_finished);
        if self.results_key == Some(key) {
            None
        } else {
            self.results_key = Some(key);
            if self.seq.is_idle() {
                // The finished plan's results were set at PlanFinished.
                Some(None)
            } else {
                Some(self.seq.report_json().map(Arc::<str>::from))
            }
        }
    }
}
