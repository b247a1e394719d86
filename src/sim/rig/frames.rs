//! The reference protocol on the rig's side: each cycle's transducer
//! frames spread over the period with jitter and drops, the commands and
//! statuses at their own rate, and the commands it follows.

use crate::core::frame::{Direction, Frame};
use crate::sim::rig::error::SimError;
use crate::sim::rig::follow::Actuator;
use crate::sim::rig::item::SimItem;
use crate::sim::rig::phase::Phase;
use crate::sim::rig::physics::Readings;
use crate::sim::rig::state::VirtualRig;

/// Index in `ids`/`counters`: the transducers, the commands, the statuses.
const TORQUE_IN: usize = 0;
const TORQUE_OUT: usize = 1;
const SPEED_IN: usize = 2;
const SPEED_OUT: usize = 3;
const DRIVE_CMD: usize = 4;
const BRAKE_CMD: usize = 5;
const DRIVE_STATUS: usize = 6;
const BRAKE_STATUS: usize = 7;

impl VirtualRig {
    /// Apply a received DriveCommand or BrakeCommand to the follow state;
    /// says which actuator it was for, so the caller can feed its watchdog.
    pub fn on_command(&mut self, frame: &Frame) -> Option<Actuator> {
        if frame.is_error || frame.is_rtr || frame.is_extended {
            return None;
        }
        let d = &frame.data;
        if frame.id == self.ids[DRIVE_CMD] {
            let c = self.act.drive;
            self.follow.speed_setpoint_rpm = self.table.decode(c.setpoint, d);
            self.follow.drive_enable = self.table.decode_bits(c.enable, d) != 0;
            Some(Actuator::Drive)
        } else if frame.id == self.ids[BRAKE_CMD] {
            let c = self.act.brake;
            self.follow.torque_setpoint_nm = self.table.decode(c.setpoint, d);
            self.follow.brake_enable = self.table.decode_bits(c.enable, d) != 0;
            Some(Actuator::Brake)
        } else {
            None
        }
    }

    fn frame(&self, id: usize, t_ns: u64, data: [u8; 8]) -> Frame {
        Frame {
            timestamp_ns: t_ns,
            id: self.ids[id],
            is_extended: false,
            is_rtr: false,
            is_error: false,
            dlc: 8,
            data,
        }
    }

    pub(super) fn emit(&mut self, now: u64, out: &mut Vec<SimItem>) -> Result<(), SimError> {
        let Readings {
            tq,
            sp,
            ang,
            status,
            w_in,
            w_out,
        } = self.readings(now)?;
        let n = self.truth.noise.clone();
        let following = self.phase == Phase::Follow;
        // Frames of one cycle are spread over the period, in ID order, with jitter.
        let slot_ns = self.dt_ns / 8;
        for k in 0..4 {
            let jitter = if n.jitter_ns > 0 {
                (self.uniform() * n.jitter_ns.min(slot_ns) as f64) as u64
            } else {
                0
            };
            let t = now + k as u64 * slot_ns + jitter;
            let mut d = [0u8; 8];
            let side = k % 2;
            self.counters[k] = self.counters[k].wrapping_add(1);
            let c = self.counters[k] as f64;
            if k < 2 {
                let x = self.tx.torque[side];
                self.table.encode(x.torque, tq[side], &mut d);
                self.table.encode(x.counter, c, &mut d);
                self.table
                    .encode(x.status, if side == 0 { status } else { 0.0 }, &mut d);
            } else {
                let x = self.tx.speed[side];
                self.table.encode(x.speed, sp[side], &mut d);
                let raw = (ang[side] / 360.0 * 65536.0).round() as u32 % 65536;
                self.table
                    .encode(x.angle, raw as f64 * 360.0 / 65536.0, &mut d);
                self.table.encode(x.counter, c, &mut d);
                self.table.encode(x.status, 0.0, &mut d);
            }
            if n.drop_probability > 0.0 && self.uniform() < n.drop_probability {
                continue;
            }
            if following
                && ((k == 2 && self.follow.stale_speed_in)
                    || (self.follow.extra_drop_probability > 0.0
                        && self.uniform() < self.follow.extra_drop_probability))
            {
                continue;
            }
            let id = [TORQUE_IN, TORQUE_OUT, SPEED_IN, SPEED_OUT][k];
            out.push(SimItem::Frame(Direction::Rx, self.frame(id, t, d)));
        }
        // 50 Hz: commands out, drive and brake status in.
        let every = ((self.truth.rate_hz / 50.0).round() as u64).max(1);
        if self.tick.is_multiple_of(every) {
            let t = now + 5 * slot_ns;
            let enable = self.phase != Phase::Tare && self.phase != Phase::Done;
            let commands = [
                (DRIVE_CMD, self.act.drive, self.speed_set_rpm),
                (BRAKE_CMD, self.act.brake, self.torque_set_nm),
            ];
            let commands = if following { &[][..] } else { &commands[..] };
            for &(k, sigs, value) in commands {
                self.counters[k] = self.counters[k].wrapping_add(1);
                let d = sigs.encode(&self.table, value, enable, self.counters[k]);
                out.push(SimItem::Frame(Direction::Tx, self.frame(k, t, d)));
            }
            let f = self.follow;
            for (i, (k, sigs)) in [
                (DRIVE_STATUS, self.act.drive_status),
                (BRAKE_STATUS, self.act.brake_status),
            ]
            .into_iter()
            .enumerate()
            {
                self.counters[k] = self.counters[k].wrapping_add(1);
                let (state, fault) = match (following, k == DRIVE_STATUS) {
                    (false, _) => (u8::from(enable), 0),
                    (true, true) => (f.drive_state, f.drive_fault),
                    (true, false) => (f.brake_state, f.brake_fault),
                };
                let d = sigs.encode(&self.table, state, fault, self.counters[k]);
                out.push(SimItem::Frame(
                    Direction::Rx,
                    self.frame(k, t + (i as u64 + 1) * slot_ns / 2, d),
                ));
            }
        }
        self.advance_angles(w_in, w_out);
        Ok(())
    }
}
