//! An MDF 4 CAN bus-logging file into a chainrig recording, through the
//! same recording writer and attachments as a candump import: every frame
//! in time order on `/can/<bus>/<rx|tx>`, the config, DBC and calibration
//! attached (the file's own when it carries chainrig's, else `--config`
//! or the reference rig), and, for a file chainrig exported, its JSON
//! messages and metadata back in their places among the frames.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use super::Mdf4Error;
use super::dz::InflateReader;
use super::export::{MESSAGES_MEDIA_TYPE, MESSAGES_NAME};
use super::reader::Mdf4Reader;
use crate::config::LoadedConfig;
use crate::io::mcap::attachments::{
    Attached, BEARINGS_MEDIA_TYPE, CONFIG_MEDIA_TYPE, DBC_MEDIA_TYPE, write_attachments,
};
use crate::io::mcap::{RecordError, RecordingWriter, WriterOptions};

/// Where an import's config came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigSource {
    /// The file's own attachments (a chainrig export).
    File,
    /// The caller's config.
    Given,
    /// The compiled-in reference rig.
    Reference,
}

/// What an import wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImportSummary {
    /// Frames written.
    pub frames: u64,
    /// JSON messages and metadata records written back.
    pub messages: u64,
    /// Attachments written.
    pub attachments: u64,
    /// Where the config came from.
    pub config: ConfigSource,
    /// Bus-logging data groups read.
    pub bus_groups: usize,
    /// Problems read past.
    pub warnings: Vec<String>,
}

/// One line of the messages attachment.
#[derive(serde::Deserialize)]
struct Line {
    after_frames: u64,
    #[serde(default)]
    topic: Option<String>,
    #[serde(default)]
    log_time_ns: u64,
    #[serde(default)]
    json: Option<String>,
    #[serde(default)]
    metadata: Option<String>,
    #[serde(default)]
    map: BTreeMap<String, String>,
}

struct Messages {
    lines: Option<std::io::Lines<Box<dyn BufRead>>>,
    next: Option<Line>,
    line_no: usize,
    path: String,
    written: u64,
}

impl Messages {
    fn pull(&mut self) -> Result<(), Mdf4Error> {
        self.next = None;
        let Some(lines) = &mut self.lines else {
            return Ok(());
        };
        for l in lines.by_ref() {
            self.line_no += 1;
            let l = l.map_err(|e| Mdf4Error::io(&self.path, e))?;
            if l.trim().is_empty() {
                continue;
            }
            self.next = Some(serde_json::from_str(&l).map_err(|e| Mdf4Error::Messages {
                path: self.path.clone(),
                line: self.line_no,
                message: e.to_string(),
            })?);
            return Ok(());
        }
        Ok(())
    }

    /// Writes every message that came before frame `frames`.
    fn emit_until(
        &mut self,
        w: &mut RecordingWriter,
        frames: Option<u64>,
    ) -> Result<(), Mdf4Error> {
        while let Some(l) = &self.next {
            if frames.is_some_and(|k| l.after_frames > k) {
                break;
            }
            let l = self.next.take().expect("checked");
            if let (Some(topic), Some(json)) = (&l.topic, &l.json) {
                match w.write_json(topic, l.log_time_ns, json.as_bytes()) {
                    Err(RecordError::UnregisteredTopic { .. }) => {
                        // Another tool's topic: kept, under a schema that takes any object.
                        w.register_json_topic(topic, topic, r#"{"type":"object"}"#)?;
                        w.write_json(topic, l.log_time_ns, json.as_bytes())?;
                    }
                    r => r?,
                }
            } else if let Some(name) = &l.metadata {
                w.write_metadata(name, l.map.clone())?;
            }
            self.written += 1;
            self.pull()?;
        }
        Ok(())
    }
}

const CHAINRIG_MEDIA_TYPES: [&str; 3] = [CONFIG_MEDIA_TYPE, DBC_MEDIA_TYPE, BEARINGS_MEDIA_TYPE];

/// Imports the MDF 4 file `mf4` into the recording `out`. `config`, when
/// given, is attached instead of any the file carries.
pub fn import(
    mf4: &Path,
    config: Option<&LoadedConfig>,
    out: &Path,
) -> Result<ImportSummary, Mdf4Error> {
    let name = mf4.display().to_string();
    let mut r = Mdf4Reader::open(mf4)?;
    let mut warnings = Vec::new();
    if !r.info().finished {
        warnings.push(format!(
            "{name}: the file is marked unfinished (UnFinMF): it was not closed by its writer"
        ));
    }
    let mut files = Vec::new();
    let mut messages_at = None;
    for a in r.info().attachments.clone() {
        if a.name == MESSAGES_NAME && a.media_type == MESSAGES_MEDIA_TYPE && a.embedded {
            messages_at = Some((a.data_at, a.len, a.compressed));
            continue;
        }
        match r.attachment(&a) {
            Ok(data) => files.push((a.name, a.media_type, data)),
            Err(e) => warnings.push(format!("attachment not imported: {e}")),
        }
    }
    let mut attached = Attached::default();
    for (n, m, d) in &files {
        if let Err(reason) = attached.keep(n, m, d) {
            warnings.push(format!("{name}: attachment {n}: {reason}"));
        }
    }
    let from_file = attached.into_loaded()?;
    let (source, loaded) = match (config, from_file) {
        (Some(c), _) => (ConfigSource::Given, Some(c.clone())),
        (None, Some(_)) => (ConfigSource::File, None),
        (None, None) => (ConfigSource::Reference, Some(LoadedConfig::reference())),
    };

    let t0 = r.info().start_time_ns;
    let mut w = RecordingWriter::create(out, WriterOptions::default())?;
    let mut attachments = 0;
    if let Some(l) = &loaded {
        write_attachments(&mut w, l, t0)?;
        attachments += 2 + u64::from(l.bearings.is_some());
    }
    for (n, m, d) in &files {
        if loaded.is_some() && CHAINRIG_MEDIA_TYPES.contains(&m.as_str()) {
            continue;
        }
        w.attach(n, m, t0, d)?;
        attachments += 1;
    }

    let mut msgs = Messages {
        lines: None,
        next: None,
        line_no: 0,
        path: name.clone(),
        written: 0,
    };
    if let Some((at, len, compressed)) = messages_at {
        // A second handle: the lines are read beside the frames.
        let mut f = File::open(mf4).map_err(|e| Mdf4Error::io(&name, e))?;
        f.seek(SeekFrom::Start(at))
            .map_err(|e| Mdf4Error::io(&name, e))?;
        let data = BufReader::new(f.take(len));
        let text: Box<dyn BufRead> = if compressed {
            Box::new(BufReader::new(InflateReader::new(data)))
        } else {
            Box::new(data)
        };
        msgs.lines = Some(text.lines());
        msgs.pull()?;
    }
    let mut frames = 0u64;
    let counts = r.frames(|iface, dir, frame| -> Result<(), Mdf4Error> {
        msgs.emit_until(&mut w, Some(frames))?;
        w.write_frame(iface, dir, frame)?;
        frames += 1;
        Ok(())
    })?;
    msgs.emit_until(&mut w, None)?;
    w.finish()?;
    warnings.extend(counts.warnings);
    Ok(ImportSummary {
        frames,
        messages: msgs.written,
        attachments,
        config: source,
        bus_groups: counts.bus_groups,
        warnings,
    })
}
