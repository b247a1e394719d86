//! The bearing-calibration workflow on the virtual rig: a chain-off sweep,
//! `chainrig calibrate`, and the calibration applied to a campaign.

mod support;

use chainrig::config::LoadedCalibration;
use chainrig::core::calibration::{CalibrateOptions, points_from_runs};
use chainrig::core::pipeline::SegmentMode;
use chainrig::io::calibration::from_recording;
use chainrig::io::mcap::WriterOptions;
use chainrig::math::bearing_fit::FitForm;
use chainrig::sim::rig::Truth;
use chainrig::sim::simulate::{Schedule, record_to_mcap, simulate_in_memory};
use support::cli::scratch;
use support::rig::{Plan, SMALL, assert_fit_recovers, bench_points, reference};

#[test]
fn sweep_calibrate_apply_recovers_the_drag_law_and_the_efficiency() {
    let dir = scratch("calibration");
    let truth = Truth::realistic(51, 200.0);
    let loaded = reference();
    let speeds: Vec<f64> = (0..10).map(|i| 50.0 + i as f64 * 230.0 / 9.0).collect();
    let rec = dir.join("sweep.mcap");
    record_to_mcap(
        &loaded,
        truth.clone(),
        &Schedule::CalibrationSweep {
            speeds_rpm: speeds.clone(),
            hold_s: 5.0,
        },
        &rec,
        WriterOptions::default(),
        "test",
    )
    .unwrap();
    // The output shaft does not turn with the chain off: the recording alone is refused.
    let opts = |output_csv| CalibrateOptions {
        form: FitForm::Polynomial,
        order: 1,
        input_csv: None,
        output_csv,
    };
    let e = from_recording(&rec, None, &opts(None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("the output shaft turned in only 0 of the sweep's 19 holds")
            && e.contains("at least 3")
            && e.contains("--output-csv"),
        "{e}"
    );
    // Its points come from a bench measurement instead (here: the truth law).
    let out_pts = bench_points(&truth.bearing_out, &speeds);
    let cal = from_recording(&rec, None, &opts(Some(("bench.csv".into(), out_pts)))).unwrap();
    assert_eq!(cal.rig, "reference-rig");
    assert_eq!(cal.date, "2026-01-01");
    assert_eq!(cal.source_sha256.len(), 64);
    assert_eq!(cal.input.points.len(), 19, "10 speeds up, 9 down");
    assert_eq!(
        (
            cal.input.speed_min_rpm.round(),
            cal.input.speed_max_rpm.round()
        ),
        (50.0, 280.0)
    );
    let f = &cal.input;
    assert_fit_recovers(f, &truth.bearing_in, 3.0, "virtual-rig sweep, input");
    assert!(f.r_squared > 0.99);

    // Applied to a campaign of the same rig, the calibration recovers η.
    let campaign_truth = Truth::noise_free(52, 500.0);
    let mut campaign = Plan {
        speeds: &[60.0, 120.0],
        torques: &[5.0],
        offsets: &[0.0],
        repeats: 1,
        run_length_s: 6.0,
        rate_hz: 500.0,
        ..SMALL
    }
    .loaded();
    campaign.bearings = Some(LoadedCalibration {
        name: "sweep-bearings.toml".into(),
        text: cal.to_toml_string(),
        calibration: cal.clone(),
    });
    let (r, t) = simulate_in_memory(&campaign, campaign_truth, SegmentMode::Auto, |_| {}).unwrap();
    for (c, tc) in r.conditions.iter().zip(&t.conditions) {
        let err = (c.efficiency_mean - tc.efficiency) * 100.0;
        eprintln!(
            "{:?}: error {err:.4} points, u_bearing {:.4} points",
            c.condition,
            c.u_bearing * 100.0
        );
        assert!(err.abs() < 0.02, "{err} points");
        assert!(
            !c.flags
                .contains(&chainrig::core::analyse::Flag::Extrapolated)
        );
    }
    // The chain-off holds are runs of the sweep; points_from_runs used them all.
    let rep = chainrig::io::replay::replay_file(
        &rec,
        Default::default(),
        chainrig::io::replay::ReplayHooks::default(),
    )
    .unwrap()
    .report;
    assert_eq!(points_from_runs(&rep.runs, false).0.len(), 19);
}

#[test]
fn extrapolated_tolerates_a_mean_within_the_steady_band_of_the_bound() {
    // The reference calibration covers 50..280 rpm; the steady speed band is
    // max(0.5 rpm, 1 %): 0.5 rpm at 50, 2.8 rpm at 280.
    let loaded = Plan {
        speeds: &[40.0, 50.0, 280.0, 285.0],
        torques: &[5.0],
        offsets: &[0.0],
        repeats: 2,
        run_length_s: 2.0,
        ..SMALL
    }
    .loaded();
    let (r, _) = simulate_in_memory(
        &loaded,
        Truth::realistic(61, 200.0),
        SegmentMode::Auto,
        |_| {},
    )
    .unwrap();
    let flagged: Vec<(f64, bool)> = r
        .conditions
        .iter()
        .map(|c| {
            (
                c.condition.speed_rpm,
                c.flags
                    .contains(&chainrig::core::analyse::Flag::Extrapolated),
            )
        })
        .collect();
    assert_eq!(
        flagged,
        vec![(40.0, true), (50.0, false), (280.0, false), (285.0, true)]
    );
    // The 50 rpm runs really measure around the bound, some below it.
    let at_50: Vec<f64> = r
        .runs
        .iter()
        .filter(|x| x.condition.speed_rpm == 50.0)
        .map(|x| x.speed_in_rpm)
        .collect();
    assert!(at_50.iter().all(|s| (s - 50.0).abs() < 0.5), "{at_50:?}");
}

/// `calibrate` on what is not a chain-off sweep says what it was given:
/// a test plan (runs that hold a brake torque), an imported log (no runs),
/// another tool's recording without a config (and `--config` for it), an
/// empty file. `replay` says the same of the empty file.
#[test]
fn calibrate_names_what_a_recording_that_is_not_a_sweep_holds() {
    use support::cli::{chainrig_err, chainrig_ok, fixture, s};
    let dir = scratch("calibrate-not-a-sweep");
    let out = dir.join("cal.toml");
    let plan = fixture("speed-sweep.mcap");
    let e = chainrig_err(&["calibrate", s(&plan), "--out", s(&out)]);
    assert!(
        e.contains("speed-sweep.mcap: this recording has no calibration holds: its 70 runs hold a brake torque (")
            && e.contains("so it is a test plan, not the chain-off sweep"),
        "{e}"
    );

    // The fixture's frames as a candump log, imported: no run events.
    let log = dir.join("plan.log");
    chainrig_ok(&["export", s(&plan), "--candump", s(&log)]);
    let imported = dir.join("imported.mcap");
    chainrig_ok(&["import", s(&log), "--out", s(&imported)]);
    let e = chainrig_err(&["calibrate", s(&imported), "--out", s(&out)]);
    assert!(
        e.contains("imported.mcap: this recording has no runs")
            && e.contains("--input-csv and --output-csv"),
        "{e}"
    );

    // Another tool's recording carries no config: the message names
    // --config, and calibrate has it.
    let foreign = fixture("foreign-ros2.mcap");
    let e = chainrig_err(&["calibrate", s(&foreign), "--out", s(&out)]);
    assert!(e.contains("pass --config <rig.toml>"), "{e}");
    let config = support::cli::fixture("../rig-configs/reference-rig.toml");
    let e = chainrig_err(&[
        "calibrate",
        s(&foreign),
        "--config",
        s(&config),
        "--out",
        s(&out),
    ]);
    assert!(
        e.contains("foreign-ros2.mcap: this recording has no runs"),
        "{e}"
    );

    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    for args in [
        vec!["calibrate", s(&empty), "--out", s(&out)],
        vec!["replay", s(&empty)],
    ] {
        let e = chainrig_err(&args);
        assert!(
            e.contains("empty.mcap: the file is empty (0 bytes)"),
            "{args:?}: {e}"
        );
        assert!(!e.contains("truncated"), "{e}");
    }
    assert!(!out.exists(), "nothing written");
}
