//! The virtual rig: a seeded, deterministic physical simulation of the
//! Zhang–Tak stand that emits the reference rig's CAN frames at their real
//! rates, much faster than real time.
//!
//! Its ground truth (`Truth`, `TruthReport`) goes into recordings as
//! metadata for tests to compare against; the measurement path never reads it.

use std::f64::consts::PI;

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::config::{ModelOptions, Preset, RigConfig};
use crate::core::dbc::DecodeTable;
use crate::core::events::{Condition, RigEvent};
use crate::core::frame::{Direction, Frame};
use crate::core::plan::{plan_conditions, sweep_conditions};
use crate::core::protocol::{ActuatorSignals, TransducerSignals};
use crate::math::units::{NS_PER_S, S_PER_NS, rad_s_to_rpm, rpm_to_rad_s};
use crate::model::{EfficiencyModel, OperatingPoint, ZhangTak};

/// Bearing drag law of one shaft: T_b = c0 + c1·ω (ω in rad/s), fading to
/// zero at standstill (no drag without motion).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct DragLaw {
    pub c0_nm: f64,
    pub c1_nm_per_rad_s: f64,
}

impl DragLaw {
    pub fn torque_nm(&self, speed_rad_s: f64) -> f64 {
        (self.c0_nm + self.c1_nm_per_rad_s * speed_rad_s.abs()) * (speed_rad_s / 0.05).tanh()
    }
}

/// What the transducers add to the truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Noise {
    pub torque_sd_nm: f64,
    pub speed_sd_rpm: f64,
    pub angle_sd_deg: f64,
    pub zero_in_nm: f64,
    pub zero_out_nm: f64,
    /// Transducer ADC step; 0 leaves only the CAN signal's resolution.
    pub torque_lsb_nm: f64,
    /// Uniform receive-timestamp jitter, 0..jitter_ns.
    pub jitter_ns: u64,
    /// Probability that a transducer frame is lost on the bus.
    pub drop_probability: f64,
    /// Zero drift of both torque transducers over the plan.
    #[serde(default)]
    pub zero_drift_nm_per_h: f64,
}

impl Noise {
    pub fn none() -> Noise {
        Noise {
            torque_sd_nm: 0.0,
            speed_sd_rpm: 0.0,
            angle_sd_deg: 0.0,
            zero_in_nm: 0.0,
            zero_out_nm: 0.0,
            torque_lsb_nm: 0.0,
            jitter_ns: 0,
            drop_probability: 0.0,
            zero_drift_nm_per_h: 0.0,
        }
    }
    pub fn realistic() -> Noise {
        Noise {
            torque_sd_nm: 0.005,
            speed_sd_rpm: 0.05,
            angle_sd_deg: 0.02,
            zero_in_nm: 0.03,
            zero_out_nm: -0.02,
            torque_lsb_nm: 0.0005,
            jitter_ns: 20_000,
            drop_probability: 1e-4,
            zero_drift_nm_per_h: 0.002,
        }
    }
}

/// Tooth-mesh (polygonal) ripple, relative amplitudes at N_s1 per input revolution.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Ripple {
    pub torque_in: f64,
    pub torque_out: f64,
    pub speed_out: f64,
    pub phase_in_rad: f64,
    pub phase_out_rad: f64,
}

impl Default for Ripple {
    fn default() -> Self {
        Ripple {
            torque_in: 0.02,
            torque_out: 0.03,
            speed_out: 0.005,
            phase_in_rad: 0.3,
            phase_out_rad: 0.6,
        }
    }
}

/// The simulated rig's physics: what is true, whatever the measurement says.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Truth {
    pub seed: u64,
    /// The chain's true friction (μ1 = μ2) and damping, fed to Zhang–Tak.
    pub mu: f64,
    pub damping_ns_per_m: f64,
    pub preset: Preset,
    /// A loss the model does not have (churning, windage): a drag torque on
    /// the input sprocket, so measurement and model differ realistically.
    pub extra_drag_nm: f64,
    /// Run-to-run relative scatter of μ (lubricant, temperature).
    pub repeat_sd: f64,
    pub bearing_in: DragLaw,
    pub bearing_out: DragLaw,
    pub noise: Noise,
    pub ripple: Ripple,
    pub drive_tau_s: f64,
    pub brake_tau_s: f64,
    pub speed_ramp_rpm_per_s: f64,
    pub torque_ramp_nm_per_s: f64,
    pub rate_hz: f64,
    pub start_ns: u64,
    pub tare_s: f64,
    /// A status fault set in the middle of one run: (condition index, repeat).
    #[serde(default)]
    pub fault_run: Option<(u32, u32)>,
    /// The chain is off: the input shaft spins against its bearings alone
    /// and the output shaft stands still (the bearing-calibration sweep).
    #[serde(default)]
    pub chain_off: bool,
}

impl Truth {
    pub fn realistic(seed: u64, rate_hz: f64) -> Truth {
        Truth {
            seed,
            mu: 0.10,
            damping_ns_per_m: 50.0,
            preset: Preset::ZhangTak2020,
            extra_drag_nm: 0.02,
            repeat_sd: 0.03,
            bearing_in: DragLaw {
                c0_nm: 0.030,
                c1_nm_per_rad_s: 0.0015,
            },
            bearing_out: DragLaw {
                c0_nm: 0.025,
                c1_nm_per_rad_s: 0.0012,
            },
            noise: Noise::realistic(),
            ripple: Ripple::default(),
            drive_tau_s: 0.2,
            brake_tau_s: 0.05,
            speed_ramp_rpm_per_s: 60.0,
            torque_ramp_nm_per_s: 5.0,
            rate_hz,
            // 2026-01-01T00:00:00Z: a fixed epoch keeps recordings reproducible.
            start_ns: 1_767_225_600_000_000_000,
            tare_s: 2.0,
            fault_run: None,
            chain_off: false,
        }
    }

    /// No noise, no jitter, no drops, no run-to-run scatter: only physics.
    pub fn noise_free(seed: u64, rate_hz: f64) -> Truth {
        Truth {
            noise: Noise::none(),
            repeat_sd: 0.0,
            ..Truth::realistic(seed, rate_hz)
        }
    }
}

/// Ground truth of what was simulated, per condition and run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct TruthReport {
    pub conditions: Vec<ConditionTruth>,
    pub runs: Vec<RunTruth>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConditionTruth {
    pub condition: Condition,
    /// True η at the nominal point with the nominal μ.
    pub efficiency: f64,
    /// The Zhang–Tak prediction with the truth's μ and D alone (no extra loss).
    pub efficiency_model_part: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunTruth {
    pub condition_index: u32,
    pub repeat: u32,
    pub mu: f64,
    pub efficiency: f64,
}

/// One thing the virtual rig emits.
#[derive(Debug, Clone, PartialEq)]
pub enum SimItem {
    Frame(Direction, Frame),
    Event(u64, RigEvent),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Tare,
    Settle {
        cond: usize,
    },
    Run {
        cond: usize,
        repeat: u32,
    },
    RampDown,
    Done,
    /// Driven from outside (`chainrig rig-sim`): no schedule of its own.
    Follow,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actuator {
    Drive = 0,
    Brake = 1,
}

/// The virtual drive's own acceleration limit (follower mode): well above
/// the plan's ramps, so it only shows when the drive restarts.
pub const DRIVE_ACCEL_RPM_PER_S: f64 = 600.0;

/// The actuators' state when the rig follows DriveCommand and BrakeCommand
/// (the real-time `rig-sim`), and the faults injected into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowState {
    pub drive_enable: bool,
    pub speed_setpoint_rpm: f64,
    pub brake_enable: bool,
    pub torque_setpoint_nm: f64,
    /// DriveStatus/BrakeStatus `State` as sent (see `rig-sim`'s codes).
    pub drive_state: u8,
    pub brake_state: u8,
    pub drive_fault: u8,
    pub brake_fault: u8,
    /// TorqueIn status bit 1 (fault).
    pub sensor_fault: bool,
    /// TorqueIn status bit 0 (overload).
    pub sensor_overload: bool,
    /// SpeedIn frames stop.
    pub stale_speed_in: bool,
    /// ω_out/(ω_in·ratio): 1 normally; less when the chain skips or snaps.
    pub output_speed_factor: f64,
    pub offset_deg: f64,
    /// Transducer frames lost on top of the truth's noise.
    pub extra_drop_probability: f64,
}

impl Default for FollowState {
    fn default() -> Self {
        FollowState {
            drive_enable: false,
            speed_setpoint_rpm: 0.0,
            brake_enable: false,
            torque_setpoint_nm: 0.0,
            drive_state: 0,
            brake_state: 0,
            drive_fault: 0,
            brake_fault: 0,
            sensor_fault: false,
            sensor_overload: false,
            stale_speed_in: false,
            output_speed_factor: 1.0,
            offset_deg: 0.0,
            extra_drop_probability: 0.0,
        }
    }
}

/// The virtual rig running a test plan.
pub struct VirtualRig {
    truth: Truth,
    table: DecodeTable,
    act: ActuatorSignals,
    tx: TransducerSignals,
    ids: [u32; 8],
    conditions: Vec<Condition>,
    repeats: u32,
    run_len_ns: u64,
    settle_ns: u64,
    rng: Pcg64Mcg,
    dt_ns: u64,
    tick: u64,
    phase: Phase,
    phase_end_ns: u64,
    speed_set_rpm: f64,
    torque_set_nm: f64,
    target: (f64, f64),
    omega_in_rad_s: f64,
    brake_nm: f64,
    phi_in_rad: f64,
    phi_out_rad: f64,
    mu_run: f64,
    counters: [u8; 8],
    ratio: f64,
    geometry: crate::config::ChainGeometry,
    options: ModelOptions,
    report: TruthReport,
    fault_active: bool,
    rig_name: String,
    follow: FollowState,
    eta_cache: Option<((i64, i64, i64), f64)>,
}

/// Index in `ids`/`counters`: the transducers, the commands, the statuses.
const TORQUE_IN: usize = 0;
const TORQUE_OUT: usize = 1;
const SPEED_IN: usize = 2;
const SPEED_OUT: usize = 3;
const DRIVE_CMD: usize = 4;
const BRAKE_CMD: usize = 5;
const DRIVE_STATUS: usize = 6;
const BRAKE_STATUS: usize = 7;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("virtual rig: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error("virtual rig: {0}")]
    Model(#[from] crate::model::ModelError),
}

impl VirtualRig {
    pub fn new(
        config: &RigConfig,
        table: DecodeTable,
        truth: Truth,
    ) -> Result<VirtualRig, SimError> {
        let act = ActuatorSignals::bind(&table)?;
        let tx = TransducerSignals::bind(&table)?;
        let ids = [
            table.message_id(tx.torque[0].torque),
            table.message_id(tx.torque[1].torque),
            table.message_id(tx.speed[0].speed),
            table.message_id(tx.speed[1].speed),
            table.message_id(act.drive.setpoint),
            table.message_id(act.brake.setpoint),
            table.message_id(act.drive_status.state),
            table.message_id(act.brake_status.state),
        ];
        let mut geometry = config.chain.clone();
        geometry.mu1 = truth.mu;
        geometry.mu2 = truth.mu;
        let options = ModelOptions {
            preset: truth.preset,
            ..config.model
        };
        let conditions = plan_conditions(config);
        let mut rig = VirtualRig {
            rng: Pcg64Mcg::seed_from_u64(truth.seed),
            dt_ns: (NS_PER_S / truth.rate_hz).round() as u64,
            tick: 0,
            phase: Phase::Tare,
            phase_end_ns: truth.start_ns + (truth.tare_s * NS_PER_S) as u64,
            speed_set_rpm: 0.0,
            torque_set_nm: 0.0,
            target: (0.0, 0.0),
            omega_in_rad_s: 0.0,
            brake_nm: 0.0,
            phi_in_rad: 0.0,
            phi_out_rad: 0.0,
            mu_run: truth.mu,
            counters: [0; 8],
            ratio: config.speed_ratio(),
            repeats: config.plan.repeats,
            run_len_ns: (config.plan.run_length_s * NS_PER_S).round() as u64,
            settle_ns: (config.plan.settle_s * NS_PER_S).round() as u64,
            report: TruthReport::default(),
            fault_active: false,
            rig_name: config.rig.name.clone(),
            follow: FollowState::default(),
            eta_cache: None,
            geometry,
            options,
            conditions,
            table,
            act,
            tx,
            ids,
            truth,
        };
        for c in rig.conditions.clone() {
            if rig.truth.chain_off {
                break;
            }
            let (efficiency, efficiency_model_part) = rig.condition_efficiency(&c, rig.truth.mu)?;
            rig.report.conditions.push(ConditionTruth {
                condition: c,
                efficiency,
                efficiency_model_part,
            });
        }
        Ok(rig)
    }

    /// The bearing-calibration sweep with the chain off: the input shaft
    /// held at each speed of `speeds_rpm`, up then down ([`sweep_conditions`]), for `hold_s` after
    /// settling, each hold recorded as a run at zero torque.
    pub fn calibration_sweep(
        config: &RigConfig,
        table: DecodeTable,
        mut truth: Truth,
        speeds_rpm: &[f64],
        hold_s: f64,
    ) -> Result<VirtualRig, SimError> {
        truth.chain_off = true;
        let mut rig = VirtualRig::new(config, table, truth)?;
        rig.conditions = sweep_conditions(speeds_rpm, true);
        rig.repeats = 1;
        rig.run_len_ns = (hold_s * NS_PER_S).round() as u64;
        Ok(rig)
    }

    /// A rig with no schedule: it follows `follow_mut()`'s setpoints and
    /// emits transducer and status frames, but no commands and no events.
    pub fn follower(
        config: &RigConfig,
        table: DecodeTable,
        truth: Truth,
    ) -> Result<VirtualRig, SimError> {
        let mut rig = VirtualRig::new(config, table, truth)?;
        rig.phase = Phase::Follow;
        Ok(rig)
    }

    pub fn follow_mut(&mut self) -> &mut FollowState {
        &mut self.follow
    }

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

    pub fn follow(&self) -> &FollowState {
        &self.follow
    }

    /// Input shaft speed as simulated (what the encoder would read without noise).
    pub fn speed_in_rpm(&self) -> f64 {
        rad_s_to_rpm(self.omega_in_rad_s)
    }

    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    pub fn report(&self) -> &TruthReport {
        &self.report
    }

    pub fn now_ns(&self) -> u64 {
        self.truth.start_ns + self.tick * self.dt_ns
    }

    /// True efficiency at a condition's nominal point with friction `mu`:
    /// the brake's torque plus the output bearings' drag reaches the sprocket.
    fn condition_efficiency(&self, c: &Condition, mu: f64) -> Result<(f64, f64), SimError> {
        let drag_out = self
            .truth
            .bearing_out
            .torque_nm(rpm_to_rad_s(c.speed_rpm) * self.ratio);
        self.true_efficiency(
            c.speed_rpm,
            c.torque_nm + drag_out,
            c.offset_deg.unwrap_or(0.0),
            mu,
        )
    }

    /// True efficiency at an operating point: Zhang–Tak with the truth's μ
    /// and D, plus the extra drag. Returns (η, η of the model part alone).
    fn true_efficiency(
        &self,
        speed_in_rpm: f64,
        torque_out_s_nm: f64,
        offset_deg: f64,
        mu: f64,
    ) -> Result<(f64, f64), SimError> {
        let mut g = self.geometry.clone();
        g.mu1 = mu;
        g.mu2 = mu;
        let model = ZhangTak {
            geometry: g,
            options: self.options,
        };
        let p = model.predict(&OperatingPoint {
            speed_in_rpm,
            torque_out_nm: torque_out_s_nm,
            offset_deg,
            damping_ns_per_m: self.truth.damping_ns_per_m,
            torque_in_nm: None,
        })?;
        let omega_in = rpm_to_rad_s(speed_in_rpm);
        let p_out = torque_out_s_nm * omega_in * self.ratio;
        let p_in = p_out / p.efficiency + self.truth.extra_drag_nm * omega_in;
        Ok((p_out / p_in, p.efficiency))
    }

    /// The real-time rig evaluates the model at most once per 0.01 rpm and
    /// 0.1 mN·m of change: it must keep up with a full bus on a small machine.
    fn follower_efficiency(
        &mut self,
        speed_in_rpm: f64,
        torque_out_s_nm: f64,
        offset_deg: f64,
    ) -> Result<f64, SimError> {
        let key = (
            (speed_in_rpm * 100.0).round() as i64,
            (torque_out_s_nm * 1e4).round() as i64,
            (offset_deg * 1e3).round() as i64,
        );
        if let Some((k, eta)) = self.eta_cache
            && k == key
        {
            return Ok(eta);
        }
        let (eta, _) =
            self.true_efficiency(speed_in_rpm, torque_out_s_nm, offset_deg, self.mu_run)?;
        self.eta_cache = Some((key, eta));
        Ok(eta)
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    fn uniform(&mut self) -> f64 {
        use rand::RngExt;
        self.rng.random::<f64>()
    }

    fn enter(&mut self, phase: Phase, out: &mut Vec<SimItem>) -> Result<(), SimError> {
        let now = self.now_ns();
        self.phase = phase;
        match phase {
            Phase::Tare | Phase::Done | Phase::Follow => {}
            Phase::Settle { cond } => {
                let c = self.conditions[cond];
                let prev = self.target;
                if self.truth.chain_off && cond == 0 {
                    out.push(SimItem::Event(
                        now,
                        RigEvent::Prompt {
                            message: "Take the chain off and confirm: bearing calibration sweep"
                                .into(),
                        },
                    ));
                } else if !self.truth.chain_off
                    && (cond == 0 || self.conditions[cond - 1].offset_deg != c.offset_deg)
                {
                    out.push(SimItem::Event(
                        now,
                        RigEvent::Prompt {
                            message: format!(
                                "Set the lateral offset to {}° and confirm",
                                c.offset_deg.unwrap_or(0.0)
                            ),
                        },
                    ));
                }
                out.push(SimItem::Event(
                    now,
                    RigEvent::ConditionStart { condition: c },
                ));
                self.target = (c.speed_rpm, c.torque_nm);
                let ramp_s = ((c.speed_rpm - prev.0).abs() / self.truth.speed_ramp_rpm_per_s)
                    .max((c.torque_nm - prev.1).abs() / self.truth.torque_ramp_nm_per_s);
                self.phase_end_ns = now + (ramp_s * NS_PER_S) as u64 + self.settle_ns;
            }
            Phase::Run { cond, repeat } => {
                let c = self.conditions[cond];
                if repeat == 0 {
                    out.push(SimItem::Event(
                        now,
                        RigEvent::SteadyReached { condition: c },
                    ));
                }
                self.mu_run = self.truth.mu * (1.0 + self.truth.repeat_sd * self.normal());
                let (efficiency, _) = if self.truth.chain_off {
                    (f64::NAN, f64::NAN)
                } else {
                    self.condition_efficiency(&c, self.mu_run)?
                };
                self.report.runs.push(RunTruth {
                    condition_index: c.index,
                    repeat,
                    mu: self.mu_run,
                    efficiency,
                });
                out.push(SimItem::Event(
                    now,
                    RigEvent::RunStart {
                        condition: c,
                        repeat,
                    },
                ));
                self.phase_end_ns = now + self.run_len_ns;
            }
            Phase::RampDown => {
                self.target = (0.0, 0.0);
                out.push(SimItem::Event(now, RigEvent::PlanEnd { completed: true }));
                let ramp_s = (self.speed_set_rpm / self.truth.speed_ramp_rpm_per_s)
                    .max(self.torque_set_nm / self.truth.torque_ramp_nm_per_s);
                // Then stand still, settled, as long as the tare did: the zero re-check.
                self.phase_end_ns = now + ((ramp_s + 3.0 + self.truth.tare_s) * NS_PER_S) as u64;
            }
        }
        Ok(())
    }

    /// Advance one transducer period. Returns false when the plan is done.
    pub fn step(&mut self, out: &mut Vec<SimItem>) -> Result<bool, SimError> {
        let now = self.now_ns();
        if self.phase == Phase::Follow {
            self.fault_active = self.follow.sensor_fault;
            self.physics();
            self.emit(now, out)?;
            self.tick += 1;
            return Ok(true);
        }
        if self.tick == 0 {
            out.push(SimItem::Event(
                now,
                RigEvent::PlanStart {
                    rig: self.rig_name.clone(),
                    conditions: self.conditions.len() as u32,
                    repeats: self.repeats,
                    run_length_s: self.run_len_ns as f64 * S_PER_NS,
                },
            ));
        }
        if now >= self.phase_end_ns {
            match self.phase {
                Phase::Tare => self.enter(Phase::Settle { cond: 0 }, out)?,
                Phase::Settle { cond } => self.enter(Phase::Run { cond, repeat: 0 }, out)?,
                Phase::Run { cond, repeat } => {
                    let c = self.conditions[cond];
                    out.push(SimItem::Event(
                        now,
                        RigEvent::RunEnd {
                            condition: c,
                            repeat,
                        },
                    ));
                    if repeat + 1 < self.repeats {
                        self.enter(
                            Phase::Run {
                                cond,
                                repeat: repeat + 1,
                            },
                            out,
                        )?;
                    } else if cond + 1 < self.conditions.len() {
                        self.enter(Phase::Settle { cond: cond + 1 }, out)?;
                    } else {
                        self.enter(Phase::RampDown, out)?;
                    }
                }
                Phase::RampDown => {
                    self.enter(Phase::Done, out)?;
                    return Ok(false);
                }
                Phase::Done | Phase::Follow => return Ok(false),
            }
        }
        self.fault_active = match (self.phase, self.truth.fault_run) {
            (Phase::Run { cond, repeat }, Some((fc, fr))) => {
                let mid = self.phase_end_ns - self.run_len_ns / 2;
                cond as u32 == fc && repeat == fr && now >= mid && now < mid + 100_000_000
            }
            _ => false,
        };
        self.physics();
        self.emit(now, out)?;
        self.tick += 1;
        Ok(true)
    }

    fn physics(&mut self) {
        let dt = self.dt_ns as f64 * S_PER_NS;
        let t = &self.truth;
        let ramp = |set: &mut f64, target: f64, rate: f64| {
            let step = rate * dt;
            *set += (target - *set).clamp(-step, step);
        };
        if self.phase == Phase::Follow {
            // The commander ramps; the drive and brake only lag, and the
            // drive accelerates no faster than its own limit, so one that
            // comes back on a fresh enable ramps up from rest.
            let f = &self.follow;
            if f.drive_enable {
                let target = f.speed_setpoint_rpm;
                if target > self.speed_set_rpm {
                    ramp(&mut self.speed_set_rpm, target, DRIVE_ACCEL_RPM_PER_S);
                } else {
                    self.speed_set_rpm = target;
                }
            } else {
                self.speed_set_rpm = 0.0;
            }
            self.torque_set_nm = if f.brake_enable {
                f.torque_setpoint_nm
            } else {
                0.0
            };
        } else {
            ramp(
                &mut self.speed_set_rpm,
                self.target.0,
                t.speed_ramp_rpm_per_s,
            );
            ramp(
                &mut self.torque_set_nm,
                self.target.1,
                t.torque_ramp_nm_per_s,
            );
        }
        let w_set = rpm_to_rad_s(self.speed_set_rpm);
        self.omega_in_rad_s += (w_set - self.omega_in_rad_s) * (1.0 - (-dt / t.drive_tau_s).exp());
        self.brake_nm += (self.torque_set_nm - self.brake_nm) * (1.0 - (-dt / t.brake_tau_s).exp());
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

    fn emit(&mut self, now: u64, out: &mut Vec<SimItem>) -> Result<(), SimError> {
        let following = self.phase == Phase::Follow;
        let dt = self.dt_ns as f64 * S_PER_NS;
        let w_in = self.omega_in_rad_s;
        let x = self.geometry.n_s1 as f64 * self.phi_in_rad;
        let rp = self.truth.ripple.clone();
        let chain = if self.truth.chain_off { 0.0 } else { 1.0 };
        let w_out_mean = w_in * self.ratio * self.follow.output_speed_factor * chain;
        let w_out = w_out_mean * (1.0 + rp.speed_out * x.sin());
        // True sprocket torques. The input torque is set so that the power
        // balance over a mesh period is exactly η: the mean of
        // T_out,s·ω_out includes the ripple cross term and the drag's ω².
        let tb_out_mean = self.truth.bearing_out.torque_nm(w_out_mean);
        let p_out_s = self.brake_nm
            * w_out_mean
            * (1.0 + 0.5 * rp.torque_out * rp.speed_out * rp.phase_out_rad.cos())
            + self.truth.bearing_out.c0_nm * w_out_mean * (w_out_mean / 0.05).tanh()
            + self.truth.bearing_out.c1_nm_per_rad_s
                * w_out_mean
                * w_out_mean
                * (1.0 + 0.5 * rp.speed_out * rp.speed_out)
                * (w_out_mean / 0.05).tanh();
        let speed_rpm = rad_s_to_rpm(w_in);
        let offset = match self.phase {
            Phase::Settle { cond } | Phase::Run { cond, .. } => {
                self.conditions[cond].offset_deg.unwrap_or(0.0)
            }
            Phase::Follow => self.follow.offset_deg,
            _ => 0.0,
        };
        let t_out_s_mean = self.brake_nm + tb_out_mean;
        let t_in_s = if self.truth.chain_off {
            0.0
        } else if t_out_s_mean > 1e-6 && speed_rpm > 1e-3 {
            let eta = if following {
                self.follower_efficiency(speed_rpm, t_out_s_mean, offset)?
            } else {
                self.true_efficiency(speed_rpm, t_out_s_mean, offset, self.mu_run)?
                    .0
            };
            p_out_s / (eta * w_in)
        } else {
            t_out_s_mean * self.ratio
        };
        // Mesh ripple needs a chain in mesh.
        let t_in_meas = (t_in_s + self.truth.bearing_in.torque_nm(w_in))
            * (1.0 + chain * rp.torque_in * (x + rp.phase_in_rad).sin());
        let t_out_meas = self.brake_nm * (1.0 + rp.torque_out * (x + rp.phase_out_rad).sin());

        let n = self.truth.noise.clone();
        let quant = |v: f64| {
            if n.torque_lsb_nm > 0.0 {
                (v / n.torque_lsb_nm).round() * n.torque_lsb_nm
            } else {
                v
            }
        };
        let drift = n.zero_drift_nm_per_h * (now - self.truth.start_ns) as f64 / 3.6e12;
        let tq = [
            quant(t_in_meas + n.zero_in_nm + drift + n.torque_sd_nm * self.normal()),
            quant(t_out_meas + n.zero_out_nm + drift + n.torque_sd_nm * self.normal()),
        ];
        let sp = [
            speed_rpm + n.speed_sd_rpm * self.normal(),
            rad_s_to_rpm(w_out) + n.speed_sd_rpm * self.normal(),
        ];
        let ang = [
            (self.phi_in_rad.to_degrees() + n.angle_sd_deg * self.normal()).rem_euclid(360.0),
            (self.phi_out_rad.to_degrees() + n.angle_sd_deg * self.normal()).rem_euclid(360.0),
        ];
        let status = (if self.fault_active { 2.0 } else { 0.0 })
            + (if self.follow.sensor_overload {
                1.0
            } else {
                0.0
            });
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
        self.phi_in_rad =
            (self.phi_in_rad + w_in * dt).rem_euclid(2.0 * PI * self.geometry.n_s2 as f64);
        self.phi_out_rad = (self.phi_out_rad + w_out * dt).rem_euclid(2.0 * PI);
        Ok(())
    }
}
