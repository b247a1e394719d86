//! One run: the energy ratio over the steady window, trimmed to whole
//! input-shaft revolutions, with the run's validity and Type-B budget.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::core::events::Condition;
use crate::math::filter::{Sos, ZeroPhase};
use crate::math::units::{S_PER_NS, ns_to_s};

/// Step of the filtered efficiency series (100 Hz).
pub const SERIES_PERIOD_NS: u64 = 10_000_000;

/// One instant after tare and bearing correction: what the analysis integrates.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Corrected {
    /// Time of the sample: the frames' timestamp, ns since the Unix epoch.
    pub t_ns: u64,
    /// Transducer readings after tare.
    pub torque_in_meas_nm: f64,
    /// Output torque transducer reading after tare, N·m.
    pub torque_out_meas_nm: f64,
    /// At the sprockets: bearing loss removed.
    pub torque_in_s_nm: f64,
    /// Output sprocket torque: the tared reading plus the output bearings'
    /// drag (the brake side reads less than the sprocket gives), N·m.
    pub torque_out_s_nm: f64,
    /// Input shaft speed, rad/s.
    pub speed_in_rad_s: f64,
    /// Output shaft speed, rad/s.
    pub speed_out_rad_s: f64,
    /// Input shaft speed, rpm.
    pub speed_in_rpm: f64,
    /// Output shaft speed, rpm.
    pub speed_out_rpm: f64,
    /// Input shaft encoder angle, degrees; whole revolutions are counted from it.
    pub angle_in_deg: f64,
    /// The sample's status bits (`samples::OVERLOAD`, `FAULT`, `STALE`).
    pub status: u8,
}

/// Why a run is flagged. Those marked "kept valid" do not exclude it.
#[derive(
    Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, PartialOrd, Ord, Hash, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    /// A transducer's status reported a fault during the run.
    SensorFault,
    /// A transducer's status reported an overload during the run.
    Overload,
    /// A message lost more than `validity.max_lost_frames_percent` of its
    /// frames (by its rolling counter).
    LostFrames,
    /// A role went silent beyond `validity.stale_timeout_ms`, or the data had a hole.
    Stale,
    /// A block's ω_out/ω_in left the tooth ratio by more than `validity.ratio_tolerance_percent`.
    SpeedRatio,
    /// A block's mean speed or torque left the steady band around the run's reference.
    OutOfBand,
    /// Not one whole input revolution: the efficiency is over a partial window.
    TooShort,
    /// The run was cut short by an abort or a discarding event.
    Aborted,
    /// Kept valid: the bearing calibration does not cover the run's speed.
    Extrapolated,
    /// Kept valid: no bearing calibration was applied.
    NoBearingCorrection,
    /// Kept valid: no standstill to take the torque zero from.
    NoTare,
    /// Kept valid: the bearing calibration is older than the configured age.
    CalibrationOld,
    /// On the plan: the torque zero moved beyond its limit between start and end.
    ZeroDrift,
}

impl Flag {
    /// Whether the flag makes the run invalid (all but the "kept valid" ones and `ZeroDrift`).
    pub fn invalidates(self) -> bool {
        !matches!(
            self,
            Flag::Extrapolated
                | Flag::NoBearingCorrection
                | Flag::NoTare
                | Flag::CalibrationOld
                | Flag::ZeroDrift
        )
    }
    /// The flag's snake-case name, as results and reports spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            Flag::SensorFault => "sensor_fault",
            Flag::Overload => "overload",
            Flag::LostFrames => "lost_frames",
            Flag::Stale => "stale",
            Flag::SpeedRatio => "speed_ratio",
            Flag::OutOfBand => "out_of_band",
            Flag::TooShort => "too_short",
            Flag::Aborted => "aborted",
            Flag::Extrapolated => "extrapolated",
            Flag::NoBearingCorrection => "no_bearing_correction",
            Flag::NoTare => "no_tare",
            Flag::CalibrationOld => "calibration_old",
            Flag::ZeroDrift => "zero_drift",
        }
    }
}

/// How a run's boundaries were found.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Segmentation {
    /// Run start/end events in the recording drove it.
    Events,
    /// No events: plateaus found by steady-state detection.
    SteadyState,
}

/// The result of one run, as written to `runs.csv`, `results.json` and `/rig/results`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct RunResult {
    /// The condition (set point) the run belongs to.
    pub condition: Condition,
    /// Repeat number within the condition.
    pub repeat: u32,
    /// Whether events or steady-state detection delimited the run.
    pub segmentation: Segmentation,
    /// Start of the run, s since the session's first frame.
    pub t_start_s: f64,
    /// End of the whole-revolution window, s since the session's first frame.
    pub t_end_s: f64,
    /// Length of the whole-revolution window.
    pub window_s: f64,
    /// Whole input-shaft revolutions in the window.
    pub revolutions: u32,
    /// Samples (transducer cycles) in the window.
    pub samples: u64,
    /// Energy ratio ∫T_out,s·ω_out dt / ∫T_in,s·ω_in dt over the window.
    pub efficiency: f64,
    /// Diagnostic: the same without bearing correction.
    pub efficiency_uncorrected: f64,
    /// Diagnostic: the mean of instantaneous power ratios (biased under ripple).
    pub efficiency_mean_of_ratios: f64,
    /// Time-weighted mean input shaft speed over the window, rpm.
    pub speed_in_rpm: f64,
    /// Time-weighted mean output shaft speed over the window, rpm.
    pub speed_out_rpm: f64,
    /// Mean input sprocket torque (tared, bearing-corrected) over the window, N·m.
    pub torque_in_nm: f64,
    /// Mean output sprocket torque (tared, bearing-corrected) over the window, N·m.
    pub torque_out_nm: f64,
    /// Mean input torque transducer reading after tare, without bearing correction, N·m.
    pub torque_in_meas_nm: f64,
    /// Mean output torque transducer reading after tare, without bearing correction, N·m.
    pub torque_out_meas_nm: f64,
    /// Mean input sprocket power: input energy over the window's length, W.
    pub power_in_w: f64,
    /// Mean output sprocket power: output energy over the window's length, W.
    pub power_out_w: f64,
    /// Type-B standard uncertainties of η (fraction) from the transducers
    /// and from the bearing-loss fit.
    pub u_transducer: f64,
    /// Type-B standard uncertainty of η (fraction) from the bearing-loss fit.
    pub u_bearing: f64,
    /// Frames the rolling counters say were lost during the run, all bound messages together.
    pub lost_frames: u64,
    /// Frames received during the run, all bound messages together.
    pub frames: u64,
    /// The bearing calibration applied: `name sha256:<hex>`.
    pub bearing_calibration: Option<String>,
    /// No invalidating flag, and a finite efficiency.
    pub valid: bool,
    /// Every flag the run carries, sorted, each once.
    pub flags: Vec<Flag>,
    /// The zero-phase 10 Hz Butterworth efficiency series at 100 Hz, for plots.
    #[serde(skip)]
    pub series: Vec<(f64, f64)>,
    /// What `series` is made from, when the session hands that out instead
    /// (`Session::defer_series`): the caller makes the series with
    /// [`SeriesMaker`], on a thread of its own if it likes.
    #[serde(skip)]
    pub series_samples: Option<Box<SeriesSamples>>,
}

/// A finished run's per-sample sprocket powers and the filter: all its
/// filtered series is made from. The zero-phase filter over them is the
/// costliest step per run, so a caller that writes series.csv can make the
/// series away from the thread that feeds the session; the bits are the
/// same wherever [`SeriesMaker::make`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesSamples {
    /// (t s since the epoch, P_in,s W, P_out,s W), one per sample of the run.
    pub powers: Vec<(f64, f64, f64)>,
    /// The session's first frame (s): series times count from it, as run times do.
    pub origin_s: f64,
    /// The efficiency filter for the transducer rate.
    pub sos: Sos,
}

/// Makes filtered series, reusing its buffers from run to run.
#[derive(Debug, Clone, Default)]
pub struct SeriesMaker {
    zero_phase: ZeroPhase,
    /// The filtered (P_in, P_out) per sample.
    filtered: Vec<[f64; 2]>,
}

impl SeriesMaker {
    /// A maker with empty buffers.
    pub fn new() -> SeriesMaker {
        SeriesMaker::default()
    }

    /// The zero-phase filtered η = P_out/P_in at the first sample at or after
    /// each [`SERIES_PERIOD_NS`] step, appended to `out` with times since
    /// `origin_s`. A run too short for the filter's edge padding gets no
    /// series (its η stands).
    pub fn make_into(
        &mut self,
        sos: &Sos,
        powers: &[(f64, f64, f64)],
        origin_s: f64,
        out: &mut Vec<(f64, f64)>,
    ) {
        let f = &mut self.filtered;
        if self
            .zero_phase
            .filtfilt_pair(sos, powers, |p| [p.1, p.2], f)
            .is_err()
        {
            return;
        }
        let start = out.len();
        let mut next = f64::NEG_INFINITY;
        for (p, &[fi, fo]) in powers.iter().zip(f.iter()) {
            if p.0 >= next {
                next = p.0 + SERIES_PERIOD_NS as f64 * S_PER_NS;
                out.push((p.0, if fi.abs() > 1e-9 { fo / fi } else { f64::NAN }));
            }
        }
        for p in &mut out[start..] {
            p.0 -= origin_s;
        }
    }

    /// [`make_into`](Self::make_into) for a run's [`SeriesSamples`], into
    /// `out` (cleared first).
    pub fn make(&mut self, s: &SeriesSamples, out: &mut Vec<(f64, f64)>) {
        out.clear();
        self.make_into(&s.sos, &s.powers, s.origin_s, out);
    }
}

/// Time-weighted sums; copied at each whole revolution so the window can be
/// cut there without keeping samples.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    t_ns: u64,
    duration_s: f64,
    energy_in_j: f64,
    energy_out_j: f64,
    energy_in_meas_j: f64,
    energy_out_meas_j: f64,
    speed_in: f64,
    speed_out: f64,
    torque_in_s: f64,
    torque_out_s: f64,
    torque_in_meas: f64,
    torque_out_meas: f64,
    ratio_sum: f64,
    ratio_n: u64,
    samples: u64,
}

impl Sums {
    fn lerp(a: &Sums, b: &Sums, f: f64) -> Sums {
        let l = |x: f64, y: f64| x + (y - x) * f;
        Sums {
            t_ns: a.t_ns + ((b.t_ns - a.t_ns) as f64 * f).round() as u64,
            duration_s: l(a.duration_s, b.duration_s),
            energy_in_j: l(a.energy_in_j, b.energy_in_j),
            energy_out_j: l(a.energy_out_j, b.energy_out_j),
            energy_in_meas_j: l(a.energy_in_meas_j, b.energy_in_meas_j),
            energy_out_meas_j: l(a.energy_out_meas_j, b.energy_out_meas_j),
            speed_in: l(a.speed_in, b.speed_in),
            speed_out: l(a.speed_out, b.speed_out),
            torque_in_s: l(a.torque_in_s, b.torque_in_s),
            torque_out_s: l(a.torque_out_s, b.torque_out_s),
            torque_in_meas: l(a.torque_in_meas, b.torque_in_meas),
            torque_out_meas: l(a.torque_out_meas, b.torque_out_meas),
            ratio_sum: b.ratio_sum,
            ratio_n: b.ratio_n,
            samples: b.samples,
        }
    }
}

/// Block means for band and ratio checks.
#[derive(Debug, Clone, Copy, Default)]
struct Block {
    start_ns: u64,
    n: u64,
    speed_in_rpm: f64,
    speed_out_rpm: f64,
    torque_in_nm: f64,
    torque_out_nm: f64,
}

/// The Type-B budget of a finished run: (u_transducer, u_bearing, extra flags).
pub type BudgetFn<'a> = dyn Fn(&RunResult) -> (f64, f64, Vec<Flag>) + 'a;

/// Settings a run needs, fixed for a campaign.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// Length of a band- and ratio-check block, ns (`steady.block_s`).
    pub block_ns: u64,
    /// A gap between samples longer than this makes the run stale, ns
    /// (`validity.stale_timeout_ms`).
    pub stale_ns: u64,
    /// Tooth ratio ω_out/ω_in the chain enforces.
    pub ratio: f64,
    /// Allowed relative departure of a block's speed ratio from `ratio`, fraction.
    pub ratio_tolerance: f64,
    /// Share of a message's frames that may be lost before the run is flagged, fraction.
    pub max_lost_fraction: f64,
    /// Speed band: (absolute rpm, relative fraction); the larger one applies.
    pub speed_band: (f64, f64),
    /// Torque band: (absolute N·m, relative fraction); the larger one applies.
    pub torque_band: (f64, f64),
    /// Nominal transducer frame rate, Hz.
    pub sample_rate_hz: f64,
    /// The shaft a run's torque set point is on when events bound the run
    /// (`[events] torque_shaft`); steady-state runs hold the output torque.
    pub event_torque_shaft: crate::config::TorqueShaft,
}

impl RunSettings {
    fn speed_band(&self, rpm: f64) -> f64 {
        self.speed_band.0.max(rpm.abs() * self.speed_band.1)
    }
    fn torque_band(&self, nm: f64) -> f64 {
        self.torque_band.0.max(nm.abs() * self.torque_band.1)
    }
}

/// Accumulates one run. Reused across runs: `start` resets it without
/// giving back its buffers, so a campaign allocates only for its first run.
#[derive(Debug, Clone)]
pub struct RunAccumulator {
    active: bool,
    condition: Condition,
    repeat: u32,
    segmentation: Segmentation,
    reference: (f64, f64),
    first: Option<Corrected>,
    prev: Corrected,
    unwrapped_deg: f64,
    revs: u32,
    sums: Sums,
    at_rev: Sums,
    block: Block,
    status: u8,
    stale: bool,
    out_of_band: bool,
    ratio_bad: bool,
    lost_at_start: crate::core::samples::LostCounts,
    /// (t s, P_in,s W, P_out,s W) for the filtered series.
    powers: Vec<(f64, f64, f64)>,
    /// Whether runs keep `powers` and make the series (kept across runs).
    series: bool,
}

impl Default for RunAccumulator {
    fn default() -> Self {
        RunAccumulator {
            active: false,
            condition: Condition {
                index: 0,
                speed_rpm: 0.0,
                torque_nm: 0.0,
                offset_deg: None,
            },
            repeat: 0,
            segmentation: Segmentation::Events,
            reference: (0.0, 0.0),
            first: None,
            prev: Corrected::default(),
            unwrapped_deg: 0.0,
            revs: 0,
            sums: Sums::default(),
            at_rev: Sums::default(),
            block: Block::default(),
            status: 0,
            stale: false,
            out_of_band: false,
            ratio_bad: false,
            lost_at_start: [(0, 0); crate::core::samples::MAX_BINDINGS],
            powers: Vec::new(),
            series: true,
        }
    }
}

impl RunAccumulator {
    /// Whether a run is being accumulated.
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// The condition of the run in progress (or the last one).
    pub fn condition(&self) -> &Condition {
        &self.condition
    }

    /// The repeat number of the run in progress (or the last one).
    pub fn repeat(&self) -> u32 {
        self.repeat
    }

    /// Without the series nobody reads, a run keeps no per-sample powers
    /// and [`finish`](Self::finish) does not filter them.
    pub fn set_series(&mut self, on: bool) {
        self.series = on;
    }

    /// Begin a run. `reference` is (speed rpm, torque N·m) the band checks
    /// hold the run to, the torque on the shaft
    /// [`RunSettings::event_torque_shaft`] names for event-bound runs; `lost` is the decoder's (lost, received) now.
    pub fn start(
        &mut self,
        condition: Condition,
        repeat: u32,
        segmentation: Segmentation,
        reference: (f64, f64),
        lost: crate::core::samples::LostCounts,
        expected_samples: usize,
    ) {
        let powers = std::mem::take(&mut self.powers);
        *self = RunAccumulator {
            active: true,
            condition,
            repeat,
            segmentation,
            reference,
            lost_at_start: lost,
            powers,
            series: self.series,
            ..RunAccumulator::default()
        };
        self.powers.clear();
        if self.series {
            self.powers.reserve(expected_samples);
        }
    }

    /// Drop the run in progress (not a run after all), keeping the buffers.
    pub fn cancel(&mut self) {
        self.active = false;
    }

    /// Mark the run stale (a transducer went silent); checked by the caller per frame.
    pub fn mark_stale(&mut self) {
        if self.active {
            self.stale = true;
        }
    }

    /// Time of the run's latest sample, ns; None before its first.
    pub fn last_t_ns(&self) -> Option<u64> {
        self.first.map(|_| self.prev.t_ns)
    }

    /// Adds one corrected sample: energies and means by the trapezoidal rule,
    /// whole-revolution snapshots, block checks. Ignored while no run is active.
    #[inline]
    pub fn on_sample(&mut self, c: &Corrected, settings: &RunSettings) {
        if !self.active {
            return;
        }
        self.status |= c.status;
        let p_in = c.torque_in_s_nm * c.speed_in_rad_s;
        let p_out = c.torque_out_s_nm * c.speed_out_rad_s;
        if self.series {
            self.powers.push((ns_to_s(c.t_ns), p_in, p_out));
        }
        if p_in.abs() > f64::EPSILON {
            self.sums.ratio_sum += p_out / p_in;
            self.sums.ratio_n += 1;
        }
        self.sums.samples += 1;
        if self.first.is_none() {
            self.first = Some(*c);
            self.prev = *c;
            self.sums.t_ns = c.t_ns;
            self.at_rev = self.sums;
            self.block = Block {
                start_ns: c.t_ns,
                ..Block::default()
            };
            return;
        }
        let p = self.prev;
        let dt_ns = c.t_ns.saturating_sub(p.t_ns);
        if dt_ns > settings.stale_ns {
            // A hole in the data: do not bridge it with a straight line.
            self.stale = true;
        } else {
            let dt = dt_ns as f64 * S_PER_NS;
            let tr = |a: f64, b: f64| 0.5 * (a + b) * dt;
            let before = self.sums;
            let s = &mut self.sums;
            s.t_ns = c.t_ns;
            s.duration_s += dt;
            s.energy_in_j += tr(p.torque_in_s_nm * p.speed_in_rad_s, p_in);
            s.energy_out_j += tr(p.torque_out_s_nm * p.speed_out_rad_s, p_out);
            s.energy_in_meas_j += tr(
                p.torque_in_meas_nm * p.speed_in_rad_s,
                c.torque_in_meas_nm * c.speed_in_rad_s,
            );
            s.energy_out_meas_j += tr(
                p.torque_out_meas_nm * p.speed_out_rad_s,
                c.torque_out_meas_nm * c.speed_out_rad_s,
            );
            s.speed_in += tr(p.speed_in_rpm, c.speed_in_rpm);
            s.speed_out += tr(p.speed_out_rpm, c.speed_out_rpm);
            s.torque_in_s += tr(p.torque_in_s_nm, c.torque_in_s_nm);
            s.torque_out_s += tr(p.torque_out_s_nm, c.torque_out_s_nm);
            s.torque_in_meas += tr(p.torque_in_meas_nm, c.torque_in_meas_nm);
            s.torque_out_meas += tr(p.torque_out_meas_nm, c.torque_out_meas_nm);
            // Whole revolutions of the input shaft from the encoder angle:
            // the mesh ripple then spans whole tooth periods and averages out.
            let mut d = c.angle_in_deg - p.angle_in_deg;
            d -= 360.0 * crate::math::units::round(d / 360.0);
            let before_deg = self.unwrapped_deg;
            self.unwrapped_deg += d;
            let target = (self.revs + 1) as f64 * 360.0;
            if self.unwrapped_deg.abs() >= target && d != 0.0 {
                let f = ((target - before_deg.abs()) / d.abs()).clamp(0.0, 1.0);
                self.revs += 1;
                self.at_rev = Sums::lerp(&before, &self.sums, f);
            }
        }
        self.prev = *c;
        self.on_block(c, settings);
    }

    fn on_block(&mut self, c: &Corrected, settings: &RunSettings) {
        let b = &mut self.block;
        b.n += 1;
        b.speed_in_rpm += c.speed_in_rpm;
        b.speed_out_rpm += c.speed_out_rpm;
        b.torque_in_nm += c.torque_in_meas_nm;
        b.torque_out_nm += c.torque_out_meas_nm;
        if c.t_ns.saturating_sub(b.start_ns) + 1 < settings.block_ns {
            return;
        }
        let n = b.n as f64;
        let (si, so) = (b.speed_in_rpm / n, b.speed_out_rpm / n);
        let held = match (self.segmentation, settings.event_torque_shaft) {
            (Segmentation::Events, crate::config::TorqueShaft::Input) => b.torque_in_nm,
            _ => b.torque_out_nm,
        };
        let to = held / n;
        *b = Block {
            start_ns: c.t_ns,
            ..Block::default()
        };
        if si.abs() > f64::EPSILON {
            let r = so / si;
            if ((r - settings.ratio) / settings.ratio).abs() > settings.ratio_tolerance {
                self.ratio_bad = true;
            }
        }
        let (rs, rt) = self.reference;
        if (si - rs).abs() > settings.speed_band(rs) || (to - rt).abs() > settings.torque_band(rt) {
            self.out_of_band = true;
        }
    }

    /// The finished run's (t s, P_in,s W, P_out,s W) samples, handed over
    /// whole (the next run starts a buffer of its own).
    pub fn take_powers(&mut self) -> Vec<(f64, f64, f64)> {
        std::mem::take(&mut self.powers)
    }

    /// The (t s, P_in,s W, P_out,s W) samples of the run, if it keeps them.
    pub fn powers(&self) -> Option<&[(f64, f64, f64)]> {
        self.series.then_some(&self.powers[..])
    }

    /// Close the run. `extra_flags` come from the pipeline (tare, bearings).
    /// The series is the caller's to make from [`powers`](Self::powers).
    pub fn finish(
        &mut self,
        lost: crate::core::samples::LostCounts,
        aborted: bool,
        settings: &RunSettings,
        budget: &BudgetFn,
    ) -> RunResult {
        self.active = false;
        let w = if self.revs > 0 {
            self.at_rev
        } else {
            self.sums
        };
        let d = w.duration_s.max(f64::MIN_POSITIVE);
        let mut flags = Vec::new();
        if self.status & crate::core::samples::FAULT != 0 {
            flags.push(Flag::SensorFault);
        }
        if self.status & crate::core::samples::OVERLOAD != 0 {
            flags.push(Flag::Overload);
        }
        // Per message: one transducer losing frames is not diluted by the others.
        let (mut lost_frames, mut frames) = (0, 0);
        for (now, then) in lost.iter().zip(&self.lost_at_start) {
            let (l, f) = (now.0 - then.0, now.1 - then.1);
            lost_frames += l;
            frames += f;
            if l as f64 > settings.max_lost_fraction * (l + f) as f64 {
                flags.push(Flag::LostFrames);
            }
        }
        if self.stale || self.status & crate::core::samples::STALE != 0 {
            flags.push(Flag::Stale);
        }
        if self.ratio_bad {
            flags.push(Flag::SpeedRatio);
        }
        if self.out_of_band {
            flags.push(Flag::OutOfBand);
        }
        if self.revs == 0 {
            flags.push(Flag::TooShort);
        }
        if aborted {
            flags.push(Flag::Aborted);
        }
        let t0 = self.first.map_or(0.0, |f| ns_to_s(f.t_ns));
        let mut r = RunResult {
            condition: self.condition,
            repeat: self.repeat,
            segmentation: self.segmentation,
            t_start_s: t0,
            t_end_s: ns_to_s(w.t_ns),
            window_s: w.duration_s,
            revolutions: self.revs,
            samples: w.samples,
            efficiency: w.energy_out_j / w.energy_in_j,
            efficiency_uncorrected: w.energy_out_meas_j / w.energy_in_meas_j,
            efficiency_mean_of_ratios: if w.ratio_n > 0 {
                w.ratio_sum / w.ratio_n as f64
            } else {
                f64::NAN
            },
            speed_in_rpm: w.speed_in / d,
            speed_out_rpm: w.speed_out / d,
            torque_in_nm: w.torque_in_s / d,
            torque_out_nm: w.torque_out_s / d,
            torque_in_meas_nm: w.torque_in_meas / d,
            torque_out_meas_nm: w.torque_out_meas / d,
            power_in_w: w.energy_in_j / d,
            power_out_w: w.energy_out_j / d,
            u_transducer: 0.0,
            u_bearing: 0.0,
            lost_frames,
            frames,
            bearing_calibration: None,
            valid: true,
            flags: Vec::new(),
            series: Vec::new(),
            series_samples: None,
        };
        let (ut, ub, more) = budget(&r);
        r.u_transducer = ut;
        r.u_bearing = ub;
        flags.extend(more);
        flags.sort();
        flags.dedup();
        r.valid = !flags.iter().any(|f| f.invalidates()) && r.efficiency.is_finite();
        r.flags = flags;
        r
    }
}
