//! One sprocket: its state on its revolute joint, inertia and tooth
//! profile, and what the contact search precomputes from them.

use std::f64::consts::PI;

use crate::model::multibody::geometry::ToothProfile;

/// One sprocket's state and constants.
#[derive(Clone, Debug)]
pub struct Sprocket {
    /// Centre of rotation (x, y), m.
    pub centre: [f64; 2],
    /// Angle turned, rad.
    pub theta_rad: f64,
    /// Angular speed, rad/s.
    pub omega_rad_s: f64,
    /// Inertia about the axis, kg·m².
    pub inertia_kg_m2: f64,
    /// The tooth profile.
    pub profile: ToothProfile,
    /// cos, sin of 2πj/Z.
    pub(super) gap_dir: Vec<[f64; 2]>,
    pub(super) tan_half: f64,
    pub(super) reach2: f64,
    /// Contacts on/off (a test may run a chain without a sprocket).
    pub enabled: bool,
    /// Held at this speed instead of integrated (tests).
    pub prescribed: bool,
    /// Torque from the chain in the last force evaluation.
    pub chain_torque_nm: f64,
}

impl Sprocket {
    /// A sprocket at `centre` (m) with its inertia (kg·m²) and tooth profile,
    /// at rest at angle 0; `roller_r` (m) sets the reach of its contact search.
    pub fn new(
        centre: [f64; 2],
        inertia_kg_m2: f64,
        profile: ToothProfile,
        roller_r: f64,
    ) -> Sprocket {
        let z = profile.teeth as usize;
        let gap_dir = (0..z)
            .map(|j| {
                let a = 2.0 * PI * j as f64 / z as f64;
                [a.cos(), a.sin()]
            })
            .collect();
        let reach = profile.outside_radius_m + roller_r;
        Sprocket {
            centre,
            theta_rad: 0.0,
            omega_rad_s: 0.0,
            inertia_kg_m2,
            profile,
            gap_dir,
            tan_half: (PI / z as f64).tan(),
            reach2: reach * reach,
            enabled: true,
            prescribed: false,
            chain_torque_nm: 0.0,
        }
    }
}
