//! The test plan and the calibration sweep: repeats, times, and every
//! setpoint within the rig's limits.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    let positive = |key: &str, v: f64| ch.positive(key, v);
    let p = &c.plan;
    if p.repeats == 0 {
        return bad("plan.repeats", "expected at least 1 repeat, found 0".into());
    }
    positive("plan.run_length_s", p.run_length_s)?;
    positive("plan.settle_s", p.settle_s)?;
    for (key, list) in [
        ("plan.speeds_rpm", &p.speeds_rpm),
        ("plan.torques_nm", &p.torques_nm),
        ("plan.offsets_deg", &p.offsets_deg),
    ] {
        if list.is_empty() {
            return bad(key, "expected a non-empty list".into());
        }
        if let Some(v) = list.iter().find(|v| !v.is_finite()) {
            return bad(key, format!("expected finite numbers, found {v}"));
        }
    }
    // Every setpoint the plans ask for must be one the rig may run.
    let within = |key: &str, list: &[f64], what: &str, limit: &str, max: f64| match list
        .iter()
        .position(|&v| !(v.is_finite() && v > 0.0 && v <= max))
    {
        Some(i) => bad(
            &format!("{key}[{i}]"),
            format!("expected 0 < {what} <= {limit} ({max}), found {}", list[i]),
        ),
        None => Ok(()),
    };
    let max_speed = c.limits.max_speed_rpm;
    within(
        "plan.speeds_rpm",
        &p.speeds_rpm,
        "speed",
        "limits.max_speed_rpm",
        max_speed,
    )?;
    let cal = &c.calibration;
    positive("calibration.hold_s", cal.hold_s)?;
    if cal.speeds_rpm.len() < 2 {
        return bad(
            "calibration.speeds_rpm",
            format!(
                "expected at least 2 speeds to fit a drag law, found {}",
                cal.speeds_rpm.len()
            ),
        );
    }
    within(
        "calibration.speeds_rpm",
        &cal.speeds_rpm,
        "speed",
        "limits.max_speed_rpm",
        max_speed,
    )?;
    within(
        "plan.torques_nm",
        &p.torques_nm,
        "torque",
        "limits.max_torque_nm",
        c.limits.max_torque_nm,
    )?;
    Ok(())
}
