//! An efficiency map: η interpolated bilinearly from a table in (input
//! speed, output torque), such as a manufacturer publishes.

use crate::config::read_csv_table;
use crate::model::{
    EfficiencyModel, ModelError, OperatingPoint, Prediction, positive_input, validate_damping,
    validate_offset,
};

/// A problem in an efficiency-map CSV, located for the person who has to fix
/// the file.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{source_name}, line {line}, {field}: {message}")]
pub struct MapCsvError {
    /// The map's file name.
    pub source_name: String,
    /// 1-based line in the file.
    pub line: usize,
    /// The column (or `header`) at fault.
    pub field: String,
    /// What is wrong, and what was expected.
    pub message: String,
}

const MAP_COLUMNS: [&str; 3] = ["speed_rpm", "torque_nm", "efficiency_percent"];

/// Efficiency interpolated bilinearly in (input speed, output torque) from a
/// table such as a manufacturer's. It knows nothing of offset or damping, so
/// those parts of the operating point are only checked, not used.
#[derive(Clone, Debug, PartialEq)]
pub struct EfficiencyMap {
    name: String,
    source_name: String,
    speeds_rpm: Vec<f64>,
    torques_nm: Vec<f64>,
    /// Fractions, indexed `[speed_index * torques_nm.len() + torque_index]`.
    efficiency: Vec<f64>,
}

impl EfficiencyMap {
    /// Reads `speed_rpm,torque_nm,efficiency_percent` rows (columns in any
    /// order, extra columns ignored, blank lines and `#` comments skipped)
    /// forming a full rectangular grid in any row order.
    pub fn from_csv_str(text: &str, source_name: &str) -> Result<Self, MapCsvError> {
        let err = |line: usize, field: &str, message: String| MapCsvError {
            source_name: source_name.to_owned(),
            line,
            field: field.to_owned(),
            message,
        };
        let table = read_csv_table(text)
            .map_err(|e| err(e.line, "row", e.message))?
            .ok_or_else(|| err(1, "header", "file is empty, expected a header line".into()))?;
        let header_line = table.header_line;
        let names = &table.header;
        for (i, name) in names.iter().enumerate() {
            if names[..i].contains(name) {
                return Err(err(header_line, name, "column appears twice".into()));
            }
        }
        let mut index = [0usize; 3];
        for (slot, column) in index.iter_mut().zip(MAP_COLUMNS) {
            *slot = table.column(column).ok_or_else(|| {
                err(
                    header_line,
                    column,
                    format!(
                        "missing column (header is '{}', expected {})",
                        names.join(","),
                        MAP_COLUMNS.join(",")
                    ),
                )
            })?;
        }

        // (speed, torque, efficiency fraction, line)
        let mut rows: Vec<(f64, f64, f64, usize)> = Vec::new();
        for (line, cells) in &table.rows {
            let line = *line;
            if cells.len() < names.len() {
                return Err(err(
                    line,
                    &names[cells.len()],
                    format!(
                        "missing value (row has {} fields, header has {})",
                        cells.len(),
                        names.len()
                    ),
                ));
            }
            if cells.len() > names.len() {
                return Err(err(
                    line,
                    "row",
                    format!("row has {} fields, header has {}", cells.len(), names.len()),
                ));
            }
            let mut values = [0.0; 3];
            for ((value, column), &at) in values.iter_mut().zip(MAP_COLUMNS).zip(&index) {
                let cell = &cells[at];
                *value = match cell.parse::<f64>() {
                    Ok(v) if v.is_finite() => v,
                    _ => {
                        return Err(err(
                            line,
                            column,
                            format!("'{cell}' is not a finite number"),
                        ));
                    }
                };
            }
            let [speed, torque, percent] = values;
            if !(percent > 0.0 && percent <= 100.0) {
                return Err(err(
                    line,
                    "efficiency_percent",
                    format!("{percent} is outside (0, 100]"),
                ));
            }
            rows.push((speed, torque, percent / 100.0, line));
        }
        if rows.is_empty() {
            return Err(err(
                header_line,
                "header",
                "no data rows after the header".into(),
            ));
        }

        let axis = |pick: fn(&(f64, f64, f64, usize)) -> f64| {
            let mut v: Vec<f64> = rows.iter().map(pick).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        let speeds_rpm = axis(|r| r.0);
        let torques_nm = axis(|r| r.1);
        let nt = torques_nm.len();
        let mut grid: Vec<Option<(f64, usize)>> = vec![None; speeds_rpm.len() * nt];
        let locate = |axis: &[f64], x: f64| axis.partition_point(|&v| v < x);
        for &(speed, torque, eff, line) in &rows {
            let cell = &mut grid[locate(&speeds_rpm, speed) * nt + locate(&torques_nm, torque)];
            if let Some((_, first)) = cell {
                return Err(err(
                    line,
                    "torque_nm",
                    format!(
                        "duplicate point speed_rpm = {speed}, torque_nm = {torque} (first on line {first})"
                    ),
                ));
            }
            *cell = Some((eff, line));
        }
        let mut efficiency = Vec::with_capacity(grid.len());
        for (i, cell) in grid.iter().enumerate() {
            match cell {
                Some((eff, _)) => efficiency.push(*eff),
                None => {
                    let speed = speeds_rpm[i / nt];
                    let torque = torques_nm[i % nt];
                    // Point at the first row of the incomplete speed: that is
                    // where a missing row most likely belongs.
                    let line = rows
                        .iter()
                        .filter(|r| r.0 == speed)
                        .map(|r| r.3)
                        .min()
                        .unwrap_or(header_line);
                    return Err(err(
                        line,
                        "torque_nm",
                        format!(
                            "grid is not rectangular: speed_rpm = {speed} has no row for torque_nm = {torque}"
                        ),
                    ));
                }
            }
        }
        Ok(EfficiencyMap {
            name: format!("efficiency-map:{source_name}"),
            source_name: source_name.to_owned(),
            speeds_rpm,
            torques_nm,
            efficiency,
        })
    }

    /// The map's file name.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// The speed axis, rpm, ascending.
    pub fn speeds_rpm(&self) -> &[f64] {
        &self.speeds_rpm
    }

    /// The output torque axis, N·m, ascending.
    pub fn torques_nm(&self) -> &[f64] {
        &self.torques_nm
    }

    /// Efficiency fraction at a point, and whether it had to be clamped.
    pub fn efficiency_at(&self, speed_rpm: f64, torque_nm: f64) -> (f64, bool) {
        let (s0, s1, ts, clamped_s) = bracket(&self.speeds_rpm, speed_rpm);
        let (t0, t1, tt, clamped_t) = bracket(&self.torques_nm, torque_nm);
        let nt = self.torques_nm.len();
        let at = |s: usize, t: usize| self.efficiency[s * nt + t];
        let low = at(s0, t0) * (1.0 - tt) + at(s0, t1) * tt;
        let high = at(s1, t0) * (1.0 - tt) + at(s1, t1) * tt;
        (low * (1.0 - ts) + high * ts, clamped_s || clamped_t)
    }
}

/// Neighbouring indices and weight of `x` on a sorted axis, clamped to its
/// ends; the flag says a clamp happened.
fn bracket(axis: &[f64], x: f64) -> (usize, usize, f64, bool) {
    let last = axis.len() - 1;
    if x <= axis[0] {
        return (0, 0, 0.0, x < axis[0]);
    }
    if x >= axis[last] {
        return (last, last, 0.0, x > axis[last]);
    }
    let hi = axis.partition_point(|&v| v <= x);
    let lo = hi - 1;
    (lo, hi, (x - axis[lo]) / (axis[hi] - axis[lo]), false)
}

impl EfficiencyModel for EfficiencyMap {
    fn name(&self) -> &str {
        &self.name
    }

    fn predict(&self, op: &OperatingPoint) -> Result<Prediction, ModelError> {
        let speed = positive_input("speed_in_rpm", op.speed_in_rpm)?;
        let torque = positive_input("torque_out_nm", op.torque_out_nm)?;
        validate_offset(op.offset_deg)?;
        validate_damping(op.damping_ns_per_m)?;
        let (efficiency, extrapolated) = self.efficiency_at(speed, torque);
        Ok(Prediction {
            model: self.name.clone(),
            preset: None,
            efficiency,
            extrapolated,
            torque_out_nm: torque,
            breakdown: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAP: &str = "\
# vendor table, rows deliberately shuffled
torque_nm, speed_rpm, efficiency_percent, note
9, 80, 90.0, a
5, 40, 90.0, b
9, 40, 94.0, c
5, 80, 86.0, d
5, 60, 88.0, e
9, 60, 93.0, f
";

    #[test]
    fn map_interpolates_bilinearly_and_clamps() {
        let map = EfficiencyMap::from_csv_str(MAP, "vendor.csv").unwrap();
        assert_eq!(map.speeds_rpm(), [40.0, 60.0, 80.0]);
        assert_eq!(map.torques_nm(), [5.0, 9.0]);
        assert_eq!(map.source_name(), "vendor.csv");

        // (70 rpm, 6 N·m): halfway between 60 and 80, a quarter from 5 to 9.
        // At 60: 88 + 0.25·(93 − 88) = 89.25; at 80: 86 + 0.25·(90 − 86) = 87;
        // halfway: 88.125 %.
        let p = map
            .predict(&OperatingPoint::new(70.0, 6.0, 2.0, 60.0))
            .unwrap();
        assert!((p.efficiency - 0.88125).abs() < 1e-12, "{}", p.efficiency);
        assert!(!p.extrapolated);
        assert_eq!(p.preset, None);
        assert!(p.breakdown.is_none());
        assert_eq!(p.model, "efficiency-map:vendor.csv");

        // Grid nodes and edges are inside, not extrapolated.
        assert_eq!(map.efficiency_at(60.0, 9.0), (0.93, false));
        assert_eq!(map.efficiency_at(80.0, 5.0), (0.86, false));

        // Outside: clamp to the edge and say so.
        let (e, x) = map.efficiency_at(100.0, 7.0);
        assert!((e - 0.88).abs() < 1e-12 && x);
        let (e, x) = map.efficiency_at(40.0, 12.0);
        assert!((e - 0.94).abs() < 1e-12 && x);
        let p = map
            .predict(&OperatingPoint::new(20.0, 1.0, 0.0, 60.0))
            .unwrap();
        assert!((p.efficiency - 0.90).abs() < 1e-12 && p.extrapolated);

        let e = map
            .predict(&OperatingPoint::new(60.0, -1.0, 0.0, 60.0))
            .unwrap_err();
        assert!(e.to_string().contains("torque_out_nm = -1"), "{e}");
    }

    fn map_error(text: &str) -> String {
        EfficiencyMap::from_csv_str(text, "bad.csv")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn map_csv_errors_name_source_line_and_field() {
        assert_eq!(
            map_error("speed_rpm,torque_nm,eff\n40,5,90\n"),
            "bad.csv, line 1, efficiency_percent: missing column \
             (header is 'speed_rpm,torque_nm,eff', expected speed_rpm,torque_nm,efficiency_percent)"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n40,5,90\n40,9,92\n80,5,87\n"),
            "bad.csv, line 4, torque_nm: grid is not rectangular: \
             speed_rpm = 80 has no row for torque_nm = 9"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n40,5,90\n\n40,9,9O\n"),
            "bad.csv, line 4, efficiency_percent: '9O' is not a finite number"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n40,5\n"),
            "bad.csv, line 2, efficiency_percent: missing value (row has 2 fields, header has 3)"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n40,5,90\n40,5,91\n"),
            "bad.csv, line 3, torque_nm: duplicate point speed_rpm = 40, torque_nm = 5 (first on line 2)"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n40,5,120\n"),
            "bad.csv, line 2, efficiency_percent: 120 is outside (0, 100]"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\nNaN,5,90\n"),
            "bad.csv, line 2, speed_rpm: 'NaN' is not a finite number"
        );
        assert_eq!(
            map_error("speed_rpm,torque_nm,efficiency_percent\n"),
            "bad.csv, line 1, header: no data rows after the header"
        );
        assert_eq!(
            map_error(""),
            "bad.csv, line 1, header: file is empty, expected a header line"
        );
    }

    #[test]
    fn map_with_a_single_speed_is_constant_along_speed() {
        let map = EfficiencyMap::from_csv_str(
            "speed_rpm,torque_nm,efficiency_percent\r\n50,5,90\r\n50,9,94\r\n",
            "one-speed.csv",
        )
        .unwrap();
        let (e, x) = map.efficiency_at(50.0, 7.0);
        assert!((e - 0.92).abs() < 1e-12 && !x);
        let (e, x) = map.efficiency_at(60.0, 7.0);
        assert!((e - 0.92).abs() < 1e-12 && x);
    }
}
