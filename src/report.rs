//! The comparison report: report.html (one self-contained file, SVG plots
//! inline), report.md and comparison.csv, for one or more campaigns side by
//! side. Building is pure (inputs in, strings out); only [`Report::write_dir`]
//! touches the file system. Nothing depends on the machine or the moment,
//! so the same inputs give the same bytes.

use std::fmt::Write as _;
use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::analyse::Flag;
use crate::bearing::{BearingCalibration, BearingFit};
use crate::compare::{
    CompareOptions, Comparison, ConditionComparison, ErrorRange, SweepKind, Verdict, compare,
    fmt_num,
};
use crate::config::Transducers;
use crate::fit::FitResult;
use crate::model::{
    Beta, ContactFactor, EfficiencyModel, OperatingPoint, TensionFrom, ThetaFrom, ZhangTak,
};
use crate::results::CampaignReport;
use crate::units::rpm_to_rad_s;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("report: no campaigns given, expected at least one results.json or recording")]
    NoInputs,
    #[error("report: plot {id}: {message}")]
    Plot { id: String, message: String },
    #[error("{file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
}

/// One campaign as the report sees it.
#[derive(Debug, Clone)]
pub struct CampaignInput {
    /// Short name in plots and tables ("A", "chain-2", …).
    pub label: String,
    /// File the campaign came from (name only).
    pub source: String,
    pub config_name: Option<String>,
    pub results: CampaignReport,
    /// The model with this campaign's geometry and reading.
    pub model: ZhangTak,
    /// Calibration in force, with its file name.
    pub calibration: Option<(String, BearingCalibration)>,
    pub transducers: Option<Transducers>,
    /// A fit to this campaign, drawn beside the configured model.
    pub fit: Option<FitResult>,
    /// Why a requested fit could not be made (stated in the notes).
    pub fit_error: Option<String>,
}

#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    pub assume_offset_deg: Option<f64>,
}

/// The three report files.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub html: String,
    pub markdown: String,
    pub csv: String,
    /// Plot ids in page order, for callers and tests.
    pub plot_ids: Vec<String>,
}

impl Report {
    /// Write report.html, report.md and comparison.csv into `dir`.
    pub fn write_dir(&self, dir: &Path) -> Result<(), ReportError> {
        let io = |p: &Path| {
            let file = p.display().to_string();
            move |source| ReportError::Io { file, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        for (name, text) in [
            ("report.html", &self.html),
            ("report.md", &self.markdown),
            ("comparison.csv", &self.csv),
        ] {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(io(&p))?;
        }
        Ok(())
    }
}

struct Campaign<'a> {
    input: &'a CampaignInput,
    cmp: Comparison,
    fitted: Option<(ZhangTak, Comparison)>,
}

pub fn build(inputs: &[CampaignInput], opts: &ReportOptions) -> Result<Report, ReportError> {
    if inputs.is_empty() {
        return Err(ReportError::NoInputs);
    }
    let compare_with = |input: &CampaignInput, model: &ZhangTak| {
        compare(
            &input.results,
            model,
            &CompareOptions {
                damping_ns_per_m: model.geometry.damping_ns_per_m,
                assume_offset_deg: opts.assume_offset_deg,
            },
        )
    };
    let campaigns: Vec<Campaign> = inputs
        .iter()
        .map(|input| Campaign {
            cmp: compare_with(input, &input.model),
            fitted: input.fit.as_ref().map(|f| {
                let m = ZhangTak {
                    geometry: f.geometry.clone(),
                    options: input.model.options,
                };
                let c = compare_with(input, &m);
                (m, c)
            }),
            input,
        })
        .collect();

    let plots = plots(&campaigns)?;
    let notes = notes(&campaigns);
    Ok(Report {
        html: html(&campaigns, &plots, &notes),
        markdown: markdown(&campaigns, &plots, &notes),
        csv: comparison_csv(&campaigns),
        plot_ids: plots.iter().map(|p| p.id.clone()).collect(),
    })
}

// ---------------------------------------------------------------------------
// Offset trend
// ---------------------------------------------------------------------------

/// η at γ = 0…3° at one operating point under a model, to state what the
/// printed equations say about the offset (MODEL.md).
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetTrend {
    pub preset: String,
    pub speed_rpm: f64,
    pub torque_nm: f64,
    pub damping_ns_per_m: f64,
    /// (offset °, η fraction).
    pub etas: Vec<(f64, f64)>,
}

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

fn falls_or_rises(d: f64) -> &'static str {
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

// ---------------------------------------------------------------------------
// Plots
// ---------------------------------------------------------------------------

const W: u32 = 900;
const H: u32 = 440;
const LEGEND_W: u32 = 290;

/// Okabe–Ito: distinguishable with the common colour-vision deficiencies.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];
const GREY: RGBColor = RGBColor(110, 110, 110);

#[derive(Clone, Copy, PartialEq)]
enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Clone, Copy, PartialEq)]
enum Marker {
    Circle,
    Triangle,
    Square,
    Cross,
}

const MARKERS: [Marker; 4] = [
    Marker::Circle,
    Marker::Triangle,
    Marker::Square,
    Marker::Cross,
];

struct Line {
    pts: Vec<(f64, f64)>,
    color: RGBColor,
    dash: Dash,
    width: u32,
}

/// Markers with vertical bars: (x, y, low, high).
struct Points {
    pts: Vec<(f64, f64, f64, f64)>,
    color: RGBColor,
    marker: Marker,
}

struct Shade {
    x0: f64,
    x1: f64,
    color: RGBColor,
    alpha: f64,
    label: Option<String>,
}

enum Sample {
    Line(RGBColor, Dash),
    Marker(RGBColor, Marker),
    Shade(RGBColor, f64),
}

struct Chart {
    id: String,
    title: String,
    x_desc: String,
    y_desc: String,
    y_decimals: usize,
    shades: Vec<Shade>,
    zero_line: bool,
    lines: Vec<Line>,
    points: Vec<Points>,
    legend: Vec<(Sample, String)>,
    dodge: bool,
}

impl Chart {
    fn new(id: String, title: String, x_desc: &str, y_desc: &str, y_decimals: usize) -> Chart {
        Chart {
            id,
            title,
            x_desc: x_desc.into(),
            y_desc: y_desc.into(),
            y_decimals,
            shades: vec![],
            zero_line: false,
            lines: vec![],
            points: vec![],
            legend: vec![],
            dodge: false,
        }
    }
}

pub struct Plot {
    pub id: String,
    pub title: String,
    /// What the reader needs to read the plot, plain text.
    pub caption: String,
    pub svg: String,
    pub section: &'static str,
}

fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn padded((lo, hi): (f64, f64), frac: f64, min_width: f64) -> (f64, f64) {
    let w = (hi - lo).max(min_width);
    let mid = 0.5 * (lo + hi);
    (mid - w * (0.5 + frac), mid + w * (0.5 + frac))
}

fn render(chart: &Chart) -> Result<String, ReportError> {
    let perr = |e: &dyn std::fmt::Display| ReportError::Plot {
        id: chart.id.clone(),
        message: e.to_string(),
    };
    let xs = span(
        chart
            .lines
            .iter()
            .flat_map(|l| l.pts.iter().map(|p| p.0))
            .chain(chart.points.iter().flat_map(|p| p.pts.iter().map(|q| q.0)))
            .chain(chart.shades.iter().flat_map(|s| [s.x0, s.x1])),
    )
    .ok_or_else(|| perr(&"nothing to draw"))?;
    let ys = span(
        chart
            .lines
            .iter()
            .flat_map(|l| l.pts.iter().map(|p| p.1))
            .chain(
                chart
                    .points
                    .iter()
                    .flat_map(|p| p.pts.iter().flat_map(|q| [q.1, q.2, q.3])),
            )
            .chain(chart.zero_line.then_some(0.0)),
    )
    .ok_or_else(|| perr(&"nothing to draw"))?;
    let (x0, x1) = padded(xs, 0.04, 1.0);
    // Series at the same x (two offsets, two campaigns) are drawn slightly
    // apart so that one's bars do not hide the other's.
    let m = chart.points.len();
    let dodge = |i: usize| {
        if chart.dodge && m > 1 {
            (i as f64 - (m as f64 - 1.0) / 2.0) * 0.008 * (xs.1 - xs.0).max(1.0)
        } else {
            0.0
        }
    };
    let (y0, y1) = padded(ys, 0.08, 10f64.powi(-(chart.y_decimals as i32)) * 4.0);

    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| perr(&e))?;
        let (area, legend) = root.split_horizontally(W - LEGEND_W);
        let mut c = ChartBuilder::on(&area)
            .caption(&chart.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(62)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| perr(&e))?;
        let yd = chart.y_decimals;
        let xfmt = |v: &f64| fmt_num(*v);
        let yfmt = move |v: &f64| format!("{v:.yd$}");
        c.configure_mesh()
            .x_desc(chart.x_desc.as_str())
            .y_desc(chart.y_desc.as_str())
            .x_label_formatter(&xfmt)
            .y_label_formatter(&yfmt)
            .max_light_lines(2)
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(|e| perr(&e))?;
        for s in &chart.shades {
            c.draw_series(std::iter::once(Rectangle::new(
                [(s.x0.max(x0), y0), (s.x1.min(x1), y1)],
                s.color.mix(s.alpha).filled(),
            )))
            .map_err(|e| perr(&e))?;
            if let Some(label) = &s.label {
                c.draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (s.x0.max(x0), y1),
                    ("sans-serif", 14).into_font().color(&s.color),
                )))
                .map_err(|e| perr(&e))?;
            }
        }
        if chart.zero_line {
            c.draw_series(LineSeries::new(
                [(x0, 0.0), (x1, 0.0)],
                GREY.stroke_width(1),
            ))
            .map_err(|e| perr(&e))?;
        }
        for l in &chart.lines {
            let style = l.color.stroke_width(l.width);
            match l.dash {
                Dash::Solid => c
                    .draw_series(LineSeries::new(l.pts.iter().copied(), style))
                    .map(|_| ()),
                Dash::Dashed => c
                    .draw_series(DashedLineSeries::new(l.pts.iter().copied(), 9, 5, style))
                    .map(|_| ()),
                Dash::Dotted => c
                    .draw_series(DashedLineSeries::new(l.pts.iter().copied(), 3, 4, style))
                    .map(|_| ()),
            }
            .map_err(|e| perr(&e))?;
        }
        for (i, p) in chart.points.iter().enumerate() {
            let dx = dodge(i);
            c.draw_series(
                p.pts
                    .iter()
                    .filter(|q| q.2.is_finite() && q.3.is_finite())
                    .map(|&(x, y, lo, hi)| {
                        ErrorBar::new_vertical(x + dx, lo, y, hi, p.color.stroke_width(1), 8)
                    }),
            )
            .map_err(|e| perr(&e))?;
            for &(x, y, _, _) in &p.pts {
                draw_marker(&mut c, p.marker, p.color, (x + dx, y)).map_err(|e| perr(&e))?;
            }
        }

        // Legend beside the plot rather than over the data.
        let mut y = 40;
        for (sample, label) in &chart.legend {
            let (a, b) = (12, 44);
            match sample {
                Sample::Line(color, dash) => {
                    let style = color.stroke_width(2);
                    match dash {
                        Dash::Solid => legend
                            .draw(&PathElement::new(vec![(a, y), (b, y)], style))
                            .map_err(|e| perr(&e))?,
                        Dash::Dashed => legend
                            .draw(&DashedPathElement::new(vec![(a, y), (b, y)], 9, 5, style))
                            .map_err(|e| perr(&e))?,
                        Dash::Dotted => legend
                            .draw(&DashedPathElement::new(vec![(a, y), (b, y)], 3, 4, style))
                            .map_err(|e| perr(&e))?,
                    }
                }
                Sample::Marker(color, marker) => {
                    legend
                        .draw(&PathElement::new(
                            vec![((a + b) / 2, y - 7), ((a + b) / 2, y + 7)],
                            color.stroke_width(1),
                        ))
                        .map_err(|e| perr(&e))?;
                    draw_backend_marker(&legend, *marker, *color, ((a + b) / 2, y))
                        .map_err(|e| perr(&e))?;
                }
                Sample::Shade(color, alpha) => legend
                    .draw(&Rectangle::new(
                        [(a, y - 6), (b, y + 6)],
                        color.mix(*alpha).filled(),
                    ))
                    .map_err(|e| perr(&e))?,
            }
            legend
                .draw(&Text::new(
                    label.clone(),
                    (b + 8, y - 7),
                    ("sans-serif", 16).into_font(),
                ))
                .map_err(|e| perr(&e))?;
            y += 20;
        }
        root.present().map_err(|e| perr(&e))?;
    }
    Ok(tag_svg(&buf, &chart.id, &chart.title))
}

type Cart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_marker(
    c: &mut Cart<'_, '_>,
    marker: Marker,
    color: RGBColor,
    at: (f64, f64),
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let style = color.filled();
    match marker {
        Marker::Circle => c.draw_series(std::iter::once(Circle::new(at, 4, style))),
        Marker::Triangle => c.draw_series(std::iter::once(TriangleMarker::new(at, 6, style))),
        Marker::Square => c.draw_series(std::iter::once(
            EmptyElement::at(at) + Rectangle::new([(-4, -4), (4, 4)], style),
        )),
        Marker::Cross => c.draw_series(std::iter::once(Cross::new(at, 5, color.stroke_width(2)))),
    }
    .map(|_| ())
}

fn draw_backend_marker(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    marker: Marker,
    color: RGBColor,
    at: (i32, i32),
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let style = color.filled();
    match marker {
        Marker::Circle => area.draw(&Circle::new(at, 4, style)),
        Marker::Triangle => area.draw(&TriangleMarker::new(at, 6, style)),
        Marker::Square => area.draw(&Rectangle::new(
            [(at.0 - 4, at.1 - 4), (at.0 + 4, at.1 + 4)],
            style,
        )),
        Marker::Cross => area.draw(&Cross::new(at, 5, color.stroke_width(2))),
    }
}

/// Give the SVG an id and an accessible title, so a page (and a test) can
/// find each plot by what it shows.
fn tag_svg(svg: &str, id: &str, title: &str) -> String {
    let body = svg.trim_start();
    let rest = body.strip_prefix("<svg ").unwrap_or(body);
    let close = rest.find('>').unwrap_or(0);
    format!(
        "<svg id=\"{id}\" role=\"img\" aria-labelledby=\"{id}-title\" {}><title id=\"{id}-title\">{}</title>{}",
        &rest[..close],
        esc(title),
        &rest[close + 1..]
    )
}

fn offsets_of(campaigns: &[Campaign]) -> Vec<f64> {
    let mut v: Vec<f64> = campaigns
        .iter()
        .flat_map(|c| c.cmp.conditions.iter().map(|x| x.offset_deg))
        .collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

fn color_of(offsets: &[f64], offset: f64) -> RGBColor {
    let i = offsets.iter().position(|&o| o == offset).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

fn slug(x: f64) -> String {
    fmt_num(x).replace('.', "p").replace('-', "m")
}

/// The sweep plots of one kind: for every fixed value, η and Δ against the
/// swept quantity, one colour per offset, one marker per campaign.
fn sweep_plots(campaigns: &[Campaign], kind: SweepKind) -> Result<Vec<Plot>, ReportError> {
    let offsets = offsets_of(campaigns);
    let fixed_of = |s: &crate::compare::Sweep| match kind {
        SweepKind::Speed => s.fixed_torque_nm.unwrap_or(f64::NAN),
        SweepKind::Torque => s.fixed_speed_rpm.unwrap_or(f64::NAN),
    };
    let mut fixed: Vec<f64> = campaigns
        .iter()
        .flat_map(|c| c.cmp.sweeps.iter().filter(|s| s.kind == kind).map(fixed_of))
        .collect();
    fixed.sort_by(f64::total_cmp);
    fixed.dedup();
    let (sw_name, sw_unit, fx_unit, x_desc) = match kind {
        SweepKind::Speed => ("speed", "rpm", "N·m", "input speed [rpm]"),
        SweepKind::Torque => ("torque", "N·m", "rpm", "output sprocket torque [N·m]"),
    };
    let x_of = |c: &ConditionComparison| match kind {
        SweepKind::Speed => c.speed_in_rpm,
        SweepKind::Torque => c.torque_out_nm,
    };
    let nominal_of = |c: &ConditionComparison| match kind {
        SweepKind::Speed => c.condition.speed_rpm,
        SweepKind::Torque => c.condition.torque_nm,
    };
    let mut plots = Vec::new();
    for &f in &fixed {
        let in_plot = |c: &Campaign| {
            c.cmp
                .sweeps
                .iter()
                .any(|s| s.kind == kind && fixed_of(s) == f)
        };
        // Name campaigns only where two of them share the plot.
        let multi = campaigns.iter().filter(|c| in_plot(c)).count() > 1;
        // Campaigns with the same model reading share one curve per offset;
        // each further distinct model is drawn dashed.
        let mut models: Vec<&ZhangTak> = Vec::new();
        let mut drawn: Vec<(usize, f64)> = Vec::new();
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
        for (k, camp) in campaigns.iter().enumerate() {
            let marker = MARKERS[k % MARKERS.len()];
            let tag = if multi {
                format!("{} ", camp.input.label)
            } else {
                String::new()
            };
            for s in camp
                .cmp
                .sweeps
                .iter()
                .filter(|s| s.kind == kind && fixed_of(s) == f)
            {
                let color = color_of(&offsets, s.offset_deg);
                let members: Vec<&ConditionComparison> =
                    s.members.iter().map(|&i| &camp.cmp.conditions[i]).collect();
                let g = fmt_num(s.offset_deg);
                eta.points.push(Points {
                    pts: members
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
                            (x_of(c), c.efficiency_measured * 100.0, lo, hi)
                        })
                        .collect(),
                    color,
                    marker,
                });
                eta.legend.push((
                    Sample::Marker(color, marker),
                    format!("{tag}measured γ = {g}° (95 % CI)"),
                ));
                delta.points.push(Points {
                    pts: members
                        .iter()
                        .map(|c| {
                            let u = c.expanded_uncertainty_points;
                            (
                                x_of(c),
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
                    let fitted: Vec<(f64, f64, f64, f64)> = members
                        .iter()
                        .filter_map(|c| fc.by_index(c.condition.index))
                        .map(|c| (x_of(c), c.delta_points, f64::NAN, f64::NAN))
                        .collect();
                    delta.points.push(Points {
                        pts: fitted,
                        color,
                        marker: Marker::Cross,
                    });
                    delta.legend.push((
                        Sample::Marker(color, Marker::Cross),
                        format!("{tag}γ = {g}° vs fitted model"),
                    ));
                }

                // Model curves at the nominal fixed value over the sweep's span.
                let (lo, hi) = span(members.iter().map(|c| nominal_of(c))).unwrap_or((f, f));
                let curve = |m: &ZhangTak| -> Vec<(f64, f64)> {
                    (0..=60)
                        .filter_map(|i| {
                            let x = lo + (hi - lo) * i as f64 / 60.0;
                            let (speed, torque) = match kind {
                                SweepKind::Speed => (x, f),
                                SweepKind::Torque => (f, x),
                            };
                            m.predict(
                                &OperatingPoint::new(
                                    speed,
                                    torque,
                                    s.offset_deg,
                                    m.geometry.damping_ns_per_m,
                                )
                                .with_torque_in(torque),
                            )
                            .ok()
                            .map(|p| (x, p.efficiency * 100.0))
                        })
                        .collect()
                };
                let mi = models
                    .iter()
                    .position(|m| **m == camp.input.model)
                    .unwrap_or_else(|| {
                        models.push(&camp.input.model);
                        models.len() - 1
                    });
                if !drawn.contains(&(mi, s.offset_deg)) {
                    drawn.push((mi, s.offset_deg));
                    let dash = if mi == 0 { Dash::Solid } else { Dash::Dashed };
                    eta.lines.push(Line {
                        pts: curve(&camp.input.model),
                        color,
                        dash,
                        width: 2,
                    });
                    let mtag = if distinct.len() > 1 { tag.as_str() } else { "" };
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
        let fig = match kind {
            SweepKind::Speed => "cf. the paper's Fig. 9",
            SweepKind::Torque => "cf. the paper's Fig. 11",
        };
        let dfig = match kind {
            SweepKind::Speed => "cf. the paper's Fig. 10",
            SweepKind::Torque => "cf. the paper's Fig. 12",
        };
        plots.push(Plot {
            caption: format!(
                "Measured mean efficiency at the measured {sw_name} with its 95 % confidence \
                 interval (repeatability), and the model at the nominal {} {fx_unit} ({fig}). \
                 Curves: solid = configured model, dotted = fitted model. Series that share a \
                 {sw_name} are drawn slightly apart along x.",
                fmt_num(f)
            ),
            id: eta.id.clone(),
            title: eta.title.clone(),
            svg: render(&eta)?,
            section: kind.as_str(),
        });
        plots.push(Plot {
            caption: format!(
                "Δ per condition with the expanded uncertainty U (k = 2) of the measurement; \
                 a bar that does not reach the zero line is a significant difference ({dfig}). \
                 Swept quantity in {sw_unit}."
            ),
            id: delta.id.clone(),
            title: delta.title.clone(),
            svg: render(&delta)?,
            section: kind.as_str(),
        });
    }
    Ok(plots)
}

/// Shaft speeds the campaigns ran at, from every run (valid or not: each
/// used the calibration).
fn test_speeds(campaigns: &[&Campaign], output: bool) -> Option<(f64, f64)> {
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

fn bearing_plots(campaigns: &[Campaign]) -> Result<Vec<Plot>, ReportError> {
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
fn residual_plot(id: &str, name: &str, side: &str, fit: &BearingFit) -> Result<Plot, ReportError> {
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
    chart.points.push(Points {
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
            crate::bearing::FitForm::Polynomial => {
                format!(
                    "polynomial of order {}",
                    fit.coefficients.len().saturating_sub(1)
                )
            }
            crate::bearing::FitForm::CoulombViscous => "Coulomb + viscous".to_string(),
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
    Ok(Plot {
        id: id.into(),
        title: chart.title.clone(),
        caption,
        svg: render(&chart)?,
        section: "bearings",
    })
}

fn bearing_plot(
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
        chart.points.push(Points {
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
    Ok(Plot {
        id: id.into(),
        title: chart.title.clone(),
        caption,
        svg: render(&chart)?,
        section: "bearings",
    })
}

fn plots(campaigns: &[Campaign]) -> Result<Vec<Plot>, ReportError> {
    let mut v = sweep_plots(campaigns, SweepKind::Speed)?;
    v.extend(sweep_plots(campaigns, SweepKind::Torque)?);
    v.extend(bearing_plots(campaigns)?);
    Ok(v)
}

// ---------------------------------------------------------------------------
// Notes
// ---------------------------------------------------------------------------

struct Notes {
    /// (heading, paragraphs or bullet items)
    sections: Vec<(String, Vec<String>)>,
}

fn model_reading(m: &ZhangTak) -> String {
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

fn median(mut v: Vec<f64>) -> f64 {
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

fn notes(campaigns: &[Campaign]) -> Notes {
    let mut sections = Vec::new();
    let multi = campaigns.len() > 1;
    let who = |c: &Campaign| {
        if multi {
            format!("{}: ", c.input.label)
        } else {
            String::new()
        }
    };

    let mut model = Vec::new();
    for c in campaigns {
        model.push(format!("{}{}.", who(c), model_reading(&c.input.model)));
    }
    for c in campaigns {
        if let Some(e) = &c.input.fit_error {
            model.push(format!("{}no fitted model: {e}.", who(c)));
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
    sections.push(("Model".to_string(), model));

    let mut trend = Vec::new();
    for c in campaigns {
        let (n, t) = reference_point(c);
        if let Some(tr) = offset_trend(&c.input.model, n, t) {
            trend.push(format!("{}{}", who(c), offset_trend_note(&tr)));
        }
        if let Some(m) = measured_offset_effect(c) {
            trend.push(format!("{}{m}", who(c)));
        }
    }
    trend.push(
        "Under this model 1/η − 1 = f(γ) + c·D·n/T, so no reading reproduces all four endpoints \
         of the paper's Fig. 6 (86.3–93.1 %) and Fig. 7 (90.8–93.0 %) ranges: they contradict \
         each other by at least about 0.5 points. The default preset gives 86.96–92.88 % and \
         90.39–93.73 %; chainrig does not tune the model to hide this."
            .into(),
    );
    sections.push(("Offset trend and the paper's ranges".to_string(), trend));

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
                who(c),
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
    sections.push((
        "Known defects of the source (Zhang & Tak 2020)".to_string(),
        defects,
    ));

    let mut cal = Vec::new();
    for c in campaigns {
        let r = &c.input.results;
        match (&c.input.calibration, &r.summary.bearing_calibration) {
            (None, None) => cal.push(format!(
                "{}no bearing calibration was applied: bearing drag counts as chain loss.",
                who(c)
            )),
            (None, Some(n)) => cal.push(format!(
                "{}results used {n}, which is not available to the report (no plot).",
                who(c)
            )),
            (Some((name, cal_)), used) => {
                if let Some(u) = used
                    && u != name
                {
                    cal.push(format!(
                        "{}the results were computed with {u}, but the calibration given to the \
                         report is {name}; the plot shows the latter.",
                        who(c)
                    ));
                }
                cal.push(format!(
                    "{}{name}: input {}–{} rpm, output {}–{} rpm ({}, {}).",
                    who(c),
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
                who(c),
                ext.len(),
                ext.join("; ")
            ));
        }
    }
    sections.push(("Bearing calibration".to_string(), cal));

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
            who(c),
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
                who(c),
                condition_name(&s.condition),
                s.reason
            ));
        }
        let assumed = c.cmp.conditions.iter().filter(|x| x.offset_assumed).count();
        if assumed > 0 {
            data.push(format!(
                "{}{assumed} condition(s) compared at an assumed offset (--offset-deg): the \
                 recording does not say.",
                who(c)
            ));
        }
        if r.completeness.truncated {
            data.push(format!(
                "{}the recording is truncated{}: {}",
                who(c),
                r.completeness
                    .lost_after_s
                    .map_or(String::new(), |t| format!(" after t = {t:.3} s")),
                r.completeness.message.as_deref().unwrap_or("")
            ));
        }
        for s in &r.completeness.chunks_skipped {
            data.push(format!("{}skipped chunk at {s}", who(c)));
        }
        if r.summary.tare.is_none() && !r.runs.is_empty() {
            data.push(format!("{}no torque tare was taken.", who(c)));
        }
    }
    sections.push(("Data".to_string(), data));
    Notes { sections }
}

/// The point the offset trend is stated at: the middle of the campaign's
/// nominal speed and torque ranges (60 rpm, 7 N·m when there is nothing).
fn reference_point(c: &Campaign) -> (f64, f64) {
    let conds = &c.input.results.conditions;
    let mid = |v: Option<(f64, f64)>, d: f64| v.map_or(d, |(a, b)| 0.5 * (a + b));
    (
        mid(span(conds.iter().map(|x| x.condition.speed_rpm)), 60.0),
        mid(span(conds.iter().map(|x| x.condition.torque_nm)), 7.0),
    )
}

/// The measured effect of the offset beside the model's: mean of
/// η(γ) − η(lowest γ) over the conditions that ran at both.
fn measured_offset_effect(c: &Campaign) -> Option<String> {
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

fn condition_name(c: &crate::events::Condition) -> String {
    format!(
        "condition {} ({} rpm, {} N·m, {})",
        c.index,
        fmt_num(c.speed_rpm),
        fmt_num(c.torque_nm),
        c.offset_deg
            .map_or("offset unknown".into(), |o| format!("{}°", fmt_num(o)))
    )
}

// ---------------------------------------------------------------------------
// Tables shared by HTML and Markdown
// ---------------------------------------------------------------------------

struct Table {
    id: &'static str,
    head: Vec<String>,
    rows: Vec<Vec<String>>,
    /// Per row: a CSS class for the HTML table ("" for none).
    classes: Vec<&'static str>,
}

fn p3(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "–".into()
    }
}

fn pct3(x: f64) -> String {
    p3(x * 100.0)
}

fn range_text(r: &ErrorRange) -> String {
    format!(
        "{:.2}–{:.2} % ({:.2}–{:.2} points)",
        r.abs_delta_relative_percent_min,
        r.abs_delta_relative_percent_max,
        r.abs_delta_points_min,
        r.abs_delta_points_max
    )
}

/// The torque zeros each campaign was measured against, and how far they
/// moved by its end.
fn tare_table(campaigns: &[Campaign]) -> Table {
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

fn campaigns_table(campaigns: &[Campaign]) -> Table {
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

fn error_range_table(campaigns: &[Campaign]) -> Table {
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
                    Some(Some(a)) => range_text(&a),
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
fn paper_form(campaigns: &[Campaign]) -> Vec<String> {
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
                    let _ = write!(s, " With the fitted model: {}.", range_text(&a));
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
                    range_text(&r)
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

fn comparison_table(campaigns: &[Campaign]) -> Table {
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

fn budget_table(campaigns: &[Campaign]) -> Table {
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

fn fit_table(campaigns: &[Campaign]) -> Option<Table> {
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
                    f.error_range_before.as_ref().map_or("–".into(), range_text),
                    f.error_range_after.as_ref().map_or("–".into(), range_text)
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

// ---------------------------------------------------------------------------
// HTML
// ---------------------------------------------------------------------------

pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

const CSS: &str = "\
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,'DejaVu Sans',sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#222;line-height:1.45}\
h1{font-size:1.6em}h2{margin-top:2em;border-bottom:1px solid #ccc;padding-bottom:.2em}\
table{border-collapse:collapse;margin:1em 0;font-size:.85em}\
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right;white-space:nowrap}\
th{background:#f2f2f2}td:first-child,th:first-child{text-align:left}\
tr.significant td:nth-last-child(-n+2){color:#a33;font-weight:bold}\
tr.consistent td{color:#1a5d1a}tr.flagged td:last-child{color:#a33;font-weight:bold}tr.total td{font-weight:bold;background:#fafafa}\
figure{margin:1.5em 0}figcaption{font-size:.9em;color:#444;max-width:800px}\
svg{max-width:100%;height:auto;border:1px solid #eee}\
.paper{background:#f7f7ff;border-left:4px solid #0072b2;padding:.5em 1em}\
.wide{overflow-x:auto}";

fn html_table(t: &Table) -> String {
    let mut s = format!("<div class=\"wide\"><table id=\"{}\"><thead><tr>", t.id);
    for h in &t.head {
        let _ = write!(s, "<th>{}</th>", esc(h));
    }
    s.push_str("</tr></thead><tbody>\n");
    for (row, class) in t.rows.iter().zip(&t.classes) {
        if class.is_empty() {
            s.push_str("<tr>");
        } else {
            let _ = write!(s, "<tr class=\"{class}\">");
        }
        for c in row {
            let _ = write!(s, "<td>{}</td>", esc(c));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody></table></div>\n");
    s
}

const TARE_INTRO: &str = "The torque zeros averaged at standstill before the plan (± their \
     standard uncertainty) and subtracted from every reading, the zeros re-checked at the last \
     standstill, and the drift between the two; a drift beyond tare.max_drift_nm flags the plan.";

fn html(campaigns: &[Campaign], plots: &[Plot], notes: &Notes) -> String {
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    // Nothing may leave the page: the report must read the same offline,
    // and a reader must be able to trust that it phones nowhere.
    s.push_str(
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; \
         style-src 'unsafe-inline'; img-src data:\">\n",
    );
    s.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    let _ = writeln!(
        s,
        "<title>chainrig report: {}</title>",
        esc(&campaigns
            .iter()
            .map(|c| c.input.label.as_str())
            .collect::<Vec<_>>()
            .join(", "))
    );
    let _ = writeln!(s, "<style>{CSS}</style>\n</head>\n<body>");
    let _ = writeln!(
        s,
        "<h1>Roller-chain efficiency: measurement against the Zhang–Tak model</h1>\n<p>{} \
         campaign(s); generated by chainrig {}.</p>",
        campaigns.len(),
        env!("CARGO_PKG_VERSION")
    );
    s.push_str("<h2 id=\"campaigns\">Campaigns</h2>\n");
    s.push_str(&html_table(&campaigns_table(campaigns)));

    s.push_str("<h2 id=\"error-ranges\">Error ranges</h2>\n<div class=\"paper\">\n");
    for p in paper_form(campaigns) {
        let _ = writeln!(s, "<p>{}</p>", esc(&p));
    }
    s.push_str("</div>\n");
    s.push_str(&html_table(&error_range_table(campaigns)));

    for (section, heading) in [
        ("speed", "Efficiency over speed"),
        ("torque", "Efficiency over torque"),
        ("bearings", "Bearing-loss calibration"),
    ] {
        let here: Vec<&Plot> = plots.iter().filter(|p| p.section == section).collect();
        let _ = writeln!(s, "<h2 id=\"plots-{section}\">{heading}</h2>");
        if here.is_empty() {
            s.push_str("<p>None: no campaign has such a sweep or calibration.</p>\n");
        }
        for p in here {
            let _ = writeln!(
                s,
                "<figure id=\"fig-{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>",
                p.id,
                p.svg,
                esc(&p.caption)
            );
        }
        if section == "bearings" {
            let _ = writeln!(
                s,
                "<h3 id=\"tare\">Tare and zero drift</h3>\n<p>{}</p>",
                esc(TARE_INTRO)
            );
            s.push_str(&html_table(&tare_table(campaigns)));
        }
    }

    s.push_str("<h2 id=\"comparison\">Comparison per condition</h2>\n");
    s.push_str(&html_table(&comparison_table(campaigns)));
    s.push_str(
        "<h2 id=\"budget\">Uncertainty budget per condition</h2>\n<p>Standard uncertainties \
         of the mean efficiency in percentage points: repeatability (Type A, s/√n), transducer \
         accuracy and bearing-loss fit (Type B); combined per GUM, expanded with k = 2.</p>\n",
    );
    s.push_str(&html_table(&budget_table(campaigns)));
    if let Some(t) = fit_table(campaigns) {
        s.push_str(
            "<h2 id=\"fit\">Fitted parameters</h2>\n<p>Least squares (Levenberg–Marquardt) \
             weighted by each condition's combined standard uncertainty; standard errors from \
             the Jacobian, scaled by χ²/dof.</p>\n",
        );
        s.push_str(&html_table(&t));
    }
    s.push_str("<h2 id=\"notes\">Notes</h2>\n");
    for (heading, items) in &notes.sections {
        let _ = writeln!(s, "<h3>{}</h3>\n<ul>", esc(heading));
        for i in items {
            let _ = writeln!(s, "<li>{}</li>", esc(i));
        }
        s.push_str("</ul>\n");
    }
    s.push_str("</body>\n</html>\n");
    s
}

// ---------------------------------------------------------------------------
// Markdown and CSV
// ---------------------------------------------------------------------------

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|")
}

fn md_table(t: &Table) -> String {
    let mut s = format!(
        "| {} |\n|{}|\n",
        t.head
            .iter()
            .map(|h| md_cell(h))
            .collect::<Vec<_>>()
            .join(" | "),
        t.head.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for r in &t.rows {
        let _ = writeln!(
            s,
            "| {} |",
            r.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | ")
        );
    }
    s
}

fn markdown(campaigns: &[Campaign], plots: &[Plot], notes: &Notes) -> String {
    let mut s =
        String::from("# Roller-chain efficiency: measurement against the Zhang–Tak model\n\n");
    let _ = writeln!(
        s,
        "{} campaign(s); generated by chainrig {}. The plots are in report.html.\n",
        campaigns.len(),
        env!("CARGO_PKG_VERSION")
    );
    s.push_str("## Campaigns\n\n");
    s.push_str(&md_table(&campaigns_table(campaigns)));
    s.push_str("\n## Error ranges\n\n");
    for p in paper_form(campaigns) {
        let _ = writeln!(s, "> {p}\n");
    }
    s.push_str(&md_table(&error_range_table(campaigns)));
    s.push_str("\n## Plots (in report.html)\n\n");
    for p in plots {
        let _ = writeln!(s, "- `{}`: {}", p.id, p.title);
    }
    s.push_str("\n## Tare and zero drift\n\n");
    s.push_str(TARE_INTRO);
    s.push_str("\n\n");
    s.push_str(&md_table(&tare_table(campaigns)));
    s.push_str("\n## Comparison per condition\n\n");
    s.push_str(&md_table(&comparison_table(campaigns)));
    s.push_str("\n## Uncertainty budget per condition (percentage points)\n\n");
    s.push_str(&md_table(&budget_table(campaigns)));
    if let Some(t) = fit_table(campaigns) {
        s.push_str("\n## Fitted parameters\n\n");
        s.push_str(&md_table(&t));
    }
    s.push_str("\n## Notes\n");
    for (heading, items) in &notes.sections {
        let _ = writeln!(s, "\n### {heading}\n");
        for i in items {
            let _ = writeln!(s, "- {i}");
        }
    }
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn num(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        String::new()
    }
}

fn comparison_csv(campaigns: &[Campaign]) -> String {
    let head = [
        "campaign",
        "source",
        "condition",
        "speed_nominal_rpm",
        "torque_nominal_nm",
        "offset_deg",
        "offset_assumed",
        "speed_in_rpm",
        "torque_out_nm",
        "efficiency_measured_pct",
        "efficiency_model_pct",
        "delta_points",
        "delta_relative_pct",
        "expanded_uncertainty_points",
        "delta_over_u",
        "verdict",
        "runs_valid",
        "runs_total",
        "calibration_extrapolated",
        "model",
        "preset",
        "damping_ns_per_m",
        "efficiency_fitted_pct",
        "delta_fitted_points",
    ];
    let mut s = head.join(",");
    s.push('\n');
    for c in campaigns {
        for x in &c.cmp.conditions {
            let f = c
                .fitted
                .as_ref()
                .and_then(|(_, f)| f.by_index(x.condition.index));
            let row = [
                csv_field(&c.input.label),
                csv_field(&c.input.source),
                x.condition.index.to_string(),
                num(x.condition.speed_rpm, 3),
                num(x.condition.torque_nm, 3),
                num(x.offset_deg, 3),
                x.offset_assumed.to_string(),
                num(x.speed_in_rpm, 4),
                num(x.torque_out_nm, 5),
                num(x.efficiency_measured * 100.0, 4),
                num(x.efficiency_model * 100.0, 4),
                num(x.delta_points, 4),
                num(x.delta_relative_percent, 4),
                num(x.expanded_uncertainty_points, 4),
                num(x.delta_over_u, 3),
                x.verdict.as_str().to_string(),
                x.runs_valid.to_string(),
                x.runs_total.to_string(),
                x.calibration_extrapolated.to_string(),
                csv_field(&c.cmp.model),
                c.cmp.preset.map_or(String::new(), |p| p.to_string()),
                num(c.cmp.damping_ns_per_m, 3),
                f.map_or(String::new(), |f| num(f.efficiency_model * 100.0, 4)),
                f.map_or(String::new(), |f| num(f.delta_points, 4)),
            ];
            s.push_str(&row.join(","));
            s.push('\n');
        }
    }
    s
}
