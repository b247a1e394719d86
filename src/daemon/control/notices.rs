//! What the recorder thread and the report thread say back: a recording
//! closed or failed (the plan stopped safely), results written (the report
//! queued), a report written or failed, each logged and shown in the
//! plan's files. Apart because it is the loop's only input from its own
//! helper threads.

use std::sync::Arc;

use crate::core::events::AbortCause;
use crate::daemon::control::outputs::files_path;
use crate::daemon::control::state::Loop;
use crate::daemon::log::log;
use crate::daemon::recorder::RecNotice;
use crate::daemon::reports::{ReportJob, ReportNotice};
use crate::io::can;

impl Loop {
    pub(super) fn on_notice(&mut self, n: RecNotice) {
        match n {
            RecNotice::Opened(_) => {}
            RecNotice::Closed(path, stats) => log!(
                "chainrig: recording {} closed: {} frames, {} messages, {} chunks",
                path.display(),
                stats.frames,
                stats.json_messages,
                stats.chunks
            ),
            RecNotice::Failed(path, message) => {
                log!("chainrig: recording {} failed: {message}", path.display());
                self.recorder_error = Some(format!("{}: {message}", path.display()));
                self.seq.handle_abort(
                    can::now_ns(),
                    AbortCause::Recording,
                    format!("recording {} failed: {message}", path.display()),
                );
            }
            RecNotice::ResultsWritten(dir, runs) => {
                log!(
                    "chainrig: plan ended: {runs} runs; results in {}",
                    dir.display()
                );
                if let Some(f) = &mut self.plan_files {
                    f.results = Some(files_path(&self.data_dir, &dir.join("results.json")));
                }
                if let (Some(report), Some(rec)) = (self.pending_report.take(), &self.recording) {
                    let recording = rec
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    let _ = self.reporter.send(ReportJob {
                        dir,
                        recording,
                        report,
                        loaded: Arc::clone(&self.loaded),
                    });
                }
            }
            RecNotice::Report(ReportNotice::Written(dir)) => {
                log!("chainrig: report written to {}", dir.display());
                if let Some(f) = &mut self.plan_files {
                    f.report_html = Some(files_path(&self.data_dir, &dir.join("report.html")));
                    f.report_md = Some(files_path(&self.data_dir, &dir.join("report.md")));
                    f.comparison_csv =
                        Some(files_path(&self.data_dir, &dir.join("comparison.csv")));
                }
            }
            RecNotice::Report(ReportNotice::Failed(dir, message)) => {
                log!("chainrig: report in {}: {message}", dir.display());
                if let Some(f) = &mut self.plan_files {
                    f.report_error = Some(message);
                }
            }
            RecNotice::ResultsFailed(dir, message) => {
                log!("chainrig: writing results to {}: {message}", dir.display());
                self.recorder_error = Some(format!("{}: {message}", dir.display()));
            }
        }
    }
}
