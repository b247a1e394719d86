//! The second-order sections' recurrence, one lane or two side by side, and
//! the steady state it starts from: what the causal and the zero-phase
//! filter both run, in SciPy's operation order.

/// `scipy.signal.sosfilt_zi`: per-section state of the step response's
/// steady state, each section scaled by the DC gain of the ones before it.
pub(super) fn steady_state_into(sections: &[[f64; 6]], zi: &mut Vec<[f64; 2]>) {
    zi.clear();
    let mut scale = 1.0;
    for s in sections {
        let (b0, b1, b2, a0, a1, a2) = (s[0], s[1], s[2], s[3], s[4], s[5]);
        // lfilter_zi for a biquad: solve (I - companion(a)^T) zi = b[1:] - a[1:] b0.
        let r0 = b1 - a1 * b0;
        let r1 = b2 - a2 * b0;
        let z0 = (r0 + r1) / (a0 + a1 + a2);
        let z1 = r1 - a2 * z0;
        zi.push([scale * z0, scale * z1]);
        scale *= (b0 + b1 + b2) / (a0 + a1 + a2);
    }
}

/// One sample through the cascade, transposed direct form II with the same
/// operation order as SciPy's `_sosfilt`, so results agree to the last bits.
#[inline]
pub(super) fn step_sections(sections: &[[f64; 6]], state: &mut [[f64; 2]], x: f64) -> f64 {
    let mut x_cur = x;
    for (s, z) in sections.iter().zip(state.iter_mut()) {
        let y = s[0] * x_cur + z[0];
        z[0] = s[1] * x_cur - s[4] * y + z[1];
        z[1] = s[2] * x_cur - s[5] * y;
        x_cur = y;
    }
    x_cur
}

/// [`step_sections`] for two independent signals (lanes) at once: the same
/// operations in the same order for each lane.
#[inline]
pub(super) fn step_sections_pair(
    sections: &[[f64; 6]],
    state: &mut [[[f64; 2]; 2]],
    x: [f64; 2],
) -> [f64; 2] {
    let mut x_cur = x;
    for (s, z) in sections.iter().zip(state.iter_mut()) {
        let mut y = [0.0; 2];
        for l in 0..2 {
            y[l] = s[0] * x_cur[l] + z[l][0];
            z[l][0] = s[1] * x_cur[l] - s[4] * y[l] + z[l][1];
            z[l][1] = s[2] * x_cur[l] - s[5] * y[l];
        }
        x_cur = y;
    }
    x_cur
}

pub(super) fn load_scaled_pair(state: &mut [[[f64; 2]; 2]], zi: &[[f64; 2]], x: [f64; 2]) {
    for (z, zi) in state.iter_mut().zip(zi) {
        *z = [[zi[0] * x[0], zi[1] * x[0]], [zi[0] * x[1], zi[1] * x[1]]];
    }
}

pub(super) fn load_scaled(state: &mut [[f64; 2]], zi: &[[f64; 2]], x: f64) {
    for (z, zi) in state.iter_mut().zip(zi) {
        *z = [zi[0] * x, zi[1] * x];
    }
}
