//! Test support the integration tests, benchmarks and fuzz targets share,
//! and no user of the library needs: paths into this repository, an exact
//! bearing calibration, a synchronous stand-in for the recorder thread.
//! Hidden from the docs; it may import any layer.

use std::path::PathBuf;

use crate::config::{BEARINGS_FORMAT, BearingCalibration};
use crate::core::frame::Direction;
use crate::core::sequencer::Output;
use crate::daemon::recorder::json_of;
use crate::io::mcap::{RecordError, RecordingWriter};
use crate::math::bearing_fit::{BearingFit, FitForm};
use crate::sim::rig::{DragLaw, Truth};

/// The reference rig's config inside this repository.
pub fn reference_config_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.toml")
}

/// The calibration that equals the truth's drag law exactly (tests only
/// need this to separate bearing error from everything else).
/// `rig-configs/canopen-rig.toml`.
pub fn canopen_config_path() -> PathBuf {
    reference_config_path().with_file_name("canopen-rig.toml")
}

pub fn exact_calibration(truth: &Truth, rig: &str) -> BearingCalibration {
    let fit = |law: &DragLaw| BearingFit {
        form: FitForm::Polynomial,
        coefficients: vec![law.c0_nm, law.c1_nm_per_rad_s],
        covariance: vec![vec![0.0, 0.0], vec![0.0, 0.0]],
        residual_sd_nm: 0.0,
        r_squared: 1.0,
        speed_min_rpm: 0.0,
        speed_max_rpm: 1700.0,
        points: Vec::new(),
    };
    BearingCalibration {
        format: BEARINGS_FORMAT.to_string(),
        rig: rig.to_string(),
        date: "2026-12-01".to_string(),
        source: "exact truth".to_string(),
        source_sha256: String::new(),
        input: fit(&truth.bearing_in),
        output: fit(&truth.bearing_out),
    }
}

/// Writes one sequencer output to an open recording, as the daemon's
/// recorder thread would, for tests that drive the sequencer in memory.
pub fn write_output<W: std::io::Write + std::io::Seek>(
    w: &mut RecordingWriter<W>,
    iface: &str,
    o: &Output,
) -> Result<(), RecordError> {
    match o {
        Output::Send(f) => w.write_frame(iface, Direction::Tx, f),
        Output::RecordRx(f) => w.write_frame(iface, Direction::Rx, f),
        _ => match json_of(o) {
            Some((topic, t, data)) => w.write_json(topic, t, &data),
            None => Ok(()),
        },
    }
}
