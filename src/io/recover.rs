//! `chainrig recover`: rewrite a damaged recording (cut short, bad chunks)
//! into a valid, indexed MCAP file with everything that could be read.

use std::path::Path;

use crate::io::mcap::{
    Item, ReadReport, RecordError, RecordingReader, RecordingWriter, WriterOptions,
};

/// What `chainrig recover` rewrote, and what reading the damaged file found.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// CAN frames rewritten.
    pub frames: u64,
    /// JSON messages rewritten.
    pub json_messages: u64,
    /// Attachments rewritten.
    pub attachments: u64,
    /// Metadata records rewritten.
    pub metadata: u64,
    /// Messages of channels that are neither CAN frames nor JSON: their
    /// schema is unknown to chainrig, so they cannot be rewritten.
    pub dropped_other: u64,
    /// What reading the damaged file found (truncation, skipped chunks).
    pub read: ReadReport,
}

/// Rewrites everything readable of the recording `src` into a new, valid MCAP file `dst`.
pub fn recover(src: &Path, dst: &Path) -> Result<Recovered, RecordError> {
    let mut w = RecordingWriter::create(dst, WriterOptions::default())?;
    let mut registered: Vec<String> = Vec::new();
    let (mut frames, mut json, mut att, mut meta, mut other) = (0, 0, 0, 0, 0);
    let read = RecordingReader::open(src)?.read(1, |item| -> Result<(), RecordError> {
        match item {
            Item::Frame { iface, dir, frame } => {
                w.write_frame(iface, dir, &frame)?;
                frames += 1;
            }
            Item::Json {
                topic,
                log_time_ns,
                data,
            } => {
                if !topic.starts_with("/rig/") && !registered.iter().any(|t| t == topic) {
                    // The original schema is not carried through the reader;
                    // an open schema keeps the messages readable.
                    w.register_json_topic(topic, "chainrig.Recovered", "{}")?;
                    registered.push(topic.to_string());
                }
                w.write_json(topic, log_time_ns, data)?;
                json += 1;
            }
            Item::Attachment {
                name,
                media_type,
                log_time_ns,
                data,
            } => {
                w.attach(name, media_type, log_time_ns, data)?;
                att += 1;
            }
            Item::Metadata { name, map } => {
                w.write_metadata(name, map.clone())?;
                meta += 1;
            }
            Item::Other { .. } => other += 1,
        }
        Ok(())
    })?;
    w.finish()?;
    Ok(Recovered {
        frames,
        json_messages: json,
        attachments: att,
        metadata: meta,
        dropped_other: other,
        read,
    })
}
