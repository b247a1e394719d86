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
    /// Input (driving) sprocket speed, rpm.
    pub speed_in_rpm: f64,
    /// Output sprocket torque (used when `tension_from = output`).
    pub torque_out_nm: f64,
    /// Lateral offset angle γ; any non-zero value switches to eq. (13).
    pub offset_deg: f64,
    /// Tight-span damping coefficient D_chain, N·s/m.
    pub damping_ns_per_m: f64,
    /// Input sprocket torque (required when `tension_from = input`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_in_nm: Option<f64>,
}

impl OperatingPoint {
    /// A point at the given speed (rpm), output torque (N·m), offset (degrees)
    /// and damping (N·s/m), without an input torque.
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

    /// The point with its input sprocket torque, N·m (needed when `tension_from = input`).
    pub fn with_torque_in(mut self, torque_in_nm: f64) -> Self {
        self.torque_in_nm = Some(torque_in_nm);
        self
    }
}

/// Which efficiency equation applies: coplanar (γ = 0) or under lateral offset.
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
    /// The formula's name as outputs spell it (`eq12`, `eq13`).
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
    /// Which of eqs. (12) and (13) gave η.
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
    /// Wbush (eq. 10), bush articulation work, J.
    pub w_bush_j: f64,
    /// |Fd|.
    pub damping_force_n: f64,
    /// Articulations per second the friction energies are multiplied by.
    pub articulation_rate_per_s: f64,
    /// Input sprocket torque, N·m: the given one, or the one the losses add to the output.
    pub torque_in_nm: f64,
    /// Input power T_in·ω1, W.
    pub power_in_w: f64,
    /// Output power To·ω2, W.
    pub power_out_w: f64,
    /// Pin friction loss: articulation rate × Wpin, W.
    pub loss_pin_w: f64,
    /// Bush friction loss: articulation rate × Wbush, W.
    pub loss_bush_w: f64,
    /// Span damping loss |Fd|·ω1·R_s1, W.
    pub loss_damping_w: f64,
    /// Sum of the three losses, W.
    pub loss_total_w: f64,
    /// Shares of `loss_total_w` (0 when there is no loss at all).
    pub loss_pin_share: f64,
    /// Share of `loss_total_w` lost at the bush.
    pub loss_bush_share: f64,
    /// Share of `loss_total_w` lost to span damping.
    pub loss_damping_share: f64,
}

/// Why a model cannot predict at a point: which input, geometry value or option is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// An operating-point value out of range.
    #[error("operating point: {field} = {value} is invalid, expected {expected}")]
    InvalidInput {
        /// The operating point's field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// An operating-point value the model's options require is absent.
    #[error("operating point: {field} is required when {reason}")]
    MissingInput {
        /// The operating point's field.
        field: &'static str,
        /// The option that needs it.
        reason: &'static str,
    },
    /// A `[chain]` value out of range.
    #[error("chain geometry: {field} = {value} is invalid, expected {expected}")]
    InvalidGeometry {
        /// The `[chain]` key.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// A `[chain]` value the model's options require is absent.
    #[error("chain geometry: {field} is required when {reason}")]
    MissingGeometry {
        /// The `[chain]` key.
        field: &'static str,
        /// The option that needs it.
        reason: &'static str,
    },
    /// A `[model]` value out of range.
    #[error("model options: {field} = {value} is invalid, expected {expected}")]
    InvalidOption {
        /// The `[model]` key.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// β ≤ θ: the tooth force of eq. (8) would not be positive.
    #[error(
        "pressure angle β = {beta_deg}° must exceed the articulation angle θ = {theta_rad} rad, \
         otherwise sin(β − θ) in eq. (8) is not positive"
    )]
    BetaNotAboveTheta {
        /// The pressure angle β used, degrees.
        beta_deg: f64,
        /// The articulation angle θ used, rad.
        theta_rad: f64,
    },
    /// The multibody model refused the point or failed; its error, in words.
    #[error("{0}")]
    Multibody(String),
    /// With `tension_from = input`, the predicted loss takes all the input power.
    #[error(
        "operating point: torque_in_nm = {torque_in_nm} at {speed_in_rpm} rpm gives \
         {power_in_w} W, less than the predicted loss of {loss_w} W"
    )]
    LossExceedsInput {
        /// The input torque given, N·m.
        torque_in_nm: f64,
        /// The input speed, rpm.
        speed_in_rpm: f64,
        /// Input power T_in·ω1, W.
        power_in_w: f64,
        /// The predicted loss, W.
        loss_w: f64,
    },
}

/// An efficiency predictor: the Zhang–Tak equations, an efficiency map or
/// the multibody model, as the comparison and the grids use them.
pub trait EfficiencyModel {
    /// The model's name as predictions and reports carry it (`zhang-tak`,
    /// `multibody`, a map's name).
    fn name(&self) -> &str;
    /// The model's efficiency at one operating point.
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
