//! `[safety]`: the checks' limits, the ramps, and the command rate with
//! the watchdog, command-gap and disable timeouts it bounds.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    let positive = |key: &str, v: f64| ch.positive(key, v);
    let sf = &c.safety;
    for (key, v) in [
        ("safety.stale_abort_ms", sf.stale_abort_ms),
        ("safety.ratio_abort_percent", sf.ratio_abort_percent),
        ("safety.ratio_block_ms", sf.ratio_block_ms),
        ("safety.ratio_min_speed_rpm", sf.ratio_min_speed_rpm),
        ("safety.speed_ramp_rpm_per_s", sf.speed_ramp_rpm_per_s),
        ("safety.torque_ramp_nm_per_s", sf.torque_ramp_nm_per_s),
        (
            "safety.stop_speed_ramp_rpm_per_s",
            sf.stop_speed_ramp_rpm_per_s,
        ),
        ("safety.stop_timeout_s", sf.stop_timeout_s),
        ("safety.steady_timeout_s", sf.steady_timeout_s),
        ("daemon.bitrate_bit_s", c.daemon.bitrate_bit_s),
        (
            "daemon.recorder_stall_abort_ms",
            c.daemon.recorder_stall_abort_ms,
        ),
        ("daemon.handshake_timeout_s", c.daemon.handshake_timeout_s),
        ("daemon.idle_timeout_s", c.daemon.idle_timeout_s),
    ] {
        positive(key, v)?;
    }
    // The drive and brake stop after 200 ms without a command: one lost
    // frame must not trip them.
    if !(sf.command_rate_hz.is_finite() && sf.command_rate_hz >= 10.0) {
        return bad(
            "safety.command_rate_hz",
            format!(
                "expected at least 10 Hz (the watchdogs trip after 200 ms), found {}",
                sf.command_rate_hz
            ),
        );
    }
    let period_ms = 1000.0 / sf.command_rate_hz;
    if !(sf.actuator_watchdog_ms.is_finite() && sf.actuator_watchdog_ms >= 4.0 * period_ms) {
        return bad(
            "safety.actuator_watchdog_ms",
            format!(
                "expected at least four command periods ({:.0} ms), found {}",
                4.0 * period_ms,
                sf.actuator_watchdog_ms
            ),
        );
    }
    if !(sf.command_gap_abort_ms.is_finite()
        && sf.command_gap_abort_ms >= 2.0 * period_ms
        && sf.command_gap_abort_ms < sf.actuator_watchdog_ms)
    {
        return bad(
            "safety.command_gap_abort_ms",
            format!(
                "expected at least two command periods ({:.0} ms) and under the actuators' {} ms watchdog (safety.actuator_watchdog_ms), found {}",
                2.0 * period_ms,
                sf.actuator_watchdog_ms,
                sf.command_gap_abort_ms
            ),
        );
    }
    if !(sf.disable_timeout_ms.is_finite() && sf.disable_timeout_ms >= 2.0 * period_ms) {
        return bad(
            "safety.disable_timeout_ms",
            format!(
                "expected at least two command periods ({:.0} ms), found {}",
                2.0 * period_ms,
                sf.disable_timeout_ms
            ),
        );
    }
    Ok(())
}
