//! The rigid-link variant of the multibody model (docs/multibody.md §1: links as
//! bodies x, y, φ with bushings at their pins), stage by stage against
//! independent truth: lossless energy drift, wave speeds, static tension,
//! the step limits it derives, and the seed's Table 6 "Normal" row.

use std::f64::consts::PI;

mod support;

use chainrig::model::multibody::geometry::{ToothProfile, pitch_radius_m};
use chainrig::model::multibody::sim::{ContactLaw, Sim, Sprocket};
use chainrig::model::multibody::{Integrator, LinkModel, MultibodyError, MultibodyParams, run};

const P: f64 = 15.875e-3;
const DR: f64 = 0.400 * 0.0254;
const M: f64 = 15.03e-3;
const K: f64 = 136.8e6;

fn law() -> ContactLaw {
    ContactLaw {
        k_c: 1e8 * 1000f64.powf(2.2),
        h: 2.2,
        c_c: 1e3,
        d_m: 1e-4,
        mu: 0.0,
        v_s: 0.1,
        roller_r: DR / 2.0,
        bush_mu_r: 0.0,
        eps_rad_s: 1.0,
        implicit_friction_mass: 0.0,
        dt_s: 0.0,
    }
}

fn far_sprocket(centre: [f64; 2]) -> Sprocket {
    let prof = ToothProfile::new(P, DR, 16, 62.8).unwrap();
    let mut s = Sprocket::new(centre, 1e-2, prof, DR / 2.0);
    s.enabled = false;
    s
}

fn rigid(mut p: MultibodyParams) -> MultibodyParams {
    p.link_model = LinkModel::Rigid;
    p
}

/// An open, straight chain of `links` rigid links along x, stretched to
/// `tension_n`, the first and the last link held: N = links − 1 bushings
/// and N − 1 free links between them.
fn straight(links: usize, tension_n: f64) -> Sim {
    let pitch = P + tension_n / K;
    let pos: Vec<[f64; 2]> = (0..=links).map(|i| [i as f64 * pitch, 0.0]).collect();
    let vel = vec![[0.0, 0.0]; links + 1];
    let mut s = Sim::new(
        false,
        P,
        M,
        K,
        0.0,
        0.0,
        0.0,
        pos,
        vel,
        [far_sprocket([1e3, 1e3]), far_sprocket([-1e3, 1e3])],
        law(),
    )
    .with_rigid_links(M * P * P / 4.0);
    let r = s.rigid.as_mut().unwrap();
    r.fixed[0] = true;
    r.fixed[links - 1] = true;
    s
}

/// Period of the middle link's centre in `coord` (0 = x, 1 = y), from its
/// upward crossings of `rest`.
fn period_of(sim: &mut Sim, coord: usize, rest: f64, dt: f64, steps: usize) -> f64 {
    let mid = sim.rigid.as_ref().unwrap().links() / 2;
    let mut crossings = Vec::new();
    let mut prev = 0.0;
    for k in 0..steps {
        sim.step(dt, [0.0, 0.0], Integrator::Explicit);
        let r = sim.rigid.as_ref().unwrap();
        let u = if coord == 0 { r.x[mid] } else { r.y[mid] } - rest;
        if k > 0 && prev < 0.0 && u >= 0.0 {
            crossings.push((k as f64 - u / (u - prev)) * dt);
        }
        prev = u;
    }
    assert!(crossings.len() >= 3, "only {} crossings", crossings.len());
    (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64
}

#[test]
fn rigid_links_carry_longitudinal_and_transverse_waves_at_their_speeds() {
    let links = 102;
    let n = links - 1;
    let m_per_m = M / P;
    let mut sim = straight(links, 2000.0);
    let pitch = P + 2000.0 / K;
    // N springs and N − 1 masses: the first mode's ω = 2√(K/m)·sin(π/2N),
    // a string of length N·pitch in the continuum limit.
    let length = n as f64 * pitch;
    let mid = links / 2;
    let rest = sim.rigid.as_ref().unwrap().x[mid];
    {
        let r = sim.rigid.as_mut().unwrap();
        for l in 1..links - 1 {
            r.x[l] += 1e-5 * (PI * l as f64 / n as f64).sin();
        }
    }
    let dt = 2e-6;
    let t = period_of(&mut sim, 0, rest, dt, 20_000);
    let c_long = 2.0 * length / t;
    let truth = (K * P / m_per_m).sqrt();
    eprintln!("rigid longitudinal {c_long:.1} m/s vs {truth:.1}");
    assert!(
        (c_long - truth).abs() / truth < 0.005,
        "longitudinal {c_long:.1} m/s vs √(K p/m′) = {truth:.1}"
    );

    // Transversely the held links' inner pins are fixed points (a link is
    // rigid, its bushing stiff), and a rigid link of inertia m·p²/4 is
    // dynamically two masses m/2 at its pins: a beaded string of length
    // (links − 2)·pitch from pin 1 to pin links − 1.
    let tension = 2000.0;
    let mut sim = straight(links, tension);
    let span = (links - 2) as f64;
    let length = span * pitch;
    {
        let r = sim.rigid.as_mut().unwrap();
        let a = 2e-4;
        for l in 1..links - 1 {
            // The link's centre sits at pin l + ½.
            let s = PI * (l as f64 - 0.5) / span;
            r.y[l] += a * s.sin();
            // Along the shape, so no bushing starts sheared.
            r.phi_rad[l] = (a * PI / length * s.cos()).atan();
        }
        r.orient();
    }
    let t = period_of(&mut sim, 1, 0.0, dt, 400_000);
    let c_trans = 2.0 * length / t;
    let truth = (tension / m_per_m).sqrt();
    eprintln!("rigid transverse {c_trans:.3} m/s vs {truth:.3}");
    assert!(
        (c_trans - truth).abs() / truth < 0.005,
        "transverse {c_trans:.2} m/s vs √(T/m′) = {truth:.2}"
    );
}

#[test]
fn a_lossless_rigid_link_drive_keeps_its_energy() {
    let p = rigid(MultibodyParams::seed());
    assert!(run::build(&p).unwrap().rigid.is_some());
    let (worst, e0) = support::multibody::lossless_drift(&p, 0.25e-6, 200_000);
    eprintln!("rigid lossless drift {worst:e} of {e0:.1} J");
    assert!(
        worst < 1e-5,
        "energy drift {worst:e} of {e0:.1} J over 0.05 s"
    );
}

#[test]
fn the_rigid_static_tight_span_carries_torque_over_pitch_radius() {
    let torque = 240.0;
    let mean = support::multibody::static_tight_span_n(&rigid(MultibodyParams::seed()), torque);
    let truth = torque / pitch_radius_m(P, 16);
    eprintln!("rigid static tight span {mean:.2} N vs T/R_p {truth:.2} N");
    assert!(
        (mean - truth).abs() / truth < 0.005,
        "tight span {mean:.1} N vs T/R_p = {truth:.1} N"
    );
}

#[test]
fn at_the_rigs_scale_both_link_models_lose_one_articulation_per_tooth() {
    // docs/multibody.md §6: 32/32 teeth at 60 rpm and 7 N·m; η ≈ 99.3 % with
    // a pin loss of ≈ 0.25 W. By hand: every link articulates by 2π/Z
    // under the tight span's tension T twice a lap (onto the driver, off the
    // driven sprocket), Z·f links a second at each, so
    // P_pin = μ₁·r_bi·T·(2π/Z)·2·Z·f = 4π·μ₁·r_bi·T·f.
    let chain = chainrig::config::LoadedConfig::reference().config.chain;
    let pm = MultibodyParams::reference_rig(&chain, 60.0, 7.0);
    let rg = rigid(pm.clone());
    let (a, b) = rayon::join(
        || run::run(&pm, Integrator::Imex, None).unwrap(),
        || run::run(&rg, Integrator::Imex, None).unwrap(),
    );
    let c = pm.coulomb.unwrap();
    let tension = 7.0 / pitch_radius_m(pm.pitch_m, pm.teeth[1]);
    let by_hand = 4.0 * PI * c.mu_pin * c.r_bi_m * tension * 1.0;
    for (name, r) in [("point masses", &a), ("rigid links", &b)] {
        eprintln!(
            "rig scale, {name}: η {:.4} %, pin loss {:.4} W (by hand {by_hand:.4} W), Δt {:.2e} s ({})",
            r.efficiency * 100.0,
            r.losses.pin_friction_w,
            r.dt_s,
            r.step_bound_by
        );
        // The regularised sign (ε) and the tension's fall across the tooth
        // gap both lower the figure a little: 10 %.
        assert!(
            (r.losses.pin_friction_w - by_hand).abs() / by_hand < 0.10,
            "{name}: pin loss {:.4} W vs 4π·μ₁·r_bi·T·f = {by_hand:.4} W",
            r.losses.pin_friction_w
        );
        assert!(
            (99.1..99.5).contains(&(r.efficiency * 100.0)),
            "{name}: η {:.4} % vs ≈ 99.3 %",
            r.efficiency * 100.0
        );
    }
    assert!(
        (a.efficiency - b.efficiency).abs() * 100.0 < 0.05,
        "the link models differ by {:.4} points at the rig's scale",
        (a.efficiency - b.efficiency) * 100.0
    );
}

#[test]
fn rigid_step_limits_follow_the_link_inertia() {
    let of = |p: &MultibodyParams, name: &str| {
        run::step_limits(p, Integrator::Explicit)
            .iter()
            .find(|l| l.0 == name)
            .unwrap_or_else(|| panic!("no {name} limit"))
            .1
    };
    // At I = m p²/4 a rigid link is dynamically two masses m/2 at its pins:
    // the bushing's modes are point masses' (top mode 4K/m, damping 4c/m).
    let pm = MultibodyParams::seed();
    let q = rigid(MultibodyParams::seed());
    for name in ["c_tx_ns_per_m", "k_tx_n_per_m"] {
        assert!(
            (of(&q, name) - of(&pm, name)).abs() / of(&pm, name) < 1e-12,
            "{name}: rigid {:e} vs point masses {:e}",
            of(&q, name),
            of(&pm, name)
        );
    }
    // With I = m p²/12 (a uniform bar) the top mode is K·p²/I = 12K/m, so
    // the c_tx limit falls to 2/(12c/m) and the stiffness limit to
    // 2/√(12K/m); friction's to v_s/(μ·F·(1/m + r²/I)).
    let mut p = rigid(MultibodyParams::seed());
    let inertia = M * P * P / 12.0;
    p.link_inertia_kg_m2 = Some(inertia);
    let c = p.c_tx_ns_per_m;
    for (name, by_hand) in [
        ("c_tx_ns_per_m", 2.0 * M / (12.0 * c)),
        ("k_tx_n_per_m", 2.0 / (12.0 * K / M).sqrt()),
    ] {
        assert!(
            (of(&p, name) - by_hand).abs() / by_hand < 1e-12,
            "{name}: {:e} vs by hand {by_hand:e}",
            of(&p, name)
        );
    }
    // A given step over the smallest limit is refused by that limit's name.
    let limit = run::choose_step(&p, Integrator::Explicit).unwrap();
    eprintln!("rigid, I = m p²/12: {limit:?}");
    p.dt_s = Some(1.01 * limit.limit_s);
    match run::run(&p, Integrator::Explicit, None) {
        Err(MultibodyError::Unstable { parameter, .. }) => assert_eq!(parameter, limit.bound_by),
        other => panic!("expected Unstable, got {other:?}"),
    }
    let mut bad = rigid(MultibodyParams::seed());
    bad.link_inertia_kg_m2 = Some(-1.0);
    let e = run::run(&bad, Integrator::Imex, None).unwrap_err();
    assert!(e.to_string().contains("link_inertia_kg_m2 = -1"), "{e}");
}

#[test]
fn rigid_links_read_the_same_with_imex_and_explicit() {
    // IMEX's first-order offset on Table 6 "Normal" is +0.07 points for
    // point masses, plus the slack span's ±0.03 wander: 0.1 points. Both
    // close their ledgers.
    let mut p = MultibodyParams::seed_with(LinkModel::Rigid);
    p.steady.average_s = 0.3;
    p.steady.max_settle_s = 1.5;
    let (a, b) = rayon::join(
        || run::run(&p, Integrator::Imex, None).unwrap(),
        || run::run(&p, Integrator::Explicit, None).unwrap(),
    );
    let d = (a.efficiency - b.efficiency) * 100.0;
    eprintln!(
        "rigid: IMEX {:.4} % at {:.2e} s ({}), explicit {:.4} % at {:.2e} s ({}), Δ {d:+.4}; ledger {:.1e} / {:.1e}",
        a.efficiency * 100.0,
        a.dt_s,
        a.step_bound_by,
        b.efficiency * 100.0,
        b.dt_s,
        b.step_bound_by,
        a.ledger_residual,
        b.ledger_residual
    );
    assert!(d.abs() <= 0.1, "IMEX vs explicit {d:+.4} points");
}
