//! The sequencer's outputs, in order: command frames to the bus (the link
//! watched as they go), everything recordable to the recorder and
//! Foxglove, a plan's start (its recording opened) and its end (the
//! recording closed, the results written, the report queued). Apart from
//! the frames in: this is the one place the loop acts on what the
//! sequencer decided.

use std::sync::Arc;

use crate::core::campaign::CampaignReport;
use crate::core::frame::Frame;
use crate::core::sequencer::Output;
use crate::daemon::control::frames::Bus;
use crate::daemon::control::state::Loop;
use crate::daemon::log::log;
use crate::daemon::recorder::{RecMsg, json_of};
use crate::daemon::reports::PlanFiles;
use crate::io::can;
use crate::io::mcap::attachments::recording_metadata;

impl Loop {
    /// Hand the sequencer's outputs to the socket and the recorder, in order.
    pub(super) fn process(&mut self, bus: &mut Bus) {
        while let Some(o) = self.seq.poll_output() {
            match &o {
                Output::PlanStarted { recording, t_ns } => self.plan_started(recording, *t_ns),
                Output::Send(f) => self.send_frame(bus, f),
                Output::RecordRx(f) => {
                    self.recorder
                        .send(RecMsg::Frame(crate::core::frame::Direction::Rx, *f));
                }
                Output::Event(..) | Output::Run(..) | Output::Signal(..) => self.record_json(&o),
                Output::PlanFinished(report) => self.plan_finished(report),
            }
        }
    }

    fn plan_started(&mut self, recording: &str, t_ns: u64) {
        let path = self.data_dir.join(recording);
        // A new plan, a new file: an earlier failure does not carry over.
        self.recorder_error = None;
        self.stall_aborted = false;
        self.recorder.send(RecMsg::Open {
            path: path.clone(),
            loaded: Arc::clone(&self.loaded),
            t_ns,
            metadata: recording_metadata(
                &format!("chainrig daemon on {}", self.iface),
                &self.command_line,
            ),
        });
        log!("chainrig: plan started, recording {}", path.display());
        self.recording = Some(path);
    }

    fn send_frame(&mut self, bus: &mut Bus, f: &Frame) {
        match bus.send(f) {
            Ok(()) => {
                self.bus.frames_tx += 1;
                self.count_bits(f.dlc);
                if self.link_down {
                    self.link_down = false;
                    self.seq.handle_link(f.timestamp_ns, true);
                }
            }
            Err(e) => {
                self.bus.tx_failed += 1;
                if can::is_link_down(&e) && !self.link_down {
                    log!("chainrig: {}: {e}", self.iface);
                    self.link_down = true;
                    self.seq.handle_link(f.timestamp_ns, false);
                }
            }
        }
        if self.recording.is_some() {
            self.recorder
                .send(RecMsg::Frame(crate::core::frame::Direction::Tx, *f));
        }
        if let Some(fx) = &mut self.foxglove {
            fx.frame(crate::core::frame::Direction::Tx, f);
        }
    }

    /// An event (logged too), a run or a signal, as JSON.
    fn record_json(&mut self, o: &Output) {
        if let Output::Event(t, e) = o {
            let line = serde_json::to_string(e).unwrap_or_default();
            log!("chainrig: event t={t} {line}");
        }
        if let Some((topic, t, data)) = json_of(o) {
            if let Some(fx) = &mut self.foxglove
                && fx.wanted()
            {
                fx.json(topic, t, data.clone());
            }
            self.recorder.send(RecMsg::Json(topic, t, data));
        }
    }

    fn plan_finished(&mut self, report: &CampaignReport) {
        let drops = self.recorder.drops();
        self.recorder.send(RecMsg::Close(drops));
        self.plans_finished += 1;
        let json: Arc<str> = report.to_json().into();
        self.shared.lock().expect("shared state").results_json = json;
        if let Some(rec) = &self.recording {
            let dir = rec.with_extension("results");
            self.recorder
                .send(RecMsg::Results(dir, Box::new(report.clone())));
            self.plan_files = Some(PlanFiles {
                recording: files_path(&self.data_dir, rec),
                results: None,
                report_html: None,
                report_md: None,
                comparison_csv: None,
                report_error: None,
            });
            self.pending_report = Some(Box::new(report.clone()));
        }
    }
}

/// The `/files/` path of a file in the data directory.
pub(super) fn files_path(data_dir: &std::path::Path, p: &std::path::Path) -> String {
    let rel = p.strip_prefix(data_dir).unwrap_or(p);
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    format!("/files/{}", parts.join("/"))
}
