//! Where runs begin and end. Our own recordings say so with run events; a
//! recording from another tool is cut into runs by steady-state detection.

use crate::config::{Grouping, SteadyBands};
use crate::core::analyse::Segmentation;
use crate::core::events::{Condition, RigEvent};
use crate::math::units::NS_PER_S;

/// A decision of the segmenter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Boundary {
    Start {
        condition: Condition,
        repeat: u32,
        /// (speed rpm, output torque N·m) the run is held to.
        reference: (f64, f64),
        segmentation: Segmentation,
    },
    End,
    /// The run in progress is not a run (plateau broke, or an abort).
    Abort {
        reason: AbortReason,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortReason {
    /// Steady-state detection: the plateau left its band before the run was complete.
    PlateauEnded,
    /// The sequencer aborted the run.
    Sequencer,
}

#[derive(Debug, Clone, Copy, Default)]
struct BlockSum {
    start_ns: u64,
    n: u64,
    speed_rpm: f64,
    torque_nm: f64,
}

/// Steady-state detection over block means of input speed and output torque.
#[derive(Debug, Clone)]
pub struct SteadyDetector {
    bands: SteadyBands,
    grouping: Grouping,
    block_ns: u64,
    /// One sample's share of a block: a block of n samples spans n periods.
    sample_ns: u64,
    /// A hole in the samples longer than this ends the plateau
    /// (`validity.stale_timeout_ms`): a recorder that pauses between runs
    /// leaves one, and repeats of one condition must not merge across it.
    gap_ns: u64,
    last_t_ns: Option<u64>,
    blocks_to_settle: u32,
    blocks_per_run: u32,
    block: BlockSum,
    /// Reference of the current plateau and how many blocks it has lasted.
    plateau: Option<(f64, f64)>,
    in_band_blocks: u32,
    run_blocks: u32,
    in_run: bool,
    /// Conditions met so far, by rounded nominal point, in order of appearance.
    conditions: Vec<(Condition, u32)>,
    /// Runs the current plateau has completed.
    plateau_runs: u32,
    short: ShortPlateaus,
}

/// Plateaus that settled but ended before one run was complete: what the
/// replay explains when it found fewer runs than the recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShortPlateaus {
    pub count: u32,
    pub shortest_s: f64,
    pub longest_s: f64,
    /// What a plateau must last for one run: a block to set its level,
    /// `steady.settle_s`, then the run length.
    pub needed_s: f64,
    pub settle_s: f64,
    pub run_length_s: f64,
    pub block_s: f64,
}

impl ShortPlateaus {
    /// The longest run length that fits in every short plateau, in whole blocks.
    pub fn run_length_that_fits_s(&self) -> f64 {
        let settle_blocks = (self.settle_s / self.block_s).ceil().max(1.0);
        let blocks = (self.shortest_s / self.block_s).round() - 1.0 - settle_blocks;
        (blocks * self.block_s).max(0.0)
    }
}

impl SteadyDetector {
    /// A detector for runs of `run_length_s` in samples at `sample_rate_hz`,
    /// with holes longer than `gap_ns` ending a plateau.
    pub fn new(
        bands: &SteadyBands,
        grouping: &Grouping,
        run_length_s: f64,
        sample_rate_hz: f64,
        gap_ns: u64,
    ) -> SteadyDetector {
        let blocks_per_run = (run_length_s / bands.block_s).round().max(1.0) as u32;
        SteadyDetector {
            bands: bands.clone(),
            grouping: grouping.clone(),
            block_ns: (bands.block_s * NS_PER_S).round() as u64,
            sample_ns: if sample_rate_hz > 0.0 {
                (NS_PER_S / sample_rate_hz).round() as u64
            } else {
                0
            },
            gap_ns,
            last_t_ns: None,
            blocks_to_settle: (bands.settle_s / bands.block_s).ceil().max(1.0) as u32,
            blocks_per_run,
            block: BlockSum::default(),
            plateau: None,
            in_band_blocks: 0,
            run_blocks: 0,
            in_run: false,
            conditions: Vec::new(),
            plateau_runs: 0,
            short: ShortPlateaus {
                needed_s: bands.block_s
                    * f64::from(
                        1 + ((bands.settle_s / bands.block_s).ceil().max(1.0) as u32)
                            + blocks_per_run,
                    ),
                settle_s: bands.settle_s,
                run_length_s,
                block_s: bands.block_s,
                ..ShortPlateaus::default()
            },
        }
    }

    /// The plateaus so far that were too short for one run.
    pub fn short_plateaus(&self) -> ShortPlateaus {
        self.short
    }

    fn nominal(&mut self, speed_rpm: f64, torque_nm: f64) -> (Condition, u32) {
        let round = |v: f64, step: f64| (v / step).round() * step;
        let s = round(speed_rpm, self.grouping.speed_round_rpm);
        let t = round(torque_nm, self.grouping.torque_round_nm);
        if let Some(entry) = self
            .conditions
            .iter_mut()
            .find(|(c, _)| c.speed_rpm == s && c.torque_nm == t)
        {
            entry.1 += 1;
            return *entry;
        }
        let c = Condition {
            index: self.conditions.len() as u32,
            speed_rpm: s,
            torque_nm: t,
            offset_deg: None,
        };
        self.conditions.push((c, 0));
        (c, 0)
    }

    /// Feed one sample's input speed and output torque. At most one boundary
    /// per sample; an End is followed at once by the next Start when the
    /// plateau goes on (back-to-back repeats).
    pub fn on_sample(
        &mut self,
        t_ns: u64,
        speed_rpm: f64,
        torque_nm: f64,
        out: &mut Vec<Boundary>,
    ) {
        if let Some(last) = self.last_t_ns.replace(t_ns)
            && t_ns.saturating_sub(last) > self.gap_ns
        {
            self.end_plateau(out);
            self.block = BlockSum::default();
            self.plateau = None;
        }
        let b = &mut self.block;
        if b.n == 0 {
            b.start_ns = t_ns;
        }
        b.n += 1;
        b.speed_rpm += speed_rpm;
        b.torque_nm += torque_nm;
        // Each sample stands for one period: a block of 0.5 s at 1 kHz is
        // 500 samples, so a plateau of whole blocks holds them all. The
        // block's last sample is due one period before its end; half a
        // period more of slack absorbs timestamp jitter (candump keeps
        // microseconds), so the same frames cut alike at any resolution.
        let early_ns = (self.sample_ns * 3 / 2).max(1);
        if t_ns.saturating_sub(b.start_ns) + early_ns < self.block_ns {
            return;
        }
        let n = b.n as f64;
        let (s, t) = (b.speed_rpm / n, b.torque_nm / n);
        *b = BlockSum::default();
        let moving = s.abs() > self.bands.standstill_rpm;
        let in_band = match self.plateau {
            Some((rs, rt)) => {
                moving
                    && (s - rs).abs() <= self.bands.speed_band(rs)
                    && (t - rt).abs() <= self.bands.torque_band(rt)
            }
            None => false,
        };
        if !in_band {
            self.end_plateau(out);
            self.plateau = moving.then_some((s, t));
            return;
        }
        self.in_band_blocks += 1;
        if self.in_run {
            self.run_blocks += 1;
            if self.run_blocks >= self.blocks_per_run {
                out.push(Boundary::End);
                self.in_run = false;
                self.plateau_runs += 1;
            }
        }
        if !self.in_run && self.in_band_blocks >= self.blocks_to_settle {
            let (rs, rt) = self.plateau.expect("in band implies a plateau");
            let (condition, repeat) = self.nominal(rs, rt);
            out.push(Boundary::Start {
                condition,
                repeat,
                reference: (rs, rt),
                segmentation: Segmentation::SteadyState,
            });
            self.in_run = true;
            self.run_blocks = 0;
        }
    }
}

impl SteadyDetector {
    /// The samples have ended (the recording did): a plateau still in its
    /// first run was too short for it, like one that left its band.
    pub fn finish(&mut self, out: &mut Vec<Boundary>) {
        self.end_plateau(out);
        self.plateau = None;
    }

    /// The plateau in progress ends: its run, if one is open, is not a run.
    fn end_plateau(&mut self, out: &mut Vec<Boundary>) {
        if self.in_run {
            out.push(Boundary::Abort {
                reason: AbortReason::PlateauEnded,
            });
            self.in_run = false;
            if self.plateau_runs == 0 {
                // The block that set the level, then every block in band.
                let len_s = f64::from(self.in_band_blocks + 1) * self.bands.block_s;
                let sh = &mut self.short;
                if sh.count == 0 {
                    sh.shortest_s = len_s;
                    sh.longest_s = len_s;
                }
                sh.count += 1;
                sh.shortest_s = sh.shortest_s.min(len_s);
                sh.longest_s = sh.longest_s.max(len_s);
            }
        }
        self.plateau_runs = 0;
        self.in_band_blocks = 0;
    }
}

/// Translate a recorded event into a boundary.
pub fn from_event(event: &RigEvent) -> Option<Boundary> {
    match event {
        RigEvent::RunStart { condition, repeat } => Some(Boundary::Start {
            condition: *condition,
            repeat: *repeat,
            reference: (condition.speed_rpm, condition.torque_nm),
            segmentation: Segmentation::Events,
        }),
        RigEvent::RunEnd { .. } => Some(Boundary::End),
        RigEvent::RunAbort { .. } => Some(Boundary::Abort {
            reason: AbortReason::Sequencer,
        }),
        _ => None,
    }
}
