//! Measurement against model, per condition and per sweep: Δ in points and
//! relative, |Δ| against the expanded uncertainty, and the paper's "error
//! range" (min–max |Δ| over a sweep). Pure: data in, numbers out.

use serde::Serialize;

use crate::config::Preset;
use crate::core::analyse::Flag;
use crate::core::campaign::{CampaignReport, ConditionResult};
use crate::core::events::Condition;
use crate::model::{EfficiencyModel, OperatingPoint, ZhangTak};

/// How measured conditions are handed to a model for comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompareOptions {
    /// D_chain passed to the model with each measured point.
    pub damping_ns_per_m: f64,
    /// Offset to assume where the recording does not know it (segmented by
    /// steady state, no plan events). `None`: such conditions are skipped,
    /// because eq. (12) against eq. (13) alone moves η by more than half a point.
    pub assume_offset_deg: Option<f64>,
}

/// |Δ| against the condition's expanded uncertainty U (k = 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// |Δ| ≤ U: the model lies within what the measurement can resolve.
    Consistent,
    /// |Δ| > U: a real difference between rig and model.
    Significant,
    /// U is unknown (fewer than two valid repeats).
    Undetermined,
}

impl Verdict {
    /// The verdict's lower-case name, as outputs spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Consistent => "consistent",
            Verdict::Significant => "significant",
            Verdict::Undetermined => "undetermined",
        }
    }
}

/// One condition, measured against a model at its measured mean operating point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConditionComparison {
    /// The nominal condition from the plan.
    pub condition: Condition,
    /// The offset the model was evaluated at (the plan's, or the assumed one).
    pub offset_deg: f64,
    /// Whether `offset_deg` was assumed (`--offset-deg`) rather than known from the plan.
    pub offset_assumed: bool,
    /// The measured mean operating point the model was evaluated at.
    pub speed_in_rpm: f64,
    /// The measured mean output sprocket torque the model was evaluated at, N·m.
    pub torque_out_nm: f64,
    /// Fractions.
    pub efficiency_measured: f64,
    /// The model's efficiency at the measured point, fraction.
    pub efficiency_model: f64,
    /// Δ = η_meas − η_model in percentage points.
    pub delta_points: f64,
    /// Δ / η_model, in percent.
    pub delta_relative_percent: f64,
    /// U (k = 2) of the measured mean, in percentage points.
    pub expanded_uncertainty_points: f64,
    /// |Δ| / U; NaN when U is unknown.
    pub delta_over_u: f64,
    /// |Δ| against U: consistent, significant, or undetermined.
    pub verdict: Verdict,
    /// Valid runs of the condition.
    pub runs_valid: u32,
    /// Runs of the condition, valid or not.
    pub runs_total: u32,
    /// The bearing calibration did not cover this condition's speed.
    pub calibration_extrapolated: bool,
    /// The model clamped the point to the edge of its data (maps only).
    pub model_extrapolated: bool,
}

/// A condition that could not be compared, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkippedCondition {
    /// The condition.
    pub condition: Condition,
    /// Why it was not compared (no valid runs, offset unknown, the model refused it).
    pub reason: String,
}

/// Which quantity a sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepKind {
    /// Speed varies; torque and offset fixed.
    Speed,
    /// Torque varies; speed and offset fixed.
    Torque,
}

impl SweepKind {
    /// The kind's lower-case name, as outputs spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            SweepKind::Speed => "speed",
            SweepKind::Torque => "torque",
        }
    }
}

/// min–max |Δ| over a set of comparisons, in both units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorRange {
    /// Smallest |Δ|, percentage points.
    pub abs_delta_points_min: f64,
    /// Largest |Δ|, percentage points.
    pub abs_delta_points_max: f64,
    /// Smallest |Δ / η_model|, percent.
    pub abs_delta_relative_percent_min: f64,
    /// Largest |Δ / η_model|, percent.
    pub abs_delta_relative_percent_max: f64,
    /// Conditions in the range.
    pub conditions: usize,
    /// Of those, conditions whose |Δ| exceeds U.
    pub significant: usize,
}

impl ErrorRange {
    /// `None` for an empty set: a range of nothing is not a range of zero.
    pub fn of<'a>(items: impl IntoIterator<Item = &'a ConditionComparison>) -> Option<ErrorRange> {
        let mut r = ErrorRange {
            abs_delta_points_min: f64::INFINITY,
            abs_delta_points_max: f64::NEG_INFINITY,
            abs_delta_relative_percent_min: f64::INFINITY,
            abs_delta_relative_percent_max: f64::NEG_INFINITY,
            conditions: 0,
            significant: 0,
        };
        for c in items {
            let p = c.delta_points.abs();
            let q = c.delta_relative_percent.abs();
            r.abs_delta_points_min = r.abs_delta_points_min.min(p);
            r.abs_delta_points_max = r.abs_delta_points_max.max(p);
            r.abs_delta_relative_percent_min = r.abs_delta_relative_percent_min.min(q);
            r.abs_delta_relative_percent_max = r.abs_delta_relative_percent_max.max(q);
            r.conditions += 1;
            if c.verdict == Verdict::Significant {
                r.significant += 1;
            }
        }
        (r.conditions > 0).then_some(r)
    }

    /// The range in the paper's words, relative first: `0.60–1.06 %
    /// (0.55–1.01 points)`, the points to `point_decimals`, and with
    /// `significance` how many conditions differ beyond their uncertainty.
    pub fn describe(&self, point_decimals: usize, significance: bool) -> String {
        let mut s = format!(
            "{:.2}–{:.2} % ({:.p$}–{:.p$} points",
            self.abs_delta_relative_percent_min,
            self.abs_delta_relative_percent_max,
            self.abs_delta_points_min,
            self.abs_delta_points_max,
            p = point_decimals
        );
        if significance {
            s.push_str(&format!(
                ", {} of {} significant",
                self.significant, self.conditions
            ));
        }
        s.push(')');
        s
    }
}

/// One sweep of the plan: conditions sharing the fixed quantities, at two
/// or more values of the swept one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sweep {
    /// Speed sweep or torque sweep.
    pub kind: SweepKind,
    /// The nominal value held fixed: torque (N·m) for a speed sweep, speed
    /// (rpm) for a torque sweep.
    pub fixed_torque_nm: Option<f64>,
    /// The nominal speed held fixed in a torque sweep, rpm; None for a speed sweep.
    pub fixed_speed_rpm: Option<f64>,
    /// The lateral offset the sweep is at, degrees.
    pub offset_deg: f64,
    /// Indices into `Comparison::conditions`, ordered by the swept value.
    pub members: Vec<usize>,
    /// min–max |Δ| over the sweep's conditions.
    pub range: ErrorRange,
}

impl Sweep {
    /// "5 N·m, 0°" / "60 rpm, 2°".
    pub fn label(&self) -> String {
        match self.kind {
            SweepKind::Speed => format!(
                "{} N·m, {}°",
                fmt_num(self.fixed_torque_nm.unwrap_or(f64::NAN)),
                fmt_num(self.offset_deg)
            ),
            SweepKind::Torque => format!(
                "{} rpm, {}°",
                fmt_num(self.fixed_speed_rpm.unwrap_or(f64::NAN)),
                fmt_num(self.offset_deg)
            ),
        }
    }
}

/// A number as a person writes it: no trailing zeros, at most 3 decimals.
pub fn fmt_num(x: f64) -> String {
    if !x.is_finite() {
        return "?".into();
    }
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// A campaign compared with one model: per condition, the sweeps, and what was left out.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The model's name.
    pub model: String,
    /// The Zhang–Tak preset, when the model has one.
    pub preset: Option<Preset>,
    /// D_chain the model was given, N·s/m.
    pub damping_ns_per_m: f64,
    /// The compared conditions, in campaign order.
    pub conditions: Vec<ConditionComparison>,
    /// The conditions that could not be compared, and why.
    pub skipped: Vec<SkippedCondition>,
    /// The plan's speed and torque sweeps among the compared conditions.
    pub sweeps: Vec<Sweep>,
}

impl Comparison {
    /// min–max |Δ| over every condition of the sweeps of one kind, each condition once.
    pub fn range_of_kind(&self, kind: SweepKind) -> Option<ErrorRange> {
        let mut idx: Vec<usize> = self
            .sweeps
            .iter()
            .filter(|s| s.kind == kind)
            .flat_map(|s| s.members.iter().copied())
            .collect();
        idx.sort_unstable();
        idx.dedup();
        ErrorRange::of(idx.iter().map(|&i| &self.conditions[i]))
    }

    /// min–max |Δ| over every compared condition.
    pub fn overall_range(&self) -> Option<ErrorRange> {
        ErrorRange::of(&self.conditions)
    }

    /// The comparison for a condition index, if it was compared.
    pub fn by_index(&self, index: u32) -> Option<&ConditionComparison> {
        self.conditions.iter().find(|c| c.condition.index == index)
    }
}

/// Compare every condition of a campaign with a model, at the measured
/// mean operating point (docs/model.md, "Model inputs in a comparison").
pub fn compare(
    report: &CampaignReport,
    model: &dyn EfficiencyModel,
    opts: &CompareOptions,
) -> Comparison {
    let mut conditions = Vec::new();
    let mut skipped = Vec::new();
    let mut preset = None;
    for c in &report.conditions {
        match compare_condition(c, model, opts) {
            Ok((cc, p)) => {
                preset = preset.or(p);
                conditions.push(cc);
            }
            Err(reason) => skipped.push(SkippedCondition {
                condition: c.condition,
                reason,
            }),
        }
    }
    let sweeps = find_sweeps(&conditions);
    Comparison {
        model: model.name().to_owned(),
        preset,
        damping_ns_per_m: opts.damping_ns_per_m,
        conditions,
        skipped,
        sweeps,
    }
}

fn compare_condition(
    c: &ConditionResult,
    model: &dyn EfficiencyModel,
    opts: &CompareOptions,
) -> Result<(ConditionComparison, Option<Preset>), String> {
    if c.runs_valid == 0 {
        return Err(format!("no valid runs (0 of {})", c.runs_total));
    }
    let (offset_deg, offset_assumed) = match (c.condition.offset_deg, opts.assume_offset_deg) {
        (Some(o), _) => (o, false),
        (None, Some(o)) => (o, true),
        (None, None) => {
            return Err(
                "offset unknown (recording without plan events); pass --offset-deg to assume one"
                    .into(),
            );
        }
    };
    if !c.efficiency_mean.is_finite() {
        return Err("measured efficiency is not a number".into());
    }
    let op = OperatingPoint {
        speed_in_rpm: c.speed_in_rpm,
        torque_out_nm: c.torque_out_nm,
        offset_deg,
        damping_ns_per_m: opts.damping_ns_per_m,
        torque_in_nm: c.torque_in_nm.is_finite().then_some(c.torque_in_nm),
    };
    let p = model.predict(&op).map_err(|e| format!("model: {e}"))?;
    let delta = c.efficiency_mean - p.efficiency;
    let u = c.expanded_uncertainty;
    let (ratio, verdict) = if u.is_finite() && u > 0.0 {
        let r = delta.abs() / u;
        (
            r,
            if delta.abs() <= u {
                Verdict::Consistent
            } else {
                Verdict::Significant
            },
        )
    } else {
        (f64::NAN, Verdict::Undetermined)
    };
    Ok((
        ConditionComparison {
            condition: c.condition,
            offset_deg,
            offset_assumed,
            speed_in_rpm: c.speed_in_rpm,
            torque_out_nm: c.torque_out_nm,
            efficiency_measured: c.efficiency_mean,
            efficiency_model: p.efficiency,
            delta_points: delta * 100.0,
            delta_relative_percent: delta / p.efficiency * 100.0,
            expanded_uncertainty_points: u * 100.0,
            delta_over_u: ratio,
            verdict,
            runs_valid: c.runs_valid,
            runs_total: c.runs_total,
            calibration_extrapolated: c.flags.contains(&Flag::Extrapolated),
            model_extrapolated: p.extrapolated,
        },
        p.preset,
    ))
}

/// Group compared conditions into sweeps by their nominal values. A
/// condition can belong to one speed sweep and one torque sweep.
pub fn find_sweeps(conditions: &[ConditionComparison]) -> Vec<Sweep> {
    let mut sweeps = Vec::new();
    for kind in [SweepKind::Speed, SweepKind::Torque] {
        // (fixed value, offset, swept value, index)
        let mut keyed: Vec<(f64, f64, f64, usize)> = conditions
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let (fixed, swept) = match kind {
                    SweepKind::Speed => (c.condition.torque_nm, c.condition.speed_rpm),
                    SweepKind::Torque => (c.condition.speed_rpm, c.condition.torque_nm),
                };
                (fixed, c.offset_deg, swept, i)
            })
            .collect();
        keyed.sort_by(|a, b| {
            a.0.total_cmp(&b.0)
                .then(a.1.total_cmp(&b.1))
                .then(a.2.total_cmp(&b.2))
                .then(a.3.cmp(&b.3))
        });
        for group in keyed.chunk_by(|a, b| a.0 == b.0 && a.1 == b.1) {
            let mut swept: Vec<f64> = group.iter().map(|g| g.2).collect();
            swept.dedup();
            if swept.len() < 2 {
                continue;
            }
            let members: Vec<usize> = group.iter().map(|g| g.3).collect();
            let range = ErrorRange::of(members.iter().map(|&i| &conditions[i]))
                .expect("a sweep has members");
            let (fixed, offset) = (group[0].0, group[0].1);
            sweeps.push(Sweep {
                kind,
                fixed_torque_nm: (kind == SweepKind::Speed).then_some(fixed),
                fixed_speed_rpm: (kind == SweepKind::Torque).then_some(fixed),
                offset_deg: offset,
                members,
                range,
            });
        }
    }
    sweeps
}

/// η at γ = 0…3° at one operating point under a model, to state what the
/// printed equations say about the offset (docs/model.md).
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetTrend {
    /// The Zhang–Tak preset's name.
    pub preset: String,
    /// Input speed, rpm.
    pub speed_rpm: f64,
    /// Torque, N·m: the output torque, or the input torque under `tension_from = input`.
    pub torque_nm: f64,
    /// D_chain, N·s/m: the model's geometry's.
    pub damping_ns_per_m: f64,
    /// (offset °, η fraction).
    pub etas: Vec<(f64, f64)>,
}

/// η at 0, 1, 2 and 3° of offset at one speed (rpm) and torque (N·m) under
/// a Zhang–Tak model; None if the model refuses any of them.
pub fn offset_trend(model: &ZhangTak, speed_rpm: f64, torque_nm: f64) -> Option<OffsetTrend> {
    let d = model.geometry.damping_ns_per_m;
    let etas = [0.0, 1.0, 2.0, 3.0]
        .iter()
        .map(|&g| {
            model
                .predict(&OperatingPoint::new(speed_rpm, torque_nm, g, d).with_torque_in(torque_nm))
                .ok()
                .map(|p| (g, p.efficiency))
        })
        .collect::<Option<Vec<_>>>()?;
    Some(OffsetTrend {
        preset: model.options.preset.as_str().to_owned(),
        speed_rpm,
        torque_nm,
        damping_ns_per_m: d,
        etas,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ChainGeometry, ModelOptions};
    use crate::model::{EfficiencyMap, ZhangTak};

    fn condition(index: u32, speed: f64, torque: f64, offset: Option<f64>) -> ConditionResult {
        ConditionResult {
            condition: Condition {
                index,
                speed_rpm: speed,
                torque_nm: torque,
                offset_deg: offset,
            },
            runs_total: 3,
            runs_valid: 3,
            efficiency_mean: 0.9,
            efficiency_sd: 0.001,
            ci95_low: 0.898,
            ci95_high: 0.902,
            u_repeatability: 0.0006,
            u_transducer: 0.001,
            u_bearing: 0.0002,
            u_combined: 0.0012,
            expanded_uncertainty: 0.0024,
            speed_in_rpm: speed,
            torque_in_nm: torque / 0.9,
            torque_out_nm: torque,
            flags: vec![],
        }
    }

    fn report(conditions: Vec<ConditionResult>) -> CampaignReport {
        CampaignReport {
            conditions,
            ..CampaignReport::default()
        }
    }

    fn opts() -> CompareOptions {
        CompareOptions {
            damping_ns_per_m: 60.0,
            assume_offset_deg: None,
        }
    }

    #[test]
    fn delta_verdict_and_ranges_against_a_flat_map() {
        // A map that says 90 % everywhere makes Δ exactly η_meas − 0.90.
        let map = EfficiencyMap::from_csv_str(
            "speed_rpm,torque_nm,efficiency_percent\n0.1,0.1,90\n0.1,100,90\n1000,0.1,90\n1000,100,90\n",
            "flat.csv",
        )
        .unwrap();
        let mut cs = vec![
            condition(0, 40.0, 5.0, Some(0.0)),
            condition(1, 60.0, 5.0, Some(0.0)),
            condition(2, 80.0, 5.0, Some(0.0)),
            condition(3, 60.0, 9.0, Some(0.0)),
        ];
        cs[0].efficiency_mean = 0.901; // Δ = +0.1 pt, U = 0.24: consistent
        cs[1].efficiency_mean = 0.895; // Δ = −0.5 pt: significant
        cs[2].efficiency_mean = 0.9030; // Δ = +0.3 pt: significant
        cs[3].efficiency_mean = 0.8990;
        cs[3].expanded_uncertainty = f64::NAN;
        let cmp = compare(&report(cs), &map, &opts());
        assert_eq!(cmp.model, "efficiency-map:flat.csv");
        assert_eq!(cmp.preset, None);
        let d: Vec<f64> = cmp.conditions.iter().map(|c| c.delta_points).collect();
        for (got, want) in d.iter().zip([0.1, -0.5, 0.3, -0.1]) {
            assert!((got - want).abs() < 1e-9, "{d:?}");
        }
        let rel = cmp.conditions[1].delta_relative_percent;
        assert!((rel - (-0.5 / 90.0 * 100.0)).abs() < 1e-9, "{rel}");
        let verdicts: Vec<Verdict> = cmp.conditions.iter().map(|c| c.verdict).collect();
        assert_eq!(
            verdicts,
            [
                Verdict::Consistent,
                Verdict::Significant,
                Verdict::Significant,
                Verdict::Undetermined
            ]
        );
        assert!((cmp.conditions[1].delta_over_u - 0.5 / 0.24).abs() < 1e-9);

        // One speed sweep (5 N·m, 0°: 40/60/80) and one torque sweep
        // (60 rpm, 0°: 5/9); 40 and 80 rpm at 5 N·m form no torque sweep.
        assert_eq!(cmp.sweeps.len(), 2);
        let s = &cmp.sweeps[0];
        assert_eq!(s.kind, SweepKind::Speed);
        assert_eq!(s.fixed_torque_nm, Some(5.0));
        assert_eq!(s.members, [0, 1, 2]);
        assert!((s.range.abs_delta_points_min - 0.1).abs() < 1e-9);
        assert!((s.range.abs_delta_points_max - 0.5).abs() < 1e-9);
        assert!((s.range.abs_delta_relative_percent_max - 0.5 / 0.9).abs() < 1e-9);
        assert_eq!(s.range.significant, 2);
        assert_eq!(s.label(), "5 N·m, 0°");
        let t = &cmp.sweeps[1];
        assert_eq!(t.kind, SweepKind::Torque);
        assert_eq!(t.fixed_speed_rpm, Some(60.0));
        assert_eq!(t.members, [1, 3]);
        assert!((t.range.abs_delta_points_min - 0.1).abs() < 1e-9);
        assert_eq!(t.label(), "60 rpm, 0°");
        let all = cmp.overall_range().unwrap();
        assert_eq!(all.conditions, 4);
        assert!((all.abs_delta_points_max - 0.5).abs() < 1e-9);
    }

    #[test]
    fn model_is_evaluated_at_the_measured_point() {
        let model = ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap();
        let mut c = condition(0, 60.0, 7.0, Some(0.0));
        // Measured point is off the nominal one: the model must follow it.
        c.speed_in_rpm = 61.3;
        c.torque_out_nm = 6.82;
        c.efficiency_mean = 0.91;
        let cmp = compare(&report(vec![c]), &model, &opts());
        let at_measured = model
            .predict(&OperatingPoint::new(61.3, 6.82, 0.0, 60.0))
            .unwrap()
            .efficiency;
        let at_nominal = model
            .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0))
            .unwrap()
            .efficiency;
        assert!((at_measured - at_nominal).abs() > 1e-4);
        let cc = &cmp.conditions[0];
        assert_eq!(cc.efficiency_model, at_measured);
        assert!((cc.delta_points - (0.91 - at_measured) * 100.0).abs() < 1e-12);
        assert_eq!(cmp.preset, Some(Preset::ZhangTak2020));
    }

    #[test]
    fn skips_say_why() {
        let model = ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap();
        let mut none_valid = condition(0, 60.0, 7.0, Some(0.0));
        none_valid.runs_valid = 0;
        none_valid.efficiency_mean = f64::NAN;
        let unknown_offset = condition(1, 60.0, 7.0, None);
        let mut bad_speed = condition(2, 60.0, 7.0, Some(0.0));
        bad_speed.speed_in_rpm = f64::NAN;
        let cmp = compare(
            &report(vec![none_valid, unknown_offset.clone(), bad_speed]),
            &model,
            &opts(),
        );
        assert!(cmp.conditions.is_empty());
        let reasons: Vec<&str> = cmp.skipped.iter().map(|s| s.reason.as_str()).collect();
        assert_eq!(reasons[0], "no valid runs (0 of 3)");
        assert!(reasons[1].starts_with("offset unknown"), "{}", reasons[1]);
        assert!(reasons[2].contains("speed_in_rpm = NaN"), "{}", reasons[2]);
        assert!(cmp.overall_range().is_none());

        let assumed = compare(
            &report(vec![unknown_offset]),
            &model,
            &CompareOptions {
                assume_offset_deg: Some(2.0),
                ..opts()
            },
        );
        assert_eq!(assumed.conditions[0].offset_deg, 2.0);
        assert!(assumed.conditions[0].offset_assumed);
    }

    #[test]
    fn numbers_print_plainly() {
        assert_eq!(fmt_num(5.0), "5");
        assert_eq!(fmt_num(2.5), "2.5");
        assert_eq!(fmt_num(-0.0001), "0");
        assert_eq!(fmt_num(62.4301), "62.43");
        assert_eq!(fmt_num(f64::NAN), "?");
    }
}
