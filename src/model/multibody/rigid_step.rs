//! The step of a [`Sim`] whose links are rigid bodies ([`RigidLinks`]):
//! bushings and joint torques on the links, the rollers handed to the shared
//! contact code as pins and their forces moved back to the inner links, the
//! kick, the implicit bushing dampers, the channels and the drift.

use super::rigid::RigidLinks;
use super::sim::{Channels, Integrator, Sim, implicit_coulomb, smooth_sign};

impl Sim {
    /// The same chain with rigid links of inertia `inertia_kg_m2` between
    /// its pins (each link of mass `pin_mass_kg`: one per pitch either way).
    pub fn with_rigid_links(mut self, inertia_kg_m2: f64) -> Sim {
        let r = RigidLinks::from_pins(
            self.closed,
            self.pitch_m,
            self.pin_mass_kg,
            inertia_kg_m2,
            [&self.x, &self.y],
            [&self.vx, &self.vy],
        );
        self.rigid = Some(r);
        if let Some(r) = self.rigid.as_mut() {
            r.orient();
        }
        self.sync_pins();
        self
    }

    /// Pin i's roller: the end of its inner link (P⁻ of an even link i, P⁺
    /// of link i − 1 otherwise), with the lever from that link's centre.
    #[inline]
    fn roller_end(&self, i: usize) -> (usize, f64) {
        let il = self.inner(i);
        (il, if il == i { -1.0 } else { 1.0 })
    }

    fn sync_pins(&mut self) {
        self.sync_pin_velocities();
        self.sync_pin_positions();
    }

    /// Pin `i`'s link (the one it is the inner end of, else the one
    /// before) and its offset along that link from the link's centre.
    fn pin_on_link(&self, i: usize, half_pitch_m: f64) -> (usize, f64) {
        let il = self.inner(i);
        (il, if il == i { -half_pitch_m } else { half_pitch_m })
    }

    fn sync_pin_positions(&mut self) {
        let r = self.rigid.as_ref().expect("rigid links");
        for i in 0..self.n {
            let (il, h) = self.pin_on_link(i, r.half_pitch_m);
            self.x[i] = r.x[il] + h * r.cos[il];
            self.y[i] = r.y[il] + h * r.sin[il];
        }
    }

    fn sync_pin_velocities(&mut self) {
        let r = self.rigid.as_ref().expect("rigid links");
        for i in 0..self.n {
            let (il, h) = self.pin_on_link(i, r.half_pitch_m);
            let hw = h * r.w_rad_s[il];
            self.vx[i] = r.vx[il] - hw * r.sin[il];
            self.vy[i] = r.vy[il] + hw * r.cos[il];
        }
    }

    /// The contact forces gathered on the pins, moved to the inner links.
    fn map_pin_forces(&mut self) {
        for i in 0..self.n {
            let f = [self.fx[i], self.fy[i]];
            if f == [0.0, 0.0] {
                continue;
            }
            let (il, s) = self.roller_end(i);
            let r = self.rigid.as_mut().expect("rigid links");
            let h = s * r.half_pitch_m;
            let lever = [h * r.cos[il], h * r.sin[il]];
            r.push(il, lever, f);
            self.fx[i] = 0.0;
            self.fy[i] = 0.0;
        }
    }

    /// The bushings, the joint torques and the contacts at the current state.
    pub(super) fn forces_rigid(&mut self, implicit_damping: bool) {
        let n = self.n;
        let (first, last) = if self.closed { (0, n) } else { (1, n - 1) };
        let c_tx = if implicit_damping { 0.0 } else { self.c_tx };
        let (k_tx, c_full, c_rz, pin_mu_r, eps) = (
            self.k_tx,
            self.c_tx,
            self.c_rz,
            self.pin_mu_r,
            self.contact.eps_rad_s,
        );
        let r = self.rigid.as_mut().expect("rigid links");
        let nl = r.links();
        r.fx.fill(0.0);
        r.fy.fill(0.0);
        r.tau.fill(0.0);
        let h = r.half_pitch_m;
        let mut pe = 0.0;
        for i in first..last {
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let (pp, vp) = r.end(link_before, 1.0);
            let (pn, vn) = r.end(i, -1.0);
            let d = [pn[0] - pp[0], pn[1] - pp[1]];
            let dd = [vn[0] - vp[0], vn[1] - vp[1]];
            pe += 0.5 * k_tx * (d[0] * d[0] + d[1] * d[1]);
            let f = [k_tx * d[0] + c_tx * dd[0], k_tx * d[1] + c_tx * dd[1]];
            r.push(
                link_before,
                [h * r.cos[link_before], h * r.sin[link_before]],
                f,
            );
            r.push(i, [-h * r.cos[i], -h * r.sin[i]], [-f[0], -f[1]]);
            let whole = [k_tx * d[0] + c_full * dd[0], k_tx * d[1] + c_full * dd[1]];
            r.bf[i] = whole;
            r.dd[i] = dd;
            let dw = r.w_rad_s[i] - r.w_rad_s[link_before];
            let visc = c_rz * dw;
            let coul = if pin_mu_r > 0.0 {
                pin_mu_r * (whole[0] * whole[0] + whole[1] * whole[1]).sqrt() * smooth_sign(dw, eps)
            } else {
                0.0
            };
            self.joint_visc[i] = visc;
            self.joint_coul[i] = coul;
            // +t on the previous link, −t on the next, as for point masses.
            r.tau[link_before] += visc + coul;
            r.tau[i] -= visc + coul;
        }
        // A link's tension: the pull of its two bushings along it.
        for l in 0..nl {
            let (c, s) = (r.cos[l], r.sin[l]);
            let next = if l + 1 == n { 0 } else { l + 1 };
            let mut sum = 0.0;
            let mut k = 0.0;
            if l >= first || self.closed {
                sum += c * r.bf[l][0] + s * r.bf[l][1];
                k += 1.0;
            }
            if next < last && (next >= first || self.closed) {
                sum += c * r.bf[next][0] + s * r.bf[next][1];
                k += 1.0;
            }
            self.tension[l] = sum / f64::max(k, 1.0);
            self.phidot[l] = r.w_rad_s[l];
            self.ex[l] = c;
            self.ey[l] = s;
            self.len[l] = 2.0 * h;
            r.w_old[l] = r.w_rad_s[l];
        }
        self.potential_j = pe;
        self.sync_pins();
        self.fx.fill(0.0);
        self.fy.fill(0.0);
        self.contacts();
        self.map_pin_forces();
        let r = self.rigid.as_mut().expect("rigid links");
        if !self.closed {
            let (c0, s0) = (r.cos[0], r.sin[0]);
            r.push(0, [-h * c0, -h * s0], self.start_force);
            let e = nl - 1;
            let (ce, se) = (r.cos[e], r.sin[e]);
            r.push(e, [h * ce, h * se], self.end_force);
        }
        for l in 0..nl {
            if r.fixed[l] {
                r.fx[l] = 0.0;
                r.fy[l] = 0.0;
                r.tau[l] = 0.0;
            }
        }
    }

    /// [`Sim::implicit_friction`] for rigid links: the slip's prediction and
    /// its effective mass come from the inner link's force, torque and
    /// inertia about the contact point.
    pub(super) fn implicit_friction_rigid(&mut self, torque: &mut [f64; 2]) {
        self.map_pin_forces();
        let law = self.contact;
        for idx in 0..self.active.len() {
            let a = self.active[idx];
            let i = a.pin as usize;
            let (il, s) = self.roller_end(i);
            let r = self.rigid.as_mut().expect("rigid links");
            if r.fixed[il] {
                continue;
            }
            let h = s * r.half_pitch_m;
            let rho = [h * r.cos[il] + a.rc[0], h * r.sin[il] + a.rc[1]];
            let t = [-a.n[1], a.n[0]];
            // ω × ρ along t.
            let tr = t[0] * -rho[1] + t[1] * rho[0];
            let (im, ii) = (1.0 / r.mass_kg, 1.0 / r.inertia_kg_m2);
            let accel = (r.fx[il] * t[0] + r.fy[il] * t[1]) * im + r.tau[il] * ii * tr;
            let v_pred = a.v_t + law.dt_s * accel;
            let cap = law.mu * a.f_n;
            if cap == 0.0 {
                continue;
            }
            let b = law.dt_s * (im + tr * tr * ii);
            let f = implicit_coulomb(v_pred, b, cap, law.v_s);
            let fv = [f * t[0], f * t[1]];
            r.push(il, rho, fv);
            torque[a.sprocket as usize] -= a.rs[0] * fv[1] - a.rs[1] * fv[0];
            self.active[idx].f_t = f;
        }
    }

    /// [`Sim::step`] for rigid links: kick, the implicit bushing dampers if
    /// IMEX, the channels at the step's mean rates, drift.
    pub(super) fn step_rigid(
        &mut self,
        dt: f64,
        t_ext: [f64; 2],
        integrator: Integrator,
    ) -> Channels {
        let implicit = integrator == Integrator::Imex && self.c_tx > 0.0;
        self.contact.dt_s = dt;
        self.forces_rigid(implicit);
        let n = self.n;
        let (first, last) = if self.closed { (0, n) } else { (1, n - 1) };
        let (closed, c_tx) = (self.closed, self.c_tx);
        let r = self.rigid.as_mut().expect("rigid links");
        let nl = r.links();
        for l in 0..nl {
            if r.fixed[l] {
                continue;
            }
            r.vx[l] += dt * r.fx[l] / r.mass_kg;
            r.vy[l] += dt * r.fy[l] / r.mass_kg;
            r.w_rad_s[l] += dt * r.tau[l] / r.inertia_kg_m2;
        }
        if implicit {
            r.implicit_dampers(closed, first, last, dt * c_tx);
        }
        let mut ch = Channels::default();
        let mut long = 0.0;
        for i in first..last {
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let (_, vp) = r.end(link_before, 1.0);
            let (_, vn) = r.end(i, -1.0);
            let d1 = [vn[0] - vp[0], vn[1] - vp[1]];
            let d0 = r.dd[i];
            let mean = [0.5 * (d0[0] + d1[0]), 0.5 * (d0[1] + d1[1])];
            // The implicit damper acts with the new rate.
            let acting = if implicit { d1 } else { d0 };
            long += c_tx * (acting[0] * mean[0] + acting[1] * mean[1]);
        }
        ch.longitudinal_w = long;
        for l in 0..nl {
            self.phidot[l] = 0.5 * (r.w_old[l] + r.w_rad_s[l]);
        }
        self.joint_channels(&mut ch);
        self.kick_sprockets(dt, t_ext);
        // The rollers' new velocities, on the step's start orientation.
        self.sync_pin_velocities();
        let (damp, fric, bush) = self.contact_channels();
        ch.contact_damping_w = damp;
        ch.friction_w = fric;
        ch.bush_friction_w = bush;
        let r = self.rigid.as_mut().expect("rigid links");
        for l in 0..nl {
            if r.fixed[l] {
                continue;
            }
            r.x[l] += dt * r.vx[l];
            r.y[l] += dt * r.vy[l];
            let a = dt * r.w_rad_s[l];
            r.phi_rad[l] += a;
            r.rotate(l, a);
        }
        for sp in &mut self.sprockets {
            sp.theta_rad += dt * sp.omega_rad_s;
        }
        // For readers between steps (span tensions, plots); the next step
        // rebuilds both from the links.
        self.sync_pin_positions();
        ch
    }
}
