//! A rig config loaded from disk together with the files it names (DBC,
//! bearing calibration), kept as read so a recording can attach them byte
//! for byte, or rebuilt from a recording's attachments.

use std::path::Path;

use crate::config::bearings::BearingCalibration;
use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

/// A loaded configuration together with the files it refers to, as they
/// were read (so they can be attached to a recording byte for byte).
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    pub config: RigConfig,
    pub source: String,
    pub text: String,
    pub dbc_name: String,
    pub dbc_text: String,
    pub bearings: Option<LoadedCalibration>,
}

#[derive(Debug, Clone)]
pub struct LoadedCalibration {
    pub name: String,
    pub text: String,
    pub calibration: BearingCalibration,
}

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: path.display().to_string(),
        source,
    })
}

impl LoadedConfig {
    /// Load a config file and the DBC and calibration it names.
    pub fn load(path: &Path) -> Result<LoadedConfig, ConfigError> {
        let text = read(path)?;
        let source = path.display().to_string();
        let config = RigConfig::from_toml_str(&text, &source)?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let dbc_path = dir.join(&config.can.dbc);
        let dbc_text = read(&dbc_path).map_err(|e| match e {
            ConfigError::Read { file, source } => ConfigError::Invalid {
                file: path.display().to_string(),
                key: "can.dbc".into(),
                message: format!("cannot read the DBC {file}: {source}"),
            },
            other => other,
        })?;
        let bearings = match &config.bearings.calibration {
            None => None,
            Some(name) => {
                let cal = load_calibration_file(&dir.join(name), &source)?;
                // A calibration measured on another rig does not describe these bearings.
                if cal.calibration.rig != config.rig.name {
                    return Err(ConfigError::Invalid {
                        file: dir.join(name).display().to_string(),
                        key: "rig".into(),
                        message: format!(
                            "expected \"{}\" (the rig of {source}), found \"{}\"",
                            config.rig.name, cal.calibration.rig
                        ),
                    });
                }
                Some(cal)
            }
        };
        Ok(LoadedConfig {
            dbc_name: file_name(&dbc_path),
            config,
            source: file_name(path),
            text,
            dbc_text,
            bearings,
        })
    }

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

/// Load a bearing calibration; `referrer` names the config that pointed at it.
pub fn load_calibration_file(
    path: &Path,
    referrer: &str,
) -> Result<LoadedCalibration, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Invalid {
        file: referrer.into(),
        key: "bearings.calibration".into(),
        message: format!("cannot read the calibration {}: {source}", path.display()),
    })?;
    let name = file_name(path);
    let calibration = BearingCalibration::from_toml_str(&text, &path.display().to_string())?;
    Ok(LoadedCalibration {
        name,
        text,
        calibration,
    })
}

/// A path's file name, for messages and results (never the whole path,
/// so outputs do not depend on where the files lie).
pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiled_in_reference_equals_the_files_on_disk() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.toml");
        let disk = LoadedConfig::load(&root).unwrap();
        let built_in = LoadedConfig::reference();
        assert_eq!(built_in.config, disk.config);
        assert_eq!(built_in.text, disk.text);
        assert_eq!(
            (built_in.dbc_name.as_str(), built_in.dbc_text.as_str()),
            (disk.dbc_name.as_str(), disk.dbc_text.as_str())
        );
        let (a, b) = (built_in.bearings.unwrap(), disk.bearings.unwrap());
        assert_eq!((a.name, a.text), (b.name, b.text));
        assert_eq!(
            built_in.config.bearings.calibration.as_deref(),
            Some(REFERENCE_FILES[2].0)
        );
    }
}
