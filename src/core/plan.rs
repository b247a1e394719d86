//! The test plan and the calibration sweep as the ordered list of
//! conditions both the sequencer and the virtual rig run.

use crate::config::RigConfig;
use crate::core::events::Condition;

/// The plan's conditions in the order the rig runs them: offsets outermost
/// (moved by hand), then torques, then speeds.
pub fn plan_conditions(config: &RigConfig) -> Vec<Condition> {
    let p = &config.plan;
    let mut out = Vec::new();
    for &offset in &p.offsets_deg {
        for &torque in &p.torques_nm {
            for &speed in &p.speeds_rpm {
                out.push(Condition {
                    index: out.len() as u32,
                    speed_rpm: speed,
                    torque_nm: torque,
                    offset_deg: Some(offset),
                });
            }
        }
    }
    out
}

/// The bearing-calibration sweep as conditions at zero torque: each speed
/// once, then (with `up_and_down`) back down, the top speed held only once.
pub fn sweep_conditions(speeds_rpm: &[f64], up_and_down: bool) -> Vec<Condition> {
    let down = speeds_rpm.iter().rev().skip(1).filter(|_| up_and_down);
    speeds_rpm
        .iter()
        .chain(down)
        .enumerate()
        .map(|(i, &speed_rpm)| Condition {
            index: i as u32,
            speed_rpm,
            torque_nm: 0.0,
            offset_deg: None,
        })
        .collect()
}
