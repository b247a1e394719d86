//! The regularised steps the friction laws share, so that forces stay
//! continuous through a reversal of slip.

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
