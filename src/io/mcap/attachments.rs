//! What travels with every recording so that it replays on its own: the
//! rig config, its DBC and the bearing calibration in force, as attachments
//! found again by media type, and the metadata record naming the producer.

use std::collections::BTreeMap;

use super::{RecordError, RecordingWriter};
use crate::config::LoadedConfig;

/// The metadata record naming the tool, the producer and its command line.
pub const RECORDING_METADATA: &str = "chainrig.recording";

/// Attachment names; replay finds the config, DBC and calibration by these
/// media types.
pub const CONFIG_MEDIA_TYPE: &str = "application/toml; chainrig=rig-config";
pub const DBC_MEDIA_TYPE: &str = "text/x-dbc";
pub const BEARINGS_MEDIA_TYPE: &str = "application/toml; chainrig=bearings";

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
