//! The IMEX step's implicit longitudinal dampers: the chain's scalar
//! tridiagonal system, cyclic for a loop, solved by Thomas with
//! Sherman–Morrison for the corner; only this model needs it, so it stays
//! here rather than in `math`.

/// Scratch for the implicit damper solve, allocated once per run.
#[derive(Clone, Debug)]
pub(super) struct Tridiag {
    sub: Vec<f64>,
    diag: Vec<f64>,
    sup: Vec<f64>,
    x: Vec<f64>,
    z: Vec<f64>,
    cp: Vec<f64>,
}

impl Tridiag {
    pub(super) fn new(n: usize) -> Tridiag {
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
    pub(super) fn solve(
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
