//! Charts drawn with plotters' SVG backend: lines, points with error bars,
//! shaded ranges and legends, made reproducible (no fonts fetched, stable
//! ids) so the same data give the same bytes.

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::model::compare::fmt_num;
use crate::report::error::ReportError;

pub(super) const W: u32 = 900;
pub(super) const H: u32 = 440;
pub(super) const LEGEND_W: u32 = 290;

/// Okabe–Ito: distinguishable with the common colour-vision deficiencies.
pub(super) const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];
pub(super) const GREY: RGBColor = RGBColor(110, 110, 110);

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Marker {
    Circle,
    Triangle,
    Square,
    Cross,
}

pub(super) const MARKERS: [Marker; 4] = [
    Marker::Circle,
    Marker::Triangle,
    Marker::Square,
    Marker::Cross,
];

pub(super) struct Line {
    pub(super) pts: Vec<(f64, f64)>,
    pub(super) color: RGBColor,
    pub(super) dash: Dash,
    pub(super) width: u32,
}

/// Markers with vertical bars: (x, y, low, high).
pub(super) struct Markers {
    pub(super) pts: Vec<(f64, f64, f64, f64)>,
    pub(super) color: RGBColor,
    pub(super) marker: Marker,
}

pub(super) struct Shade {
    pub(super) x0: f64,
    pub(super) x1: f64,
    pub(super) color: RGBColor,
    pub(super) alpha: f64,
    pub(super) label: Option<String>,
}

pub(super) enum Sample {
    Line(RGBColor, Dash),
    Marker(RGBColor, Marker),
    Shade(RGBColor, f64),
}

pub(super) struct Chart {
    pub(super) id: String,
    pub(super) title: String,
    pub(super) x_desc: String,
    pub(super) y_desc: String,
    pub(super) y_decimals: usize,
    pub(super) shades: Vec<Shade>,
    pub(super) zero_line: bool,
    pub(super) lines: Vec<Line>,
    pub(super) points: Vec<Markers>,
    pub(super) legend: Vec<(Sample, String)>,
    pub(super) dodge: bool,
}

impl Chart {
    pub(super) fn new(
        id: String,
        title: String,
        x_desc: &str,
        y_desc: &str,
        y_decimals: usize,
    ) -> Chart {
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

impl Plot {
    /// A drawn chart with the caption that explains it.
    pub(super) fn of(
        chart: &Chart,
        caption: String,
        section: &'static str,
    ) -> Result<Plot, ReportError> {
        Ok(Plot {
            id: chart.id.clone(),
            title: chart.title.clone(),
            caption,
            svg: render(chart)?,
            section,
        })
    }
}

pub(super) fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

pub(super) fn padded((lo, hi): (f64, f64), frac: f64, min_width: f64) -> (f64, f64) {
    let w = (hi - lo).max(min_width);
    let mid = 0.5 * (lo + hi);
    (mid - w * (0.5 + frac), mid + w * (0.5 + frac))
}

pub(super) fn render(chart: &Chart) -> Result<String, ReportError> {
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

pub(super) type Cart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

pub(super) fn draw_marker(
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

pub(super) fn draw_backend_marker(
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
pub(super) fn tag_svg(svg: &str, id: &str, title: &str) -> String {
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

pub(super) fn esc(s: &str) -> String {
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
