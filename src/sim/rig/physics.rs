//! The rig's physics: the drive and brake lags, the true efficiency from
//! Zhang–Tak with the truth's friction plus the losses it lacks, and what
//! the transducers read (ripple, bearing drag, noise, offsets, drift,
//! quantisation) from the seeded noise.

use std::f64::consts::PI;

use rand_distr::{Distribution, StandardNormal};

use crate::core::events::Condition;
use crate::math::units::{S_PER_NS, rad_s_to_rpm, rpm_to_rad_s};
use crate::model::{EfficiencyModel, OperatingPoint, ZhangTak};
use crate::sim::rig::error::SimError;
use crate::sim::rig::follow::DRIVE_ACCEL_RPM_PER_S;
use crate::sim::rig::phase::Phase;
use crate::sim::rig::state::VirtualRig;

/// One transducer cycle as the transducers read it, and the shaft rates
/// the angles advance by once its frames are out.
pub(super) struct Readings {
    pub(super) tq: [f64; 2],
    pub(super) sp: [f64; 2],
    pub(super) ang: [f64; 2],
    pub(super) status: f64,
    pub(super) w_in: f64,
    pub(super) w_out: f64,
}

impl VirtualRig {
    /// True efficiency at a condition's nominal point with friction `mu`:
    /// the brake's torque plus the output bearings' drag reaches the sprocket.
    pub(super) fn condition_efficiency(
        &self,
        c: &Condition,
        mu: f64,
    ) -> Result<(f64, f64), SimError> {
        let drag_out = self
            .truth
            .bearing_out
            .torque_nm(rpm_to_rad_s(c.speed_rpm) * self.ratio);
        self.true_efficiency(
            c.speed_rpm,
            c.torque_nm + drag_out,
            c.offset_deg.unwrap_or(0.0),
            mu,
        )
    }

    /// True efficiency at an operating point: Zhang–Tak with the truth's μ
    /// and D, plus the extra drag. Returns (η, η of the model part alone).
    fn true_efficiency(
        &self,
        speed_in_rpm: f64,
        torque_out_s_nm: f64,
        offset_deg: f64,
        mu: f64,
    ) -> Result<(f64, f64), SimError> {
        let mut g = self.geometry.clone();
        g.mu1 = mu;
        g.mu2 = mu;
        let model = ZhangTak {
            geometry: g,
            options: self.options,
        };
        let p = model.predict(&OperatingPoint {
            speed_in_rpm,
            torque_out_nm: torque_out_s_nm,
            offset_deg,
            damping_ns_per_m: self.truth.damping_ns_per_m,
            torque_in_nm: None,
        })?;
        let omega_in = rpm_to_rad_s(speed_in_rpm);
        let p_out = torque_out_s_nm * omega_in * self.ratio;
        let p_in = p_out / p.efficiency + self.truth.extra_drag_nm * omega_in;
        Ok((p_out / p_in, p.efficiency))
    }

    /// The real-time rig evaluates the model at most once per 0.01 rpm and
    /// 0.1 mN·m of change: it must keep up with a full bus on a small machine.
    fn follower_efficiency(
        &mut self,
        speed_in_rpm: f64,
        torque_out_s_nm: f64,
        offset_deg: f64,
    ) -> Result<f64, SimError> {
        let key = (
            (speed_in_rpm * 100.0).round() as i64,
            (torque_out_s_nm * 1e4).round() as i64,
            (offset_deg * 1e3).round() as i64,
        );
        if let Some((k, eta)) = self.eta_cache
            && k == key
        {
            return Ok(eta);
        }
        let (eta, _) =
            self.true_efficiency(speed_in_rpm, torque_out_s_nm, offset_deg, self.mu_run)?;
        self.eta_cache = Some((key, eta));
        Ok(eta)
    }

    pub(super) fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    pub(super) fn uniform(&mut self) -> f64 {
        use rand::RngExt;
        self.rng.random::<f64>()
    }

    pub(super) fn physics(&mut self) {
        let dt = self.dt_ns as f64 * S_PER_NS;
        let t = &self.truth;
        let ramp = |set: &mut f64, target: f64, rate: f64| {
            let step = rate * dt;
            *set += (target - *set).clamp(-step, step);
        };
        if self.phase == Phase::Follow {
            // The commander ramps; the drive and brake only lag, and the
            // drive accelerates no faster than its own limit, so one that
            // comes back on a fresh enable ramps up from rest.
            let f = &self.follow;
            if f.drive_enable {
                let target = f.speed_setpoint_rpm;
                if target > self.speed_set_rpm {
                    ramp(&mut self.speed_set_rpm, target, DRIVE_ACCEL_RPM_PER_S);
                } else {
                    self.speed_set_rpm = target;
                }
            } else {
                self.speed_set_rpm = 0.0;
            }
            self.torque_set_nm = if f.brake_enable {
                f.torque_setpoint_nm
            } else {
                0.0
            };
        } else {
            ramp(
                &mut self.speed_set_rpm,
                self.target.0,
                t.speed_ramp_rpm_per_s,
            );
            ramp(
                &mut self.torque_set_nm,
                self.target.1,
                t.torque_ramp_nm_per_s,
            );
        }
        let w_set = rpm_to_rad_s(self.speed_set_rpm);
        self.omega_in_rad_s += (w_set - self.omega_in_rad_s) * (1.0 - (-dt / t.drive_tau_s).exp());
        self.brake_nm += (self.torque_set_nm - self.brake_nm) * (1.0 - (-dt / t.brake_tau_s).exp());
    }

    /// The noise is drawn in this order (torques, speeds, angles) before
    /// the bus's jitter and drops, so a seed gives the same recording.
    pub(super) fn readings(&mut self, now: u64) -> Result<Readings, SimError> {
        let following = self.phase == Phase::Follow;
        let w_in = self.omega_in_rad_s;
        let x = self.geometry.n_s1 as f64 * self.phi_in_rad;
        let rp = self.truth.ripple.clone();
        let chain = if self.truth.chain_off { 0.0 } else { 1.0 };
        let w_out_mean = w_in * self.ratio * self.follow.output_speed_factor * chain;
        let w_out = w_out_mean * (1.0 + rp.speed_out * x.sin());
        // True sprocket torques. The input torque is set so that the power
        // balance over a mesh period is exactly η: the mean of
        // T_out,s·ω_out includes the ripple cross term and the drag's ω².
        let tb_out_mean = self.truth.bearing_out.torque_nm(w_out_mean);
        let p_out_s = self.brake_nm
            * w_out_mean
            * (1.0 + 0.5 * rp.torque_out * rp.speed_out * rp.phase_out_rad.cos())
            + self.truth.bearing_out.c0_nm * w_out_mean * (w_out_mean / 0.05).tanh()
            + self.truth.bearing_out.c1_nm_per_rad_s
                * w_out_mean
                * w_out_mean
                * (1.0 + 0.5 * rp.speed_out * rp.speed_out)
                * (w_out_mean / 0.05).tanh();
        let speed_rpm = rad_s_to_rpm(w_in);
        let offset = match self.phase {
            Phase::Settle { cond } | Phase::Run { cond, .. } => {
                self.conditions[cond].offset_deg.unwrap_or(0.0)
            }
            Phase::Follow => self.follow.offset_deg,
            _ => 0.0,
        };
        let t_out_s_mean = self.brake_nm + tb_out_mean;
        let t_in_s = if self.truth.chain_off {
            0.0
        } else if t_out_s_mean > 1e-6 && speed_rpm > 1e-3 {
            let eta = if following {
                self.follower_efficiency(speed_rpm, t_out_s_mean, offset)?
            } else {
                self.true_efficiency(speed_rpm, t_out_s_mean, offset, self.mu_run)?
                    .0
            };
            p_out_s / (eta * w_in)
        } else {
            t_out_s_mean * self.ratio
        };
        // Mesh ripple needs a chain in mesh.
        let t_in_meas = (t_in_s + self.truth.bearing_in.torque_nm(w_in))
            * (1.0 + chain * rp.torque_in * (x + rp.phase_in_rad).sin());
        let t_out_meas = self.brake_nm * (1.0 + rp.torque_out * (x + rp.phase_out_rad).sin());

        let n = self.truth.noise.clone();
        let quant = |v: f64| {
            if n.torque_lsb_nm > 0.0 {
                (v / n.torque_lsb_nm).round() * n.torque_lsb_nm
            } else {
                v
            }
        };
        let drift = n.zero_drift_nm_per_h * (now - self.truth.start_ns) as f64 / 3.6e12;
        let tq = [
            quant(t_in_meas + n.zero_in_nm + drift + n.torque_sd_nm * self.normal()),
            quant(t_out_meas + n.zero_out_nm + drift + n.torque_sd_nm * self.normal()),
        ];
        let sp = [
            speed_rpm + n.speed_sd_rpm * self.normal(),
            rad_s_to_rpm(w_out) + n.speed_sd_rpm * self.normal(),
        ];
        let ang = [
            (self.phi_in_rad.to_degrees() + n.angle_sd_deg * self.normal()).rem_euclid(360.0),
            (self.phi_out_rad.to_degrees() + n.angle_sd_deg * self.normal()).rem_euclid(360.0),
        ];
        let status = (if self.fault_active { 2.0 } else { 0.0 })
            + (if self.follow.sensor_overload {
                1.0
            } else {
                0.0
            });
        Ok(Readings {
            tq,
            sp,
            ang,
            status,
            w_in,
            w_out,
        })
    }

    /// Only once the cycle's frames are out: they carry its start's angles.
    pub(super) fn advance_angles(&mut self, w_in: f64, w_out: f64) {
        let dt = self.dt_ns as f64 * S_PER_NS;
        self.phi_in_rad =
            (self.phi_in_rad + w_in * dt).rem_euclid(2.0 * PI * self.geometry.n_s2 as f64);
        self.phi_out_rad = (self.phi_out_rad + w_out * dt).rem_euclid(2.0 * PI);
    }
}
