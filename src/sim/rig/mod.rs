//! The virtual rig: a seeded, deterministic physical simulation of the
//! Zhang–Tak stand that emits the reference rig's CAN frames at their real
//! rates, much faster than real time.
//!
//! Its ground truth (`Truth`, `TruthReport`) goes into recordings as
//! metadata for tests to compare against; the measurement path never reads it.
//!
//! One concern a file: `truth` (what is true, and the report of it),
//! `schedule` (the plan's course and its events), `physics` (the drive and
//! brake, the true efficiency, what the transducers read), `frames` (the
//! reference protocol: the frames sent, the commands followed), `follow`
//! (the actuators' state when driven from outside). This file holds the
//! rig itself.

mod follow;
mod frames;
mod physics;
mod schedule;
mod truth;

pub use follow::{Actuator, DRIVE_ACCEL_RPM_PER_S, FollowState};
pub use truth::{ConditionTruth, DragLaw, Noise, Ripple, RunTruth, Truth, TruthReport};

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::config::{ModelOptions, RigConfig};
use crate::core::dbc::DecodeTable;
use crate::core::events::{Condition, RigEvent};
use crate::core::frame::{Direction, Frame};
use crate::core::plan::{plan_conditions, sweep_conditions};
use crate::core::protocol::{ActuatorSignals, TransducerSignals};
use crate::math::units::{NS_PER_S, rad_s_to_rpm};

use schedule::Phase;

/// One thing the virtual rig emits.
#[derive(Debug, Clone, PartialEq)]
pub enum SimItem {
    Frame(Direction, Frame),
    Event(u64, RigEvent),
}

/// The virtual rig running a test plan.
pub struct VirtualRig {
    truth: Truth,
    table: DecodeTable,
    act: ActuatorSignals,
    tx: TransducerSignals,
    ids: [u32; 8],
    conditions: Vec<Condition>,
    repeats: u32,
    run_len_ns: u64,
    settle_ns: u64,
    rng: Pcg64Mcg,
    dt_ns: u64,
    tick: u64,
    phase: Phase,
    phase_end_ns: u64,
    speed_set_rpm: f64,
    torque_set_nm: f64,
    target: (f64, f64),
    omega_in_rad_s: f64,
    brake_nm: f64,
    phi_in_rad: f64,
    phi_out_rad: f64,
    mu_run: f64,
    counters: [u8; 8],
    ratio: f64,
    geometry: crate::config::ChainGeometry,
    options: ModelOptions,
    report: TruthReport,
    fault_active: bool,
    rig_name: String,
    follow: FollowState,
    eta_cache: Option<((i64, i64, i64), f64)>,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("virtual rig: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error("virtual rig: {0}")]
    Model(#[from] crate::model::ModelError),
}

impl VirtualRig {
    pub fn new(
        config: &RigConfig,
        table: DecodeTable,
        truth: Truth,
    ) -> Result<VirtualRig, SimError> {
        let act = ActuatorSignals::bind(&table)?;
        let tx = TransducerSignals::bind(&table)?;
        let ids = [
            table.message_id(tx.torque[0].torque),
            table.message_id(tx.torque[1].torque),
            table.message_id(tx.speed[0].speed),
            table.message_id(tx.speed[1].speed),
            table.message_id(act.drive.setpoint),
            table.message_id(act.brake.setpoint),
            table.message_id(act.drive_status.state),
            table.message_id(act.brake_status.state),
        ];
        let mut geometry = config.chain.clone();
        geometry.mu1 = truth.mu;
        geometry.mu2 = truth.mu;
        let options = ModelOptions {
            preset: truth.preset,
            ..config.model
        };
        let conditions = plan_conditions(config);
        let mut rig = VirtualRig {
            rng: Pcg64Mcg::seed_from_u64(truth.seed),
            dt_ns: (NS_PER_S / truth.rate_hz).round() as u64,
            tick: 0,
            phase: Phase::Tare,
            phase_end_ns: truth.start_ns + (truth.tare_s * NS_PER_S) as u64,
            speed_set_rpm: 0.0,
            torque_set_nm: 0.0,
            target: (0.0, 0.0),
            omega_in_rad_s: 0.0,
            brake_nm: 0.0,
            phi_in_rad: 0.0,
            phi_out_rad: 0.0,
            mu_run: truth.mu,
            counters: [0; 8],
            ratio: config.speed_ratio(),
            repeats: config.plan.repeats,
            run_len_ns: (config.plan.run_length_s * NS_PER_S).round() as u64,
            settle_ns: (config.plan.settle_s * NS_PER_S).round() as u64,
            report: TruthReport::default(),
            fault_active: false,
            rig_name: config.rig.name.clone(),
            follow: FollowState::default(),
            eta_cache: None,
            geometry,
            options,
            conditions,
            table,
            act,
            tx,
            ids,
            truth,
        };
        for c in rig.conditions.clone() {
            if rig.truth.chain_off {
                break;
            }
            let (efficiency, efficiency_model_part) = rig.condition_efficiency(&c, rig.truth.mu)?;
            rig.report.conditions.push(ConditionTruth {
                condition: c,
                efficiency,
                efficiency_model_part,
            });
        }
        Ok(rig)
    }

    /// The bearing-calibration sweep with the chain off: the input shaft
    /// held at each speed of `speeds_rpm`, up then down ([`sweep_conditions`]), for `hold_s` after
    /// settling, each hold recorded as a run at zero torque.
    pub fn calibration_sweep(
        config: &RigConfig,
        table: DecodeTable,
        mut truth: Truth,
        speeds_rpm: &[f64],
        hold_s: f64,
    ) -> Result<VirtualRig, SimError> {
        truth.chain_off = true;
        let mut rig = VirtualRig::new(config, table, truth)?;
        rig.conditions = sweep_conditions(speeds_rpm, true);
        rig.repeats = 1;
        rig.run_len_ns = (hold_s * NS_PER_S).round() as u64;
        Ok(rig)
    }

    /// A rig with no schedule: it follows `follow_mut()`'s setpoints and
    /// emits transducer and status frames, but no commands and no events.
    pub fn follower(
        config: &RigConfig,
        table: DecodeTable,
        truth: Truth,
    ) -> Result<VirtualRig, SimError> {
        let mut rig = VirtualRig::new(config, table, truth)?;
        rig.phase = Phase::Follow;
        Ok(rig)
    }

    pub fn follow_mut(&mut self) -> &mut FollowState {
        &mut self.follow
    }

    pub fn follow(&self) -> &FollowState {
        &self.follow
    }

    /// Input shaft speed as simulated (what the encoder would read without noise).
    pub fn speed_in_rpm(&self) -> f64 {
        rad_s_to_rpm(self.omega_in_rad_s)
    }

    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    pub fn report(&self) -> &TruthReport {
        &self.report
    }

    pub fn now_ns(&self) -> u64 {
        self.truth.start_ns + self.tick * self.dt_ns
    }
}
