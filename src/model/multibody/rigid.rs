//! Rigid links (docs/multibody.md §1): every link a body (x, y, φ) of mass m and
//! inertia I, every pin an isotropic 2-D bushing F = K_tx·d + c_tx·ḋ between
//! P⁺ of one link and P⁻ of the next (±p/2 from their centres).
//!
//! The point-mass variant in sim/ has no transverse stiffness at a pin and
//! takes a link's rate from its two pins; here both are the bodies' own. The
//! rollers sit on the inner links' ends: the contact code (sim/contact.rs)
//! sees them as the pins it knows, and their forces come back here as a
//! force and a torque on the inner link, so both variants share one contact
//! law.
//!
//! This file holds the links and their bushing solve; `rigid_step.rs` is
//! the step of a [`super::sim::Sim`] that carries them.
//!
//! The IMEX variant makes the bushing dampers implicit: a cyclic 2×2-block
//! tridiagonal solve in the bushings' relative velocities, O(N).

/// 2×2 matrices, row-major.
type M2 = [f64; 4];

#[inline]
fn m2_mul(a: &M2, b: &M2) -> M2 {
    [
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    ]
}

#[inline]
fn m2_vec(a: &M2, v: [f64; 2]) -> [f64; 2] {
    [a[0] * v[0] + a[1] * v[1], a[2] * v[0] + a[3] * v[1]]
}

#[inline]
fn m2_inv(a: &M2) -> M2 {
    let det = a[0] * a[3] - a[1] * a[2];
    let k = 1.0 / det;
    [a[3] * k, -a[1] * k, -a[2] * k, a[0] * k]
}

#[inline]
fn m2_sub(a: &M2, b: &M2) -> M2 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]]
}

/// The links' state, forces and scratch.
#[derive(Clone, Debug)]
pub struct RigidLinks {
    /// Mass of one link, kg.
    pub mass_kg: f64,
    /// A link's inertia about its centre, kg·m².
    pub inertia_kg_m2: f64,
    /// p/2: the pins' distance from the link's centre.
    pub half_pitch_m: f64,
    /// Link centre x positions, m.
    pub x: Vec<f64>,
    /// Link centre y positions, m.
    pub y: Vec<f64>,
    /// The links' angles. The orientation the forces use is (cos, sin),
    /// advanced by an exact rotation each step; after setting `phi_rad` by
    /// hand, call [`RigidLinks::orient`].
    pub phi_rad: Vec<f64>,
    /// Link centre x velocities, m/s.
    pub vx: Vec<f64>,
    /// Link centre y velocities, m/s.
    pub vy: Vec<f64>,
    /// Link angular velocities, rad/s.
    pub w_rad_s: Vec<f64>,
    /// Links that do not move (tests: an open chain held at its ends).
    pub fixed: Vec<bool>,
    pub(super) fx: Vec<f64>,
    pub(super) fy: Vec<f64>,
    pub(super) tau: Vec<f64>,
    pub(super) cos: Vec<f64>,
    pub(super) sin: Vec<f64>,
    /// Per pin: the bushing's whole force (elastic and damping) on P⁺, and
    /// its relative velocity ḋ at the step's start.
    pub(super) bf: Vec<[f64; 2]>,
    pub(super) dd: Vec<[f64; 2]>,
    pub(super) w_old: Vec<f64>,
    pub(super) solver: Option<BushingSolve>,
}

impl RigidLinks {
    /// Links between consecutive pins: centred between them, along them, at
    /// their mean velocity and their relative rate. Pins spaced more than p
    /// apart leave the excess in the bushings, so a pre-stretched start
    /// carries the same tension in both variants.
    pub fn from_pins(
        closed: bool,
        pitch_m: f64,
        mass_kg: f64,
        inertia_kg_m2: f64,
        [x, y]: [&[f64]; 2],
        [vx, vy]: [&[f64]; 2],
    ) -> RigidLinks {
        let n = x.len();
        let nl = if closed { n } else { n - 1 };
        let mut r = RigidLinks {
            mass_kg,
            inertia_kg_m2,
            half_pitch_m: pitch_m / 2.0,
            x: vec![0.0; nl],
            y: vec![0.0; nl],
            phi_rad: vec![0.0; nl],
            vx: vec![0.0; nl],
            vy: vec![0.0; nl],
            w_rad_s: vec![0.0; nl],
            fixed: vec![false; nl],
            fx: vec![0.0; nl],
            fy: vec![0.0; nl],
            tau: vec![0.0; nl],
            cos: vec![0.0; nl],
            sin: vec![0.0; nl],
            bf: vec![[0.0; 2]; n],
            dd: vec![[0.0; 2]; n],
            w_old: vec![0.0; nl],
            solver: None,
        };
        for l in 0..nl {
            let (a, b) = (l, if l + 1 == n { 0 } else { l + 1 });
            let (dx, dy) = (x[b] - x[a], y[b] - y[a]);
            let len2 = dx * dx + dy * dy;
            r.x[l] = 0.5 * (x[a] + x[b]);
            r.y[l] = 0.5 * (y[a] + y[b]);
            r.phi_rad[l] = dy.atan2(dx);
            r.vx[l] = 0.5 * (vx[a] + vx[b]);
            r.vy[l] = 0.5 * (vy[a] + vy[b]);
            r.w_rad_s[l] = (dx * (vy[b] - vy[a]) - dy * (vx[b] - vx[a])) / len2;
        }
        r
    }

    /// Links in the chain.
    pub fn links(&self) -> usize {
        self.x.len()
    }

    #[inline]
    fn inv_mass(&self, l: usize) -> (f64, f64) {
        if self.fixed[l] {
            (0.0, 0.0)
        } else {
            (1.0 / self.mass_kg, 1.0 / self.inertia_kg_m2)
        }
    }

    /// End of link `l` at ±p/2 (`s` = ±1): position and velocity, with the
    /// orientation of the step's start.
    #[inline(always)]
    pub(super) fn end(&self, l: usize, s: f64) -> ([f64; 2], [f64; 2]) {
        let h = s * self.half_pitch_m;
        let (c, sn) = (self.cos[l], self.sin[l]);
        let w = self.w_rad_s[l];
        (
            [self.x[l] + h * c, self.y[l] + h * sn],
            [self.vx[l] - h * w * sn, self.vy[l] + h * w * c],
        )
    }

    /// A force at the point `lever` from link `l`'s centre.
    #[inline(always)]
    pub(super) fn push(&mut self, l: usize, lever: [f64; 2], f: [f64; 2]) {
        self.fx[l] += f[0];
        self.fy[l] += f[1];
        self.tau[l] += lever[0] * f[1] - lever[1] * f[0];
    }

    /// (cos, sin) from `phi_rad`.
    pub fn orient(&mut self) {
        for l in 0..self.links() {
            let (s, c) = self.phi_rad[l].sin_cos();
            self.cos[l] = c;
            self.sin[l] = s;
        }
    }

    /// Turns link `l`'s (cos, sin) by `a` rad. A step turns a link by
    /// ~10⁻³ rad, where the series to a⁷ is exact to rounding and costs a
    /// fraction of a sincos; the norm is restored to first order so it
    /// cannot drift over millions of steps.
    #[inline(always)]
    pub(super) fn rotate(&mut self, l: usize, a: f64) {
        let (sa, ca) = if a.abs() < 0.05 {
            let a2 = a * a;
            (
                a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))),
                1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0)),
            )
        } else {
            a.sin_cos()
        };
        let (c, s) = (self.cos[l], self.sin[l]);
        let (c, s) = (c * ca - s * sa, s * ca + c * sa);
        let k = 1.5 - 0.5 * (c * c + s * s);
        self.cos[l] = c * k;
        self.sin[l] = s * k;
    }

    /// Kinetic energy of the moving links, translation and rotation, J.
    pub fn kinetic_j(&self) -> f64 {
        let mut e = 0.0;
        for l in 0..self.links() {
            if !self.fixed[l] {
                e += 0.5 * self.mass_kg * (self.vx[l] * self.vx[l] + self.vy[l] * self.vy[l])
                    + 0.5 * self.inertia_kg_m2 * self.w_rad_s[l] * self.w_rad_s[l];
            }
        }
        e
    }

    /// The kinetic energy at the mean of `before`'s rates and the current
    /// ones (see `Sim::kinetic_mid_j`).
    pub fn kinetic_mid_j(&self, vx: &[f64], vy: &[f64], w: &[f64]) -> f64 {
        let mut e = 0.0;
        for l in 0..self.links() {
            if !self.fixed[l] {
                let a = 0.5 * (self.vx[l] + vx[l]);
                let b = 0.5 * (self.vy[l] + vy[l]);
                let c = 0.5 * (self.w_rad_s[l] + w[l]);
                e += 0.5 * self.mass_kg * (a * a + b * b) + 0.5 * self.inertia_kg_m2 * c * c;
            }
        }
        e
    }

    /// Backward Euler on the bushing dampers for the pins `first..last`
    /// (pin i joins P⁺ of link `prev(i)` and P⁻ of link i), after the
    /// explicit kick. With g = Δt·c_tx the impulse of bushing i is g·ḋᵢ',
    /// and the new relative velocities solve
    /// ḋᵢ' + g(A⁻⁻ᵢ + A⁺⁺ₚᵣₑᵥ)ḋᵢ' − g·A⁻⁺ᵢ·ḋᵢ₊₁' − g·A⁺⁻ₚᵣₑᵥ·ḋᵢ₋₁' = ḋᵢ*,
    /// A = J M⁻¹ Jᵀ of the link ends: I/m ± (p/2)²/I·e⊥e⊥ᵀ.
    pub(super) fn implicit_dampers(&mut self, closed: bool, first: usize, last: usize, g: f64) {
        let nl = self.links();
        let nb = last - first;
        if nb == 0 {
            return;
        }
        let h2 = self.half_pitch_m * self.half_pitch_m;
        let mut solver = self
            .solver
            .take()
            .unwrap_or_else(|| BushingSolve::new(nb, nl));
        // Per-link blocks: same end (A⁺⁺ = A⁻⁻) and across the link (A⁻⁺).
        for l in 0..nl {
            let (im, ii) = self.inv_mass(l);
            let (px, py) = (-self.sin[l], self.cos[l]);
            let k = ii * h2;
            let rot = [k * px * px, k * px * py, k * px * py, k * py * py];
            solver.same[l] = [im + rot[0], rot[1], rot[2], im + rot[3]];
            solver.cross[l] = [im - rot[0], -rot[1], -rot[2], im - rot[3]];
        }
        for k in 0..nb {
            let i = first + k;
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let (same_p, cross_p) = (solver.same[link_before], solver.cross[link_before]);
            let (same_n, cross_n) = (solver.same[i], solver.cross[i]);
            solver.d[k] = [
                1.0 + g * (same_p[0] + same_n[0]),
                g * (same_p[1] + same_n[1]),
                g * (same_p[2] + same_n[2]),
                1.0 + g * (same_p[3] + same_n[3]),
            ];
            let has_next = closed || k + 1 < nb;
            let has_prev = closed || k > 0;
            solver.u[k] = if has_next {
                cross_n.map(|v| -g * v)
            } else {
                [0.0; 4]
            };
            solver.l[k] = if has_prev {
                cross_p.map(|v| -g * v)
            } else {
                [0.0; 4]
            };
            let (_, vp) = self.end(link_before, 1.0);
            let (_, vn) = self.end(i, -1.0);
            solver.rhs[k] = [vn[0] - vp[0], vn[1] - vp[1]];
        }
        solver.solve(closed && nb == nl);
        let h = self.half_pitch_m;
        for k in 0..nb {
            let i = first + k;
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let j = [g * solver.rhs[k][0], g * solver.rhs[k][1]];
            // +j at P⁺ of the previous link, −j at P⁻ of this one; both
            // torques are (p/2)·e × j.
            for (l, s) in [(link_before, 1.0), (i, -1.0)] {
                let (im, ii) = self.inv_mass(l);
                self.vx[l] += s * j[0] * im;
                self.vy[l] += s * j[1] * im;
                self.w_rad_s[l] += ii * h * (self.cos[l] * j[1] - self.sin[l] * j[0]);
            }
        }
        self.solver = Some(solver);
    }
}

/// Scratch of the block solve, allocated once per run.
#[derive(Clone, Debug)]
pub(super) struct BushingSolve {
    d: Vec<M2>,
    u: Vec<M2>,
    l: Vec<M2>,
    /// The right-hand side in, the solution out.
    rhs: Vec<[f64; 2]>,
    z: Vec<M2>,
    cp: Vec<M2>,
    /// Per link: J M⁻¹ Jᵀ at one end, and across the link.
    same: Vec<M2>,
    cross: Vec<M2>,
}

impl BushingSolve {
    fn new(nb: usize, nl: usize) -> BushingSolve {
        BushingSolve {
            same: vec![[0.0; 4]; nl],
            cross: vec![[0.0; 4]; nl],
            d: vec![[0.0; 4]; nb],
            u: vec![[0.0; 4]; nb],
            l: vec![[0.0; 4]; nb],
            rhs: vec![[0.0; 2]; nb],
            z: vec![[0.0; 4]; nb],
            cp: vec![[0.0; 4]; nb],
        }
    }

    /// Block Thomas; for a loop, Woodbury on the two corner blocks: with
    /// Γ = −D₀, A = A' + U·Vᵀ where U = (Γ, 0…, U_{N−1}) and
    /// Vᵀ = (I, 0…, Γ⁻¹L₀), so x = y − Z(I + VᵀZ)⁻¹Vᵀy with A'y = b, A'Z = U.
    fn solve(&mut self, cyclic: bool) {
        let nb = self.d.len();
        let mut gamma_inv_l0 = [0.0; 4];
        if cyclic {
            let gamma = self.d[0].map(|v| -v);
            gamma_inv_l0 = m2_mul(&m2_inv(&gamma), &self.l[0]);
            let corner = m2_mul(&self.u[nb - 1], &gamma_inv_l0);
            self.d[nb - 1] = m2_sub(&self.d[nb - 1], &corner);
            self.d[0] = m2_sub(&self.d[0], &gamma);
            self.z.fill([0.0; 4]);
            self.z[0] = gamma;
            self.z[nb - 1] = self.u[nb - 1];
        }
        // Forward: D'ᵢ = Dᵢ − Lᵢ C'ᵢ₋₁, C'ᵢ = D'ᵢ⁻¹Uᵢ.
        let inv = m2_inv(&self.d[0]);
        self.cp[0] = m2_mul(&inv, &self.u[0]);
        self.rhs[0] = m2_vec(&inv, self.rhs[0]);
        if cyclic {
            self.z[0] = m2_mul(&inv, &self.z[0]);
        }
        for i in 1..nb {
            let s = m2_sub(&self.d[i], &m2_mul(&self.l[i], &self.cp[i - 1]));
            let inv = m2_inv(&s);
            self.cp[i] = m2_mul(&inv, &self.u[i]);
            let lb = m2_vec(&self.l[i], self.rhs[i - 1]);
            self.rhs[i] = m2_vec(&inv, [self.rhs[i][0] - lb[0], self.rhs[i][1] - lb[1]]);
            if cyclic {
                let lz = m2_mul(&self.l[i], &self.z[i - 1]);
                self.z[i] = m2_mul(&inv, &m2_sub(&self.z[i], &lz));
            }
        }
        for i in (0..nb - 1).rev() {
            let cx = m2_vec(&self.cp[i], self.rhs[i + 1]);
            self.rhs[i] = [self.rhs[i][0] - cx[0], self.rhs[i][1] - cx[1]];
            if cyclic {
                let cz = m2_mul(&self.cp[i], &self.z[i + 1]);
                self.z[i] = m2_sub(&self.z[i], &cz);
            }
        }
        if cyclic {
            let vy_last = m2_vec(&gamma_inv_l0, self.rhs[nb - 1]);
            let vy = [self.rhs[0][0] + vy_last[0], self.rhs[0][1] + vy_last[1]];
            let vz_last = m2_mul(&gamma_inv_l0, &self.z[nb - 1]);
            let vz = [
                1.0 + self.z[0][0] + vz_last[0],
                self.z[0][1] + vz_last[1],
                self.z[0][2] + vz_last[2],
                1.0 + self.z[0][3] + vz_last[3],
            ];
            let k = m2_vec(&m2_inv(&vz), vy);
            for i in 0..nb {
                let zk = m2_vec(&self.z[i], k);
                self.rhs[i] = [self.rhs[i][0] - zk[0], self.rhs[i][1] - zk[1]];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A loop (or an open chain) of links on a circle with seeded
    /// pseudo-random rates, some links held.
    fn ring(closed: bool, n: usize, seed: u64) -> RigidLinks {
        let mut state = seed;
        let mut rnd = || {
            // SplitMix64: enough for test data, no dependency.
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let p = 15.875e-3;
        let radius = n as f64 * p / (2.0 * std::f64::consts::PI);
        let pins = if closed { n } else { n + 1 };
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..pins {
            let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64 * 0.9;
            x.push(radius * a.cos() + 1e-5 * rnd());
            y.push(radius * a.sin() + 1e-5 * rnd());
        }
        let vx: Vec<f64> = (0..pins).map(|_| rnd()).collect();
        let vy: Vec<f64> = (0..pins).map(|_| rnd()).collect();
        let mut r = RigidLinks::from_pins(closed, p, 15e-3, 1.1e-6, [&x, &y], [&vx, &vy]);
        for l in 0..r.links() {
            r.w_rad_s[l] += 50.0 * rnd();
            r.phi_rad[l] += 0.05 * rnd();
        }
        r.fixed[3] = true;
        r.orient();
        r
    }

    fn rates(r: &RigidLinks, closed: bool, first: usize, last: usize) -> Vec<[f64; 2]> {
        let nl = r.links();
        (first..last)
            .map(|i| {
                let link_before = if i == 0 { nl - 1 } else { i - 1 };
                let (_, vp) = r.end(link_before, 1.0);
                let (_, vn) = r.end(i, -1.0);
                let _ = closed;
                [vn[0] - vp[0], vn[1] - vp[1]]
            })
            .collect()
    }

    /// Backward Euler by definition: the new rates q' must satisfy
    /// q' = q* + M⁻¹·Σ Jᵀ(g·ḋ(q')), with ḋ(q') the bushings' relative
    /// velocities at q' itself. Checked link by link, independently of the
    /// block solve.
    #[test]
    fn the_bushing_solve_is_backward_euler_on_loops_and_open_chains() {
        for (closed, n) in [(true, 40), (true, 120), (false, 30)] {
            let mut r = ring(closed, n, 7 + n as u64);
            let (first, last) = if closed { (0, n) } else { (1, n) };
            let g = 3e-6 * 1e4;
            let before = (r.vx.clone(), r.vy.clone(), r.w_rad_s.clone());
            r.implicit_dampers(closed, first, last, g);
            let dd = rates(&r, closed, first, last);
            let nl = r.links();
            let h = r.half_pitch_m;
            let mut expect = before.clone();
            for (k, i) in (first..last).enumerate() {
                let link_before = if i == 0 { nl - 1 } else { i - 1 };
                let j = [g * dd[k][0], g * dd[k][1]];
                for (l, s) in [(link_before, 1.0), (i, -1.0)] {
                    let (im, ii) = r.inv_mass(l);
                    expect.0[l] += s * j[0] * im;
                    expect.1[l] += s * j[1] * im;
                    expect.2[l] += ii * h * (r.cos[l] * j[1] - r.sin[l] * j[0]);
                }
            }
            let mut worst: f64 = 0.0;
            for l in 0..nl {
                worst = worst
                    .max((expect.0[l] - r.vx[l]).abs())
                    .max((expect.1[l] - r.vy[l]).abs())
                    .max((expect.2[l] - r.w_rad_s[l]).abs() * h);
            }
            assert!(
                worst < 1e-11,
                "closed {closed}, {n} links: backward Euler residual {worst:e} m/s"
            );
            // The held link did not move, and the solve damped something.
            assert_eq!(r.vx[3], before.0[3]);
            assert!(
                r.vx.iter()
                    .zip(&before.0)
                    .any(|(a, b)| (a - b).abs() > 1e-3)
            );
        }
    }
}
