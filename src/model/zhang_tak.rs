//! The Zhang & Tak (2020) analytical model under a chosen reading
//! (`docs/model.md`): pin, bush and damping losses per articulation.

use std::f64::consts::PI;

use crate::config::{
    Beta, ChainGeometry, ContactFactor, ModelOptions, Preset, TensionFrom, ThetaFrom,
};
use crate::math::units::S_PER_MIN;
use crate::model::{
    EfficiencyModel, LossBreakdown, ModelError, OffsetFormula, OperatingPoint, Prediction,
    positive_input, validate_damping, validate_offset,
};

/// The geometry checks Zhang–Tak needs before it computes anything.
fn validate_geometry(g: &ChainGeometry) -> Result<(), ModelError> {
    let geo = |field, value, expected| ModelError::InvalidGeometry {
        field,
        value,
        expected,
    };
    for (field, value) in [("mu1", g.mu1), ("mu2", g.mu2)] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(geo(field, value, "a finite friction coefficient >= 0"));
        }
    }
    for (field, value) in [
        ("r_bi_m", g.r_bi_m),
        ("r_bo_m", g.r_bo_m),
        ("r_s1_m", g.r_s1_m),
        ("r_s2_m", g.r_s2_m),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(geo(field, value, "a finite radius > 0 m"));
        }
    }
    for (field, value) in [("n_s1", g.n_s1), ("n_s2", g.n_s2)] {
        if value == 0 {
            return Err(geo(field, 0.0, "a tooth count > 0"));
        }
    }
    for (field, value) in [
        ("sigma1_rad", g.sigma1_rad),
        ("sigma2_rad", g.sigma2_rad),
        ("theta_in1_rad", g.theta_in1_rad),
        ("theta_in2_rad", g.theta_in2_rad),
    ] {
        if !value.is_finite() {
            return Err(geo(field, value, "a finite angle"));
        }
    }
    if !(g.damping_ns_per_m.is_finite() && g.damping_ns_per_m >= 0.0) {
        return Err(geo(
            "damping_ns_per_m",
            g.damping_ns_per_m,
            "a finite damping coefficient >= 0 N·s/m",
        ));
    }
    if let Some(theta) = g.theta_rad
        && !(theta.is_finite() && theta > 0.0 && theta < PI / 2.0)
    {
        return Err(geo("theta_rad", theta, "an angle in (0, π/2) rad"));
    }
    if let Some(beta) = g.beta_deg
        && !(beta.is_finite() && beta > 0.0 && beta < 90.0)
    {
        return Err(geo("beta_deg", beta, "an angle in (0, 90) degrees"));
    }
    Ok(())
}

/// The Zhang & Tak (2020) model under a chosen reading.
#[derive(Clone, Debug, PartialEq)]
pub struct ZhangTak {
    /// The chain and sprockets (`[chain]`).
    pub geometry: ChainGeometry,
    /// The reading: preset and switches (`[model]`).
    pub options: ModelOptions,
}

impl ZhangTak {
    /// Checks the geometry and options up front so a bad config fails at load,
    /// not at the first prediction. `predict` checks again because the fields
    /// are public.
    pub fn new(geometry: ChainGeometry, options: ModelOptions) -> Result<Self, ModelError> {
        let model = ZhangTak { geometry, options };
        validate_geometry(&model.geometry)?;
        model.angles()?;
        Ok(model)
    }

    /// An operating point with the geometry's configured D_chain.
    pub fn operating_point(
        &self,
        speed_in_rpm: f64,
        torque_out_nm: f64,
        offset_deg: f64,
    ) -> OperatingPoint {
        OperatingPoint::new(
            speed_in_rpm,
            torque_out_nm,
            offset_deg,
            self.geometry.damping_ns_per_m,
        )
    }

    /// The articulation angle θ under the options, rad: α_m from the geometry, or 2π/N_s1.
    pub fn theta_rad(&self) -> Result<f64, ModelError> {
        match self.options.theta_from {
            ThetaFrom::AlphaM => self.geometry.theta_rad.ok_or(ModelError::MissingGeometry {
                field: "theta_rad",
                reason: "theta_from = alpha_m",
            }),
            ThetaFrom::TwoPiOverN => Ok(2.0 * PI / f64::from(self.geometry.n_s1)),
        }
    }

    /// Precedence: an explicit `beta` option (a study's choice), then the
    /// rig's `beta_deg`, then the maximum pressure angle.
    pub fn beta_deg(&self) -> Result<f64, ModelError> {
        match self.options.beta {
            Beta::Degrees(d) if d.is_finite() && d > 0.0 && d < 90.0 => Ok(d),
            Beta::Degrees(d) => Err(ModelError::InvalidOption {
                field: "beta",
                value: d,
                expected: "an angle in (0, 90) degrees or \"max_pressure_angle\"",
            }),
            Beta::MaxPressureAngle => Ok(self
                .geometry
                .beta_deg
                .unwrap_or_else(|| self.geometry.max_pressure_angle_deg())),
        }
    }

    fn angles(&self) -> Result<(f64, f64), ModelError> {
        let theta = self.theta_rad()?;
        let beta_deg = self.beta_deg()?;
        if beta_deg.to_radians() <= theta {
            return Err(ModelError::BetaNotAboveTheta {
                beta_deg,
                theta_rad: theta,
            });
        }
        Ok((theta, beta_deg))
    }

    fn contact_factor(&self, mu: f64) -> f64 {
        match self.options.contact_factor {
            ContactFactor::Sqrt => 1.0 / (1.0 + mu * mu).sqrt(),
            ContactFactor::Square => 1.0 / (1.0 + mu * mu),
        }
    }
}

impl EfficiencyModel for ZhangTak {
    fn name(&self) -> &str {
        "zhang-tak"
    }

    fn predict(&self, op: &OperatingPoint) -> Result<Prediction, ModelError> {
        let g = &self.geometry;
        let preset = self.options.preset;
        validate_geometry(g)?;
        let (theta, beta_deg) = self.angles()?;
        let beta = beta_deg.to_radians();

        let speed_rpm = positive_input("speed_in_rpm", op.speed_in_rpm)?;
        let gamma = validate_offset(op.offset_deg)?.to_radians();
        let damping = validate_damping(op.damping_ns_per_m)?;
        let tooth_ratio = f64::from(g.n_s1) / f64::from(g.n_s2);
        let omega1 = 2.0 * PI * speed_rpm / S_PER_MIN;
        let omega2 = omega1 * tooth_ratio;

        // With the tension taken from the input torque the losses no longer
        // depend on the output torque, so the energy balance solves it
        // exactly (no iteration needed).
        let (tension, given_torque) = match self.options.tension_from {
            TensionFrom::Output => {
                let t = positive_input("torque_out_nm", op.torque_out_nm)?;
                (t / g.r_s2_m, t)
            }
            TensionFrom::Input => {
                let t = op.torque_in_nm.ok_or(ModelError::MissingInput {
                    field: "torque_in_nm",
                    reason: "tension_from = input",
                })?;
                let t = positive_input("torque_in_nm", t)?;
                (t / g.r_s1_m, t)
            }
        };

        let pin_normal = tension * self.contact_factor(g.mu1);
        let tooth_over_tension = theta.sin() / (beta - theta).sin();
        let tooth_force = tension * tooth_over_tension;
        let bush_normal = tension * self.contact_factor(g.mu2) * tooth_over_tension;

        // Exact comparison on purpose: the paper switches formula at γ ≠ 0,
        // and offsets come from the test plan, not from measurement noise.
        let (w_pin, offset_formula) = if gamma == 0.0 {
            (
                PI / 2.0 * pin_normal * g.mu1 * g.r_bi_m * theta,
                OffsetFormula::Eq12,
            )
        } else {
            (
                2.0 * pin_normal * g.mu1 * g.r_bi_m * theta,
                OffsetFormula::Eq13,
            )
        };
        let w_bush = PI / 2.0 * bush_normal * gamma.cos() * g.mu2 * g.r_bo_m * theta;

        // The paper's figures are only matched with σ̇ in rev/s; the other
        // readings keep SI.
        let sigma_dot1 = match preset {
            Preset::ZhangTak2020 => speed_rpm / S_PER_MIN,
            Preset::LiteralSi | Preset::PerRevolution => omega1,
        };
        let sigma_dot2 = sigma_dot1 * tooth_ratio;
        let fd = damping
            * (g.r_s1_m * sigma_dot1 * (g.sigma1_rad - g.theta_in1_rad).cos()
                - g.r_s2_m * sigma_dot2 * (g.sigma2_rad - g.theta_in2_rad).cos());
        // Damping dissipates whichever way the bracket's sign falls.
        let damping_force = fd.abs();

        // As printed, N_s1·ω1 counts 2π "articulations" per tooth per
        // revolution; per-revolution counts the one that physically happens.
        let articulation_rate = match preset {
            Preset::ZhangTak2020 | Preset::LiteralSi => f64::from(g.n_s1) * omega1,
            Preset::PerRevolution => f64::from(g.n_s1) * omega1 / (2.0 * PI),
        };
        let loss_pin = articulation_rate * w_pin;
        let loss_bush = articulation_rate * w_bush;
        let loss_damping = damping_force * omega1 * g.r_s1_m;
        let loss_total = loss_pin + loss_bush + loss_damping;

        let (torque_out, torque_in, power_out, power_in) = match self.options.tension_from {
            TensionFrom::Output => {
                let power_out = given_torque * omega2;
                let power_in = power_out + loss_total;
                (given_torque, power_in / omega1, power_out, power_in)
            }
            TensionFrom::Input => {
                let power_in = given_torque * omega1;
                let power_out = power_in - loss_total;
                if power_out <= 0.0 {
                    return Err(ModelError::LossExceedsInput {
                        torque_in_nm: given_torque,
                        speed_in_rpm: speed_rpm,
                        power_in_w: power_in,
                        loss_w: loss_total,
                    });
                }
                (power_out / omega2, given_torque, power_out, power_in)
            }
        };

        let share = |loss: f64| {
            if loss_total > 0.0 {
                loss / loss_total
            } else {
                0.0
            }
        };
        Ok(Prediction {
            model: self.name().to_owned(),
            preset: Some(preset),
            efficiency: power_out / power_in,
            extrapolated: false,
            torque_out_nm: torque_out,
            breakdown: Some(LossBreakdown {
                offset_formula,
                theta_rad: theta,
                beta_deg,
                tension_n: tension,
                pin_normal_force_n: pin_normal,
                bush_normal_force_n: bush_normal,
                tooth_force_n: tooth_force,
                w_pin_j: w_pin,
                w_bush_j: w_bush,
                damping_force_n: damping_force,
                articulation_rate_per_s: articulation_rate,
                torque_in_nm: torque_in,
                power_in_w: power_in,
                power_out_w: power_out,
                loss_pin_w: loss_pin,
                loss_bush_w: loss_bush,
                loss_damping_w: loss_damping,
                loss_total_w: loss_total,
                loss_pin_share: share(loss_pin),
                loss_bush_share: share(loss_bush),
                loss_damping_share: share(loss_damping),
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::EfficiencyMap;

    fn default_model() -> ZhangTak {
        ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap()
    }

    fn with_options(options: ModelOptions) -> ZhangTak {
        ZhangTak::new(ChainGeometry::table1(), options).unwrap()
    }

    fn breakdown(p: &Prediction) -> &LossBreakdown {
        p.breakdown
            .as_ref()
            .expect("Zhang–Tak predictions carry a breakdown")
    }

    /// docs/model.md prints rounded numbers; a value reproduces one when it rounds
    /// to the same digits.
    fn assert_printed(what: &str, actual: f64, printed: &str) {
        let decimals = printed.split_once('.').map_or(0, |(_, d)| d.len());
        assert_eq!(
            format!("{actual:.decimals$}"),
            printed,
            "{what}: {actual} does not round to docs/model.md's {printed}"
        );
    }

    fn eta_percent(model: &ZhangTak, speed: f64, torque: f64, offset: f64, damping: f64) -> f64 {
        let op = OperatingPoint::new(speed, torque, offset, damping);
        model.predict(&op).unwrap().efficiency * 100.0
    }

    const OFFSETS: [f64; 4] = [0.0, 1.0, 2.0, 3.0];
    const DAMPINGS: [f64; 3] = [40.0, 60.0, 80.0];

    fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
    }

    fn fig6_range(model: &ZhangTak) -> (f64, f64) {
        let mut etas = Vec::new();
        for speed in [40.0, 50.0, 60.0, 70.0, 80.0] {
            for offset in OFFSETS {
                for d in DAMPINGS {
                    etas.push(eta_percent(model, speed, 5.0, offset, d));
                }
            }
        }
        range(etas.into_iter())
    }

    fn fig7_range(model: &ZhangTak) -> (f64, f64) {
        let mut etas = Vec::new();
        for torque in [5.0, 6.0, 7.0, 8.0, 9.0] {
            for offset in OFFSETS {
                for d in DAMPINGS {
                    etas.push(eta_percent(model, 40.0, torque, offset, d));
                }
            }
        }
        range(etas.into_iter())
    }

    #[test]
    fn worked_example_matches_model_md() {
        let model = default_model();
        let p = model
            .predict(&model.operating_point(60.0, 7.0, 0.0))
            .unwrap();
        let b = breakdown(&p);
        assert_printed("Tc [N]", b.tension_n, "112.1");
        assert_printed("Wpin [mJ]", b.w_pin_j * 1e3, "6.37");
        assert_printed("Wbush [mJ]", b.w_bush_j * 1e3, "5.62");
        assert_printed("Ns [N]", b.tooth_force_n, "60.9");
        assert_printed("|Fd| [N]", b.damping_force_n, "3.93");
        assert_printed("P_out [W]", b.power_out_w, "43.98");
        assert_printed("friction loss [W]", b.loss_pin_w + b.loss_bush_w, "2.41");
        assert_printed("damping loss [W]", b.loss_damping_w, "1.54");
        assert_printed("η [%]", p.efficiency * 100.0, "91.76");
        assert_eq!(b.offset_formula, OffsetFormula::Eq12);
        assert_eq!(p.preset, Some(Preset::ZhangTak2020));
        assert!(!p.extrapolated);
        assert_printed("β [°]", b.beta_deg, "31.25");
        let shares = b.loss_pin_share + b.loss_bush_share + b.loss_damping_share;
        assert!((shares - 1.0).abs() < 1e-12);
    }

    #[test]
    fn damping_bracket_factor_matches_model_md() {
        // docs/model.md: with Table 1's angles the bracket is ≈ −1.0496·R·σ̇.
        let model = default_model();
        let p = model
            .predict(&model.operating_point(60.0, 7.0, 0.0))
            .unwrap();
        // At 60 rpm σ̇ = 1 rev/s, so |Fd| / (D·R·σ̇) is the bracket factor.
        let d_r_sigma_dot = 60.0 * 62.43e-3 * 1.0;
        assert_printed(
            "bracket factor",
            breakdown(&p).damping_force_n / d_r_sigma_dot,
            "1.0496",
        );
    }

    #[test]
    fn default_preset_reproduces_model_md_fig6_and_fig7_ranges() {
        let model = default_model();
        let (lo6, hi6) = fig6_range(&model);
        assert_printed("Fig. 6 min", lo6, "86.96");
        assert_printed("Fig. 6 max", hi6, "92.88");
        let (lo7, hi7) = fig7_range(&model);
        assert_printed("Fig. 7 min", lo7, "90.39");
        assert_printed("Fig. 7 max", hi7, "93.73");
    }

    /// docs/model.md: "No reading reproduces all four endpoints … the two ranges
    /// contradict each other by at least ~0.5 points." This pins that down so
    /// nobody tunes the model to chase the paper.
    #[test]
    fn paper_ranges_contradict_each_other_under_the_model() {
        let model = default_model();
        let (lo6, hi6) = fig6_range(&model);
        let (lo7, hi7) = fig7_range(&model);
        // The default preset misses every paper endpoint, by up to 0.73 pt.
        let misses = [
            (lo6 - 86.3).abs(),
            (hi6 - 93.1).abs(),
            (lo7 - 90.8).abs(),
            (hi7 - 93.0).abs(),
        ];
        assert!(misses.iter().all(|&m| m > 0.2), "{misses:?}");
        assert!(misses.iter().any(|&m| m > 0.5), "{misses:?}");

        // The structure behind it: A = 1/η − 1 = f(γ) + c·D·n/T, where c is
        // the same everywhere.
        let a = |n: f64, t: f64, g: f64, d: f64| 100.0 / eta_percent(&model, n, t, g, d) - 1.0;
        let f = |g: f64| a(60.0, 7.0, g, 0.0);
        let c = (a(60.0, 7.0, 0.0, 60.0) - f(0.0)) / (60.0 * 60.0 / 7.0);
        for (n, t, g, d) in [
            (40.0, 5.0, 1.0, 80.0),
            (80.0, 9.0, 3.0, 40.0),
            (50.0, 6.0, 2.0, 60.0),
        ] {
            let c_here = (a(n, t, g, d) - f(g)) / (d * n / t);
            assert!((c_here / c - 1.0).abs() < 1e-9, "c varies: {c_here} vs {c}");
        }

        // Each figure's best endpoint is at (γ = 0, D = 40, low n / high T)
        // and its worst at (γ = 1°, D = 80, high n / low T); D·n/T spans a
        // factor 4 in Fig. 6 (n 40→80, D 40→80) and 3.6 in Fig. 7 (T 9→5,
        // D 40→80), whatever the unstated torque and speed. With
        // A = f0 + u6, f0 + Δf + 4·u6, f0 + u7, f0 + Δf + 3.6·u7 these
        // weights cancel f0, u6 and u7 and leave (3/2.6 − 1)·Δf,
        // which the model keeps >= 0 because Δf = f(1°) − f(0) >= 0.
        let w = [4.0, -1.0, -3.6 * 3.0 / 2.6, 3.0 / 2.6];
        let combo = |etas: [f64; 4]| {
            etas.iter()
                .zip(w)
                .map(|(e, wi)| wi * (100.0 / e - 1.0))
                .sum::<f64>()
        };
        let delta_f = f(1.0) - f(0.0);
        assert!(delta_f > 0.0);
        let model_combo = combo([hi6, lo6, hi7, lo7]);
        assert!(
            (model_combo - (3.0 / 2.6 - 1.0) * delta_f).abs() < 1e-12,
            "{model_combo} vs {}",
            (3.0 / 2.6 - 1.0) * delta_f
        );
        let paper = [93.1, 86.3, 93.0, 90.8];
        let paper_combo = combo(paper);
        assert!(
            paper_combo < 0.0,
            "paper ranges would be consistent: {paper_combo}"
        );
        // Smallest equal shift of all four paper endpoints (first order) that
        // brings the combination back to zero.
        let sensitivity: f64 = paper
            .iter()
            .zip(w)
            .map(|(e, wi)| wi.abs() * 100.0 / (e * e))
            .sum();
        let shift_points = -paper_combo / sensitivity;
        assert!(
            (0.45..0.55).contains(&shift_points),
            "paper ranges are {shift_points} points apart from any model reading"
        );
    }

    #[test]
    fn trends_match_model_md() {
        let model = default_model();
        let eta = |n, t, g, d| eta_percent(&model, n, t, g, d);
        for g in OFFSETS {
            for d in DAMPINGS {
                assert!(
                    eta(40.0, 5.0, g, d) > eta(80.0, 5.0, g, d),
                    "speed, γ={g} D={d}"
                );
                assert!(
                    eta(40.0, 5.0, g, d) < eta(40.0, 9.0, g, d),
                    "torque, γ={g} D={d}"
                );
            }
            assert!(
                eta(60.0, 7.0, g, 40.0) > eta(60.0, 7.0, g, 80.0),
                "damping, γ={g}"
            );
        }
        for n in [40.0, 60.0, 80.0] {
            for d in DAMPINGS {
                assert!(
                    eta(n, 5.0, 0.0, d) > eta(n, 5.0, 1.0, d) + 0.5,
                    "eq. 13 switch"
                );
                let rise = eta(n, 5.0, 3.0, d) - eta(n, 5.0, 1.0, d);
                assert!(
                    (0.0015..0.0045).contains(&rise),
                    "1°→3° rise {rise} at {n} rpm, D={d}"
                );
                assert!(eta(n, 5.0, 2.0, d) > eta(n, 5.0, 1.0, d));
            }
        }
        let p0 = model
            .predict(&model.operating_point(40.0, 5.0, 0.0))
            .unwrap();
        let p1 = model
            .predict(&model.operating_point(40.0, 5.0, 1.0))
            .unwrap();
        assert_eq!(breakdown(&p0).offset_formula, OffsetFormula::Eq12);
        assert_eq!(breakdown(&p1).offset_formula, OffsetFormula::Eq13);
        // W'pin / Wpin = 2 / (π/2).
        let ratio = breakdown(&p1).w_pin_j / breakdown(&p0).w_pin_j;
        assert!((ratio - 4.0 / PI).abs() < 1e-12);
        let bush = breakdown(&p1).w_bush_j / breakdown(&p0).w_bush_j;
        assert!((bush - 1f64.to_radians().cos()).abs() < 1e-12);
    }

    #[test]
    fn presets_change_rate_and_sigma_dot_as_documented() {
        let op = OperatingPoint::new(60.0, 7.0, 0.0, 60.0);
        let run = |preset| {
            with_options(ModelOptions {
                preset,
                ..ModelOptions::default()
            })
            .predict(&op)
            .unwrap()
        };
        let zt = run(Preset::ZhangTak2020);
        let si = run(Preset::LiteralSi);
        let rev = run(Preset::PerRevolution);
        let (bz, bs, br) = (breakdown(&zt), breakdown(&si), breakdown(&rev));
        assert_eq!(si.preset, Some(Preset::LiteralSi));
        assert_eq!(rev.preset, Some(Preset::PerRevolution));

        // literal-si: same friction, σ̇ in rad/s instead of rev/s.
        assert!((bs.loss_pin_w + bs.loss_bush_w - (bz.loss_pin_w + bz.loss_bush_w)).abs() < 1e-12);
        assert!((bs.damping_force_n / bz.damping_force_n - 2.0 * PI).abs() < 1e-9);
        assert!(si.efficiency < zt.efficiency);

        // per-revolution: friction counted once per tooth per revolution.
        assert!((bz.articulation_rate_per_s / br.articulation_rate_per_s - 2.0 * PI).abs() < 1e-9);
        assert!(
            ((bz.loss_pin_w + bz.loss_bush_w) / (br.loss_pin_w + br.loss_bush_w) - 2.0 * PI).abs()
                < 1e-9
        );
        assert!((br.damping_force_n - bs.damping_force_n).abs() < 1e-12);
        assert!(rev.efficiency > si.efficiency);
        // Against zhang-tak-2020 it gains 2π on friction but loses 2π on
        // damping, so at Table 1's D the rad/s damping term wins and η is
        // lower; only with little damping is per-revolution the higher one.
        assert!(rev.efficiency < zt.efficiency);
        let undamped = OperatingPoint::new(60.0, 7.0, 0.0, 0.0);
        let eta0 = |preset| {
            with_options(ModelOptions {
                preset,
                ..ModelOptions::default()
            })
            .predict(&undamped)
            .unwrap()
            .efficiency
        };
        assert!(eta0(Preset::PerRevolution) > eta0(Preset::ZhangTak2020));
        assert_eq!(eta0(Preset::LiteralSi), eta0(Preset::ZhangTak2020));

        // Per-joint quantities do not depend on the reading.
        for b in [bs, br] {
            assert_eq!(b.tension_n, bz.tension_n);
            assert_eq!(b.w_pin_j, bz.w_pin_j);
            assert_eq!(b.w_bush_j, bz.w_bush_j);
        }
    }

    #[test]
    fn square_contact_factor_scales_normal_forces() {
        let op = OperatingPoint::new(60.0, 7.0, 0.0, 60.0);
        let sqrt = default_model().predict(&op).unwrap();
        let square = with_options(ModelOptions {
            contact_factor: ContactFactor::Square,
            ..ModelOptions::default()
        })
        .predict(&op)
        .unwrap();
        let (a, b) = (breakdown(&sqrt), breakdown(&square));
        let mu: f64 = 0.11;
        assert!((a.pin_normal_force_n / a.tension_n - 1.0 / (1.0 + mu * mu).sqrt()).abs() < 1e-12);
        assert!((b.pin_normal_force_n / b.tension_n - 1.0 / (1.0 + mu * mu)).abs() < 1e-12);
        let extra = 1.0 / (1.0 + mu * mu).sqrt();
        assert!((b.bush_normal_force_n / a.bush_normal_force_n - extra).abs() < 1e-12);
        assert!((b.w_pin_j / a.w_pin_j - extra).abs() < 1e-12);
        assert_eq!(a.tension_n, b.tension_n);
        assert_eq!(a.tooth_force_n, b.tooth_force_n);
        assert!(square.efficiency > sqrt.efficiency);
    }

    #[test]
    fn theta_and_beta_switches() {
        let op = OperatingPoint::new(60.0, 7.0, 0.0, 60.0);
        let base = default_model().predict(&op).unwrap();
        let two_pi = with_options(ModelOptions {
            theta_from: ThetaFrom::TwoPiOverN,
            ..ModelOptions::default()
        })
        .predict(&op)
        .unwrap();
        assert!((breakdown(&two_pi).theta_rad - 2.0 * PI / 32.0).abs() < 1e-15);
        assert_eq!(breakdown(&base).theta_rad, 0.19);
        // 2π/32 = 0.196 > 0.19: more articulation, more loss.
        assert!(two_pi.efficiency < base.efficiency);

        // A steeper tooth flank carries the tension with less tooth force.
        let steep = with_options(ModelOptions {
            beta: Beta::Degrees(35.0),
            ..ModelOptions::default()
        })
        .predict(&op)
        .unwrap();
        assert_eq!(breakdown(&steep).beta_deg, 35.0);
        assert!(breakdown(&steep).tooth_force_n < breakdown(&base).tooth_force_n);
        assert!(steep.efficiency > base.efficiency);

        // Rig value beats the computed maximum; an explicit option beats both.
        let mut geometry = ChainGeometry::table1();
        geometry.beta_deg = Some(30.0);
        let rig = ZhangTak::new(geometry.clone(), ModelOptions::default()).unwrap();
        assert_eq!(rig.beta_deg().unwrap(), 30.0);
        let study = ZhangTak::new(
            geometry,
            ModelOptions {
                beta: Beta::Degrees(33.0),
                ..ModelOptions::default()
            },
        )
        .unwrap();
        assert_eq!(study.beta_deg().unwrap(), 33.0);

        let mut no_alpha = ChainGeometry::table1();
        no_alpha.theta_rad = None;
        let e = ZhangTak::new(no_alpha.clone(), ModelOptions::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "chain geometry: theta_rad is required when theta_from = alpha_m"
        );
        let opts = ModelOptions {
            theta_from: ThetaFrom::TwoPiOverN,
            ..ModelOptions::default()
        };
        assert!(ZhangTak::new(no_alpha, opts).is_ok());

        let e = ZhangTak::new(
            ChainGeometry::table1(),
            ModelOptions {
                beta: Beta::Degrees(10.0),
                ..ModelOptions::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ModelError::BetaNotAboveTheta { .. }), "{e}");
    }

    #[test]
    fn input_tension_is_self_consistent() {
        let options = ModelOptions {
            tension_from: TensionFrom::Input,
            ..ModelOptions::default()
        };
        let mut reduction = ChainGeometry::table1();
        reduction.n_s2 = 48;
        reduction.r_s2_m = 62.43e-3 * 1.5;
        for geometry in [ChainGeometry::table1(), reduction] {
            let (n1, n2, r1) = (geometry.n_s1, geometry.n_s2, geometry.r_s1_m);
            let model = ZhangTak::new(geometry, options).unwrap();
            for (speed, t_in) in [(40.0, 5.5), (60.0, 7.0), (80.0, 9.5)] {
                // torque_out_nm is deliberately nonsense: input mode must not read it.
                let op = OperatingPoint::new(speed, f64::NAN, 1.0, 60.0).with_torque_in(t_in);
                let p = model.predict(&op).unwrap();
                let b = breakdown(&p);
                assert!((b.tension_n - t_in / r1).abs() < 1e-12);
                let expected_out = p.efficiency * t_in * f64::from(n2) / f64::from(n1);
                assert!(
                    (p.torque_out_nm - expected_out).abs() < 1e-12,
                    "{} vs {expected_out}",
                    p.torque_out_nm
                );
                // Eq. (12)/(13) itself holds at the solved output torque.
                let omega1 = 2.0 * PI * speed / 60.0;
                let p_out = p.torque_out_nm * omega1 * f64::from(n1) / f64::from(n2);
                let eta = p_out / (p_out + b.loss_total_w);
                assert!((eta - p.efficiency).abs() < 1e-14);
                assert_eq!(b.torque_in_nm, t_in);
            }
        }

        // Same measured point, equal sprockets: the input side carries the
        // larger torque, hence more tension and friction, hence lower η.
        let out = default_model()
            .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0))
            .unwrap();
        let t_in = breakdown(&out).torque_in_nm;
        let inp = with_options(options)
            .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0).with_torque_in(t_in))
            .unwrap();
        assert!(breakdown(&inp).tension_n > breakdown(&out).tension_n);
        assert!(inp.efficiency < out.efficiency);
        assert!(inp.torque_out_nm < 7.0);
    }

    #[test]
    fn nonsensical_inputs_name_the_field() {
        let model = default_model();
        let bad = |op: OperatingPoint| model.predict(&op).unwrap_err().to_string();
        assert_eq!(
            bad(OperatingPoint::new(0.0, 7.0, 0.0, 60.0)),
            "operating point: speed_in_rpm = 0 is invalid, expected a finite value > 0"
        );
        assert!(bad(OperatingPoint::new(60.0, -7.0, 0.0, 60.0)).contains("torque_out_nm = -7"));
        assert!(bad(OperatingPoint::new(60.0, 0.0, 0.0, 60.0)).contains("torque_out_nm = 0"));
        assert!(bad(OperatingPoint::new(f64::NAN, 7.0, 0.0, 60.0)).contains("speed_in_rpm = NaN"));
        assert!(bad(OperatingPoint::new(60.0, 7.0, f64::NAN, 60.0)).contains("offset_deg = NaN"));
        assert!(bad(OperatingPoint::new(60.0, 7.0, 0.0, -1.0)).contains("damping_ns_per_m = -1"));

        let input = with_options(ModelOptions {
            tension_from: TensionFrom::Input,
            ..ModelOptions::default()
        });
        let e = input
            .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0))
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "operating point: torque_in_nm is required when tension_from = input"
        );
        // Damping alone eats more than a tiny input torque supplies.
        let e = input
            .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0).with_torque_in(0.1))
            .unwrap_err();
        assert!(matches!(e, ModelError::LossExceedsInput { .. }), "{e}");
        assert!(e.to_string().contains("torque_in_nm = 0.1"), "{e}");

        let mut geometry = ChainGeometry::table1();
        geometry.r_s2_m = 0.0;
        let e = ZhangTak::new(geometry, ModelOptions::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "chain geometry: r_s2_m = 0 is invalid, expected a finite radius > 0 m"
        );
        let mut geometry = ChainGeometry::table1();
        geometry.n_s1 = 0;
        let e = ZhangTak {
            geometry,
            options: ModelOptions::default(),
        }
        .predict(&OperatingPoint::new(60.0, 7.0, 0.0, 60.0))
        .unwrap_err();
        assert!(e.to_string().contains("n_s1"), "{e}");
    }

    #[test]
    fn offset_formulas_have_their_equation_names() {
        assert_eq!(OffsetFormula::Eq13.as_str(), "eq13");
    }

    #[test]
    fn models_are_interchangeable_behind_the_trait() {
        let map = EfficiencyMap::from_csv_str(
            "speed_rpm,torque_nm,efficiency_percent\n40,5,90\n40,9,92\n80,5,87\n80,9,90\n",
            "vendor.csv",
        )
        .unwrap();
        let models: Vec<Box<dyn EfficiencyModel>> = vec![Box::new(default_model()), Box::new(map)];
        let op = OperatingPoint::new(60.0, 7.0, 0.0, 60.0);
        let names: Vec<String> = models.iter().map(|m| m.name().to_owned()).collect();
        assert_eq!(names, ["zhang-tak", "efficiency-map:vendor.csv"]);
        for m in &models {
            let p = m.predict(&op).unwrap();
            assert!(
                p.efficiency > 0.85 && p.efficiency < 0.95,
                "{}",
                p.efficiency
            );
            assert!(!p.extrapolated);
        }
    }
}
