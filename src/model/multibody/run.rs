//! One operating point: build, settle, detect steady state, average η over
//! whole periods, close the energy ledger (docs/multibody.md §3, §5).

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
    /// The step the run uses, s.
    pub dt_s: f64,
    /// The smallest stability limit, s.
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
    /// Rate of the time series, Hz (at most 1/Δt).
    pub sample_hz: f64,
}

/// The time series for plots (sampled, not every step).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Series {
    /// Time at each sample's end, s from the start.
    pub t_s: Vec<f64>,
    /// Mean link tension in the middle half of the tight (upper) span, N.
    pub tight_tension_n: Vec<f64>,
    /// Mean link tension in the middle half of the slack (lower) span, N.
    pub slack_tension_n: Vec<f64>,
    /// Sum of normal contact forces on the driving, driven sprocket, N.
    pub contact_force_n: [Vec<f64>; 2],
    /// Driving, driven sprocket speed at the sample, rpm.
    pub speed_rpm: [Vec<f64>; 2],
    /// Drive torque on the driving sprocket at the sample, N·m.
    pub torque_in_nm: Vec<f64>,
    /// Mean input and output power over each sample's interval.
    pub power_in_w: Vec<f64>,
    /// Mean output (load) power over each sample's interval, W.
    pub power_out_w: Vec<f64>,
    /// P_out/P_in over each sample's interval (fraction: an interval mean,
    /// not a point sample, so the 1.6 kHz mesh ripple cannot alias into
    /// it), and its 10 Hz 3rd-order Butterworth (the seed's signal).
    pub efficiency: Vec<f64>,
    /// `efficiency` through the causal 10 Hz 3rd-order Butterworth.
    pub efficiency_filtered: Vec<f64>,
}

/// The result of one operating point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PointResult {
    /// The model variant that made the figures, so a results file says
    /// which (the two give different numbers for the same drive).
    pub link_model: LinkModel,
    /// The step scheme that made the figures.
    pub integrator: Integrator,
    /// η over the averaging window (fraction).
    pub efficiency: f64,
    /// Mean input power over the averaging window, W.
    pub power_in_w: f64,
    /// Mean output power over the averaging window, W.
    pub power_out_w: f64,
    /// Mean loss per channel over the averaging window.
    pub losses: Channels,
    /// (E_in − E_out − ΔE − ΣE_loss) / E_in over the window.
    pub ledger_residual: f64,
    /// Mean tension of the tight span over the window, N.
    pub mean_tight_tension_n: f64,
    /// Mean tension of the slack span over the window, N.
    pub mean_slack_tension_n: f64,
    /// Mean driving sprocket speed over the window, rpm.
    pub mean_speed_in_rpm: f64,
    /// Mean driven sprocket speed over the window, rpm.
    pub mean_speed_out_rpm: f64,
    /// Mean drive torque over the window, N·m.
    pub mean_torque_in_nm: f64,
    /// Mean load torque over the window, N·m.
    pub mean_torque_out_nm: f64,
    /// The step used, s.
    pub dt_s: f64,
    /// The parameter whose stability limit set the step.
    pub step_bound_by: &'static str,
    /// Steps to the window's end.
    pub steps: u64,
    /// Simulated time of the whole run (settling, window and the one step
    /// after it that closes the ledger): what the time series covers.
    pub simulated_s: f64,
    /// Simulated time before the averaging window opened (the settling), s.
    pub settle_s: f64,
    /// Length of the averaging window, s.
    pub average_s: f64,
    /// Whole mesh periods in the averaging window.
    pub periods_averaged: u32,
    /// η per period over the whole run (fraction), for the record.
    pub period_efficiency: Vec<f64>,
    /// Mean number of active roller–tooth contacts over the window.
    pub mean_active_contacts: f64,
    /// The time series, when asked for.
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
    let mut control = Control::new(p, &sim, ratio);
    let mut sampler = series.map(|o| Sampler::new(o, dt)).transpose()?;
    // Per-period accumulators: (E_in, E_out, t_end) of each whole period.
    let mut theta_mark = sim.sprockets[0].theta_rad;
    let (mut p_ein, mut p_eout) = (0.0, 0.0);
    let mut periods: Vec<(f64, f64, f64)> = Vec::new();
    let mut steady: Option<Steady> = None;
    let mut window: Option<Window> = None;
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
        let (t_in, t_load) = control.torques(p, w1, w2, dt);
        // The energy at this step's start, for the ledger's window ends.
        let at_mark = steady.is_some() && (window.is_none() || ledger_due);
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
        let flows = Flows {
            power_in_w: t_in * 0.5 * (w1 + w1n),
            power_out_w: t_load * 0.5 * (w2 + w2n),
            torque_nm: [t_in, t_load],
            speed_rad_s: [w1n, w2n],
            dt,
        };
        // A new averaging window opens at the state before this step.
        if let Some(st) = &steady
            && window.is_none()
            && periods.len() == st.at
        {
            window = Some(Window::open(step_no - 1, e_now));
        }
        if let Some(w) = window.as_mut() {
            w.add(&flows, &ch, &sim);
            if step_no.is_multiple_of(16) {
                w.add_tensions(span_tensions(&sim, centre));
            }
        }
        p_ein += flows.power_in_w * dt;
        p_eout += flows.power_out_w * dt;
        if let Some(s) = sampler.as_mut() {
            s.after_step(&flows, t, step_no, &sim, centre);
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
            if steady.is_none() && tn >= p.steady.min_settle_s {
                steady = Steady::reached(p, &periods, tn);
            }
            if let (Some(st), Some(_)) = (&steady, &window)
                && periods.len() >= st.at + st.periods_needed
                && !ledger_due
            {
                // The window ends here; the next step's start gives E.
                ledger_due = true;
                window_end_step = step_no;
            }
        }
        if let (Some(e1), Some(w), Some(st)) = (ledger_end, window.as_mut(), &steady) {
            // This step was the first after the window (its start gave E
            // at the window's end): take it out again.
            w.remove(&flows, &ch, &sim);
            let end = End {
                p,
                integrator,
                limit: &limit,
                e_end_j: e1,
                end_step: window_end_step,
                simulated_s: step_no as f64 * dt,
                steady: st,
                periods: &periods,
            };
            return w.result(&end, sampler.map(|s| s.out));
        }
        if steady.is_none() && step_no as f64 * dt > p.steady.max_settle_s {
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

/// The drive's and the load's torques: a fixed torque, or a PI speed
/// controller started at the torque the load will need; a brake, or a
/// quadratic load.
struct Control {
    t_ff: f64,
    integral: f64,
}

impl Control {
    fn new(p: &MultibodyParams, sim: &Sim, ratio: f64) -> Control {
        // PI state starts at the torque the load will need.
        let guess_out = match p.load {
            Load::Quadratic { k_nm_s2 } => {
                let w2 = sim.sprockets[1].omega_rad_s;
                k_nm_s2 * w2 * w2
            }
            Load::Brake { torque_nm } => torque_nm,
        };
        Control {
            t_ff: guess_out / ratio,
            integral: 0.0,
        }
    }

    /// (input torque, load torque) for the step starting at speeds w1, w2.
    fn torques(&mut self, p: &MultibodyParams, w1: f64, w2: f64, dt: f64) -> (f64, f64) {
        let t_in = match p.drive {
            Drive::Torque { torque_nm } => torque_nm,
            Drive::Speed {
                rpm,
                kp_nm_s,
                ki_nm,
            } => {
                let e = rpm * PI / 30.0 - w1;
                self.integral += ki_nm * e * dt;
                self.t_ff + kp_nm_s * e + self.integral
            }
        };
        let t_load = match p.load {
            Load::Quadratic { k_nm_s2 } => k_nm_s2 * w2 * w2.abs(),
            Load::Brake { torque_nm } => torque_nm,
        };
        (t_in, t_load)
    }
}

/// What one step put in and took out: the mean shaft powers over the step,
/// the torques, the speeds at its end.
struct Flows {
    power_in_w: f64,
    power_out_w: f64,
    torque_nm: [f64; 2],
    speed_rad_s: [f64; 2],
    dt: f64,
}

/// Where the periods' efficiency settled: the period the averaging window
/// opens at, when, and how many whole periods it spans.
struct Steady {
    at: usize,
    settle_s: f64,
    periods_needed: usize,
}

impl Steady {
    /// Steady once the last two windows of `window_periods` periods agree
    /// to the tolerance.
    fn reached(p: &MultibodyParams, periods: &[(f64, f64, f64)], tn: f64) -> Option<Steady> {
        let w = p.steady.window_periods as usize;
        let k = periods.len();
        if k < 2 * w {
            return None;
        }
        let eta_of = |s: &[(f64, f64, f64)]| {
            s.iter().map(|q| q.1).sum::<f64>() / s.iter().map(|q| q.0).sum::<f64>()
        };
        let a = eta_of(&periods[k - 2 * w..k - w]);
        let b = eta_of(&periods[k - w..k]);
        // A NaN is never steady.
        let agree = ((a - b) * 100.0).abs() < p.steady.tolerance_points;
        agree.then(|| {
            let dur = (periods[k - 1].2 - periods[k - w - 1].2) / w as f64;
            Steady {
                at: k,
                settle_s: tn,
                periods_needed: (p.steady.average_s / dur - 1e-9).ceil().max(1.0) as usize,
            }
        })
    }
}

/// The averaging window's sums, from the step it opened at and the energy
/// then.
struct Window {
    start_step: u64,
    e_start_j: f64,
    ein: f64,
    eout: f64,
    loss: Channels,
    torque: [f64; 2],
    speed: [f64; 2],
    tension: [f64; 2],
    tension_n: u64,
    contacts: f64,
}

/// How the run ended, for the result.
struct End<'a> {
    p: &'a MultibodyParams,
    integrator: Integrator,
    limit: &'a StepLimit,
    /// The energy at the window's end.
    e_end_j: f64,
    end_step: u64,
    simulated_s: f64,
    steady: &'a Steady,
    periods: &'a [(f64, f64, f64)],
}

impl Window {
    fn open(start_step: u64, e_start_j: f64) -> Window {
        Window {
            start_step,
            e_start_j,
            ein: 0.0,
            eout: 0.0,
            loss: Channels::default(),
            torque: [0.0, 0.0],
            speed: [0.0, 0.0],
            tension: [0.0, 0.0],
            tension_n: 0,
            contacts: 0.0,
        }
    }

    fn add(&mut self, f: &Flows, ch: &Channels, sim: &Sim) {
        let dt = f.dt;
        self.ein += f.power_in_w * dt;
        self.eout += f.power_out_w * dt;
        self.loss.add_scaled(ch, dt);
        self.torque[0] += f.torque_nm[0] * dt;
        self.torque[1] += f.torque_nm[1] * dt;
        self.speed[0] += f.speed_rad_s[0] * dt;
        self.speed[1] += f.speed_rad_s[1] * dt;
        self.contacts += sim.active_contacts as f64 * dt;
    }

    /// A step added by [`Window::add`] taken out again.
    fn remove(&mut self, f: &Flows, ch: &Channels, sim: &Sim) {
        let dt = f.dt;
        self.ein -= f.power_in_w * dt;
        self.eout -= f.power_out_w * dt;
        self.loss.add_scaled(ch, -dt);
        self.torque[0] -= f.torque_nm[0] * dt;
        self.torque[1] -= f.torque_nm[1] * dt;
        self.speed[0] -= f.speed_rad_s[0] * dt;
        self.speed[1] -= f.speed_rad_s[1] * dt;
        self.contacts -= sim.active_contacts as f64 * dt;
    }

    /// The spans' tensions, sampled every 16 steps.
    fn add_tensions(&mut self, (tight, slack): (f64, f64)) {
        self.tension[0] += tight;
        self.tension[1] += slack;
        self.tension_n += 1;
    }

    /// The window's means, once its energy ledger closes.
    fn result(&self, end: &End, series: Option<Series>) -> Result<PointResult, MultibodyError> {
        let (p, dt) = (end.p, end.limit.dt_s);
        let span = (end.end_step - self.start_step) as f64 * dt;
        let residual =
            (self.ein - self.eout - (end.e_end_j - self.e_start_j) - self.loss.total_w())
                / self.ein;
        if residual.is_nan() || residual.abs() > p.ledger_tolerance {
            return Err(MultibodyError::LedgerOpen {
                residual,
                tolerance: p.ledger_tolerance,
                dt_s: dt,
            });
        }
        let mut losses = Channels::default();
        losses.add_scaled(&self.loss, 1.0 / span);
        let k = self.tension_n.max(1) as f64;
        Ok(PointResult {
            link_model: p.link_model,
            integrator: end.integrator,
            efficiency: self.eout / self.ein,
            power_in_w: self.ein / span,
            power_out_w: self.eout / span,
            losses,
            ledger_residual: residual,
            mean_tight_tension_n: self.tension[0] / k,
            mean_slack_tension_n: self.tension[1] / k,
            mean_speed_in_rpm: self.speed[0] / span * 30.0 / PI,
            mean_speed_out_rpm: self.speed[1] / span * 30.0 / PI,
            mean_torque_in_nm: self.torque[0] / span,
            mean_torque_out_nm: self.torque[1] / span,
            dt_s: dt,
            step_bound_by: end.limit.bound_by,
            steps: end.end_step,
            simulated_s: end.simulated_s,
            settle_s: end.steady.settle_s,
            average_s: span,
            periods_averaged: end.steady.periods_needed as u32,
            period_efficiency: end.periods.iter().map(|q| q.1 / q.0).collect(),
            mean_active_contacts: self.contacts / span,
            series,
        })
    }
}

/// The time series: sample k closes at the first step end at or after
/// k/sample_hz, so the mean rate is sample_hz exactly whatever Δt is; each
/// sample holds the mean powers over its interval.
struct Sampler {
    sample_hz: f64,
    out: Series,
    filter: CausalFilter,
    primed: bool,
    next_sample: u64,
    ein: f64,
    eout: f64,
    dur: f64,
}

impl Sampler {
    fn new(o: SeriesOptions, dt: f64) -> Result<Sampler, MultibodyError> {
        if !(o.sample_hz.is_finite() && o.sample_hz > 0.0 && o.sample_hz * dt <= 1.0) {
            return Err(MultibodyError::Parameter {
                name: "series.sample_hz",
                value: o.sample_hz,
                expected: format!("a rate in (0, 1/Δt = {:.0} Hz]", 1.0 / dt),
            });
        }
        let design =
            Butterworth::lowpass(FILTER_ORDER, FILTER_CUTOFF_HZ, o.sample_hz).map_err(|e| {
                MultibodyError::Parameter {
                    name: "series.sample_hz",
                    value: o.sample_hz,
                    expected: format!("a rate the 10 Hz Butterworth accepts: {e}"),
                }
            })?;
        Ok(Sampler {
            sample_hz: o.sample_hz,
            out: Series::default(),
            filter: CausalFilter::new(&design),
            primed: false,
            next_sample: 1,
            ein: 0.0,
            eout: 0.0,
            dur: 0.0,
        })
    }

    /// After step `step_no`, which started at `t`.
    fn after_step(&mut self, f: &Flows, t: f64, step_no: u64, sim: &Sim, centre: f64) {
        let dt = f.dt;
        self.ein += f.power_in_w * dt;
        self.eout += f.power_out_w * dt;
        self.dur += dt;
        if step_no as f64 * dt < self.next_sample as f64 / self.sample_hz {
            return;
        }
        self.next_sample += 1;
        let s = &mut self.out;
        let (a, b) = span_tensions(sim, centre);
        let eta = if self.ein != 0.0 {
            self.eout / self.ein
        } else {
            0.0
        };
        s.power_in_w.push(self.ein / self.dur);
        s.power_out_w.push(self.eout / self.dur);
        (self.ein, self.eout, self.dur) = (0.0, 0.0, 0.0);
        if !self.primed {
            self.filter.reset_to_steady(eta);
            self.primed = true;
        }
        s.t_s.push(t + dt);
        s.tight_tension_n.push(a);
        s.slack_tension_n.push(b);
        s.contact_force_n[0].push(sim.contact_force_n[0]);
        s.contact_force_n[1].push(sim.contact_force_n[1]);
        s.speed_rpm[0].push(f.speed_rad_s[0] * 30.0 / PI);
        s.speed_rpm[1].push(f.speed_rad_s[1] * 30.0 / PI);
        s.torque_in_nm.push(f.torque_nm[0]);
        s.efficiency.push(eta);
        s.efficiency_filtered.push(self.filter.step(eta));
    }
}
