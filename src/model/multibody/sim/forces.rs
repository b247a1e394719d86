//! The point-mass chain's forces: link stretch and damping, the joints'
//! viscous and Coulomb torques as couples on the links, then the contacts,
//! fixed pins and the pulls on an open chain's ends.

use crate::model::multibody::sim::{Sim, smooth_sign};

impl Sim {
    /// Forces at the current state. `implicit_damping`: leave c_tx out (IMEX
    /// applies it in the solve). Returns the loss powers at the current
    /// velocities of the explicit forces (pin and link terms); contacts are
    /// recorded in `self.active`.
    pub(super) fn forces(&mut self, implicit_damping: bool) {
        let n = self.n;
        let nl = self.links();
        self.fx.fill(0.0);
        self.fy.fill(0.0);
        let mut pe = 0.0;
        let c_tx = if implicit_damping { 0.0 } else { self.c_tx };
        for l in 0..nl {
            let a = l;
            let b = if l + 1 == n { 0 } else { l + 1 };
            let dx = self.x[b] - self.x[a];
            let dy = self.y[b] - self.y[a];
            let len = (dx * dx + dy * dy).sqrt();
            let ex = dx / len;
            let ey = dy / len;
            let dvx = self.vx[b] - self.vx[a];
            let dvy = self.vy[b] - self.vy[a];
            let ldot = ex * dvx + ey * dvy;
            let stretch = len - self.pitch_m;
            let t = self.k_tx * stretch + c_tx * ldot;
            pe += 0.5 * self.k_tx * stretch * stretch;
            self.fx[a] += t * ex;
            self.fy[a] += t * ey;
            self.fx[b] -= t * ex;
            self.fy[b] -= t * ey;
            self.ex[l] = ex;
            self.ey[l] = ey;
            self.len[l] = len;
            self.ldot[l] = ldot;
            self.phidot[l] = (ex * dvy - ey * dvx) / len;
            self.tension[l] = self.k_tx * stretch + self.c_tx * ldot;
        }
        // Joint torques: pin i between link i−1 and link i.
        let first = if self.closed { 0 } else { 1 };
        let last = if self.closed { n } else { n - 1 };
        for i in first..last {
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let link_after = i;
            let dw = self.phidot[link_after] - self.phidot[link_before];
            let visc = self.c_rz * dw;
            let coul = if self.pin_mu_r > 0.0 {
                let f = 0.5 * (self.tension[link_before].abs() + self.tension[link_after].abs());
                self.pin_mu_r * f * smooth_sign(dw, self.contact.eps_rad_s)
            } else {
                0.0
            };
            self.joint_visc[i] = visc;
            self.joint_coul[i] = coul;
            let t = visc + coul;
            // +t on the previous link, −t on the next.
            self.apply_link_torque(link_before, t);
            self.apply_link_torque(link_after, -t);
        }
        self.potential_j = pe;
        self.contacts();
        for i in 0..n {
            if self.fixed[i] {
                self.fx[i] = 0.0;
                self.fy[i] = 0.0;
            }
        }
        if !self.closed {
            self.fx[n - 1] += self.end_force[0];
            self.fy[n - 1] += self.end_force[1];
            self.fx[0] += self.start_force[0];
            self.fy[0] += self.start_force[1];
        }
    }

    #[inline]
    pub(in crate::model::multibody) fn apply_link_torque(&mut self, l: usize, t: f64) {
        if let Some(r) = self.rigid.as_mut() {
            r.tau[l] += t;
            return;
        }
        let n = self.n;
        let a = l;
        let b = if l + 1 == n { 0 } else { l + 1 };
        let k = t / self.len[l];
        // Couple: ±k along the link normal (−e_y, e_x).
        let nx = -self.ey[l] * k;
        let ny = self.ex[l] * k;
        self.fx[b] += nx;
        self.fy[b] += ny;
        self.fx[a] -= nx;
        self.fy[a] -= ny;
    }
}
