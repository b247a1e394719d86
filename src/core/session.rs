//! A measurement session: one pipeline and what it has produced so far.
//! Replay, the virtual rig's recorder and the daemon each hold one.

use crate::config::LoadedConfig;
use crate::core::analyse::RunResult;
use crate::core::campaign::{CampaignReport, summarise};
use crate::core::dbc::DecodeTable;
use crate::core::decode::Decoder;
use crate::core::events::{RigEvent, TimedEvent};
use crate::core::frame::{Direction, Frame};
use crate::core::pipeline::{Output, Pipeline, SegmentMode};

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error(transparent)]
    Bind(#[from] crate::core::decode::BindError),
    #[error("filter design for the configured transducer rate: {0}")]
    Filter(#[from] crate::math::filter::FilterError),
}

pub struct Session {
    pipeline: Pipeline,
    events_ignored: u64,
}

impl Session {
    pub fn new(
        loaded: &LoadedConfig,
        mode: SegmentMode,
        emit_signals: bool,
    ) -> Result<Session, SessionError> {
        let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
        let decoder = Decoder::new(table, &loaded.config, &loaded.source)?;
        let bearings = loaded.bearings.as_ref().map(|b| {
            crate::core::pipeline::AppliedCalibration::new(&b.name, &b.text, b.calibration.clone())
        });
        Ok(Session {
            pipeline: Pipeline::new(loaded.config.clone(), decoder, bearings, mode, emit_signals)?,
            events_ignored: 0,
        })
    }

    /// Feed a frame. Transmitted frames are ours (commands): recorded, not
    /// measured. What it completes waits in [`poll_output`](Self::poll_output).
    #[inline]
    pub fn handle_frame(&mut self, dir: Direction, frame: &Frame) {
        if dir == Direction::Rx {
            self.pipeline.handle_frame(frame);
        }
    }

    pub fn handle_event(&mut self, t_ns: u64, event: &RigEvent) {
        self.pipeline.handle_event(t_ns, event);
    }

    /// A `/rig/events` message as recorded. Events of kinds this version
    /// does not know are counted, not fatal: newer recorders may add some.
    pub fn handle_event_json(&mut self, t_ns: u64, json: &[u8]) {
        match serde_json::from_slice::<TimedEvent>(json) {
            Ok(e) => self.handle_event(t_ns, &e.event),
            Err(_) => self.events_ignored += 1,
        }
    }

    /// The next run result or signal point, oldest first. Runs are kept for
    /// the report whether or not they are polled.
    #[inline]
    pub fn poll_output(&mut self) -> Option<Output> {
        self.pipeline.poll_output()
    }

    pub fn runs(&self) -> &[RunResult] {
        self.pipeline.runs()
    }

    /// The report so far, for a live display: open runs stay open.
    pub fn report_so_far(&self) -> CampaignReport {
        let runs = self.pipeline.runs();
        CampaignReport {
            summary: self.pipeline.summary(),
            events_ignored: self.events_ignored,
            runs: runs.to_vec(),
            conditions: summarise(runs),
            ..CampaignReport::default()
        }
    }

    pub fn finish(mut self) -> CampaignReport {
        let summary = self.pipeline.finish();
        let runs = self.pipeline.take_runs();
        CampaignReport {
            summary,
            events_ignored: self.events_ignored,
            conditions: summarise(&runs),
            runs,
            ..CampaignReport::default()
        }
    }
}
