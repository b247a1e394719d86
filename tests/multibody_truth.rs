//! The multibody model stage by stage, each against independent truth
//! (docs/multibody.md §7 "physics checks"): lossless energy drift, longitudinal
//! and transverse wave speeds, static tight-span tension, polygonal speed
//! ripple, the energy ledger, Δt against Δt/2, and the refusals.

use std::f64::consts::PI;

mod support;

use chainrig::model::multibody::geometry::{ToothProfile, pitch_radius_m};
use chainrig::model::multibody::sim::{ContactLaw, Sim, Sprocket};
use chainrig::model::multibody::{Integrator, MultibodyError, MultibodyParams, run};

const P: f64 = 15.875e-3;
const DR: f64 = 0.400 * 0.0254;
const M: f64 = 15.03e-3;
const K: f64 = 136.8e6;

fn law(mu: f64) -> ContactLaw {
    ContactLaw {
        k_c: 1e8 * 1000f64.powf(2.2),
        h: 2.2,
        c_c: 1e3,
        d_m: 1e-4,
        mu,
        v_s: 0.1,
        roller_r: DR / 2.0,
        bush_mu_r: 0.0,
        eps_rad_s: 1.0,
        implicit_friction_mass: 0.0,
        dt_s: 0.0,
    }
}

fn sprocket(centre: [f64; 2], z: u32, enabled: bool) -> Sprocket {
    let prof = ToothProfile::new(P, DR, z, 62.8).unwrap();
    let mut s = Sprocket::new(centre, 1e-2, prof, DR / 2.0);
    s.enabled = enabled;
    s
}

/// An open, straight chain of `links` links along x, both ends fixed,
/// stretched to `tension_n`, with no sprocket in reach.
fn straight(links: usize, tension_n: f64, c_tx: f64) -> Sim {
    let pitch = P + tension_n / K;
    let pos: Vec<[f64; 2]> = (0..=links).map(|i| [i as f64 * pitch, 0.0]).collect();
    let vel = vec![[0.0, 0.0]; links + 1];
    let far = [1e3, 1e3];
    let mut s = Sim::new(
        false,
        P,
        M,
        K,
        c_tx,
        0.0,
        0.0,
        pos,
        vel,
        [sprocket(far, 16, false), sprocket([-1e3, 1e3], 16, false)],
        law(0.0),
    );
    s.fixed[0] = true;
    s.fixed[links] = true;
    s
}

/// Period of the middle pin's oscillation in `coord` (0 = x, 1 = y) from its
/// upward zero crossings of the displacement from `rest`.
fn period_of(sim: &mut Sim, coord: usize, rest: f64, dt: f64, steps: usize) -> f64 {
    let mid = sim.n / 2;
    let mut crossings = Vec::new();
    let mut prev = 0.0;
    for k in 0..steps {
        sim.step(dt, [0.0, 0.0], Integrator::Explicit);
        let u = if coord == 0 { sim.x[mid] } else { sim.y[mid] } - rest;
        if k > 0 && prev < 0.0 && u >= 0.0 {
            // Linear interpolation of the crossing time.
            crossings.push((k as f64 - u / (u - prev)) * dt);
        }
        prev = u;
    }
    assert!(crossings.len() >= 3, "only {} crossings", crossings.len());
    (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64
}

#[test]
fn longitudinal_and_transverse_wave_speeds() {
    let links = 100;
    let m_per_m = M / P;
    // Longitudinal: first mode u = A sin(πx/L) of a fixed–fixed chain.
    let mut sim = straight(links, 2000.0, 0.0);
    let pitch = sim.x[1];
    let length = links as f64 * pitch;
    let rest = sim.x[links / 2];
    for i in 1..links {
        sim.x[i] += 1e-5 * (PI * i as f64 / links as f64).sin();
    }
    let dt = 2e-6;
    let t = period_of(&mut sim, 0, rest, dt, 20_000);
    let c_long = 2.0 * length / t;
    let truth = (K * P / m_per_m).sqrt();
    eprintln!("longitudinal {c_long:.1} m/s vs {truth:.1}");
    assert!(
        (c_long - truth).abs() / truth < 0.005,
        "longitudinal {c_long:.1} m/s vs √(K p/m′) = {truth:.1}"
    );

    // Transverse: under tension T the first mode travels at √(T/m′).
    let tension = 2000.0;
    let mut sim = straight(links, tension, 0.0);
    for i in 1..links {
        sim.y[i] += 2e-4 * (PI * i as f64 / links as f64).sin();
    }
    let t = period_of(&mut sim, 1, 0.0, dt, 400_000);
    let c_trans = 2.0 * length / t;
    let truth = (tension / m_per_m).sqrt();
    eprintln!("transverse {c_trans:.3} m/s vs {truth:.3}");
    assert!(
        (c_trans - truth).abs() / truth < 0.005,
        "transverse {c_trans:.2} m/s vs √(T/m′) = {truth:.2}"
    );
}

#[test]
fn lossless_drive_keeps_its_energy() {
    // Symplectic Euler's energy error falls as Δt²: 1.1e-5 at 0.5 µs.
    let (worst, e0) =
        support::multibody::lossless_drift(&MultibodyParams::seed(), 0.25e-6, 200_000);
    eprintln!("lossless drift {worst:e}");
    assert!(
        worst < 1e-5,
        "energy drift {worst:e} of {e0:.1} J over 0.05 s"
    );
}

#[test]
fn static_tight_span_tension_is_torque_over_pitch_radius() {
    let torque = 240.0;
    let mean = support::multibody::static_tight_span_n(&MultibodyParams::seed(), torque);
    let truth = torque / pitch_radius_m(P, 16);
    eprintln!("static tight span {mean:.2} N vs T/R_p {truth:.2} N");
    assert!(
        (mean - truth).abs() / truth < 0.005,
        "tight span {mean:.1} N vs T/R_p = {truth:.1} N"
    );
}

#[test]
fn polygonal_speed_ripple_of_one_sprocket_pulling_a_straight_span() {
    let z = 16;
    let r_p = pitch_radius_m(P, z);
    let step = 2.0 * PI / f64::from(z);
    // A slack span along y = −r_p (pulled back by 200 N), half a turn of
    // wrap on the left, and the pulled span along y = r_p.
    let wrap = 8;
    let span = 30;
    let omega = 2.0 * PI; // 60 rpm: quasi-static
    let mut pos = Vec::new();
    let mut vel = Vec::new();
    for k in (1..=span).rev() {
        pos.push([k as f64 * P, -r_p]);
        vel.push([omega * r_p, 0.0]);
    }
    for j in (1..=wrap).rev() {
        let a = PI / 2.0 + j as f64 * step;
        pos.push([r_p * a.cos(), r_p * a.sin()]);
        vel.push([-omega * r_p * a.sin(), omega * r_p * a.cos()]);
    }
    for k in 0..=span {
        pos.push([k as f64 * P, r_p]);
        vel.push([-omega * r_p, 0.0]);
    }
    let mut s1 = sprocket([0.0, 0.0], z, true);
    s1.prescribed = true;
    s1.theta_rad = PI / 2.0;
    s1.omega_rad_s = omega;
    let s2 = sprocket([1e3, 1e3], z, false);
    let mut sim = Sim::new(false, P, M, K, 10e3, 0.0, 0.0, pos, vel, [s1, s2], law(0.0));
    sim.end_force = [2000.0, 0.0];
    sim.start_force = [200.0, 0.0];
    let last = sim.n - 1;
    let dt = 0.5e-6;
    let tooth_s = 1.0 / 16.0;
    let settle = (tooth_s / dt) as usize;
    let window = (tooth_s / dt) as usize;
    let bins = 64;
    let per_bin = window / bins;
    for _ in 0..settle {
        sim.step(dt, [0.0, 0.0], Integrator::Explicit);
    }
    let mut speeds = Vec::new();
    for _ in 0..bins {
        let x0 = sim.x[last];
        for _ in 0..per_bin {
            sim.step(dt, [0.0, 0.0], Integrator::Explicit);
        }
        // The span is drawn in: −x.
        speeds.push(-(sim.x[last] - x0) / (per_bin as f64 * dt));
    }
    let max = speeds.iter().cloned().fold(f64::MIN, f64::max);
    let min = speeds.iter().cloned().fold(f64::MAX, f64::min);
    let ripple = (max - min) / max;
    let truth = 1.0 - (PI / f64::from(z)).cos();
    eprintln!(
        "ripple {:.4} % vs 1 − cos(π/Z) = {:.4} %",
        ripple * 100.0,
        truth * 100.0
    );
    assert!(
        (ripple - truth).abs() / truth < 0.02,
        "ripple {:.4} % vs 1 − cos(π/Z) = {:.4} %",
        ripple * 100.0,
        truth * 100.0
    );
    let mean = speeds.iter().sum::<f64>() / bins as f64;
    let chain_speed = P * f64::from(z) * omega / (2.0 * PI);
    assert!(
        (mean - chain_speed).abs() / chain_speed < 0.005,
        "mean {mean:.5} vs p·Z·n {chain_speed:.5} m/s"
    );
}

fn short(mut p: MultibodyParams) -> MultibodyParams {
    p.steady.average_s = 0.3;
    p.steady.max_settle_s = 1.5;
    p
}

#[test]
fn the_energy_ledger_closes_and_an_open_one_is_an_error() {
    let p = short(MultibodyParams::seed());
    let r = run::run(&p, Integrator::Explicit, None).unwrap();
    // The ledger sums the four channels independently of η's integrals.
    eprintln!("ledger residual explicit {:e}", r.ledger_residual);
    assert!(
        r.ledger_residual.abs() < 1e-4,
        "explicit residual {:e}",
        r.ledger_residual
    );
    let from_powers = r.power_in_w - r.power_out_w;
    assert!(
        (from_powers - r.losses.total_w()).abs() / r.losses.total_w() < 0.05,
        "P_in − P_out = {from_powers:.0} W, Σ channels = {:.0} W",
        r.losses.total_w()
    );
    let r = run::run(&p, Integrator::Imex, None).unwrap();
    eprintln!("ledger residual IMEX {:e}", r.ledger_residual);
    assert!(
        r.ledger_residual.abs() < 5e-4,
        "IMEX residual {:e}",
        r.ledger_residual
    );
    let mut strict = p.clone();
    strict.ledger_tolerance = 1e-9;
    match run::run(&strict, Integrator::Imex, None) {
        Err(MultibodyError::LedgerOpen {
            residual,
            tolerance,
            ..
        }) => {
            assert!(residual.abs() > tolerance);
        }
        other => panic!("expected LedgerOpen, got {other:?}"),
    }
}

#[test]
fn halving_the_step_moves_efficiency_by_under_a_hundredth_of_a_point() {
    // The explicit (symplectic) build at its derived step and at half of it,
    // averaged over the same whole periods (steady state declared at the
    // first check after 0.8 s): otherwise the detector may pick windows a
    // period apart and the slack span's ±0.03-point wander swamps Δt.
    let mut p = MultibodyParams::seed();
    p.steady.min_settle_s = 0.8;
    p.steady.tolerance_points = 100.0;
    let limit = run::choose_step(&p, Integrator::Explicit).unwrap();
    p.dt_s = Some(limit.dt_s);
    let a = run::run(&p, Integrator::Explicit, None).unwrap();
    p.dt_s = Some(limit.dt_s / 2.0);
    let b = run::run(&p, Integrator::Explicit, None).unwrap();
    let d = (a.efficiency - b.efficiency) * 100.0;
    eprintln!(
        "Δt {:.3e} s: {:.4} %, Δt/2: {:.4} %",
        limit.dt_s,
        a.efficiency * 100.0,
        b.efficiency * 100.0
    );
    assert!(d.abs() < 0.01, "Δt vs Δt/2 differ by {d:.4} points");
}

#[test]
fn unstable_and_invalid_settings_are_refused_with_the_parameter_named() {
    let mut p = MultibodyParams::seed();
    p.dt_s = Some(0.8e-6);
    let e = run::run(&p, Integrator::Explicit, None).unwrap_err();
    assert_eq!(
        e,
        MultibodyError::Unstable {
            dt_s: 0.8e-6,
            parameter: "c_tx_ns_per_m",
            limit_s: 2.0 * M / (4.0 * 10e3)
        }
    );
    assert!(
        e.to_string()
            .contains("c_tx_ns_per_m limits the step to below 0.0000007515 s"),
        "{e}"
    );
    let mut p = MultibodyParams::seed();
    p.links = 121;
    let e = run::run(&p, Integrator::Explicit, None).unwrap_err();
    assert!(e.to_string().contains("links = 121"), "{e}");
    let mut p = MultibodyParams::seed();
    p.alpha_deg[0] = 50.0;
    let e = run::run(&p, Integrator::Explicit, None).unwrap_err();
    assert!(e.to_string().contains("alpha_deg = 50"), "{e}");
    let mut p = MultibodyParams::seed();
    p.centre_distance_m = 0.1;
    let e = run::run(&p, Integrator::Explicit, None).unwrap_err();
    assert!(e.to_string().contains("centre_distance_m = 0.1"), "{e}");
    let mut p = MultibodyParams::seed();
    p.k_tx_n_per_m = -1.0;
    let e = run::run(&p, Integrator::Explicit, None).unwrap_err();
    assert!(e.to_string().contains("k_tx_n_per_m = -1"), "{e}");
}

#[test]
fn imex_runs_the_4267_n_preload_row_at_its_own_derived_step() {
    // Table 5's highest preload (C = 729.6 mm, 4263 N here). IMEX's step is
    // bound by the contact at the largest steady link force, the tight
    // span's T/R_p + 2 × preload + m′v² (the preload adds to both spans'
    // share), with k_eff = h·k_c^(1/h)·F^((h−1)/h) beside the link's 4K.
    let mut p = short(MultibodyParams::seed());
    p.centre_distance_m = 729.6e-3;
    let preload =
        chainrig::model::multibody::geometry::mounting(P, 16, 40, 120, 729.6e-3, K).preload_n;
    assert!(
        (preload - 4267.0).abs() / 4267.0 < 0.01,
        "preload {preload}"
    );
    let r1 = pitch_radius_m(P, 16);
    let v = 6000.0 * PI / 30.0 * r1;
    let f = 240.0 / r1 + 2.0 * preload + M / P * v * v;
    let k_c = 1e8 * 1000f64.powf(2.2);
    let k_eff = 2.2 * k_c.powf(1.0 / 2.2) * f.powf(1.2 / 2.2);
    let by_hand = 2.0 / ((k_eff + 4.0 * K) / M).sqrt();
    let limit = run::choose_step(&p, Integrator::Imex).unwrap();
    assert_eq!(limit.bound_by, "k_c_si");
    assert!(
        (limit.limit_s - by_hand).abs() / by_hand < 1e-9,
        "limit {:e} vs by hand {by_hand:e} s",
        limit.limit_s
    );
    // A given step over the limit is refused, naming k_c_si and the limit.
    let mut over = p.clone();
    over.dt_s = Some(1.01 * by_hand);
    match run::run(&over, Integrator::Imex, None) {
        Err(MultibodyError::Unstable {
            parameter, limit_s, ..
        }) => {
            assert_eq!(parameter, "k_c_si");
            assert_eq!(limit_s, limit.limit_s);
        }
        other => panic!("expected Unstable, got {other:?}"),
    }
    // At its own step IMEX settles, closes its ledger and reads what the
    // explicit build reads (c_tx-bound, 0.27 µs here) within IMEX's
    // first-order offset: +0.07 points on Table 6 "Normal" at 4 µs, plus
    // the slack span's ±0.03-point wander.
    let imex = run::run(&p, Integrator::Imex, None).unwrap();
    let explicit = run::run(&p, Integrator::Explicit, None).unwrap();
    let d = (imex.efficiency - explicit.efficiency) * 100.0;
    eprintln!(
        "4267 N row: IMEX {:.4} % at {:.3e} s, explicit {:.4} % at {:.3e} s, Δ {d:+.4} points; ledger {:.1e} / {:.1e}",
        imex.efficiency * 100.0,
        imex.dt_s,
        explicit.efficiency * 100.0,
        explicit.dt_s,
        imex.ledger_residual,
        explicit.ledger_residual
    );
    assert_eq!(imex.dt_s, limit.dt_s);
    assert!(d.abs() <= 0.1, "IMEX vs explicit {d:+.4} points");
}
