//! The sans-IO measurement core: decode → tare → bearing correction →
//! segment → analyse. Timestamped frames and events go in, run results and
//! live signal points come out. No clock, file or socket: the daemon, the
//! virtual rig and replay all drive this same type, so their results agree
//! to the bit.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::{BearingCalibration, DataSheet, RigConfig};
use crate::core::analyse::{
    Corrected, Flag, RunAccumulator, RunResult, RunSettings, SERIES_PERIOD_NS, Segmentation,
    SeriesMaker, SeriesSamples,
};
use crate::core::events::RigEvent;
use crate::core::frame::Frame;
use crate::core::samples::{Decoder, FrameStats, Sample};
use crate::core::segment::{Boundary, SteadyDetector, from_event};
use crate::math::filter::{Butterworth, CausalFilter, Sos};
use crate::math::units::{NS_PER_DAY, NS_PER_MS, NS_PER_S, S_PER_NS, ns_to_s, rpm_to_rad_s};

/// The bearing calibration in force, with what identifies it.
#[derive(Debug, Clone)]
pub struct AppliedCalibration {
    /// The calibration's file name.
    pub name: String,
    /// SHA-256 of the calibration file's bytes, hex.
    pub sha256: String,
    /// The calibration's date as days since 1970-01-01, if it parses.
    pub date_days: Option<i64>,
    /// The calibration as read.
    pub calibration: BearingCalibration,
}

impl AppliedCalibration {
    /// The calibration named `name`, with the SHA-256 of its file's text and its date in days.
    pub fn new(name: &str, text: &str, calibration: BearingCalibration) -> AppliedCalibration {
        AppliedCalibration {
            name: name.to_string(),
            sha256: crate::core::digest::sha256_hex(text.as_bytes()),
            date_days: crate::math::dates::days_from_iso_date(&calibration.date),
            calibration,
        }
    }

    /// `name sha256:<first 16 hex digits>`: what results cite.
    pub fn id(&self) -> String {
        format!("{} sha256:{}", self.name, &self.sha256[..16])
    }
}

/// How runs are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SegmentMode {
    /// Events when the recording has them (a plan_start or run_start), else
    /// steady-state detection.
    #[default]
    Auto,
    /// Run start/end events only; without them no runs.
    Events,
    /// Steady-state detection only, ignoring any events.
    SteadyState,
}

/// The torque zero taken at standstill before motion.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Tare {
    /// Input torque zero: mean transducer reading at standstill, N·m.
    pub torque_in_zero_nm: f64,
    /// Output torque zero: mean transducer reading at standstill, N·m.
    pub torque_out_zero_nm: f64,
    /// Length of the standstill averaged, s.
    pub duration_s: f64,
    /// Samples averaged.
    pub samples: u64,
    /// |zero| beyond the configured limit: a sensor problem, flagged.
    pub out_of_limit: bool,
    /// Standard uncertainty of each zero (s/√n): common to everything
    /// measured against it.
    pub u_torque_in_zero_nm: f64,
    /// Standard uncertainty of the output zero (s/√n), N·m.
    pub u_torque_out_zero_nm: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct TareSums {
    n: u64,
    first_ns: u64,
    last_ns: u64,
    torque_in: f64,
    torque_out: f64,
    torque_in_sq: f64,
    torque_out_sq: f64,
}

impl TareSums {
    fn add(&mut self, s: &Sample) {
        if self.n == 0 {
            self.first_ns = s.t_ns;
        }
        self.n += 1;
        self.last_ns = s.t_ns;
        self.torque_in += s.torque_in_nm;
        self.torque_out += s.torque_out_nm;
        self.torque_in_sq += s.torque_in_nm * s.torque_in_nm;
        self.torque_out_sq += s.torque_out_nm * s.torque_out_nm;
    }
}

/// How far the torque zeros moved between the plan's start and its last
/// standstill (end minus start).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct ZeroDrift {
    /// Change of the input torque zero, N·m.
    pub torque_in_nm: f64,
    /// Change of the output torque zero, N·m.
    pub torque_out_nm: f64,
}

/// A live value for display and for `/rig/signals`, about 100 Hz during a
/// plan: the transducers' torques after tare but without bearing
/// correction, the shaft speeds, and the sprocket powers (bearing-corrected)
/// with their filtered ratio. Between plans the daemon offers Foxglove live
/// a point from the last raw transducer cycle ten times a second: no tare,
/// no bearing correction, the powers' unfiltered ratio (0 where the input
/// power is nil), times since the daemon's first idle point; such points
/// are never recorded.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct SignalPoint {
    /// Time of the sample, s since the session's first frame (between
    /// plans: since the daemon's first idle point).
    pub t_session_s: f64,
    /// Input torque transducer reading after tare, N·m.
    pub torque_in_nm: f64,
    /// Output torque transducer reading after tare, N·m.
    pub torque_out_nm: f64,
    /// Input shaft speed, rpm.
    pub speed_in_rpm: f64,
    /// Output shaft speed, rpm.
    pub speed_out_rpm: f64,
    /// Input sprocket power (bearing-corrected torque × speed), W.
    pub power_in_w: f64,
    /// Output sprocket power (bearing-corrected torque × speed), W.
    pub power_out_w: f64,
    /// P_out / P_in through a causal 10 Hz Butterworth on each power, as
    /// a ratio; 0 where the filtered input power is nil.
    pub efficiency: f64,
}

// Outputs live in a Vec reused across frames, so the size costs a memcpy at
// 100 Hz, while boxing the result would allocate for every run.
/// What the pipeline hands out, oldest first, from [`Pipeline::poll_output`].
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A run finished (valid or not).
    Run(RunResult),
    /// A live signal point (when the pipeline emits signals).
    Signal(SignalPoint),
}

/// What a whole recording or session produced, for results.json.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CoreSummary {
    /// `rig.name` of the config the recording was analysed with.
    #[serde(default)]
    pub rig: Option<String>,
    /// How runs are found: fixed by the mode, or under `auto` by the first
    /// plan event or steady-state boundary; None before either.
    pub segmentation: Option<Segmentation>,
    /// The torque zero taken at the first standstill, before motion.
    pub tare: Option<Tare>,
    /// The zero re-checked at the last standstill after motion.
    pub tare_end: Option<Tare>,
    /// Drift of the zeros from `tare` to `tare_end`, when both exist.
    pub zero_drift_nm: Option<ZeroDrift>,
    /// Flags on the whole plan: zero drift beyond its limit, no tare.
    pub plan_flags: Vec<Flag>,
    /// The bearing calibration applied: `name sha256:<hex>`.
    pub bearing_calibration: Option<String>,
    /// Time of the first frame, ns since the Unix epoch: run times count from here.
    pub origin_ns: Option<u64>,
    /// Frame counts, overall and per bound id.
    pub frames: FrameStatsOut,
    /// Runs started but dropped: a plateau that ended early, a run a plan event
    /// superseded, a run still open when the session ended.
    pub discarded_runs: u32,
    /// Runs the plan announced (conditions × repeats), when it did.
    pub planned_runs: Option<u32>,
    /// Time of the last frame, relative to the first.
    pub last_frame_s: Option<f64>,
}

/// FrameStats as written (IDs as hex strings, so JSON keys read like candump).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct FrameStatsOut {
    /// Frames received.
    pub frames: u64,
    /// CAN error frames.
    pub error_frames: u64,
    /// Remote (RTR) frames.
    pub remote_frames: u64,
    /// Frames of ids in the DBC that carry no role (commands, drive status).
    pub unbound: u64,
    /// Frames of ids not in the DBC, by id as hex.
    pub unknown_ids: std::collections::BTreeMap<String, u64>,
    /// Counts per bound id, by id as hex.
    pub by_id: std::collections::BTreeMap<String, IdStatsOut>,
}

/// [`IdStats`](crate::core::samples::IdStats) as written.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct IdStatsOut {
    /// Frames received with this id.
    pub frames: u64,
    /// Frames missing according to the rolling counter.
    pub lost: u64,
    /// Frames whose counter repeated the previous one.
    pub duplicated: u64,
    /// Frames with a DLC other than the DBC's; not decoded.
    pub wrong_dlc: u64,
    /// Frames timestamped earlier than the previous one of this id.
    pub out_of_order: u64,
}

impl From<FrameStats> for FrameStatsOut {
    fn from(s: FrameStats) -> Self {
        let hex = |id: u32| {
            if id & (1 << 31) != 0 {
                format!("0x{:08X}x", id & 0x1FFF_FFFF)
            } else {
                format!("0x{id:03X}")
            }
        };
        FrameStatsOut {
            frames: s.frames,
            error_frames: s.error_frames,
            remote_frames: s.remote_frames,
            unbound: s.unbound,
            unknown_ids: s
                .unknown_ids
                .into_iter()
                .map(|(k, v)| (hex(k), v))
                .collect(),
            by_id: s
                .by_id
                .into_iter()
                .map(|(k, v)| {
                    (
                        hex(k),
                        IdStatsOut {
                            frames: v.frames,
                            lost: v.lost,
                            duplicated: v.duplicated,
                            wrong_dlc: v.wrong_dlc,
                            out_of_order: v.out_of_order,
                        },
                    )
                })
                .collect(),
        }
    }
}

/// The measurement core: frames and events in; tare, bearing correction,
/// segmentation and run analysis; run results and live signal points out.
/// Sans-IO: time is the frames' timestamps.
pub struct Pipeline {
    config: RigConfig,
    /// Run results and signal points not yet polled.
    out: VecDeque<Output>,
    /// Every run finished so far, for the report, polled or not.
    runs: Vec<RunResult>,
    /// Whether `runs` keep their filtered series; without it the series
    /// leaves only with [`Output::Run`], so memory does not grow with runs.
    keep_series: bool,
    /// Whether finished runs leave with the samples their series is made
    /// from instead of the series (the caller makes it).
    defer_series: bool,
    decoder: Decoder,
    bearings: Option<AppliedCalibration>,
    mode: SegmentMode,
    active_mode: Option<Segmentation>,
    detector: SteadyDetector,
    run: RunAccumulator,
    settings: RunSettings,
    boundaries: Vec<Boundary>,
    tare_sums: TareSums,
    tare: Option<Tare>,
    /// The latest standstill after motion: the zero re-check at the plan's end.
    end_sums: TareSums,
    still_since_ns: Option<u64>,
    moved: bool,
    emit_signals: bool,
    live_in: CausalFilter,
    live_out: CausalFilter,
    next_signal_ns: u64,
    sos: Sos,
    series_maker: SeriesMaker,
    last_sample_ns: Option<u64>,
    /// When the run in progress opened: silence before it is not the run's.
    run_opened_ns: u64,
    /// Time of the first frame: run times are reported relative to it.
    origin_ns: Option<u64>,
    planned_runs: Option<u32>,
    last_frame_ns: u64,
    discarded: u32,
    expected_samples: usize,
}

/// The efficiency series' filter, live, in replay and in the multibody
/// model's series alike (the multibody study's): a Butterworth of this
/// order at [`FILTER_CUTOFF_HZ`].
pub const FILTER_ORDER: usize = 3;
/// Its cutoff, in Hz.
pub const FILTER_CUTOFF_HZ: f64 = 10.0;
const SIGNAL_PERIOD_NS: u64 = SERIES_PERIOD_NS;

impl Pipeline {
    /// A pipeline for a config, its decoder and the bearing calibration in force;
    /// `emit_signals` makes it hand out live signal points too.
    pub fn new(
        config: RigConfig,
        decoder: Decoder,
        bearings: Option<AppliedCalibration>,
        mode: SegmentMode,
        emit_signals: bool,
    ) -> Result<Pipeline, crate::math::filter::FilterError> {
        let rate = config.can.transducer_rate_hz;
        let sos = Butterworth::lowpass(FILTER_ORDER, FILTER_CUTOFF_HZ, rate)?;
        let s = &config.steady;
        let settings = RunSettings {
            block_ns: (s.block_s * NS_PER_S).round() as u64,
            stale_ns: (config.validity.stale_timeout_ms * NS_PER_MS).round() as u64,
            ratio: config.speed_ratio(),
            ratio_tolerance: config.validity.ratio_tolerance_percent / 100.0,
            max_lost_fraction: config.validity.max_lost_frames_percent / 100.0,
            speed_band: (s.speed_band_rpm, s.speed_band_percent / 100.0),
            torque_band: (s.torque_band_nm, s.torque_band_percent / 100.0),
            sample_rate_hz: rate,
            event_torque_shaft: config
                .events
                .as_ref()
                .map_or(Default::default(), |e| e.torque_shaft),
        };
        let expected_samples = (config.plan.run_length_s * rate * 1.25).ceil() as usize + 16;
        Ok(Pipeline {
            detector: SteadyDetector::new(
                &config.steady,
                &config.grouping,
                config.plan.run_length_s,
                rate,
                settings.stale_ns,
            ),
            decoder,
            bearings,
            mode,
            active_mode: match mode {
                SegmentMode::Auto => None,
                SegmentMode::Events => Some(Segmentation::Events),
                SegmentMode::SteadyState => Some(Segmentation::SteadyState),
            },
            out: VecDeque::with_capacity(16),
            runs: Vec::new(),
            keep_series: true,
            defer_series: false,
            run: RunAccumulator::default(),
            settings,
            boundaries: Vec::with_capacity(4),
            tare_sums: TareSums::default(),
            tare: None,
            end_sums: TareSums::default(),
            still_since_ns: None,
            moved: false,
            emit_signals,
            live_in: CausalFilter::new(&sos),
            live_out: CausalFilter::new(&sos),
            next_signal_ns: 0,
            series_maker: SeriesMaker::new(),
            sos,
            last_sample_ns: None,
            run_opened_ns: 0,
            origin_ns: None,
            planned_runs: None,
            last_frame_ns: 0,
            discarded: 0,
            expected_samples,
            config,
        })
    }

    /// The config the pipeline runs with.
    pub fn config(&self) -> &RigConfig {
        &self.config
    }

    /// Feed one received frame; what it completes waits in [`poll_output`](Self::poll_output).
    // Out of line, with the decoder inlined into it: the split replay runs
    // fastest with (fewer instructions a frame under cachegrind; see
    // benches/README.md), and left to itself the compiler moved between the
    // two with unrelated edits.
    #[inline(never)]
    pub fn handle_frame(&mut self, frame: &Frame) {
        if self.origin_ns.is_none() {
            self.origin_ns = Some(frame.timestamp_ns);
        }
        self.last_frame_ns = self.last_frame_ns.max(frame.timestamp_ns);
        // Silence counts against a run only from when it opened: a
        // recorder that pauses between runs leaves a gap before each start.
        if let Some(last) = self.last_sample_ns
            && frame
                .timestamp_ns
                .saturating_sub(last.max(self.run_opened_ns))
                > self.settings.stale_ns
        {
            self.run.mark_stale();
        }
        if let Some(sample) = self.decoder.on_frame(frame) {
            self.last_sample_ns = Some(sample.t_ns);
            self.on_sample(&sample);
        }
    }

    /// Feed one event from `/rig/events` (or from the live sequencer).
    pub fn handle_event(&mut self, t_ns: u64, event: &RigEvent) {
        if let RigEvent::PlanStart {
            conditions,
            repeats,
            ..
        } = event
        {
            self.planned_runs = Some(conditions * repeats);
        }
        if self.mode == SegmentMode::SteadyState {
            return;
        }
        if self.active_mode != Some(Segmentation::Events)
            && matches!(
                event,
                RigEvent::PlanStart { .. } | RigEvent::RunStart { .. }
            )
        {
            if self.run.is_active() {
                // A run steady-state detection started before the plan said
                // otherwise is not one of the plan's runs.
                self.run.cancel();
                self.discarded += 1;
            }
            self.active_mode = Some(Segmentation::Events);
        }
        if self.active_mode == Some(Segmentation::Events)
            && let Some(b) = from_event(event)
        {
            self.apply(b, t_ns);
        }
    }

    /// The next run result or signal point, oldest first.
    #[inline]
    pub fn poll_output(&mut self) -> Option<Output> {
        self.out.pop_front()
    }

    /// First and last received frame, ns; None before the first.
    pub fn frames_span_ns(&self) -> Option<(u64, u64)> {
        self.origin_ns.map(|o| (o, self.last_frame_ns))
    }

    /// Plateaus steady-state detection saw end before one run was complete.
    pub fn short_plateaus(&self) -> crate::core::segment::ShortPlateaus {
        self.detector.short_plateaus()
    }

    /// Every run finished so far (valid or not), in order.
    pub fn runs(&self) -> &[RunResult] {
        &self.runs
    }

    /// The finished runs, handed over when the session ends.
    pub fn take_runs(&mut self) -> Vec<RunResult> {
        std::mem::take(&mut self.runs)
    }

    /// Keep finished runs' series only in [`Output::Run`] (the caller
    /// writes them as they come), not in [`runs`](Self::runs) too.
    pub fn set_keep_series(&mut self, keep: bool) {
        self.keep_series = keep;
    }

    /// Make no filtered series at all (nobody writes series.csv): the zero-
    /// phase filter over every run's samples is the pipeline's costliest step
    /// per run. Every other result is the same.
    pub fn set_series(&mut self, on: bool) {
        self.run.set_series(on);
    }

    /// Finished runs leave with [`RunResult::series_samples`], what their
    /// series is made from, instead of the series: the caller makes it with
    /// [`SeriesMaker`](crate::core::analyse::SeriesMaker), off the thread that
    /// feeds the pipeline if it likes. The kept runs carry neither.
    pub fn set_defer_series(&mut self, defer: bool) {
        self.defer_series = defer;
        if defer {
            self.keep_series = false;
        }
    }

    fn emit_run(&mut self, mut r: RunResult) {
        let series = std::mem::take(&mut r.series);
        let samples = r.series_samples.take();
        let mut kept = r.clone();
        if self.keep_series {
            kept.series = series.clone();
        }
        r.series = series;
        r.series_samples = samples;
        self.runs.push(kept);
        self.out.push_back(Output::Run(r));
    }

    fn apply(&mut self, b: Boundary, t_ns: u64) {
        match b {
            Boundary::Start {
                condition,
                repeat,
                reference,
                segmentation,
            } => {
                if self.run.is_active() {
                    self.discarded += 1;
                }
                self.run_opened_ns = t_ns;
                self.run.start(
                    condition,
                    repeat,
                    segmentation,
                    reference,
                    self.decoder.lost_and_received(),
                    self.expected_samples,
                );
            }
            Boundary::End => {
                if self.run.is_active() {
                    let r = self.finish_run(false);
                    self.emit_run(r);
                }
            }
            Boundary::Abort { reason } => {
                if self.run.is_active() {
                    match reason {
                        crate::core::segment::AbortReason::PlateauEnded => {
                            self.run.cancel();
                            self.discarded += 1;
                        }
                        crate::core::segment::AbortReason::Sequencer => {
                            // Kept, flagged, excluded: the operator should see it.
                            let r = self.finish_run(true);
                            self.emit_run(r);
                        }
                    }
                }
            }
        }
    }

    fn on_sample(&mut self, s: &Sample) {
        let c = self.correct(s);
        if self.active_mode != Some(Segmentation::Events) {
            self.boundaries.clear();
            let mut bs = std::mem::take(&mut self.boundaries);
            self.detector
                .on_sample(c.t_ns, c.speed_in_rpm, c.torque_out_meas_nm, &mut bs);
            for b in bs.drain(..) {
                if self.active_mode.is_none() {
                    self.active_mode = Some(Segmentation::SteadyState);
                }
                self.apply(b, c.t_ns);
            }
            self.boundaries = bs;
        }
        self.run.on_sample(&c, &self.settings);
        if self.emit_signals {
            let p_in = c.torque_in_s_nm * c.speed_in_rad_s;
            let p_out = c.torque_out_s_nm * c.speed_out_rad_s;
            let f_in = self.live_in.step(p_in);
            let f_out = self.live_out.step(p_out);
            if c.t_ns >= self.next_signal_ns {
                self.next_signal_ns = c.t_ns - c.t_ns % SIGNAL_PERIOD_NS + SIGNAL_PERIOD_NS;
                // A display channel: rounded to what a plot can show, which
                // also keeps it from dominating the recording's size.
                let r = |v: f64, step: f64| (v / step).round() * step;
                self.out.push_back(Output::Signal(SignalPoint {
                    t_session_s: r(ns_to_s(c.t_ns - self.origin_ns.unwrap_or(0)), 1e-4),
                    torque_in_nm: r(c.torque_in_meas_nm, 1e-4),
                    torque_out_nm: r(c.torque_out_meas_nm, 1e-4),
                    speed_in_rpm: r(c.speed_in_rpm, 1e-3),
                    speed_out_rpm: r(c.speed_out_rpm, 1e-3),
                    power_in_w: r(p_in, 1e-3),
                    power_out_w: r(p_out, 1e-3),
                    efficiency: r(if f_in.abs() > 1e-9 { f_out / f_in } else { 0.0 }, 1e-5),
                }));
            }
        }
    }

    /// Tare and bearing correction of one sample.
    #[inline]
    fn correct(&mut self, s: &Sample) -> Corrected {
        let still = self.config.steady.standstill_rpm;
        if !self.moved {
            if s.speed_in_rpm.abs() < still && s.speed_out_rpm.abs() < still {
                let t = &mut self.tare_sums;
                let max_ns = (self.config.tare.duration_s * NS_PER_S) as u64;
                if t.n == 0 || s.t_ns - t.first_ns <= max_ns {
                    t.add(s);
                }
            } else {
                self.moved = true;
                self.finish_tare();
            }
        } else if s.speed_in_rpm.abs() < still && s.speed_out_rpm.abs() < still {
            // A shaft coasting to a stop still drags: the zero counts only
            // once it has stood still for the settle time.
            let since = *self.still_since_ns.get_or_insert(s.t_ns);
            if s.t_ns - since >= (self.config.steady.settle_s * NS_PER_S) as u64 {
                self.end_sums.add(s);
            }
        } else if self.still_since_ns.is_some() {
            self.still_since_ns = None;
            self.end_sums = TareSums::default();
        }
        let (z_in, z_out) = self
            .tare
            .map_or((0.0, 0.0), |t| (t.torque_in_zero_nm, t.torque_out_zero_nm));
        let torque_in_meas_nm = s.torque_in_nm - z_in;
        let torque_out_meas_nm = s.torque_out_nm - z_out;
        let speed_in_rad_s = rpm_to_rad_s(s.speed_in_rpm);
        let speed_out_rad_s = rpm_to_rad_s(s.speed_out_rpm);
        let (b_in, b_out) = match &self.bearings {
            Some(a) => (
                a.calibration.input.torque_nm(speed_in_rad_s),
                a.calibration.output.torque_nm(speed_out_rad_s),
            ),
            None => (0.0, 0.0),
        };
        Corrected {
            t_ns: s.t_ns,
            torque_in_meas_nm,
            torque_out_meas_nm,
            torque_in_s_nm: torque_in_meas_nm - b_in,
            torque_out_s_nm: torque_out_meas_nm + b_out,
            speed_in_rad_s,
            speed_out_rad_s,
            speed_in_rpm: s.speed_in_rpm,
            speed_out_rpm: s.speed_out_rpm,
            angle_in_deg: s.angle_in_deg,
            status: s.status,
        }
    }

    fn finish_tare(&mut self) {
        self.tare = self.zero_from(&self.tare_sums);
    }

    fn zero_from(&self, t: &TareSums) -> Option<Tare> {
        let cfg = &self.config.tare;
        let duration_s = (t.last_ns - t.first_ns) as f64 * S_PER_NS;
        if !cfg.enabled || t.n == 0 || duration_s < cfg.min_duration_s {
            return None;
        }
        let n = t.n as f64;
        let zi = t.torque_in / n;
        let zo = t.torque_out / n;
        let u = |sq: f64, mean: f64| {
            if t.n > 1 {
                ((sq - n * mean * mean).max(0.0) / (n - 1.0) / n).sqrt()
            } else {
                f64::NAN
            }
        };
        Some(Tare {
            u_torque_in_zero_nm: u(t.torque_in_sq, zi),
            u_torque_out_zero_nm: u(t.torque_out_sq, zo),
            torque_in_zero_nm: zi,
            torque_out_zero_nm: zo,
            duration_s,
            samples: t.n,
            out_of_limit: zi.abs() > cfg.max_zero_nm || zo.abs() > cfg.max_zero_nm,
        })
    }

    fn finish_run(&mut self, aborted: bool) -> RunResult {
        let lost = self.decoder.lost_and_received();
        let cfg = &self.config;
        let bearings = &self.bearings;
        let tare = self.tare;
        let origin_days = self.origin_ns.unwrap_or(0) as f64 / NS_PER_DAY;
        let budget = |r: &RunResult| -> (f64, f64, Vec<Flag>) {
            let t = &cfg.transducers;
            let rel = |u: f64, v: f64| if v.abs() > 0.0 { u / v.abs() } else { 0.0 };
            // A transducer's uncertainty at the reading it took, relative
            // to the quantity the run reports.
            let sheet = |d: &DataSheet, reading: f64, value: f64| {
                rel(d.standard_uncertainty(reading), value)
            };
            let rt_in = sheet(&t.torque_in, r.torque_in_meas_nm, r.torque_in_nm);
            let rt_out = sheet(&t.torque_out, r.torque_out_meas_nm, r.torque_out_nm);
            let rs_in = sheet(&t.speed_in, r.speed_in_rpm, r.speed_in_rpm);
            let rs_out = sheet(&t.speed_out, r.speed_out_rpm, r.speed_out_rpm);
            let eta = r.efficiency.abs();
            let u_t =
                eta * (rt_in * rt_in + rt_out * rt_out + rs_in * rs_in + rs_out * rs_out).sqrt();
            let mut flags = Vec::new();
            let u_b = match bearings {
                Some(applied) => {
                    let cal = &applied.calibration;
                    if let Some(d) = applied.date_days
                        && origin_days - d as f64 > cfg.bearings.max_age_days
                    {
                        flags.push(Flag::CalibrationOld);
                    }
                    let wi = rpm_to_rad_s(r.speed_in_rpm);
                    let wo = rpm_to_rad_s(r.speed_out_rpm);
                    // A run held at the calibration's end speed measures a
                    // mean that wanders within the steady band around it: that
                    // is the bound, not past it.
                    let covers = |fit: &crate::math::bearing_fit::BearingFit, rpm: f64| {
                        let s = rpm.abs();
                        let lo = fit.speed_min_rpm;
                        let hi = fit.speed_max_rpm;
                        s >= lo - cfg.steady.speed_band(lo) && s <= hi + cfg.steady.speed_band(hi)
                    };
                    if !covers(&cal.input, r.speed_in_rpm) || !covers(&cal.output, r.speed_out_rpm)
                    {
                        flags.push(Flag::Extrapolated);
                    }
                    let bi = rel(cal.input.u_torque_nm(wi), r.torque_in_nm);
                    let bo = rel(cal.output.u_torque_nm(wo), r.torque_out_nm);
                    eta * (bi * bi + bo * bo).sqrt()
                }
                None => {
                    flags.push(Flag::NoBearingCorrection);
                    0.0
                }
            };
            if cfg.tare.enabled && tare.is_none() {
                flags.push(Flag::NoTare);
            }
            if tare.is_some_and(|t| t.out_of_limit) {
                flags.push(Flag::SensorFault);
            }
            (u_t, u_b, flags)
        };
        let mut r = self.run.finish(lost, aborted, &self.settings, &budget);
        r.bearing_calibration = self.bearings.as_ref().map(|a| a.id());
        let origin = ns_to_s(self.origin_ns.unwrap_or(0));
        r.t_start_s -= origin;
        r.t_end_s -= origin;
        if self.defer_series {
            if self.run.powers().is_some() {
                r.series_samples = Some(Box::new(SeriesSamples {
                    powers: self.run.take_powers(),
                    origin_s: origin,
                    sos: self.sos.clone(),
                }));
            }
        } else if let Some(powers) = self.run.powers() {
            self.series_maker
                .make_into(&self.sos, powers, origin, &mut r.series);
        }
        r
    }

    /// Close what is still open (a run without its end event is not a run)
    /// and say what the session saw.
    pub fn finish(&mut self) -> CoreSummary {
        if self.active_mode != Some(Segmentation::Events) {
            let mut bs = std::mem::take(&mut self.boundaries);
            bs.clear();
            self.detector.finish(&mut bs);
            let end_ns = self.last_frame_ns;
            for b in bs.drain(..) {
                self.apply(b, end_ns);
            }
            self.boundaries = bs;
        }
        if self.run.is_active() {
            self.discarded += 1;
            self.run.cancel();
        }
        if !self.moved {
            self.finish_tare();
        }
        self.summary()
    }

    /// What the session saw so far, without closing anything (live display).
    pub fn summary(&self) -> CoreSummary {
        let tare_end = if self.moved {
            self.zero_from(&self.end_sums)
        } else {
            None
        };
        let mut plan_flags = Vec::new();
        let drift = match (self.tare, tare_end) {
            (Some(a), Some(b)) => {
                let d = (
                    b.torque_in_zero_nm - a.torque_in_zero_nm,
                    b.torque_out_zero_nm - a.torque_out_zero_nm,
                );
                if d.0.abs().max(d.1.abs()) > self.config.tare.max_drift_nm {
                    plan_flags.push(Flag::ZeroDrift);
                }
                Some(d)
            }
            _ => None,
        };
        if self.config.tare.enabled && self.tare.is_none() {
            plan_flags.push(Flag::NoTare);
        }
        CoreSummary {
            rig: Some(self.config.rig.name.clone()),
            tare_end,
            zero_drift_nm: drift.map(|(i, o)| ZeroDrift {
                torque_in_nm: i,
                torque_out_nm: o,
            }),
            plan_flags,
            segmentation: self.active_mode,
            tare: self.tare,
            bearing_calibration: self.bearings.as_ref().map(|a| a.id()),
            origin_ns: self.origin_ns,
            frames: self.decoder.stats().into(),
            discarded_runs: self.discarded,
            planned_runs: self.planned_runs,
            last_frame_s: self
                .origin_ns
                .map(|o| ns_to_s(self.last_frame_ns.saturating_sub(o))),
        }
    }
}
