//! Shared set-up for the integration tests: the reference rig with a plan
//! and calibration of the test's choosing.
#![allow(dead_code)]

use std::path::PathBuf;

use chainrig::bearing::BearingCalibration;
use chainrig::config::{LoadedCalibration, LoadedConfig, reference_config_path};

pub fn reference() -> LoadedConfig {
    LoadedConfig::load(&reference_config_path()).expect("the reference config loads")
}

pub struct Plan<'a> {
    pub speeds: &'a [f64],
    pub torques: &'a [f64],
    pub offsets: &'a [f64],
    pub repeats: u32,
    pub run_length_s: f64,
    pub rate_hz: f64,
}

pub fn with_plan(mut loaded: LoadedConfig, p: &Plan) -> LoadedConfig {
    let c = &mut loaded.config;
    c.plan.speeds_rpm = p.speeds.to_vec();
    c.plan.torques_nm = p.torques.to_vec();
    c.plan.offsets_deg = p.offsets.to_vec();
    c.plan.repeats = p.repeats;
    c.plan.run_length_s = p.run_length_s;
    c.can.transducer_rate_hz = p.rate_hz;
    loaded.text = toml::to_string(&loaded.config).unwrap();
    loaded
}

pub fn with_calibration(mut loaded: LoadedConfig, cal: Option<BearingCalibration>) -> LoadedConfig {
    loaded.bearings = cal.map(|calibration| LoadedCalibration {
        name: "test-bearings.toml".into(),
        text: calibration.to_toml_string(),
        calibration,
    });
    loaded
}

/// A fresh, empty directory under the target dir for one test's files.
pub fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
