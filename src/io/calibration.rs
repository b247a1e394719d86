//! `chainrig calibrate` from a recording: the chain-off sweep replayed
//! through the core (by its run events), fitted by `core::calibration`, and
//! traced to the file by its SHA-256.

use std::io::Read;
use std::path::Path;

use crate::config::BearingCalibration;
use crate::core::calibration::{CalibrateError, CalibrateOptions, from_report};
use crate::core::pipeline::SegmentMode;
use crate::io::replay::{ReplayError, ReplayHooks, ReplayOptions, replay_file};

/// Why a calibration could not be made from a sweep recording.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The recording could not be replayed.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The replayed sweep could not be fitted, or the file could not be hashed.
    #[error(transparent)]
    Calibrate(#[from] CalibrateError),
}

/// A calibration from a chain-off sweep recording (its own config from the
/// attachments unless `config` is given), with CSV points for the shafts it
/// did not spin.
pub fn from_recording(
    path: &Path,
    config: Option<crate::config::LoadedConfig>,
    opts: &CalibrateOptions,
) -> Result<BearingCalibration, SweepError> {
    let report = replay_file(
        path,
        ReplayOptions {
            config,
            mode: SegmentMode::Events,
            threads: 2,
            skip_series: true,
            ..ReplayOptions::default()
        },
        ReplayHooks::default(),
    )?
    .report;
    let file = crate::config::file_name(path);
    Ok(from_report(&report, &file, sha256_file(path)?, opts)?)
}

fn sha256_file(path: &Path) -> Result<String, CalibrateError> {
    use sha2::Digest;
    let err = |e: std::io::Error| CalibrateError::Input {
        file: path.display().to_string(),
        message: e.to_string(),
    };
    let mut f = std::fs::File::open(path).map_err(err)?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(err)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(crate::core::digest::hex(&h.finalize()))
}
