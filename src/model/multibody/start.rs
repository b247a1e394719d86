//! The start state (docs/multibody.md §1): both wraps seated on their pitch
//! circles, the tight span straight and pre-stretched, the slack span an
//! exact chord arc (or straight and stretched if the chain is preloaded),
//! everything moving at the start speed.

use std::f64::consts::PI;

use super::error::MultibodyError;

/// Pins and velocities of the start state, with the sprocket angles.
pub struct Start {
    pub pos: Vec<[f64; 2]>,
    pub vel: Vec<[f64; 2]>,
    pub theta: [f64; 2],
    pub omega: [f64; 2],
}

#[allow(clippy::too_many_arguments)]
pub fn build(
    pitch: f64,
    links: usize,
    r1: f64,
    z1: u32,
    r2: f64,
    z2: u32,
    centre: f64,
    omega1: f64,
    stretch_tight: f64,
    stretch_slack: f64,
) -> Result<Start, MultibodyError> {
    let c1 = [0.0, 0.0];
    let c2 = [centre, 0.0];
    let beta = ((r2 - r1) / centre).asin();
    let a0 = PI / 2.0 + beta;
    let step1 = 2.0 * PI / f64::from(z1);
    let step2 = 2.0 * PI / f64::from(z2);
    let omega2 = omega1 * f64::from(z1) / f64::from(z2);
    let on = |c: [f64; 2], r: f64, a: f64| [c[0] + r * a.cos(), c[1] + r * a.sin()];
    // Sprocket 1: pin 0 at the upper tangent point, then CCW to the lower one.
    let mut wrap1 = Vec::new();
    let a_end1 = 3.0 * PI / 2.0 - beta;
    // Up to the first seat past the lower tangent point, so the slack span
    // leaves from a pin the other sprocket can see (its chord clears the disc).
    let mut k = 0;
    loop {
        let a = a0 + f64::from(k) * step1;
        wrap1.push(a);
        k += 1;
        if a > a_end1 {
            break;
        }
    }
    let p0 = on(c1, r1, a0);
    // Tight span: n_t links from sprocket 2 to pin 0, meeting sprocket 2's
    // pitch circle at the visible intersection nearest its tangent point.
    let pt = pitch + stretch_tight;
    let dist_c2 = ((p0[0] - c2[0]).powi(2) + (p0[1] - c2[1]).powi(2)).sqrt();
    let tangent_len = (dist_c2 * dist_c2 - r2 * r2).sqrt();
    let n_t = (tangent_len / pt).floor() as usize;
    let rho = n_t as f64 * pt;
    let x = circle_pair(p0, rho, c2, r2).ok_or_else(|| {
        MultibodyError::Geometry("the tight span does not reach the driven sprocket".into())
    })?;
    let ax = (x[1] - c2[1]).atan2(x[0] - c2[0]);
    // Sprocket 2 wrap: backwards from ax while above the lower tangent point.
    let a_start2 = -PI / 2.0 - beta;
    let mut wrap2 = Vec::new();
    let mut k = 0;
    loop {
        let a = ax - f64::from(k) * step2;
        wrap2.push(a);
        k += 1;
        if a < a_start2 {
            break;
        }
    }
    wrap2.reverse();
    let n1 = wrap1.len();
    let n2 = wrap2.len();
    let used = (n1 - 1) + (n2 - 1) + n_t;
    if used + 1 > links {
        return Err(MultibodyError::Geometry(format!(
            "{links} links cannot wrap both sprockets at this centre distance ({used} needed before the slack span)"
        )));
    }
    let n_s = links - used;
    let a = on(c1, r1, *wrap1.last().unwrap_or(&a0));
    let b = on(c2, r2, wrap2[0]);
    let chord = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let ps = pitch + stretch_slack;
    let mut pos = Vec::with_capacity(links);
    let mut vel = Vec::with_capacity(links);
    let v_chain = omega1 * r1;
    for &ang in &wrap1 {
        pos.push(on(c1, r1, ang));
        vel.push([-omega1 * r1 * ang.sin(), omega1 * r1 * ang.cos()]);
    }
    // Slack span pins strictly between a and b.
    let dir = [(b[0] - a[0]) / chord, (b[1] - a[1]) / chord];
    if (n_s as f64) * ps > chord {
        // Chord arc bulging outwards (downwards): n_s chords of length ps.
        let (mut lo, mut hi) = (1e-12, PI / n_s as f64 - 1e-12);
        let f = |g: f64| ps * (n_s as f64 * g).sin() / g.sin() - chord;
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > 0.0 { lo = mid } else { hi = mid }
        }
        let g = 0.5 * (lo + hi);
        let rad = ps / (2.0 * g.sin());
        let half = n_s as f64 * g;
        // Centre towards the drive's inside (left of a→b is up for the lower span).
        let inward = [-dir[1], dir[0]];
        let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        let h = rad * half.cos();
        let cc = [mid[0] + inward[0] * h, mid[1] + inward[1] * h];
        let a_ang = (a[1] - cc[1]).atan2(a[0] - cc[0]);
        // Travel from a to b goes through the bottom: angle increases.
        for k in 1..n_s {
            let ang = a_ang + 2.0 * g * k as f64;
            pos.push(on(cc, rad, ang));
            vel.push([-v_chain * ang.sin(), v_chain * ang.cos()]);
        }
    } else {
        let s = chord / n_s as f64;
        for k in 1..n_s {
            pos.push([a[0] + dir[0] * s * k as f64, a[1] + dir[1] * s * k as f64]);
            vel.push([dir[0] * v_chain, dir[1] * v_chain]);
        }
    }
    for &ang in &wrap2 {
        pos.push(on(c2, r2, ang));
        vel.push([-omega2 * r2 * ang.sin(), omega2 * r2 * ang.cos()]);
    }
    let dt = [(p0[0] - x[0]) / rho, (p0[1] - x[1]) / rho];
    for k in 1..n_t {
        pos.push([x[0] + dt[0] * pt * k as f64, x[1] + dt[1] * pt * k as f64]);
        vel.push([dt[0] * v_chain, dt[1] * v_chain]);
    }
    debug_assert_eq!(pos.len(), links);
    // Sprocket angles: gap 0 of sprocket 1 at pin 0, of sprocket 2 at x.
    Ok(Start {
        pos,
        vel,
        theta: [a0, ax],
        omega: [omega1, omega2],
    })
}

/// Intersection of circle (p, rho) with circle (c, r) with the larger y.
fn circle_pair(p: [f64; 2], rho: f64, c: [f64; 2], r: f64) -> Option<[f64; 2]> {
    let d = [c[0] - p[0], c[1] - p[1]];
    let dist = d[0].hypot(d[1]);
    if dist > rho + r || dist < (rho - r).abs() {
        return None;
    }
    let a = (rho * rho - r * r + dist * dist) / (2.0 * dist);
    let h = (rho * rho - a * a).max(0.0).sqrt();
    let m = [p[0] + a * d[0] / dist, p[1] + a * d[1] / dist];
    let q1 = [m[0] + h * d[1] / dist, m[1] - h * d[0] / dist];
    let q2 = [m[0] - h * d[1] / dist, m[1] + h * d[0] / dist];
    Some(if q1[1] > q2[1] { q1 } else { q2 })
}
