//! The contact law's constants and the record of one active contact:
//! plain data the state holds and the contact code fills.

/// Contact and friction constants.
#[derive(Clone, Copy, Debug)]
pub struct ContactLaw {
    /// Contact stiffness k_c, N/m^h.
    pub k_c: f64,
    /// Contact force exponent h.
    pub h: f64,
    /// Contact damping c_c at full ramp depth, N·s/m.
    pub c_c: f64,
    /// Penetration over which the damping ramps up, m.
    pub d_m: f64,
    /// Roller–tooth friction coefficient μ.
    pub mu: f64,
    /// Friction regularisation speed v_s, m/s.
    pub v_s: f64,
    /// Roller radius, m.
    pub roller_r: f64,
    /// Roller–bush Coulomb torque factor μ₂·R_bo (0 = off), and its ε.
    pub bush_mu_r: f64,
    /// Relative angular speed over which the Coulomb sign (pin and bush) is regularised, rad/s.
    pub eps_rad_s: f64,
    /// Effective tangential mass for friction by a local implicit update
    /// (IMEX); zero means explicit friction.
    pub implicit_friction_mass: f64,
    /// The step, for the implicit friction update.
    pub dt_s: f64,
}

/// One active roller–tooth contact, kept for the loss power at the new
/// velocities (so the ledger closes to O(Δt²)).
#[derive(Clone, Copy, Debug, Default)]
pub(in crate::model::multibody) struct Active {
    pub(in crate::model::multibody) pin: u32,
    pub(in crate::model::multibody) sprocket: u8,
    pub(in crate::model::multibody) n: [f64; 2],
    pub(in crate::model::multibody) rc: [f64; 2],
    pub(in crate::model::multibody) rs: [f64; 2],
    pub(in crate::model::multibody) f_n: f64,
    pub(in crate::model::multibody) f_el: f64,
    pub(in crate::model::multibody) f_t: f64,
    pub(in crate::model::multibody) ddelta: f64,
    pub(in crate::model::multibody) v_t: f64,
    pub(in crate::model::multibody) bush_t: f64,
    pub(in crate::model::multibody) dw: f64,
    pub(in crate::model::multibody) w_old: f64,
}
