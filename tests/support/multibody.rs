//! The multibody model's stage checks that both link models share: the
//! energy drift of a lossless drive and the static tight-span tension.

use chainrig::model::multibody::{Integrator, MultibodyParams, run};

/// The worst relative energy drift, and the start energy, of `p`'s drive
/// run lossless (no damping, no friction) for `steps` explicit steps of
/// `dt_s` with no torque applied.
pub fn lossless_drift(p: &MultibodyParams, dt_s: f64, steps: usize) -> (f64, f64) {
    let mut p = p.clone();
    p.c_tx_ns_per_m = 0.0;
    p.c_rz_nms_per_rad = 0.0;
    p.c_c_ns_per_m = 0.0;
    p.mu = 0.0;
    let mut sim = run::build(&p).unwrap();
    let mut e0 = None;
    let mut worst: f64 = 0.0;
    for k in 0..steps {
        let before = sim.snapshot();
        sim.step(dt_s, [0.0, 0.0], Integrator::Explicit);
        if k % 100 == 0 {
            let e = sim.kinetic_mid_j(&before) + sim.potential_j;
            let e0 = *e0.get_or_insert(e);
            worst = worst.max((e - e0).abs() / e0);
        }
    }
    (worst, e0.unwrap())
}

/// The mean tension of the middle half of the upper span while `torque_nm`
/// holds the drive against a held output sprocket, frictionless, after
/// 0.05 s of settling (0.5 µs explicit steps).
pub fn static_tight_span_n(p: &MultibodyParams, torque_nm: f64) -> f64 {
    let mut p = p.clone();
    p.mu = 0.0;
    p.start_rpm = 1e-6;
    p.start_tension_n =
        torque_nm / chainrig::model::multibody::geometry::pitch_radius_m(p.pitch_m, p.teeth[0]);
    let mut sim = run::build(&p).unwrap();
    sim.sprockets[1].prescribed = true;
    sim.sprockets[1].omega_rad_s = 0.0;
    let dt = 0.5e-6;
    let n = sim.n;
    let (mut sum, mut count) = (0.0, 0u64);
    for k in 0..200_000 {
        sim.step(dt, [torque_nm, 0.0], Integrator::Explicit);
        if k >= 100_000 && k % 10 == 0 {
            for l in 0..n {
                let b = (l + 1) % n;
                let mx = 0.5 * (sim.x[l] + sim.x[b]);
                let my = 0.5 * (sim.y[l] + sim.y[b]);
                if my > 0.0 && mx > 0.25 * p.centre_distance_m && mx < 0.75 * p.centre_distance_m {
                    sum += sim.tension[l];
                    count += 1;
                }
            }
        }
    }
    sum / count as f64
}
