//! The design step's own complex numbers, rounding as numpy's do.

use std::ops::{Add, Div, Mul, Sub};

/// Minimal complex number for the design step; arithmetic follows numpy's
/// (including Smith's division) so designs round like SciPy's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Complex {
    pub(super) re: f64,
    pub(super) im: f64,
}

impl Complex {
    pub(super) const fn new(re: f64, im: f64) -> Complex {
        Complex { re, im }
    }

    pub(super) const fn real(re: f64) -> Complex {
        Complex { re, im: 0.0 }
    }

    pub(super) fn conj(self) -> Complex {
        Complex::new(self.re, -self.im)
    }

    pub(super) fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }

    /// Exact test, like `np.isreal`: after `cplxreal` real values carry an
    /// imaginary part of exactly 0.
    pub(super) fn is_real(&self) -> bool {
        self.im == 0.0
    }
}

impl Add for Complex {
    type Output = Complex;
    fn add(self, o: Complex) -> Complex {
        Complex::new(self.re + o.re, self.im + o.im)
    }
}

impl Sub for Complex {
    type Output = Complex;
    fn sub(self, o: Complex) -> Complex {
        Complex::new(self.re - o.re, self.im - o.im)
    }
}

impl Mul for Complex {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        Complex::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}

impl Mul<f64> for Complex {
    type Output = Complex;
    fn mul(self, k: f64) -> Complex {
        Complex::new(self.re * k, self.im * k)
    }
}

impl Div for Complex {
    type Output = Complex;
    // Smith's algorithm avoids overflow in |o|² and is what numpy uses.
    fn div(self, o: Complex) -> Complex {
        if o.re.abs() >= o.im.abs() {
            let rat = o.im / o.re;
            let scl = 1.0 / (o.re + o.im * rat);
            Complex::new(
                (self.re + self.im * rat) * scl,
                (self.im - self.re * rat) * scl,
            )
        } else {
            let rat = o.re / o.im;
            let scl = 1.0 / (o.im + o.re * rat);
            Complex::new(
                (self.re * rat + self.im) * scl,
                (self.im * rat - self.re) * scl,
            )
        }
    }
}
