//! `/rig/signals` between plans. The pipeline makes signal points only
//! while a plan runs, so a Foxglove layout's plots would stand empty while
//! the rig waits; the control loop's housekeeping offers the last raw
//! transducer cycle instead, at its own rate (10 Hz, as the dashboard's
//! live points). No recording is open between plans: these go to Foxglove
//! only.

use crate::core::pipeline::SignalPoint;
use crate::core::samples::Sample;
use crate::math::units::{S_PER_NS, rpm_to_rad_s};

/// What was offered so far between plans.
#[derive(Debug, Default)]
pub(super) struct IdleSignals {
    /// The first idle point's cycle: idle times count from it.
    origin_ns: Option<u64>,
    /// The last cycle offered: the same cycle is not offered twice.
    last_ns: Option<u64>,
}

impl IdleSignals {
    /// `s` as a signal point, unless it was offered already.
    pub(super) fn point(&mut self, s: &Sample) -> Option<SignalPoint> {
        if self.last_ns == Some(s.t_ns) {
            return None;
        }
        self.last_ns = Some(s.t_ns);
        let origin = *self.origin_ns.get_or_insert(s.t_ns);
        let power_in_w = s.torque_in_nm * rpm_to_rad_s(s.speed_in_rpm);
        let power_out_w = s.torque_out_nm * rpm_to_rad_s(s.speed_out_rpm);
        Some(SignalPoint {
            t_session_s: s.t_ns.saturating_sub(origin) as f64 * S_PER_NS,
            torque_in_nm: s.torque_in_nm,
            torque_out_nm: s.torque_out_nm,
            speed_in_rpm: s.speed_in_rpm,
            speed_out_rpm: s.speed_out_rpm,
            power_in_w,
            power_out_w,
            efficiency: if power_in_w.abs() > 1e-9 {
                power_out_w / power_in_w
            } else {
                0.0
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_ns: u64, speed_in_rpm: f64) -> Sample {
        Sample {
            t_ns,
            torque_in_nm: 2.0,
            torque_out_nm: 3.5,
            speed_in_rpm,
            speed_out_rpm: speed_in_rpm / 2.0,
            angle_in_deg: 0.0,
            angle_out_deg: 0.0,
            status: 0,
        }
    }

    #[test]
    fn each_cycle_once_with_its_powers() {
        let mut idle = IdleSignals::default();
        let p = idle.point(&sample(5_000_000_000, 60.0)).unwrap();
        assert_eq!(p.t_session_s, 0.0);
        // 60 rpm is 2π rad/s; the output turns at half that.
        assert!((p.power_in_w - 2.0 * 2.0 * std::f64::consts::PI).abs() < 1e-12);
        assert!((p.power_out_w - 3.5 * std::f64::consts::PI).abs() < 1e-12);
        assert!((p.efficiency - 3.5 / 4.0).abs() < 1e-12);
        assert!(idle.point(&sample(5_000_000_000, 60.0)).is_none());
        let p = idle.point(&sample(5_250_000_000, 0.0)).unwrap();
        assert!((p.t_session_s - 0.25).abs() < 1e-12);
        assert_eq!((p.power_in_w, p.efficiency), (0.0, 0.0));
    }
}
