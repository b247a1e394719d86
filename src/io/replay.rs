//! Replay: a recording through the same session the daemon runs.
//!
//! The config comes from `--config` or from the recording's attachments;
//! a `--bearings` file replaces the calibration in force. Frames from any
//! `can_msgs/msg/Frame` producer are accepted.

use std::path::Path;

use crate::config::{ConfigError, LoadedCalibration, LoadedConfig};
use crate::core::analyse::RunResult;
use crate::core::campaign::{CampaignReport, Completeness};
use crate::core::pipeline::{Output, SegmentMode};
use crate::core::session::{Explanation, Session, SessionError};
use crate::io::mcap::attachments::{Attached, CONFIG_MEDIA_TYPE};
use crate::io::mcap::layout::EVENTS_TOPIC;
use crate::io::mcap::{Item, RecordError, RecordingReader};
use crate::math::units::S_PER_NS;

/// Why a recording could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording could not be read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The config (given or attached) could not be used.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The session could not be built from the config.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// No `--config`, and no config attachment before the first frame.
    #[error(
        "{file}: the recording carries no rig config attachment (media type \"{CONFIG_MEDIA_TYPE}\") before its first frame; pass --config <rig.toml>"
    )]
    NoConfig {
        /// The recording's file name.
        file: String,
    },
    /// An attachment the replay needs could not be read (not UTF-8, a second config).
    #[error("{file}: attachment {name}: {message}")]
    Attachment {
        /// The recording's file name.
        file: String,
        /// The attachment's name.
        name: String,
        /// What is wrong with it.
        message: String,
    },
    /// The config's `[events]` mapping does not fit the recording: the
    /// runs it would give are not the recording's.
    #[error("{file}: the rig config's [events] mapping does not fit the recording:\n  {problems}")]
    EventsMapping {
        /// The recording's file name.
        file: String,
        /// Each problem, one a line, with what was found.
        problems: String,
    },
}

/// How a recording is replayed.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// The config to use instead of the attached one (`--config`).
    pub config: Option<LoadedConfig>,
    /// The bearing calibration to apply instead of the config's (`--bearings`).
    pub bearings: Option<LoadedCalibration>,
    /// How runs are found.
    pub mode: SegmentMode,
    /// Decompression threads (at least one).
    pub threads: usize,
    /// Steady-state cutting: overrides `plan.run_length_s` and `steady.settle_s`.
    pub run_length_s: Option<f64>,
    /// Overrides `steady.settle_s` for steady-state cutting, s.
    pub settle_s: Option<f64>,
    /// Make no filtered series (nothing will write series.csv): saves the
    /// zero-phase filter per run; every other result is the same.
    pub skip_series: bool,
}

/// What a replay hands back while it reads; both optional.
#[derive(Default)]
pub struct ReplayHooks<'a> {
    /// Told the log time (ns) of a frame now and then, for a progress
    /// display.
    pub progress: Option<&'a mut dyn FnMut(u64)>,
    /// Each run as it finishes, with what its filtered series is made from
    /// ([`RunResult::series_samples`], unless `skip_series`) instead of the
    /// series: the caller makes it with
    /// [`SeriesMaker`](crate::core::analyse::SeriesMaker), on a thread of its
    /// own if it likes, so the zero-phase filter does not slow the thread
    /// that reads the recording. The report's runs then carry no series, so
    /// memory stays flat however many runs the recording holds.
    pub on_run: Option<&'a mut dyn FnMut(RunResult)>,
}

/// A replayed recording: its campaign report, and why it found the runs
/// it did.
#[derive(Debug)]
pub struct Replayed {
    /// The campaign report.
    pub report: CampaignReport,
    /// Why segmentation found the runs it did.
    pub explanation: Explanation,
}

/// Replay one recording into a campaign report, through the same session
/// the daemon runs.
pub fn replay_file(
    path: &Path,
    opts: ReplayOptions,
    hooks: ReplayHooks<'_>,
) -> Result<Replayed, ReplayError> {
    let ReplayHooks { progress, on_run } = hooks;
    let mut no_progress = |_: u64| {};
    let progress = progress.unwrap_or(&mut no_progress);
    let (report, explanation) = replay(path, opts, progress, on_run)?;
    Ok(Replayed {
        report,
        explanation,
    })
}

/// Take what the session completed: the runs go to `on_run`, if any.
#[inline]
fn drain(s: &mut Session, on_run: &mut Option<&mut dyn FnMut(RunResult)>) {
    while let Some(o) = s.poll_output() {
        if let (Output::Run(r), Some(f)) = (o, on_run.as_mut()) {
            f(r);
        }
    }
}

/// The replay visitor's state beyond the session, and its work on anything
/// but a frame for a session that exists: building the session, events,
/// attachments. Out of line, so that the per-frame path stays small.
struct ReplayState<'o> {
    opts: &'o ReplayOptions,
    file: &'o str,
    streamed: bool,
    attached: Attached,
    config_name: Option<String>,
    /// Before the session exists, the topic `--config` maps (attached
    /// configs are read when the session is built).
    mapped_topic: String,
    /// The JSON topics met, for an `[events]` topic that is not among them.
    json_topics: Vec<String>,
}

impl ReplayState<'_> {
    fn build(&mut self) -> Result<Session, ReplayError> {
        let opts = self.opts;
        let mut loaded = match &opts.config {
            Some(c) => c.clone(),
            None => {
                let loaded = std::mem::take(&mut self.attached)
                    .into_loaded()?
                    .ok_or_else(|| ReplayError::NoConfig {
                        file: self.file.to_string(),
                    })?;
                self.config_name = Some(loaded.source.clone());
                loaded
            }
        };
        if let Some(b) = &opts.bearings {
            loaded.bearings = Some(b.clone());
        }
        if let Some(v) = opts.run_length_s {
            loaded.config.plan.run_length_s = v;
        }
        if let Some(v) = opts.settle_s {
            loaded.config.steady.settle_s = v;
        }
        let mut s = Session::new(&loaded, opts.mode, false)?;
        if self.streamed {
            s.defer_series();
        }
        if opts.skip_series {
            s.without_series();
        }
        Ok(s)
    }

    #[inline(never)]
    fn visit(
        &mut self,
        item: Item<'_>,
        session: &mut Option<Session>,
        on_run: &mut Option<&mut dyn FnMut(RunResult)>,
        count: &mut u64,
    ) -> Result<(), ReplayError> {
        match item {
            Item::Frame { dir, frame, .. } => {
                // The first frame: the session is built on it.
                let s = match session {
                    Some(s) => s,
                    None => session.insert(self.build()?),
                };
                s.handle_frame(dir, &frame);
                drain(s, on_run);
                *count += 1;
            }
            Item::Json {
                topic,
                log_time_ns,
                data,
            } if session
                .as_ref()
                .map_or(topic == EVENTS_TOPIC || topic == self.mapped_topic, |s| {
                    topic == s.events_topic()
                }) =>
            {
                let s = match session {
                    Some(s) => s,
                    None => session.insert(self.build()?),
                };
                if topic == s.events_topic() {
                    s.handle_event_json(log_time_ns, data);
                    drain(s, on_run);
                }
            }
            Item::Json { topic, .. } if !self.json_topics.iter().any(|t| t == topic) => {
                self.json_topics.push(topic.to_string());
            }
            Item::Attachment {
                name,
                media_type,
                data,
                ..
            } => self
                .attached
                .keep(name, media_type, data)
                .map_err(|message| ReplayError::Attachment {
                    file: self.file.to_string(),
                    name: name.to_string(),
                    message,
                })?,
            _ => {}
        }
        Ok(())
    }
}

fn replay(
    path: &Path,
    opts: ReplayOptions,
    progress: &mut dyn FnMut(u64),
    mut on_run: Option<&mut dyn FnMut(RunResult)>,
) -> Result<(CampaignReport, Explanation), ReplayError> {
    let streamed = on_run.is_some();
    let file = crate::config::file_name(path);
    let mut reader = RecordingReader::open(path)?;
    let mut session: Option<Session> = None;
    let mut count: u64 = 0;
    let mut rest = ReplayState {
        opts: &opts,
        file: &file,
        streamed,
        attached: Attached::default(),
        config_name: opts.config.as_ref().map(|c| c.source.clone()),
        mapped_topic: opts
            .config
            .as_ref()
            .and_then(|c| c.config.events.as_ref())
            .map_or(EVENTS_TOPIC, |e| e.topic.as_str())
            .to_string(),
        json_topics: Vec::new(),
    };
    let read = reader.read(
        opts.threads.max(1),
        |item: Item<'_>| -> Result<(), ReplayError> {
            // The one path taken per frame, kept small enough to stay cheap
            // to enter (instructions: the whole visitor's prologue was a large
            // part of its cost; see benches/README.md); everything else is
            // out of line.
            if let (Item::Frame { dir, frame, .. }, Some(s)) = (&item, &mut session) {
                s.handle_frame(*dir, frame);
                // Replay keeps only what the session collects itself.
                drain(s, &mut on_run);
                count += 1;
                if count & 0x3_ffff == 0 {
                    progress(frame.timestamp_ns);
                }
                return Ok(());
            }
            rest.visit(item, &mut session, &mut on_run, &mut count)
        },
    )?;
    let session = match session {
        Some(mut s) => {
            s.flush_events();
            drain(&mut s, &mut on_run);
            s
        }
        None => rest.build()?,
    };
    let (mut report, mut why) = session.finish_explained();
    if !rest.json_topics.contains(&why.events_topic) && why.events_seen > 0 {
        rest.json_topics.push(why.events_topic.clone());
    }
    why.json_topics = std::mem::take(&mut rest.json_topics);
    let wrong = why.mapping_errors();
    if !wrong.is_empty() {
        return Err(ReplayError::EventsMapping {
            file,
            problems: wrong.join("\n  "),
        });
    }
    report.config = rest.config_name;
    report.recording = Some(file);
    report.completeness = Completeness {
        truncated: read.truncated.is_some(),
        message: read.truncated.as_ref().map(|t| t.message.clone()),
        lost_after_s: read
            .truncated
            .as_ref()
            .and_then(|t| t.last_complete_log_time_ns)
            // On the results' own clock (from the first frame), like run times.
            .map(|t| t.saturating_sub(report.summary.origin_ns.unwrap_or(0)) as f64 * S_PER_NS),
        chunks_skipped: read
            .skipped
            .iter()
            .map(|s| format!("byte {}: {}", s.at_byte, s.reason))
            .collect(),
    };
    Ok((report, why))
}
