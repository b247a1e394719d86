//! The report at the end of a plan: report.html, report.md and
//! comparison.csv, built with the rig config's model from the plan's own
//! results and written into the plan's results directory beside the
//! recording. It runs on a thread of its own: building the plots takes a
//! while, and neither the control loop nor the recorder may wait for it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc as std_mpsc;

use serde::Serialize;

use crate::config::LoadedConfig;
use crate::core::campaign::CampaignReport;
use crate::model::ZhangTak;
use crate::report::{self, CampaignInput, ReportOptions};

/// One plan's report to make.
pub struct ReportJob {
    /// `<data>/<stem>.results`: written into, created if missing.
    pub dir: PathBuf,
    /// The recording's file name (the campaign's source and label).
    pub recording: String,
    pub report: Box<CampaignReport>,
    pub loaded: Arc<LoadedConfig>,
}

/// What the report thread tells the loop.
#[derive(Debug)]
pub enum ReportNotice {
    Written(PathBuf),
    Failed(PathBuf, String),
}

/// The files of the last finished plan, as `/files/` paths.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlanFiles {
    pub recording: String,
    pub results: Option<String>,
    pub report_html: Option<String>,
    pub report_md: Option<String>,
    pub comparison_csv: Option<String>,
    /// Why the report could not be made, if it could not.
    pub report_error: Option<String>,
}

/// Builds the report of one plan, as `chainrig report RECORDING --config
/// RIG` would from the recording.
pub fn build(job: &ReportJob) -> Result<report::Report, String> {
    let cfg = &job.loaded.config;
    let model = ZhangTak::new(cfg.chain.clone(), cfg.model)
        .map_err(|e| format!("{}: [chain] / [model]: {e}", job.loaded.source))?;
    let label = job
        .recording
        .strip_suffix(".mcap")
        .unwrap_or(&job.recording)
        .to_string();
    let input = CampaignInput {
        label,
        source: job.recording.clone(),
        config_name: Some(job.loaded.source.clone()),
        results: (*job.report).clone(),
        model,
        calibration: job
            .loaded
            .bearings
            .as_ref()
            .map(|b| (b.name.clone(), b.calibration.clone())),
        transducers: Some(cfg.transducers.clone()),
        fit: None,
        fit_error: None,
        second_model: None,
    };
    report::build(&[input], &ReportOptions::default()).map_err(|e| e.to_string())
}

/// The report thread: one job after another until the loop hangs up.
pub fn spawn(notify: impl Fn(ReportNotice) + Send + 'static) -> std_mpsc::Sender<ReportJob> {
    let (tx, rx) = std_mpsc::channel::<ReportJob>();
    std::thread::Builder::new()
        .name("chainrig-report".into())
        .spawn(move || {
            for job in rx {
                let written =
                    build(&job).and_then(|r| r.write_dir(&job.dir).map_err(|e| e.to_string()));
                notify(match written {
                    Ok(()) => ReportNotice::Written(job.dir),
                    Err(e) => ReportNotice::Failed(job.dir, e),
                });
            }
        })
        .expect("spawn the report thread");
    tx
}
