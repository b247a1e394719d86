//! Prediction grids for `chainrig model`: axis specs such as `40:80:10` or
//! `0,1,2,3`, the grid evaluated through any [`EfficiencyModel`], and its
//! CSV, JSON and table forms. Pure: strings in, strings out.

use std::fmt::Write as _;

use serde::Serialize;

use crate::model::{EfficiencyModel, ModelError, OperatingPoint, Prediction};

/// An axis spec that does not parse, or gives no point.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{option}: '{spec}': {message}")]
pub struct GridError {
    /// The command-line option (or config key) the spec came from.
    pub option: String,
    /// The spec as given.
    pub spec: String,
    /// What is wrong with it.
    pub message: String,
}

/// Parse an axis: a comma list (`5,6,7`), an inclusive range with step
/// (`40:80:10`), or a mix (`0,0.5:2:0.5`). An empty result is an error:
/// a grid without points is always a mistake.
pub fn parse_axis(spec: &str, option: &str) -> Result<Vec<f64>, GridError> {
    let err = |message: String| GridError {
        option: option.into(),
        spec: spec.into(),
        message,
    };
    let num = |s: &str| -> Result<f64, GridError> {
        match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(err(format!("'{}' is not a finite number", s.trim()))),
        }
    };
    let mut out = Vec::new();
    for part in spec.split(',') {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let fields: Vec<&str> = part.split(':').collect();
        match fields.as_slice() {
            [v] => out.push(num(v)?),
            [a, b, s] => {
                let (start, stop, step) = (num(a)?, num(b)?, num(s)?);
                if step.is_nan() || step <= 0.0 {
                    return Err(err(format!("step {step} in '{part}' must be > 0")));
                }
                if start > stop {
                    return Err(err(format!(
                        "'{part}' is empty: start {start} is above stop {stop}"
                    )));
                }
                let n = ((stop - start) / step + 1e-9).floor() as usize;
                if n > 10_000 {
                    return Err(err(format!("'{part}' has {} points, at most 10001", n + 1)));
                }
                // Multiply rather than accumulate so 0.1 steps do not drift.
                out.extend((0..=n).map(|i| start + i as f64 * step));
            }
            _ => {
                return Err(err(format!(
                    "'{part}' is neither a number nor start:stop:step"
                )));
            }
        }
    }
    if out.is_empty() {
        return Err(err(
            "empty grid, expected numbers (5,6,7) or a range (40:80:10)".into(),
        ));
    }
    Ok(out)
}

/// The grid's axes. Torques are output torques, or input torques when the
/// model takes its tension from the input side.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridSpec {
    /// Input sprocket speeds, rpm.
    pub speeds_rpm: Vec<f64>,
    /// Torques, N·m: output, or input when `torque_is_input`.
    pub torques_nm: Vec<f64>,
    /// Lateral offsets, degrees.
    pub offsets_deg: Vec<f64>,
    /// Span damping coefficients D_chain, N·s/m.
    pub dampings_ns_per_m: Vec<f64>,
    /// The torques are input torques (the model takes its tension from the input side).
    pub torque_is_input: bool,
}

impl GridSpec {
    /// The paper's grid: 40–80 rpm step 10, 5–9 N·m step 1, 0–3°, D = 40/60/80.
    pub fn paper() -> GridSpec {
        GridSpec {
            speeds_rpm: vec![40.0, 50.0, 60.0, 70.0, 80.0],
            torques_nm: vec![5.0, 6.0, 7.0, 8.0, 9.0],
            offsets_deg: vec![0.0, 1.0, 2.0, 3.0],
            dampings_ns_per_m: vec![40.0, 60.0, 80.0],
            torque_is_input: false,
        }
    }
}

/// One grid point and the model's prediction there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridRow {
    /// The operating point.
    pub point: OperatingPoint,
    /// What the model predicts there.
    pub prediction: Prediction,
}

/// Evaluate a model over the grid, damping outermost so a CSV reads as the
/// paper's figures do (one block per D).
pub fn evaluate(model: &dyn EfficiencyModel, spec: &GridSpec) -> Result<Vec<GridRow>, ModelError> {
    let mut rows = Vec::new();
    for &d in &spec.dampings_ns_per_m {
        for &offset in &spec.offsets_deg {
            for &torque in &spec.torques_nm {
                for &speed in &spec.speeds_rpm {
                    let point = if spec.torque_is_input {
                        OperatingPoint::new(speed, f64::NAN, offset, d).with_torque_in(torque)
                    } else {
                        OperatingPoint::new(speed, torque, offset, d)
                    };
                    let prediction = model.predict(&point)?;
                    rows.push(GridRow { point, prediction });
                }
            }
        }
    }
    Ok(rows)
}

const COLUMNS: [&str; 22] = [
    "model",
    "preset",
    "speed_in_rpm",
    "torque_in_nm",
    "torque_out_nm",
    "offset_deg",
    "damping_ns_per_m",
    "efficiency_pct",
    "extrapolated",
    "offset_formula",
    "tension_n",
    "tooth_force_n",
    "w_pin_j",
    "w_bush_j",
    "damping_force_n",
    "loss_pin_w",
    "loss_bush_w",
    "loss_damping_w",
    "loss_total_w",
    "loss_pin_share",
    "loss_bush_share",
    "loss_damping_share",
];

fn g(x: f64) -> String {
    if x.is_finite() {
        // Shortest representation that round-trips: stable and exact.
        format!("{x}")
    } else {
        String::new()
    }
}

/// The grid as CSV: one row per point, the loss split in columns (empty for models without one).
pub fn to_csv(rows: &[GridRow]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(COLUMNS).expect("writing to memory");
    for r in rows {
        let p = &r.prediction;
        let b = p.breakdown.as_ref();
        let bf = |f: fn(&crate::model::LossBreakdown) -> f64| b.map_or(String::new(), |b| g(f(b)));
        let cells = [
            p.model.clone(),
            p.preset.map_or(String::new(), |x| x.to_string()),
            g(r.point.speed_in_rpm),
            b.map_or(r.point.torque_in_nm.map_or(String::new(), g), |b| {
                g(b.torque_in_nm)
            }),
            g(p.torque_out_nm),
            g(r.point.offset_deg),
            g(r.point.damping_ns_per_m),
            g(p.efficiency * 100.0),
            p.extrapolated.to_string(),
            b.map_or(String::new(), |b| b.offset_formula.as_str().to_string()),
            bf(|b| b.tension_n),
            bf(|b| b.tooth_force_n),
            bf(|b| b.w_pin_j),
            bf(|b| b.w_bush_j),
            bf(|b| b.damping_force_n),
            bf(|b| b.loss_pin_w),
            bf(|b| b.loss_bush_w),
            bf(|b| b.loss_damping_w),
            bf(|b| b.loss_total_w),
            bf(|b| b.loss_pin_share),
            bf(|b| b.loss_bush_share),
            bf(|b| b.loss_damping_share),
        ];
        w.write_record(&cells).expect("writing to memory");
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("the cells are UTF-8")
}

/// The grid and its predictions as pretty JSON with a final newline.
pub fn to_json(spec: &GridSpec, rows: &[GridRow]) -> String {
    #[derive(Serialize)]
    struct Out<'a> {
        grid: &'a GridSpec,
        predictions: Vec<serde_json::Value>,
    }
    let predictions = rows
        .iter()
        .map(|r| {
            let mut v = serde_json::to_value(&r.prediction).expect("predictions serialise");
            let obj = v.as_object_mut().expect("a prediction is an object");
            obj.insert("speed_in_rpm".into(), r.point.speed_in_rpm.into());
            obj.insert("offset_deg".into(), r.point.offset_deg.into());
            obj.insert("damping_ns_per_m".into(), r.point.damping_ns_per_m.into());
            v
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&Out {
        grid: spec,
        predictions,
    })
    .expect("grid serialises");
    s.push('\n');
    s
}

/// A terminal table: one line per point with η and the loss split.
pub fn to_table(rows: &[GridRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>7} {:>7} {:>7} {:>5} {:>6} {:>8}  {:>6} {:>6} {:>6}",
        "rpm", "T_out", "T_in", "off°", "D", "η %", "pin%", "bush%", "damp%"
    );
    for r in rows {
        let p = &r.prediction;
        let (t_in, shares) = match &p.breakdown {
            Some(b) => (
                format!("{:.3}", b.torque_in_nm),
                format!(
                    "{:>6.1} {:>6.1} {:>6.1}",
                    b.loss_pin_share * 100.0,
                    b.loss_bush_share * 100.0,
                    b.loss_damping_share * 100.0
                ),
            ),
            None => ("-".into(), format!("{:>6} {:>6} {:>6}", "-", "-", "-")),
        };
        let _ = writeln!(
            s,
            "{:>7.1} {:>7.3} {:>7} {:>5} {:>6} {:>8.3}{} {}",
            r.point.speed_in_rpm,
            p.torque_out_nm,
            t_in,
            crate::model::compare::fmt_num(r.point.offset_deg),
            crate::model::compare::fmt_num(r.point.damping_ns_per_m),
            p.efficiency * 100.0,
            if p.extrapolated { "*" } else { " " },
            shares
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ChainGeometry, ModelOptions, TensionFrom};
    use crate::model::ZhangTak;

    #[test]
    fn axes_parse_lists_ranges_and_mixes() {
        assert_eq!(
            parse_axis("40:80:10", "--speeds").unwrap(),
            [40.0, 50.0, 60.0, 70.0, 80.0]
        );
        assert_eq!(
            parse_axis("0, 1,2 ,3", "--offsets").unwrap(),
            [0.0, 1.0, 2.0, 3.0]
        );
        assert_eq!(
            parse_axis("0,0.1:0.3:0.1", "--x").unwrap(),
            [0.0, 0.1, 0.2, 0.30000000000000004]
        );
        assert_eq!(parse_axis("5:5:1", "--torques").unwrap(), [5.0]);
    }

    #[test]
    fn bad_axes_name_the_option_and_say_what_was_expected() {
        let e = |s: &str| parse_axis(s, "--speeds").unwrap_err().to_string();
        assert_eq!(
            e(""),
            "--speeds: '': empty grid, expected numbers (5,6,7) or a range (40:80:10)"
        );
        assert_eq!(
            e(" , "),
            "--speeds: ' , ': empty grid, expected numbers (5,6,7) or a range (40:80:10)"
        );
        assert_eq!(
            e("80:40:10"),
            "--speeds: '80:40:10': '80:40:10' is empty: start 80 is above stop 40"
        );
        assert_eq!(
            e("40:80:0"),
            "--speeds: '40:80:0': step 0 in '40:80:0' must be > 0"
        );
        assert_eq!(
            e("40,fast"),
            "--speeds: '40,fast': 'fast' is not a finite number"
        );
        assert_eq!(
            e("40:80"),
            "--speeds: '40:80': '40:80' is neither a number nor start:stop:step"
        );
        assert!(e("0:1e9:1").contains("at most 10001"));
    }

    #[test]
    fn paper_grid_has_every_point_once_and_agrees_with_the_model() {
        let model = ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap();
        let rows = evaluate(&model, &GridSpec::paper()).unwrap();
        assert_eq!(rows.len(), 5 * 5 * 4 * 3);
        let csv = to_csv(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 301);
        assert_eq!(lines[0].split(',').count(), COLUMNS.len());
        // The worked example's row: 60 rpm, 7 N·m, 0°, D = 60 → 91.76 %.
        let i = rows
            .iter()
            .position(|r| {
                r.point.speed_in_rpm == 60.0
                    && r.point.torque_out_nm == 7.0
                    && r.point.offset_deg == 0.0
                    && r.point.damping_ns_per_m == 60.0
            })
            .unwrap();
        let row = &rows[i];
        let cells: Vec<&str> = lines[i + 1].split(',').collect();
        assert_eq!(
            [cells[2], cells[4], cells[5], cells[6]],
            ["60", "7", "0", "60"]
        );
        assert_eq!(format!("{:.2}", cells[7].parse::<f64>().unwrap()), "91.76");
        assert_eq!(cells[9], "eq12");
        assert_eq!(format!("{:.2}", row.prediction.efficiency * 100.0), "91.76");
        let json: serde_json::Value =
            serde_json::from_str(&to_json(&GridSpec::paper(), &rows)).unwrap();
        assert_eq!(json["predictions"].as_array().unwrap().len(), 300);
        assert_eq!(json["predictions"][0]["preset"], "zhang-tak-2020");
        assert_eq!(json["predictions"][0]["damping_ns_per_m"], 40.0);
        assert!(json["predictions"][0]["loss_pin_share"].is_number());
        assert_eq!(json["grid"]["offsets_deg"][3], 3.0);
        let table = to_table(&rows[..2]);
        assert_eq!(table.lines().count(), 3);
    }

    #[test]
    fn input_torque_grids_use_torque_in() {
        let model = ZhangTak::new(
            ChainGeometry::table1(),
            ModelOptions {
                tension_from: TensionFrom::Input,
                ..ModelOptions::default()
            },
        )
        .unwrap();
        let spec = GridSpec {
            speeds_rpm: vec![60.0],
            torques_nm: vec![7.0],
            offsets_deg: vec![0.0],
            dampings_ns_per_m: vec![60.0],
            torque_is_input: true,
        };
        let rows = evaluate(&model, &spec).unwrap();
        let b = rows[0].prediction.breakdown.as_ref().unwrap();
        assert_eq!(b.torque_in_nm, 7.0);
        assert!(rows[0].prediction.torque_out_nm < 7.0);
        let csv = to_csv(&rows);
        assert!(csv.lines().nth(1).unwrap().contains(",7,"), "{csv}");
    }

    #[test]
    fn csv_cells_with_separators_quotes_or_line_breaks_are_quoted() {
        let map = crate::model::EfficiencyMap::from_csv_str(
            "speed_rpm,torque_nm,efficiency_percent\n40,5,90\n40,9,92\n80,5,87\n80,9,90\n",
            "vendor, \"rev\r\nB\".csv",
        )
        .unwrap();
        let rows = evaluate(
            &map,
            &GridSpec {
                speeds_rpm: vec![60.0],
                torques_nm: vec![7.0],
                offsets_deg: vec![0.0],
                dampings_ns_per_m: vec![60.0],
                torque_is_input: false,
            },
        )
        .unwrap();
        let text = to_csv(&rows);
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let row = r.records().next().unwrap().unwrap();
        assert_eq!(&row[0], "efficiency-map:vendor, \"rev\r\nB\".csv");
        assert_eq!(row.len(), COLUMNS.len());
        assert!(
            text.contains("\"efficiency-map:vendor, \"\"rev\r\nB\"\".csv\""),
            "{text}"
        );
    }
}
