//! The step of a point-mass chain: symplectic Euler, or IMEX with the
//! links' longitudinal dampers implicit; the sprockets' kick, and the loss
//! powers taken with the step's mean rates.

use crate::model::multibody::sim::tridiag::Tridiag;
use crate::model::multibody::sim::{Channels, Sim};

/// Which integrator runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Symplectic Euler, every force explicit.
    Explicit,
    /// The links' longitudinal dampers implicit (a cyclic tridiagonal solve),
    /// friction by a local backward-Euler update; the rest explicit.
    Imex,
}

impl Integrator {
    /// The name in results files and on the command line (serde's too).
    pub fn as_str(self) -> &'static str {
        match self {
            Integrator::Explicit => "explicit",
            Integrator::Imex => "imex",
        }
    }
}

impl Sim {
    pub(in crate::model::multibody) fn kick_sprockets(&mut self, dt: f64, t_ext: [f64; 2]) {
        for (k, sp) in self.sprockets.iter_mut().enumerate() {
            if !sp.prescribed {
                sp.omega_rad_s += dt * (t_ext[k] + sp.chain_torque_nm) / sp.inertia_kg_m2;
            }
        }
    }

    /// The potential energy at the current positions: one force evaluation,
    /// the state unchanged.
    pub fn potential_at_current(&mut self) -> f64 {
        if self.rigid.is_some() {
            self.forces_rigid(false);
            return self.potential_j;
        }
        self.forces(false);
        self.potential_j
    }

    /// Advances one step with external torques `t_ext` on the sprockets.
    /// Returns the loss power per channel, each taken with the step's mean
    /// of old and new rates (so the ledger closes to O(Δt²)).
    pub fn step(&mut self, dt: f64, t_ext: [f64; 2], integrator: Integrator) -> Channels {
        if self.rigid.is_some() {
            return self.step_rigid(dt, t_ext, integrator);
        }
        let implicit = integrator == Integrator::Imex && self.c_tx > 0.0;
        self.contact.dt_s = dt;
        self.forces(implicit);
        let n = self.n;
        let nl = self.links();
        let inv_m = 1.0 / self.pin_mass_kg;
        for i in 0..n {
            if self.fixed[i] {
                continue;
            }
            self.vx[i] += dt * self.fx[i] * inv_m;
            self.vy[i] += dt * self.fy[i] * inv_m;
        }
        if implicit {
            let t = self.imex.get_or_insert_with(|| Tridiag::new(n));
            t.solve(
                self.closed,
                self.pin_mass_kg,
                dt * self.c_tx,
                &self.ex,
                &self.ey,
                &self.fixed,
                &mut self.vx,
                &mut self.vy,
            );
        }
        self.kick_sprockets(dt, t_ext);
        let mut ch = Channels::default();
        let mut long = 0.0;
        for l in 0..nl {
            let a = l;
            let b = if l + 1 == n { 0 } else { l + 1 };
            let dvx = self.vx[b] - self.vx[a];
            let dvy = self.vy[b] - self.vy[a];
            let ldot1 = self.ex[l] * dvx + self.ey[l] * dvy;
            let pd1 = (self.ex[l] * dvy - self.ey[l] * dvx) / self.len[l];
            long += if implicit {
                // The implicit damper acts with the new rate.
                self.c_tx * ldot1 * 0.5 * (self.ldot[l] + ldot1)
            } else {
                self.c_tx * self.ldot[l] * 0.5 * (self.ldot[l] + ldot1)
            };
            self.phidot[l] = 0.5 * (self.phidot[l] + pd1);
        }
        ch.longitudinal_w = long;
        self.joint_channels(&mut ch);
        let (damp, fric, bush) = self.contact_channels();
        ch.contact_damping_w = damp;
        ch.friction_w = fric;
        ch.bush_friction_w = bush;
        for i in 0..n {
            if self.fixed[i] {
                continue;
            }
            self.x[i] += dt * self.vx[i];
            self.y[i] += dt * self.vy[i];
        }
        for sp in &mut self.sprockets {
            sp.theta_rad += dt * sp.omega_rad_s;
        }
        ch
    }
}
