//! The measurement's own numbers: the interfaces and frame rate, the
//! transducers' data sheets, the steady-state and validity limits, the
//! grouping and the rig's limits.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    let positive = |key: &str, v: f64| ch.positive(key, v);
    if c.can.interfaces.is_empty() {
        return bad(
            "can.interfaces",
            "expected at least one interface name".into(),
        );
    }
    positive("can.transducer_rate_hz", c.can.transducer_rate_hz)?;
    for (key, sheet) in [
        ("transducers.torque_in", &c.transducers.torque_in),
        ("transducers.torque_out", &c.transducers.torque_out),
        ("transducers.speed_in", &c.transducers.speed_in),
        ("transducers.speed_out", &c.transducers.speed_out),
    ] {
        positive(&format!("{key}.rated_capacity"), sheet.rated_capacity)?;
        if !(sheet.accuracy_percent.is_finite() && sheet.accuracy_percent >= 0.0) {
            return bad(
                &format!("{key}.accuracy_percent"),
                format!(
                    "expected a percentage >= 0, found {}",
                    sheet.accuracy_percent
                ),
            );
        }
    }
    let s = &c.steady;
    positive("steady.block_s", s.block_s)?;
    positive("steady.settle_s", s.settle_s)?;
    positive("steady.standstill_rpm", s.standstill_rpm)?;
    positive("validity.stale_timeout_ms", c.validity.stale_timeout_ms)?;
    positive(
        "validity.ratio_tolerance_percent",
        c.validity.ratio_tolerance_percent,
    )?;
    positive("grouping.speed_round_rpm", c.grouping.speed_round_rpm)?;
    positive("grouping.torque_round_nm", c.grouping.torque_round_nm)?;
    positive("limits.max_speed_rpm", c.limits.max_speed_rpm)?;
    positive("limits.max_torque_nm", c.limits.max_torque_nm)?;
    Ok(())
}
