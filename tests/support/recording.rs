//! Reading recordings back with our own reader.

use std::path::Path;

use chainrig::core::events::TimedEvent;
use chainrig::io::mcap::layout::EVENTS_TOPIC;
use chainrig::io::mcap::{Item, ReadReport, RecordError, RecordingReader};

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
