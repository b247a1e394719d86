//! A measurement session: one pipeline and what it has produced so far.
//! Replay, the virtual rig's recorder and the daemon each hold one.

use crate::config::LoadedConfig;
use crate::config::{EventsMapping, TimeUnit};
use crate::core::analyse::RunResult;
use crate::core::campaign::{CampaignReport, CampaignReportRef, summarise};
use crate::core::dbc::DecodeTable;
use crate::core::events::{RigEvent, TimedEvent};
use crate::core::foreign::{EventMapper, MappedSeen, NotMapped, UnreadEvents, own_shape};
use crate::core::frame::{Direction, Frame};
use crate::core::pipeline::{Output, Pipeline, SegmentMode};
use crate::core::samples::Decoder;
use crate::core::segment::ShortPlateaus;

/// Where chainrig's own recorders put their events.
pub const OWN_EVENTS_TOPIC: &str = "/rig/events";

/// Why a session could not be built from a loaded config.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The DBC could not be loaded.
    #[error(transparent)]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    /// The config's signal roles cannot be bound to the DBC.
    #[error(transparent)]
    Bind(#[from] crate::core::samples::BindError),
    /// The efficiency filter cannot be designed for `can.transducer_rate_hz`.
    #[error("filter design for the configured transducer rate: {0}")]
    Filter(#[from] crate::math::filter::FilterError),
}

/// A [`Pipeline`] built from a loaded config, fed frames and recorded event
/// JSON (ours, or another tool's through `[events]`), and turned into the
/// [`CampaignReport`]. Replay, simulate and the daemon each hold one.
pub struct Session {
    pipeline: Pipeline,
    events_ignored: u64,
    mode: SegmentMode,
    /// The rig config's `[events]`: another tool's events read as ours.
    mapper: Option<EventMapper>,
    /// Mapped events with a time of their own, applied before the first
    /// frame at or after it (oldest first).
    pending: std::collections::VecDeque<(u64, RigEvent)>,
    timed_events: bool,
    events_seen: u64,
    run_starts: u64,
    unread: UnreadEvents,
}

/// Why segmentation found what it found, for a replay that found fewer
/// runs than the recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    /// Runs found.
    pub runs: usize,
    /// How runs were to be found.
    pub mode: SegmentMode,
    /// The JSON topic the events were read from.
    pub events_topic: String,
    /// Whether `[events]` mapped the events.
    pub mapped: bool,
    /// Messages on the events topic, and the run starts read from them.
    pub events_seen: u64,
    /// Of those, the messages read as a run start.
    pub run_starts: u64,
    /// Messages on the events topic that did not read as events, and their shape.
    pub unread: UnreadEvents,
    /// Plateaus steady-state detection saw end before one run.
    pub short: ShortPlateaus,
    /// The `[events]` mapping, and what its topic held.
    pub mapped_seen: Option<(EventsMapping, MappedSeen)>,
    /// First and last received frame, ns.
    pub frames_span_ns: Option<(u64, u64)>,
    /// The recording's JSON topics (the replay fills them in: the session
    /// sees only its events topic).
    pub json_topics: Vec<String>,
}

/// How far a mapped run event may lie outside the frames' time range
/// before the mapping is taken to be wrong (a recorder's events may
/// straddle its last frames; minutes or years off is a wrong `time_unit`).
pub const EVENTS_TIME_SLACK_NS: u64 = 60 * 1_000_000_000;

impl Explanation {
    /// What is wrong with the `[events]` mapping itself: its topic is not
    /// in the recording, no message has its start kind, or its times fall
    /// outside the recording. Each is an error: the runs it gives (none, or
    /// runs of nothing) would not be the recording's.
    pub fn mapping_errors(&self) -> Vec<String> {
        let Some((map, seen)) = &self.mapped_seen else {
            return Vec::new();
        };
        let mut out = Vec::new();
        if self.events_seen == 0 {
            let topics = if self.json_topics.is_empty() {
                "it has no JSON topics".to_string()
            } else {
                format!("its JSON topics are {}", self.json_topics.join(", "))
            };
            out.push(format!(
                "[events] topic = \"{}\": the recording has no messages on that topic ({topics})",
                map.topic
            ));
            return out;
        }
        if self.run_starts == 0 && self.unread.count < self.events_seen {
            let mut kinds: Vec<String> = seen
                .kinds
                .iter()
                .map(|(k, n)| format!("\"{k}\" ({n})"))
                .collect();
            if seen.other_kinds > 0 {
                kinds.push(format!("{} of other kinds", seen.other_kinds));
            }
            out.push(format!(
                "[events] start = \"{}\": none of the {} messages on {} has {} = \"{}\"; the kinds found are {}",
                map.start,
                self.events_seen,
                map.topic,
                map.kind_field,
                map.start,
                if kinds.is_empty() { "none".into() } else { kinds.join(", ") }
            ));
        }
        if let (Some((e0, e1)), Some((f0, f1)), Some(field)) =
            (seen.span_ns, self.frames_span_ns, &map.time_field)
            && (e0.saturating_add(EVENTS_TIME_SLACK_NS) < f0
                || e1 > f1.saturating_add(EVENTS_TIME_SLACK_NS))
        {
            let unit = |u: TimeUnit| format!("{u:?}").to_lowercase();
            let fits = seen.first_start_raw.and_then(|raw| {
                [TimeUnit::Ns, TimeUnit::Us, TimeUnit::Ms, TimeUnit::S]
                    .into_iter()
                    .find(|u| {
                        let t = raw * u.ns_per_unit();
                        t >= f0.saturating_sub(EVENTS_TIME_SLACK_NS) as f64
                            && t <= f1.saturating_add(EVENTS_TIME_SLACK_NS) as f64
                    })
            });
            let hint = match fits {
                Some(u) if u != map.time_unit => {
                    format!("; with time_unit = \"{}\" they fall inside it", unit(u))
                }
                _ => "; check time_field and time_unit".into(),
            };
            let secs = |ns: u64| ns as f64 * crate::math::units::S_PER_NS;
            out.push(format!(
                "[events] time_field = \"{field}\", time_unit = \"{}\": the run events fall at {:.6e} to {:.6e} s since the Unix epoch, outside the frames' {:.3} to {:.3} s by more than {} s{hint}",
                unit(map.time_unit),
                secs(e0),
                secs(e1),
                secs(f0),
                secs(f1),
                EVENTS_TIME_SLACK_NS / 1_000_000_000,
            ));
        }
        out
    }

    /// One sentence per reason, with its numbers and what fixes it; empty
    /// when nothing suggests runs were missed.
    pub fn reasons(&self) -> Vec<String> {
        self.tagged_reasons().into_iter().map(|(_, r)| r).collect()
    }

    /// The reasons as warnings for a replay that found runs: events it
    /// could not read are not missed runs, plateaus too short are.
    pub fn warnings(&self) -> Vec<String> {
        self.tagged_reasons()
            .into_iter()
            .map(|(missed, r)| {
                if missed {
                    format!(
                        "{} run(s) found, the recording suggests more: {r}",
                        self.runs
                    )
                } else {
                    format!(
                        "{} run(s) found without the recording's events: {r}",
                        self.runs
                    )
                }
            })
            .collect()
    }

    /// Each reason, and whether it means runs were missed.
    fn tagged_reasons(&self) -> Vec<(bool, String)> {
        let mut out = Vec::new();
        let u = &self.unread;
        if u.count > 0 {
            let fix = if self.mapped {
                "check the rig config's [events] mapping against them"
            } else {
                "map them with an [events] section in the rig config (topic, kind_field, start, end, time_field, time_unit, condition_field, repeat_field, speed_rpm_field, torque_nm_field)"
            };
            out.push((false, format!(
                "{}: {} of {} event messages are in a shape chainrig does not read: expected the fields {}; found {}; {fix}",
                self.events_topic,
                u.count,
                self.events_seen,
                u.expected.join(", "),
                u.found.join(", "),
            )));
        } else if self.mode == SegmentMode::Events && self.events_seen == 0 {
            out.push((
                false,
                format!(
                    "--segment events: the recording has no messages on {}",
                    self.events_topic
                ),
            ));
        }
        let sh = &self.short;
        if sh.count > 0 {
            out.push((true, format!(
                "{} plateaus lasted {:.1} to {:.1} s, shorter than the {:.1} s one run needs (a {:.1} s block to find the level, steady.settle_s = {:.1} s, run length {:.1} s): pass --run-length-s {:.1} (or less), or a shorter --settle-s",
                sh.count,
                sh.shortest_s,
                sh.longest_s,
                sh.needed_s,
                sh.block_s,
                sh.settle_s,
                sh.run_length_s,
                sh.run_length_that_fits_s(),
            )));
        }
        out
    }
}

impl Session {
    /// A session for a loaded config: its DBC bound, its bearing calibration
    /// applied, runs found by `mode`; `emit_signals` makes live signal points too.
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
        let map = loaded.config.events.as_ref();
        Ok(Session {
            pipeline: Pipeline::new(loaded.config.clone(), decoder, bearings, mode, emit_signals)?,
            events_ignored: 0,
            mode,
            mapper: map.map(EventMapper::new),
            pending: std::collections::VecDeque::new(),
            timed_events: map.is_some_and(|m| m.time_field.is_some()),
            events_seen: 0,
            run_starts: 0,
            unread: UnreadEvents::default(),
        })
    }

    /// Finished runs' series leave only through [`poll_output`](Self::poll_output)
    /// ([`Output::Run`]): the report's runs carry none, so a caller that
    /// writes them as they come holds memory flat however many runs there are.
    pub fn stream_series(&mut self) {
        self.pipeline.set_keep_series(false);
    }

    /// Finished runs leave through [`poll_output`](Self::poll_output) with
    /// what their series is made from ([`RunResult::series_samples`]), not
    /// the series: the caller makes it with
    /// [`SeriesMaker`](crate::core::analyse::SeriesMaker), on another thread
    /// if it likes (the zero-phase filter is the costliest step per run). The
    /// report's runs carry neither.
    pub fn defer_series(&mut self) {
        self.pipeline.set_defer_series(true);
    }

    /// Runs carry no filtered series (nothing writes series.csv); every
    /// other result is the same.
    pub fn without_series(&mut self) {
        self.pipeline.set_series(false);
    }

    /// Apply the mapped events still waiting for a later frame (the
    /// recording has ended): the runs they close can then be polled before
    /// [`finish`](Self::finish).
    pub fn flush_events(&mut self) {
        self.apply_pending(u64::MAX);
    }

    /// The JSON channel this session reads run events from.
    pub fn events_topic(&self) -> &str {
        self.mapper.as_ref().map_or(OWN_EVENTS_TOPIC, |m| m.topic())
    }

    /// What segmentation found and what suggests it missed runs.
    pub fn explanation(&self) -> Explanation {
        Explanation {
            runs: self.pipeline.runs().len(),
            mode: self.mode,
            events_topic: self.events_topic().to_string(),
            mapped: self.mapper.is_some(),
            events_seen: self.events_seen,
            run_starts: self.run_starts,
            unread: self.unread.clone(),
            short: self.pipeline.short_plateaus(),
            mapped_seen: self
                .mapper
                .as_ref()
                .map(|m| (m.mapping().clone(), m.seen().clone())),
            frames_span_ns: self.pipeline.frames_span_ns(),
            json_topics: Vec::new(),
        }
    }

    fn apply_pending(&mut self, until_ns: u64) {
        while let Some(&(t, _)) = self.pending.front()
            && t <= until_ns
        {
            let (t, e) = self.pending.pop_front().expect("front exists");
            self.pipeline.handle_event(t, &e);
        }
    }

    /// Feed a frame. Transmitted frames are ours (commands): recorded, not
    /// measured. What it completes waits in [`poll_output`](Self::poll_output).
    #[inline(always)]
    pub fn handle_frame(&mut self, dir: Direction, frame: &Frame) {
        if !self.pending.is_empty() {
            self.apply_pending(frame.timestamp_ns);
        }
        if dir == Direction::Rx {
            self.pipeline.handle_frame(frame);
        }
    }

    /// Feed one event, already parsed (from the live sequencer).
    pub fn handle_event(&mut self, t_ns: u64, event: &RigEvent) {
        self.pipeline.handle_event(t_ns, event);
    }

    /// A `/rig/events` message as recorded. Events of kinds this version
    /// does not know are counted, not fatal: newer recorders may add some.
    /// With `[events]`, the message is another tool's, read through the
    /// mapping; a message that lacks its fields is counted for the
    /// explanation.
    pub fn handle_event_json(&mut self, t_ns: u64, json: &[u8]) {
        self.events_seen += 1;
        if let Some(m) = &mut self.mapper {
            match m.map(t_ns, json) {
                Ok(Some((t, e))) => {
                    if matches!(e, RigEvent::RunStart { .. }) {
                        self.run_starts += 1;
                    }
                    if self.timed_events {
                        let at = self.pending.partition_point(|(p, _)| *p <= t);
                        self.pending.insert(at, (t, e));
                    } else {
                        self.handle_event(t, &e);
                    }
                }
                Ok(None) => {}
                Err(NotMapped) => {
                    let expected = m.expected();
                    self.unread.note(expected, json);
                }
            }
            return;
        }
        match serde_json::from_slice::<TimedEvent>(json) {
            Ok(e) => {
                if matches!(e.event, RigEvent::RunStart { .. }) {
                    self.run_starts += 1;
                }
                self.handle_event(t_ns, &e.event)
            }
            Err(_) => {
                self.events_ignored += 1;
                // A kind a newer recorder added carries our "type"; anything
                // else is another tool's shape.
                let ours = serde_json::from_slice::<serde_json::Value>(json)
                    .ok()
                    .is_some_and(|v| v.get("type").is_some_and(|t| t.is_string()));
                if !ours {
                    self.unread.note(own_shape(), json);
                }
            }
        }
    }

    /// The next run result or signal point, oldest first. Runs are kept for
    /// the report whether or not they are polled.
    #[inline]
    pub fn poll_output(&mut self) -> Option<Output> {
        self.pipeline.poll_output()
    }

    /// Every run finished so far, in order.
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

    /// [`report_so_far`](Self::report_so_far) with `recording` and
    /// `config`, as results.json, from borrowed runs.
    pub fn report_json_so_far(&self, recording: Option<&str>, config: Option<&str>) -> String {
        let runs = self.pipeline.runs();
        let base = CampaignReport::default();
        CampaignReportRef {
            recording,
            config,
            summary: &self.pipeline.summary(),
            events_ignored: self.events_ignored,
            runs,
            conditions: &summarise(runs),
            ..CampaignReportRef::from(&base)
        }
        .to_json()
    }

    /// The report and why it holds the runs it does.
    pub fn finish_explained(mut self) -> (CampaignReport, Explanation) {
        let summary = self.close();
        let mut why = self.explanation();
        let report = self.into_report(summary);
        why.runs = report.runs.len();
        (report, why)
    }

    /// Close what is open and return the report.
    pub fn finish(mut self) -> CampaignReport {
        let summary = self.close();
        self.into_report(summary)
    }

    /// Apply what waits and close the pipeline: the plateau the recording
    /// ended in is then counted too.
    fn close(&mut self) -> crate::core::pipeline::CoreSummary {
        self.apply_pending(u64::MAX);
        self.pipeline.finish()
    }

    fn into_report(mut self, summary: crate::core::pipeline::CoreSummary) -> CampaignReport {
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
