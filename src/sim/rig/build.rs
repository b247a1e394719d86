//! Building a rig: for a plan, for the bearing-calibration sweep, or to
//! follow setpoints from outside; the true efficiency of every condition
//! worked out once at the start.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::config::{ModelOptions, RigConfig};
use crate::core::dbc::DecodeTable;
use crate::core::plan::{plan_conditions, sweep_conditions};
use crate::core::protocol::{ActuatorSignals, TransducerSignals};
use crate::math::units::NS_PER_S;
use crate::sim::rig::error::SimError;
use crate::sim::rig::follow::FollowState;
use crate::sim::rig::phase::Phase;
use crate::sim::rig::state::VirtualRig;
use crate::sim::rig::truth::{ConditionTruth, Truth, TruthReport};

impl VirtualRig {
    /// The virtual rig running the config's test plan on its fixed schedule,
    /// speaking the reference protocol through `table`, with `truth`'s physics;
    /// every condition's true efficiency worked out now.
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
}
