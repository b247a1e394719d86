//! Support-bearing loss as a fit: the drag torque T_b(ω) of one shaft's
//! bearings, fitted from a chain-off speed sweep by weighted least squares,
//! with the fit's covariance so its uncertainty reaches every result that
//! uses it. The file that stores two of these is `config::calibration`.

use serde::{Deserialize, Serialize};

use crate::math::linalg::invert;
use crate::math::units::rpm_to_rad_s;

/// The functional form of T_b(ω). ω in rad/s, torque in N·m.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FitForm {
    /// T_b = c0 + c1·ω (+ c2·ω² for order 2).
    Polynomial,
    /// T_b = c0·sign(ω) + c1·ω: dry friction plus viscous drag.
    CoulombViscous,
}

/// One shaft's fitted bearing loss.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BearingFit {
    /// The drag law's form.
    pub form: FitForm,
    /// Coefficients in N·m, N·m/(rad/s), N·m/(rad/s)².
    pub coefficients: Vec<f64>,
    /// Covariance of the coefficients, row-major, same units squared.
    pub covariance: Vec<Vec<f64>>,
    /// Standard deviation of the measured drag about the fit, N·m (at the points' mean weight).
    pub residual_sd_nm: f64,
    /// Coefficient of determination of the fit, weighted.
    pub r_squared: f64,
    /// Lowest |speed| the points cover, rpm.
    pub speed_min_rpm: f64,
    /// Highest |speed| the points cover, rpm.
    pub speed_max_rpm: f64,
    /// The measured points the fit came from: [speed rpm, drag N·m].
    #[serde(default)]
    pub points: Vec<[f64; 2]>,
}

fn basis(form: FitForm, order: usize, omega_rad_s: f64, out: &mut [f64; 3]) -> usize {
    match form {
        FitForm::Polynomial => {
            out[0] = 1.0;
            out[1] = omega_rad_s;
            out[2] = omega_rad_s * omega_rad_s;
            order + 1
        }
        FitForm::CoulombViscous => {
            out[0] = omega_rad_s.signum();
            out[1] = omega_rad_s;
            2
        }
    }
}

impl BearingFit {
    /// The fit's basis functions at a speed, and how many it has.
    fn basis_at(&self, speed_rad_s: f64) -> ([f64; 3], usize) {
        let mut x = [0.0; 3];
        let order = self.coefficients.len().saturating_sub(1);
        let n = basis(self.form, order, speed_rad_s, &mut x);
        (x, n)
    }

    /// Drag torque at a shaft speed.
    pub fn torque_nm(&self, speed_rad_s: f64) -> f64 {
        let (x, n) = self.basis_at(speed_rad_s);
        self.coefficients
            .iter()
            .take(n)
            .zip(x)
            .map(|(c, x)| c * x)
            .sum()
    }

    /// Standard uncertainty of the fitted drag at a speed: √(xᵀ Σ x).
    pub fn u_torque_nm(&self, speed_rad_s: f64) -> f64 {
        let (x, n) = self.basis_at(speed_rad_s);
        let mut v = 0.0;
        for i in 0..n.min(self.covariance.len()) {
            for j in 0..n.min(self.covariance[i].len()) {
                v += x[i] * self.covariance[i][j] * x[j];
            }
        }
        v.max(0.0).sqrt()
    }

    /// Whether a speed (rpm, either sign) lies within the speeds the points cover.
    pub fn covers_rpm(&self, speed_rpm: f64) -> bool {
        let s = speed_rpm.abs();
        s >= self.speed_min_rpm && s <= self.speed_max_rpm
    }

    /// Weighted least squares of drag over speed. `points` are
    /// (speed rpm, drag N·m, weight); weight 1/σ² where σ is known, else 1.
    /// Written by hand: a 3×3 normal-equation solve does not justify a
    /// linear-algebra dependency.
    pub fn fit(
        points: &[(f64, f64, f64)],
        form: FitForm,
        order: usize,
    ) -> Result<BearingFit, String> {
        let order = if form == FitForm::CoulombViscous {
            1
        } else {
            order
        };
        if !(1..=2).contains(&order) {
            return Err(format!("order: expected 1 or 2, found {order}"));
        }
        let p = order + 1;
        if points.len() <= p {
            return Err(format!(
                "points: expected more than {p} points for a {p}-coefficient fit, found {}",
                points.len()
            ));
        }
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [0.0f64; 3];
        let mut x = [0.0; 3];
        let mut wsum = 0.0;
        let mut ysum = 0.0;
        for &(rpm, y, w) in points {
            if !(rpm.is_finite() && y.is_finite() && w.is_finite() && w > 0.0) {
                return Err(format!(
                    "points: expected finite values and a positive weight, found ({rpm}, {y}, {w})"
                ));
            }
            basis(form, order, rpm_to_rad_s(rpm), &mut x);
            for i in 0..p {
                atb[i] += w * x[i] * y;
                for j in 0..p {
                    ata[i][j] += w * x[i] * x[j];
                }
            }
            wsum += w;
            ysum += w * y;
        }
        let undetermined = "points: the speeds do not determine the fit (all at one speed?)";
        let mut speeds: Vec<f64> = points.iter().map(|pt| pt.0).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        if speeds.len() < p {
            return Err(undetermined.into());
        }
        let normal: Vec<Vec<f64>> = ata[..p].iter().map(|row| row[..p].to_vec()).collect();
        let inv = invert(&normal).ok_or(undetermined)?;
        let mut c = vec![0.0; p];
        for i in 0..p {
            c[i] = (0..p).map(|j| inv[i][j] * atb[j]).sum();
        }
        let ymean = ysum / wsum;
        let (mut ss_res, mut ss_tot) = (0.0, 0.0);
        for &(rpm, y, w) in points {
            basis(form, order, rpm_to_rad_s(rpm), &mut x);
            let f: f64 = (0..p).map(|i| c[i] * x[i]).sum();
            ss_res += w * (y - f) * (y - f);
            ss_tot += w * (y - ymean) * (y - ymean);
        }
        let dof = (points.len() - p) as f64;
        // Residual variance scales the covariance: weights give relative
        // precision, the residuals say how large it really is.
        let s2 = ss_res / dof;
        let covariance = (0..p)
            .map(|i| (0..p).map(|j| inv[i][j] * s2).collect())
            .collect();
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.0.abs()), hi.max(p.0.abs()))
            });
        Ok(BearingFit {
            form,
            coefficients: c,
            covariance,
            residual_sd_nm: s2.sqrt() / (wsum / points.len() as f64).sqrt(),
            r_squared: if ss_tot > 0.0 {
                1.0 - ss_res / ss_tot
            } else {
                1.0
            },
            speed_min_rpm: lo,
            speed_max_rpm: hi,
            points: points.iter().map(|&(s, t, _)| [s, t]).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::units::rad_s_to_rpm;

    #[test]
    fn fit_matches_a_hand_calculation() {
        // Speeds chosen at ω = 1, 2, 3 rad/s with drag 1, 2, 4 mN·m: by hand,
        // x̄ = 2, ȳ = 7/3, Sxy = 3/1·… → slope = Σ(x−x̄)(y−ȳ)/Σ(x−x̄)² = 3/2,
        // intercept = ȳ − 1.5·x̄ = −2/3 (mN·m); residuals (1/6, −1/3, 1/6),
        // s² = (1/36 + 1/9 + 1/36)/1 = 1/6.
        let pts: Vec<(f64, f64, f64)> = [(1.0, 1e-3), (2.0, 2e-3), (3.0, 4e-3)]
            .iter()
            .map(|&(w, t)| (rad_s_to_rpm(w), t, 1.0))
            .collect();
        let f = BearingFit::fit(&pts, FitForm::Polynomial, 1).unwrap();
        assert!((f.coefficients[0] - (-2.0 / 3.0) * 1e-3).abs() < 1e-15);
        assert!((f.coefficients[1] - 1.5e-3).abs() < 1e-15);
        let s2: f64 = 1.0 / 6.0 * 1e-6;
        assert!((f.residual_sd_nm - s2.sqrt()).abs() < 1e-12);
        // Var(slope) = s²/Σ(x−x̄)² = s²/2; Var(intercept) = s²·Σx²/(n·Sxx) = s²·14/6.
        assert!((f.covariance[1][1] - s2 / 2.0).abs() < 1e-18);
        assert!((f.covariance[0][0] - s2 * 14.0 / 6.0).abs() < 1e-18);
        // u(T_b) at ω = x̄ is s/√n: the mean is best known.
        assert!((f.u_torque_nm(2.0) - (s2 / 3.0).sqrt()).abs() < 1e-12);
        assert!(f.covers_rpm(rad_s_to_rpm(2.0)) && !f.covers_rpm(rad_s_to_rpm(0.5)));
        assert!((f.torque_nm(4.0) - (-2.0 / 3.0 + 6.0) * 1e-3).abs() < 1e-15);
    }

    #[test]
    fn exact_points_give_exact_coefficients_and_zero_covariance() {
        let pts: Vec<(f64, f64, f64)> = (0..10)
            .map(|i| {
                let rpm = 50.0 + 25.0 * i as f64;
                (
                    rpm,
                    0.03 + 0.0015 * crate::math::units::rpm_to_rad_s(rpm),
                    1.0,
                )
            })
            .collect();
        let f = BearingFit::fit(&pts, FitForm::Polynomial, 1).unwrap();
        assert!((f.coefficients[0] - 0.03).abs() < 1e-12);
        assert!((f.coefficients[1] - 0.0015).abs() < 1e-12);
        assert!(f.residual_sd_nm < 1e-12);
        assert_eq!((f.speed_min_rpm, f.speed_max_rpm), (50.0, 275.0));
    }

    #[test]
    fn degenerate_inputs_are_refused_with_the_field() {
        let same = vec![(100.0, 0.05, 1.0); 5];
        assert!(
            BearingFit::fit(&same, FitForm::Polynomial, 1)
                .unwrap_err()
                .starts_with("points:")
        );
        let few = vec![(100.0, 0.05, 1.0), (200.0, 0.06, 1.0)];
        assert!(
            BearingFit::fit(&few, FitForm::Polynomial, 1)
                .unwrap_err()
                .contains("more than 2 points")
        );
        assert!(
            BearingFit::fit(&few, FitForm::Polynomial, 3)
                .unwrap_err()
                .starts_with("order:")
        );
    }
}
