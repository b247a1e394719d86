//! `chainrig replay`: a recording into per-run and per-condition results.

use std::path::PathBuf;

use anyhow::{Result, bail};

use chainrig::core::pipeline::SegmentMode;
use chainrig::io::config_files::{load_calibration_file, load_config};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, Replayed, replay_file};
use chainrig::math::units::S_PER_NS;
use chainrig::report::results::{self, SeriesThread, WriteError};

use super::common::{Segment, threads};

#[derive(clap::Args)]
pub struct Args {
    /// MCAP recording (ours, or any ROS 2 can_msgs/msg/Frame producer's).
    file: PathBuf,
    /// Rig config; default: the one attached to the recording.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Bearing calibration to apply instead of the one in force.
    #[arg(long)]
    bearings: Option<PathBuf>,
    /// Where to write results.json, runs.csv, conditions.csv, series.csv.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "auto")]
    segment: Segment,
    /// Threads for chunk decompression (results do not depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar and no table.
    #[arg(long)]
    quiet: bool,
    /// Steady-state detection: seconds of each run (instead of the config's
    /// plan.run_length_s).
    #[arg(long)]
    run_length_s: Option<f64>,
    /// Steady-state detection: seconds in band before a run starts (instead
    /// of the config's steady.settle_s).
    #[arg(long)]
    settle_s: Option<f64>,
    /// Finding no run is not an error (exit 0).
    #[arg(long)]
    allow_empty: bool,
}

pub fn run(args: Args) -> Result<()> {
    let file = &args.file;
    let quiet = args.quiet;
    if !file.exists() {
        bail!("{}: no such recording", file.display());
    }
    let config = args.config.as_deref().map(load_config).transpose()?;
    let bearings = args
        .bearings
        .as_deref()
        .map(|p| load_calibration_file(p, "--bearings"))
        .transpose()?;
    for (flag, v) in [
        ("--run-length-s", args.run_length_s),
        ("--settle-s", args.settle_s),
    ] {
        if let Some(v) = v
            && !(v.is_finite() && v > 0.0)
        {
            bail!("{flag}: expected a positive number of seconds, found {v}");
        }
    }
    let size = std::fs::metadata(file)?.len();
    let bar = if quiet || size < (64 << 20) {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_message(format!("replaying {}", file.display()));
        b
    };
    let mut first: Option<u64> = None;
    // series.csv is written as runs finish (memory stays flat with the
    // number of runs), on a thread of its own that also makes each run's
    // filtered series, under a temporary name until the replay succeeded.
    let mut series = args
        .out
        .as_deref()
        .map(StreamedSeries::create)
        .transpose()?;
    let mut series_err: Option<WriteError> = None;
    let mut progress = |t_ns: u64| {
        let t0 = *first.get_or_insert(t_ns);
        bar.set_message(format!(
            "replaying {}: {:.0} s of recording",
            file.display(),
            (t_ns - t0) as f64 * S_PER_NS
        ));
        bar.tick();
    };
    let mut on_run = |run: chainrig::core::analyse::RunResult| {
        if let Some(w) = series.as_mut().and_then(|s| s.writer.as_mut())
            && series_err.is_none()
            && let Err(e) = w.send(run)
        {
            series_err = Some(e);
        }
    };
    let Replayed {
        report,
        explanation: why,
    } = replay_file(
        file,
        ReplayOptions {
            config,
            bearings,
            mode: match args.segment {
                Segment::Auto => SegmentMode::Auto,
                Segment::Events => SegmentMode::Events,
                Segment::SteadyState => SegmentMode::SteadyState,
            },
            threads: threads(args.threads),
            run_length_s: args.run_length_s,
            settle_s: args.settle_s,
            skip_series: args.out.is_none(),
        },
        ReplayHooks {
            progress: Some(&mut progress),
            on_run: Some(&mut on_run),
        },
    )?;
    if let Some(e) = series_err {
        return Err(e.into());
    }
    // Every run's rows written and flushed before anything else is, so a
    // write error fails the replay with nothing left behind.
    if let Some(s) = series.as_mut() {
        s.close()?;
    }
    bar.finish_and_clear();
    // Zero runs refused: the explanation alone, not an empty table above it.
    let refused = report.runs.is_empty() && !args.allow_empty;
    if !quiet && !refused {
        print!("{}", results::table(&report));
    }
    if !quiet {
        let c = &report.completeness;
        if c.truncated {
            let s = &report.summary;
            let missing = s
                .planned_runs
                .map(|p| {
                    format!(
                        "; {} of {p} planned runs are missing",
                        p.saturating_sub(report.runs.len() as u32)
                    )
                })
                .unwrap_or_default();
            eprintln!(
                "warning: the recording is truncated: data ends at t = {:.3} s{missing} ({})",
                s.last_frame_s.unwrap_or(0.0),
                c.message.as_deref().unwrap_or("")
            );
        }
        for s in &c.chunks_skipped {
            eprintln!("warning: skipped chunk at {s}");
        }
        let f = &report.summary.frames;
        let lost: u64 = f.by_id.values().map(|s| s.lost).sum();
        eprintln!(
            "{} frames, {} lost by counter, {} runs ({} valid), {} conditions, segmentation: {}",
            f.frames,
            lost,
            report.runs.len(),
            report.runs.iter().filter(|r| r.valid).count(),
            report.conditions.len(),
            report
                .summary
                .segmentation
                .map_or("none".into(), |s| format!("{s:?}").to_lowercase())
        );
    }
    let reasons = why.reasons();
    if refused {
        let because = if reasons.is_empty() {
            format!(
                "no plateau held its level for steady.settle_s and the run length, and {} carries no run events",
                why.events_topic
            )
        } else {
            reasons.join("\n  ")
        };
        bail!(
            "{}: no runs found (pass --allow-empty to accept that):\n  {because}",
            file.display()
        );
    }
    for w in why.warnings() {
        eprintln!("warning: {w}");
    }
    if let (Some(dir), Some(series)) = (&args.out, series) {
        results::write_dir_without_series(&report, dir)?;
        series.finish()?;
        if !quiet {
            eprintln!(
                "wrote {}/{{results.json,runs.csv,conditions.csv,series.csv}}",
                dir.display()
            );
        }
    }
    Ok(())
}

/// series.csv while the replay runs: `series.csv.partial` in the output
/// folder, renamed when everything else is written, removed (with the folder
/// if the replay created it) when the replay fails, so a failed replay
/// leaves what it found.
struct StreamedSeries {
    dir: std::path::PathBuf,
    created_dir: bool,
    partial: std::path::PathBuf,
    writer: Option<SeriesThread>,
}

impl StreamedSeries {
    fn create(dir: &std::path::Path) -> Result<StreamedSeries, WriteError> {
        let created_dir = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            file: dir.display().to_string(),
            source,
        })?;
        let partial = dir.join("series.csv.partial");
        let mut s = StreamedSeries {
            dir: dir.to_path_buf(),
            created_dir,
            partial,
            writer: None,
        };
        s.writer = Some(SeriesThread::spawn(&s.partial)?);
        Ok(s)
    }

    /// Wait for the thread to write every run handed over, and flush.
    fn close(&mut self) -> Result<(), WriteError> {
        match self.writer.take() {
            Some(w) => w.finish(),
            None => Ok(()),
        }
    }

    fn finish(mut self) -> Result<(), WriteError> {
        self.close()?;
        let done = self.dir.join("series.csv");
        std::fs::rename(&self.partial, &done).map_err(|source| WriteError::Io {
            file: done.display().to_string(),
            source,
        })?;
        self.created_dir = false;
        Ok(())
    }
}

impl Drop for StreamedSeries {
    fn drop(&mut self) {
        self.writer = None;
        let _ = std::fs::remove_file(&self.partial);
        if self.created_dir {
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}
