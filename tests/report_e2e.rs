//! `chainrig report`, `model` and their errors, end to end through the built
//! binary on small simulated recordings. The numbers are checked against
//! the model evaluated here, independently of the report's code.

mod support;

use std::collections::BTreeMap;

use chainrig::config::RigConfig;
use chainrig::model::{EfficiencyModel, OperatingPoint, ZhangTak};
use chainrig::sim::rig::Truth;
use support::cli::{
    FIXTURE_PLOTS, chainrig, chainrig_err, chainrig_ok, f, read_csv, report_on_fixtures, s, scratch,
};
use support::rig::{Plan, RATE_HZ, SMALL, record, reference};

fn model_of(c: &RigConfig) -> ZhangTak {
    ZhangTak::new(c.chain.clone(), c.model).unwrap()
}

fn eta_pct(m: &ZhangTak, speed: f64, torque: f64, offset: f64) -> f64 {
    m.predict(&OperatingPoint::new(
        speed,
        torque,
        offset,
        m.geometry.damping_ns_per_m,
    ))
    .unwrap()
    .efficiency
        * 100.0
}

/// A comparison.csv row's measured operating point: speed, torque, offset.
fn measured_point(r: &BTreeMap<String, String>) -> (f64, f64, f64) {
    (
        f(r, "speed_in_rpm"),
        f(r, "torque_out_nm"),
        f(r, "offset_deg"),
    )
}

/// `m` at a comparison.csv row's measured point is the row's `column`
/// (the CSV rounds inputs to 4–5 decimals and η to 4); returns that η.
fn assert_row_is(m: &ZhangTak, r: &BTreeMap<String, String>, column: &str) -> f64 {
    let (n, t, g) = measured_point(r);
    let eta = eta_pct(m, n, t, g);
    assert!(
        (eta - f(r, column)).abs() < 2e-4,
        "{} condition {}: {column} {eta} vs {}",
        r["campaign"],
        r["condition"],
        r[column]
    );
    eta
}

/// min–max |Δ| (points) of the rows grouped by `key`, for sweeps of 2+ rows.
fn ranges(rows: &[BTreeMap<String, String>], fixed: &str) -> Vec<((String, String), (f64, f64))> {
    let mut groups: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((r[fixed].clone(), r["offset_deg"].clone()))
            .or_default()
            .push(f(r, "delta_points").abs());
    }
    groups
        .into_iter()
        .filter(|(_, v)| v.len() >= 2)
        .map(|(k, v)| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            (k, (lo, hi))
        })
        .collect()
}

fn plain(x: &str) -> String {
    let v: f64 = x.parse().unwrap();
    chainrig::model::compare::fmt_num(v)
}

#[test]
fn report_on_a_recording_compares_at_the_measured_point_and_says_what_it_knows() {
    let dir = scratch("report-e2e");
    let loaded = SMALL.loaded();
    let mut truth = Truth::realistic(11, RATE_HZ);
    truth.fault_run = Some((1, 0));
    let rec = dir.join("campaign.mcap");
    record(&loaded, truth, &rec);
    let out = dir.join("out");
    chainrig_ok(&["report", s(&rec), "--out", s(&out)]);

    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let rows = read_csv(&out.join("comparison.csv"));
    assert_eq!(rows.len(), 12, "3 speeds × 2 torques × 2 offsets");

    // Per condition: the model at the measured point, Δ and the verdict.
    let model = model_of(&loaded.config);
    let mut off_nominal = 0;
    for r in &rows {
        let eta = assert_row_is(&model, r, "efficiency_model_pct");
        let g = f(r, "offset_deg");
        let delta = f(r, "efficiency_measured_pct") - eta;
        assert!((delta - f(r, "delta_points")).abs() < 3e-4);
        assert!((delta / eta * 100.0 - f(r, "delta_relative_pct")).abs() < 3e-4);
        let u = f(r, "expanded_uncertainty_points");
        let want = if delta.abs() <= u {
            "consistent"
        } else {
            "significant"
        };
        assert_eq!(r["verdict"], want, "condition {}", r["condition"]);
        let at_nominal = eta_pct(
            &model,
            f(r, "speed_nominal_rpm"),
            f(r, "torque_nominal_nm"),
            g,
        );
        if (at_nominal - eta).abs() > 5e-3 {
            off_nominal += 1;
        }
        assert_eq!(r["preset"], "zhang-tak-2020");
        assert_eq!(
            r["calibration_extrapolated"],
            (f(r, "speed_nominal_rpm") < 50.0).to_string()
        );
    }
    // The bearing-corrected output torque sits ~0.03 N·m above the brake's
    // setpoint: evaluating at the nominal point would give other numbers.
    assert_eq!(off_nominal, 12);

    // Error ranges per sweep, recomputed from the CSV rows.
    let speed = ranges(&rows, "torque_nominal_nm");
    let torque = ranges(&rows, "speed_nominal_rpm");
    assert_eq!(speed.len(), 4);
    assert_eq!(torque.len(), 6);
    for (sweep, unit, found) in [("speed", "N·m", &speed), ("torque", "rpm", &torque)] {
        for ((fixed, g), (lo, hi)) in found {
            let line = format!("| {sweep} sweep, {} {unit}, {}° |", plain(fixed), plain(g));
            let row = md
                .lines()
                .find(|l| l.contains(&line))
                .unwrap_or_else(|| panic!("{line}"));
            assert!(
                row.contains(&format!("| {lo:.2}–{hi:.2} |")),
                "{row} vs {lo:.2}–{hi:.2}"
            );
        }
    }
    let all: Vec<f64> = rows.iter().map(|r| f(r, "delta_points").abs()).collect();
    let (lo, hi) = (
        all.iter().copied().fold(f64::INFINITY, f64::min),
        all.iter().copied().fold(0.0, f64::max),
    );
    assert!(
        md.contains(&format!("{lo:.2}–{hi:.2} percentage points")),
        "paper-form sentence with {lo:.2}–{hi:.2}"
    );

    // The plots, each an inline SVG with an id and a title.
    let ids = [
        "eta-speed-5",
        "delta-speed-5",
        "eta-speed-9",
        "delta-speed-9",
        "eta-torque-40",
        "delta-torque-40",
        "eta-torque-60",
        "delta-torque-60",
        "eta-torque-80",
        "delta-torque-80",
        "bearing-1-input",
        "bearing-1-input-residuals",
        "bearing-1-output",
        "bearing-1-output-residuals",
    ];
    assert_eq!(html.matches("<svg ").count(), ids.len());
    for id in ids {
        assert!(html.contains(&format!("<svg id=\"{id}\"")), "{id}");
        assert!(html.contains(&format!("<title id=\"{id}-title\">")), "{id}");
    }
    // Self-contained: no scripts, no external styles, fonts or images; the
    // only "http" is the SVG namespace name, which is never fetched.
    for bad in ["<script", "<link", "@import", "url(", "<img", "<iframe"] {
        assert!(!html.contains(bad), "report.html contains {bad}");
    }
    assert_eq!(html.matches("https:").count(), 0);
    assert_eq!(
        html.matches("http:").count(),
        html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count()
    );
    assert!(html.contains("Content-Security-Policy"));

    // Notes: the offset trend of the printed equations, computed here.
    let e: Vec<f64> = [0.0, 1.0, 2.0, 3.0]
        .iter()
        .map(|&g| eta_pct(&model, 60.0, 7.0, g))
        .collect();
    let trend = format!(
        "(zhang-tak-2020, at 60 rpm, 7 N·m, D = 60 N·s/m): η = {:.3} % at 0°, {:.3} % at 1°, \
         {:.3} % at 2°, {:.3} % at 3°",
        e[0], e[1], e[2], e[3]
    );
    assert!(md.contains(&trend), "offset trend: {trend}");
    assert!(e[1] < e[0] && e[3] > e[1], "the model's own trend changed");
    assert!(md.contains(&format!(
        "From 0° to 1° η falls by {:.4} points",
        e[0] - e[1]
    )));
    assert!(md.contains(&format!(
        "from 1° to 3° it rises by {:.4} points",
        e[3] - e[1]
    )));
    assert!(md.contains("not what its equations give"));
    // The measured offset effect beside it, from the CSV.
    let mean_diff = |col: &str| {
        let mut d = Vec::new();
        for a in rows.iter().filter(|r| r["offset_deg"] == "2.000") {
            let b = rows
                .iter()
                .find(|b| {
                    b["offset_deg"] == "0.000"
                        && b["speed_nominal_rpm"] == a["speed_nominal_rpm"]
                        && b["torque_nominal_nm"] == a["torque_nominal_nm"]
                })
                .unwrap();
            d.push(f(a, col) - f(b, col));
        }
        d.iter().sum::<f64>() / d.len() as f64
    };
    let measured = format!(
        "η at 2° minus η at 0° over 6 condition(s): measured {:+.3} points, model {:+.3} points",
        mean_diff("efficiency_measured_pct"),
        mean_diff("efficiency_model_pct")
    );
    assert!(md.contains(&measured), "{measured}");

    // Known defects, invalid runs, extrapolated calibration.
    for s in [
        "9.37 rad/s",
        "64.78 mm",
        "50–280 rpm",
        "center-distance",
        "981 N·m",
    ] {
        assert!(md.contains(s), "known defect '{s}' missing");
    }
    assert!(md.contains("35 of 36 runs valid"), "one faulted run");
    assert!(
        md.contains("condition 1 (60 rpm, 5 N·m, 0°) repeat 0: sensor_fault"),
        "invalid run and why"
    );
    assert!(md.contains("extrapolated calibration (speed outside its range) in 4 condition(s)"));
    let fig = html
        .split("<figure id=\"fig-bearing-1-input\">")
        .nth(1)
        .unwrap();
    let caption = fig.split("<figcaption>").nth(1).unwrap();
    assert!(
        caption.starts_with("Fitted drag T_b(ω) of the input support bearings")
            && caption.contains("calibrated over 50–280 rpm")
            && caption.contains("outside the calibration"),
        "{}",
        &caption[..300]
    );
    assert!(fig.contains(">\nextrapolated\n</text>"));

    // The residuals of the calibration in force, recomputed from its points.
    let fit = &loaded.bearings.as_ref().unwrap().calibration.input;
    let worst = fit
        .points
        .iter()
        .map(|p| (p[1] - fit.torque_nm(chainrig::math::units::rpm_to_rad_s(p[0]))).abs())
        .fold(0.0, f64::max);
    let caption = html
        .split("<figure id=\"fig-bearing-1-input-residuals\">")
        .nth(1)
        .unwrap()
        .split("<figcaption>")
        .nth(1)
        .unwrap();
    let want = format!(
        "{} points): residual SD {} N·m, largest |residual| {} N·m",
        fit.points.len(),
        chainrig::report::fmt_sig(fit.residual_sd_nm),
        chainrig::report::fmt_sig(worst)
    );
    assert!(caption.contains(&want), "{want} in {}", &caption[..240]);
    // Tare: the zero found is the rig's true zero offset, within 4 u; the
    // drift over the short campaign stays below its limit.
    let row = md
        .lines()
        .skip_while(|l| !l.starts_with("## Tare and zero drift"))
        .find(|l| l.starts_with("| ") && !l.contains("input zero"))
        .expect("a tare row");
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let (z, u) = cells[2].split_once(" ± ").unwrap();
    let (z, u): (f64, f64) = (z.parse().unwrap(), u.parse().unwrap());
    let true_zero = Truth::realistic(11, RATE_HZ).noise.zero_in_nm;
    assert!(
        (z - true_zero).abs() < 4.0 * u,
        "input zero {z} ± {u}, truth {true_zero}"
    );
    assert_eq!(cells.last(), Some(&""));
    assert_eq!(cells[cells.len() - 2], "ok", "{row}");

    // Deterministic: the same input gives the same bytes.
    let again = dir.join("again");
    chainrig_ok(&["report", s(&rec), "--out", s(&again)]);
    for name in ["report.html", "report.md", "comparison.csv"] {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(again.join(name)).unwrap(),
            "{name} differs between two runs"
        );
    }
}

#[test]
fn two_chains_side_by_side_and_a_results_json_input() {
    let dir = scratch("report-two");
    let a_cfg = SMALL.loaded();
    let b_cfg = SMALL.config(|c| {
        c.rig.name = "chain-b-rig".into();
        c.chain.mu1 = 0.12;
        c.chain.mu2 = 0.12;
        c.chain.damping_ns_per_m = 80.0;
    });
    let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    record(&a_cfg, Truth::realistic(31, RATE_HZ), &a);
    record(&b_cfg, Truth::realistic(32, RATE_HZ), &b);
    let out = dir.join("out");
    chainrig_ok(&[
        "report",
        s(&a),
        s(&b),
        "--labels",
        "chain-A,chain-B",
        "--out",
        s(&out),
    ]);
    let rows = read_csv(&out.join("comparison.csv"));
    assert_eq!(rows.len(), 24);
    let (ma, mb) = (model_of(&a_cfg.config), model_of(&b_cfg.config));
    for r in &rows {
        let (own, other) = match r["campaign"].as_str() {
            "chain-A" => (&ma, &mb),
            "chain-B" => (&mb, &ma),
            x => panic!("unexpected campaign {x}"),
        };
        // Each campaign is compared with its own chain's model.
        assert_row_is(own, r, "efficiency_model_pct");
        let (n, t, g) = measured_point(r);
        assert!((eta_pct(other, n, t, g) - f(r, "efficiency_model_pct")).abs() > 0.1);
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    // Both campaigns on one plot: legend entries of both, and B's own model curves.
    let svg = html
        .split("<svg id=\"eta-speed-5\"")
        .nth(1)
        .unwrap()
        .split("</svg>")
        .next()
        .unwrap();
    for label in [
        "chain-A measured γ = 0° (95 % CI)",
        "chain-B measured γ = 2° (95 % CI)",
        "chain-A model γ = 0°",
        "chain-B model γ = 2°",
    ] {
        assert!(svg.contains(label), "legend entry '{label}'");
    }
    assert!(html.contains("<td>chain-A</td><td>a.mcap</td>"));
    assert!(html.contains("<td>chain-B</td><td>b.mcap</td>"));
    // One calibration, used by both: one pair of bearing plots (and their residuals).
    assert_eq!(html.matches("<svg id=\"bearing-").count(), 4);
    assert_eq!(html.matches("<svg id=\"bearing-2").count(), 0);
    assert!(html.contains("(used by chain-A, chain-B)"));

    // results.json from `replay --out` gives the same comparison as the recording.
    let replayed = dir.join("replayed-a");
    chainrig_ok(&["replay", s(&a), "--out", s(&replayed), "--quiet"]);
    let out_json = dir.join("out-json");
    chainrig_ok(&[
        "report",
        s(&replayed.join("results.json")),
        "--config",
        "rig-configs/reference-rig.toml",
        "--out",
        s(&out_json),
    ]);
    let from_json = read_csv(&out_json.join("comparison.csv"));
    let from_mcap: Vec<_> = rows.iter().filter(|r| r["campaign"] == "chain-A").collect();
    assert_eq!(from_json.len(), from_mcap.len());
    for (j, m) in from_json.iter().zip(from_mcap) {
        assert_eq!(j["campaign"], "replayed-a", "label from the directory name");
        for (k, v) in j {
            if k != "campaign" && k != "source" {
                assert_eq!(v, &m[k], "{k}");
            }
        }
    }
}

/// `chainrig model` with `model` options at the paper's worked point
/// alone (60 rpm, 7 N·m, 0°, D = 60 N·s/m), written to `out`.
fn model_at_the_worked_point(model: &[&str], out: &std::path::Path) {
    let mut args = vec!["model"];
    args.extend_from_slice(model);
    args.extend_from_slice(&[
        "--speeds",
        "60",
        "--torques",
        "7",
        "--offsets",
        "0",
        "--damping",
        "60",
        "--out",
        s(out),
        "--quiet",
    ]);
    chainrig_ok(&args);
}

#[test]
fn model_command_writes_the_paper_grid_and_the_map_model() {
    let dir = scratch("model-cmd");
    let grid = dir.join("grid.csv");
    let stdout = chainrig_ok(&["model", "--out", s(&grid)]);
    assert!(stdout.starts_with("model zhang-tak, preset zhang-tak-2020 over 300 points"));
    let rows = read_csv(&grid);
    assert_eq!(rows.len(), 5 * 5 * 4 * 3);
    let worked = rows
        .iter()
        .find(|r| {
            r["speed_in_rpm"] == "60"
                && r["torque_out_nm"] == "7"
                && r["offset_deg"] == "0"
                && r["damping_ns_per_m"] == "60"
        })
        .unwrap();
    assert_eq!(format!("{:.2}", f(worked, "efficiency_pct")), "91.76");
    assert_eq!(format!("{:.1}", f(worked, "tension_n")), "112.1");
    assert_eq!(worked["offset_formula"], "eq12");
    let share: f64 = ["loss_pin_share", "loss_bush_share", "loss_damping_share"]
        .iter()
        .map(|k| f(worked, k))
        .sum();
    assert!((share - 1.0).abs() < 1e-12);

    let one = dir.join("one.json");
    model_at_the_worked_point(&["--preset", "literal-si"], &one);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&one).unwrap()).unwrap();
    let p = &v["predictions"][0];
    assert_eq!(p["preset"], "literal-si");
    // σ̇ in rad/s: 2π times the damping loss of the default reading.
    assert!(p["efficiency"].as_f64().unwrap() < f(worked, "efficiency_pct") / 100.0 - 0.05);

    let map = dir.join("vendor.csv");
    std::fs::write(
        &map,
        "speed_rpm,torque_nm,efficiency_percent\n40,5,90\n40,9,94\n80,5,86\n80,9,90\n",
    )
    .unwrap();
    let m = dir.join("map.csv");
    model_at_the_worked_point(&["--map", s(&map)], &m);
    let r = read_csv(&m);
    assert_eq!(r[0]["model"], "efficiency-map:vendor.csv");
    assert!((f(&r[0], "efficiency_pct") - 90.0).abs() < 1e-9);
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = scratch("report-errors");
    let reference = "rig-configs/reference-rig.toml";
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"tool\": \"something else\"}").unwrap();
    let e = chainrig_err(&["report", s(&bad), "--config", reference, "--out", s(&dir)]);
    assert!(
        e.contains("bad.json: not a chainrig results.json")
            && e.contains("missing field `completeness`"),
        "{e}"
    );
    let e = chainrig_err(&["report", s(&bad), "--out", s(&dir), "--config", "nope.toml"]);
    assert!(e.contains("nope.toml: cannot read"), "{e}");

    // A valid results.json without a config: no geometry to compare with.
    let loaded = Plan {
        speeds: &[60.0],
        torques: &[7.0],
        offsets: &[0.0],
        repeats: 2,
        ..SMALL
    }
    .loaded();
    let rec = dir.join("one.mcap");
    record(&loaded, Truth::realistic(5, RATE_HZ), &rec);
    let replayed = dir.join("one");
    chainrig_ok(&["replay", s(&rec), "--out", s(&replayed), "--quiet"]);
    let results = replayed.join("results.json");
    let e = chainrig_err(&["report", s(&results), "--out", s(&dir)]);
    assert!(
        e.contains(
            "results.json: a results.json carries no chain geometry; pass --config rig.toml"
        ),
        "{e}"
    );
    // One condition cannot separate μ from D.
    let e = chainrig_err(&["fit", s(&results), "--config", reference]);
    assert!(e.contains("1 usable conditions for 2 parameters"), "{e}");
    // The report still comes out, and says why it has no fitted model.
    let out = dir.join("unfit");
    let run = chainrig(&["report", s(&rec), "--fit", "--out", s(&out)]);
    assert!(run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("warning: one: no fit drawn"));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("no fitted model: 1 usable conditions for 2 parameters"),
        "{md}"
    );
    let e = chainrig_err(&["fit", s(&rec), "--free", "friction"]);
    assert!(
        e.contains("unknown fit parameter 'friction', expected one of: mu, mu1, mu2, damping"),
        "{e}"
    );

    let e = chainrig_err(&["model", "--preset", "zhang", "--quiet"]);
    assert!(
        e.contains("invalid value 'zhang' for '--preset <PRESET>'")
            && e.contains("[possible values: zhang-tak-2020, literal-si, per-revolution]"),
        "{e}"
    );
    let e = chainrig_err(&["report", s(&rec), "--preset", "si", "--out", s(&dir)]);
    assert!(
        e.contains("invalid value 'si' for '--preset <PRESET>'"),
        "{e}"
    );
    let e = chainrig_err(&["model", "--speeds", "80:40:10", "--quiet"]);
    assert!(
        e.contains("--speeds: '80:40:10': '80:40:10' is empty: start 80 is above stop 40"),
        "{e}"
    );
    let e = chainrig_err(&["model", "--torques", ",", "--quiet"]);
    assert!(e.contains("--torques: ',': empty grid"), "{e}");
    let e = chainrig_err(&["model", "--contact-factor", "cubic", "--quiet"]);
    assert!(
        e.contains("invalid value 'cubic' for '--contact-factor <CONTACT_FACTOR>'")
            && e.contains("[possible values: sqrt, square]"),
        "{e}"
    );
    let e = chainrig_err(&["model", "--out", s(&dir.join("grid.txt")), "--quiet"]);
    assert!(e.contains("expected a file ending in .csv or .json"), "{e}");
    let e = chainrig_err(&["report", s(&dir.join("missing.mcap")), "--out", s(&dir)]);
    assert!(e.contains("missing.mcap: no such file"), "{e}");
    let e = chainrig_err(&["report", s(&rec), "--labels", "a,b", "--out", s(&dir)]);
    assert!(e.contains("--labels: 2 labels for 1 inputs"), "{e}");
}

#[test]
fn report_on_the_committed_fixtures_with_the_fitted_model() {
    let dir = scratch("report-fixtures");
    let out = dir.join("out");
    report_on_fixtures(&out);
    let rows = read_csv(&out.join("comparison.csv"));
    assert_eq!(
        rows.len(),
        15,
        "5 speeds × 2 offsets + 5 torques × 1 offset"
    );
    let model = model_of(&reference().config);

    // `chainrig fit` on each fixture alone is what the report drew.
    for (label, file) in [
        ("speed-sweep", "fixtures/speed-sweep.mcap"),
        ("torque-sweep", "fixtures/torque-sweep.mcap"),
    ] {
        let fit_json = dir.join(format!("{label}.json"));
        chainrig_ok(&["fit", file, "--out", s(&fit_json)]);
        let fit: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&fit_json).unwrap()).unwrap();
        let mut fitted = model.clone();
        for p in fit["parameters"].as_array().unwrap() {
            let v = p["value"].as_f64().unwrap();
            match p["name"].as_str().unwrap() {
                "mu" => {
                    fitted.geometry.mu1 = v;
                    fitted.geometry.mu2 = v;
                }
                "damping" => fitted.geometry.damping_ns_per_m = v,
                other => panic!("unexpected parameter {other}"),
            }
        }
        let mine: Vec<_> = rows.iter().filter(|r| r["campaign"] == label).collect();
        let n_conditions = if label == "speed-sweep" { 10 } else { 5 };
        assert_eq!(mine.len(), n_conditions);
        let mut sq_before = 0.0;
        let mut sq_after = 0.0;
        for r in mine {
            assert_row_is(&model, r, "efficiency_model_pct");
            assert_row_is(&fitted, r, "efficiency_fitted_pct");
            sq_before += f(r, "delta_points").powi(2);
            sq_after += f(r, "delta_fitted_points").powi(2);
        }
        let rms = |sq: f64| (sq / n_conditions as f64).sqrt();
        assert!(
            (rms(sq_before) - fit["residual_rms_points_before"].as_f64().unwrap()).abs() < 1e-3
        );
        assert!((rms(sq_after) - fit["residual_rms_points_after"].as_f64().unwrap()).abs() < 1e-3);
        assert!(rms(sq_after) < rms(sq_before));
    }

    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for id in FIXTURE_PLOTS {
        assert!(html.contains(&format!("<svg id=\"{id}\"")), "{id}");
    }
    assert_eq!(html.matches("<svg ").count(), 8);
    assert!(md.contains("## Fitted parameters"));
    assert!(md.contains("speed-sweep: over the speed sweeps the error range"));
    assert!(md.contains("torque-sweep: over the torque sweeps the error range"));
    assert!(md.contains("| speed-sweep | all speed sweeps |"));
    assert!(md.contains("| torque-sweep | all torque sweeps |"));

    let again = dir.join("again");
    report_on_fixtures(&again);
    for name in ["report.html", "report.md", "comparison.csv"] {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(again.join(name)).unwrap(),
            "{name} differs between two runs"
        );
    }
}
