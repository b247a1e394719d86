//! What a campaign produced, written the same way by replay and the daemon:
//! `results.json`, `runs.csv`, `conditions.csv`, `series.csv` and the table.
//! Nothing here depends on the machine or the moment (no wall-clock time,
//! no absolute paths), so the same input gives the same bytes.

use std::fmt::Write as _;
use std::path::Path;

use crate::core::analyse::{Flag, RunResult, SeriesMaker};
use crate::core::campaign::CampaignReport;

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.4}", x * 100.0)
    } else {
        String::new()
    }
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        String::new()
    }
}

fn offset(o: Option<f64>) -> String {
    o.map_or(String::new(), |o| format!("{o}"))
}

fn flags(f: &[Flag]) -> String {
    f.iter().map(|f| f.as_str()).collect::<Vec<_>>().join(";")
}

/// Why a results file could not be written; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Creating or flushing the file failed.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// The CSV writer failed.
    #[error("{file}: {source}")]
    Csv {
        /// The file.
        file: String,
        /// The `csv` crate's error.
        #[source]
        source: csv::Error,
    },
}

/// Write results.json, runs.csv, conditions.csv and series.csv into `dir`.
pub fn write_dir(report: &CampaignReport, dir: &Path) -> Result<(), WriteError> {
    write_dir_without_series(report, dir)?;
    let mut series = SeriesWriter::create(&dir.join("series.csv"))?;
    for r in &report.runs {
        series.write_run(r)?;
    }
    series.finish()
}

/// [`write_dir`] for a replay that streamed series.csv already (see
/// [`SeriesWriter`]): results.json, runs.csv and conditions.csv.
pub fn write_dir_without_series(report: &CampaignReport, dir: &Path) -> Result<(), WriteError> {
    let io = |file: &Path| {
        let file = file.display().to_string();
        move |source| WriteError::Io { file, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let p = dir.join("results.json");
    std::fs::write(&p, report.to_json()).map_err(io(&p))?;
    write_csv(report, &dir.join("runs.csv"), runs_rows)?;
    write_csv(report, &dir.join("conditions.csv"), condition_rows)
}

fn write_csv(
    report: &CampaignReport,
    path: &Path,
    rows: fn(&CampaignReport) -> Vec<Vec<String>>,
) -> Result<(), WriteError> {
    let file = path.display().to_string();
    let csv_err = |source| WriteError::Csv {
        file: file.clone(),
        source,
    };
    let mut w = csv::Writer::from_path(path).map_err(csv_err)?;
    for row in rows(report) {
        w.write_record(&row).map_err(csv_err)?;
    }
    w.flush().map_err(|source| WriteError::Io {
        file: file.clone(),
        source,
    })
}

fn runs_rows(r: &CampaignReport) -> Vec<Vec<String>> {
    let mut rows = vec![
        [
            "condition",
            "repeat",
            "speed_nominal_rpm",
            "torque_nominal_nm",
            "offset_deg",
            "segmentation",
            "t_start_s",
            "t_end_s",
            "window_s",
            "revolutions",
            "efficiency_pct",
            "efficiency_uncorrected_pct",
            "efficiency_mean_of_ratios_pct",
            "speed_in_rpm",
            "speed_out_rpm",
            "torque_in_nm",
            "torque_out_nm",
            "power_in_w",
            "power_out_w",
            "u_transducer_pct",
            "u_bearing_pct",
            "lost_frames",
            "valid",
            "flags",
        ]
        .map(String::from)
        .to_vec(),
    ];
    for x in &r.runs {
        rows.push(vec![
            x.condition.index.to_string(),
            x.repeat.to_string(),
            num(x.condition.speed_rpm, 3),
            num(x.condition.torque_nm, 3),
            offset(x.condition.offset_deg),
            format!("{:?}", x.segmentation).to_lowercase(),
            num(x.t_start_s, 6),
            num(x.t_end_s, 6),
            num(x.window_s, 6),
            x.revolutions.to_string(),
            pct(x.efficiency),
            pct(x.efficiency_uncorrected),
            pct(x.efficiency_mean_of_ratios),
            num(x.speed_in_rpm, 4),
            num(x.speed_out_rpm, 4),
            num(x.torque_in_nm, 5),
            num(x.torque_out_nm, 5),
            num(x.power_in_w, 4),
            num(x.power_out_w, 4),
            pct(x.u_transducer),
            pct(x.u_bearing),
            x.lost_frames.to_string(),
            x.valid.to_string(),
            flags(&x.flags),
        ]);
    }
    rows
}

fn condition_rows(r: &CampaignReport) -> Vec<Vec<String>> {
    let mut rows = vec![
        [
            "condition",
            "speed_nominal_rpm",
            "torque_nominal_nm",
            "offset_deg",
            "speed_in_rpm",
            "torque_out_nm",
            "efficiency_mean_pct",
            "efficiency_sd_pct",
            "ci95_low_pct",
            "ci95_high_pct",
            "u_repeatability_pct",
            "u_transducer_pct",
            "u_bearing_pct",
            "u_combined_pct",
            "expanded_uncertainty_pct",
            "runs_valid",
            "runs_total",
            "flags",
        ]
        .map(String::from)
        .to_vec(),
    ];
    for c in &r.conditions {
        rows.push(vec![
            c.condition.index.to_string(),
            num(c.condition.speed_rpm, 3),
            num(c.condition.torque_nm, 3),
            offset(c.condition.offset_deg),
            num(c.speed_in_rpm, 4),
            num(c.torque_out_nm, 5),
            pct(c.efficiency_mean),
            pct(c.efficiency_sd),
            pct(c.ci95_low),
            pct(c.ci95_high),
            pct(c.u_repeatability),
            pct(c.u_transducer),
            pct(c.u_bearing),
            pct(c.u_combined),
            pct(c.expanded_uncertainty),
            c.runs_valid.to_string(),
            c.runs_total.to_string(),
            flags(&c.flags),
        ]);
    }
    rows
}

/// series.csv, written a run at a time: a replay streams each run's series
/// here as the run finishes instead of keeping it for the report, so memory
/// does not grow with the number of runs.
pub struct SeriesWriter {
    file: String,
    w: csv::Writer<std::fs::File>,
    t: String,
    e: String,
    condition: String,
    repeat: String,
}

impl SeriesWriter {
    /// Creates series.csv at `path` and writes its header.
    pub fn create(path: &Path) -> Result<SeriesWriter, WriteError> {
        let file = path.display().to_string();
        let w = csv::Writer::from_path(path).map_err(|source| WriteError::Csv {
            file: file.clone(),
            source,
        })?;
        let mut s = SeriesWriter {
            file,
            w,
            t: String::new(),
            e: String::new(),
            condition: String::new(),
            repeat: String::new(),
        };
        s.record(["condition", "repeat", "t_s", "efficiency_filtered_pct"])?;
        Ok(s)
    }

    fn record(&mut self, fields: [&str; 4]) -> Result<(), WriteError> {
        self.w
            .write_record(fields)
            .map_err(|source| WriteError::Csv {
                file: self.file.clone(),
                source,
            })
    }

    /// One run's rows from its series (`x.series`).
    pub fn write_run(&mut self, x: &RunResult) -> Result<(), WriteError> {
        self.write_rows(x.condition.index, x.repeat, &x.series)
    }

    /// One run's rows, formatted as [`num`] (t, 3 digits) and [`pct`]
    /// would, into buffers reused across rows.
    pub fn write_rows(
        &mut self,
        condition_index: u32,
        repeat_no: u32,
        series: &[(f64, f64)],
    ) -> Result<(), WriteError> {
        let SeriesWriter {
            file,
            w,
            t,
            e,
            condition,
            repeat,
        } = self;
        condition.clear();
        let _ = write!(condition, "{condition_index}");
        repeat.clear();
        let _ = write!(repeat, "{repeat_no}");
        for &(ts, eta) in series {
            t.clear();
            if ts.is_finite() {
                push_fixed(t, ts, 3);
            }
            e.clear();
            if eta.is_finite() {
                push_fixed(e, eta * 100.0, 4);
            }
            w.write_record([&**condition, repeat, t, e])
                .map_err(|source| WriteError::Csv {
                    file: file.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Flushes what is buffered; the file is complete after it.
    pub fn finish(mut self) -> Result<(), WriteError> {
        self.w.flush().map_err(|source| WriteError::Io {
            file: self.file.clone(),
            source,
        })
    }
}

/// `x` with `digits` (≤ 4) decimals, as `format!("{x:.digits$}")` writes it,
/// without its float formatting where the answer is plain: `x·10^digits`
/// (exact to far better than 0.01 below 10¹²) is not within 0.01 of a
/// rounding midpoint, so the correctly rounded result is the nearest
/// integer, printed with the point inserted. Sample times at whole
/// milliseconds sit just off a digit, which sends `format!` to its slow
/// exact path (Dragon) for most rows; anything near a midpoint, negative
/// (incl. −0) or large still goes through `format!`.
pub fn push_fixed(out: &mut String, x: f64, digits: usize) {
    const SCALE: [f64; 5] = [1.0, 10.0, 100.0, 1000.0, 10000.0];
    const DIV: [u64; 5] = [1, 10, 100, 1000, 10000];
    if digits < SCALE.len() && x.is_sign_positive() {
        let y = x * SCALE[digits];
        // NaN fails the comparison.
        if y < 1e12 {
            let m = y.round();
            if (y - m).abs() < 0.49 {
                let m = m as u64;
                let _ = if digits == 0 {
                    write!(out, "{m}")
                } else {
                    write!(out, "{}.{:0digits$}", m / DIV[digits], m % DIV[digits])
                };
                return;
            }
        }
    }
    let _ = write!(out, "{x:.digits$}");
}

/// Finished runs waiting for the series thread, at most: each holds its
/// samples (≈ 0.5 MB for 20 s at 1 kHz), so memory stays flat.
const SERIES_BACKLOG: usize = 2;

/// series.csv written on a thread of its own: finished runs are handed over
/// through a bounded channel, and the thread makes each run's filtered
/// series from its samples ([`RunResult::series_samples`], with
/// [`SeriesMaker`]) and writes the rows, so neither the zero-phase filter
/// nor the formatting runs on the thread that reads the recording. A run
/// that carries its series already is written as it is. The bytes are
/// [`SeriesWriter`]'s for the same runs in the same order.
///
/// The first write error ends the thread; [`send`](Self::send) or
/// [`finish`](Self::finish) returns it, naming the file.
pub struct SeriesThread {
    tx: Option<std::sync::mpsc::SyncSender<RunResult>>,
    thread: Option<std::thread::JoinHandle<Result<(), WriteError>>>,
}

impl SeriesThread {
    /// Create `path` (on the calling thread, so a file that cannot be
    /// created fails here) and start the thread that writes it.
    pub fn spawn(path: &Path) -> Result<SeriesThread, WriteError> {
        let mut w = SeriesWriter::create(path)?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<RunResult>(SERIES_BACKLOG);
        let thread = std::thread::Builder::new()
            .name("series-csv".into())
            .spawn(move || {
                let mut maker = SeriesMaker::new();
                let mut series = Vec::new();
                for r in rx {
                    match &r.series_samples {
                        Some(s) => {
                            maker.make(s, &mut series);
                            w.write_rows(r.condition.index, r.repeat, &series)?;
                        }
                        None => w.write_run(&r)?,
                    }
                }
                w.finish()
            })
            .map_err(|source| WriteError::Io {
                file: path.display().to_string(),
                source,
            })?;
        Ok(SeriesThread {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// Hand one finished run over; waits while [`SERIES_BACKLOG`] runs are
    /// waiting. If the thread has stopped on a write error, that error.
    pub fn send(&mut self, run: RunResult) -> Result<(), WriteError> {
        let Some(tx) = &self.tx else {
            return Ok(());
        };
        if tx.send(run).is_ok() {
            return Ok(());
        }
        // The thread only stops before the channel closes on an error.
        self.tx = None;
        self.join()
    }

    /// Wait for every run handed over to be written and the file flushed.
    pub fn finish(mut self) -> Result<(), WriteError> {
        self.tx = None;
        self.join()
    }

    fn join(&mut self) -> Result<(), WriteError> {
        match self.thread.take().map(|t| t.join()) {
            None => Ok(()),
            Some(Ok(r)) => r,
            Some(Err(panic)) => std::panic::resume_unwind(panic),
        }
    }
}

impl Drop for SeriesThread {
    /// Not finished (the replay failed): the thread still ends, and has
    /// closed the file, before this returns.
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The per-condition table for the terminal.
pub fn table(report: &CampaignReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4} {:>8} {:>8} {:>6} {:>9} {:>19} {:>8} {:>7}  flags",
        "cond", "rpm", "N·m", "off°", "η %", "95 % CI (η %)", "U k=2", "valid"
    );
    for c in &report.conditions {
        let _ = writeln!(
            s,
            "{:>4} {:>8.2} {:>8.3} {:>6} {:>9} {:>19} {:>8} {:>7}  {}",
            c.condition.index,
            c.speed_in_rpm,
            c.torque_out_nm,
            c.condition
                .offset_deg
                .map_or("-".into(), |o| format!("{o}")),
            pct(c.efficiency_mean),
            if c.ci95_low.is_finite() {
                format!("{}–{}", pct(c.ci95_low), pct(c.ci95_high))
            } else {
                "-".into()
            },
            if c.expanded_uncertainty.is_finite() {
                format!("±{}", num(c.expanded_uncertainty * 100.0, 3))
            } else {
                "-".into()
            },
            format!("{}/{}", c.runs_valid, c.runs_total),
            flags(&c.flags),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::push_fixed;
    use proptest::prelude::*;

    fn check(x: f64, digits: usize) {
        let mut s = String::new();
        push_fixed(&mut s, x, digits);
        assert_eq!(s, format!("{x:.digits$}"), "{x:e} with {digits} digits");
    }

    /// Whole milliseconds a hair off (how sample times come out), values
    /// near and at rounding midpoints, zeros, negatives, large and special
    /// values: the same text as `format!`.
    #[test]
    fn fixed_point_text_is_formats() {
        for digits in 0..=4 {
            for k in 0..20_000u64 {
                let base = k as f64 / 1000.0;
                for x in [
                    base,
                    base + 1234.5,
                    f64::from_bits(base.to_bits() + 1),
                    f64::from_bits(base.to_bits().saturating_sub(1)),
                    base + 0.0005,
                    base + 0.00005,
                    (k as f64 + 0.5) / 10f64.powi(digits as i32),
                    -base,
                ] {
                    check(x, digits);
                }
            }
            for x in [
                0.0,
                -0.0,
                0.0625,
                0.125,
                2.5,
                1e11,
                1e12,
                9.999_999_999_999e11,
                1e300,
                f64::MAX,
                f64::MIN_POSITIVE,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NAN,
            ] {
                check(x, digits);
            }
        }
    }

    proptest! {
        #[test]
        fn fixed_point_text_is_formats_for_any_number(bits in any::<u64>(), scaled in -1e13f64..1e13, digits in 0usize..=4) {
            check(f64::from_bits(bits), digits);
            check(scaled, digits);
            check(scaled / 1e9, digits);
        }
    }
}
