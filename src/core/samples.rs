//! Frames to samples: DBC decode of each role, rolling-counter and status
//! checks, and the assembly of one `Sample` per transducer cycle.
//!
//! Sans-IO and allocation-free per frame: bindings are resolved once from
//! the DBC into small fixed tables indexed by the DBC's message slot.

use std::collections::BTreeMap;

use serde::Serialize;
use thiserror::Error;

use crate::config::{Channel, RigConfig};
use crate::core::dbc::{CompiledSignal, DbcLoadError, DecodeTable, SignalRef, Words};
use crate::core::frame::Frame;

/// The quantities the analysis needs, one per transducer signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Input shaft torque (its transducer's reading), N·m.
    TorqueIn,
    /// Output shaft torque (its transducer's reading), N·m.
    TorqueOut,
    /// Input shaft speed, rpm.
    SpeedIn,
    /// Output shaft speed, rpm.
    SpeedOut,
    /// Input shaft angle, degrees.
    AngleIn,
    /// Output shaft angle, degrees.
    AngleOut,
}

/// Every role, in the order of [`Role`]'s discriminants (a value array's index).
pub const ROLES: [Role; 6] = [
    Role::TorqueIn,
    Role::TorqueOut,
    Role::SpeedIn,
    Role::SpeedOut,
    Role::AngleIn,
    Role::AngleOut,
];

impl Role {
    /// The role's key under `[signals]` in the config (`torque_in`, …).
    pub fn key(self) -> &'static str {
        match self {
            Role::TorqueIn => "torque_in",
            Role::TorqueOut => "torque_out",
            Role::SpeedIn => "speed_in",
            Role::SpeedOut => "speed_out",
            Role::AngleIn => "angle_in",
            Role::AngleOut => "angle_out",
        }
    }
}

/// Status bits seen on a sample.
pub const OVERLOAD: u8 = 1;
/// A transducer's status reported a fault.
pub const FAULT: u8 = 2;
/// A send-on-change value held longer than its own stale timeout (or
/// never received): the sample is not a complete cycle.
pub const STALE: u8 = 4;

/// One instant of all transducers, in physical units, before tare and
/// bearing correction.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Timestamp of the frame that completed the cycle, ns since the Unix epoch.
    pub t_ns: u64,
    /// Input torque transducer reading, N·m (config scale and sign applied).
    pub torque_in_nm: f64,
    /// Output torque transducer reading, N·m (config scale and sign applied).
    pub torque_out_nm: f64,
    /// Input shaft speed, rpm.
    pub speed_in_rpm: f64,
    /// Output shaft speed, rpm.
    pub speed_out_rpm: f64,
    /// Input shaft angle, degrees.
    pub angle_in_deg: f64,
    /// Output shaft angle, degrees.
    pub angle_out_deg: f64,
    /// OVERLOAD | FAULT, from any transducer's status in this cycle.
    pub status: u8,
}

/// Why the config's signal roles cannot be bound to the DBC.
#[derive(Debug, Error)]
pub enum BindError {
    /// A role's signal, counter or status is not in the DBC, or cannot be decoded.
    #[error(transparent)]
    Dbc(#[from] DbcLoadError),
    /// A role's signal name is not `Message.Signal`.
    #[error("{file}: key `signals.{role}.signal`: expected `Message.Signal`, found \"{found}\"")]
    Name {
        /// The config's file name.
        file: String,
        /// The role's key (`torque_in`, …).
        role: &'static str,
        /// The name as written.
        found: String,
    },
}

/// Per-ID frame counts, for the report and for lost-frame validity.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct IdStats {
    /// Frames received with this id.
    pub frames: u64,
    /// Frames missing according to the rolling counter.
    pub lost: u64,
    /// Frames whose counter repeated the previous one.
    pub duplicated: u64,
    /// DLC other than the DBC's; not decoded.
    pub wrong_dlc: u64,
    /// Timestamp earlier than the previous frame of this ID.
    pub out_of_order: u64,
}

/// What did not decode, and why: counted per kind, never decoded into garbage.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FrameStats {
    /// Frames received, of every kind.
    pub frames: u64,
    /// CAN error frames.
    pub error_frames: u64,
    /// Remote (RTR) frames.
    pub remote_frames: u64,
    /// IDs not in the DBC, by ID.
    pub unknown_ids: BTreeMap<u32, u64>,
    /// Frames of IDs in the DBC that carry no role (commands, drive status).
    pub unbound: u64,
    /// Bound IDs, by ID.
    pub by_id: BTreeMap<u32, IdStats>,
}

const NO_COUNTER: usize = usize::MAX;

/// Six roles live in at most six messages, each status in at most one more.
pub const MAX_BINDINGS: usize = 12;

/// (lost, received) per bound message.
pub type LostCounts = [(u64, u64); MAX_BINDINGS];

/// One role's value in a bound message: the signal compiled, its config
/// scale × sign, and the role as an index into `Decoder::values`.
#[derive(Debug, Clone, Copy)]
struct BoundValue {
    sig: CompiledSignal,
    scale: f64,
    role: usize,
}

#[derive(Debug, Clone)]
struct Binding {
    /// The DBC slot this message occupies.
    slot: u16,
    id: u32,
    dlc: u8,
    values: Vec<BoundValue>,
    counter: Option<CompiledSignal>,
    status: Option<CompiledSignal>,
    /// Send on change: held between frames, stale after this long.
    on_change_stale_ns: Option<u64>,
    /// Carries only a status signal (a TIM40's TPDO2): its bits hold
    /// until its next frame; it completes no cycle.
    status_only: bool,
    // Running state.
    last_counter: usize,
    last_t_ns: u64,
    /// Received at least once.
    seen: bool,
    held_status: u8,
    stats: IdStats,
}

impl Binding {
    fn new(slot: u16, table: &DecodeTable, sig: SignalRef) -> Binding {
        Binding {
            slot,
            id: table.message_id(sig),
            dlc: table.expected_dlc(sig),
            values: Vec::new(),
            counter: None,
            status: None,
            on_change_stale_ns: None,
            status_only: true,
            last_counter: NO_COUNTER,
            last_t_ns: 0,
            seen: false,
            held_status: 0,
            stats: IdStats::default(),
        }
    }
}

/// `by_std_id`/`by_slot` entries that are not a binding index.
const UNBOUND: u8 = u8::MAX - 1;
const UNKNOWN: u8 = u8::MAX;

/// Standard (11-bit) identifiers.
const STANDARD_IDS: usize = 1 << 11;

/// Decodes frames into samples.
#[derive(Debug, Clone)]
pub struct Decoder {
    table: DecodeTable,
    /// Standard id → index into `bindings`, or UNBOUND (in the DBC, no
    /// role) or UNKNOWN (not in the DBC): one load per frame instead of the
    /// table's slot and then the slot's binding.
    by_std_id: Box<[u8; STANDARD_IDS]>,
    /// DBC slot → index into `bindings`, or UNBOUND; for extended ids.
    by_slot: Vec<u8>,
    bindings: Vec<Binding>,
    /// Bit per binding, set when it has updated since the last sample.
    fresh: u32,
    all: u32,
    /// Some binding holds status between frames or goes stale: a complete
    /// cycle looks at every binding. Not so on the reference rig.
    scan_at_sample: bool,
    status_mask: (u8, u8),
    /// The roles' latest values, indexed by `Role as usize`, and this
    /// cycle's status.
    values: [f64; ROLES.len()],
    status: u8,
    stats: FrameStats,
}

fn split(name: &str) -> Option<(&str, &str)> {
    let (m, s) = name.split_once('.')?;
    (!m.is_empty() && !s.is_empty()).then_some((m, s))
}

impl Decoder {
    /// Binds the config's signal roles, counters and status signals in the DBC;
    /// `file` names the config in errors.
    pub fn new(table: DecodeTable, config: &RigConfig, file: &str) -> Result<Decoder, BindError> {
        let s = &config.signals;
        let channels: [(Role, &Channel); 6] = [
            (Role::TorqueIn, &s.torque_in),
            (Role::TorqueOut, &s.torque_out),
            (Role::SpeedIn, &s.speed_in),
            (Role::SpeedOut, &s.speed_out),
            (Role::AngleIn, &s.angle_in),
            (Role::AngleOut, &s.angle_out),
        ];
        let mut bindings: Vec<Binding> = Vec::new();
        let lookup =
            |role: Role, name: &str, table: &DecodeTable| -> Result<SignalRef, BindError> {
                let (m, sig) = split(name).ok_or_else(|| BindError::Name {
                    file: file.into(),
                    role: role.key(),
                    found: name.into(),
                })?;
                Ok(table.signal(m, sig)?)
            };
        let index_of = |bindings: &mut Vec<Binding>, sig: SignalRef| -> usize {
            let slot = sig.slot();
            match bindings.iter().position(|b| b.slot == slot) {
                Some(i) => i,
                None => {
                    bindings.push(Binding::new(slot, &table, sig));
                    bindings.len() - 1
                }
            }
        };
        for (role, ch) in channels {
            let sig = lookup(role, &ch.signal, &table)?;
            let idx = index_of(&mut bindings, sig);
            let b = &mut bindings[idx];
            b.status_only = false;
            b.values.push(BoundValue {
                sig: table.compiled(sig),
                scale: ch.scale * ch.sign,
                role: role as usize,
            });
            if ch.send_on_change {
                let ms = ch
                    .stale_timeout_ms
                    .unwrap_or(config.validity.stale_timeout_ms);
                b.on_change_stale_ns = Some((ms * crate::math::units::NS_PER_MS) as u64);
            }
            if let Some(c) = &ch.counter {
                bindings[idx].counter = Some(table.compiled(lookup(role, c, &table)?));
            }
            if let Some(st) = &ch.status {
                // The status may come in a message of its own.
                let st = lookup(role, st, &table)?;
                let si = index_of(&mut bindings, st);
                bindings[si].status = Some(table.compiled(st));
            }
        }
        let slots = bindings
            .iter()
            .map(|b| b.slot as usize + 1)
            .max()
            .unwrap_or(0);
        let mut by_slot = vec![UNBOUND; slots];
        for (i, b) in bindings.iter().enumerate() {
            by_slot[b.slot as usize] = i as u8;
        }
        let mut by_std_id = Box::new([UNKNOWN; STANDARD_IDS]);
        for (id, entry) in by_std_id.iter_mut().enumerate() {
            if let Some(slot) = table.slot(id as u32, false) {
                *entry = by_slot.get(slot as usize).copied().unwrap_or(UNBOUND);
            }
        }
        let scan_at_sample = bindings
            .iter()
            .any(|b| b.status_only || b.on_change_stale_ns.is_some());
        // A cycle is complete when every free-running value message has
        // come; send-on-change values hold and status-only messages wait.
        let all = bindings
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.status_only && b.on_change_stale_ns.is_none())
            .fold(0u32, |m, (i, _)| m | (1 << i));
        Ok(Decoder {
            table,
            by_std_id,
            by_slot,
            bindings,
            fresh: 0,
            all,
            scan_at_sample,
            status_mask: (1 << s.status_bits.overload, 1 << s.status_bits.fault),
            values: [0.0; ROLES.len()],
            status: 0,
            stats: FrameStats::default(),
        })
    }

    /// The DBC table the decoder reads with.
    pub fn table(&self) -> &DecodeTable {
        &self.table
    }

    /// Feed one received frame. Returns a sample when every bound message has
    /// updated since the last one: the transducers' cycle is complete.
    #[inline(always)]
    pub fn on_frame(&mut self, frame: &Frame) -> Option<Sample> {
        self.stats.frames += 1;
        if frame.is_error | frame.is_rtr {
            if frame.is_error {
                self.stats.error_frames += 1;
            } else {
                self.stats.remote_frames += 1;
            }
            return None;
        }
        let bi = match self.by_std_id.get(frame.id as usize) {
            Some(&bi) if !frame.is_extended => bi,
            _ => match self.table.slot(frame.id, frame.is_extended) {
                Some(slot) => self.by_slot.get(slot as usize).copied().unwrap_or(UNBOUND),
                None => UNKNOWN,
            },
        };
        if bi >= UNBOUND {
            if bi == UNKNOWN {
                *self
                    .stats
                    .unknown_ids
                    .entry(frame.id | ((frame.is_extended as u32) << 31))
                    .or_default() += 1;
            } else {
                self.stats.unbound += 1;
            }
            return None;
        }
        let b = &mut self.bindings[bi as usize];
        b.stats.frames += 1;
        if frame.dlc != b.dlc {
            b.stats.wrong_dlc += 1;
            return None;
        }
        if frame.timestamp_ns < b.last_t_ns {
            b.stats.out_of_order += 1;
        }
        b.last_t_ns = frame.timestamp_ns;
        b.seen = true;
        let w = Words::of(&frame.data);
        if let Some(c) = &b.counter {
            let counter = c.bits(w) as usize & 0xff;
            if b.last_counter != NO_COUNTER {
                let gap = (counter + 256 - b.last_counter - 1) & 0xff;
                if gap == 255 {
                    b.stats.duplicated += 1;
                    return None;
                }
                b.stats.lost += gap as u64;
            }
            b.last_counter = counter;
        }
        if let Some(st) = &b.status {
            let v = st.bits(w) as u8;
            let bits = if v & self.status_mask.0 != 0 {
                OVERLOAD
            } else {
                0
            } | if v & self.status_mask.1 != 0 {
                FAULT
            } else {
                0
            };
            if b.status_only {
                b.held_status = bits;
            } else {
                self.status |= bits;
            }
        }
        for v in &b.values {
            // An m<k> signal is in the frame only when the switch reads k;
            // otherwise its role keeps the value its last such frame gave.
            if v.sig.carries(w) {
                self.values[v.role] = v.sig.decode(w) * v.scale;
            }
        }
        self.fresh |= (1 << bi) & self.all;
        if self.fresh == self.all && self.all != 0 {
            self.fresh = 0;
            let t = frame.timestamp_ns;
            let mut status = std::mem::take(&mut self.status);
            if self.scan_at_sample {
                for b in &self.bindings {
                    if b.status_only {
                        status |= b.held_status;
                    }
                    if let Some(stale_ns) = b.on_change_stale_ns
                        && (!b.seen || t.saturating_sub(b.last_t_ns) > stale_ns)
                    {
                        status |= STALE;
                    }
                }
            }
            let v = |role: Role| self.values[role as usize];
            Some(Sample {
                t_ns: t,
                torque_in_nm: v(Role::TorqueIn),
                torque_out_nm: v(Role::TorqueOut),
                speed_in_rpm: v(Role::SpeedIn),
                speed_out_rpm: v(Role::SpeedOut),
                angle_in_deg: v(Role::AngleIn),
                angle_out_deg: v(Role::AngleOut),
                status,
            })
        } else {
            None
        }
    }

    /// Lost and received frames so far, per bound message (unused slots zero).
    pub fn lost_and_received(&self) -> LostCounts {
        let mut c = [(0, 0); MAX_BINDINGS];
        for (slot, b) in c.iter_mut().zip(&self.bindings) {
            *slot = (b.stats.lost, b.stats.frames);
        }
        c
    }

    /// Frame counts so far, with each bound message's own.
    pub fn stats(&self) -> FrameStats {
        let mut s = self.stats.clone();
        for b in &self.bindings {
            s.by_id.insert(b.id, b.stats.clone());
        }
        s
    }
}
