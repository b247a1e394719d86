//! A measurement session: one pipeline and what it has produced so far.
//! Replay, the virtual rig's recorder and the daemon each hold one.

use crate::config::LoadedConfig;
use crate::core::analyse::RunResult;
use crate::core::campaign::CampaignReport;
use crate::core::campaign::summarise;
use crate::core::dbc::DecodeTable;
use crate::core::decode::Decoder;
use crate::core::events::RigEvent;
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
    runs: Vec<RunResult>,
    out: Vec<Output>,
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
            runs: Vec::new(),
            out: Vec::with_capacity(16),
            events_ignored: 0,
        })
    }

    /// Feed a frame; returns what it produced (run results, signal points).
    /// Transmitted frames are ours (commands): recorded, not measured.
    #[inline]
    pub fn frame(&mut self, dir: Direction, frame: &Frame) -> &[Output] {
        self.out.clear();
        if dir == Direction::Rx {
            self.pipeline.on_frame(frame, &mut self.out);
            self.collect();
        }
        &self.out
    }

    pub fn event(&mut self, t_ns: u64, event: &RigEvent) -> &[Output] {
        self.out.clear();
        self.pipeline.on_event(t_ns, event, &mut self.out);
        self.collect();
        &self.out
    }

    /// A `/rig/events` message as recorded. Events of kinds this version
    /// does not know are counted, not fatal: newer recorders may add some.
    pub fn event_json(&mut self, t_ns: u64, json: &[u8]) -> &[Output] {
        match serde_json::from_slice::<crate::core::events::TimedEvent>(json) {
            Ok(e) => self.event(t_ns, &e.event),
            Err(_) => {
                self.events_ignored += 1;
                self.out.clear();
                &self.out
            }
        }
    }

    fn collect(&mut self) {
        for o in &self.out {
            if let Output::Run(r) = o {
                self.runs.push(r.clone());
            }
        }
    }

    pub fn runs(&self) -> &[RunResult] {
        &self.runs
    }

    /// The report so far, for a live display: open runs stay open.
    pub fn report_so_far(&self) -> CampaignReport {
        CampaignReport {
            summary: self.pipeline.summary(),
            events_ignored: self.events_ignored,
            runs: self.runs.clone(),
            conditions: summarise(&self.runs),
            ..CampaignReport::default()
        }
    }

    pub fn finish(mut self) -> CampaignReport {
        let summary = self.pipeline.finish();
        let conditions = summarise(&self.runs);
        CampaignReport {
            summary,
            events_ignored: self.events_ignored,
            runs: self.runs,
            conditions,
            ..CampaignReport::default()
        }
    }
}
