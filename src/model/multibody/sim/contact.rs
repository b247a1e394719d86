//! Roller–tooth contact with the two-arc profile: the gap each roller sits
//! in, the penetration and normal, IMPACT's force with regularised Coulomb
//! friction (or friction by a local backward-Euler update under IMEX), and
//! the roller–bush torque. Both link models share it.

use std::f64::consts::PI;

use crate::model::multibody::sim::law::Active;
use crate::model::multibody::sim::smooth::{smooth_sign, step};
use crate::model::multibody::sim::state::Sim;

impl Sim {
    pub(in crate::model::multibody) fn contacts(&mut self) {
        self.active.clear();
        let law = self.contact;
        let mut torque = [0.0f64; 2];
        let mut fsum = [0.0f64; 2];
        for k in 0..2 {
            if !self.sprockets[k].enabled {
                continue;
            }
            let (c, s) = {
                let th = self.sprockets[k].theta_rad;
                (th.cos(), th.sin())
            };
            let sp = &self.sprockets[k];
            let (cx, cy) = (sp.centre[0], sp.centre[1]);
            let omega = sp.omega_rad_s;
            let prof = sp.profile;
            let z = prof.teeth;
            let reach2 = sp.reach2;
            let tan_half = sp.tan_half;
            let (sa, ca) = prof.alpha_rad.sin_cos();
            let tc = [
                prof.top[0] - prof.flank_centre[0],
                prof.top[1] - prof.flank_centre[1],
            ];
            let pjc = [
                prof.p_j[0] - prof.flank_centre[0],
                prof.p_j[1] - prof.flank_centre[1],
            ];
            let sigma = tc[0] * pjc[1] - tc[1] * pjc[0];
            for i in 0..self.n {
                let dx = self.x[i] - cx;
                let dy = self.y[i] - cy;
                if dx * dx + dy * dy > reach2 {
                    continue;
                }
                let qx = c * dx + s * dy;
                let qy = -s * dx + c * dy;
                let mut j = self.gap_cache[i][k];
                let (mut gx, mut gy);
                let mut guard = 0;
                loop {
                    let g = self.sprockets[k].gap_dir[j as usize];
                    gx = g[0];
                    gy = g[1];
                    let r = gx * qx + gy * qy;
                    let t = gx * qy - gy * qx;
                    guard += 1;
                    if r <= 0.0 || guard > 3 {
                        // A roller entering the broad phase with a stale
                        // cache: find its gap once from its angle.
                        let a = qy.atan2(qx).rem_euclid(2.0 * PI);
                        j = ((a / (2.0 * PI) * f64::from(z)).round() as u32) % z;
                        let g = self.sprockets[k].gap_dir[j as usize];
                        gx = g[0];
                        gy = g[1];
                        break;
                    }
                    if t > r * tan_half {
                        j = if j + 1 == z { 0 } else { j + 1 };
                    } else if t < -r * tan_half {
                        j = if j == 0 { z - 1 } else { j - 1 };
                    } else {
                        break;
                    }
                }
                self.gap_cache[i][k] = j;
                // Gap-local: X tangential (CCW), Y radial, origin at the seat.
                let lx0 = gx * qy - gy * qx;
                let ly = gx * qx + gy * qy - prof.pitch_radius_m;
                let sgn = if lx0 < 0.0 { -1.0 } else { 1.0 };
                let lx = lx0 * sgn;
                let (delta, nl, pl);
                if sa * ly + ca * lx <= 0.0 {
                    let q = (lx * lx + ly * ly).sqrt();
                    delta = q + law.roller_r - prof.seat_radius_m;
                    if delta <= 0.0 || q == 0.0 {
                        continue;
                    }
                    nl = [-lx / q, -ly / q];
                    pl = [lx / q * prof.seat_radius_m, ly / q * prof.seat_radius_m];
                } else {
                    let dcx = lx - prof.flank_centre[0];
                    let dcy = ly - prof.flank_centre[1];
                    let side = tc[0] * dcy - tc[1] * dcx;
                    if side * sigma < 0.0 {
                        let tx = lx - prof.top[0];
                        let ty = ly - prof.top[1];
                        let d = (tx * tx + ty * ty).sqrt();
                        delta = law.roller_r - d;
                        if delta <= 0.0 {
                            continue;
                        }
                        nl = [tx / d, ty / d];
                        pl = prof.top;
                    } else {
                        let d = (dcx * dcx + dcy * dcy).sqrt();
                        delta = law.roller_r + prof.flank_radius_m - d;
                        if delta <= 0.0 {
                            continue;
                        }
                        nl = [dcx / d, dcy / d];
                        pl = [
                            prof.flank_centre[0] + prof.flank_radius_m * nl[0],
                            prof.flank_centre[1] + prof.flank_radius_m * nl[1],
                        ];
                    }
                }
                // Back to the sprocket frame (X along (−g_y, g_x)), then world.
                let to_s = |lx: f64, ly: f64| [-gy * lx * sgn + gx * ly, gx * lx * sgn + gy * ly];
                let ns = to_s(nl[0], nl[1]);
                let ps = to_s(pl[0], pl[1] + prof.pitch_radius_m);
                let n = [c * ns[0] - s * ns[1], s * ns[0] + c * ns[1]];
                let rs = [c * ps[0] - s * ps[1], s * ps[0] + c * ps[1]];
                let rc = [cx + rs[0] - self.x[i], cy + rs[1] - self.y[i]];
                let il = self.inner(i);
                let w = self.phidot[il];
                let vrx = self.vx[i] - w * rc[1] + omega * rs[1];
                let vry = self.vy[i] + w * rc[0] - omega * rs[0];
                let ddelta = -(vrx * n[0] + vry * n[1]);
                let tvec = [-n[1], n[0]];
                let v_t = vrx * tvec[0] + vry * tvec[1];
                let dh = delta.powf(law.h);
                let f_el = law.k_c * dh;
                let f_n = (f_el + step(delta, 0.0, 0.0, law.d_m, law.c_c) * ddelta).max(0.0);
                let f_t = if law.implicit_friction_mass > 0.0 {
                    0.0
                } else {
                    -law.mu * f_n * step(v_t, -law.v_s, -1.0, law.v_s, 1.0)
                };
                self.potential_j += law.k_c * dh * delta / (law.h + 1.0);
                let f = [f_n * n[0] + f_t * tvec[0], f_n * n[1] + f_t * tvec[1]];
                self.fx[i] += f[0];
                self.fy[i] += f[1];
                let mut tau_link = rc[0] * f[1] - rc[1] * f[0];
                let mut tau_spr = -(rs[0] * f[1] - rs[1] * f[0]);
                let dw = w - omega;
                let mut bush_t = 0.0;
                if law.bush_mu_r > 0.0 {
                    bush_t = law.bush_mu_r * f_n * smooth_sign(dw, law.eps_rad_s);
                    tau_link -= bush_t;
                    tau_spr += bush_t;
                }
                self.apply_link_torque(il, tau_link);
                torque[k] += tau_spr;
                fsum[k] += f_n;
                self.active.push(Active {
                    pin: i as u32,
                    sprocket: k as u8,
                    n,
                    rc,
                    rs,
                    f_n,
                    f_el,
                    f_t,
                    ddelta,
                    v_t,
                    bush_t,
                    dw,
                    w_old: w,
                });
            }
        }
        if law.implicit_friction_mass > 0.0 {
            if self.rigid.is_some() {
                self.implicit_friction_rigid(&mut torque);
            } else {
                self.implicit_friction(&mut torque);
            }
        }
        for (sp, t) in self.sprockets.iter_mut().zip(torque) {
            sp.chain_torque_nm = t;
        }
        self.contact_force_n = fsum;
        self.active_contacts = self.active.len();
    }

    /// Friction of every active contact by a backward-Euler step of its
    /// tangential slip: F = −μF_N·STEP(v_pred + F·Δt/m_eff), with v_pred the
    /// slip the pin's other forces give, solved by safeguarded Newton.
    fn implicit_friction(&mut self, torque: &mut [f64; 2]) {
        let law = self.contact;
        let b = law.dt_s / law.implicit_friction_mass;
        let inv_m = 1.0 / self.pin_mass_kg;
        for idx in 0..self.active.len() {
            let a = self.active[idx];
            let i = a.pin as usize;
            let t = [-a.n[1], a.n[0]];
            let v_pred = a.v_t + law.dt_s * (self.fx[i] * t[0] + self.fy[i] * t[1]) * inv_m;
            let cap = law.mu * a.f_n;
            if cap == 0.0 {
                continue;
            }
            let f = implicit_coulomb(v_pred, b, cap, law.v_s);
            let fv = [f * t[0], f * t[1]];
            self.fx[i] += fv[0];
            self.fy[i] += fv[1];
            let tau_link = a.rc[0] * fv[1] - a.rc[1] * fv[0];
            let il = self.inner(i);
            self.apply_link_torque(il, tau_link);
            torque[a.sprocket as usize] -= a.rs[0] * fv[1] - a.rs[1] * fv[0];
            self.active[idx].f_t = f;
        }
    }
}

/// Backward Euler of one contact's tangential slip: the force F that solves
/// F = −cap·STEP(v_pred + b·F) over ±v_s, with v_pred the slip the other
/// forces give and b = Δt/m_eff; safeguarded Newton (g is increasing in F,
/// the root lies in [−cap, cap]).
pub(in crate::model::multibody) fn implicit_coulomb(
    v_pred: f64,
    b: f64,
    cap: f64,
    v_s: f64,
) -> f64 {
    if v_pred.abs() - b * cap >= v_s {
        // Sliding through the whole step: the full Coulomb force.
        -cap * v_pred.signum()
    } else {
        let g = |f: f64| f + cap * step(v_pred + b * f, -v_s, -1.0, v_s, 1.0);
        // g is increasing in f; the root lies in [−cap, cap].
        let (mut lo, mut hi) = (-cap, cap);
        let mut f = (-cap * step(v_pred, -v_s, -1.0, v_s, 1.0)).clamp(lo, hi);
        for _ in 0..6 {
            let gf = g(f);
            if gf > 0.0 {
                hi = f
            } else {
                lo = f
            }
            let v = v_pred + b * f;
            let u = ((v + v_s) / (2.0 * v_s)).clamp(0.0, 1.0);
            let dstep = 6.0 * u * (1.0 - u) / v_s;
            let next = f - gf / (1.0 + cap * dstep * b);
            let next = if next > lo && next < hi {
                next
            } else {
                0.5 * (lo + hi)
            };
            let done = (next - f).abs() <= 1e-9 * cap;
            f = next;
            if done {
                break;
            }
        }
        f
    }
}
