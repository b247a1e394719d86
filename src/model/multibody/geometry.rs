//! Sprocket and drive geometry (seed 001 eqs. 1–2, ANSI B29.1): the
//! two-arc tooth profile, chain length against centre distance, and the
//! slack span's clearance or the chain's preload. SI units throughout.

use std::f64::consts::PI;

use super::error::MultibodyError;

/// One inch in metres: ANSI B29.1 states its constants in inches.
const INCH_M: f64 = 0.0254;

/// ANSI B29.1 seating-curve radius R = 0.5025·D_r + 0.0015 in.
pub fn seat_radius_m(roller_diameter_m: f64) -> f64 {
    0.5025 * roller_diameter_m + 0.0015 * INCH_M
}

/// Pitch radius p / (2 sin(π/Z)).
pub fn pitch_radius_m(pitch_m: f64, teeth: u32) -> f64 {
    pitch_m / (2.0 * (PI / f64::from(teeth)).sin())
}

/// Outside radius OD/2 = p(0.6 + cot(π/Z))/2 (ANSI B29.1).
pub fn outside_radius_m(pitch_m: f64, teeth: u32) -> f64 {
    0.5 * pitch_m * (0.6 + 1.0 / (PI / f64::from(teeth)).tan())
}

/// ANSI topping-curve radius F = D_r[0.8 cos(18° − 56°/N) + 1.4 cos(17° − 64°/N) − 1.3025] − 0.0015 in.
pub fn topping_radius_m(roller_diameter_m: f64, teeth: u32) -> f64 {
    let n = f64::from(teeth);
    let c = |deg: f64| deg.to_radians().cos();
    roller_diameter_m * (0.8 * c(18.0 - 56.0 / n) + 1.4 * c(17.0 - 64.0 / n) - 1.3025)
        - 0.0015 * INCH_M
}

/// The approximated two-arc profile of one tooth gap, in the gap-local
/// frame: origin at the seat centre on the pitch circle, Y radially
/// outwards, X along the pitch circle (the profile is mirrored in X).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToothProfile {
    /// Teeth on the sprocket.
    pub teeth: u32,
    /// Pitch-circle radius, m.
    pub pitch_radius_m: f64,
    /// Outside (tip) circle radius, m.
    pub outside_radius_m: f64,
    /// Seating-curve radius R.
    pub seat_radius_m: f64,
    /// Tooth-side angle α.
    pub alpha_rad: f64,
    /// Where the seat arc ends, P_j = R(sin α, −cos α).
    pub p_j: [f64; 2],
    /// Flank (working) arc radius RT and centre C.
    pub flank_radius_m: f64,
    /// Centre of the flank arc (x, y) in the gap-local frame, m.
    pub flank_centre: [f64; 2],
    /// The top point, where the flank meets the outside circle.
    pub top: [f64; 2],
}

impl ToothProfile {
    /// Builds the profile for `teeth` at tooth-side angle `alpha_deg`
    /// (seed eqs. 1–2): the flank arc is centred on the ray through P_j and
    /// passes through the ANSI top point.
    pub fn new(
        pitch_m: f64,
        roller_diameter_m: f64,
        teeth: u32,
        alpha_deg: f64,
    ) -> Result<ToothProfile, MultibodyError> {
        if teeth < 6 {
            return Err(MultibodyError::Parameter {
                name: "teeth",
                value: f64::from(teeth),
                expected: "at least 6 teeth".into(),
            });
        }
        let r_p = pitch_radius_m(pitch_m, teeth);
        let r_o = outside_radius_m(pitch_m, teeth);
        let seat = seat_radius_m(roller_diameter_m);
        let f = topping_radius_m(roller_diameter_m, teeth);
        let half = PI / f64::from(teeth);
        // Topping-curve centre: on the chord to the next seat, 1.4·D_r out.
        let b = [
            1.4 * roller_diameter_m * half.cos(),
            -1.4 * roller_diameter_m * half.sin(),
        ];
        // Outside circle: centre (0, −r_p) in this frame.
        let top = circle_intersection([0.0, -r_p], r_o, b, f).ok_or_else(|| {
            MultibodyError::Geometry(format!(
                "Z{teeth}: the ANSI topping curve (F = {:.3} mm) does not reach the outside circle",
                f * 1e3
            ))
        })?;
        let alpha = alpha_deg.to_radians();
        if !(alpha_deg > 0.0 && alpha_deg < 90.0) {
            return Err(MultibodyError::Parameter {
                name: "alpha_deg",
                value: alpha_deg,
                expected: "a tooth-side angle in (0, 90) degrees".into(),
            });
        }
        let u = [alpha.sin(), -alpha.cos()];
        let p_j = [seat * u[0], seat * u[1]];
        let ut = u[0] * top[0] + u[1] * top[1];
        let tt = top[0] * top[0] + top[1] * top[1];
        // |s·u − T| = s − R  ⇒  s = (|T|² − R²) / (2(u·T − R)), s = R + RT.
        let denom = 2.0 * (ut - seat);
        let s = (tt - seat * seat) / denom;
        let rt = s - seat;
        if !(denom > 0.0 && rt.is_finite() && rt > 0.0) {
            return Err(MultibodyError::Parameter {
                name: "alpha_deg",
                value: alpha_deg,
                expected: format!(
                    "an angle whose flank arc is convex for Z{teeth} (the profile turns straight, then concave)"
                ),
            });
        }
        Ok(ToothProfile {
            teeth,
            pitch_radius_m: r_p,
            outside_radius_m: r_o,
            seat_radius_m: seat,
            alpha_rad: alpha,
            p_j,
            flank_radius_m: rt,
            flank_centre: [s * u[0], s * u[1]],
            top,
        })
    }
}

/// The intersection of two circles with the smaller X (the flank side
/// facing the gap at the origin).
fn circle_intersection(c0: [f64; 2], r0: f64, c1: [f64; 2], r1: f64) -> Option<[f64; 2]> {
    let d = [c1[0] - c0[0], c1[1] - c0[1]];
    let dist = d[0].hypot(d[1]);
    if dist > r0 + r1 || dist < (r0 - r1).abs() || dist == 0.0 {
        return None;
    }
    let a = (r0 * r0 - r1 * r1 + dist * dist) / (2.0 * dist);
    let h = (r0 * r0 - a * a).max(0.0).sqrt();
    let m = [c0[0] + a * d[0] / dist, c0[1] + a * d[1] / dist];
    let p1 = [m[0] + h * d[1] / dist, m[1] - h * d[0] / dist];
    let p2 = [m[0] - h * d[1] / dist, m[1] + h * d[0] / dist];
    Some(if p1[0] < p2[0] { p1 } else { p2 })
}

/// Chain length in pitches for a centre distance (ANSI B29.1):
/// L = 2C/p + (Z1+Z2)/2 + (Z2−Z1)²/(4π²·C/p).
pub fn chain_length_pitches(pitch_m: f64, z1: u32, z2: u32, centre_m: f64) -> f64 {
    let c = centre_m / pitch_m;
    let dz = f64::from(z2) - f64::from(z1);
    2.0 * c + f64::from(z1 + z2) / 2.0 + dz * dz / (4.0 * PI * PI * c)
}

/// The centre distance at which `links` links are exactly taut.
pub fn zero_slack_centre_m(pitch_m: f64, z1: u32, z2: u32, links: u32) -> f64 {
    centre_for_length(pitch_m, z1, z2, f64::from(links))
}

fn centre_for_length(pitch_m: f64, z1: u32, z2: u32, length_pitches: f64) -> f64 {
    // 2c² − (L − Σ/2)c + Δ²/4π² = 0, the larger root.
    let b = length_pitches - f64::from(z1 + z2) / 2.0;
    let dz = f64::from(z2) - f64::from(z1);
    let k = dz * dz / (4.0 * PI * PI);
    pitch_m * (b + (b * b - 8.0 * k).sqrt()) / 4.0
}

/// Free span length between the pitch circles' tangent points.
pub fn span_length_m(pitch_m: f64, z1: u32, z2: u32, centre_m: f64) -> f64 {
    let dr = pitch_radius_m(pitch_m, z2) - pitch_radius_m(pitch_m, z1);
    (centre_m * centre_m - dr * dr).sqrt()
}

/// How the chain is mounted at a centre distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    /// Chain length minus the taut length (m): > 0 slack, < 0 stretched.
    pub excess_length_m: f64,
    /// Total transverse play of the slack span's middle (m), 0 when preloaded.
    pub clearance_m: f64,
    /// Static tension from stretching the chain onto the sprockets (N).
    pub preload_n: f64,
}

/// Slack span clearance and preload for `links` at `centre_m`. The
/// clearance is the middle's travel between the span pushed fully up and
/// fully down (two straight halves each way): 2·√(D·ΔL/2) = √(2·D·ΔL).
/// The preload stretches all `links` in series: K_tx/N·(−ΔL).
pub fn mounting(
    pitch_m: f64,
    z1: u32,
    z2: u32,
    links: u32,
    centre_m: f64,
    k_tx_n_per_m: f64,
) -> Mounting {
    let taut = chain_length_pitches(pitch_m, z1, z2, centre_m);
    let excess = (f64::from(links) - taut) * pitch_m;
    if excess >= 0.0 {
        let d = span_length_m(pitch_m, z1, z2, centre_m);
        Mounting {
            excess_length_m: excess,
            clearance_m: (2.0 * d * excess).sqrt(),
            preload_n: 0.0,
        }
    } else {
        Mounting {
            excess_length_m: excess,
            clearance_m: 0.0,
            preload_n: k_tx_n_per_m / f64::from(links) * (-excess),
        }
    }
}

/// The centre distance that gives `links` a slack-span clearance of
/// `clearance_m` (inverse of [`mounting`]).
pub fn centre_for_clearance_m(pitch_m: f64, z1: u32, z2: u32, links: u32, clearance_m: f64) -> f64 {
    // Fixed point: ΔL = clearance²/(2D) with D from the current centre.
    let mut c = zero_slack_centre_m(pitch_m, z1, z2, links);
    for _ in 0..50 {
        let d = span_length_m(pitch_m, z1, z2, c);
        let excess = clearance_m * clearance_m / (2.0 * d);
        c = centre_for_length(pitch_m, z1, z2, f64::from(links) - excess / pitch_m);
    }
    c
}

/// Links that repeat the drive's configuration: LCM(Z1, Z2, 2).
pub fn period_links(z1: u32, z2: u32) -> u64 {
    fn gcd(a: u64, b: u64) -> u64 {
        if b == 0 { a } else { gcd(b, a % b) }
    }
    let lcm = |a: u64, b: u64| a / gcd(a, b) * b;
    lcm(lcm(u64::from(z1), u64::from(z2)), 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: f64 = 15.875e-3;
    const DR: f64 = 0.400 * INCH_M;

    #[test]
    fn seat_radius_of_the_520_chain_is_table_2s() {
        assert!((seat_radius_m(DR) * 1e3 - 5.1435).abs() < 1e-9);
        assert!((pitch_radius_m(P, 16) * 1e3 - 40.686).abs() < 1e-3);
        assert!((pitch_radius_m(P, 40) * 1e3 - 101.167).abs() < 1e-3);
    }

    #[test]
    fn profiles_reproduce_tables_2_and_3_within_the_pass_band() {
        // (Z, α, RT of the seed)
        let rows = [
            (16, 62.80, 43.27),
            (40, 65.19, 102.27),
            (16, 61.8, 57.78),
            (16, 63.8, 34.30),
            (16, 64.8, 28.22),
            (40, 64.19, 213.06),
            (40, 66.19, 66.42),
            (40, 67.19, 48.70),
        ];
        for (z, a, rt) in rows {
            let prof = ToothProfile::new(P, DR, z, a).unwrap();
            let got = prof.flank_radius_m * 1e3;
            let rel = (got - rt).abs() / rt;
            // Tables 2–3 pass band: ±1 % for Table 2, within 2 % for Table 3.
            let band = if (a - 62.80f64).abs() < 1e-9 || (a - 65.19f64).abs() < 1e-9 {
                0.01
            } else {
                0.02
            };
            assert!(
                rel < band,
                "Z{z} α {a}: RT {got:.2} mm vs seed {rt} ({:.2} %)",
                rel * 100.0
            );
        }
    }

    #[test]
    fn tables_4_and_5_geometry() {
        let k = 136.8e6;
        // Table 4: constant 20 mm clearance.
        for (links, c_seed) in [(122, 743.5), (124, 759.5)] {
            let c = centre_for_clearance_m(P, 16, 40, links, 0.020) * 1e3;
            assert!(
                (c - c_seed).abs() / c_seed < 0.01 && (c - c_seed).abs() < 0.2,
                "{links} links: C {c:.2} mm vs {c_seed}"
            );
        }
        // Table 5: 120 links.
        for (c, clearance) in [(725.6, 78.3), (726.6, 57.0), (727.6, 18.8)] {
            let m = mounting(P, 16, 40, 120, c * 1e-3, k);
            let got = m.clearance_m * 1e3;
            assert!(
                (got - clearance).abs() < 0.2 + 0.01 * clearance,
                "C {c}: clearance {got:.2} vs {clearance}"
            );
            assert_eq!(m.preload_n, 0.0);
        }
        for (c, preload) in [(728.0, 631.0), (728.6, 1994.0), (729.6, 4267.0)] {
            let m = mounting(P, 16, 40, 120, c * 1e-3, k);
            assert!(
                (m.preload_n - preload).abs() / preload < 0.01,
                "C {c}: preload {:.0} vs {preload}",
                m.preload_n
            );
        }
        let zero = zero_slack_centre_m(P, 16, 40, 120) * 1e3;
        assert!((zero - 727.72).abs() < 0.01, "{zero}");
        assert_eq!(period_links(16, 40), 80);
    }
}
