//! What can go wrong building or running the multibody model, each naming
//! the parameter or the check.

/// What can go wrong building or running the multibody model.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MultibodyError {
    /// A parameter out of range.
    #[error("multibody parameter {name} = {value} is invalid, expected {expected}")]
    Parameter {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: String,
    },
    /// The tooth profile or chain length cannot be built; why.
    #[error("multibody geometry: {0}")]
    Geometry(String),
    /// A given step above the stability limit.
    #[error(
        "multibody step dt_s = {dt_s} s is unstable: {parameter} limits the step to below {limit_s} s"
    )]
    Unstable {
        /// The step given, s.
        dt_s: f64,
        /// The parameter whose limit binds.
        parameter: &'static str,
        /// The limit, s.
        limit_s: f64,
    },
    /// The run blew up (η or the kinetic energy not finite, or exploding).
    #[error(
        "multibody run diverged at t = {t_s} s with dt_s = {dt_s} s (step bound by {parameter})"
    )]
    Diverged {
        /// Simulated time when it was seen, s.
        t_s: f64,
        /// The step, s.
        dt_s: f64,
        /// The parameter that bounds the step.
        parameter: &'static str,
    },
    /// Input energy minus output, stored and lost energy does not vanish over
    /// the window: the run is not trusted.
    #[error(
        "multibody energy ledger does not close: residual {residual:e} of E_in, tolerance {tolerance:e} (dt_s = {dt_s} s)"
    )]
    LedgerOpen {
        /// The residual, as a fraction of E_in.
        residual: f64,
        /// `ledger_tolerance`.
        tolerance: f64,
        /// The step, s.
        dt_s: f64,
    },
    /// η per period did not settle by `steady.max_settle_s`.
    #[error(
        "multibody run not steady after steady.max_settle_s = {max_settle_s} s; last periods' η: {last_periods_pct:?} %"
    )]
    NotSteady {
        /// The limit, s.
        max_settle_s: f64,
        /// η of the last periods, percent.
        last_periods_pct: Vec<f64>,
    },
}
