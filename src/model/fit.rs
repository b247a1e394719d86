//! Least-squares fit of the Zhang–Tak model's free parameters (μ and
//! D_chain by default) to measured conditions.
//!
//! Levenberg–Marquardt written here rather than taken from a crate: with
//! two or three parameters the normal equations are a 3×3 solve, and the
//! available optimisation crates would bring a linear-algebra stack for it.
//! Marquardt's diagonal scaling makes the step independent of the
//! parameters' units (μ ≈ 0.1 against D ≈ 50 N·s/m).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::config::ChainGeometry;
use crate::core::campaign::CampaignReport;
use crate::math::linalg::{invert, solve};
use crate::model::compare::{CompareOptions, ErrorRange, compare};
use crate::model::{EfficiencyModel, ModelError, OperatingPoint, ZhangTak};

/// A model parameter the fit may vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitParameter {
    /// μ1 = μ2, one value for both contacts.
    Mu,
    /// μ1, pin–bush friction, alone.
    Mu1,
    /// μ2, bush–roller friction, alone.
    Mu2,
    /// D_chain, N·s/m.
    Damping,
}

impl FitParameter {
    /// Every parameter, in the order error messages list them; parsing looks names up here.
    pub const ALL: [FitParameter; 4] = [
        FitParameter::Mu,
        FitParameter::Mu1,
        FitParameter::Mu2,
        FitParameter::Damping,
    ];

    /// The parameter's command-line and JSON spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            FitParameter::Mu => "mu",
            FitParameter::Mu1 => "mu1",
            FitParameter::Mu2 => "mu2",
            FitParameter::Damping => "damping",
        }
    }

    /// The parameter's unit, empty for the dimensionless friction coefficients.
    pub fn unit(self) -> &'static str {
        match self {
            FitParameter::Damping => "N·s/m",
            _ => "",
        }
    }

    fn get(self, g: &ChainGeometry) -> f64 {
        match self {
            // Tied: start from the mean if the config holds two values.
            FitParameter::Mu => 0.5 * (g.mu1 + g.mu2),
            FitParameter::Mu1 => g.mu1,
            FitParameter::Mu2 => g.mu2,
            FitParameter::Damping => g.damping_ns_per_m,
        }
    }

    fn set(self, g: &mut ChainGeometry, v: f64) {
        match self {
            FitParameter::Mu => {
                g.mu1 = v;
                g.mu2 = v;
            }
            FitParameter::Mu1 => g.mu1 = v,
            FitParameter::Mu2 => g.mu2 = v,
            FitParameter::Damping => g.damping_ns_per_m = v,
        }
    }
}

impl fmt::Display for FitParameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for FitParameter {
    type Err = FitError;
    fn from_str(s: &str) -> Result<Self, FitError> {
        FitParameter::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| FitError::UnknownParameter(s.to_owned()))
    }
}

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// A parameter name that is none of mu, mu1, mu2, damping.
    #[error("unknown fit parameter '{0}', expected one of: mu, mu1, mu2, damping")]
    UnknownParameter(String),
    /// The parameter list is empty, repeats one, or ties `mu` with `mu1`/`mu2`.
    #[error("fit parameters: {0}")]
    BadParameters(String),
    /// No more usable conditions than parameters.
    #[error(
        "{points} usable conditions for {parameters} parameters: a fit needs more conditions than parameters{detail}"
    )]
    TooFewPoints {
        /// Usable conditions.
        points: usize,
        /// Parameters to fit.
        parameters: usize,
        /// The conditions skipped and why, in parentheses, or empty.
        detail: String,
    },
    /// Two or more parameters have proportional effects on η at these conditions; their names.
    #[error(
        "the conditions cannot tell {0} apart (their effects on η are proportional here); \
         fit fewer parameters, or add conditions that separate them (D needs a range of n/T, \
         μ1 against μ2 needs coplanar and offset runs)"
    )]
    NotIdentifiable(String),
    /// The model could not predict at the starting parameters.
    #[error("model at the starting parameters: {0}")]
    Model(#[from] ModelError),
}

/// One measured condition as the fit sees it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FitPoint {
    /// Mean input shaft speed of the condition's valid runs, rpm.
    pub speed_in_rpm: f64,
    /// Mean output sprocket torque of the condition's valid runs, N·m.
    pub torque_out_nm: f64,
    /// Mean input sprocket torque, N·m, when measured (for `tension_from = input`).
    pub torque_in_nm: Option<f64>,
    /// Lateral offset, degrees: the condition's, or the one assumed for conditions without.
    pub offset_deg: f64,
    /// Fraction.
    pub efficiency: f64,
    /// Standard uncertainty of `efficiency` (fraction), the weight's basis.
    pub u_efficiency: f64,
}

/// What to fit, and how long to try.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// The parameters varied, each at most once.
    pub parameters: Vec<FitParameter>,
    /// Levenberg–Marquardt iterations before giving up (the result then says not converged).
    pub max_iterations: usize,
    /// Lateral offset, degrees, for conditions that do not know theirs (recordings without events);
    /// None skips them.
    pub assume_offset_deg: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            parameters: vec![FitParameter::Mu, FitParameter::Damping],
            max_iterations: 200,
            assume_offset_deg: None,
        }
    }
}

/// One fitted parameter: where it started, where it ended, how sure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FittedParameter {
    /// Which parameter.
    pub name: FitParameter,
    /// Its unit (`N·s/m` for D_chain, empty for μ).
    pub unit: &'static str,
    /// The value the fit started from: the config's.
    pub initial: f64,
    /// The fitted value.
    pub value: f64,
    /// Its standard error, from the covariance scaled by χ²/dof.
    pub standard_error: f64,
    /// The fit ended on the bound value ≥ 0; the standard error then means little.
    pub at_bound: bool,
}

/// How the conditions were weighted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Each condition weighted by 1/u², u its combined standard uncertainty.
    CombinedUncertainty,
    /// Some condition had no usable uncertainty, so all count equally.
    Unweighted,
}

/// A fit's outcome, as `chainrig fit` prints and writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitResult {
    /// The model's name (`zhang-tak`).
    pub model: String,
    /// The Zhang–Tak preset the fit used.
    pub preset: String,
    /// The fitted parameters, in the order asked.
    pub parameters: Vec<FittedParameter>,
    /// Correlation matrix of the parameters, in `parameters` order.
    pub correlation: Vec<Vec<f64>>,
    /// Conditions fitted.
    pub points: usize,
    /// Conditions minus parameters.
    pub degrees_of_freedom: usize,
    /// How the conditions were weighted.
    pub weighting: Weighting,
    /// Weighted residual sum of squares per degree of freedom. The
    /// covariance is scaled by it, so the standard errors reflect the
    /// scatter the data show rather than the stated budget (much of which,
    /// the transducers' accuracy class, is systematic and does not scatter).
    pub chi2_per_dof: f64,
    /// RMS of Δ = η_meas − η_model in points, before and after.
    pub residual_rms_points_before: f64,
    /// RMS of Δ at the fitted parameters, points.
    pub residual_rms_points_after: f64,
    /// min–max |Δ| over the fitted conditions, before and after.
    pub error_range_before: Option<ErrorRange>,
    /// min–max |Δ| over the fitted conditions, at the fitted parameters.
    pub error_range_after: Option<ErrorRange>,
    /// Levenberg–Marquardt iterations run.
    pub iterations: usize,
    /// Whether the iteration met its convergence test before the limit.
    pub converged: bool,
    /// The geometry with the fitted values in place.
    pub geometry: ChainGeometry,
    /// Conditions left out, and why.
    pub skipped: Vec<String>,
}

impl FitResult {
    /// The fitted value of one parameter, if it was fitted.
    pub fn value(&self, p: FitParameter) -> Option<&FittedParameter> {
        self.parameters.iter().find(|f| f.name == p)
    }

    /// The result as pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("fit results serialise");
        s.push('\n');
        s
    }
}

/// Conditions of campaigns as fit points; the skipped ones with their reason.
pub fn points_from_reports(
    reports: &[&CampaignReport],
    assume_offset_deg: Option<f64>,
) -> (Vec<FitPoint>, Vec<String>) {
    let mut points = Vec::new();
    let mut skipped = Vec::new();
    for (k, r) in reports.iter().enumerate() {
        let name = r
            .recording
            .clone()
            .unwrap_or_else(|| format!("campaign {}", k + 1));
        for c in &r.conditions {
            let why = if c.runs_valid == 0 {
                Some("no valid runs".to_string())
            } else if !(c.efficiency_mean.is_finite()
                && c.speed_in_rpm.is_finite()
                && c.torque_out_nm.is_finite())
            {
                Some("measured values are not numbers".into())
            } else if c.condition.offset_deg.is_none() && assume_offset_deg.is_none() {
                Some("offset unknown".into())
            } else {
                None
            };
            if let Some(why) = why {
                skipped.push(format!("{name} condition {}: {why}", c.condition.index));
                continue;
            }
            points.push(FitPoint {
                speed_in_rpm: c.speed_in_rpm,
                torque_out_nm: c.torque_out_nm,
                torque_in_nm: c.torque_in_nm.is_finite().then_some(c.torque_in_nm),
                offset_deg: c.condition.offset_deg.or(assume_offset_deg).unwrap_or(0.0),
                efficiency: c.efficiency_mean,
                u_efficiency: c.u_combined,
            });
        }
    }
    (points, skipped)
}

fn with_params(base: &ZhangTak, params: &[FitParameter], values: &[f64]) -> ZhangTak {
    let mut m = base.clone();
    for (p, &v) in params.iter().zip(values) {
        p.set(&mut m.geometry, v);
    }
    m
}

fn predict_all(model: &ZhangTak, points: &[FitPoint]) -> Result<Vec<f64>, ModelError> {
    points
        .iter()
        .map(|p| {
            model
                .predict(&OperatingPoint {
                    speed_in_rpm: p.speed_in_rpm,
                    torque_out_nm: p.torque_out_nm,
                    offset_deg: p.offset_deg,
                    damping_ns_per_m: model.geometry.damping_ns_per_m,
                    torque_in_nm: p.torque_in_nm,
                })
                .map(|x| x.efficiency)
        })
        .collect()
}

/// Fit `opts.parameters` of `base` to `points`.
pub fn fit_points(
    base: &ZhangTak,
    points: &[FitPoint],
    opts: &FitOptions,
) -> Result<FitResult, FitError> {
    check_parameters(&opts.parameters, points.len())?;
    let problem = Problem::new(base, &opts.parameters, points);
    let initial: Vec<f64> = problem
        .params
        .iter()
        .map(|p| p.get(&base.geometry))
        .collect();
    let solution = problem.iterate(&initial, opts.max_iterations)?;
    problem.result(&initial, &solution)
}

/// The parameters are some of μ, μ1, μ2, D, each once, `mu` not with the
/// others it ties, and fewer than the points.
fn check_parameters(params: &[FitParameter], n: usize) -> Result<(), FitError> {
    if params.is_empty() {
        return Err(FitError::BadParameters(
            "no parameter to fit, expected some of mu, mu1, mu2, damping".into(),
        ));
    }
    for (i, p) in params.iter().enumerate() {
        if params[..i].contains(p) {
            return Err(FitError::BadParameters(format!("'{p}' is listed twice")));
        }
    }
    let has = |p| params.contains(&p);
    if has(FitParameter::Mu) && (has(FitParameter::Mu1) || has(FitParameter::Mu2)) {
        return Err(FitError::BadParameters(
            "'mu' ties μ1 = μ2 and cannot be combined with 'mu1' or 'mu2'".into(),
        ));
    }
    let k = params.len();
    if n <= k {
        return Err(FitError::TooFewPoints {
            points: n,
            parameters: k,
            detail: String::new(),
        });
    }
    Ok(())
}

/// The least-squares problem: the model's parameters against the points,
/// each residual weighted by its point's combined uncertainty when every
/// point has one.
struct Problem<'a> {
    base: &'a ZhangTak,
    params: &'a [FitParameter],
    points: &'a [FitPoint],
    weighted: bool,
    sigma: Vec<f64>,
}

/// Where the iteration ended: the values, their residuals and cost, the
/// normal matrix there, and the residuals at the start.
struct Solution {
    values: Vec<f64>,
    residuals: Vec<f64>,
    cost: f64,
    normal: Vec<Vec<f64>>,
    residuals_before: Vec<f64>,
    iterations: usize,
    converged: bool,
}

impl<'a> Problem<'a> {
    fn new(base: &'a ZhangTak, params: &'a [FitParameter], points: &'a [FitPoint]) -> Self {
        let weighted = points
            .iter()
            .all(|p| p.u_efficiency.is_finite() && p.u_efficiency > 0.0);
        let sigma = points
            .iter()
            .map(|p| if weighted { p.u_efficiency } else { 1.0 })
            .collect();
        Problem {
            base,
            params,
            points,
            weighted,
            sigma,
        }
    }

    fn k(&self) -> usize {
        self.params.len()
    }

    fn residuals(&self, values: &[f64]) -> Result<Vec<f64>, ModelError> {
        let eta = predict_all(&with_params(self.base, self.params, values), self.points)?;
        Ok(eta
            .iter()
            .zip(self.points)
            .zip(&self.sigma)
            .map(|((e, p), s)| (p.efficiency - e) / s)
            .collect())
    }

    /// Central differences: the model is smooth and cheap; a step relative
    /// to the parameter's size keeps μ and D equally well resolved.
    fn jacobian(&self, values: &[f64]) -> Result<Vec<Vec<f64>>, ModelError> {
        let mut cols = Vec::with_capacity(self.k());
        for j in 0..self.k() {
            let h = 1e-6 * values[j].abs().max(1e-3);
            let mut up = values.to_vec();
            let mut down = values.to_vec();
            up[j] += h;
            down[j] = (down[j] - h).max(0.0);
            let dh = up[j] - down[j];
            let (ru, rd) = (self.residuals(&up)?, self.residuals(&down)?);
            cols.push(ru.iter().zip(&rd).map(|(a, b)| (a - b) / dh).collect());
        }
        Ok(cols)
    }

    /// JᵀJ and Jᵀr.
    fn normal(&self, cols: &[Vec<f64>], r: &[f64]) -> (Vec<Vec<f64>>, Vec<f64>) {
        let k = self.k();
        let a: Vec<Vec<f64>> = (0..k)
            .map(|i| {
                (0..k)
                    .map(|j| cols[i].iter().zip(&cols[j]).map(|(x, y)| x * y).sum())
                    .collect()
            })
            .collect();
        let g: Vec<f64> = (0..k)
            .map(|i| cols[i].iter().zip(r).map(|(x, y)| x * y).sum())
            .collect();
        (a, g)
    }

    fn names(&self) -> String {
        self.params
            .iter()
            .map(|p| p.as_str())
            .collect::<Vec<_>>()
            .join(" and ")
    }

    fn check_identifiable(&self, a: &[Vec<f64>]) -> Result<(), FitError> {
        let k = self.k();
        // Scale to unit diagonal: the pivot then measures how much of a
        // parameter's effect the others cannot explain.
        let d: Vec<f64> = (0..k).map(|i| a[i][i].sqrt()).collect();
        if d.iter().any(|&x| x.is_nan() || x <= 0.0) {
            return Err(FitError::NotIdentifiable(self.names()));
        }
        let s: Vec<Vec<f64>> = (0..k)
            .map(|i| (0..k).map(|j| a[i][j] / (d[i] * d[j])).collect())
            .collect();
        match invert(&s) {
            Some(inv) if (0..k).all(|i| inv[i][i].is_finite() && inv[i][i] < 1e10) => Ok(()),
            _ => Err(FitError::NotIdentifiable(self.names())),
        }
    }

    /// Levenberg–Marquardt from `initial`, the parameters kept ≥ 0.
    fn iterate(&self, initial: &[f64], max_iterations: usize) -> Result<Solution, FitError> {
        let k = self.k();
        let cost = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
        let mut p = initial.to_vec();
        let mut r = self.residuals(&p)?;
        let mut c = cost(&r);
        let r_before = r.clone();
        let mut cols = self.jacobian(&p)?;
        let (mut a, mut g) = self.normal(&cols, &r);
        self.check_identifiable(&a)?;

        let mut lambda = 1e-3;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < max_iterations {
            iterations += 1;
            // Residual r = y − f, J = ∂r/∂p = −∂f/∂p; the Gauss–Newton step
            // solves (JᵀJ + λ·diag) δ = −Jᵀr.
            let damped: Vec<Vec<f64>> = (0..k)
                .map(|i| {
                    (0..k)
                        .map(|j| a[i][j] + if i == j { lambda * a[i][i] } else { 0.0 })
                        .collect()
                })
                .collect();
            let rhs: Vec<f64> = g.iter().map(|x| -x).collect();
            let Some(step) = solve(&damped, &rhs) else {
                return Err(FitError::NotIdentifiable(self.names()));
            };
            let trial: Vec<f64> = p.iter().zip(&step).map(|(v, d)| (v + d).max(0.0)).collect();
            let accepted = match self.residuals(&trial) {
                Ok(rt) => {
                    let ct = cost(&rt);
                    if ct <= c {
                        let small_step = trial
                            .iter()
                            .zip(&p)
                            .all(|(t, v)| (t - v).abs() <= 1e-10 * (v.abs() + 1e-10));
                        let small_gain = c - ct <= 1e-14 * c.max(1e-300);
                        p = trial;
                        r = rt;
                        c = ct;
                        if small_step || small_gain {
                            converged = true;
                        }
                        true
                    } else {
                        false
                    }
                }
                // A step into a region the model rejects is just a bad step.
                Err(_) => false,
            };
            if accepted {
                lambda = (lambda / 3.0).max(1e-12);
                cols = self.jacobian(&p)?;
                (a, g) = self.normal(&cols, &r);
                if converged {
                    break;
                }
            } else {
                lambda *= 4.0;
                if lambda > 1e12 {
                    // No step lowers the cost: we sit at the minimum to working precision.
                    converged = true;
                    break;
                }
            }
        }
        self.check_identifiable(&a)?;
        Ok(Solution {
            values: p,
            residuals: r,
            cost: c,
            normal: a,
            residuals_before: r_before,
            iterations,
            converged,
        })
    }

    /// The fit as reported: values with standard errors scaled by χ²/dof,
    /// their correlation, and the residuals' RMS before and after.
    fn result(&self, initial: &[f64], sol: &Solution) -> Result<FitResult, FitError> {
        let (k, n) = (self.k(), self.points.len());
        let dof = n - k;
        let chi2_per_dof = sol.cost / dof as f64;
        let inv = invert(&sol.normal).ok_or_else(|| FitError::NotIdentifiable(self.names()))?;
        let cov: Vec<Vec<f64>> = inv
            .iter()
            .map(|row| row.iter().map(|v| v * chi2_per_dof).collect())
            .collect();
        let se: Vec<f64> = (0..k).map(|i| cov[i][i].max(0.0).sqrt()).collect();
        let correlation = (0..k)
            .map(|i| {
                (0..k)
                    .map(|j| cov[i][j] / (se[i] * se[j]))
                    .collect::<Vec<f64>>()
            })
            .collect();

        let fitted = with_params(self.base, self.params, &sol.values);
        let rms = |res: &[f64]| {
            let s: f64 = res
                .iter()
                .zip(&self.sigma)
                .map(|(x, s)| (x * s * 100.0).powi(2))
                .sum();
            (s / n as f64).sqrt()
        };
        let parameters = self
            .params
            .iter()
            .zip(initial)
            .zip(&sol.values)
            .zip(&se)
            .map(
                |(((&name, &initial), &value), &standard_error)| FittedParameter {
                    name,
                    unit: name.unit(),
                    initial,
                    value,
                    standard_error,
                    at_bound: value == 0.0,
                },
            )
            .collect();
        let base = self.base;
        Ok(FitResult {
            model: base.name().to_owned(),
            preset: base.options.preset.as_str().to_owned(),
            parameters,
            correlation,
            points: n,
            degrees_of_freedom: dof,
            weighting: if self.weighted {
                Weighting::CombinedUncertainty
            } else {
                Weighting::Unweighted
            },
            chi2_per_dof,
            residual_rms_points_before: rms(&sol.residuals_before),
            residual_rms_points_after: rms(&sol.residuals),
            error_range_before: None,
            error_range_after: None,
            iterations: sol.iterations,
            converged: sol.converged,
            geometry: fitted.geometry,
            skipped: Vec::new(),
        })
    }
}

/// Fit to the pooled conditions of one or more campaigns (one chain), and
/// state the error range before and after over the compared conditions.
pub fn fit_reports(
    base: &ZhangTak,
    reports: &[&CampaignReport],
    opts: &FitOptions,
) -> Result<FitResult, FitError> {
    let (points, skipped) = points_from_reports(reports, opts.assume_offset_deg);
    let mut result = fit_points(base, &points, opts).map_err(|e| match e {
        FitError::TooFewPoints {
            points, parameters, ..
        } if !skipped.is_empty() => FitError::TooFewPoints {
            points,
            parameters,
            detail: format!(" ({} skipped: {})", skipped.len(), skipped.join("; ")),
        },
        e => e,
    })?;
    let fitted = ZhangTak {
        geometry: result.geometry.clone(),
        options: base.options,
    };
    let range = |m: &ZhangTak| {
        let copts = CompareOptions {
            damping_ns_per_m: m.geometry.damping_ns_per_m,
            assume_offset_deg: opts.assume_offset_deg,
        };
        let all: Vec<_> = reports
            .iter()
            .flat_map(|r| compare(r, m, &copts).conditions)
            .collect();
        ErrorRange::of(&all)
    };
    result.error_range_before = range(base);
    result.error_range_after = range(&fitted);
    result.skipped = skipped;
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelOptions;

    fn base() -> ZhangTak {
        ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap()
    }

    /// Points generated by the model itself at μ, D, with a deterministic
    /// ±`wiggle` pattern on η.
    fn synthetic(mu: f64, d: f64, wiggle: f64) -> Vec<FitPoint> {
        let mut g = ChainGeometry::table1();
        g.mu1 = mu;
        g.mu2 = mu;
        g.damping_ns_per_m = d;
        let truth = ZhangTak::new(g, ModelOptions::default()).unwrap();
        let mut out = Vec::new();
        let mut sign = 1.0;
        for speed in [40.0, 60.0, 80.0] {
            for torque in [5.0, 7.0, 9.0] {
                for offset in [0.0, 2.0] {
                    let eta = truth
                        .predict(&OperatingPoint::new(speed, torque, offset, d))
                        .unwrap()
                        .efficiency;
                    out.push(FitPoint {
                        speed_in_rpm: speed,
                        torque_out_nm: torque,
                        torque_in_nm: None,
                        offset_deg: offset,
                        efficiency: eta + sign * wiggle,
                        u_efficiency: 0.001,
                    });
                    sign = -sign;
                }
            }
        }
        out
    }

    #[test]
    fn exact_data_give_back_the_parameters() {
        let r = fit_points(
            &base(),
            &synthetic(0.085, 47.0, 0.0),
            &FitOptions::default(),
        )
        .unwrap();
        assert!(r.converged);
        let mu = r.value(FitParameter::Mu).unwrap();
        let d = r.value(FitParameter::Damping).unwrap();
        assert!((mu.value - 0.085).abs() < 1e-8, "{mu:?}");
        assert!((d.value - 47.0).abs() < 1e-5, "{d:?}");
        assert_eq!(mu.initial, 0.11);
        assert_eq!(d.initial, 60.0);
        assert!(r.residual_rms_points_after < 1e-7);
        assert!(r.residual_rms_points_before > 0.1);
        assert_eq!(r.geometry.mu1, r.geometry.mu2);
        assert_eq!(r.degrees_of_freedom, 16);
        assert_eq!(r.weighting, Weighting::CombinedUncertainty);
    }

    #[test]
    fn standard_errors_match_the_linearised_scatter() {
        // A ±w wiggle gives residual RMS ≈ w; the standard errors must
        // scale with it, and the fit must stay within them of the truth.
        let w = 0.0005;
        let r = fit_points(&base(), &synthetic(0.10, 50.0, w), &FitOptions::default()).unwrap();
        let mu = r.value(FitParameter::Mu).unwrap();
        let d = r.value(FitParameter::Damping).unwrap();
        assert!((r.residual_rms_points_after - w * 100.0).abs() < 0.2 * w * 100.0);
        assert!(mu.standard_error > 0.0 && d.standard_error > 0.0);
        assert!((mu.value - 0.10).abs() < 3.0 * mu.standard_error, "{mu:?}");
        assert!((d.value - 50.0).abs() < 3.0 * d.standard_error, "{d:?}");
        let r2 = fit_points(
            &base(),
            &synthetic(0.10, 50.0, 2.0 * w),
            &FitOptions::default(),
        )
        .unwrap();
        let ratio = r2.value(FitParameter::Mu).unwrap().standard_error / mu.standard_error;
        assert!((ratio - 2.0).abs() < 0.05, "{ratio}");
        // χ²/dof with u = 0.001 and residuals ≈ w: (w/u)² = 0.25.
        assert!(
            (r.chi2_per_dof - 0.25 * 18.0 / 16.0).abs() < 0.03,
            "{}",
            r.chi2_per_dof
        );
        assert!(r.correlation[0][1].abs() < 1.0 && r.correlation[0][0] == 1.0);
    }

    #[test]
    fn inputs_that_cannot_determine_the_fit_are_refused() {
        let pts = synthetic(0.1, 50.0, 0.0);
        let e = fit_points(&base(), &pts[..2], &FitOptions::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "2 usable conditions for 2 parameters: a fit needs more conditions than parameters"
        );
        // One speed, one torque: D·n/T never changes, so μ and D trade off.
        let same: Vec<FitPoint> = pts
            .iter()
            .filter(|p| p.speed_in_rpm == 60.0 && p.torque_out_nm == 7.0 && p.offset_deg == 0.0)
            .flat_map(|p| [*p, *p, *p, *p])
            .collect();
        let e = fit_points(&base(), &same, &FitOptions::default()).unwrap_err();
        assert!(matches!(e, FitError::NotIdentifiable(_)), "{e}");
        // Coplanar only: μ1 and μ2 each scale a loss in fixed proportion to
        // P_out. Eq. (13) changes the pin term alone, so offset runs separate them.
        let coplanar: Vec<FitPoint> = pts
            .iter()
            .copied()
            .filter(|p| p.offset_deg == 0.0)
            .collect();
        let opts = FitOptions {
            parameters: vec![FitParameter::Mu1, FitParameter::Mu2],
            ..FitOptions::default()
        };
        let e = fit_points(&base(), &coplanar, &opts).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the conditions cannot tell mu1 and mu2 apart (their effects on η are proportional \
             here); fit fewer parameters, or add conditions that separate them (D needs a range \
             of n/T, μ1 against μ2 needs coplanar and offset runs)"
        );
        let mut split = ChainGeometry::table1();
        split.mu1 = 0.09;
        split.mu2 = 0.13;
        let truth = ZhangTak::new(split, ModelOptions::default()).unwrap();
        let mixed: Vec<FitPoint> = pts
            .iter()
            .map(|p| FitPoint {
                efficiency: truth
                    .predict(&OperatingPoint::new(
                        p.speed_in_rpm,
                        p.torque_out_nm,
                        p.offset_deg,
                        60.0,
                    ))
                    .unwrap()
                    .efficiency,
                ..*p
            })
            .collect();
        let r = fit_points(&base(), &mixed, &opts).unwrap();
        assert!(
            (r.parameters[0].value - 0.09).abs() < 1e-6,
            "{:?}",
            r.parameters
        );
        assert!(
            (r.parameters[1].value - 0.13).abs() < 1e-6,
            "{:?}",
            r.parameters
        );
        let bad = |params: Vec<FitParameter>| {
            fit_points(
                &base(),
                &pts,
                &FitOptions {
                    parameters: params,
                    ..FitOptions::default()
                },
            )
            .unwrap_err()
            .to_string()
        };
        assert!(bad(vec![]).contains("no parameter to fit"));
        assert!(bad(vec![FitParameter::Mu, FitParameter::Mu1]).contains("cannot be combined"));
        assert!(bad(vec![FitParameter::Damping, FitParameter::Damping]).contains("twice"));
        assert_eq!(
            "friction".parse::<FitParameter>().unwrap_err().to_string(),
            "unknown fit parameter 'friction', expected one of: mu, mu1, mu2, damping"
        );
        assert_eq!("mu".parse::<FitParameter>().unwrap(), FitParameter::Mu);
    }

    #[test]
    fn single_parameter_fit_and_bound() {
        let opts = FitOptions {
            parameters: vec![FitParameter::Damping],
            ..FitOptions::default()
        };
        let r = fit_points(&base(), &synthetic(0.11, 72.0, 0.0), &opts).unwrap();
        assert!((r.parameters[0].value - 72.0).abs() < 1e-5);
        // Data more efficient than any D >= 0 allows: the fit stops at 0.
        let mut pts = synthetic(0.11, 0.0, 0.0);
        for p in &mut pts {
            p.efficiency += 0.002;
        }
        let r = fit_points(&base(), &pts, &opts).unwrap();
        assert_eq!(r.parameters[0].value, 0.0);
        assert!(r.parameters[0].at_bound);
    }
}
