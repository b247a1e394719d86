//! Unit conversions. Quantities carry their unit in their names
//! (`torque_in_nm`, `speed_in_rpm`, `speed_in_rad_s`, `t_ns`); these are the
//! only places the factors between them are written. Where a factor is
//! applied inline, it is one of these constants, spelled so that the
//! arithmetic (multiply or divide) is the one the code always did.

use std::f64::consts::PI;

/// Nanoseconds in a second.
pub const NS_PER_S: f64 = 1e9;
/// Seconds in a nanosecond.
pub const S_PER_NS: f64 = 1e-9;
/// Nanoseconds in a millisecond.
pub const NS_PER_MS: f64 = 1e6;
/// Milliseconds in a nanosecond.
pub const MS_PER_NS: f64 = 1e-6;
/// Nanoseconds in a day.
pub const NS_PER_DAY: f64 = 86_400e9;
/// Seconds in a minute.
pub const S_PER_MIN: f64 = 60.0;
/// Integer forms, for splitting timestamps into seconds and fractions.
pub const NS_PER_S_U64: u64 = 1_000_000_000;
/// Nanoseconds in a microsecond, as an integer.
pub const NS_PER_US_U64: u64 = 1_000;

/// A speed in rpm as rad/s.
pub fn rpm_to_rad_s(speed_rpm: f64) -> f64 {
    speed_rpm * (2.0 * PI / S_PER_MIN)
}

/// A speed in rad/s as rpm.
pub fn rad_s_to_rpm(speed_rad_s: f64) -> f64 {
    speed_rad_s * (S_PER_MIN / (2.0 * PI))
}

/// A time in ns (since the epoch, or a span) as seconds.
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

/// `x.round()` (half away from zero), bit for bit, without the libm call
/// that baseline x86-64 makes of it (no SSE4.1 `roundsd`): the revolution
/// count's angle wrap runs it once per sample, and the call cost more than
/// the wrap around it. Falls back to `round` where the integer route is
/// not exact (beyond ±2⁵², and NaN or infinities).
#[inline(always)]
pub fn round(x: f64) -> f64 {
    const EXACT: f64 = 4_503_599_627_370_496.0; // 2^52: every f64 above is whole
    // Infinities are caught by the bound, NaN by its own test.
    if x.abs() >= EXACT || x.is_nan() {
        return x.round();
    }
    // Truncation toward zero, exact here; `x - t` is exact too (|x − t| < 1
    // and t shares x's exponent or is zero).
    let t = x as i64 as f64;
    let frac = x - t;
    let r = if frac >= 0.5 {
        t + 1.0
    } else if frac <= -0.5 {
        t - 1.0
    } else {
        t
    };
    // round(−0.3) is −0.0: the result always has x's sign.
    r.copysign(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(x: f64) {
        assert_eq!(round(x).to_bits(), x.round().to_bits(), "round({x:e})");
    }

    #[test]
    fn round_matches_f64_round_at_the_edges() {
        let edges = [
            0.0,
            0.5,
            1.5,
            2.5,
            0.49999999999999994,
            0.5000000000000001,
            1.0 - f64::EPSILON / 2.0,
            f64::MIN_POSITIVE,
            5e-324,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            9_007_199_254_740_993.0,
            f64::MAX,
            f64::INFINITY,
            f64::NAN,
        ];
        for x in edges {
            same(x);
            same(-x);
        }
        // Every half step and its neighbours over the range the angle wrap sees.
        for k in -4000..=4000 {
            let h = f64::from(k) * 0.5;
            for x in [h, h.next_up(), h.next_down()] {
                same(x);
            }
        }
    }

    proptest! {
        #[test]
        fn round_matches_f64_round(bits in any::<u64>(), small in -1e6f64..1e6) {
            same(f64::from_bits(bits));
            same(small);
            same(small / 360.0);
        }
    }
}
