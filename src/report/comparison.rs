//! comparison.csv: one row per campaign and condition.

use crate::report::campaign::Campaign;

pub(super) fn num(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        String::new()
    }
}

pub(super) fn comparison_csv(campaigns: &[Campaign]) -> String {
    let head = [
        "campaign",
        "source",
        "condition",
        "speed_nominal_rpm",
        "torque_nominal_nm",
        "offset_deg",
        "offset_assumed",
        "speed_in_rpm",
        "torque_out_nm",
        "efficiency_measured_pct",
        "efficiency_model_pct",
        "delta_points",
        "delta_relative_pct",
        "expanded_uncertainty_points",
        "delta_over_u",
        "verdict",
        "runs_valid",
        "runs_total",
        "calibration_extrapolated",
        "model",
        "preset",
        "damping_ns_per_m",
        "efficiency_fitted_pct",
        "delta_fitted_points",
    ];
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(head).expect("writing to memory");
    for c in campaigns {
        for x in &c.cmp.conditions {
            let f = c
                .fitted
                .as_ref()
                .and_then(|(_, f)| f.by_index(x.condition.index));
            let row = [
                c.input.label.clone(),
                c.input.source.clone(),
                x.condition.index.to_string(),
                num(x.condition.speed_rpm, 3),
                num(x.condition.torque_nm, 3),
                num(x.offset_deg, 3),
                x.offset_assumed.to_string(),
                num(x.speed_in_rpm, 4),
                num(x.torque_out_nm, 5),
                num(x.efficiency_measured * 100.0, 4),
                num(x.efficiency_model * 100.0, 4),
                num(x.delta_points, 4),
                num(x.delta_relative_percent, 4),
                num(x.expanded_uncertainty_points, 4),
                num(x.delta_over_u, 3),
                x.verdict.as_str().to_string(),
                x.runs_valid.to_string(),
                x.runs_total.to_string(),
                x.calibration_extrapolated.to_string(),
                c.cmp.model.clone(),
                c.cmp.preset.map_or(String::new(), |p| p.to_string()),
                num(c.cmp.damping_ns_per_m, 3),
                f.map_or(String::new(), |f| num(f.efficiency_model * 100.0, 4)),
                f.map_or(String::new(), |f| num(f.delta_points, 4)),
            ];
            w.write_record(&row).expect("writing to memory");
        }
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("the cells are UTF-8")
}
