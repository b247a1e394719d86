//! The whole mechanical state of the chain and its sprockets, its
//! construction and its energies.

use crate::model::multibody::rigid::RigidLinks;
use crate::model::multibody::sim::law::{Active, ContactLaw};
use crate::model::multibody::sim::sprocket::Sprocket;
use crate::model::multibody::sim::tridiag::Tridiag;

/// The whole mechanical state plus scratch arrays.
#[derive(Clone, Debug)]
pub struct Sim {
    /// Pins in the chain.
    pub n: usize,
    /// A closed loop (the drive) or an open chain (tests).
    pub closed: bool,
    /// Chain pitch, m.
    pub pitch_m: f64,
    /// Mass of each pin's point, kg.
    pub pin_mass_kg: f64,
    /// Link stiffness K_tx, N/m.
    pub k_tx: f64,
    /// Link longitudinal damping c_tx, N·s/m.
    pub c_tx: f64,
    /// Torsional damper between neighbouring links c_rz, N·m·s/rad.
    pub c_rz: f64,
    /// μ₁·r_bi (0 = no Coulomb pin friction).
    pub pin_mu_r: f64,
    /// Pin x positions, m.
    pub x: Vec<f64>,
    /// Pin y positions, m.
    pub y: Vec<f64>,
    /// Pin x velocities, m/s.
    pub vx: Vec<f64>,
    /// Pin y velocities, m/s.
    pub vy: Vec<f64>,
    pub(in crate::model::multibody) fx: Vec<f64>,
    pub(in crate::model::multibody) fy: Vec<f64>,
    /// Pins that do not move (tests: fixed ends).
    pub fixed: Vec<bool>,
    /// Constant forces on the last and the first pin of an open chain
    /// (tests: spans pulled from outside).
    pub end_force: [f64; 2],
    /// Constant force on the first pin of an open chain, N.
    pub start_force: [f64; 2],
    // per link
    pub(in crate::model::multibody) ex: Vec<f64>,
    pub(in crate::model::multibody) ey: Vec<f64>,
    pub(in crate::model::multibody) len: Vec<f64>,
    pub(in crate::model::multibody) phidot: Vec<f64>,
    /// Tension of each link at the last force evaluation, N (stiffness and damping).
    pub tension: Vec<f64>,
    pub(super) ldot: Vec<f64>,
    pub(in crate::model::multibody) joint_visc: Vec<f64>,
    pub(in crate::model::multibody) joint_coul: Vec<f64>,
    /// The driving and the driven sprocket.
    pub sprockets: [Sprocket; 2],
    /// The roller–tooth contact law.
    pub contact: ContactLaw,
    pub(super) gap_cache: Vec<[u32; 2]>,
    pub(in crate::model::multibody) active: Vec<Active>,
    /// Elastic energy of the links at the last force evaluation, J.
    pub potential_j: f64,
    /// Sum of normal contact forces per sprocket, last evaluation.
    pub contact_force_n: [f64; 2],
    /// Active roller–tooth contacts at the last evaluation.
    pub active_contacts: usize,
    pub(super) imex: Option<Tridiag>,
    /// Rigid links instead of point masses: the pins' arrays then hold the
    /// rollers (the inner links' ends), rebuilt from the links every step.
    pub rigid: Option<RigidLinks>,
}

/// The rates at one step, for [`Sim::kinetic_mid_j`] after the next.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub(super) vx: Vec<f64>,
    pub(super) vy: Vec<f64>,
    /// Rigid links' rates (empty for point masses).
    pub(super) w: Vec<f64>,
    pub(super) omega: [f64; 2],
}

impl Sim {
    /// A chain of pins at `pos` with velocities `vel` between two sprockets;
    /// the link, damper and friction constants in SI (see the fields).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        closed: bool,
        pitch_m: f64,
        pin_mass_kg: f64,
        k_tx: f64,
        c_tx: f64,
        c_rz: f64,
        pin_mu_r: f64,
        pos: Vec<[f64; 2]>,
        vel: Vec<[f64; 2]>,
        sprockets: [Sprocket; 2],
        contact: ContactLaw,
    ) -> Sim {
        let n = pos.len();
        let nl = if closed { n } else { n - 1 };
        let mut s = Sim {
            n,
            closed,
            pitch_m,
            pin_mass_kg,
            k_tx,
            c_tx,
            c_rz,
            pin_mu_r,
            x: pos.iter().map(|p| p[0]).collect(),
            y: pos.iter().map(|p| p[1]).collect(),
            vx: vel.iter().map(|p| p[0]).collect(),
            vy: vel.iter().map(|p| p[1]).collect(),
            fx: vec![0.0; n],
            fy: vec![0.0; n],
            fixed: vec![false; n],
            end_force: [0.0; 2],
            start_force: [0.0; 2],
            ex: vec![0.0; nl],
            ey: vec![0.0; nl],
            len: vec![0.0; nl],
            phidot: vec![0.0; nl],
            tension: vec![0.0; nl],
            ldot: vec![0.0; nl],
            joint_visc: vec![0.0; n],
            joint_coul: vec![0.0; n],
            sprockets,
            contact,
            gap_cache: vec![[0; 2]; n],
            active: Vec::with_capacity(64),
            potential_j: 0.0,
            contact_force_n: [0.0; 2],
            active_contacts: 0,
            imex: None,
            rigid: None,
        };
        s.init_gap_cache();
        s
    }

    fn init_gap_cache(&mut self) {
        for i in 0..self.n {
            for (k, sp) in self.sprockets.iter().enumerate() {
                let (c, s) = (sp.theta_rad.cos(), sp.theta_rad.sin());
                let dx = self.x[i] - sp.centre[0];
                let dy = self.y[i] - sp.centre[1];
                let qx = c * dx + s * dy;
                let qy = -s * dx + c * dy;
                let z = sp.profile.teeth as usize;
                let mut best = 0;
                let mut bd = f64::MIN;
                for j in 0..z {
                    let d = sp.gap_dir[j][0] * qx + sp.gap_dir[j][1] * qy;
                    if d > bd {
                        bd = d;
                        best = j;
                    }
                }
                self.gap_cache[i][k] = best as u32;
            }
        }
    }

    /// Links: as many as pins in a closed loop, one fewer in an open chain.
    pub fn links(&self) -> usize {
        if self.closed { self.n } else { self.n - 1 }
    }

    /// Inner link of pin i (the roller is rigid with it).
    #[inline]
    pub(in crate::model::multibody) fn inner(&self, i: usize) -> usize {
        let nl = self.links();
        let l = if i.is_multiple_of(2) { i } else { i - 1 };
        l.min(nl - 1)
    }

    /// Kinetic energy of pins (or rigid links) and sprockets now, J.
    pub fn kinetic_j(&self) -> f64 {
        let mut e = self.rigid.as_ref().map_or(0.0, RigidLinks::kinetic_j);
        for i in 0..self.n {
            if self.rigid.is_some() {
                break;
            }
            if !self.fixed[i] {
                e += 0.5 * self.pin_mass_kg * (self.vx[i] * self.vx[i] + self.vy[i] * self.vy[i]);
            }
        }
        for sp in &self.sprockets {
            e += 0.5 * sp.inertia_kg_m2 * sp.omega_rad_s * sp.omega_rad_s;
        }
        e
    }

    /// Velocities now, for [`Sim::kinetic_mid_j`] after the next step.
    pub fn snapshot(&self) -> Snapshot {
        let omega = [self.sprockets[0].omega_rad_s, self.sprockets[1].omega_rad_s];
        match &self.rigid {
            Some(r) => Snapshot {
                vx: r.vx.clone(),
                vy: r.vy.clone(),
                w: r.w_rad_s.clone(),
                omega,
            },
            None => Snapshot {
                vx: self.vx.clone(),
                vy: self.vy.clone(),
                w: Vec::new(),
                omega,
            },
        }
    }

    /// Kinetic energy at the positions the last step started from. The
    /// stepped velocities are half-step velocities (kick–drift is
    /// leapfrog), so the energy at x_n takes their mean around it; E =
    /// this + the potential of that step is second-order accurate.
    pub fn kinetic_mid_j(&self, before: &Snapshot) -> f64 {
        let mut e = 0.0;
        if let Some(r) = &self.rigid {
            e += r.kinetic_mid_j(&before.vx, &before.vy, &before.w);
        }
        for i in 0..self.n {
            if self.rigid.is_none() && !self.fixed[i] {
                let vx = 0.5 * (self.vx[i] + before.vx[i]);
                let vy = 0.5 * (self.vy[i] + before.vy[i]);
                e += 0.5 * self.pin_mass_kg * (vx * vx + vy * vy);
            }
        }
        for (k, sp) in self.sprockets.iter().enumerate() {
            let w = 0.5 * (sp.omega_rad_s + before.omega[k]);
            e += 0.5 * sp.inertia_kg_m2 * w * w;
        }
        e
    }
}
