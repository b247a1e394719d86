//! What travels with every recording so that it replays on its own: the
//! rig config, its DBC and the bearing calibration in force, as attachments
//! found again by media type, and the metadata record naming the producer.

use std::collections::BTreeMap;

use super::{RecordError, RecordingWriter};
use crate::config::{ConfigError, LoadedConfig};

/// The metadata record naming the tool, the producer and its command line.
pub const RECORDING_METADATA: &str = "chainrig.recording";

/// Attachment names; replay finds the config, DBC and calibration by these
/// media types.
pub const CONFIG_MEDIA_TYPE: &str = "application/toml; chainrig=rig-config";
/// Media type of the DBC attachment.
pub const DBC_MEDIA_TYPE: &str = "text/x-dbc";
/// Media type of the bearing-calibration attachment.
pub const BEARINGS_MEDIA_TYPE: &str = "application/toml; chainrig=bearings";

/// Attaches the config, its DBC and its bearing calibration (if any), each
/// under its file name and media type, at log time `t_ns`.
pub fn write_attachments<W: std::io::Write + std::io::Seek>(
    w: &mut RecordingWriter<W>,
    loaded: &LoadedConfig,
    t_ns: u64,
) -> Result<(), RecordError> {
    w.attach(
        &loaded.source,
        CONFIG_MEDIA_TYPE,
        t_ns,
        loaded.text.as_bytes(),
    )?;
    w.attach(
        &loaded.dbc_name,
        DBC_MEDIA_TYPE,
        t_ns,
        loaded.dbc_text.as_bytes(),
    )?;
    if let Some(b) = &loaded.bearings {
        w.attach(&b.name, BEARINGS_MEDIA_TYPE, t_ns, b.text.as_bytes())?;
    }
    Ok(())
}

/// The `chainrig.recording` metadata: tool and version, what produced the
/// recording, and the command line.
pub fn recording_metadata(source: &str, command_line: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(
        "tool".to_string(),
        format!("chainrig {}", env!("CARGO_PKG_VERSION")),
    );
    m.insert("source".to_string(), source.to_string());
    m.insert("command".to_string(), command_line.to_string());
    m
}

/// The config, DBC and calibration found among a recording's attachments,
/// by media type, as (file name, text).
#[derive(Debug, Default)]
pub struct Attached {
    config: Option<(String, String)>,
    dbc: Option<(String, String)>,
    bearings: Option<(String, String)>,
}

impl Attached {
    /// Keeps an attachment if it is one of the three; `Err` with the reason
    /// when it is but is not UTF-8 text.
    pub fn keep(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), String> {
        let slot = match media_type {
            CONFIG_MEDIA_TYPE => &mut self.config,
            DBC_MEDIA_TYPE => &mut self.dbc,
            BEARINGS_MEDIA_TYPE => &mut self.bearings,
            _ => return Ok(()),
        };
        let text =
            String::from_utf8(data.to_vec()).map_err(|_| "expected UTF-8 text".to_string())?;
        *slot = Some((name.to_string(), text));
        Ok(())
    }

    /// The config they make up; `None` without both a config and a DBC.
    pub fn into_loaded(self) -> Result<Option<LoadedConfig>, ConfigError> {
        match (self.config, self.dbc) {
            (Some((cname, ctext)), Some((dname, dtext))) => Ok(Some(LoadedConfig::from_parts(
                cname,
                ctext,
                dname,
                dtext,
                self.bearings,
            )?)),
            _ => Ok(None),
        }
    }
}
