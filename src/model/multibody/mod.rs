//! The multibody chain-drive model after De Rossi et al. (seed 001,
//! `docs/multibody.md`): a planar simulation link by link, whose efficiency is
//! the energy out over the energy in across whole periods at steady state.
//! The second physical predictor beside Zhang–Tak, behind the same
//! [`EfficiencyModel`] trait. Pure like the rest of `model`: parameters in,
//! numbers out; no threads (sweeps run in parallel one layer up), no clock.
//!
//! * [`geometry`]: the two-arc ANSI tooth profile, chain length ↔ centre
//!   distance, clearance and preload (Tables 2–5);
//! * [`params`]: the parameters in SI with the seed's unit errors resolved,
//!   and the two presets (seed drive, reference rig);
//! * [`sim`]: the integrator (structure of arrays; explicit or IMEX);
//! * [`run`]: steady state, η over whole periods, the loss channels and the
//!   energy ledger;
//! * [`sweep`]: grids of operating points, shards and their merge.

use serde::Serialize;

use crate::model::{EfficiencyModel, ModelError, OperatingPoint, Prediction, ZhangTak};

mod error;
pub mod geometry;
pub mod params;
pub mod rigid;
mod rigid_step;
pub mod run;
pub mod sample;
pub mod sim;
mod start;
pub mod sweep;

pub use error::MultibodyError;
pub use params::{
    CoulombFriction, Drive, KcReading, LinkModel, Load, MultibodyParams, SEED_C_RZ,
    SEED_C_RZ_RIGID, SteadyOptions,
};
pub use run::{PointResult, Series, SeriesOptions, StepLimit, choose_step};
pub use sample::{SAMPLE_SCHEMA_NAME, SAMPLE_SCHEMA_TITLE, SeriesSample};
pub use sim::{Channels, Integrator};

impl From<MultibodyError> for ModelError {
    fn from(e: MultibodyError) -> Self {
        ModelError::Multibody(e.to_string())
    }
}

/// Which drive the model is built for.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Scale {
    /// Seed 001's motorcycle drive: the operating point sets the input
    /// speed and (with `torque_in_nm`) the input torque.
    Seed,
    /// The Zhang–Tak stand: speed-driven, braked at the output torque.
    ReferenceRig,
}

/// The multibody model as an [`EfficiencyModel`]: each prediction is one
/// full simulation (seconds). At the rig's scale a lateral offset γ ≠ 0
/// adds Zhang–Tak's eq. (13) offset term, since a planar model cannot
/// represent γ (docs/multibody.md §6).
#[derive(Clone, Debug)]
pub struct MultibodyModel {
    /// The parameters each operating point starts from.
    pub base: MultibodyParams,
    /// Which drive: the seed's (torque-driven) or the reference rig (speed-driven, braked).
    pub scale: Scale,
    /// The step scheme.
    pub integrator: Integrator,
    offset_term: Option<ZhangTak>,
}

impl MultibodyModel {
    /// The seed's drive (docs/multibody.md §4), IMEX.
    pub fn seed() -> MultibodyModel {
        MultibodyModel {
            base: MultibodyParams::seed(),
            scale: Scale::Seed,
            integrator: Integrator::Imex,
            offset_term: None,
        }
    }

    /// The reference rig from its `[chain]`; `zhang_tak` supplies the
    /// offset term.
    pub fn reference_rig(zhang_tak: ZhangTak) -> MultibodyModel {
        let mut base = MultibodyParams::reference_rig(&zhang_tak.geometry, 60.0, 7.0);
        base.link_model = zhang_tak.options.multibody_links;
        MultibodyModel {
            base,
            scale: Scale::ReferenceRig,
            integrator: Integrator::Imex,
            offset_term: Some(zhang_tak),
        }
    }

    /// The parameters for one operating point.
    pub fn params_for(&self, op: &OperatingPoint) -> Result<MultibodyParams, ModelError> {
        crate::model::positive_input("speed_in_rpm", op.speed_in_rpm)?;
        let mut p = self.base.clone();
        match self.scale {
            Scale::Seed => {
                let torque_in = op.torque_in_nm.ok_or(ModelError::MissingInput {
                    field: "torque_in_nm",
                    reason: "the seed-scale multibody model is driven by torque",
                })?;
                crate::model::positive_input("torque_in_nm", torque_in)?;
                p = p.at_seed_point(op.speed_in_rpm, torque_in);
            }
            Scale::ReferenceRig => {
                crate::model::positive_input("torque_out_nm", op.torque_out_nm)?;
                p = p.at_rig_point(op.speed_in_rpm, op.torque_out_nm);
            }
        }
        Ok(p)
    }
}

impl EfficiencyModel for MultibodyModel {
    fn name(&self) -> &str {
        "multibody"
    }

    fn predict(&self, op: &OperatingPoint) -> Result<Prediction, ModelError> {
        crate::model::validate_offset(op.offset_deg)?;
        let p = self.params_for(op)?;
        let r = run::run(&p, self.integrator, None)?;
        let mut efficiency = r.efficiency;
        if let (Some(zt), true) = (&self.offset_term, op.offset_deg != 0.0) {
            // Planar model: add the analytical offset term (eq. 13 − eq. 12).
            let at = |offset: f64| {
                zt.predict(&OperatingPoint {
                    offset_deg: offset,
                    ..*op
                })
            };
            let with = at(op.offset_deg)?;
            let without = at(0.0)?;
            if let (Some(a), Some(b)) = (&with.breakdown, &without.breakdown) {
                let extra_w = a.loss_total_w - b.loss_total_w;
                efficiency = r.power_out_w / (r.power_out_w / r.efficiency + extra_w);
            }
        }
        Ok(Prediction {
            model: "multibody".into(),
            preset: None,
            efficiency,
            extrapolated: false,
            torque_out_nm: r.mean_torque_out_nm,
            breakdown: None,
        })
    }
}
