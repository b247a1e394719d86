//! The multibody model's parameters (docs/multibody.md §4, §6), in SI units,
//! and the two presets: the seed's drive and the reference rig.

use serde::{Deserialize, Serialize};

use super::error::MultibodyError;
use super::geometry;
use crate::config::ChainGeometry;
pub use crate::config::LinkModel;

/// The seed's "k_c = 10⁵ kN/mm" with h = 2.2 has no consistent unit; the
/// two readings docs/multibody.md §4 supports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum KcReading {
    /// 10⁸ N/mm^h: δ ≈ 12 µm at 5.9 kN, Hertz order.
    #[serde(rename = "A")]
    A,
    /// 10⁵ N/mm^h, Adams' default: δ ≈ 0.28 mm.
    #[serde(rename = "B")]
    B,
}

impl KcReading {
    /// k_c in N/m^h for exponent h.
    pub fn si(self, h: f64) -> f64 {
        let per_mm = match self {
            KcReading::A => 1e8,
            KcReading::B => 1e5,
        };
        per_mm * 1000f64.powf(h)
    }
}

/// How the input sprocket is driven.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Drive {
    /// A constant torque.
    Torque {
        /// Drive torque on the input sprocket, N·m.
        torque_nm: f64,
    },
    /// PI control of ω₁ on a set speed.
    Speed {
        /// The set speed of the input sprocket, rpm.
        rpm: f64,
        /// Proportional gain, N·m per rad/s.
        kp_nm_s: f64,
        /// Integral gain, N·m per rad.
        ki_nm: f64,
    },
}

/// What loads the output sprocket.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Load {
    /// T_L = k·ω₂|ω₂| (the seed's aerodynamic load).
    Quadratic {
        /// Load coefficient k, N·m·s².
        k_nm_s2: f64,
    },
    /// A constant brake torque.
    Brake {
        /// The brake torque on the output sprocket, N·m.
        torque_nm: f64,
    },
}

/// Coulomb friction in the articulations, for the rig's scale (§6).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoulombFriction {
    /// Pin–bush μ₁ and inner bush radius r_bi: torque μ₁·r_bi·|F| per pin.
    pub mu_pin: f64,
    /// Inner bush radius r_bi, m.
    pub r_bi_m: f64,
    /// Roller–bush μ₂ and inner roller radius R_bo: torque μ₂·R_bo·F_N per
    /// engaged roller, between the inner link and the sprocket.
    pub mu_bush: f64,
    /// Inner roller radius R_bo, m.
    pub r_bo_m: f64,
    /// Relative angular speed over which sgn is regularised (rad/s).
    pub eps_rad_s: f64,
}

/// How steady state is detected and η averaged (§3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteadyOptions {
    /// Periods per window; steady when two successive windows' η agree.
    pub window_periods: u32,
    /// Agreement needed, in efficiency points (percent).
    pub tolerance_points: f64,
    /// Averaging time after steady state, rounded up to whole periods.
    pub average_s: f64,
    /// Give up (error) if not steady by this simulated time.
    pub max_settle_s: f64,
    /// Never declare steady before this (the start transient).
    pub min_settle_s: f64,
}

/// Every parameter of one multibody run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultibodyParams {
    /// Chain pitch p, m.
    pub pitch_m: f64,
    /// Nominal roller diameter D_r (sets the seat radius and the roller).
    pub roller_diameter_m: f64,
    /// Mass of one link, kg.
    pub link_mass_kg: f64,
    /// Links in the closed chain (as many pins).
    pub links: u32,
    /// Rigid links or point masses at the pins.
    #[serde(default)]
    pub link_model: LinkModel,
    /// A rigid link's inertia about its centre; `None` is §1's m·p²/4, the
    /// inertia the point-mass variant gives a link (half of each pin's mass
    /// at ±p/2).
    #[serde(default)]
    pub link_inertia_kg_m2: Option<f64>,
    /// Link (bushing) stiffness K_tx and damping c_tx.
    pub k_tx_n_per_m: f64,
    /// Link damping c_tx, N·s/m.
    pub c_tx_ns_per_m: f64,
    /// Torsional damper between adjacent links.
    pub c_rz_nms_per_rad: f64,
    /// Teeth of the driving and the driven sprocket.
    pub teeth: [u32; 2],
    /// Tooth-side angle α of the driving and the driven sprocket's seat, degrees.
    pub alpha_deg: [f64; 2],
    /// Inertia of the driving and the driven sprocket about its axis, kg·m².
    pub inertia_kg_m2: [f64; 2],
    /// Distance between the sprocket centres, m.
    pub centre_distance_m: f64,
    /// Contact: k_c in N/m^h, h, c_c, the damping ramp depth d.
    pub k_c_si: f64,
    /// Contact force exponent h.
    pub h: f64,
    /// Contact damping c_c at full ramp depth, N·s/m.
    pub c_c_ns_per_m: f64,
    /// Penetration d over which the contact damping ramps up, m.
    pub d_m: f64,
    /// Roller–tooth friction coefficient μ.
    pub mu: f64,
    /// Friction regularisation speed v_s.
    pub v_s_m_s: f64,
    /// Coulomb friction in the articulations (the rig's scale); None: viscous only.
    pub coulomb: Option<CoulombFriction>,
    /// How the input sprocket is driven.
    pub drive: Drive,
    /// What loads the output sprocket.
    pub load: Load,
    /// Speed the run starts at (and the PI's set point if speed-driven).
    pub start_rpm: f64,
    /// The tension the tight span is pre-stretched by at the start.
    pub start_tension_n: f64,
    /// Fixed step; `None` derives it from the parameters (§5).
    pub dt_s: Option<f64>,
    /// Steady-state detection and the averaging window.
    pub steady: SteadyOptions,
    /// |ledger residual| / E_in above this is an error.
    pub ledger_tolerance: f64,
}

/// Safety factor on the explicit stability limit when Δt is derived.
pub const DT_SAFETY: f64 = 2.0 / 3.0;

impl MultibodyParams {
    /// The seed's drive with `model` links, at that model's fitted c_rz.
    pub fn seed_with(model: LinkModel) -> MultibodyParams {
        let mut p = MultibodyParams::seed();
        p.link_model = model;
        if model == LinkModel::Rigid {
            p.c_rz_nms_per_rad = SEED_C_RZ_RIGID;
        }
        p
    }

    /// A link's inertia about its centre (rigid links).
    pub fn link_inertia(&self) -> f64 {
        self.link_inertia_kg_m2
            .unwrap_or(self.link_mass_kg * self.pitch_m * self.pitch_m / 4.0)
    }

    /// The seed's drive (§4): 16/40, 520 chain, 120 links at C = 727.6 mm,
    /// 240 N·m at 6000 rpm, quadratic load, reading A, c_rz fitted on
    /// Table 6 "Normal" (see [`SEED_C_RZ`]).
    pub fn seed() -> MultibodyParams {
        let torque = 240.0;
        let rpm = 6000.0;
        let teeth = [16, 40];
        let pitch = 15.875e-3;
        let w2 = rpm * std::f64::consts::PI / 30.0 * f64::from(teeth[0]) / f64::from(teeth[1]);
        // The load is set so the drive runs at 6000 rpm with the seed's η.
        let t_out = torque * f64::from(teeth[1]) / f64::from(teeth[0]) * 0.9769;
        MultibodyParams {
            pitch_m: pitch,
            roller_diameter_m: 0.400 * 0.0254,
            link_mass_kg: 15.03e-3,
            links: 120,
            k_tx_n_per_m: 136.8e6,
            c_tx_ns_per_m: 10e3,
            c_rz_nms_per_rad: SEED_C_RZ,
            teeth,
            alpha_deg: [62.80, 65.19],
            inertia_kg_m2: [2e-3, 2e-2],
            centre_distance_m: 727.6e-3,
            k_c_si: KcReading::A.si(2.2),
            h: 2.2,
            c_c_ns_per_m: 1e3,
            d_m: 0.1e-3,
            mu: 0.35,
            v_s_m_s: 0.1,
            coulomb: None,
            drive: Drive::Torque { torque_nm: torque },
            load: Load::Quadratic {
                k_nm_s2: t_out / (w2 * w2),
            },
            start_rpm: rpm,
            start_tension_n: torque / geometry::pitch_radius_m(pitch, teeth[0]),
            dt_s: None,
            steady: SteadyOptions {
                window_periods: 8,
                tolerance_points: 0.02,
                average_s: 1.0,
                max_settle_s: 2.0,
                min_settle_s: 0.2,
            },
            ledger_tolerance: 1e-3,
            link_model: LinkModel::PointMass,
            link_inertia_kg_m2: None,
        }
    }

    /// The Zhang–Tak stand (§6) built from `[chain]`: 32/32 teeth, 12.7 mm
    /// pitch, Coulomb pin and roller friction with the rig's μ₁, μ₂, r_bi,
    /// R_bo; speed-driven (PI) with a constant brake of `torque_out_nm`.
    /// Assumed where `[chain]` is silent: roller 7.75 mm, K_tx 80 kN/mm,
    /// 88 links, c_tx at 5 % of a link's critical damping, no c_rz.
    pub fn reference_rig(chain: &ChainGeometry, rpm: f64, torque_out_nm: f64) -> MultibodyParams {
        let pitch = chain.pitch_m;
        let teeth = [chain.n_s1, chain.n_s2];
        let m = chain.link_mass_kg;
        let k = 80e6;
        let links = 88;
        let centre = geometry::centre_for_clearance_m(pitch, teeth[0], teeth[1], links, 0.010);
        MultibodyParams {
            pitch_m: pitch,
            roller_diameter_m: 7.75e-3,
            link_mass_kg: m,
            links,
            k_tx_n_per_m: k,
            c_tx_ns_per_m: 0.05 * 2.0 * (m * k).sqrt(),
            c_rz_nms_per_rad: 0.0,
            teeth,
            alpha_deg: [alpha_for(teeth[0]), alpha_for(teeth[1])],
            inertia_kg_m2: [2e-3, 2e-3],
            centre_distance_m: centre,
            k_c_si: KcReading::A.si(2.2),
            h: 2.2,
            c_c_ns_per_m: 50.0,
            d_m: 0.1e-3,
            mu: chain.mu2,
            v_s_m_s: 0.01,
            coulomb: Some(CoulombFriction {
                mu_pin: chain.mu1,
                r_bi_m: chain.r_bi_m,
                mu_bush: chain.mu2,
                r_bo_m: chain.r_bo_m,
                // Articulations turn at about ω₁ (6 rad/s at 60 rpm); ε = 1
                // rad/s keeps the explicit Coulomb terms at a ~5 µs step.
                eps_rad_s: 1.0,
            }),
            drive: Drive::Speed {
                rpm,
                kp_nm_s: 20.0,
                ki_nm: 400.0,
            },
            load: Load::Brake {
                torque_nm: torque_out_nm,
            },
            start_rpm: rpm,
            start_tension_n: torque_out_nm / geometry::pitch_radius_m(pitch, teeth[1]),
            dt_s: None,
            steady: SteadyOptions {
                window_periods: 1,
                tolerance_points: 0.02,
                average_s: 1.0,
                max_settle_s: 6.0,
                min_settle_s: 0.5,
            },
            ledger_tolerance: 2e-3,
            link_model: LinkModel::PointMass,
            link_inertia_kg_m2: None,
        }
    }

    /// The seed drive at another input speed and torque: the quadratic load
    /// is rescaled so the drive runs near `rpm` with the seed's η.
    pub fn at_seed_point(mut self, rpm: f64, torque_in_nm: f64) -> MultibodyParams {
        let ratio = f64::from(self.teeth[1]) / f64::from(self.teeth[0]);
        let w2 = rpm * std::f64::consts::PI / 30.0 / ratio;
        self.drive = Drive::Torque {
            torque_nm: torque_in_nm,
        };
        self.load = Load::Quadratic {
            k_nm_s2: torque_in_nm * ratio * 0.9769 / (w2 * w2),
        };
        self.start_rpm = rpm;
        self.start_tension_n = torque_in_nm / geometry::pitch_radius_m(self.pitch_m, self.teeth[0]);
        self
    }

    /// The rig at another set speed and brake torque.
    pub fn at_rig_point(mut self, rpm: f64, torque_out_nm: f64) -> MultibodyParams {
        if let Drive::Speed { kp_nm_s, ki_nm, .. } = self.drive {
            self.drive = Drive::Speed {
                rpm,
                kp_nm_s,
                ki_nm,
            };
        }
        self.load = Load::Brake {
            torque_nm: torque_out_nm,
        };
        self.start_rpm = rpm;
        self.start_tension_n =
            torque_out_nm / geometry::pitch_radius_m(self.pitch_m, self.teeth[1]);
        self
    }

    pub(crate) fn check(&self) -> Result<(), MultibodyError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(MultibodyError::Parameter {
                    name,
                    value: v,
                    expected: "a finite value > 0".into(),
                })
            }
        };
        let nonneg = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(MultibodyError::Parameter {
                    name,
                    value: v,
                    expected: "a finite value >= 0".into(),
                })
            }
        };
        pos("pitch_m", self.pitch_m)?;
        pos("roller_diameter_m", self.roller_diameter_m)?;
        pos("link_mass_kg", self.link_mass_kg)?;
        pos("k_tx_n_per_m", self.k_tx_n_per_m)?;
        if let Some(i) = self.link_inertia_kg_m2 {
            pos("link_inertia_kg_m2", i)?;
        }
        nonneg("c_tx_ns_per_m", self.c_tx_ns_per_m)?;
        nonneg("c_rz_nms_per_rad", self.c_rz_nms_per_rad)?;
        pos("inertia_kg_m2[0]", self.inertia_kg_m2[0])?;
        pos("inertia_kg_m2[1]", self.inertia_kg_m2[1])?;
        pos("centre_distance_m", self.centre_distance_m)?;
        pos("k_c_si", self.k_c_si)?;
        pos("h", self.h)?;
        nonneg("c_c_ns_per_m", self.c_c_ns_per_m)?;
        pos("d_m", self.d_m)?;
        nonneg("mu", self.mu)?;
        pos("v_s_m_s", self.v_s_m_s)?;
        pos("start_rpm", self.start_rpm)?;
        nonneg("start_tension_n", self.start_tension_n)?;
        pos("steady.average_s", self.steady.average_s)?;
        pos("steady.max_settle_s", self.steady.max_settle_s)?;
        pos("ledger_tolerance", self.ledger_tolerance)?;
        if self.links < 20 || !self.links.is_multiple_of(2) {
            return Err(MultibodyError::Parameter {
                name: "links",
                value: f64::from(self.links),
                expected: "an even number of links >= 20 (inner and outer alternate)".into(),
            });
        }
        if self.steady.window_periods == 0 {
            return Err(MultibodyError::Parameter {
                name: "steady.window_periods",
                value: 0.0,
                expected: "at least 1 period".into(),
            });
        }
        let sum = geometry::pitch_radius_m(self.pitch_m, self.teeth[0])
            + geometry::pitch_radius_m(self.pitch_m, self.teeth[1]);
        if self.centre_distance_m <= sum {
            return Err(MultibodyError::Parameter {
                name: "centre_distance_m",
                value: self.centre_distance_m,
                expected: format!("more than the sum of the pitch radii, {sum} m"),
            });
        }
        if let Some(c) = &self.coulomb {
            nonneg("coulomb.mu_pin", c.mu_pin)?;
            nonneg("coulomb.r_bi_m", c.r_bi_m)?;
            nonneg("coulomb.mu_bush", c.mu_bush)?;
            nonneg("coulomb.r_bo_m", c.r_bo_m)?;
            pos("coulomb.eps_rad_s", c.eps_rad_s)?;
        }
        Ok(())
    }
}

/// Tooth-side angle by tooth count, linear through the seed's Table 2
/// (Z16: 62.80°, Z40: 65.19°); for other counts an assumption.
pub fn alpha_for(teeth: u32) -> f64 {
    62.80 + (f64::from(teeth) - 16.0) * (65.19 - 62.80) / 24.0
}

/// c_rz fitted on Table 6 "Normal" (N·m·s/rad); `tests/multibody_validation.rs`
/// refits it and checks this value.
pub const SEED_C_RZ: f64 = 2.58e-3;

/// c_rz fitted on Table 6 "Normal" with rigid links (N·m·s/rad): they lose
/// more in the bushings (transverse damping, which point masses lack), so
/// less is left for the rotation channel. Checked the same way.
pub const SEED_C_RZ_RIGID: f64 = 2.01e-3;
