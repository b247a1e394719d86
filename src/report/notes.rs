//! The report's notes: which model reading was used, what the sources get
//! wrong, the offset trend of the printed equations, extrapolated
//! calibrations and invalid runs with their reasons.

use crate::config::{Beta, ContactFactor, TensionFrom, ThetaFrom};
use crate::core::analyse::Flag;
use crate::model::ZhangTak;
use crate::model::compare::{OffsetTrend, fmt_num, offset_trend};
use crate::report::campaign::Campaign;
use crate::report::charts::span;

pub(super) fn falls_or_rises(d: f64) -> &'static str {
    if d < 0.0 { "falls" } else { "rises" }
}

/// The note, in words; numbers as `{:.3}` % and `{:.4}` points.
pub fn offset_trend_note(t: &OffsetTrend) -> String {
    let eta = |g: f64| {
        t.etas
            .iter()
            .find(|e| e.0 == g)
            .map_or(f64::NAN, |e| e.1 * 100.0)
    };
    let list: Vec<String> = t
        .etas
        .iter()
        .map(|(g, e)| format!("{:.3} % at {}°", e * 100.0, fmt_num(*g)))
        .collect();
    let d01 = eta(1.0) - eta(0.0);
    let d13 = eta(3.0) - eta(1.0);
    let mut s = format!(
        "Offset trend of the printed equations ({}, at {} rpm, {} N·m, D = {} N·s/m): η = {}. \
         From 0° to 1° η {} by {:.4} points, only because eq. (13) replaces eq. (12) at any \
         γ ≠ 0 (W′pin/Wpin = 4/π); from 1° to 3° it {} by {:.4} points, through cos γ in eq. (10).",
        t.preset,
        fmt_num(t.speed_rpm),
        fmt_num(t.torque_nm),
        fmt_num(t.damping_ns_per_m),
        list.join(", "),
        falls_or_rises(d01),
        d01.abs(),
        falls_or_rises(d13),
        d13.abs(),
    );
    if d13 > 0.0 {
        s.push_str(
            " The paper's claim that η falls with the offset angle is therefore not what its \
             equations give beyond the switch at 0°.",
        );
    }
    s
}

pub(super) struct Notes {
    /// (heading, paragraphs or bullet items)
    pub(super) sections: Vec<(String, Vec<String>)>,
}

pub(super) fn model_reading(m: &ZhangTak) -> String {
    let o = &m.options;
    let g = &m.geometry;
    format!(
        "Zhang–Tak, preset {}; contact factor {}; θ {}; β = {}°{}; tension from the {} torque; \
         μ1 = {}, μ2 = {}, D_chain = {} N·s/m",
        o.preset,
        match o.contact_factor {
            ContactFactor::Sqrt => "1/√(1+μ²)",
            ContactFactor::Square => "1/(1+μ²)",
        },
        match (o.theta_from, m.theta_rad()) {
            (ThetaFrom::AlphaM, Ok(t)) => format!("= α_m = {} rad", fmt_num(t)),
            (ThetaFrom::TwoPiOverN, Ok(t)) => format!("= 2π/N_s1 = {t:.4} rad"),
            (_, Err(_)) => "unavailable".into(),
        },
        m.beta_deg().map_or("?".into(), fmt_num),
        match o.beta {
            Beta::MaxPressureAngle if g.beta_deg.is_none() => " (35° − 120°/N_s1)",
            Beta::MaxPressureAngle => " (rig value)",
            Beta::Degrees(_) => " (set by option)",
        },
        match o.tension_from {
            TensionFrom::Output => "output",
            TensionFrom::Input => "input",
        },
        fmt_num(g.mu1),
        fmt_num(g.mu2),
        fmt_num(g.damping_ns_per_m),
    )
}

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub(super) fn notes(campaigns: &[Campaign]) -> Notes {
    let who = Who(campaigns.len() > 1);
    Notes {
        sections: vec![
            ("Model".to_string(), model_notes(campaigns, &who)),
            ("Losses in each model".to_string(), loss_notes(campaigns)),
            (
                "Offset trend and the paper's ranges".to_string(),
                trend_notes(campaigns, &who),
            ),
            (
                "Known defects of the source (Zhang & Tak 2020)".to_string(),
                defect_notes(campaigns, &who),
            ),
            (
                "Bearing calibration".to_string(),
                calibration_notes(campaigns, &who),
            ),
            ("Data".to_string(), data_notes(campaigns, &who)),
        ],
    }
}

/// The campaign a note is about, named only when the report has several.
struct Who(bool);

impl Who {
    fn of(&self, c: &Campaign) -> String {
        if self.0 {
            format!("{}: ", c.input.label)
        } else {
            String::new()
        }
    }
}

fn model_notes(campaigns: &[Campaign], who: &Who) -> Vec<String> {
    let mut model = Vec::new();
    for c in campaigns {
        model.push(format!("{}{}.", who.of(c), model_reading(&c.input.model)));
    }
    for c in campaigns {
        if let Some(e) = &c.input.fit_error {
            model.push(format!("{}no fitted model: {e}.", who.of(c)));
        }
    }
    model.push(
        "Per condition the model is evaluated at the measured mean operating point (input speed, \
         output sprocket torque after bearing correction) with the plan's offset; curves use the \
         nominal point. Δ = η_meas − η_model; the relative Δ is Δ/η_model. A difference is \
         significant when |Δ| exceeds the measurement's expanded uncertainty U (k = 2); the model \
         itself is taken as exact."
            .into(),
    );
    model
}

fn loss_notes(campaigns: &[Campaign]) -> Vec<String> {
    // Which losses each predictor carries (docs/multibody.md §6).
    let mut losses = vec![
        "Zhang–Tak (analytical) carries pin–bush friction (μ1·R_bi, eq. 4 or 6), bush–roller \
         friction (μ2·R_bo, eq. 10), the span damper D_chain (eq. 11) and the lateral offset γ \
         (eq. 13); not roller–tooth sliding, impacts, link inertia, lubricant churning or the \
         bearings (those are calibrated out of the measurement)."
            .to_string(),
    ];
    if let Some(sm) = campaigns.iter().find_map(|c| c.input.second_model.as_ref()) {
        match sm.kind {
            crate::config::ModelKind::Multibody => losses.push(format!(
                "The multibody model ({}) carries Coulomb pin friction (μ1·r_bi·|F| per \
                 articulation), roller–bush friction (μ2·R_bo·F_N per engaged roller), \
                 roller–tooth friction and contact damping, and the links' longitudinal \
                 damping; it has no D_chain span damper and, being planar, no lateral offset \
                 (its curve is drawn at γ = 0). Its links articulate once per tooth per \
                 revolution, so its count of articulations sides with the `per-revolution` \
                 preset (N_s1·ω1/2π), not with `zhang-tak-2020`, which counts 2π times as many. \
                 It does not explain a measured η below its own on its own: offset, \
                 lubrication, bearings and measurement are outside it.",
                sm.source
            )),
            crate::config::ModelKind::Map | crate::config::ModelKind::Analytical => losses.push(format!(
                "The efficiency map ({}) carries whatever its source measured; it separates no loss.",
                sm.source
            )),
        }
    }
    losses
}

fn trend_notes(campaigns: &[Campaign], who: &Who) -> Vec<String> {
    let mut trend = Vec::new();
    for c in campaigns {
        let (n, t) = reference_point(c);
        if let Some(tr) = offset_trend(&c.input.model, n, t) {
            trend.push(format!("{}{}", who.of(c), offset_trend_note(&tr)));
        }
        if let Some(m) = measured_offset_effect(c) {
            trend.push(format!("{}{m}", who.of(c)));
        }
    }
    trend.push(
        "Under this model 1/η − 1 = f(γ) + c·D·n/T, so no reading reproduces all four endpoints \
         of the paper's Fig. 6 (86.3–93.1 %) and Fig. 7 (90.8–93.0 %) ranges: they contradict \
         each other by at least about 0.5 points. The default preset gives 86.96–92.88 % and \
         90.39–93.73 %; chainrig does not tune the model to hide this."
            .into(),
    );
    trend
}

fn defect_notes(campaigns: &[Campaign], who: &Who) -> Vec<String> {
    let mut defects = vec![
        "Table 1 lists 9.37 rad/s for 80 rpm (should be 8.38); the other speeds are truncated."
            .to_string(),
        "The paper's torque transducers, rated 0–100 kgf·m (981 N·m) at ±0.3 %, would carry \
         ±2.9 N·m, 33–59 % of the test torques: the stated accuracy cannot resolve the reported \
         differences."
            .into(),
        "R_s = 62.43 mm is not the pitch radius of a 12.7 mm, 32-tooth sprocket \
         (p / (2 sin(π/N)) = 64.78 mm)."
            .into(),
        "The bearing loss was calibrated over 50–280 rpm while the tests start at 40 rpm.".into(),
        "The model has no center-distance term, yet the paper's Fig. 13 is compared with it."
            .into(),
    ];
    for c in campaigns {
        if let Some(t) = &c.input.transducers {
            let u_t = median(
                c.cmp
                    .conditions
                    .iter()
                    .filter_map(|x| {
                        c.input
                            .results
                            .conditions
                            .iter()
                            .find(|r| r.condition.index == x.condition.index)
                    })
                    .map(|r| r.u_transducer * 100.0)
                    .collect(),
            );
            let d = median(
                c.cmp
                    .conditions
                    .iter()
                    .map(|x| x.delta_points.abs())
                    .collect(),
            );
            defects.push(format!(
                "{}this rig's torque transducers: {} rated {} N·m at ±{} % of {}; their share of \
                 the budget is a median u_transducer of {:.3} points, against a median |Δ| of \
                 {:.3} points.",
                who.of(c),
                t.torque_out.model,
                fmt_num(t.torque_out.rated_capacity),
                fmt_num(t.torque_out.accuracy_percent),
                match t.torque_out.accuracy_of {
                    crate::config::AccuracyOf::FullScale => "full scale",
                    crate::config::AccuracyOf::Reading => "reading",
                },
                u_t,
                d
            ));
        }
    }
    defects
}

fn calibration_notes(campaigns: &[Campaign], who: &Who) -> Vec<String> {
    let mut cal = Vec::new();
    for c in campaigns {
        let r = &c.input.results;
        match (&c.input.calibration, &r.summary.bearing_calibration) {
            (None, None) => cal.push(format!(
                "{}no bearing calibration was applied: bearing drag counts as chain loss.",
                who.of(c)
            )),
            (None, Some(n)) => cal.push(format!(
                "{}results used {n}, which is not available to the report (no plot).",
                who.of(c)
            )),
            (Some((name, cal_)), used) => {
                if let Some(u) = used
                    && u != name
                {
                    cal.push(format!(
                        "{}the results were computed with {u}, but the calibration given to the \
                         report is {name}; the plot shows the latter.",
                        who.of(c)
                    ));
                }
                cal.push(format!(
                    "{}{name}: input {}–{} rpm, output {}–{} rpm ({}, {}).",
                    who.of(c),
                    fmt_num(cal_.input.speed_min_rpm),
                    fmt_num(cal_.input.speed_max_rpm),
                    fmt_num(cal_.output.speed_min_rpm),
                    fmt_num(cal_.output.speed_max_rpm),
                    cal_.date,
                    cal_.source
                ));
            }
        }
        let ext: Vec<String> = r
            .conditions
            .iter()
            .filter(|x| x.flags.contains(&Flag::Extrapolated))
            .map(|x| condition_name(&x.condition))
            .collect();
        if !ext.is_empty() {
            cal.push(format!(
                "{}extrapolated calibration (speed outside its range) in {} condition(s): {}.",
                who.of(c),
                ext.len(),
                ext.join("; ")
            ));
        }
    }
    cal
}

fn data_notes(campaigns: &[Campaign], who: &Who) -> Vec<String> {
    let mut data = Vec::new();
    for c in campaigns {
        let r = &c.input.results;
        let invalid: Vec<String> = r
            .runs
            .iter()
            .filter(|x| !x.valid)
            .map(|x| {
                let why: Vec<&str> = x
                    .flags
                    .iter()
                    .filter(|f| f.invalidates())
                    .map(|f| f.as_str())
                    .collect();
                format!(
                    "{} repeat {}: {}",
                    condition_name(&x.condition),
                    x.repeat,
                    if why.is_empty() {
                        "invalid".into()
                    } else {
                        why.join(", ")
                    }
                )
            })
            .collect();
        data.push(format!(
            "{}{} of {} runs valid{}",
            who.of(c),
            r.runs.iter().filter(|x| x.valid).count(),
            r.runs.len(),
            if invalid.is_empty() {
                ".".into()
            } else {
                format!(
                    "; invalid runs (kept, excluded from statistics): {}.",
                    invalid.join("; ")
                )
            }
        ));
        for s in &c.cmp.skipped {
            data.push(format!(
                "{}{} not compared: {}.",
                who.of(c),
                condition_name(&s.condition),
                s.reason
            ));
        }
        let assumed = c.cmp.conditions.iter().filter(|x| x.offset_assumed).count();
        if assumed > 0 {
            data.push(format!(
                "{}{assumed} condition(s) compared at an assumed offset (--offset-deg): the \
                 recording does not say.",
                who.of(c)
            ));
        }
        if r.completeness.truncated {
            data.push(format!(
                "{}the recording is truncated{}: {}",
                who.of(c),
                r.completeness
                    .lost_after_s
                    .map_or(String::new(), |t| format!(" after t = {t:.3} s")),
                r.completeness.message.as_deref().unwrap_or("")
            ));
        }
        for s in &r.completeness.chunks_skipped {
            data.push(format!("{}skipped chunk at {s}", who.of(c)));
        }
        if r.summary.tare.is_none() && !r.runs.is_empty() {
            data.push(format!("{}no torque tare was taken.", who.of(c)));
        }
    }
    data
}

/// The point the offset trend is stated at: the middle of the campaign's
/// nominal speed and torque ranges (60 rpm, 7 N·m when there is nothing).
pub(super) fn reference_point(c: &Campaign) -> (f64, f64) {
    let conds = &c.input.results.conditions;
    let mid = |v: Option<(f64, f64)>, d: f64| v.map_or(d, |(a, b)| 0.5 * (a + b));
    (
        mid(span(conds.iter().map(|x| x.condition.speed_rpm)), 60.0),
        mid(span(conds.iter().map(|x| x.condition.torque_nm)), 7.0),
    )
}

/// The measured effect of the offset beside the model's: mean of
/// η(γ) − η(lowest γ) over the conditions that ran at both.
pub(super) fn measured_offset_effect(c: &Campaign) -> Option<String> {
    let conds = &c.cmp.conditions;
    let mut offsets: Vec<f64> = conds.iter().map(|x| x.offset_deg).collect();
    offsets.sort_by(f64::total_cmp);
    offsets.dedup();
    if offsets.len() < 2 {
        return None;
    }
    let base = offsets[0];
    let mut parts = Vec::new();
    for &g in &offsets[1..] {
        let (mut dm, mut dmod, mut n) = (0.0, 0.0, 0);
        for a in conds.iter().filter(|x| x.offset_deg == g) {
            if let Some(b) = conds.iter().find(|x| {
                x.offset_deg == base
                    && x.condition.speed_rpm == a.condition.speed_rpm
                    && x.condition.torque_nm == a.condition.torque_nm
            }) {
                dm += a.efficiency_measured - b.efficiency_measured;
                dmod += a.efficiency_model - b.efficiency_model;
                n += 1;
            }
        }
        if n > 0 {
            parts.push(format!(
                "η at {}° minus η at {}° over {n} condition(s): measured {:+.3} points, model {:+.3} points",
                fmt_num(g),
                fmt_num(base),
                dm / n as f64 * 100.0,
                dmod / n as f64 * 100.0
            ));
        }
    }
    (!parts.is_empty()).then(|| format!("Measured offset effect: {}.", parts.join("; ")))
}

pub(super) fn condition_name(c: &crate::core::events::Condition) -> String {
    format!(
        "condition {} ({} rpm, {} N·m, {})",
        c.index,
        fmt_num(c.speed_rpm),
        fmt_num(c.torque_nm),
        c.offset_deg
            .map_or("offset unknown".into(), |o| format!("{}°", fmt_num(o)))
    )
}
