//! The rig's state: its truth, its bindings to the reference protocol,
//! where it is in its plan and what its shafts are doing.

use rand_pcg::Pcg64Mcg;

use crate::config::{ChainGeometry, ModelOptions};
use crate::core::dbc::DecodeTable;
use crate::core::events::Condition;
use crate::core::protocol::{ActuatorSignals, TransducerSignals};
use crate::math::units::rad_s_to_rpm;
use crate::sim::rig::follow::FollowState;
use crate::sim::rig::phase::Phase;
use crate::sim::rig::truth::{Truth, TruthReport};

/// The virtual rig running a test plan.
pub struct VirtualRig {
    pub(super) truth: Truth,
    pub(super) table: DecodeTable,
    pub(super) act: ActuatorSignals,
    pub(super) tx: TransducerSignals,
    pub(super) ids: [u32; 8],
    pub(super) conditions: Vec<Condition>,
    pub(super) repeats: u32,
    pub(super) run_len_ns: u64,
    pub(super) settle_ns: u64,
    pub(super) rng: Pcg64Mcg,
    pub(super) dt_ns: u64,
    pub(super) tick: u64,
    pub(super) phase: Phase,
    pub(super) phase_end_ns: u64,
    pub(super) speed_set_rpm: f64,
    pub(super) torque_set_nm: f64,
    pub(super) target: (f64, f64),
    pub(super) omega_in_rad_s: f64,
    pub(super) brake_nm: f64,
    pub(super) phi_in_rad: f64,
    pub(super) phi_out_rad: f64,
    pub(super) mu_run: f64,
    pub(super) counters: [u8; 8],
    pub(super) ratio: f64,
    pub(super) geometry: ChainGeometry,
    pub(super) options: ModelOptions,
    pub(super) report: TruthReport,
    pub(super) fault_active: bool,
    pub(super) rig_name: String,
    pub(super) follow: FollowState,
    pub(super) eta_cache: Option<((i64, i64, i64), f64)>,
}

impl VirtualRig {
    /// The actuators' state and injected faults, to set them (follower mode).
    pub fn follow_mut(&mut self) -> &mut FollowState {
        &mut self.follow
    }

    /// The actuators' state and injected faults.
    pub fn follow(&self) -> &FollowState {
        &self.follow
    }

    /// Input shaft speed as simulated (what the encoder would read without noise).
    pub fn speed_in_rpm(&self) -> f64 {
        rad_s_to_rpm(self.omega_in_rad_s)
    }

    /// The rig's physics and imperfections.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The truth of what was simulated so far, per condition and run.
    pub fn report(&self) -> &TruthReport {
        &self.report
    }

    /// The rig's clock: the time of the current transducer period, ns since the Unix epoch.
    pub fn now_ns(&self) -> u64 {
        self.truth.start_ns + self.tick * self.dt_ns
    }
}
