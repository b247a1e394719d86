//! `chainrig fit` recovers μ and D_chain from a simulated campaign whose
//! truth is the model itself (the virtual rig with no extra loss), with
//! run-to-run scatter of μ, transducer noise, drops and a fitted bearing
//! calibration on top.
//!
//! Criterion: for every seed, |fitted − true| ≤ 3 reported standard errors
//! for both μ and D, and the standard errors are small enough for that to
//! mean something (σ_μ < 0.003, σ_D < 3 N·s/m). Across the seeds the RMS
//! of the normalised errors must stay below 2, which fails if the standard
//! errors are systematically too small.

mod support;

use chainrig::sim::rig::Truth;
use serde_json::Value;
use support::cli::{chainrig_ok, s, scratch};
use support::rig::{Plan, RATE_HZ, SMALL, record};

const PLAN: Plan = Plan {
    torques: &[5.0, 7.0, 9.0],
    repeats: 5,
    ..SMALL
};

fn param(fit: &Value, name: &str) -> (f64, f64) {
    let p = fit["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no parameter {name}"));
    (
        p["value"].as_f64().unwrap(),
        p["standard_error"].as_f64().unwrap(),
    )
}

#[test]
fn fit_recovers_mu_and_damping_within_their_standard_errors() {
    let dir = scratch("fit-truth");
    let loaded = PLAN.loaded();
    let mut z2 = Vec::new();
    for seed in [21u64, 22, 23] {
        let mut truth = Truth::realistic(seed, RATE_HZ);
        truth.extra_drag_nm = 0.0;
        let (mu_true, d_true) = (truth.mu, truth.damping_ns_per_m);
        // The config's μ and D are the starting point, far from the truth.
        assert!((loaded.config.chain.mu1 - mu_true).abs() > 0.005);
        assert!((loaded.config.chain.damping_ns_per_m - d_true).abs() > 5.0);
        let rec = dir.join(format!("seed{seed}.mcap"));
        record(&loaded, truth, &rec);
        let out = dir.join(format!("fit{seed}.json"));
        let stdout = chainrig_ok(&["fit", s(&rec), "--out", s(&out)]);
        let fit: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let (mu, se_mu) = param(&fit, "mu");
        let (d, se_d) = param(&fit, "damping");
        let (z_mu, z_d) = ((mu - mu_true) / se_mu, (d - d_true) / se_d);
        eprintln!(
            "seed {seed}: μ = {mu:.5} ± {se_mu:.5} (truth {mu_true}, z = {z_mu:+.2}), \
             D = {d:.3} ± {se_d:.3} (truth {d_true}, z = {z_d:+.2}), χ²/dof {:.3}",
            fit["chi2_per_dof"]
        );
        assert_eq!(fit["points"], 18);
        assert_eq!(fit["converged"], true);
        assert!(
            z_mu.abs() <= 3.0,
            "seed {seed}: μ {mu} is {z_mu:.2} σ from {mu_true}"
        );
        assert!(
            z_d.abs() <= 3.0,
            "seed {seed}: D {d} is {z_d:.2} σ from {d_true}"
        );
        assert!(se_mu < 0.003, "σ_μ {se_mu} too large to test anything");
        assert!(se_d < 3.0, "σ_D {se_d} too large to test anything");
        let before = fit["residual_rms_points_before"].as_f64().unwrap();
        let after = fit["residual_rms_points_after"].as_f64().unwrap();
        assert!(after < 0.5 * before, "RMS {before} → {after}");
        let max_after = fit["error_range_after"]["abs_delta_points_max"]
            .as_f64()
            .unwrap();
        let max_before = fit["error_range_before"]["abs_delta_points_max"]
            .as_f64()
            .unwrap();
        assert!(max_after < max_before);
        assert!(stdout.contains("error range before:") && stdout.contains("error range after:"));
        z2.extend([z_mu * z_mu, z_d * z_d]);
    }
    let rms = (z2.iter().sum::<f64>() / z2.len() as f64).sqrt();
    assert!(
        rms < 2.0,
        "normalised errors RMS {rms:.2}: standard errors too small"
    );
}
