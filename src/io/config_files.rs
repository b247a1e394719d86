//! A rig config read from disk with the files it names (its DBC and
//! bearing calibration), relative to the config's folder; `config` holds
//! the types and their validation, this is where the files are read.

use std::path::Path;

use crate::config::{ConfigError, LoadedCalibration, LoadedConfig, RigConfig, file_name};

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: path.display().to_string(),
        source,
    })
}

/// Loads a config file and the DBC and calibration it names.
pub fn load_config(path: &Path) -> Result<LoadedConfig, ConfigError> {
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

/// Loads a bearing calibration; `referrer` names the config (or option)
/// that pointed at it.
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
    let calibration =
        crate::config::BearingCalibration::from_toml_str(&text, &path.display().to_string())?;
    Ok(LoadedCalibration {
        name,
        text,
        calibration,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::REFERENCE_FILES;

    #[test]
    fn the_compiled_in_reference_equals_the_files_on_disk() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.toml");
        let disk = load_config(&root).unwrap();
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
