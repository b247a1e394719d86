//! Multibody speed (docs/multibody.md §5, issue 11): seconds per seed-001
//! operating point (1.5 s simulated) on one core, for the straightforward
//! explicit build (symplectic Euler at its c_tx-bound step) and for IMEX
//! (implicit link dampers and friction, step set by the contact); then a
//! grid's throughput on two cores against one. Figures are ratios within
//! this one run, so a loaded machine shifts both sides alike.
//!
//! The rigid-link variant (docs/multibody.md §1) is timed the same way, IMEX at
//! its own derived step, as a ratio to the same explicit point-mass build.
//!
//! `cargo bench --bench multibody` (targets: IMEX ≤ 5 s a point, i.e. a
//! ratio ≥ 3.6 against ~18 s explicit; two-core speed-up ≥ 1.8).

use std::time::Instant;

use rayon::prelude::*;

use chainrig::model::multibody::{Integrator, LinkModel, Load, MultibodyParams, choose_step, run};

/// Steps one seed point for `sim_s` simulated seconds; returns wall seconds.
fn point_seconds(p: &MultibodyParams, integrator: Integrator, sim_s: f64) -> f64 {
    let dt = choose_step(p, integrator).unwrap().dt_s;
    let t0 = Instant::now();
    let mut sim = run::build(p).unwrap();
    let k = match p.load {
        Load::Quadratic { k_nm_s2 } => k_nm_s2,
        Load::Brake { .. } => unreachable!(),
    };
    let steps = (sim_s / dt).round() as u64;
    let mut lost = 0.0;
    for _ in 0..steps {
        let w2 = sim.sprockets[1].omega_rad_s;
        lost += sim.step(dt, [240.0, -k * w2 * w2], integrator).total_w();
    }
    assert!(lost.is_finite() && sim.sprockets[0].omega_rad_s.is_finite());
    t0.elapsed().as_secs_f64()
}

fn main() {
    let p = MultibodyParams::seed();
    let explicit = point_seconds(&p, Integrator::Explicit, 1.5);
    let imex = point_seconds(&p, Integrator::Imex, 1.5);
    println!("seed point, 1.5 s simulated, one core:");
    println!("  explicit (straightforward): {explicit:.2} s");
    println!(
        "  IMEX:                       {imex:.2} s  (explicit/IMEX = {:.2}×)",
        explicit / imex
    );
    let rigid = point_seconds(
        &MultibodyParams::seed_with(LinkModel::Rigid),
        Integrator::Imex,
        1.5,
    );
    println!(
        "  IMEX, rigid links:           {rigid:.2} s  (explicit/rigid = {:.2}×, rigid/point-mass IMEX = {:.2}×)",
        explicit / rigid,
        rigid / imex
    );

    // A grid of 4 points at 0.3 s simulated each: one thread, then two.
    let grid: Vec<MultibodyParams> = [4000.0, 5000.0, 6000.0, 7000.0]
        .iter()
        .map(|&rpm| MultibodyParams::seed().at_seed_point(rpm, 240.0))
        .collect();
    let sim_s = 0.3;
    let timed = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let t0 = Instant::now();
        let _: Vec<f64> = pool.install(|| {
            grid.par_iter()
                .map(|q| point_seconds(q, Integrator::Imex, sim_s))
                .collect()
        });
        t0.elapsed().as_secs_f64()
    };
    let one = timed(1);
    let two = timed(2);
    let per_point_explicit = explicit * sim_s / 1.5;
    println!(
        "grid of {} points, {sim_s} s simulated each, IMEX:",
        grid.len()
    );
    println!(
        "  one thread {one:.2} s, two threads {two:.2} s: speed-up {:.2}×",
        one / two
    );
    println!(
        "  throughput against the explicit build on one core: {:.2}× (one thread), {:.2}× (two)",
        per_point_explicit * grid.len() as f64 / one,
        per_point_explicit * grid.len() as f64 / two
    );
}
