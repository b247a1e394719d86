//! The simulated rig's ground truth: the chain's friction and damping, the
//! losses the model lacks, bearing drag, transducer noise and mesh ripple;
//! and the report of the true efficiency per condition and per run.

use serde::{Deserialize, Serialize};

use crate::config::Preset;
use crate::core::events::Condition;

/// Bearing drag law of one shaft: T_b = c0 + c1·ω (ω in rad/s), fading to
/// zero at standstill (no drag without motion).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct DragLaw {
    /// Constant part c0, N·m.
    pub c0_nm: f64,
    /// Viscous part c1, N·m per rad/s.
    pub c1_nm_per_rad_s: f64,
}

impl DragLaw {
    /// Drag torque at a shaft speed (rad/s), N·m, signed with the speed.
    pub fn torque_nm(&self, speed_rad_s: f64) -> f64 {
        (self.c0_nm + self.c1_nm_per_rad_s * speed_rad_s.abs()) * (speed_rad_s / 0.05).tanh()
    }
}

/// What the transducers add to the truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Noise {
    /// Standard deviation of each torque reading's noise, N·m.
    pub torque_sd_nm: f64,
    /// Standard deviation of each speed reading's noise, rpm.
    pub speed_sd_rpm: f64,
    /// Standard deviation of each angle reading's noise, degrees.
    pub angle_sd_deg: f64,
    /// Zero offset of the input torque transducer, N·m (what the tare takes out).
    pub zero_in_nm: f64,
    /// Zero offset of the output torque transducer, N·m.
    pub zero_out_nm: f64,
    /// Transducer ADC step; 0 leaves only the CAN signal's resolution.
    pub torque_lsb_nm: f64,
    /// Uniform receive-timestamp jitter, 0..jitter_ns.
    pub jitter_ns: u64,
    /// Probability that a transducer frame is lost on the bus.
    pub drop_probability: f64,
    /// Zero drift of both torque transducers over the plan.
    #[serde(default)]
    pub zero_drift_nm_per_h: f64,
}

impl Noise {
    /// Perfect transducers and bus: no noise, offsets, drops or drift.
    pub fn none() -> Noise {
        Noise {
            torque_sd_nm: 0.0,
            speed_sd_rpm: 0.0,
            angle_sd_deg: 0.0,
            zero_in_nm: 0.0,
            zero_out_nm: 0.0,
            torque_lsb_nm: 0.0,
            jitter_ns: 0,
            drop_probability: 0.0,
            zero_drift_nm_per_h: 0.0,
        }
    }
    /// The virtual rig's default imperfections.
    pub fn realistic() -> Noise {
        Noise {
            torque_sd_nm: 0.005,
            speed_sd_rpm: 0.05,
            angle_sd_deg: 0.02,
            zero_in_nm: 0.03,
            zero_out_nm: -0.02,
            torque_lsb_nm: 0.0005,
            jitter_ns: 20_000,
            drop_probability: 1e-4,
            zero_drift_nm_per_h: 0.002,
        }
    }
}

/// Tooth-mesh (polygonal) ripple, relative amplitudes at N_s1 per input revolution.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Ripple {
    /// Relative amplitude on the input torque reading.
    pub torque_in: f64,
    /// Relative amplitude on the output torque reading.
    pub torque_out: f64,
    /// Relative amplitude on the output shaft speed.
    pub speed_out: f64,
    /// Phase of the input torque ripple, rad.
    pub phase_in_rad: f64,
    /// Phase of the output torque ripple, rad.
    pub phase_out_rad: f64,
}

impl Default for Ripple {
    fn default() -> Self {
        Ripple {
            torque_in: 0.02,
            torque_out: 0.03,
            speed_out: 0.005,
            phase_in_rad: 0.3,
            phase_out_rad: 0.6,
        }
    }
}

/// The simulated rig's physics: what is true, whatever the measurement says.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Truth {
    /// Seed of the noise, drops, jitter and run-to-run scatter.
    pub seed: u64,
    /// The chain's true friction (μ1 = μ2) and damping, fed to Zhang–Tak.
    pub mu: f64,
    /// The chain's true span damping D_chain, N·s/m.
    pub damping_ns_per_m: f64,
    /// The Zhang–Tak reading the true efficiency is computed with.
    pub preset: Preset,
    /// A loss the model does not have (churning, windage): a drag torque on
    /// the input sprocket, so measurement and model differ realistically.
    pub extra_drag_nm: f64,
    /// Run-to-run relative scatter of μ (lubricant, temperature).
    pub repeat_sd: f64,
    /// True bearing drag of the input shaft.
    pub bearing_in: DragLaw,
    /// True bearing drag of the output shaft.
    pub bearing_out: DragLaw,
    /// What the transducers and the bus add.
    pub noise: Noise,
    /// Tooth-mesh ripple on the readings.
    pub ripple: Ripple,
    /// Time constant of the drive's first-order lag on speed, s.
    pub drive_tau_s: f64,
    /// Time constant of the brake's first-order lag on torque, s.
    pub brake_tau_s: f64,
    /// The virtual rig's speed setpoint ramp on its fixed schedule, rpm/s.
    pub speed_ramp_rpm_per_s: f64,
    /// The virtual rig's torque setpoint ramp on its fixed schedule, N·m/s.
    pub torque_ramp_nm_per_s: f64,
    /// Transducer frame rate, Hz.
    pub rate_hz: f64,
    /// Time of the first frame, ns since the Unix epoch.
    pub start_ns: u64,
    /// Standstill before the plan (and after it, for the zero re-check), s.
    pub tare_s: f64,
    /// A status fault set in the middle of one run: (condition index, repeat).
    #[serde(default)]
    pub fault_run: Option<(u32, u32)>,
    /// The chain is off: the input shaft spins against its bearings alone
    /// and the output shaft stands still (the bearing-calibration sweep).
    #[serde(default)]
    pub chain_off: bool,
}

impl Truth {
    /// The default virtual rig with `seed`, at the frame rate `rate_hz`: noise,
    /// ripple, bearing drag and an extra loss the model lacks.
    pub fn realistic(seed: u64, rate_hz: f64) -> Truth {
        Truth {
            seed,
            mu: 0.10,
            damping_ns_per_m: 50.0,
            preset: Preset::ZhangTak2020,
            extra_drag_nm: 0.02,
            repeat_sd: 0.03,
            bearing_in: DragLaw {
                c0_nm: 0.030,
                c1_nm_per_rad_s: 0.0015,
            },
            bearing_out: DragLaw {
                c0_nm: 0.025,
                c1_nm_per_rad_s: 0.0012,
            },
            noise: Noise::realistic(),
            ripple: Ripple::default(),
            drive_tau_s: 0.2,
            brake_tau_s: 0.05,
            speed_ramp_rpm_per_s: 60.0,
            torque_ramp_nm_per_s: 5.0,
            rate_hz,
            // 2026-01-01T00:00:00Z: a fixed epoch keeps recordings reproducible.
            start_ns: 1_767_225_600_000_000_000,
            tare_s: 2.0,
            fault_run: None,
            chain_off: false,
        }
    }

    /// No noise, no jitter, no drops, no run-to-run scatter: only physics.
    pub fn noise_free(seed: u64, rate_hz: f64) -> Truth {
        Truth {
            noise: Noise::none(),
            repeat_sd: 0.0,
            ..Truth::realistic(seed, rate_hz)
        }
    }
}

/// Ground truth of what was simulated, per condition and run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct TruthReport {
    /// Per condition of the plan.
    pub conditions: Vec<ConditionTruth>,
    /// Per run, in the order run.
    pub runs: Vec<RunTruth>,
}

/// The truth of one condition.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConditionTruth {
    /// The condition.
    pub condition: Condition,
    /// True η at the nominal point with the nominal μ.
    pub efficiency: f64,
    /// The Zhang–Tak prediction with the truth's μ and D alone (no extra loss).
    pub efficiency_model_part: f64,
}

/// The truth of one run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunTruth {
    /// Its condition's index.
    pub condition_index: u32,
    /// Its repeat number.
    pub repeat: u32,
    /// The run's μ (the truth's, with its run-to-run scatter).
    pub mu: f64,
    /// True η of the run, fraction (NaN with the chain off).
    pub efficiency: f64,
}
