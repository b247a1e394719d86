//! The tables the HTML and Markdown reports share: campaigns, error ranges
//! (with the paper's wording), the comparison per condition, the
//! uncertainty budget, the fit, and the tare and zero drift.

use std::fmt::Write as _;

use crate::core::analyse::Flag;
use crate::model::compare::{ErrorRange, SweepKind, Verdict, fmt_num};
use crate::report::campaign::Campaign;

pub(super) struct Table {
    pub(super) id: &'static str,
    pub(super) head: Vec<String>,
    pub(super) rows: Vec<Vec<String>>,
    /// Per row: a CSS class for the HTML table ("" for none).
    pub(super) classes: Vec<&'static str>,
}

pub(super) fn p3(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "–".into()
    }
}

pub(super) fn pct3(x: f64) -> String {
    p3(x * 100.0)
}

pub(super) const TARE_INTRO: &str = "The torque zeros averaged at standstill before the plan (± their \
     standard uncertainty) and subtracted from every reading, the zeros re-checked at the last \
     standstill, and the drift between the two; a drift beyond tare.max_drift_nm flags the plan.";

/// The torque zeros each campaign was measured against, and how far they
/// moved by its end.
pub(super) fn tare_table(campaigns: &[Campaign]) -> Table {
    let zero = |z: f64, u: f64| {
        if u.is_finite() {
            format!("{} ± {}", fmt_sig(z), fmt_sig(u))
        } else {
            fmt_sig(z)
        }
    };
    let mut rows = Vec::new();
    let mut classes = Vec::new();
    for c in campaigns {
        let s = &c.input.results.summary;
        let (zi, zo, dur) = match &s.tare {
            Some(t) => (
                zero(t.torque_in_zero_nm, t.u_torque_in_zero_nm),
                zero(t.torque_out_zero_nm, t.u_torque_out_zero_nm),
                format!("{} s ({} samples)", fmt_num(t.duration_s), t.samples),
            ),
            None => ("–".into(), "–".into(), "no tare".into()),
        };
        let (ei, eo) = s.tare_end.as_ref().map_or(("–".into(), "–".into()), |t| {
            (fmt_sig(t.torque_in_zero_nm), fmt_sig(t.torque_out_zero_nm))
        });
        let (di, do_) = s
            .zero_drift_nm
            .as_ref()
            .map_or(("–".into(), "–".into()), |d| {
                (fmt_sig(d.torque_in_nm), fmt_sig(d.torque_out_nm))
            });
        let mut verdict: Vec<&str> = s
            .plan_flags
            .iter()
            .filter(|f| matches!(f, Flag::ZeroDrift | Flag::NoTare))
            .map(|f| f.as_str())
            .collect();
        if s.tare.as_ref().is_some_and(|t| t.out_of_limit) {
            verdict.push("zero beyond its limit");
        }
        classes.push(if verdict.is_empty() { "" } else { "flagged" });
        rows.push(vec![
            c.input.label.clone(),
            zi,
            zo,
            dur,
            ei,
            eo,
            di,
            do_,
            if verdict.is_empty() {
                "ok".into()
            } else {
                verdict.join(", ")
            },
        ]);
    }
    Table {
        id: "tare",
        head: [
            "campaign",
            "input zero [N·m]",
            "output zero [N·m]",
            "tare",
            "input zero at end [N·m]",
            "output zero at end [N·m]",
            "input drift [N·m]",
            "output drift [N·m]",
            "flags",
        ]
        .map(String::from)
        .to_vec(),
        classes,
        rows,
    }
}

pub(super) fn campaigns_table(campaigns: &[Campaign]) -> Table {
    let mut rows = Vec::new();
    for c in campaigns {
        let r = &c.input.results;
        rows.push(vec![
            c.input.label.clone(),
            c.input.source.clone(),
            c.input.config_name.clone().unwrap_or_else(|| "–".into()),
            c.input.model.options.preset.to_string(),
            fmt_num(c.input.model.geometry.mu1),
            fmt_num(c.input.model.geometry.damping_ns_per_m),
            format!("{}", r.conditions.len()),
            format!(
                "{}/{}",
                r.runs.iter().filter(|x| x.valid).count(),
                r.runs.len()
            ),
            c.input
                .calibration
                .as_ref()
                .map_or("none".into(), |(n, _)| n.clone()),
        ]);
    }
    Table {
        id: "campaigns",
        head: [
            "campaign",
            "source",
            "config",
            "preset",
            "μ",
            "D [N·s/m]",
            "conditions",
            "runs valid",
            "bearing calibration",
        ]
        .map(String::from)
        .to_vec(),
        classes: vec![""; rows.len()],
        rows,
    }
}

pub(super) fn error_range_table(campaigns: &[Campaign]) -> Table {
    let mut rows = Vec::new();
    let mut classes = Vec::new();
    for c in campaigns {
        let mut push = |sweep: String, r: &ErrorRange, after: Option<Option<ErrorRange>>, class| {
            rows.push(vec![
                c.input.label.clone(),
                sweep,
                format!(
                    "{:.2}–{:.2} %",
                    r.abs_delta_relative_percent_min, r.abs_delta_relative_percent_max
                ),
                format!(
                    "{:.2}–{:.2}",
                    r.abs_delta_points_min, r.abs_delta_points_max
                ),
                format!("{} of {}", r.significant, r.conditions),
                match after {
                    Some(Some(a)) => a.describe(2, false),
                    Some(None) => "–".into(),
                    None => String::new(),
                },
            ]);
            classes.push(class);
        };
        for kind in [SweepKind::Speed, SweepKind::Torque] {
            if let Some(r) = c.cmp.range_of_kind(kind) {
                let after = c.fitted.as_ref().map(|(_, f)| f.range_of_kind(kind));
                push(format!("all {} sweeps", kind.as_str()), &r, after, "total");
            }
            for s in c.cmp.sweeps.iter().filter(|s| s.kind == kind) {
                let after = c.fitted.as_ref().map(|(_, f)| {
                    f.sweeps
                        .iter()
                        .find(|t| {
                            t.kind == s.kind
                                && t.offset_deg == s.offset_deg
                                && t.fixed_speed_rpm == s.fixed_speed_rpm
                                && t.fixed_torque_nm == s.fixed_torque_nm
                        })
                        .map(|t| t.range)
                });
                push(
                    format!("{} sweep, {}", kind.as_str(), s.label()),
                    &s.range,
                    after,
                    "",
                );
            }
        }
    }
    let mut head = [
        "campaign",
        "sweep",
        "error range (relative)",
        "error range [points]",
        "significant",
    ]
    .map(String::from)
    .to_vec();
    if campaigns.iter().any(|c| c.fitted.is_some()) {
        head.push("after fit".into());
    } else {
        for r in &mut rows {
            r.pop();
        }
    }
    Table {
        id: "error-range-table",
        head,
        rows,
        classes,
    }
}

/// The summary sentences in the paper's form ("error range 0.35–1.81 %").
pub(super) fn paper_form(campaigns: &[Campaign]) -> Vec<String> {
    let mut out = Vec::new();
    for c in campaigns {
        let name = if campaigns.len() > 1 {
            format!("{}: ", c.input.label)
        } else {
            String::new()
        };
        for (kind, figs, paper) in [
            (SweepKind::Speed, "Figs. 9–10", "0.35–1.81 %"),
            (SweepKind::Torque, "Figs. 11–12", "0.23–3.77 %"),
        ] {
            if let Some(r) = c.cmp.range_of_kind(kind) {
                let mut s = format!(
                    "{name}{} the {} sweeps the error range between experiment and theory is \
                     {:.2}–{:.2} % (relative to the model), {:.2}–{:.2} percentage points; {} of \
                     {} conditions differ by more than their expanded uncertainty. The paper \
                     reports {paper} for its {figs}.",
                    if name.is_empty() { "Over" } else { "over" },
                    kind.as_str(),
                    r.abs_delta_relative_percent_min,
                    r.abs_delta_relative_percent_max,
                    r.abs_delta_points_min,
                    r.abs_delta_points_max,
                    r.significant,
                    r.conditions
                );
                if let Some((_, f)) = &c.fitted
                    && let Some(a) = f.range_of_kind(kind)
                {
                    let _ = write!(s, " With the fitted model: {}.", a.describe(2, false));
                }
                out.push(s);
            }
        }
        if c.cmp.range_of_kind(SweepKind::Speed).is_none()
            && c.cmp.range_of_kind(SweepKind::Torque).is_none()
        {
            match c.cmp.overall_range() {
                Some(r) => out.push(format!(
                    "{name}{} sweep (two or more speeds or torques at one fixed point); over all \
                     compared conditions the error range is {}.",
                    if name.is_empty() { "No" } else { "no" },
                    r.describe(2, false)
                )),
                None => out.push(format!(
                    "{name}{} condition could be compared.",
                    if name.is_empty() { "No" } else { "no" }
                )),
            }
        }
    }
    out
}

pub(super) fn comparison_table(campaigns: &[Campaign]) -> Table {
    let fit = campaigns.iter().any(|c| c.fitted.is_some());
    let mut rows = Vec::new();
    let mut classes = Vec::new();
    for c in campaigns {
        for x in &c.cmp.conditions {
            let mut row = vec![
                c.input.label.clone(),
                x.condition.index.to_string(),
                fmt_num(x.condition.speed_rpm),
                fmt_num(x.condition.torque_nm),
                format!(
                    "{}{}",
                    fmt_num(x.offset_deg),
                    if x.offset_assumed { " (assumed)" } else { "" }
                ),
                format!("{:.2}", x.speed_in_rpm),
                format!("{:.3}", x.torque_out_nm),
                pct3(x.efficiency_measured),
                pct3(x.efficiency_model),
                format!("{:+.3}", x.delta_points),
                format!("{:+.3}", x.delta_relative_percent),
                p3(x.expanded_uncertainty_points),
                if x.delta_over_u.is_finite() {
                    format!("{:.2}", x.delta_over_u)
                } else {
                    "–".into()
                },
                x.verdict.as_str().into(),
            ];
            if fit {
                row.push(
                    c.fitted
                        .as_ref()
                        .and_then(|(_, f)| f.by_index(x.condition.index))
                        .map_or("–".into(), |f| format!("{:+.3}", f.delta_points)),
                );
            }
            rows.push(row);
            classes.push(match x.verdict {
                Verdict::Significant => "significant",
                Verdict::Consistent => "consistent",
                Verdict::Undetermined => "undetermined",
            });
        }
    }
    let mut head = [
        "campaign",
        "cond",
        "n nominal [rpm]",
        "T nominal [N·m]",
        "γ [°]",
        "n measured [rpm]",
        "T_out measured [N·m]",
        "η measured [%]",
        "η model [%]",
        "Δ [points]",
        "Δ relative [%]",
        "U (k=2) [points]",
        "|Δ|/U",
        "verdict",
    ]
    .map(String::from)
    .to_vec();
    if fit {
        head.push("Δ vs fit [points]".into());
    }
    Table {
        id: "comparison-table",
        head,
        rows,
        classes,
    }
}

pub(super) fn budget_table(campaigns: &[Campaign]) -> Table {
    let mut rows = Vec::new();
    for c in campaigns {
        for x in &c.input.results.conditions {
            let flags: Vec<&str> = x.flags.iter().map(|f| f.as_str()).collect();
            rows.push(vec![
                c.input.label.clone(),
                x.condition.index.to_string(),
                fmt_num(x.condition.speed_rpm),
                fmt_num(x.condition.torque_nm),
                x.condition.offset_deg.map_or("?".into(), fmt_num),
                pct3(x.efficiency_mean),
                pct3(x.u_repeatability),
                pct3(x.u_transducer),
                pct3(x.u_bearing),
                pct3(x.u_combined),
                pct3(x.expanded_uncertainty),
                format!("{}/{}", x.runs_valid, x.runs_total),
                if flags.is_empty() {
                    "–".into()
                } else {
                    flags.join(", ")
                },
            ]);
        }
    }
    Table {
        id: "budget-table",
        head: [
            "campaign",
            "cond",
            "n [rpm]",
            "T [N·m]",
            "γ [°]",
            "η mean [%]",
            "u repeatability",
            "u transducer",
            "u bearing fit",
            "u combined",
            "U (k=2)",
            "runs valid",
            "flags",
        ]
        .map(String::from)
        .to_vec(),
        classes: vec![""; rows.len()],
        rows,
    }
}

pub(super) fn fit_table(campaigns: &[Campaign]) -> Option<Table> {
    let mut rows = Vec::new();
    for c in campaigns {
        let Some(f) = &c.input.fit else { continue };
        for p in &f.parameters {
            rows.push(vec![
                c.input.label.clone(),
                format!(
                    "{}{}",
                    p.name,
                    if p.unit.is_empty() {
                        String::new()
                    } else {
                        format!(" [{}]", p.unit)
                    }
                ),
                fmt_sig(p.initial),
                fmt_sig(p.value),
                fmt_sig(p.standard_error),
                format!("{}", f.points),
                format!("{:.3}", f.chi2_per_dof),
                format!(
                    "{:.3} → {:.3}",
                    f.residual_rms_points_before, f.residual_rms_points_after
                ),
                format!(
                    "{} → {}",
                    f.error_range_before
                        .as_ref()
                        .map_or("–".into(), |r| r.describe(2, false)),
                    f.error_range_after
                        .as_ref()
                        .map_or("–".into(), |r| r.describe(2, false))
                ),
            ]);
        }
    }
    (!rows.is_empty()).then(|| Table {
        id: "fit-table",
        head: [
            "campaign",
            "parameter",
            "initial",
            "fitted",
            "standard error",
            "conditions",
            "χ²/dof",
            "residual RMS [points]",
            "error range before → after",
        ]
        .map(String::from)
        .to_vec(),
        classes: vec![""; rows.len()],
        rows,
    })
}

/// Four significant digits, plain notation for the magnitudes a fit gives.
pub fn fmt_sig(x: f64) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 10) as usize;
    format!("{x:.digits$}")
}
