//! A rig config together with the files it names (DBC, bearing
//! calibration), kept as read so a recording can attach them byte for
//! byte: built from texts (a recording's attachments, the compiled-in
//! reference rig). Reading them from disk is `io::config_files`.

use std::path::Path;

use crate::config::calibration::BearingCalibration;
use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

/// A loaded configuration together with the files it refers to, as they
/// were read (so they can be attached to a recording byte for byte).
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// The parsed and checked config.
    pub config: RigConfig,
    /// The config's file name (or attachment name), as messages and results cite it.
    pub source: String,
    /// The config's text as read, attached to recordings byte for byte.
    pub text: String,
    /// The DBC's file name.
    pub dbc_name: String,
    /// The DBC's text as read.
    pub dbc_text: String,
    /// The bearing calibration the config names, if any.
    pub bearings: Option<LoadedCalibration>,
}

/// A bearing-calibration file as read: its name, its text and what it says.
#[derive(Debug, Clone)]
pub struct LoadedCalibration {
    /// The calibration's file name.
    pub name: String,
    /// The calibration's text as read, attached to recordings byte for byte.
    pub text: String,
    /// The parsed and checked calibration.
    pub calibration: BearingCalibration,
}

impl LoadedConfig {
    /// Rebuild a config from a recording's attachments.
    pub fn from_parts(
        source: String,
        text: String,
        dbc_name: String,
        dbc_text: String,
        bearings: Option<(String, String)>,
    ) -> Result<LoadedConfig, ConfigError> {
        let config = RigConfig::from_toml_str(&text, &source)?;
        let bearings = match bearings {
            None => None,
            Some((name, text)) => Some(LoadedCalibration {
                calibration: BearingCalibration::from_toml_str(&text, &name)?,
                name,
                text,
            }),
        };
        Ok(LoadedConfig {
            config,
            source,
            text,
            dbc_name,
            dbc_text,
            bearings,
        })
    }
}

/// The reference rig's files, compiled in: `simulate`, `model` and
/// `daemon --virtual-rig` run from any folder without `--config`, and
/// `chainrig init` writes them out as the start of a new rig's config.
/// (file name, text), the config first; the config names the other two.
pub const REFERENCE_FILES: [(&str, &str); 3] = [
    (
        "reference-rig.toml",
        include_str!("../../rig-configs/reference-rig.toml"),
    ),
    (
        "reference-rig.dbc",
        include_str!("../../rig-configs/reference-rig.dbc"),
    ),
    (
        "reference-rig-bearings.toml",
        include_str!("../../rig-configs/reference-rig-bearings.toml"),
    ),
];

impl LoadedConfig {
    /// The compiled-in reference rig, as [`load`](Self::load) would read it
    /// from `rig-configs/`.
    pub fn reference() -> LoadedConfig {
        let [(cfg_name, cfg), (dbc_name, dbc), (cal_name, cal)] = REFERENCE_FILES;
        let loaded = LoadedConfig::from_parts(
            cfg_name.into(),
            cfg.into(),
            dbc_name.into(),
            dbc.into(),
            Some((cal_name.into(), cal.into())),
        )
        .expect("the compiled-in reference config is valid (a unit test loads it)");
        debug_assert_eq!(loaded.config.can.dbc, dbc_name);
        loaded
    }
}

/// A path's file name, for messages and results (never the whole path,
/// so outputs do not depend on where the files lie).
pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
