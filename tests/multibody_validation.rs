//! docs/multibody.md §7: c_rz fitted on Table 6 "Normal" only, every other
//! target of seed 001 held out and checked against its pass column, for
//! both link models (§1): point masses at the pins and rigid links, each
//! with its own fit.
//! Each point is a full simulation (1–3 s simulated), all with IMEX at
//! its derived step; they run in parallel (rayon). The figures are printed so the issue note can quote them.

use rayon::prelude::*;

use chainrig::model::multibody::geometry::centre_for_clearance_m;
use chainrig::model::multibody::{
    Integrator, KcReading, LinkModel, MultibodyParams, PointResult, run,
};

/// Every row with IMEX at its own derived step (the 4267 N preload row
/// included: tests/multibody_truth.rs checks it against explicit), in
/// parallel on rayon's pool; results keep the rows' order.
fn run_all(jobs: &[(String, MultibodyParams)]) -> Vec<Option<PointResult>> {
    jobs.par_iter()
        .map(|(name, p)| match run::run(p, Integrator::Imex, None) {
            Ok(r) => {
                eprintln!(
                    "[{:?}] {:<28} η {:.3} %  loss {:.0} W (rot {:.0}, long {:.0}, fric+contact {:.0})  ledger {:.1e}  settle {:.2} s  Δt {:.2e} s ({})",
                    p.link_model,
                    name,
                    r.efficiency * 100.0,
                    r.losses.total_w(),
                    r.losses.rotation_w,
                    r.losses.longitudinal_w,
                    r.losses.friction_w + r.losses.contact_damping_w,
                    r.ledger_residual,
                    r.settle_s,
                    r.dt_s,
                    r.step_bound_by
                );
                Some(r)
            }
            Err(e) => {
                eprintln!("[{:?}] {name:<28} ERROR {e}", p.link_model);
                None
            }
        })
        .collect()
}

fn pct(r: &PointResult) -> f64 {
    r.efficiency * 100.0
}

/// c_rz by secant on Table 6 "Normal"'s total loss (3483.4 W): the
/// rotation loss is close to proportional to c_rz.
fn fit_c_rz(model: LinkModel) -> (f64, PointResult) {
    let target_w = 3483.4;
    let run_at = |c: f64| {
        let mut p = MultibodyParams::seed();
        p.link_model = model;
        p.c_rz_nms_per_rad = c;
        let r = run::run(&p, Integrator::Imex, None).unwrap();
        eprintln!(
            "fit ({model:?}): c_rz {c:.4e} → loss {:.1} W, η {:.3} %",
            r.losses.total_w(),
            pct(&r)
        );
        r
    };
    let start = MultibodyParams::seed_with(model).c_rz_nms_per_rad;
    let (mut c0, mut r0) = (start, run_at(start));
    if (r0.losses.total_w() - target_w).abs() < 5.0 {
        return (c0, r0);
    }
    let mut c1 = start * 1.1;
    let mut r1 = run_at(c1);
    for _ in 0..2 {
        let (l0, l1) = (r0.losses.total_w(), r1.losses.total_w());
        if (l1 - target_w).abs() < 5.0 {
            break;
        }
        let c2 = c1 + (target_w - l1) * (c1 - c0) / (l1 - l0);
        c0 = c1;
        r0 = r1;
        c1 = c2;
        r1 = run_at(c1);
    }
    let _ = (c0, r0);
    (c1, r1)
}

#[test]
fn seed_001_held_out_targets_of_multibody_md_section_7() {
    // Targets this build misses with the physics as docs/multibody.md specifies
    // it (no parameter tuned to hide them; the issue note says why). They
    // are reported, and must still miss: a pass means this list is stale.
    validate(
        LinkModel::PointMass,
        &[
            "longitudinal channel within ×4",
            "ablation c_rz/80 size ±50 %",
            "ablation c_c/100 sign",
        ],
    );
}

#[test]
fn seed_001_held_out_targets_with_rigid_links() {
    // Rigid links miss more: their isotropic bushings also damp the
    // transverse shear that point masses cannot have, so with c_rz/80 the
    // energy c_rz no longer takes goes to c_tx instead (rotation −945 W,
    // bushings +613 W) and η barely moves. The same channel keeps Table 4
    // and v_s = 0.01 m/s just outside their bands. Reported, not tuned.
    validate(
        LinkModel::Rigid,
        &[
            "longitudinal channel within ×4",
            "ablation c_rz/80 sign",
            "ablation c_rz/80 size ±50 %",
            "ablation c_c/100 sign",
            "ablation ranking (large pair above small pair)",
            "Table 4 flat",
            "v_s 0.01 m/s shift size ±50 %",
        ],
    );
}

fn validate(model: LinkModel, known_misses: &[&str]) {
    let (c_rz, normal) = fit_c_rz(model);
    let mut fails = Vec::new();
    let mut check = |what: &str, ok: bool, detail: String| {
        let known = known_misses.contains(&what);
        eprintln!(
            "[{model:?}] {} {what}: {detail}",
            match (ok, known) {
                (true, false) => "PASS",
                (false, false) => "FAIL",
                (false, true) => "MISS (known, reported)",
                (true, true) => "PASS (listed as a known miss: update KNOWN_MISSES)",
            }
        );
        if ok == known {
            fails.push(format!("{what}: {detail}"));
        }
    };
    let preset = MultibodyParams::seed_with(model).c_rz_nms_per_rad;
    check(
        "fitted c_rz matches the preset",
        (c_rz - preset).abs() / preset < 0.15,
        format!("{c_rz:.3e} vs the preset's {preset:.3e} N·m·s/rad"),
    );
    // docs/multibody.md §4: Table 6 implies c_rz ≈ 1.6–2.6·10⁻³ N·m·s/rad.
    check(
        "fitted c_rz within Table 6's implied range",
        (1.6e-3..=2.6e-3).contains(&c_rz),
        format!("{c_rz:.3e} N·m·s/rad vs 1.6–2.6e-3"),
    );
    let base = || {
        let mut p = MultibodyParams::seed();
        p.link_model = model;
        p.c_rz_nms_per_rad = c_rz;
        p
    };
    let p = 15.875e-3;
    let mut jobs: Vec<(String, MultibodyParams)> = Vec::new();
    let mut job = |name: &str, f: &dyn Fn(&mut MultibodyParams)| {
        let mut q = base();
        f(&mut q);
        jobs.push((name.to_string(), q));
    };
    job("friction off", &|q| q.mu = 0.0);
    // The least damped row: with c_rz/80 rigid links' slack span wanders
    // ±0.05 points a period, so the detector gets more time (point masses
    // settle before 2 s either way, so their figure is unchanged).
    job("c_rz/80", &|q| {
        q.c_rz_nms_per_rad /= 80.0;
        q.steady.max_settle_s = 4.0;
    });
    job("c_tx/1000", &|q| q.c_tx_ns_per_m /= 1000.0);
    job("c_c/100", &|q| q.c_c_ns_per_m /= 100.0);
    for links in [122u32, 124] {
        job(&format!("{links} links, 20 mm"), &|q| {
            q.links = links;
            q.centre_distance_m = centre_for_clearance_m(p, 16, 40, links, 0.020);
        });
    }
    for c in [725.6, 726.6, 727.7, 728.0, 728.6] {
        job(&format!("C {c} mm"), &|q| q.centre_distance_m = c * 1e-3);
    }
    job("C 729.6 mm", &|q| q.centre_distance_m = 729.6e-3);
    job("4000 rpm 240 N·m", &|q| {
        *q = q.clone().at_seed_point(4000.0, 240.0)
    });
    job("4000 rpm 120 N·m", &|q| {
        *q = q.clone().at_seed_point(4000.0, 120.0)
    });
    job("α1 −1°", &|q| q.alpha_deg[0] = 61.8);
    job("α1 +1°", &|q| q.alpha_deg[0] = 63.8);
    // Sensitivities to what the seed does not give (docs/multibody.md §2, §4).
    job("v_s 0.01 m/s", &|q| q.v_s_m_s = 0.01);
    job("v_s 1 m/s", &|q| q.v_s_m_s = 1.0);
    job("k_c reading B", &|q| q.k_c_si = KcReading::B.si(q.h));
    job("d 0.01 mm", &|q| q.d_m = 0.01e-3);
    job("d 1 mm", &|q| q.d_m = 1e-3);
    let r = run_all(&jobs);
    let by = |name: &str| {
        r[jobs.iter().position(|j| j.0 == name).unwrap()]
            .as_ref()
            .unwrap_or_else(|| panic!("{name}: the run failed (see above)"))
    };

    // Table 6 "Normal" (the fit's own row: η follows from the loss).
    let eta = pct(&normal);
    check(
        "Normal η",
        (eta - 97.69).abs() <= 0.15,
        format!("{eta:.3} % vs 97.69 ± 0.15"),
    );
    let loss = normal.losses.total_w();
    check(
        "Normal loss",
        (loss - 3483.4).abs() / 3483.4 <= 0.10,
        format!("{loss:.0} W vs 3483 ± 10 %"),
    );
    let l = &normal.losses;
    check(
        "longitudinal channel within ×4",
        l.longitudinal_w / 49.9 <= 4.0 && l.longitudinal_w / 49.9 >= 0.25,
        format!(
            "{:.0} W vs 49.9 W (×{:.1})",
            l.longitudinal_w,
            l.longitudinal_w / 49.9
        ),
    );
    let fc = l.friction_w + l.contact_damping_w;
    check(
        "friction + contact ±20 %",
        (fc - 1931.9).abs() / 1931.9 <= 0.20,
        format!("{fc:.0} W vs 1932"),
    );

    // Ablations: signs, ranking, sizes ±50 %.
    let seed_gain = [
        ("friction off", 98.55),
        ("c_rz/80", 98.58),
        ("c_tx/1000", 97.71),
        ("c_c/100", 97.74),
    ];
    let mut ours: Vec<(f64, &str)> = Vec::new();
    let mut seeds: Vec<(f64, &str)> = Vec::new();
    for (name, seed_eta) in seed_gain {
        let d = pct(by(name)) - eta;
        let ds = seed_eta - 97.69;
        ours.push((d, name));
        seeds.push((ds, name));
        check(
            &format!("ablation {name} sign"),
            d > 0.0,
            format!("Δη {d:+.3} vs seed {ds:+.2}"),
        );
        // Sizes ±50 % for the two large effects; the small ones (±0.05) are
        // below the steady state's ±0.01–0.03 wander, so sign and rank only.
        if ds.abs() > 0.5 {
            check(
                &format!("ablation {name} size ±50 %"),
                (d - ds).abs() <= 0.5 * ds.abs(),
                format!("Δη {d:+.3} vs seed {ds:+.2}"),
            );
        }
    }
    ours.sort_by(|a, b| b.0.total_cmp(&a.0));
    seeds.sort_by(|a, b| b.0.total_cmp(&a.0));
    // The two large ones rank above the two small ones.
    fn top<'a>(v: &[(f64, &'a str)]) -> Vec<&'a str> {
        let mut t = vec![v[0].1, v[1].1];
        t.sort();
        t
    }
    check(
        "ablation ranking (large pair above small pair)",
        top(&ours) == top(&seeds),
        format!(
            "ours {:?} seed {:?}",
            ours.iter().map(|x| x.1).collect::<Vec<_>>(),
            seeds.iter().map(|x| x.1).collect::<Vec<_>>()
        ),
    );

    // Table 4: flat in link count within 0.1 points.
    let t4 = [
        eta,
        pct(by("122 links, 20 mm")),
        pct(by("124 links, 20 mm")),
    ];
    let spread =
        t4.iter().cloned().fold(f64::MIN, f64::max) - t4.iter().cloned().fold(f64::MAX, f64::min);
    check(
        "Table 4 flat",
        spread <= 0.1,
        format!("{t4:.3?}, spread {spread:.3} points"),
    );

    // Table 5 at 6000 rpm: a gentle trend, then the drop at 4267 N.
    let t5: Vec<f64> = [
        "C 725.6 mm",
        "C 726.6 mm",
        "C 727.7 mm",
        "C 728 mm",
        "C 728.6 mm",
    ]
    .iter()
    .map(|n| pct(by(n)))
    .collect();
    let high = pct(by("C 729.6 mm"));
    let drop = high - pct(by("C 728.6 mm"));
    check(
        "Table 5 drop at 4267 N",
        (drop + 1.0).abs() <= 0.3,
        format!("{drop:+.3} points vs −1.0 ± 0.3 (rows {t5:.3?}, then {high:.3})"),
    );
    // The seed falls by 0.19 points from 78 mm clearance to 1994 N preload.
    let fall = t5[0] - t5[4];
    check(
        "Table 5 trend before the drop",
        fall > 0.0 && (fall - 0.19).abs() <= 0.5 * 0.19,
        format!("falls by {fall:.3} points (seed 0.19 ± 50 %)"),
    );

    // Table 5 at 4000 rpm.
    let a = pct(by("4000 rpm 240 N·m"));
    let b = pct(by("4000 rpm 120 N·m"));
    check(
        "4000 rpm 240 N·m",
        (a - 98.10).abs() <= 0.25,
        format!("{a:.3} % vs 98.10 ± 0.25"),
    );
    check(
        "4000 rpm 120 N·m",
        (b - 97.53).abs() <= 0.25,
        format!("{b:.3} % vs 97.53 ± 0.25"),
    );
    check("4000 rpm ordering", a > b, format!("{a:.3} > {b:.3}"));

    // Tooth profile ±1°: ≤ 0.05 % effect.
    for name in ["α1 −1°", "α1 +1°"] {
        let d = pct(by(name)) - eta;
        check(
            &format!("profile {name}"),
            d.abs() <= 0.05,
            format!("Δη {d:+.3} points"),
        );
    }

    // Rotation loss ∝ speed², independent of torque.
    let rot_ratio = normal.losses.rotation_w / by("4000 rpm 240 N·m").losses.rotation_w;
    check(
        "rotation ∝ speed²",
        (rot_ratio - 2.25).abs() / 2.25 <= 0.1,
        format!("ratio {rot_ratio:.3} vs (6000/4000)² = 2.25"),
    );
    let tq = by("4000 rpm 120 N·m").losses.rotation_w / by("4000 rpm 240 N·m").losses.rotation_w;
    check(
        "rotation independent of torque",
        (tq - 1.0).abs() <= 0.1,
        format!("120/240 N·m ratio {tq:.3}"),
    );

    // v_s (docs/multibody.md §2): expected 97.76 / 97.80 / 97.96 % at 0.01 /
    // 0.1 / 1 m/s, i.e. shifts of −0.04 and +0.16 points from the default
    // 0.1 m/s (the exploratory build's absolute level sits at its own c_rz,
    // so the shifts are the target). Sign and size ±50 %, as the ablations.
    for (name, expected) in [
        ("v_s 0.01 m/s", 97.76 - 97.80),
        ("v_s 1 m/s", 97.96 - 97.80),
    ] {
        let d = pct(by(name)) - eta;
        check(
            &format!("{name} shift sign"),
            d * expected > 0.0,
            format!("Δη {d:+.3} vs expected {expected:+.2} points"),
        );
        check(
            &format!("{name} shift size ±50 %"),
            (d - expected).abs() <= 0.5 * expected.abs(),
            format!("Δη {d:+.3} vs expected {expected:+.2} points"),
        );
    }
    // Reading B (k_c = 10⁵ N/mm^2.2, δ ≈ 0.28 mm) and d have no figure in
    // §7: their shifts are reported. What is checked is what §2 and §4 do
    // say: reading B's penetration is ~0.28 mm, so its contact sits deep in
    // the STEP ramp (d = 0.1 mm) and must carry more contact damping than
    // reading A (δ ≈ 12 µm, ~4 % of c_c); and a deeper ramp (d = 1 mm) must
    // damp less than the default, a shallower one (0.01 mm) more.
    let b = by("k_c reading B");
    eprintln!(
        "sensitivity: reading B η {:.3} % (Δη {:+.3}), contact damping {:.1} W vs A {:.1} W, Δt {:.2e} s",
        pct(b),
        pct(b) - eta,
        b.losses.contact_damping_w,
        normal.losses.contact_damping_w,
        b.dt_s
    );
    check(
        "reading B damps more at contact than A",
        b.losses.contact_damping_w > normal.losses.contact_damping_w,
        format!(
            "{:.1} W vs {:.1} W",
            b.losses.contact_damping_w, normal.losses.contact_damping_w
        ),
    );
    let (d_lo, d_hi) = (by("d 0.01 mm"), by("d 1 mm"));
    eprintln!(
        "sensitivity: d 0.01 / 0.1 / 1 mm: η {:.3} / {eta:.3} / {:.3} %, contact damping {:.1} / {:.1} / {:.1} W",
        pct(d_lo),
        pct(d_hi),
        d_lo.losses.contact_damping_w,
        normal.losses.contact_damping_w,
        d_hi.losses.contact_damping_w
    );
    check(
        "contact damping falls as the ramp d deepens",
        d_lo.losses.contact_damping_w > normal.losses.contact_damping_w
            && normal.losses.contact_damping_w > d_hi.losses.contact_damping_w,
        format!(
            "{:.1} > {:.1} > {:.1} W",
            d_lo.losses.contact_damping_w,
            normal.losses.contact_damping_w,
            d_hi.losses.contact_damping_w
        ),
    );

    // Reported, not gated: the seed's −0.82 points at 120 N·m / 631 N.
    eprintln!(
        "note: Table 5's 96.68 % at 120 N·m, 4000 rpm, 631 N is not simulated as a gate (docs/multibody.md §7)"
    );
    assert!(fails.is_empty(), "§7 targets failed:\n{}", fails.join("\n"));
}
