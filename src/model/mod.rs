//! Efficiency predictors and how they meet the measurement: the Zhang–Tak
//! (2020) analytical model, an efficiency map interpolated from a table,
//! the comparison per condition and sweep, the fit of the model's free
//! parameters, and prediction grids. Pure: data in, numbers out. Every
//! model sits behind [`EfficiencyModel`].
//!
//! The printed Zhang–Tak equations do not reproduce the paper's own figures
//! in SI units, so the reading is chosen by a named
//! [`Preset`](crate::config::Preset) plus a few switches
//! ([`ModelOptions`](crate::config::ModelOptions)); both travel with every
//! [`Prediction`] so a report can always say which reading produced a
//! number. See `docs/model.md`.

use serde::{Deserialize, Serialize};

use crate::config::Preset;

pub mod compare;
pub mod fit;
pub mod grid;
mod map;
pub mod multibody;
mod zhang_tak;

pub use map::{EfficiencyMap, MapCsvError};
pub use zhang_tak::ZhangTak;

/// Where to evaluate a model. A measured point carries both torques; the
/// model's `tension_from` decides which one it uses, and ignores the other.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatingPoint {
    pub speed_in_rpm: f64,
    /// Output sprocket torque (used when `tension_from = output`).
    pub torque_out_nm: f64,
    /// Lateral offset angle γ; any non-zero value switches to eq. (13).
    pub offset_deg: f64,
    pub damping_ns_per_m: f64,
    /// Input sprocket torque (required when `tension_from = input`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_in_nm: Option<f64>,
}

impl OperatingPoint {
    pub fn new(
        speed_in_rpm: f64,
        torque_out_nm: f64,
        offset_deg: f64,
        damping_ns_per_m: f64,
    ) -> Self {
        OperatingPoint {
            speed_in_rpm,
            torque_out_nm,
            offset_deg,
            damping_ns_per_m,
            torque_in_nm: None,
        }
    }

    pub fn with_torque_in(mut self, torque_in_nm: f64) -> Self {
        self.torque_in_nm = Some(torque_in_nm);
        self
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum OffsetFormula {
    /// γ = 0: coplanar pin articulation, eq. (4) in eq. (12).
    #[serde(rename = "eq12")]
    Eq12,
    /// γ ≠ 0: two edge contacts, eq. (6) in eq. (13).
    #[serde(rename = "eq13")]
    Eq13,
}

impl OffsetFormula {
    pub fn as_str(self) -> &'static str {
        match self {
            OffsetFormula::Eq12 => "eq12",
            OffsetFormula::Eq13 => "eq13",
        }
    }
}

/// What a model predicts at one operating point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Prediction {
    /// `EfficiencyModel::name()` of the model that produced this.
    pub model: String,
    /// The Zhang–Tak reading; `None` for models that have no presets.
    pub preset: Option<Preset>,
    /// Fraction, 0..1.
    pub efficiency: f64,
    /// The query lay outside the model's data and was clamped to its edge.
    pub extrapolated: bool,
    /// The output torque the prediction is for: the given one, or in
    /// `tension_from = input` the one the losses leave.
    pub torque_out_nm: f64,
    /// Only mechanistic models can split the loss. Flattened so serialized
    /// output has the plain field names (`tension_n`, `w_pin_j`, …).
    #[serde(flatten)]
    pub breakdown: Option<LossBreakdown>,
}

/// The Zhang–Tak intermediate quantities and the loss split.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LossBreakdown {
    pub offset_formula: OffsetFormula,
    /// θ actually used.
    pub theta_rad: f64,
    /// β actually used.
    pub beta_deg: f64,
    /// Tight-span tension Tc.
    pub tension_n: f64,
    /// N1 (= N'0 = N'1 = N'2 under offset).
    pub pin_normal_force_n: f64,
    /// N2.
    pub bush_normal_force_n: f64,
    /// Ns.
    pub tooth_force_n: f64,
    /// Wpin (eq. 4) at γ = 0, W'pin (eq. 6) otherwise.
    pub w_pin_j: f64,
    pub w_bush_j: f64,
    /// |Fd|.
    pub damping_force_n: f64,
    /// Articulations per second the friction energies are multiplied by.
    pub articulation_rate_per_s: f64,
    pub torque_in_nm: f64,
    pub power_in_w: f64,
    pub power_out_w: f64,
    pub loss_pin_w: f64,
    pub loss_bush_w: f64,
    pub loss_damping_w: f64,
    pub loss_total_w: f64,
    /// Shares of `loss_total_w` (0 when there is no loss at all).
    pub loss_pin_share: f64,
    pub loss_bush_share: f64,
    pub loss_damping_share: f64,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("operating point: {field} = {value} is invalid, expected {expected}")]
    InvalidInput {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("operating point: {field} is required when {reason}")]
    MissingInput {
        field: &'static str,
        reason: &'static str,
    },
    #[error("chain geometry: {field} = {value} is invalid, expected {expected}")]
    InvalidGeometry {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("chain geometry: {field} is required when {reason}")]
    MissingGeometry {
        field: &'static str,
        reason: &'static str,
    },
    #[error("model options: {field} = {value} is invalid, expected {expected}")]
    InvalidOption {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "pressure angle β = {beta_deg}° must exceed the articulation angle θ = {theta_rad} rad, \
         otherwise sin(β − θ) in eq. (8) is not positive"
    )]
    BetaNotAboveTheta { beta_deg: f64, theta_rad: f64 },
    #[error("{0}")]
    Multibody(String),
    #[error(
        "operating point: torque_in_nm = {torque_in_nm} at {speed_in_rpm} rpm gives \
         {power_in_w} W, less than the predicted loss of {loss_w} W"
    )]
    LossExceedsInput {
        torque_in_nm: f64,
        speed_in_rpm: f64,
        power_in_w: f64,
        loss_w: f64,
    },
}

pub trait EfficiencyModel {
    fn name(&self) -> &str;
    fn predict(&self, op: &OperatingPoint) -> Result<Prediction, ModelError>;
}

pub(crate) fn positive_input(field: &'static str, value: f64) -> Result<f64, ModelError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ModelError::InvalidInput {
            field,
            value,
            expected: "a finite value > 0",
        })
    }
}

pub(crate) fn validate_offset(offset_deg: f64) -> Result<f64, ModelError> {
    // Past ±90° the chain would run backwards across the sprocket face.
    if offset_deg.is_finite() && offset_deg.abs() < 90.0 {
        Ok(offset_deg)
    } else {
        Err(ModelError::InvalidInput {
            field: "offset_deg",
            value: offset_deg,
            expected: "a finite angle in (-90, 90) degrees",
        })
    }
}

pub(crate) fn validate_damping(damping: f64) -> Result<f64, ModelError> {
    // D = 0 is allowed: it isolates the friction terms in parameter studies.
    if damping.is_finite() && damping >= 0.0 {
        Ok(damping)
    } else {
        Err(ModelError::InvalidInput {
            field: "damping_ns_per_m",
            value: damping,
            expected: "a finite damping coefficient >= 0 N·s/m",
        })
    }
}
