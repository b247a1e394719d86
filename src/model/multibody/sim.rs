//! The integrator: point-mass links (masses at the pins, so I = m p²/4),
//! two sprockets on revolute joints, IMPACT contact with the two-arc tooth
//! profile and regularised Coulomb friction. Structure of arrays; one fixed
//! step; every sum in a fixed order, so the same inputs give the same bits.
//!
//! Links are point masses at the pins here, or rigid bodies (rigid.rs);
//! both share the contact code and the channels' bookkeeping.
//!
//! Two integrators share the force code: symplectic Euler (explicit, the
//! straightforward build) and IMEX, where the links' longitudinal dampers
//! are implicit (a cyclic block-tridiagonal solve per step, O(N)) so the
//! step is no longer bound by c_tx (MULTIBODY.md §5).

use std::f64::consts::PI;

use super::geometry::ToothProfile;
use super::rigid::RigidLinks;

/// Which integrator runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    Explicit,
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

/// One sprocket's state and constants.
#[derive(Clone, Debug)]
pub struct Sprocket {
    pub centre: [f64; 2],
    pub theta_rad: f64,
    pub omega_rad_s: f64,
    pub inertia_kg_m2: f64,
    pub profile: ToothProfile,
    /// cos, sin of 2πj/Z.
    gap_dir: Vec<[f64; 2]>,
    tan_half: f64,
    reach2: f64,
    /// Contacts on/off (a test may run a chain without a sprocket).
    pub enabled: bool,
    /// Held at this speed instead of integrated (tests).
    pub prescribed: bool,
    /// Torque from the chain in the last force evaluation.
    pub chain_torque_nm: f64,
}

impl Sprocket {
    pub fn new(
        centre: [f64; 2],
        inertia_kg_m2: f64,
        profile: ToothProfile,
        roller_r: f64,
    ) -> Sprocket {
        let z = profile.teeth as usize;
        let gap_dir = (0..z)
            .map(|j| {
                let a = 2.0 * PI * j as f64 / z as f64;
                [a.cos(), a.sin()]
            })
            .collect();
        let reach = profile.outside_radius_m + roller_r;
        Sprocket {
            centre,
            theta_rad: 0.0,
            omega_rad_s: 0.0,
            inertia_kg_m2,
            profile,
            gap_dir,
            tan_half: (PI / z as f64).tan(),
            reach2: reach * reach,
            enabled: true,
            prescribed: false,
            chain_torque_nm: 0.0,
        }
    }
}

/// Contact and friction constants.
#[derive(Clone, Copy, Debug)]
pub struct ContactLaw {
    pub k_c: f64,
    pub h: f64,
    pub c_c: f64,
    pub d_m: f64,
    pub mu: f64,
    pub v_s: f64,
    pub roller_r: f64,
    /// Roller–bush Coulomb torque factor μ₂·R_bo (0 = off), and its ε.
    pub bush_mu_r: f64,
    pub eps_rad_s: f64,
    /// Effective tangential mass for friction by a local implicit update
    /// (IMEX); zero means explicit friction.
    pub implicit_friction_mass: f64,
    /// The step, for the implicit friction update.
    pub dt_s: f64,
}

/// Dissipated power per channel at one step (W).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Channels {
    pub rotation_w: f64,
    pub longitudinal_w: f64,
    pub contact_damping_w: f64,
    pub friction_w: f64,
    /// Coulomb pin friction (rig scale).
    pub pin_friction_w: f64,
    /// Roller–bush friction (rig scale).
    pub bush_friction_w: f64,
}

impl Channels {
    pub fn total_w(&self) -> f64 {
        self.rotation_w
            + self.longitudinal_w
            + self.contact_damping_w
            + self.friction_w
            + self.pin_friction_w
            + self.bush_friction_w
    }
    pub fn add_scaled(&mut self, o: &Channels, k: f64) {
        self.rotation_w += o.rotation_w * k;
        self.longitudinal_w += o.longitudinal_w * k;
        self.contact_damping_w += o.contact_damping_w * k;
        self.friction_w += o.friction_w * k;
        self.pin_friction_w += o.pin_friction_w * k;
        self.bush_friction_w += o.bush_friction_w * k;
    }
}

/// One active roller–tooth contact, kept for the loss power at the new
/// velocities (so the ledger closes to O(Δt²)).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Active {
    pub(super) pin: u32,
    pub(super) sprocket: u8,
    pub(super) n: [f64; 2],
    pub(super) rc: [f64; 2],
    pub(super) rs: [f64; 2],
    pub(super) f_n: f64,
    pub(super) f_el: f64,
    pub(super) f_t: f64,
    pub(super) ddelta: f64,
    pub(super) v_t: f64,
    pub(super) bush_t: f64,
    pub(super) dw: f64,
    pub(super) w_old: f64,
}

/// The whole mechanical state plus scratch arrays.
#[derive(Clone, Debug)]
pub struct Sim {
    pub n: usize,
    pub closed: bool,
    pub pitch_m: f64,
    pub pin_mass_kg: f64,
    pub k_tx: f64,
    pub c_tx: f64,
    pub c_rz: f64,
    /// μ₁·r_bi (0 = no Coulomb pin friction).
    pub pin_mu_r: f64,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    pub(super) fx: Vec<f64>,
    pub(super) fy: Vec<f64>,
    /// Pins that do not move (tests: fixed ends).
    pub fixed: Vec<bool>,
    /// Constant forces on the last and the first pin of an open chain
    /// (tests: spans pulled from outside).
    pub end_force: [f64; 2],
    pub start_force: [f64; 2],
    // per link
    pub(super) ex: Vec<f64>,
    pub(super) ey: Vec<f64>,
    pub(super) len: Vec<f64>,
    pub(super) phidot: Vec<f64>,
    pub tension: Vec<f64>,
    ldot: Vec<f64>,
    pub(super) joint_visc: Vec<f64>,
    pub(super) joint_coul: Vec<f64>,
    pub sprockets: [Sprocket; 2],
    pub contact: ContactLaw,
    gap_cache: Vec<[u32; 2]>,
    pub(super) active: Vec<Active>,
    pub potential_j: f64,
    /// Sum of normal contact forces per sprocket, last evaluation.
    pub contact_force_n: [f64; 2],
    pub active_contacts: usize,
    imex: Option<Tridiag>,
    /// Rigid links instead of point masses: the pins' arrays then hold the
    /// rollers (the inner links' ends), rebuilt from the links every step.
    pub rigid: Option<RigidLinks>,
}

/// The rates at one step, for [`Sim::kinetic_mid_j`] after the next.
#[derive(Clone, Debug)]
pub struct Snapshot {
    vx: Vec<f64>,
    vy: Vec<f64>,
    /// Rigid links' rates (empty for point masses).
    w: Vec<f64>,
    omega: [f64; 2],
}

impl Sim {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        closed: bool,
        pitch_m: f64,
        pin_mass_kg: f64,
        k_tx: f64,
        c_tx: f64,
        c_rz: f64,
        pin_mu_r: f64,
        pos: Vec<[f64; 2]>,
        vel: Vec<[f64; 2]>,
        sprockets: [Sprocket; 2],
        contact: ContactLaw,
    ) -> Sim {
        let n = pos.len();
        let nl = if closed { n } else { n - 1 };
        let mut s = Sim {
            n,
            closed,
            pitch_m,
            pin_mass_kg,
            k_tx,
            c_tx,
            c_rz,
            pin_mu_r,
            x: pos.iter().map(|p| p[0]).collect(),
            y: pos.iter().map(|p| p[1]).collect(),
            vx: vel.iter().map(|p| p[0]).collect(),
            vy: vel.iter().map(|p| p[1]).collect(),
            fx: vec![0.0; n],
            fy: vec![0.0; n],
            fixed: vec![false; n],
            end_force: [0.0; 2],
            start_force: [0.0; 2],
            ex: vec![0.0; nl],
            ey: vec![0.0; nl],
            len: vec![0.0; nl],
            phidot: vec![0.0; nl],
            tension: vec![0.0; nl],
            ldot: vec![0.0; nl],
            joint_visc: vec![0.0; n],
            joint_coul: vec![0.0; n],
            sprockets,
            contact,
            gap_cache: vec![[0; 2]; n],
            active: Vec::with_capacity(64),
            potential_j: 0.0,
            contact_force_n: [0.0; 2],
            active_contacts: 0,
            imex: None,
            rigid: None,
        };
        s.init_gap_cache();
        s
    }

    pub fn links(&self) -> usize {
        if self.closed { self.n } else { self.n - 1 }
    }

    fn init_gap_cache(&mut self) {
        for i in 0..self.n {
            for (k, sp) in self.sprockets.iter().enumerate() {
                let (c, s) = (sp.theta_rad.cos(), sp.theta_rad.sin());
                let dx = self.x[i] - sp.centre[0];
                let dy = self.y[i] - sp.centre[1];
                let qx = c * dx + s * dy;
                let qy = -s * dx + c * dy;
                let z = sp.profile.teeth as usize;
                let mut best = 0;
                let mut bd = f64::MIN;
                for j in 0..z {
                    let d = sp.gap_dir[j][0] * qx + sp.gap_dir[j][1] * qy;
                    if d > bd {
                        bd = d;
                        best = j;
                    }
                }
                self.gap_cache[i][k] = best as u32;
            }
        }
    }

    /// Inner link of pin i (the roller is rigid with it).
    #[inline]
    pub(super) fn inner(&self, i: usize) -> usize {
        let nl = self.links();
        let l = if i.is_multiple_of(2) { i } else { i - 1 };
        l.min(nl - 1)
    }

    pub fn kinetic_j(&self) -> f64 {
        let mut e = self.rigid.as_ref().map_or(0.0, RigidLinks::kinetic_j);
        for i in 0..self.n {
            if self.rigid.is_some() {
                break;
            }
            if !self.fixed[i] {
                e += 0.5 * self.pin_mass_kg * (self.vx[i] * self.vx[i] + self.vy[i] * self.vy[i]);
            }
        }
        for sp in &self.sprockets {
            e += 0.5 * sp.inertia_kg_m2 * sp.omega_rad_s * sp.omega_rad_s;
        }
        e
    }

    /// Velocities now, for [`Sim::kinetic_mid_j`] after the next step.
    pub fn snapshot(&self) -> Snapshot {
        let omega = [self.sprockets[0].omega_rad_s, self.sprockets[1].omega_rad_s];
        match &self.rigid {
            Some(r) => Snapshot {
                vx: r.vx.clone(),
                vy: r.vy.clone(),
                w: r.w_rad_s.clone(),
                omega,
            },
            None => Snapshot {
                vx: self.vx.clone(),
                vy: self.vy.clone(),
                w: Vec::new(),
                omega,
            },
        }
    }

    /// Kinetic energy at the positions the last step started from. The
    /// stepped velocities are half-step velocities (kick–drift is
    /// leapfrog), so the energy at x_n takes their mean around it; E =
    /// this + the potential of that step is second-order accurate.
    pub fn kinetic_mid_j(&self, before: &Snapshot) -> f64 {
        let mut e = 0.0;
        if let Some(r) = &self.rigid {
            e += r.kinetic_mid_j(&before.vx, &before.vy, &before.w);
        }
        for i in 0..self.n {
            if self.rigid.is_none() && !self.fixed[i] {
                let vx = 0.5 * (self.vx[i] + before.vx[i]);
                let vy = 0.5 * (self.vy[i] + before.vy[i]);
                e += 0.5 * self.pin_mass_kg * (vx * vx + vy * vy);
            }
        }
        for (k, sp) in self.sprockets.iter().enumerate() {
            let w = 0.5 * (sp.omega_rad_s + before.omega[k]);
            e += 0.5 * sp.inertia_kg_m2 * w * w;
        }
        e
    }

    /// Forces at the current state. `implicit_damping`: leave c_tx out (IMEX
    /// applies it in the solve). Returns the loss powers at the current
    /// velocities of the explicit forces (pin and link terms); contacts are
    /// recorded in `self.active`.
    fn forces(&mut self, implicit_damping: bool) {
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
            let lp = if i == 0 { nl - 1 } else { i - 1 };
            let ln = i;
            let dw = self.phidot[ln] - self.phidot[lp];
            let visc = self.c_rz * dw;
            let coul = if self.pin_mu_r > 0.0 {
                let f = 0.5 * (self.tension[lp].abs() + self.tension[ln].abs());
                self.pin_mu_r * f * smooth_sign(dw, self.contact.eps_rad_s)
            } else {
                0.0
            };
            self.joint_visc[i] = visc;
            self.joint_coul[i] = coul;
            let t = visc + coul;
            // +t on the previous link, −t on the next.
            self.apply_link_torque(lp, t);
            self.apply_link_torque(ln, -t);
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
    pub(super) fn apply_link_torque(&mut self, l: usize, t: f64) {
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

    pub(super) fn contacts(&mut self) {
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

    pub(super) fn kick_sprockets(&mut self, dt: f64, t_ext: [f64; 2]) {
        for (k, sp) in self.sprockets.iter_mut().enumerate() {
            if !sp.prescribed {
                sp.omega_rad_s += dt * (t_ext[k] + sp.chain_torque_nm) / sp.inertia_kg_m2;
            }
        }
    }

    /// Rotational damping and pin friction power of the joints, each
    /// joint's relative rate taken from the links' step-mean rates in
    /// `phidot` (both link models fill it before calling).
    pub(super) fn joint_channels(&self, ch: &mut Channels) {
        let (n, nl) = (self.n, self.links());
        let (first, last) = if self.closed { (0, n) } else { (1, n - 1) };
        let mut rot = 0.0;
        let mut pinf = 0.0;
        for i in first..last {
            let lp = if i == 0 { nl - 1 } else { i - 1 };
            let dw = self.phidot[i] - self.phidot[lp];
            rot += self.joint_visc[i] * dw;
            pinf += self.joint_coul[i] * dw;
        }
        ch.rotation_w = rot;
        ch.pin_friction_w = pinf;
    }

    /// Contact damping, friction and roller–bush power of the step's
    /// contacts at the mean of old and new rates (`phidot` holds the links'
    /// mean rates, the pins' velocities are the new ones).
    pub(super) fn contact_channels(&self) -> (f64, f64, f64) {
        let mut damp = 0.0;
        let mut fric = 0.0;
        let mut bush = 0.0;
        for a in &self.active {
            let i = a.pin as usize;
            let k = a.sprocket as usize;
            let w = self.phidot[self.inner(i)];
            // Mean pin velocity: the old relative motion is (ddelta, v_t) in
            // (−n, t); the new one is rebuilt from the new pin velocity.
            let w_new = 2.0 * w - a.w_old;
            let om_new = self.sprockets[k].omega_rad_s;
            let vrx = self.vx[i] - w_new * a.rc[1] + om_new * a.rs[1];
            let vry = self.vy[i] + w_new * a.rc[0] - om_new * a.rs[0];
            let dd1 = -(vrx * a.n[0] + vry * a.n[1]);
            let vt1 = -vrx * a.n[1] + vry * a.n[0];
            damp += (a.f_n - a.f_el) * 0.5 * (a.ddelta + dd1);
            fric += -a.f_t * 0.5 * (a.v_t + vt1);
            if a.bush_t != 0.0 {
                bush += a.bush_t * 0.5 * (a.dw + (w_new - om_new));
            }
        }
        (damp, fric, bush)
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

/// Backward Euler of one contact's tangential slip: the force F that solves
/// F = −cap·STEP(v_pred + b·F) over ±v_s, with v_pred the slip the other
/// forces give and b = Δt/m_eff; safeguarded Newton (g is increasing in F,
/// the root lies in [−cap, cap]).
pub(super) fn implicit_coulomb(v_pred: f64, b: f64, cap: f64, v_s: f64) -> f64 {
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

/// Adams' STEP: cubic from (x0, h0) to (x1, h1).
#[inline]
pub fn step(x: f64, x0: f64, h0: f64, x1: f64, h1: f64) -> f64 {
    if x <= x0 {
        h0
    } else if x >= x1 {
        h1
    } else {
        let u = (x - x0) / (x1 - x0);
        h0 + (h1 - h0) * u * u * (3.0 - 2.0 * u)
    }
}

/// sgn regularised linearly over ±ε.
#[inline]
pub fn smooth_sign(x: f64, eps: f64) -> f64 {
    (x / eps).clamp(-1.0, 1.0)
}

/// Scratch for the implicit damper solve, allocated once per run.
#[derive(Clone, Debug)]
struct Tridiag {
    sub: Vec<f64>,
    diag: Vec<f64>,
    sup: Vec<f64>,
    x: Vec<f64>,
    z: Vec<f64>,
    cp: Vec<f64>,
}

impl Tridiag {
    fn new(n: usize) -> Tridiag {
        Tridiag {
            sub: vec![0.0; n],
            diag: vec![0.0; n],
            sup: vec![0.0; n],
            x: vec![0.0; n],
            z: vec![0.0; n],
            cp: vec![0.0; n],
        }
    }

    /// Backward Euler on the longitudinal dampers. With g = Δt·c_tx the
    /// damper impulse of link l is g·L̇ₗ' (L̇' the new rate), so the new
    /// rates solve a scalar tridiagonal system, cyclic for a loop:
    /// L̇ₗ'(1 + g(1/m_a + 1/m_b)) − g/m_b (eₗ·eₗ₊₁) L̇ₗ₊₁' − g/m_a (eₗ₋₁·eₗ) L̇ₗ₋₁' = L̇ₗ*.
    /// Thomas plus Sherman–Morrison for the corner: O(N), ~20 flops a link.
    /// Fixed pins have 1/m = 0. Then the impulses update the velocities.
    #[allow(clippy::too_many_arguments)]
    fn solve(
        &mut self,
        closed: bool,
        m: f64,
        g: f64,
        ex: &[f64],
        ey: &[f64],
        fixed: &[bool],
        vx: &mut [f64],
        vy: &mut [f64],
    ) {
        let n = vx.len();
        let nl = ex.len();
        let im = |i: usize| if fixed[i] { 0.0 } else { 1.0 / m };
        for l in 0..nl {
            let a = l;
            let b = if l + 1 == n { 0 } else { l + 1 };
            let (ia, ib) = (im(a), im(b));
            self.diag[l] = 1.0 + g * (ia + ib);
            let next = if l + 1 == nl {
                if closed { 0 } else { usize::MAX }
            } else {
                l + 1
            };
            let prev = if l == 0 {
                if closed { nl - 1 } else { usize::MAX }
            } else {
                l - 1
            };
            self.sup[l] = if next == usize::MAX {
                0.0
            } else {
                -g * ib * (ex[l] * ex[next] + ey[l] * ey[next])
            };
            self.sub[l] = if prev == usize::MAX {
                0.0
            } else {
                -g * ia * (ex[prev] * ex[l] + ey[prev] * ey[l])
            };
            self.x[l] = ex[l] * (vx[b] - vx[a]) + ey[l] * (vy[b] - vy[a]);
        }
        let cyclic = closed && nl == n;
        let (alpha, beta) = if cyclic {
            (self.sub[0], self.sup[nl - 1])
        } else {
            (0.0, 0.0)
        };
        let gamma = -self.diag[0];
        self.z.fill(0.0);
        if cyclic {
            self.diag[0] -= gamma;
            self.diag[nl - 1] -= alpha * beta / gamma;
            self.z[0] = gamma;
            self.z[nl - 1] = beta;
        }
        // Thomas on both right-hand sides.
        let inv0 = 1.0 / self.diag[0];
        let mut c_prev = self.sup[0] * inv0;
        self.cp[0] = c_prev;
        self.x[0] *= inv0;
        self.z[0] *= inv0;
        for l in 1..nl {
            // One division a row: the chain of dependent divisions is the
            // solve's latency.
            let inv = 1.0 / (self.diag[l] - self.sub[l] * c_prev);
            c_prev = self.sup[l] * inv;
            self.cp[l] = c_prev;
            self.x[l] = (self.x[l] - self.sub[l] * self.x[l - 1]) * inv;
            self.z[l] = (self.z[l] - self.sub[l] * self.z[l - 1]) * inv;
        }
        for l in (0..nl - 1).rev() {
            self.x[l] -= self.cp[l] * self.x[l + 1];
            self.z[l] -= self.cp[l] * self.z[l + 1];
        }
        if cyclic {
            let k = (self.x[0] + alpha / gamma * self.x[nl - 1])
                / (1.0 + self.z[0] + alpha / gamma * self.z[nl - 1]);
            for l in 0..nl {
                self.x[l] -= k * self.z[l];
            }
        }
        for l in 0..nl {
            let a = l;
            let b = if l + 1 == n { 0 } else { l + 1 };
            let j = g * self.x[l];
            let (ia, ib) = (im(a), im(b));
            vx[a] += j * ex[l] * ia;
            vy[a] += j * ey[l] * ia;
            vx[b] -= j * ex[l] * ib;
            vy[b] -= j * ey[l] * ib;
        }
        if cyclic {
            self.diag[0] += gamma;
        }
    }
}
