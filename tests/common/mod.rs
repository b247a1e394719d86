//! Shared set-up for the integration tests: the reference rig with a plan
//! and calibration of the test's choosing.
#![allow(dead_code)]

use std::path::PathBuf;

use chainrig::config::BearingCalibration;
use chainrig::config::{LoadedCalibration, LoadedConfig};
use chainrig::testing::reference_config_path;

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

/// Asserts that a fitted linear drag law's c0 and c1 lie within `max_z`
/// of their standard errors from the truth, printing each z.
pub fn assert_fit_recovers(
    fit: &chainrig::math::bearing_fit::BearingFit,
    truth: &chainrig::sim::rig::DragLaw,
    max_z: f64,
    what: &str,
) {
    for (i, want) in [truth.c0_nm, truth.c1_nm_per_rad_s].into_iter().enumerate() {
        let se = fit.covariance[i][i].sqrt();
        let z = (fit.coefficients[i] - want) / se;
        eprintln!(
            "{what}, c{i}: {:.6e} ± {se:.1e} (truth {want:.6e}, z = {z:.2})",
            fit.coefficients[i]
        );
        assert!(
            z.abs() < max_z,
            "{what}: c{i} is {z:.2} standard errors from the truth"
        );
    }
}
