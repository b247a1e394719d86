//! Reading recordings back with our own reader.

use std::path::Path;

use chainrig::config::LoadedConfig;
use chainrig::core::campaign::CampaignReport;
use chainrig::core::events::TimedEvent;
use chainrig::core::pipeline::SegmentMode;
use chainrig::core::sequencer::Output;
use chainrig::io::mcap::attachments::write_attachments;
use chainrig::io::mcap::layout::EVENTS_TOPIC;
use chainrig::io::mcap::{
    Item, OwnedItem, ReadReport, RecordError, RecordingReader, RecordingWriter, WriterOptions,
};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::testing::write_output;

/// `path` read with one thread: how many frames it delivered, and its report.
pub fn count_frames(path: &Path) -> (u64, ReadReport) {
    let mut frames = 0u64;
    let report = RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Frame { .. } = item {
                frames += 1;
            }
            Ok(())
        })
        .unwrap();
    (frames, report)
}

/// Every item of `path`, owned, in file order.
pub fn items_of(path: &Path) -> Vec<OwnedItem> {
    let mut items = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            items.push(item.to_owned_item());
            Ok(())
        })
        .unwrap();
    items
}

/// The plan's events on `/rig/events`, in order.
pub fn events_of(path: &Path) -> Vec<TimedEvent> {
    let mut events = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Json { topic, data, .. } = item
                && topic == EVENTS_TOPIC
            {
                events.push(serde_json::from_slice(data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    events
}

/// Every JSON message on `topic` of `path`, in order.
pub fn json_of(path: &Path, topic: &str) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    RecordingReader::open(path)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            if let Item::Json { topic: t, data, .. } = item
                && t == topic
            {
                out.push(serde_json::from_slice(data).unwrap());
            }
            Ok(())
        })
        .unwrap();
    out
}

/// The plan's outputs from its start to its end recorded to `path` as
/// the daemon records them, with the config's attachments.
pub fn record_outputs(loaded: &LoadedConfig, outputs: &[Output], path: &Path) {
    let mut w = RecordingWriter::create(path, WriterOptions::default()).unwrap();
    let t0 = outputs
        .iter()
        .find_map(|o| match o {
            Output::PlanStarted { t_ns, .. } => Some(*t_ns),
            _ => None,
        })
        .expect("a plan started");
    write_attachments(&mut w, loaded, t0).unwrap();
    let mut open = false;
    for o in outputs {
        match o {
            Output::PlanStarted { .. } => open = true,
            Output::PlanFinished(_) => open = false,
            o if open => write_output(&mut w, "can0", o).unwrap(),
            _ => {}
        }
    }
    w.finish().unwrap();
}

/// `path` replayed on one thread with segmentation `mode`.
pub fn replay_segmented(path: &Path, mode: SegmentMode) -> CampaignReport {
    let opts = ReplayOptions {
        mode,
        threads: 1,
        ..ReplayOptions::default()
    };
    replay_file(path, opts, ReplayHooks::default())
        .unwrap()
        .report
}

/// `path` replayed with the config it carries; it must have been finished
/// properly (its footer and summary written, nothing cut off). `what` names
/// the case in the failure.
pub fn replay_finished(path: &Path, what: &str) -> CampaignReport {
    let rep = replay_file(path, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert!(
        !rep.completeness.truncated,
        "{what}: the recording is finished properly: {:?}",
        rep.completeness
    );
    rep
}
