//! The loss channels: the power each dissipates at a step, and how the
//! joints and the contacts of a step fill them, for either link model.

use crate::model::multibody::sim::Sim;

/// Dissipated power per channel at one step (W).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Channels {
    /// Torsional damping c_rz between links.
    pub rotation_w: f64,
    /// Longitudinal link damping c_tx.
    pub longitudinal_w: f64,
    /// Contact damping of the roller–tooth contacts.
    pub contact_damping_w: f64,
    /// Roller–tooth sliding friction.
    pub friction_w: f64,
    /// Coulomb pin friction (rig scale).
    pub pin_friction_w: f64,
    /// Roller–bush friction (rig scale).
    pub bush_friction_w: f64,
}

impl Channels {
    /// Every channel together, W.
    pub fn total_w(&self) -> f64 {
        self.rotation_w
            + self.longitudinal_w
            + self.contact_damping_w
            + self.friction_w
            + self.pin_friction_w
            + self.bush_friction_w
    }
    /// Adds `o` times `k` channel by channel (k = Δt turns power into energy).
    pub fn add_scaled(&mut self, o: &Channels, k: f64) {
        self.rotation_w += o.rotation_w * k;
        self.longitudinal_w += o.longitudinal_w * k;
        self.contact_damping_w += o.contact_damping_w * k;
        self.friction_w += o.friction_w * k;
        self.pin_friction_w += o.pin_friction_w * k;
        self.bush_friction_w += o.bush_friction_w * k;
    }
}

impl Sim {
    /// Rotational damping and pin friction power of the joints, each
    /// joint's relative rate taken from the links' step-mean rates in
    /// `phidot` (both link models fill it before calling).
    pub(in crate::model::multibody) fn joint_channels(&self, ch: &mut Channels) {
        let (n, nl) = (self.n, self.links());
        let (first, last) = if self.closed { (0, n) } else { (1, n - 1) };
        let mut rot = 0.0;
        let mut pinf = 0.0;
        for i in first..last {
            let link_before = if i == 0 { nl - 1 } else { i - 1 };
            let dw = self.phidot[i] - self.phidot[link_before];
            rot += self.joint_visc[i] * dw;
            pinf += self.joint_coul[i] * dw;
        }
        ch.rotation_w = rot;
        ch.pin_friction_w = pinf;
    }

    /// Contact damping, friction and roller–bush power of the step's
    /// contacts at the mean of old and new rates (`phidot` holds the links'
    /// mean rates, the pins' velocities are the new ones).
    pub(in crate::model::multibody) fn contact_channels(&self) -> (f64, f64, f64) {
        let mut damp = 0.0;
        let mut fric = 0.0;
        let mut bush = 0.0;
        for a in &self.active {
            let i = a.pin as usize;
            let k = a.sprocket as usize;
            let w = self.phidot[self.inner(i)];
            // Mean pin velocity: the old relative motion is (ddelta, v_t) in
            // (−n, t); the new one is rebuilt from the new pin velocity.
            let w_new = 2.0 * w - a.w_old;
            let om_new = self.sprockets[k].omega_rad_s;
            let vrx = self.vx[i] - w_new * a.rc[1] + om_new * a.rs[1];
            let vry = self.vy[i] + w_new * a.rc[0] - om_new * a.rs[0];
            let dd1 = -(vrx * a.n[0] + vry * a.n[1]);
            let vt1 = -vrx * a.n[1] + vry * a.n[0];
            damp += (a.f_n - a.f_el) * 0.5 * (a.ddelta + dd1);
            fric += -a.f_t * 0.5 * (a.v_t + vt1);
            if a.bush_t != 0.0 {
                bush += a.bush_t * 0.5 * (a.dw + (w_new - om_new));
            }
        }
        (damp, fric, bush)
    }
}
