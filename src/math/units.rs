//! Unit conversions. Quantities carry their unit in their names
//! (`torque_in_nm`, `speed_in_rpm`, `speed_in_rad_s`, `t_ns`); these are the
//! only places the factors between them are written.

use std::f64::consts::PI;

pub const NS_PER_S: f64 = 1e9;

pub fn rpm_to_rad_s(speed_rpm: f64) -> f64 {
    speed_rpm * (2.0 * PI / 60.0)
}

pub fn rad_s_to_rpm(speed_rad_s: f64) -> f64 {
    speed_rad_s * (60.0 / (2.0 * PI))
}

pub fn ns_to_s(t_ns: u64) -> f64 {
    t_ns as f64 / NS_PER_S
}

/// Milliseconds of a config value to whole nanoseconds, truncated.
pub fn ms_to_ns(t_ms: f64) -> u64 {
    (t_ms * 1e6) as u64
}

pub fn s_to_ns(t_s: f64) -> u64 {
    (t_s * NS_PER_S).round() as u64
}

/// (year, month, day) of a count of days since 1970-01-01, proleptic
/// Gregorian (H. Hinnant's civil_from_days).
pub fn civil_from_days(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}
