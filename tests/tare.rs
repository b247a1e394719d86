//! Tare and the zero re-check: a simulated zero offset is taken out, and a
//! zero that drifts beyond its limit flags the plan.

mod support;

use chainrig::core::analyse::Flag;
use chainrig::core::pipeline::SegmentMode;
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::simulate_in_memory;
use chainrig::testing::exact_calibration;
use support::rig::{Plan, SMALL, with_calibration};

const PLAN: Plan = Plan {
    speeds: &[60.0],
    torques: &[5.0, 8.0],
    offsets: &[0.0],
    repeats: 2,
    run_length_s: 4.0,
    rate_hz: 500.0,
    ..SMALL
};

#[test]
fn tare_removes_a_zero_offset() {
    let mut truth = Truth::noise_free(31, 500.0);
    truth.noise.zero_in_nm = 0.2;
    truth.noise.zero_out_nm = -0.15;
    let loaded = PLAN.calibrated(&truth);
    let (with_tare, t) =
        simulate_in_memory(&loaded, truth.clone(), SegmentMode::Auto, |_| {}).unwrap();
    let tare = with_tare
        .summary
        .tare
        .expect("a standstill at the start gives a tare");
    assert!((tare.torque_in_zero_nm - 0.2).abs() < 1e-4, "{tare:?}");
    assert!((tare.torque_out_zero_nm + 0.15).abs() < 1e-4, "{tare:?}");
    let mut no_tare = loaded.clone();
    no_tare.config.tare.enabled = false;
    let (without, _) = simulate_in_memory(&no_tare, truth, SegmentMode::Auto, |_| {}).unwrap();
    for i in 0..2 {
        let truth = t.conditions[i].efficiency;
        let e_with = (with_tare.conditions[i].efficiency_mean - truth) * 100.0;
        // Untared, the output torque also reads off its band: judge the run itself.
        let e_without = (without.runs[2 * i].efficiency - truth) * 100.0;
        assert!(e_with.abs() < 0.02, "with tare: {e_with} points");
        // 0.2 N·m of false input torque at 5–8 N·m is a loss of several points.
        assert!(e_without < -1.0, "without tare: {e_without} points");
    }
    assert!(
        with_tare.summary.plan_flags.is_empty(),
        "{:?}",
        with_tare.summary.plan_flags
    );
    let end = with_tare
        .summary
        .tare_end
        .expect("the plan ends at standstill");
    assert!((end.torque_in_zero_nm - 0.2).abs() < 1e-4);
}

#[test]
fn zero_drift_beyond_its_limit_flags_the_plan() {
    let mut truth = Truth::noise_free(32, 500.0);
    let loaded = PLAN.calibrated(&truth);
    // The plan lasts about 40 s: 3.6 N·m/h is 0.04 N·m, twice the 0.02 limit.
    truth.noise.zero_drift_nm_per_h = 3.6;
    let (r, _) = simulate_in_memory(&loaded, truth.clone(), SegmentMode::Auto, |_| {}).unwrap();
    let d = r.summary.zero_drift_nm.unwrap();
    assert!(d.torque_in_nm > 0.02 && d.torque_in_nm < 0.06, "{d:?}");
    assert!((d.torque_in_nm - d.torque_out_nm).abs() < 1e-4);
    assert_eq!(r.summary.plan_flags, vec![Flag::ZeroDrift]);
    truth.noise.zero_drift_nm_per_h = 0.36;
    let (r, _) = simulate_in_memory(&loaded, truth, SegmentMode::Auto, |_| {}).unwrap();
    assert!(r.summary.plan_flags.is_empty());
}

#[test]
fn old_calibration_is_flagged_on_every_run() {
    let truth = Truth::noise_free(33, 500.0);
    let mut cal = exact_calibration(&truth, "reference-rig");
    // The recording is dated 2026-01-01; a 365-day limit.
    cal.date = "2024-06-30".into();
    let loaded = with_calibration(PLAN.loaded(), Some(cal.clone()));
    let (r, _) = simulate_in_memory(&loaded, truth.clone(), SegmentMode::Auto, |_| {}).unwrap();
    assert!(
        r.runs
            .iter()
            .all(|x| x.flags.contains(&Flag::CalibrationOld) && x.valid)
    );
    cal.date = "2025-06-30".into();
    let loaded = with_calibration(PLAN.loaded(), Some(cal));
    let (r, _) = simulate_in_memory(&loaded, truth, SegmentMode::Auto, |_| {}).unwrap();
    assert!(
        r.runs
            .iter()
            .all(|x| !x.flags.contains(&Flag::CalibrationOld))
    );
    let id = r.runs[0].bearing_calibration.as_deref().unwrap();
    assert!(
        id.starts_with("test-bearings.toml sha256:")
            && id.len() == "test-bearings.toml sha256:".len() + 16
    );
}
