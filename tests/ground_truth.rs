//! The measurement core against the virtual rig's ground truth: noise-free
//! accuracy, interval coverage under realistic noise, bearing correction,
//! and why the energy ratio beats the mean of ratios.

mod support;

use chainrig::core::pipeline::SegmentMode;
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::simulate_in_memory;
use support::rig::{Plan, SMALL, with_calibration};

const PAPER_SPEEDS: [f64; 5] = [40.0, 50.0, 60.0, 70.0, 80.0];

/// One long run at each end of the speed range, at 1 kHz.
const TWO_SPEEDS: Plan = Plan {
    speeds: &[40.0, 80.0],
    torques: &[5.0],
    offsets: &[0.0],
    repeats: 1,
    run_length_s: 6.0,
    rate_hz: 1000.0,
    ..SMALL
};

fn pp(x: f64) -> f64 {
    x * 100.0
}

#[test]
fn noise_free_means_are_within_0_02_points_of_truth() {
    let truth = Truth::noise_free(7, 1000.0);
    let loaded = Plan {
        speeds: &PAPER_SPEEDS,
        torques: &[5.0, 9.0],
        offsets: &[0.0, 2.0],
        repeats: 2,
        run_length_s: 6.0,
        rate_hz: 1000.0,
        ..SMALL
    }
    .calibrated(&truth);
    let (report, truth) = simulate_in_memory(&loaded, truth, SegmentMode::Auto, |_| {}).unwrap();
    assert_eq!(report.conditions.len(), 20);
    assert_eq!(report.runs.len(), 40);
    for (c, t) in report.conditions.iter().zip(&truth.conditions) {
        assert_eq!(c.condition.index, t.condition.index);
        assert_eq!(
            c.runs_valid, 2,
            "condition {:?} flags {:?}",
            c.condition, c.flags
        );
        let err = pp(c.efficiency_mean - t.efficiency);
        assert!(
            err.abs() < 0.02,
            "condition {:?}: measured {:.4} %, truth {:.4} %, error {err:.4} points",
            c.condition,
            pp(c.efficiency_mean),
            pp(t.efficiency)
        );
    }
}

#[test]
fn realistic_noise_truth_inside_95_interval_for_about_95_percent() {
    let mut inside = 0;
    let mut inside_expanded = 0;
    let mut total = 0;
    for seed in 1..=4u64 {
        let truth = Truth::realistic(seed, 200.0);
        let loaded = Plan {
            speeds: &PAPER_SPEEDS,
            torques: &[5.0, 7.0, 9.0],
            offsets: &[0.0, 2.0],
            repeats: 7,
            run_length_s: 3.0,
            rate_hz: 200.0,
            ..SMALL
        }
        .calibrated(&truth);
        let (report, truth) =
            simulate_in_memory(&loaded, truth, SegmentMode::Auto, |_| {}).unwrap();
        for (c, t) in report.conditions.iter().zip(&truth.conditions) {
            assert!(c.runs_valid >= 6, "{:?}: {:?}", c.condition, c.flags);
            total += 1;
            if c.ci95_low <= t.efficiency && t.efficiency <= c.ci95_high {
                inside += 1;
            }
            if (c.efficiency_mean - t.efficiency).abs() <= c.expanded_uncertainty {
                inside_expanded += 1;
            }
        }
    }
    let coverage = inside as f64 / total as f64;
    eprintln!(
        "95 % interval coverage: {inside}/{total} = {coverage:.3}; expanded: {inside_expanded}/{total}"
    );
    assert!(total >= 100);
    // Binomial spread over 120 conditions is about ±2 points around 95 %.
    assert!((0.90..=0.99).contains(&coverage), "coverage {coverage:.3}");
    // The expanded uncertainty adds the transducer's accuracy class on top.
    assert!(inside_expanded as f64 / total as f64 >= 0.95);
}

#[test]
fn bearing_loss_must_be_subtracted() {
    let truth = Truth::noise_free(3, 1000.0);
    let corrected = TWO_SPEEDS.calibrated(&truth);
    let uncorrected = with_calibration(TWO_SPEEDS.loaded(), None);
    let (with, t) =
        simulate_in_memory(&corrected, truth.clone(), SegmentMode::Auto, |_| {}).unwrap();
    let (without, _) = simulate_in_memory(&uncorrected, truth, SegmentMode::Auto, |_| {}).unwrap();
    for i in 0..2 {
        let truth = t.conditions[i].efficiency;
        let e_with = pp(with.conditions[i].efficiency_mean - truth);
        let e_without = pp(without.conditions[i].efficiency_mean - truth);
        eprintln!(
            "condition {i}: error with bearing correction {e_with:.4}, without {e_without:.4} points"
        );
        assert!(e_with.abs() < 0.02);
        // Bearing drag on both shafts reads as chain loss: η comes out low.
        assert!(
            e_without < -0.5,
            "without correction the error is {e_without:.3} points"
        );
        assert!(
            without.runs[i]
                .flags
                .contains(&chainrig::core::analyse::Flag::NoBearingCorrection)
        );
    }
}

#[test]
fn energy_ratio_unbiased_where_mean_of_ratios_is_not() {
    let mut truth = Truth::noise_free(5, 1000.0);
    truth.ripple.torque_in = 0.3;
    truth.ripple.torque_out = 0.2;
    truth.ripple.speed_out = 0.02;
    let loaded = TWO_SPEEDS.calibrated(&truth);
    let (report, t) = simulate_in_memory(&loaded, truth, SegmentMode::Auto, |_| {}).unwrap();
    for r in &report.runs {
        let truth = t.conditions[r.condition.index as usize].efficiency;
        let e_energy = pp(r.efficiency - truth);
        let e_ratios = pp(r.efficiency_mean_of_ratios - truth);
        eprintln!(
            "run {:?}: energy ratio error {e_energy:.4}, mean of ratios error {e_ratios:.4}",
            r.condition
        );
        assert!(e_energy.abs() < 0.02);
        // Jensen: E[1/(1 + a·sin x)] = 1/√(1 − a²) > 1, so the ratio mean runs high.
        assert!(
            e_ratios > 1.0,
            "mean of ratios error only {e_ratios:.3} points"
        );
    }
}
