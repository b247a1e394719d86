//! One operating point: build, settle, detect steady state, average η over
//! whole periods, close the energy ledger (MULTIBODY.md §3, §5).

use std::f64::consts::PI;

use serde::Serialize;

use super::error::MultibodyError;
use super::geometry::{self, ToothProfile};
use super::params::{DT_SAFETY, Drive, LinkModel, Load, MultibodyParams};
use super::sim::{Channels, ContactLaw, Integrator, Sim, Sprocket};
use super::start;
use crate::core::pipeline::{FILTER_CUTOFF_HZ, FILTER_ORDER};
use crate::math::filter::{Butterworth, CausalFilter};

/// The step limits of §5, each with the parameter that sets it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepLimit {
    pub dt_s: f64,
    pub limit_s: f64,
    /// The parameter whose limit binds.
    pub bound_by: &'static str,
}

/// All limits for `integrator`; the smallest binds.
pub fn step_limits(p: &MultibodyParams, integrator: Integrator) -> Vec<(&'static str, f64)> {
    let m = p.link_mass_kg;
    let rigid = p.link_model == LinkModel::Rigid;
    let inertia = p.link_inertia();
    // Rigid links: a bushing's modes run at K·(4 sin²(q/2)/m + p²cos²(q/2)/I)
    // over the wavenumber q (a rank-one Bloch form), so the top one is
    // K·max(4/m, p²/I); two rollers on one link give a contact mode of
    // k·max(2/m, p²/(2I)). With I = m p²/4 both reduce to point masses'.
    let bush = 4.0_f64.max(p.pitch_m * p.pitch_m * m / inertia) / m;
    let roll = 2.0_f64.max(p.pitch_m * p.pitch_m * m / (2.0 * inertia)) / m;
    let mut out = Vec::new();
    if integrator == Integrator::Explicit && p.c_tx_ns_per_m > 0.0 {
        out.push((
            "c_tx_ns_per_m",
            if rigid {
                2.0 / (p.c_tx_ns_per_m * bush)
            } else {
                2.0 * m / (4.0 * p.c_tx_ns_per_m)
            },
        ));
    }
    if rigid && integrator == Integrator::Explicit && p.c_rz_nms_per_rad > 0.0 {
        out.push((
            "c_rz_nms_per_rad",
            2.0 * inertia / (4.0 * p.c_rz_nms_per_rad),
        ));
    }
    // Top chain mode ω = 2√(K/m).
    out.push((
        "k_tx_n_per_m",
        if rigid {
            2.0 / (p.k_tx_n_per_m * bush).sqrt()
        } else {
            1.0 / (p.k_tx_n_per_m / m).sqrt()
        },
    ));
    // Contact at the design load: k_eff = h·k_c^(1/h)·F^((h−1)/h).
    // The largest steady link force: the tight span's tension, any mounting
    // preload (twice: it adds to both spans' share) and m′v².
    let v = p.start_rpm * PI / 30.0 * geometry::pitch_radius_m(p.pitch_m, p.teeth[0]);
    let preload = geometry::mounting(
        p.pitch_m,
        p.teeth[0],
        p.teeth[1],
        p.links,
        p.centre_distance_m,
        p.k_tx_n_per_m,
    )
    .preload_n;
    let f = (p.start_tension_n + 2.0 * preload + m / p.pitch_m * v * v).max(1.0);
    let k_eff = p.h * p.k_c_si.powf(1.0 / p.h) * f.powf((p.h - 1.0) / p.h);
    if rigid {
        out.push((
            "k_c_si",
            2.0 / (k_eff * roll + p.k_tx_n_per_m * bush).sqrt(),
        ));
    } else {
        out.push(("k_c_si", 2.0 / ((k_eff + 4.0 * p.k_tx_n_per_m) / m).sqrt()));
    }
    if p.c_c_ns_per_m > 0.0 {
        out.push((
            "c_c_ns_per_m",
            if rigid {
                2.0 / (p.c_c_ns_per_m * roll)
            } else {
                2.0 * m / p.c_c_ns_per_m
            },
        ));
    }
    let r = p.roller_diameter_m / 2.0;
    let m_eff = 1.0 / (1.0 / m + r * r / (m * p.pitch_m * p.pitch_m / 4.0));
    if integrator == Integrator::Explicit && p.mu > 0.0 {
        out.push((
            "v_s_m_s",
            if rigid {
                // An inner link carries two rollers, each at the lever r
                // about the contact's tangent (the link's own arm p/2 lies
                // along it): twice the friction stiffness on its mass.
                p.v_s_m_s / (p.mu * f * (1.0 / m + r * r / inertia))
            } else {
                2.0 * m_eff * p.v_s_m_s / (p.mu * f)
            },
        ));
    }
    if let Some(c) = &p.coulomb {
        let inertia = if rigid {
            inertia
        } else {
            m * p.pitch_m * p.pitch_m / 4.0
        };
        if c.mu_pin * c.r_bi_m > 0.0 {
            out.push((
                "coulomb.eps_rad_s",
                inertia * c.eps_rad_s / (c.mu_pin * c.r_bi_m * f),
            ));
        }
        if c.mu_bush * c.r_bo_m > 0.0 {
            out.push((
                "coulomb.eps_rad_s",
                2.0 * inertia * c.eps_rad_s / (c.mu_bush * c.r_bo_m * f),
            ));
        }
    }
    out
}

/// Δt for a run: derived, or the given one if it is under the limit.
pub fn choose_step(
    p: &MultibodyParams,
    integrator: Integrator,
) -> Result<StepLimit, MultibodyError> {
    let limits = step_limits(p, integrator);
    let (name, limit) = limits
        .iter()
        .copied()
        .fold(("", f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
    match p.dt_s {
        None => Ok(StepLimit {
            dt_s: DT_SAFETY * limit,
            limit_s: limit,
            bound_by: name,
        }),
        Some(dt) if dt.is_finite() && dt > 0.0 && dt < limit => Ok(StepLimit {
            dt_s: dt,
            limit_s: limit,
            bound_by: name,
        }),
        Some(dt) => Err(MultibodyError::Unstable {
            dt_s: dt,
            parameter: name,
            limit_s: limit,
        }),
    }
}

/// What to keep of the time series.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeriesOptions {
    pub sample_hz: f64,
}

/// The time series for plots (sampled, not every step).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Series {
    pub t_s: Vec<f64>,
    pub tight_tension_n: Vec<f64>,
    pub slack_tension_n: Vec<f64>,
    pub contact_force_n: [Vec<f64>; 2],
    pub speed_rpm: [Vec<f64>; 2],
    pub torque_in_nm: Vec<f64>,
    /// Mean input and output power over each sample's interval.
    pub power_in_w: Vec<f64>,
    pub power_out_w: Vec<f64>,
    /// P_out/P_in over each sample's interval (fraction: an interval mean,
    /// not a point sample, so the 1.6 kHz mesh ripple cannot alias into
    /// it), and its 10 Hz 3rd-order Butterworth (the seed's signal).
    pub efficiency: Vec<f64>,
    pub efficiency_filtered: Vec<f64>,
}

/// The result of one operating point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PointResult {
    /// The model variant that made the figures, so a results file says
    /// which (the two give different numbers for the same drive).
    pub link_model: LinkModel,
    pub integrator: Integrator,
    /// η over the averaging window (fraction).
    pub efficiency: f64,
    pub power_in_w: f64,
    pub power_out_w: f64,
    /// Mean loss per channel over the averaging window.
    pub losses: Channels,
    /// (E_in − E_out − ΔE − ΣE_loss) / E_in over the window.
    pub ledger_residual: f64,
    pub mean_tight_tension_n: f64,
    pub mean_slack_tension_n: f64,
    pub mean_speed_in_rpm: f64,
    pub mean_speed_out_rpm: f64,
    pub mean_torque_in_nm: f64,
    pub mean_torque_out_nm: f64,
    pub dt_s: f64,
    pub step_bound_by: &'static str,
    pub steps: u64,
    /// Simulated time of the whole run (settling, window and the one step
    /// after it that closes the ledger): what the time series covers.
    pub simulated_s: f64,
    pub settle_s: f64,
    pub average_s: f64,
    pub periods_averaged: u32,
    /// η per period over the whole run (fraction), for the record.
    pub period_efficiency: Vec<f64>,
    pub mean_active_contacts: f64,
    #[serde(skip)]
    pub series: Option<Series>,
}

/// Builds the simulation of `p` at its start state.
pub fn build(p: &MultibodyParams) -> Result<Sim, MultibodyError> {
    p.check()?;
    let prof = [
        ToothProfile::new(p.pitch_m, p.roller_diameter_m, p.teeth[0], p.alpha_deg[0])?,
        ToothProfile::new(p.pitch_m, p.roller_diameter_m, p.teeth[1], p.alpha_deg[1])?,
    ];
    let r1 = prof[0].pitch_radius_m;
    let r2 = prof[1].pitch_radius_m;
    let omega1 = p.start_rpm * PI / 30.0;
    let v = omega1 * r1;
    let m_per_m = p.link_mass_kg / p.pitch_m;
    let centrifugal = m_per_m * v * v;
    let st = start::build(
        p.pitch_m,
        p.links as usize,
        r1,
        p.teeth[0],
        r2,
        p.teeth[1],
        p.centre_distance_m,
        omega1,
        (p.start_tension_n + centrifugal) / p.k_tx_n_per_m,
        centrifugal / p.k_tx_n_per_m,
    )?;
    let roller_r = p.roller_diameter_m / 2.0;
    let mut s1 = Sprocket::new([0.0, 0.0], p.inertia_kg_m2[0], prof[0], roller_r);
    let mut s2 = Sprocket::new(
        [p.centre_distance_m, 0.0],
        p.inertia_kg_m2[1],
        prof[1],
        roller_r,
    );
    s1.theta_rad = st.theta[0];
    s2.theta_rad = st.theta[1];
    s1.omega_rad_s = st.omega[0];
    s2.omega_rad_s = st.omega[1];
    let (pin_mu_r, bush_mu_r, eps) = match &p.coulomb {
        Some(c) => (c.mu_pin * c.r_bi_m, c.mu_bush * c.r_bo_m, c.eps_rad_s),
        None => (0.0, 0.0, 1.0),
    };
    let law = ContactLaw {
        k_c: p.k_c_si,
        h: p.h,
        c_c: p.c_c_ns_per_m,
        d_m: p.d_m,
        mu: p.mu,
        v_s: p.v_s_m_s,
        roller_r,
        bush_mu_r,
        eps_rad_s: eps,
        implicit_friction_mass: 0.0,
        dt_s: 0.0,
    };
    let sim = Sim::new(
        true,
        p.pitch_m,
        p.link_mass_kg,
        p.k_tx_n_per_m,
        p.c_tx_ns_per_m,
        p.c_rz_nms_per_rad,
        pin_mu_r,
        st.pos,
        st.vel,
        [s1, s2],
        law,
    );
    Ok(match p.link_model {
        LinkModel::PointMass => sim,
        LinkModel::Rigid => sim.with_rigid_links(p.link_inertia()),
    })
}

/// Mean tension of the links in the upper (tight) and lower (slack) spans.
fn span_tensions(sim: &Sim, centre: f64) -> (f64, f64) {
    let (mut t, mut nt, mut s, mut ns) = (0.0, 0u32, 0.0, 0u32);
    let n = sim.n;
    for l in 0..sim.links() {
        let b = if l + 1 == n { 0 } else { l + 1 };
        let mx = 0.5 * (sim.x[l] + sim.x[b]);
        let my = 0.5 * (sim.y[l] + sim.y[b]);
        // The middle half of the spans, clear of both wraps.
        if mx > 0.25 * centre && mx < 0.75 * centre {
            if my > 0.0 {
                t += sim.tension[l];
                nt += 1;
            } else {
                s += sim.tension[l];
                ns += 1;
            }
        }
    }
    (t / f64::from(nt.max(1)), s / f64::from(ns.max(1)))
}

/// Runs one operating point to steady state and averages over it.
pub fn run(
    p: &MultibodyParams,
    integrator: Integrator,
    series: Option<SeriesOptions>,
) -> Result<PointResult, MultibodyError> {
    let limit = choose_step(p, integrator)?;
    let dt = limit.dt_s;
    let mut sim = build(p)?;
    if integrator == Integrator::Imex {
        let m = p.link_mass_kg;
        let r = p.roller_diameter_m / 2.0;
        sim.contact.implicit_friction_mass =
            1.0 / (1.0 / m + r * r / (m * p.pitch_m * p.pitch_m / 4.0));
    }
    let z = [p.teeth[0], p.teeth[1]];
    let period_angle = 2.0 * PI * geometry::period_links(z[0], z[1]) as f64 / f64::from(z[0]);
    let ratio = f64::from(z[1]) / f64::from(z[0]);
    // PI state starts at the torque the load will need.
    let guess_out = match p.load {
        Load::Quadratic { k_nm_s2 } => {
            let w2 = sim.sprockets[1].omega_rad_s;
            k_nm_s2 * w2 * w2
        }
        Load::Brake { torque_nm } => torque_nm,
    };
    let t_ff = guess_out / ratio;
    let mut integral = 0.0;
    // Sample k closes at the first step end at or after k/sample_hz, so the
    // mean rate is sample_hz exactly whatever Δt is.
    let mut next_sample: u64 = 1;
    let (mut s_ein, mut s_eout, mut s_dur) = (0.0, 0.0, 0.0);
    let mut out_series = series.map(|_| Series::default());
    let mut filter = match series {
        Some(s) if !(s.sample_hz.is_finite() && s.sample_hz > 0.0 && s.sample_hz * dt <= 1.0) => {
            return Err(MultibodyError::Parameter {
                name: "series.sample_hz",
                value: s.sample_hz,
                expected: format!("a rate in (0, 1/Δt = {:.0} Hz]", 1.0 / dt),
            });
        }
        Some(s) => Some(CausalFilter::new(
            &Butterworth::lowpass(FILTER_ORDER, FILTER_CUTOFF_HZ, s.sample_hz).map_err(|e| {
                MultibodyError::Parameter {
                    name: "series.sample_hz",
                    value: s.sample_hz,
                    expected: format!("a rate the 10 Hz Butterworth accepts: {e}"),
                }
            })?,
        )),
        None => None,
    };
    let mut filter_primed = false;
    // Per-period and window accumulators.
    let mut theta_mark = sim.sprockets[0].theta_rad;
    let (mut p_ein, mut p_eout) = (0.0, 0.0);
    let mut periods: Vec<(f64, f64, f64)> = Vec::new(); // (E_in, E_out, t_end)
    let mut steady_at: Option<usize> = None;
    let mut avg_periods_needed = 0usize;
    let mut window_start: Option<(u64, f64)> = None; // (step, E at start)
    let mut w_ein = 0.0;
    let mut w_eout = 0.0;
    let mut w_loss = Channels::default();
    let mut w_torque = [0.0, 0.0];
    let mut w_speed = [0.0, 0.0];
    let mut w_tension = [0.0, 0.0];
    let mut w_tension_n = 0u64;
    let mut w_contacts = 0.0;
    let mut settle_s = 0.0;
    let e_start = sim.kinetic_j();
    let max_steps = ((p.steady.max_settle_s + 2.0 * p.steady.average_s) / dt).ceil() as u64 + 10;
    let centre = p.centre_distance_m;
    let mut step_no: u64 = 0;
    let mut ledger_due = false;
    let mut ledger_end: Option<f64> = None;
    let mut window_end_step = 0u64;
    loop {
        let t = step_no as f64 * dt;
        let w1 = sim.sprockets[0].omega_rad_s;
        let w2 = sim.sprockets[1].omega_rad_s;
        let t_in = match p.drive {
            Drive::Torque { torque_nm } => torque_nm,
            Drive::Speed {
                rpm,
                kp_nm_s,
                ki_nm,
            } => {
                let e = rpm * PI / 30.0 - w1;
                integral += ki_nm * e * dt;
                t_ff + kp_nm_s * e + integral
            }
        };
        let t_load = match p.load {
            Load::Quadratic { k_nm_s2 } => k_nm_s2 * w2 * w2.abs(),
            Load::Brake { torque_nm } => torque_nm,
        };
        // The energy at this step's start, for the ledger's window ends.
        let at_mark = steady_at.is_some() && (window_start.is_none() || ledger_due);
        let snap = if at_mark { Some(sim.snapshot()) } else { None };
        let ch = sim.step(dt, [t_in, -t_load], integrator);
        let e_now = snap
            .as_ref()
            .map_or(0.0, |b| sim.kinetic_mid_j(b) + sim.potential_j);
        if ledger_due && snap.is_some() {
            ledger_end = Some(e_now);
        }
        step_no += 1;
        let w1n = sim.sprockets[0].omega_rad_s;
        let w2n = sim.sprockets[1].omega_rad_s;
        let pin = t_in * 0.5 * (w1 + w1n);
        let pout = t_load * 0.5 * (w2 + w2n);
        // A new averaging window opens at the state before this step.
        if let Some(at) = steady_at
            && window_start.is_none()
            && periods.len() == at
        {
            window_start = Some((step_no - 1, e_now));
        }
        if let Some((_, _)) = window_start {
            w_ein += pin * dt;
            w_eout += pout * dt;
            w_loss.add_scaled(&ch, dt);
            w_torque[0] += t_in * dt;
            w_torque[1] += t_load * dt;
            w_speed[0] += w1n * dt;
            w_speed[1] += w2n * dt;
            w_contacts += sim.active_contacts as f64 * dt;
            if step_no.is_multiple_of(16) {
                let (a, b) = span_tensions(&sim, centre);
                w_tension[0] += a;
                w_tension[1] += b;
                w_tension_n += 1;
            }
        }
        p_ein += pin * dt;
        p_eout += pout * dt;
        s_ein += pin * dt;
        s_eout += pout * dt;
        s_dur += dt;
        if let (Some(s), Some(f), Some(o)) = (out_series.as_mut(), filter.as_mut(), series)
            && step_no as f64 * dt >= next_sample as f64 / o.sample_hz
        {
            {
                next_sample += 1;
                let (a, b) = span_tensions(&sim, centre);
                let eta = if s_ein != 0.0 { s_eout / s_ein } else { 0.0 };
                s.power_in_w.push(s_ein / s_dur);
                s.power_out_w.push(s_eout / s_dur);
                (s_ein, s_eout, s_dur) = (0.0, 0.0, 0.0);
                if !filter_primed {
                    f.reset_to_steady(eta);
                    filter_primed = true;
                }
                s.t_s.push(t + dt);
                s.tight_tension_n.push(a);
                s.slack_tension_n.push(b);
                s.contact_force_n[0].push(sim.contact_force_n[0]);
                s.contact_force_n[1].push(sim.contact_force_n[1]);
                s.speed_rpm[0].push(w1n * 30.0 / PI);
                s.speed_rpm[1].push(w2n * 30.0 / PI);
                s.torque_in_nm.push(t_in);
                s.efficiency.push(eta);
                s.efficiency_filtered.push(f.step(eta));
            }
        }
        if sim.sprockets[0].theta_rad - theta_mark >= period_angle {
            theta_mark += period_angle;
            let tn = step_no as f64 * dt;
            periods.push((p_ein, p_eout, tn));
            p_ein = 0.0;
            p_eout = 0.0;
            let eta = periods.last().map_or(0.0, |q| q.1 / q.0);
            let ke = sim.kinetic_j();
            if !eta.is_finite() || !ke.is_finite() || ke > 1e3 * e_start.max(1e-9) {
                return Err(MultibodyError::Diverged {
                    t_s: tn,
                    dt_s: dt,
                    parameter: limit.bound_by,
                });
            }
            if steady_at.is_none() && tn >= p.steady.min_settle_s {
                let w = p.steady.window_periods as usize;
                let k = periods.len();
                if k >= 2 * w {
                    let eta_of = |s: &[(f64, f64, f64)]| {
                        s.iter().map(|q| q.1).sum::<f64>() / s.iter().map(|q| q.0).sum::<f64>()
                    };
                    let a = eta_of(&periods[k - 2 * w..k - w]);
                    let b = eta_of(&periods[k - w..k]);
                    if ((a - b) * 100.0).abs() < p.steady.tolerance_points {
                        steady_at = Some(k);
                        settle_s = tn;
                        let dur = (periods[k - 1].2 - periods[k - w - 1].2) / w as f64;
                        avg_periods_needed =
                            (p.steady.average_s / dur - 1e-9).ceil().max(1.0) as usize;
                    }
                }
            }
            if let (Some(at), Some(_)) = (steady_at, window_start)
                && periods.len() >= at + avg_periods_needed
                && !ledger_due
            {
                {
                    // The window ends here; the next step's start gives E.
                    ledger_due = true;
                    window_end_step = step_no;
                }
            }
        }
        if let (Some(e1), Some((s0, e0))) = (ledger_end, window_start) {
            {
                {
                    // This step was the first after the window (its start
                    // gave E at the window's end): take it out again.
                    w_ein -= pin * dt;
                    w_eout -= pout * dt;
                    w_loss.add_scaled(&ch, -dt);
                    w_torque[0] -= t_in * dt;
                    w_torque[1] -= t_load * dt;
                    w_speed[0] -= w1n * dt;
                    w_speed[1] -= w2n * dt;
                    w_contacts -= sim.active_contacts as f64 * dt;
                    let simulated_s = step_no as f64 * dt;
                    let step_no = window_end_step;
                    let span = (step_no - s0) as f64 * dt;
                    let residual = (w_ein - w_eout - (e1 - e0) - w_loss.total_w()) / w_ein;
                    if residual.is_nan() || residual.abs() > p.ledger_tolerance {
                        return Err(MultibodyError::LedgerOpen {
                            residual,
                            tolerance: p.ledger_tolerance,
                            dt_s: dt,
                        });
                    }
                    let mut losses = Channels::default();
                    losses.add_scaled(&w_loss, 1.0 / span);
                    let k = w_tension_n.max(1) as f64;
                    return Ok(PointResult {
                        link_model: p.link_model,
                        integrator,
                        efficiency: w_eout / w_ein,
                        power_in_w: w_ein / span,
                        power_out_w: w_eout / span,
                        losses,
                        ledger_residual: residual,
                        mean_tight_tension_n: w_tension[0] / k,
                        mean_slack_tension_n: w_tension[1] / k,
                        mean_speed_in_rpm: w_speed[0] / span * 30.0 / PI,
                        mean_speed_out_rpm: w_speed[1] / span * 30.0 / PI,
                        mean_torque_in_nm: w_torque[0] / span,
                        mean_torque_out_nm: w_torque[1] / span,
                        dt_s: dt,
                        step_bound_by: limit.bound_by,
                        steps: step_no,
                        simulated_s,
                        settle_s,
                        average_s: span,
                        periods_averaged: avg_periods_needed as u32,
                        period_efficiency: periods.iter().map(|q| q.1 / q.0).collect(),
                        mean_active_contacts: w_contacts / span,
                        series: out_series,
                    });
                }
            }
        }
        if steady_at.is_none() && step_no as f64 * dt > p.steady.max_settle_s {
            let k = periods.len();
            let last: Vec<f64> = periods[k.saturating_sub(4)..]
                .iter()
                .map(|q| q.1 / q.0 * 100.0)
                .collect();
            return Err(MultibodyError::NotSteady {
                max_settle_s: p.steady.max_settle_s,
                last_periods_pct: last,
            });
        }
        if step_no > max_steps {
            return Err(MultibodyError::NotSteady {
                max_settle_s: p.steady.max_settle_s,
                last_periods_pct: Vec::new(),
            });
        }
    }
}
