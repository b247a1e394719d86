//! A bearing-loss calibration from the runs of a chain-off sweep (one point
//! per hold), or from measured points in CSV for a shaft the rig cannot
//! spin. Pure: a campaign report or CSV text in, a calibration out;
//! `io::calibration` replays the recording that feeds it.

use crate::config::{BEARINGS_FORMAT, BearingCalibration, read_csv_table};
use crate::core::analyse::{Flag, RunResult};
use crate::core::campaign::CampaignReport;
use crate::math::bearing_fit::{BearingFit, FitForm};
use crate::math::dates::utc_date;

/// Why a bearing calibration could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// The sweep recording (or `--csv`) does not give what a fit needs.
    #[error("{file}: {message}")]
    Input {
        /// The recording's file name, or `--csv`.
        file: String,
        /// What is missing, and how to give it.
        message: String,
    },
    /// A points CSV that cannot be read.
    #[error("{file}:{line}: {message}; expected `speed_rpm,drag_nm[,sd_nm]`")]
    Csv {
        /// The CSV file's name.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The fit failed, or its drag falls with speed.
    #[error("{shaft} shaft: {message}")]
    Fit {
        /// `input` or `output`.
        shaft: &'static str,
        /// Why.
        message: String,
    },
}

/// (speed rpm, drag N·m, weight) as the fit takes them.
pub type DragPoints = Vec<(f64, f64, f64)>;

/// Measured points from CSV: `speed_rpm,drag_nm` with an optional `sd_nm`
/// column (weights 1/sd²). A header line is required.
pub fn read_points_csv(text: &str, file: &str) -> Result<DragPoints, CalibrateError> {
    let err = |line: usize, message: String| CalibrateError::Csv {
        file: file.to_string(),
        line,
        message,
    };
    let table = read_csv_table(text)
        .map_err(|e| err(e.line, e.message))?
        .ok_or_else(|| err(1, "empty file".into()))?;
    let (Some(si), Some(di)) = (table.column("speed_rpm"), table.column("drag_nm")) else {
        return Err(err(
            table.header_line,
            format!(
                "header `{}` lacks speed_rpm or drag_nm",
                table.header.join(",")
            ),
        ));
    };
    let sd = table.column("sd_nm");
    let mut points = Vec::new();
    for (line, f) in &table.rows {
        let num = |j: usize, name: &str| -> Result<f64, CalibrateError> {
            let v = f
                .get(j)
                .ok_or_else(|| err(*line, format!("no {name} column")))?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(*line, format!("{name} `{v}` is not a number")))
        };
        let w = match sd {
            Some(j) => {
                let s = num(j, "sd_nm")?;
                if s <= 0.0 {
                    return Err(err(*line, format!("sd_nm {s} must be positive")));
                }
                1.0 / (s * s)
            }
            None => 1.0,
        };
        points.push((num(si, "speed_rpm")?, num(di, "drag_nm")?, w));
    }
    Ok(points)
}

/// One point per hold of the sweep: the run's mean speed and its mean
/// measured (tared) torque, which with the chain off is the bearings' drag.
/// Runs with a sensor problem are left out; the speed-ratio and band flags
/// are expected with the chain off and ignored.
pub fn points_from_runs(runs: &[RunResult], output: bool) -> (DragPoints, usize) {
    let bad = |f: &Flag| {
        matches!(
            f,
            Flag::SensorFault
                | Flag::Overload
                | Flag::LostFrames
                | Flag::Stale
                | Flag::TooShort
                | Flag::Aborted
        )
    };
    let mut skipped = 0;
    let mut points = Vec::new();
    for r in runs {
        if r.flags.iter().any(bad) || !r.torque_in_meas_nm.is_finite() {
            skipped += 1;
            continue;
        }
        points.push(if output {
            // The output transducer reads the brake side: drag shows as negative torque.
            (r.speed_out_rpm, -r.torque_out_meas_nm, 1.0)
        } else {
            (r.speed_in_rpm, r.torque_in_meas_nm, 1.0)
        });
    }
    (points, skipped)
}

fn fit(
    shaft: &'static str,
    points: &DragPoints,
    form: FitForm,
    order: usize,
) -> Result<BearingFit, CalibrateError> {
    let f = BearingFit::fit(points, form, order)
        .map_err(|message| CalibrateError::Fit { shaft, message })?;
    // Drag that falls as speed rises is not a bearing loss: a wrong shaft,
    // sign or unit. Refuse rather than correct efficiency with it.
    if f.coefficients[1] < 0.0 {
        return Err(CalibrateError::Fit {
            shaft,
            message: format!(
                "drag falls with speed (slope {:.3e} N·m per rad/s); expected it to rise — check the shaft, sign and unit",
                f.coefficients[1]
            ),
        });
    }
    Ok(f)
}

/// How `chainrig calibrate` fits the drag, and the points it takes from CSV.
pub struct CalibrateOptions {
    /// The drag law's form.
    pub form: FitForm,
    /// Polynomial order (1 or 2); the Coulomb–viscous form has two terms whatever it says.
    pub order: usize,
    /// Points for a shaft the rig cannot spin, or to replace the recording's.
    pub input_csv: Option<(String, DragPoints)>,
    /// Points for the output shaft: (CSV file name, points).
    pub output_csv: Option<(String, DragPoints)>,
}

/// A calibration from the replayed runs of a chain-off sweep recording
/// named `file` (its SHA-256 given), with CSV points for the shafts it did
/// not spin.
pub fn from_report(
    report: &CampaignReport,
    file: &str,
    source_sha256: String,
    opts: &CalibrateOptions,
) -> Result<BearingCalibration, CalibrateError> {
    let file = file.to_string();
    // The rig the config names, not the config's file name: the daemon's
    // config may be called anything.
    let rig = report.summary.rig.clone().unwrap_or_default();
    let still = 1.0;
    // The sweep's holds command no brake torque; a test plan's runs do.
    let holds: Vec<RunResult> = report
        .runs
        .iter()
        .filter(|r| r.condition.torque_nm == 0.0)
        .cloned()
        .collect();
    let needs_recording = opts.input_csv.is_none() || opts.output_csv.is_none();
    if needs_recording && report.runs.is_empty() {
        return Err(CalibrateError::Input {
            file,
            message: "this recording has no runs: a calibration needs the chain-off sweep's \
                      holds, bounded by run events as `chainrig daemon` (the calibration plan) \
                      and `chainrig simulate --calibration-sweep` record them; a log imported \
                      from another tool has none. Give the drag points with --input-csv and \
                      --output-csv instead"
                .into(),
        });
    }
    if needs_recording && holds.is_empty() {
        let torques: Vec<String> = {
            let mut t: Vec<f64> = report.runs.iter().map(|r| r.condition.torque_nm).collect();
            t.sort_by(f64::total_cmp);
            t.dedup();
            t.iter().take(4).map(|t| format!("{t} N·m")).collect()
        };
        return Err(CalibrateError::Input {
            file,
            message: format!(
                "this recording has no calibration holds: its {} runs hold a brake torque ({}{}), \
                 so it is a test plan, not the chain-off sweep (whose holds command 0 N·m); \
                 record the sweep with the daemon's calibration plan or \
                 `chainrig simulate --calibration-sweep`",
                report.runs.len(),
                torques.join(", "),
                if torques.len() == 4 { ", …" } else { "" }
            ),
        });
    }
    let pick = |output: bool,
                csv: &Option<(String, DragPoints)>|
     -> Result<(DragPoints, String), CalibrateError> {
        if let Some((name, pts)) = csv {
            return Ok((pts.clone(), name.clone()));
        }
        let (pts, _) = points_from_runs(&holds, output);
        let turned = pts.iter().filter(|p| p.0.abs() > still).count();
        if turned < 3 {
            return Err(CalibrateError::Input {
                file: file.clone(),
                message: format!(
                    "the {} shaft turned in only {turned} of the sweep's {} holds, and a fit needs at least 3 (with the chain off it stands still): give its points with --{}-csv",
                    if output { "output" } else { "input" },
                    pts.len(),
                    if output { "output" } else { "input" }
                ),
            });
        }
        Ok((pts, file.clone()))
    };
    let (pin, src_in) = pick(false, &opts.input_csv)?;
    let (pout, src_out) = pick(true, &opts.output_csv)?;
    let origin = report.summary.origin_ns.unwrap_or(0);
    let mut input = fit("input", &pin, opts.form, opts.order)?;
    // Every point of the sweep was measured against one zero: its
    // uncertainty shifts them all alike, so it belongs to c0, not to the scatter.
    if opts.input_csv.is_none()
        && let Some(u) = report
            .summary
            .tare
            .map(|t| t.u_torque_in_zero_nm)
            .filter(|u| u.is_finite())
    {
        input.covariance[0][0] += u * u;
    }
    Ok(BearingCalibration {
        format: BEARINGS_FORMAT.to_string(),
        rig,
        date: utc_date(origin),
        source: if src_in == src_out {
            src_in
        } else {
            format!("input: {src_in}; output: {src_out}")
        },
        source_sha256,
        input,
        output: fit("output", &pout, opts.form, opts.order)?,
    })
}

/// A calibration from CSV points alone.
pub fn from_csv(
    rig: &str,
    date: &str,
    opts: &CalibrateOptions,
) -> Result<BearingCalibration, CalibrateError> {
    let need = |c: &Option<(String, DragPoints)>, shaft: &str| {
        c.clone().ok_or_else(|| CalibrateError::Input {
            file: "--csv".into(),
            message: format!("no points for the {shaft} shaft: give --{shaft}-csv"),
        })
    };
    let (ni, pi) = need(&opts.input_csv, "input")?;
    let (no, po) = need(&opts.output_csv, "output")?;
    Ok(BearingCalibration {
        format: BEARINGS_FORMAT.to_string(),
        rig: rig.to_string(),
        date: date.to_string(),
        source: format!("input: {ni}; output: {no}"),
        source_sha256: String::new(),
        input: fit("input", &pi, opts.form, opts.order)?,
        output: fit("output", &po, opts.form, opts.order)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_points_and_their_errors() {
        let p = read_points_csv(
            "speed_rpm,drag_nm,sd_nm\n50,0.03,0.001\n100, 0.04 ,0.002\n",
            "o.csv",
        )
        .unwrap();
        assert_eq!(p, vec![(50.0, 0.03, 1e6), (100.0, 0.04, 250_000.0)]);
        let cases = [
            (
                "speed,drag\n1,2\n",
                "o.csv:1: header `speed,drag` lacks speed_rpm or drag_nm",
            ),
            (
                "speed_rpm,drag_nm\n50,abc\n",
                "o.csv:2: drag_nm `abc` is not a number",
            ),
            ("speed_rpm,drag_nm\n50\n", "o.csv:2: no drag_nm column"),
            (
                "speed_rpm,drag_nm,sd_nm\n50,0.1,0\n",
                "o.csv:2: sd_nm 0 must be positive",
            ),
            ("", "o.csv:1: empty file"),
        ];
        for (text, want) in cases {
            let e = read_points_csv(text, "o.csv").unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}");
        }
    }

    #[test]
    fn falling_drag_is_refused_naming_the_shaft() {
        let pts: DragPoints = (0..6)
            .map(|i| (50.0 + 40.0 * i as f64, 0.08 - 0.01 * i as f64, 1.0))
            .collect();
        let e = fit("output", &pts, FitForm::Polynomial, 1)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("output shaft: drag falls with speed"), "{e}");
    }
}
