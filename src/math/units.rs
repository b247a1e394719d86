//! Unit conversions. Quantities carry their unit in their names
//! (`torque_in_nm`, `speed_in_rpm`, `speed_in_rad_s`, `t_ns`); these are the
//! only places the factors between them are written. Where a factor is
//! applied inline, it is one of these constants, spelled so that the
//! arithmetic (multiply or divide) is the one the code always did.

use std::f64::consts::PI;

pub const NS_PER_S: f64 = 1e9;
pub const S_PER_NS: f64 = 1e-9;
pub const NS_PER_MS: f64 = 1e6;
pub const MS_PER_NS: f64 = 1e-6;
pub const NS_PER_DAY: f64 = 86_400e9;
pub const S_PER_MIN: f64 = 60.0;
/// Integer forms, for splitting timestamps into seconds and fractions.
pub const NS_PER_S_U64: u64 = 1_000_000_000;
pub const NS_PER_US_U64: u64 = 1_000;

pub fn rpm_to_rad_s(speed_rpm: f64) -> f64 {
    speed_rpm * (2.0 * PI / S_PER_MIN)
}

pub fn rad_s_to_rpm(speed_rad_s: f64) -> f64 {
    speed_rad_s * (S_PER_MIN / (2.0 * PI))
}

pub fn ns_to_s(t_ns: u64) -> f64 {
    t_ns as f64 / NS_PER_S
}

/// Milliseconds of a config value to whole nanoseconds, truncated.
pub fn ms_to_ns(t_ms: f64) -> u64 {
    (t_ms * NS_PER_MS) as u64
}

/// Seconds to the nearest nanosecond.
pub fn s_to_ns(t_s: f64) -> u64 {
    (t_s * NS_PER_S).round() as u64
}
