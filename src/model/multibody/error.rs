//! What can go wrong building or running the multibody model, each naming
//! the parameter or the check.

/// What can go wrong building or running the multibody model.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MultibodyError {
    #[error("multibody parameter {name} = {value} is invalid, expected {expected}")]
    Parameter {
        name: &'static str,
        value: f64,
        expected: String,
    },
    #[error("multibody geometry: {0}")]
    Geometry(String),
    #[error(
        "multibody step dt_s = {dt_s} s is unstable: {parameter} limits the step to below {limit_s} s"
    )]
    Unstable {
        dt_s: f64,
        parameter: &'static str,
        limit_s: f64,
    },
    #[error(
        "multibody run diverged at t = {t_s} s with dt_s = {dt_s} s (step bound by {parameter})"
    )]
    Diverged {
        t_s: f64,
        dt_s: f64,
        parameter: &'static str,
    },
    #[error(
        "multibody energy ledger does not close: residual {residual:e} of E_in, tolerance {tolerance:e} (dt_s = {dt_s} s)"
    )]
    LedgerOpen {
        residual: f64,
        tolerance: f64,
        dt_s: f64,
    },
    #[error(
        "multibody run not steady after steady.max_settle_s = {max_settle_s} s; last periods' η: {last_periods_pct:?} %"
    )]
    NotSteady {
        max_settle_s: f64,
        last_periods_pct: Vec<f64>,
    },
}
