//! Repeats to conditions: mean, spread, Student-t interval, and the GUM
//! combination of Type A with the Type-B terms each run carries; and the
//! [`CampaignReport`] a whole session produced, which replay, the virtual
//! rig and the daemon all return.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::core::analyse::{Flag, RunResult};
use crate::core::events::Condition;
use crate::core::pipeline::CoreSummary;

/// The format of results.json, which `report` and `fit` read back and other
/// tools may too. Bumped when a field changes meaning or is removed.
pub const RESULTS_FORMAT: &str = "chainrig-results/1";

/// Coverage factor of the expanded uncertainty (docs/design.md: k = 2).
pub const COVERAGE_K: f64 = 2.0;

/// One condition's repeats summarised: efficiency mean, spread, interval and uncertainty budget.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConditionResult {
    /// The condition the runs share.
    pub condition: Condition,
    /// Runs of the condition, valid or not.
    pub runs_total: u32,
    /// Valid runs: those the statistics are over.
    pub runs_valid: u32,
    /// Mean of the valid runs' energy-ratio efficiencies (fraction).
    pub efficiency_mean: f64,
    /// Sample standard deviation over the valid runs.
    pub efficiency_sd: f64,
    /// Student-t 95 % interval of the mean (repeatability only).
    pub ci95_low: f64,
    /// Upper end of the Student-t 95 % interval.
    pub ci95_high: f64,
    /// Standard uncertainties of the mean (fraction): Type A s/√n, and the
    /// Type-B terms, which averaging does not reduce.
    pub u_repeatability: f64,
    /// Type-B standard uncertainty from the transducers: the mean of the valid runs'.
    pub u_transducer: f64,
    /// Type-B standard uncertainty from the bearing-loss fit: the mean of the valid runs'.
    pub u_bearing: f64,
    /// Combined standard uncertainty: √(u_A² + u_transducer² + u_bearing²).
    pub u_combined: f64,
    /// k = 2.
    pub expanded_uncertainty: f64,
    /// Measured mean operating point over the valid runs.
    pub speed_in_rpm: f64,
    /// Mean input sprocket torque over the valid runs, N·m.
    pub torque_in_nm: f64,
    /// Mean output sprocket torque over the valid runs, N·m.
    pub torque_out_nm: f64,
    /// Every flag of any run of the condition, sorted, each once.
    pub flags: Vec<Flag>,
}

/// How much of a recording could be read.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Completeness {
    /// The file ends early: what follows the last whole record is lost.
    pub truncated: bool,
    /// The reader's sentence about the cut, naming the offsets.
    pub message: Option<String>,
    /// Time (from the first frame) of the last whole chunk's data: what
    /// comes after it is lost.
    pub lost_after_s: Option<f64>,
    /// Chunks skipped as damaged: `byte <offset>: <reason>` each.
    pub chunks_skipped: Vec<String>,
}

/// What a whole session produced: its runs, its conditions and what it saw;
/// results.json is its JSON.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CampaignReport {
    /// [`RESULTS_FORMAT`]; empty in files written before it was recorded.
    #[serde(default)]
    pub format: String,
    /// The program and version that wrote it (`chainrig <version>`).
    pub tool: String,
    /// The recording's file name, when the session read or wrote one.
    pub recording: Option<String>,
    /// The config's file name, when it had one.
    pub config: Option<String>,
    /// How much of the recording could be read.
    pub completeness: Completeness,
    /// What the core saw: tare, segmentation, frame counts, plan flags.
    pub summary: CoreSummary,
    /// JSON messages on the events topic that did not read as an event.
    pub events_ignored: u64,
    /// Every run, valid or not, in the order it finished.
    pub runs: Vec<RunResult>,
    /// The runs summarised per condition, in condition order.
    pub conditions: Vec<ConditionResult>,
}

impl CampaignReport {
    /// results.json: pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        CampaignReportRef::from(self).to_json()
    }
}

/// A [`CampaignReport`] made of borrowed parts, for the daemon's results
/// so far: the same JSON without first cloning every run (on the 70-run
/// fixture the clone cost several times the serialising; see
/// benches/README.md).
#[derive(Serialize)]
pub struct CampaignReportRef<'a> {
    /// See [`CampaignReport::format`].
    pub format: &'a str,
    /// See [`CampaignReport::tool`].
    pub tool: &'a str,
    /// See [`CampaignReport::recording`].
    pub recording: Option<&'a str>,
    /// See [`CampaignReport::config`].
    pub config: Option<&'a str>,
    /// See [`CampaignReport::completeness`].
    pub completeness: &'a Completeness,
    /// See [`CampaignReport::summary`].
    pub summary: &'a CoreSummary,
    /// See [`CampaignReport::events_ignored`].
    pub events_ignored: u64,
    /// See [`CampaignReport::runs`].
    pub runs: &'a [RunResult],
    /// See [`CampaignReport::conditions`].
    pub conditions: &'a [ConditionResult],
}

impl<'a> From<&'a CampaignReport> for CampaignReportRef<'a> {
    fn from(r: &'a CampaignReport) -> Self {
        // Every field named: one added to the report must be added here.
        let CampaignReport {
            format,
            tool,
            recording,
            config,
            completeness,
            summary,
            events_ignored,
            runs,
            conditions,
        } = r;
        CampaignReportRef {
            format,
            tool,
            recording: recording.as_deref(),
            config: config.as_deref(),
            completeness,
            summary,
            events_ignored: *events_ignored,
            runs,
            conditions,
        }
    }
}

impl CampaignReportRef<'_> {
    /// results.json: pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("results always serialise");
        s.push('\n');
        s
    }
}

impl Default for CampaignReport {
    fn default() -> Self {
        CampaignReport {
            format: RESULTS_FORMAT.to_string(),
            tool: format!("chainrig {}", env!("CARGO_PKG_VERSION")),
            recording: None,
            config: None,
            completeness: Completeness::default(),
            summary: CoreSummary {
                rig: None,
                segmentation: None,
                tare: None,
                tare_end: None,
                zero_drift_nm: None,
                plan_flags: Vec::new(),
                bearing_calibration: None,
                origin_ns: None,
                frames: Default::default(),
                discarded_runs: 0,
                planned_runs: None,
                last_frame_s: None,
            },
            events_ignored: 0,
            runs: Vec::new(),
            conditions: Vec::new(),
        }
    }
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Group runs by condition index (plan order) and summarise each.
pub fn summarise(runs: &[RunResult]) -> Vec<ConditionResult> {
    let mut indices: Vec<u32> = runs.iter().map(|r| r.condition.index).collect();
    indices.sort_unstable();
    indices.dedup();
    indices
        .into_iter()
        .map(|i| {
            let all: Vec<&RunResult> = runs.iter().filter(|r| r.condition.index == i).collect();
            summarise_condition(&all)
        })
        .collect()
}

fn summarise_condition(all: &[&RunResult]) -> ConditionResult {
    let valid: Vec<&RunResult> = all.iter().copied().filter(|r| r.valid).collect();
    let n = valid.len();
    let m = mean(valid.iter().map(|r| r.efficiency));
    let sd = if n >= 2 {
        (valid
            .iter()
            .map(|r| (r.efficiency - m).powi(2))
            .sum::<f64>()
            / (n - 1) as f64)
            .sqrt()
    } else {
        f64::NAN
    };
    let u_a = sd / (n as f64).sqrt();
    let half = if n >= 2 {
        let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
            .expect("n >= 2 gives positive degrees of freedom")
            .inverse_cdf(0.975);
        t * u_a
    } else {
        f64::NAN
    };
    // The Type-B terms are systematic across repeats: the mean keeps them whole.
    let u_t = mean(valid.iter().map(|r| r.u_transducer));
    let u_b = mean(valid.iter().map(|r| r.u_bearing));
    let u_c = (u_a * u_a + u_t * u_t + u_b * u_b).sqrt();
    let mut flags: Vec<Flag> = all.iter().flat_map(|r| r.flags.iter().copied()).collect();
    flags.sort();
    flags.dedup();
    ConditionResult {
        condition: all[0].condition,
        runs_total: all.len() as u32,
        runs_valid: n as u32,
        efficiency_mean: m,
        efficiency_sd: sd,
        ci95_low: m - half,
        ci95_high: m + half,
        u_repeatability: u_a,
        u_transducer: u_t,
        u_bearing: u_b,
        u_combined: u_c,
        expanded_uncertainty: COVERAGE_K * u_c,
        speed_in_rpm: mean(valid.iter().map(|r| r.speed_in_rpm)),
        torque_in_nm: mean(valid.iter().map(|r| r.torque_in_nm)),
        torque_out_nm: mean(valid.iter().map(|r| r.torque_out_nm)),
        flags,
    }
}
