//! The report's plots: η and Δ over speed and torque per offset, and the
//! bearing calibrations with their residuals.

use plotters::prelude::*;

use crate::config::BearingCalibration;
use crate::math::bearing_fit::BearingFit;
use crate::math::units::rpm_to_rad_s;
use crate::model::compare::{ConditionComparison, Sweep, SweepKind, fmt_num};
use crate::model::{EfficiencyModel, OperatingPoint, ZhangTak};
use crate::report::campaign::Campaign;
use crate::report::charts::*;
use crate::report::error::ReportError;
use crate::report::tables::fmt_sig;

pub(super) fn offsets_of(campaigns: &[Campaign]) -> Vec<f64> {
    let mut v: Vec<f64> = campaigns
        .iter()
        .flat_map(|c| c.cmp.conditions.iter().map(|x| x.offset_deg))
        .collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

pub(super) fn color_of(offsets: &[f64], offset: f64) -> RGBColor {
    let i = offsets.iter().position(|&o| o == offset).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

pub(super) fn slug(x: f64) -> String {
    fmt_num(x).replace('.', "p").replace('-', "m")
}

/// What a sweep of one kind holds fixed and sweeps, and how its plots name
/// them.
#[derive(Clone, Copy)]
struct Axis {
    kind: SweepKind,
}

impl Axis {
    /// The nominal value the sweep holds fixed (NaN when it says none).
    fn fixed_of(self, s: &Sweep) -> f64 {
        match self.kind {
            SweepKind::Speed => s.fixed_torque_nm.unwrap_or(f64::NAN),
            SweepKind::Torque => s.fixed_speed_rpm.unwrap_or(f64::NAN),
        }
    }

    /// The measured swept value of a condition.
    fn x_of(self, c: &ConditionComparison) -> f64 {
        match self.kind {
            SweepKind::Speed => c.speed_in_rpm,
            SweepKind::Torque => c.torque_out_nm,
        }
    }

    /// The nominal swept value of a condition.
    fn nominal_of(self, c: &ConditionComparison) -> f64 {
        match self.kind {
            SweepKind::Speed => c.condition.speed_rpm,
            SweepKind::Torque => c.condition.torque_nm,
        }
    }

    /// (speed rpm, torque N·m) at swept value `x` and fixed value `f`.
    fn point(self, x: f64, f: f64) -> (f64, f64) {
        match self.kind {
            SweepKind::Speed => (x, f),
            SweepKind::Torque => (f, x),
        }
    }

    /// (swept name, swept unit, fixed unit, x axis).
    fn names(self) -> (&'static str, &'static str, &'static str, &'static str) {
        match self.kind {
            SweepKind::Speed => ("speed", "rpm", "N·m", "input speed [rpm]"),
            SweepKind::Torque => ("torque", "N·m", "rpm", "output sprocket torque [N·m]"),
        }
    }

    /// The sweeps of this kind at fixed value `f`.
    fn sweeps_at<'c>(self, c: &'c Campaign<'_>, f: f64) -> impl Iterator<Item = &'c Sweep> {
        c.cmp
            .sweeps
            .iter()
            .filter(move |s| s.kind == self.kind && self.fixed_of(s) == f)
    }

    /// 61 points of `predict` over `lo..=hi` at fixed value `f`, η in %.
    fn curve(
        self,
        (lo, hi): (f64, f64),
        f: f64,
        predict: impl Fn(f64, f64) -> Option<f64>,
    ) -> Vec<(f64, f64)> {
        (0..=60)
            .filter_map(|i| {
                let x = lo + (hi - lo) * i as f64 / 60.0;
                let (speed, torque) = self.point(x, f);
                predict(speed, torque).map(|eta| (x, eta * 100.0))
            })
            .collect()
    }
}

/// The sweep plots of one kind: for every fixed value, η and Δ against the
/// swept quantity, one colour per offset, one marker per campaign.
pub(super) fn sweep_plots(
    campaigns: &[Campaign],
    kind: SweepKind,
) -> Result<Vec<Plot>, ReportError> {
    let axis = Axis { kind };
    let offsets = offsets_of(campaigns);
    let mut fixed: Vec<f64> = campaigns
        .iter()
        .flat_map(|c| {
            c.cmp
                .sweeps
                .iter()
                .filter(|s| s.kind == kind)
                .map(|s| axis.fixed_of(s))
        })
        .collect();
    fixed.sort_by(f64::total_cmp);
    fixed.dedup();
    let mut plots = Vec::new();
    for &f in &fixed {
        let (eta, delta) = sweep_charts(campaigns, axis, &offsets, f);
        plots.extend(sweep_plot_pair(&eta, &delta, axis, f)?);
    }
    Ok(plots)
}

/// The η and Δ charts at fixed value `f`.
fn sweep_charts(campaigns: &[Campaign], axis: Axis, offsets: &[f64], f: f64) -> (Chart, Chart) {
    let (sw_name, _, fx_unit, x_desc) = axis.names();
    let in_plot = |c: &Campaign| axis.sweeps_at(c, f).next().is_some();
    // Name campaigns only where two of them share the plot.
    let multi = campaigns.iter().filter(|c| in_plot(c)).count() > 1;
    let mut distinct: Vec<&ZhangTak> = Vec::new();
    for c in campaigns.iter().filter(|c| in_plot(c)) {
        if !distinct.contains(&&c.input.model) {
            distinct.push(&c.input.model);
        }
    }
    let mut eta = Chart::new(
        format!("eta-{sw_name}-{}", slug(f)),
        format!("η over {sw_name} at {} {fx_unit}", fmt_num(f)),
        x_desc,
        "efficiency η [%]",
        1,
    );
    let mut delta = Chart::new(
        format!("delta-{sw_name}-{}", slug(f)),
        format!(
            "Δ = η_meas − η_model over {sw_name} at {} {fx_unit}",
            fmt_num(f)
        ),
        x_desc,
        "Δ [percentage points]",
        2,
    );
    delta.zero_line = true;
    eta.dodge = true;
    delta.dodge = true;
    let mut curves = ModelCurves {
        models: Vec::new(),
        drawn: Vec::new(),
        several: distinct.len() > 1,
    };
    for (k, camp) in campaigns.iter().enumerate() {
        let marker = MARKERS[k % MARKERS.len()];
        let tag = if multi {
            format!("{} ", camp.input.label)
        } else {
            String::new()
        };
        for s in axis.sweeps_at(camp, f) {
            let color = color_of(offsets, s.offset_deg);
            let members: Vec<&ConditionComparison> =
                s.members.iter().map(|&i| &camp.cmp.conditions[i]).collect();
            let series = Series {
                camp,
                members: &members,
                axis,
                color,
                marker,
                tag: &tag,
                offset: fmt_num(s.offset_deg),
            };
            series.measured(&mut eta, &mut delta);
            curves.add(&mut eta, &series, s.offset_deg, f);
        }
    }
    second_model_curve(&mut eta, campaigns, axis, f);
    (eta, delta)
}

/// One campaign's sweep at one offset, as the charts draw it.
struct Series<'c, 'm> {
    camp: &'c Campaign<'c>,
    members: &'m [&'c ConditionComparison],
    axis: Axis,
    color: RGBColor,
    marker: Marker,
    /// The campaign's label and a space, where several share the plot.
    tag: &'m str,
    offset: String,
}

impl Series<'_, '_> {
    /// The measured points: η with its 95 % CI, Δ with its U, and Δ
    /// against the fitted model when there is one.
    fn measured(&self, eta: &mut Chart, delta: &mut Chart) {
        let (camp, axis, color, marker, tag, g) = (
            self.camp,
            self.axis,
            self.color,
            self.marker,
            self.tag,
            &self.offset,
        );
        eta.points.push(Markers {
            pts: self
                .members
                .iter()
                .map(|c| {
                    let r = camp
                        .input
                        .results
                        .conditions
                        .iter()
                        .find(|r| r.condition.index == c.condition.index);
                    let (lo, hi) = r.map_or((f64::NAN, f64::NAN), |r| {
                        (r.ci95_low * 100.0, r.ci95_high * 100.0)
                    });
                    (axis.x_of(c), c.efficiency_measured * 100.0, lo, hi)
                })
                .collect(),
            color,
            marker,
        });
        eta.legend.push((
            Sample::Marker(color, marker),
            format!("{tag}measured γ = {g}° (95 % CI)"),
        ));
        delta.points.push(Markers {
            pts: self
                .members
                .iter()
                .map(|c| {
                    let u = c.expanded_uncertainty_points;
                    (
                        axis.x_of(c),
                        c.delta_points,
                        c.delta_points - u,
                        c.delta_points + u,
                    )
                })
                .collect(),
            color,
            marker,
        });
        delta.legend.push((
            Sample::Marker(color, marker),
            format!("{tag}γ = {g}° (± U, k = 2)"),
        ));
        if let Some((_, fc)) = &camp.fitted {
            let fitted: Vec<(f64, f64, f64, f64)> = self
                .members
                .iter()
                .filter_map(|c| fc.by_index(c.condition.index))
                .map(|c| (axis.x_of(c), c.delta_points, f64::NAN, f64::NAN))
                .collect();
            delta.points.push(Markers {
                pts: fitted,
                color,
                marker: Marker::Cross,
            });
            delta.legend.push((
                Sample::Marker(color, Marker::Cross),
                format!("{tag}γ = {g}° vs fitted model"),
            ));
        }
    }
}

/// The model curves of one plot. Campaigns with the same model reading
/// share one curve per offset; each further distinct model is drawn dashed.
struct ModelCurves<'a> {
    models: Vec<&'a ZhangTak>,
    drawn: Vec<(usize, f64)>,
    /// Several distinct models: their curves are labelled by campaign.
    several: bool,
}

impl<'a> ModelCurves<'a> {
    /// The configured model's curve at the nominal fixed value over the
    /// sweep's span (once per model and offset), and the fitted model's.
    fn add(&mut self, eta: &mut Chart, series: &Series<'a, '_>, offset_deg: f64, f: f64) {
        let (camp, axis, color, tag, g) = (
            series.camp,
            series.axis,
            series.color,
            series.tag,
            &series.offset,
        );
        let span_x = span(series.members.iter().map(|c| axis.nominal_of(c))).unwrap_or((f, f));
        let curve = |m: &ZhangTak| {
            axis.curve(span_x, f, |speed, torque| {
                m.predict(
                    &OperatingPoint::new(speed, torque, offset_deg, m.geometry.damping_ns_per_m)
                        .with_torque_in(torque),
                )
                .ok()
                .map(|p| p.efficiency)
            })
        };
        let mi = self
            .models
            .iter()
            .position(|m| **m == camp.input.model)
            .unwrap_or_else(|| {
                self.models.push(&camp.input.model);
                self.models.len() - 1
            });
        if !self.drawn.contains(&(mi, offset_deg)) {
            self.drawn.push((mi, offset_deg));
            let dash = if mi == 0 { Dash::Solid } else { Dash::Dashed };
            eta.lines.push(Line {
                pts: curve(&camp.input.model),
                color,
                dash,
                width: 2,
            });
            let mtag = if self.several { tag } else { "" };
            eta.legend
                .push((Sample::Line(color, dash), format!("{mtag}model γ = {g}°")));
        }
        if let Some((fm, _)) = &camp.fitted {
            eta.lines.push(Line {
                pts: curve(fm),
                color,
                dash: Dash::Dotted,
                width: 2,
            });
            eta.legend.push((
                Sample::Line(color, Dash::Dotted),
                format!("{tag}fitted model γ = {g}°"),
            ));
        }
    }
}

/// A second predictor (map or multibody), once per plot: planar, so at
/// γ = 0 only.
fn second_model_curve(eta: &mut Chart, campaigns: &[Campaign], axis: Axis, f: f64) {
    let found = campaigns.iter().find_map(|c| {
        let first = axis.sweeps_at(c, f).next();
        first?;
        let sm = c.input.second_model.as_ref()?;
        let xs = axis.sweeps_at(c, f).flat_map(|s| {
            s.members
                .iter()
                .map(|&i| axis.nominal_of(&c.cmp.conditions[i]))
        });
        Some((sm, span(xs)?))
    });
    let Some((second, span_x)) = found else {
        return;
    };
    let pts = axis.curve(span_x, f, |speed, torque| {
        second
            .map
            .predict(&OperatingPoint::new(speed, torque, 0.0, 0.0))
            .ok()
            .map(|p| p.efficiency)
    });
    let black = RGBColor(40, 40, 40);
    eta.lines.push(Line {
        pts,
        color: black,
        dash: Dash::Dashed,
        width: 2,
    });
    eta.legend.push((
        Sample::Line(black, Dash::Dashed),
        format!("{} model γ = 0° ({})", second.kind.as_str(), second.source),
    ));
}

/// The η and Δ charts as plots, with their captions.
fn sweep_plot_pair(
    eta: &Chart,
    delta: &Chart,
    axis: Axis,
    f: f64,
) -> Result<[Plot; 2], ReportError> {
    let (sw_name, sw_unit, fx_unit, _) = axis.names();
    let kind = axis.kind;
    let fig = match kind {
        SweepKind::Speed => "cf. the paper's Fig. 9",
        SweepKind::Torque => "cf. the paper's Fig. 11",
    };
    let dfig = match kind {
        SweepKind::Speed => "cf. the paper's Fig. 10",
        SweepKind::Torque => "cf. the paper's Fig. 12",
    };
    Ok([
        Plot::of(
            eta,
            format!(
                "Measured mean efficiency at the measured {sw_name} with its 95 % confidence \
                 interval (repeatability), and the model at the nominal {} {fx_unit} ({fig}). \
                 Curves: solid = configured model, dotted = fitted model. Series that share a \
                 {sw_name} are drawn slightly apart along x.",
                fmt_num(f)
            ),
            kind.as_str(),
        )?,
        Plot::of(
            delta,
            format!(
                "Δ per condition with the expanded uncertainty U (k = 2) of the measurement; \
                 a bar that does not reach the zero line is a significant difference ({dfig}). \
                 Swept quantity in {sw_unit}."
            ),
            kind.as_str(),
        )?,
    ])
}

/// Shaft speeds the campaigns ran at, from every run (valid or not: each
/// used the calibration).
pub(super) fn test_speeds(campaigns: &[&Campaign], output: bool) -> Option<(f64, f64)> {
    span(campaigns.iter().flat_map(|c| {
        c.input.results.runs.iter().map(move |r| {
            if output {
                r.speed_out_rpm.abs()
            } else {
                r.speed_in_rpm.abs()
            }
        })
    }))
}

pub(super) fn bearing_plots(campaigns: &[Campaign]) -> Result<Vec<Plot>, ReportError> {
    // One set of plots per distinct calibration, naming the campaigns using it.
    let mut groups: Vec<(&str, &BearingCalibration, Vec<&Campaign>)> = Vec::new();
    for c in campaigns {
        if let Some((name, cal)) = &c.input.calibration {
            match groups.iter_mut().find(|g| g.0 == name && g.1 == cal) {
                Some(g) => g.2.push(c),
                None => groups.push((name, cal, vec![c])),
            }
        }
    }
    let mut plots = Vec::new();
    for (gi, (name, cal, users)) in groups.iter().enumerate() {
        for (side, fit, output) in [("input", &cal.input, false), ("output", &cal.output, true)] {
            let id = format!("bearing-{}-{side}", gi + 1);
            let tested = test_speeds(users, output);
            plots.push(bearing_plot(&id, name, side, fit, tested, users)?);
            if !fit.points.is_empty() {
                plots.push(residual_plot(&format!("{id}-residuals"), name, side, fit)?);
            }
        }
    }
    Ok(plots)
}

/// Measured minus fitted drag at each calibration point: a trend in it
/// says the drag law's form is wrong where a scatter says it is noise.
pub(super) fn residual_plot(
    id: &str,
    name: &str,
    side: &str,
    fit: &BearingFit,
) -> Result<Plot, ReportError> {
    let res: Vec<(f64, f64)> = fit
        .points
        .iter()
        .map(|p| (p[0], p[1] - fit.torque_nm(rpm_to_rad_s(p[0]))))
        .collect();
    let (lo, hi) = (
        fit.speed_min_rpm,
        fit.speed_max_rpm.max(fit.speed_min_rpm + 1.0),
    );
    let sd = fit.residual_sd_nm;
    let mut chart = Chart::new(
        id.into(),
        format!("Calibration residuals, {side} shaft ({name})"),
        &format!("{side} shaft speed [rpm]"),
        "measured − fitted drag [N·m]",
        5,
    );
    chart.lines.push(Line {
        pts: vec![(lo, 0.0), (hi, 0.0)],
        color: PALETTE[0],
        dash: Dash::Solid,
        width: 1,
    });
    if sd.is_finite() && sd > 0.0 {
        for sign in [-2.0, 2.0] {
            chart.lines.push(Line {
                pts: vec![(lo, sign * sd), (hi, sign * sd)],
                color: GREY,
                dash: Dash::Dotted,
                width: 1,
            });
        }
        chart
            .legend
            .push((Sample::Line(GREY, Dash::Dotted), "± 2 residual SD".into()));
    }
    chart.points.push(Markers {
        pts: res
            .iter()
            .map(|&(x, y)| (x, y, f64::NAN, f64::NAN))
            .collect(),
        color: PALETTE[6],
        marker: Marker::Circle,
    });
    chart.legend.push((
        Sample::Marker(PALETTE[6], Marker::Circle),
        "residual per point".into(),
    ));
    let worst = res.iter().map(|r| r.1.abs()).fold(0.0, f64::max);
    // Runs of one sign along the speed axis: few runs over many points is
    // curvature the law does not have, not noise.
    let mut sorted = res.clone();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let runs = 1 + sorted
        .windows(2)
        .filter(|w| (w[0].1 >= 0.0) != (w[1].1 >= 0.0))
        .count();
    let caption = format!(
        "Residuals of the {side}-shaft fit ({}, {} points): residual SD {} N·m, largest \
         |residual| {} N·m, R² {}; {} run(s) of one sign along the speed axis{}.",
        match fit.form {
            crate::math::bearing_fit::FitForm::Polynomial => {
                format!(
                    "polynomial of order {}",
                    fit.coefficients.len().saturating_sub(1)
                )
            }
            crate::math::bearing_fit::FitForm::CoulombViscous => "Coulomb + viscous".to_string(),
        },
        res.len(),
        fmt_sig(sd),
        fmt_sig(worst),
        fmt_sig(fit.r_squared),
        runs,
        if res.len() >= 8 && runs <= 2 {
            ": a trend, so the drag law's form or order is too simple for these bearings"
        } else {
            ""
        }
    );
    Plot::of(&chart, caption, "bearings")
}

pub(super) fn bearing_plot(
    id: &str,
    name: &str,
    side: &str,
    fit: &BearingFit,
    tested: Option<(f64, f64)>,
    users: &[&Campaign],
) -> Result<Plot, ReportError> {
    let (cal_lo, cal_hi) = (fit.speed_min_rpm, fit.speed_max_rpm);
    let (t_lo, t_hi) = tested.unwrap_or((cal_lo, cal_lo));
    let x_max = cal_hi.max(t_hi) * 1.05;
    let blue = PALETTE[0];
    let red = PALETTE[3];
    let sample = |a: f64, b: f64| -> Vec<(f64, f64)> {
        (0..=80)
            .map(|i| {
                let x = a + (b - a) * i as f64 / 80.0;
                (x, fit.torque_nm(rpm_to_rad_s(x)))
            })
            .collect()
    };
    let band = |a: f64, b: f64, sign: f64| -> Vec<(f64, f64)> {
        (0..=80)
            .map(|i| {
                let x = a + (b - a) * i as f64 / 80.0;
                let w = rpm_to_rad_s(x);
                (x, fit.torque_nm(w) + sign * 2.0 * fit.u_torque_nm(w))
            })
            .collect()
    };
    let mut chart = Chart::new(
        id.into(),
        format!("Bearing loss, {side} shaft ({name})"),
        &format!("{side} shaft speed [rpm]"),
        "drag torque T_b [N·m]",
        3,
    );
    let extrapolated = tested.is_some() && (t_lo < cal_lo || t_hi > cal_hi);
    if tested.is_some() {
        chart.shades.push(Shade {
            x0: t_lo,
            x1: t_hi.max(t_lo + 0.5),
            color: blue,
            alpha: 0.12,
            label: None,
        });
        chart
            .legend
            .push((Sample::Shade(blue, 0.12), "test speed range".into()));
    }
    for (a, b) in [(t_lo.min(cal_lo), cal_lo), (cal_hi, t_hi.max(cal_hi))] {
        if tested.is_some() && b > a {
            chart.shades.push(Shade {
                x0: a,
                x1: b,
                color: red,
                alpha: 0.22,
                label: Some("extrapolated".into()),
            });
        }
    }
    if extrapolated {
        chart.legend.push((
            Sample::Shade(red, 0.22),
            "tested outside calibration".into(),
        ));
    }
    chart.lines.push(Line {
        pts: sample(cal_lo, cal_hi),
        color: blue,
        dash: Dash::Solid,
        width: 2,
    });
    chart.legend.push((
        Sample::Line(blue, Dash::Solid),
        "fit, calibrated range".into(),
    ));
    for (a, b) in [(0.0, cal_lo), (cal_hi, x_max)] {
        if b > a {
            chart.lines.push(Line {
                pts: sample(a, b),
                color: blue,
                dash: Dash::Dashed,
                width: 2,
            });
        }
    }
    chart
        .legend
        .push((Sample::Line(blue, Dash::Dashed), "fit, extrapolated".into()));
    for sign in [-1.0, 1.0] {
        chart.lines.push(Line {
            pts: band(cal_lo, cal_hi, sign),
            color: GREY,
            dash: Dash::Dotted,
            width: 1,
        });
    }
    chart
        .legend
        .push((Sample::Line(GREY, Dash::Dotted), "fit ± 2u".into()));
    if !fit.points.is_empty() {
        chart.points.push(Markers {
            pts: fit
                .points
                .iter()
                .map(|p| (p[0], p[1], f64::NAN, f64::NAN))
                .collect(),
            color: PALETTE[6],
            marker: Marker::Circle,
        });
        chart.legend.push((
            Sample::Marker(PALETTE[6], Marker::Circle),
            "chain-off sweep points".into(),
        ));
    }
    let labels: Vec<&str> = users.iter().map(|c| c.input.label.as_str()).collect();
    let caption = format!(
        "Fitted drag T_b(ω) of the {side} support bearings from {name} (used by {}): calibrated \
         over {}–{} rpm ({} points); this campaign ran the {side} shaft at {}. {}",
        labels.join(", "),
        fmt_num(cal_lo),
        fmt_num(cal_hi),
        fit.points.len(),
        tested.map_or("no recorded speed".into(), |(a, b)| format!(
            "{}–{} rpm",
            fmt_num(a),
            fmt_num(b)
        )),
        if extrapolated {
            "Part of the test range lies outside the calibration: the correction there is an extrapolation (shaded red)."
        } else {
            "The test range lies inside the calibration."
        }
    );
    Plot::of(&chart, caption, "bearings")
}

pub(super) fn plots(campaigns: &[Campaign]) -> Result<Vec<Plot>, ReportError> {
    let mut v = sweep_plots(campaigns, SweepKind::Speed)?;
    v.extend(sweep_plots(campaigns, SweepKind::Torque)?);
    v.extend(bearing_plots(campaigns)?);
    Ok(v)
}
