//! The CANopen master (CiA 301), sans-IO beside the sequencer: NMT reset
//! and start of the rig's nodes with the boot-up wait, the start-up SDO
//! writes read back and checked, chainrig's heartbeat, SYNC, the
//! heartbeat consumer per node and EMCY. It is fed frames and times
//! (`handle_frame`, `handle_timeout`) and hands out frames to send
//! (`poll_transmit`) and what happened (`poll_event`); `poll_timeout`
//! says when it next needs the time. PDO payloads are not its business:
//! the DBC decodes them.
//!
//! `sdo` (client and server), `od` (an object dictionary, for the virtual
//! devices), `emcy`, `cia402` (the drive's state machine as chainrig
//! drives it) are the parts.

pub mod cia402;
pub mod emcy;
pub mod od;
pub mod sdo;

use std::collections::VecDeque;

use crate::config::{CanopenSection, SdoWrite};
use crate::core::canopen::emcy::{EMCY_BASE, Emergency};
use crate::core::canopen::sdo::{SDO_TX_BASE, SdoClient, SdoOutcome, abort_text};
use crate::core::events::AbortCause;
use crate::core::frame::Frame;
use crate::math::units::{MS_PER_NS, NS_PER_MS};

/// CAN id of NMT commands.
pub const NMT_ID: u32 = 0x000;
/// CAN id of SYNC.
pub const SYNC_ID: u32 = 0x080;
/// Base of heartbeat CAN ids: a node's heartbeat is on 0x700 + its id.
pub const HEARTBEAT_BASE: u32 = 0x700;

/// NMT commands (CiA 301 §7.2.8.3.1).
pub const NMT_START: u8 = 0x01;
/// Stop: the node leaves Operational.
pub const NMT_STOP: u8 = 0x02;
/// Enter pre-operational.
pub const NMT_PRE_OPERATIONAL: u8 = 0x80;
/// Reset the node (application and communication).
pub const NMT_RESET_NODE: u8 = 0x81;
/// Reset the node's communication.
pub const NMT_RESET_COMMUNICATION: u8 = 0x82;

/// Heartbeat states.
pub const HB_BOOT_UP: u8 = 0x00;
/// The node is stopped.
pub const HB_STOPPED: u8 = 0x04;
/// The node is operational.
pub const HB_OPERATIONAL: u8 = 0x05;
/// The node is pre-operational.
pub const HB_PRE_OPERATIONAL: u8 = 0x7F;

/// A heartbeat state's name, for messages.
pub fn nmt_state_name(s: u8) -> &'static str {
    match s {
        HB_BOOT_UP => "boot-up",
        HB_STOPPED => "stopped",
        HB_OPERATIONAL => "operational",
        HB_PRE_OPERATIONAL => "pre-operational",
        _ => "unknown state",
    }
}

/// An NMT command frame to `node` (0: all nodes).
pub fn nmt_frame(command: u8, node: u8, t_ns: u64) -> Frame {
    Frame {
        timestamp_ns: t_ns,
        id: NMT_ID,
        dlc: 2,
        data: [command, node, 0, 0, 0, 0, 0, 0],
        ..Frame::default()
    }
}

/// A heartbeat (or, with `HB_BOOT_UP`, the boot-up message) of `node`.
pub fn heartbeat_frame(node: u8, state: u8, t_ns: u64) -> Frame {
    Frame {
        timestamp_ns: t_ns,
        id: HEARTBEAT_BASE + u32::from(node),
        dlc: 1,
        data: [state, 0, 0, 0, 0, 0, 0, 0],
        ..Frame::default()
    }
}

/// What the master reports.
#[derive(Debug, Clone, PartialEq)]
pub enum MasterEvent {
    /// Every node booted, was configured and checked, and is started.
    Ready,
    /// The plan must stop: start-up failed, a heartbeat is missing, a node
    /// rebooted or left operational.
    Abort {
        /// The abort cause (`Startup`, `HeartbeatLost`, `NodeReset`).
        cause: AbortCause,
        /// What happened, naming the node.
        message: String,
    },
    /// A node sent an emergency (not an error reset): the caller decides
    /// whose fault it is (an actuator's, or a transducer's).
    Emergency {
        /// The node's name in `[[canopen.nodes]]`.
        node: String,
        /// The emergency as sent.
        emcy: Emergency,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    Write(u16, u8, Vec<u8>),
    Check(u16, u8, Vec<u8>),
    Name(String),
}

#[derive(Debug, Clone)]
struct Node {
    id: u8,
    name: String,
    hb_timeout_ns: u64,
    last_hb_ns: u64,
    booted: bool,
    /// Its heartbeat has said operational since NMT start: a heartbeat
    /// sent before the node took the start may still say pre-operational.
    started: bool,
    steps: Vec<Step>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Booting { since_ns: u64 },
    Configuring { node: usize, step: usize },
    Operational,
}

/// The CANopen master, sans-IO: NMT reset and start, the nodes' start-up
/// SDO writes read back and checked, chainrig's heartbeat, SYNC, heartbeat
/// consumers and EMCY; timed by the frames' clock.
pub struct Master {
    master_id: u8,
    heartbeat_ns: u64,
    sync_ns: Option<u64>,
    boot_timeout_ns: u64,
    sdo_timeout_ns: u64,
    nodes: Vec<Node>,
    phase: Phase,
    sdo: Option<SdoClient>,
    next_hb_ns: u64,
    next_sync_ns: u64,
    /// When NMT start went out.
    started_ns: u64,
    out: VecDeque<Frame>,
    events: VecDeque<MasterEvent>,
}

fn hex(b: &[u8]) -> String {
    let mut v = 0u64;
    for (i, x) in b.iter().take(8).enumerate() {
        v |= u64::from(*x) << (8 * i);
    }
    format!("{v:#x}")
}

impl Master {
    /// `extra`: writes the actuators add to their nodes (mode, limits,
    /// heartbeat consumer), after the node's own `sdo` list.
    pub fn new(cfg: &CanopenSection, extra: &[(String, SdoWrite)]) -> Master {
        let nodes = cfg
            .nodes
            .iter()
            .map(|n| {
                let mut writes: Vec<SdoWrite> = vec![SdoWrite {
                    index: 0x1017,
                    sub: 0,
                    size: 2,
                    value: i64::from(n.heartbeat_ms),
                    check: true,
                }];
                writes.extend(n.sdo.iter().copied());
                writes.extend(
                    extra
                        .iter()
                        .filter(|(name, _)| *name == n.name)
                        .map(|e| e.1),
                );
                let mut steps: Vec<Step> = writes
                    .iter()
                    .map(|w| Step::Write(w.index, w.sub, w.bytes()))
                    .collect();
                if let Some(name) = &n.device_name {
                    steps.push(Step::Name(name.clone()));
                }
                // Each object once, with the value written last.
                let mut checked: Vec<(u16, u8)> = Vec::new();
                for w in writes.iter().rev().filter(|w| w.check) {
                    if !checked.contains(&(w.index, w.sub)) {
                        checked.push((w.index, w.sub));
                        steps.push(Step::Check(w.index, w.sub, w.bytes()));
                    }
                }
                Node {
                    id: n.node_id,
                    name: n.name.clone(),
                    hb_timeout_ns: (n.heartbeat_timeout_ms * NS_PER_MS) as u64,
                    last_hb_ns: 0,
                    booted: false,
                    started: false,
                    steps,
                }
            })
            .collect();
        Master {
            master_id: cfg.master_node_id,
            heartbeat_ns: u64::from(cfg.heartbeat_ms) * NS_PER_MS as u64,
            sync_ns: (cfg.sync_period_ms > 0.0).then_some((cfg.sync_period_ms * NS_PER_MS) as u64),
            boot_timeout_ns: (cfg.boot_timeout_ms * NS_PER_MS) as u64,
            sdo_timeout_ns: (cfg.sdo_timeout_ms * NS_PER_MS) as u64,
            nodes,
            phase: Phase::Idle,
            sdo: None,
            next_hb_ns: 0,
            next_sync_ns: 0,
            started_ns: 0,
            out: VecDeque::with_capacity(16),
            events: VecDeque::new(),
        }
    }

    /// Every node is configured and started, and being watched.
    pub fn is_operational(&self) -> bool {
        self.phase == Phase::Operational
    }

    /// The master is resetting or configuring the nodes.
    pub fn is_starting(&self) -> bool {
        matches!(
            self.phase,
            Phase::Booting { .. } | Phase::Configuring { .. }
        )
    }

    /// The node with this name's id.
    pub fn node_id(&self, name: &str) -> Option<u8> {
        self.nodes.iter().find(|n| n.name == name).map(|n| n.id)
    }

    fn label(&self, i: usize) -> String {
        format!("node {} ({})", self.nodes[i].id, self.nodes[i].name)
    }

    /// The next frame to send, oldest first.
    pub fn poll_transmit(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// The next event for the caller, oldest first.
    pub fn poll_event(&mut self) -> Option<MasterEvent> {
        self.events.pop_front()
    }

    /// The next time `handle_timeout` has work: the heartbeat, SYNC, the
    /// boot-up or SDO deadline, the earliest heartbeat consumer deadline.
    pub fn poll_timeout(&self) -> Option<u64> {
        let mut t = self.next_hb_ns;
        if self.phase == Phase::Operational {
            if self.sync_ns.is_some() {
                t = t.min(self.next_sync_ns);
            }
            for n in &self.nodes {
                t = t.min(n.last_hb_ns + n.hb_timeout_ns + 1);
            }
        }
        if let Phase::Booting { since_ns } = self.phase {
            t = t.min(since_ns + self.boot_timeout_ns);
        }
        if let Some(d) = self.sdo.as_ref().and_then(|s| s.poll_timeout()) {
            t = t.min(d);
        }
        Some(t)
    }

    /// Plan start: every node reset (NMT reset node), then the boot-up wait.
    pub fn start(&mut self, now_ns: u64) {
        for n in &mut self.nodes {
            n.booted = false;
        }
        for n in &self.nodes {
            self.out.push_back(nmt_frame(NMT_RESET_NODE, n.id, now_ns));
        }
        self.sdo = None;
        self.phase = Phase::Booting { since_ns: now_ns };
    }

    /// Plan end (or a failed start): every node stopped; nothing watched.
    pub fn stop(&mut self, now_ns: u64) {
        for n in &self.nodes {
            self.out.push_back(nmt_frame(NMT_STOP, n.id, now_ns));
        }
        self.sdo = None;
        self.phase = Phase::Idle;
    }

    fn abort(&mut self, cause: AbortCause, message: String) {
        self.sdo = None;
        if self.phase != Phase::Operational {
            self.phase = Phase::Idle;
        }
        self.events.push_back(MasterEvent::Abort { cause, message });
    }

    /// Time has come to `now_ns`: send the heartbeat and SYNC when due,
    /// check boot-up, SDO and heartbeat deadlines.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        if now_ns >= self.next_hb_ns {
            self.out
                .push_back(heartbeat_frame(self.master_id, HB_OPERATIONAL, now_ns));
            self.next_hb_ns = now_ns + self.heartbeat_ns;
        }
        match self.phase {
            Phase::Operational => {
                if let Some(p) = self.sync_ns
                    && now_ns >= self.next_sync_ns
                {
                    self.out.push_back(Frame {
                        timestamp_ns: now_ns,
                        id: SYNC_ID,
                        dlc: 0,
                        ..Frame::default()
                    });
                    // Keep the grid: a late tick does not shift every later SYNC.
                    self.next_sync_ns = (self.next_sync_ns + p).max(now_ns + p / 2);
                }
                if let Some(i) = self
                    .nodes
                    .iter()
                    .position(|n| !n.started && now_ns > self.started_ns + n.hb_timeout_ns)
                {
                    let message = format!(
                        "{} did not become operational within {:.0} ms of NMT start (heartbeat_timeout_ms)",
                        self.label(i),
                        self.nodes[i].hb_timeout_ns as f64 * MS_PER_NS
                    );
                    // Once: the abort is what matters.
                    self.nodes[i].started = true;
                    self.abort(AbortCause::NodeReset, message);
                } else if let Some(i) = self
                    .nodes
                    .iter()
                    .position(|n| now_ns > n.last_hb_ns + n.hb_timeout_ns)
                {
                    let n = &self.nodes[i];
                    let message = format!(
                        "{}: no heartbeat for {:.0} ms (heartbeat_timeout_ms = {:.0})",
                        self.label(i),
                        (now_ns - n.last_hb_ns) as f64 * MS_PER_NS,
                        n.hb_timeout_ns as f64 * MS_PER_NS
                    );
                    // Once per loss: the abort is what matters, not its repetition.
                    self.nodes[i].last_hb_ns = now_ns;
                    self.abort(AbortCause::HeartbeatLost, message);
                }
            }
            Phase::Booting { since_ns } if now_ns >= since_ns + self.boot_timeout_ns => {
                let missing: Vec<String> = (0..self.nodes.len())
                    .filter(|&i| !self.nodes[i].booted)
                    .map(|i| self.label(i))
                    .collect();
                let message = format!(
                    "{} sent no boot-up within {:.0} ms of the NMT reset",
                    missing.join(", "),
                    self.boot_timeout_ns as f64 * MS_PER_NS
                );
                self.abort(AbortCause::Startup, message);
            }
            Phase::Configuring { node, step } => {
                if let Some((abort, _)) = self.sdo.as_mut().and_then(|s| s.handle_timeout(now_ns)) {
                    self.out.push_back(abort);
                    let message = format!(
                        "{}: {} got no SDO answer within {:.0} ms",
                        self.label(node),
                        self.describe_step(node, step),
                        self.sdo_timeout_ns as f64 * MS_PER_NS
                    );
                    self.abort(AbortCause::Startup, message);
                }
            }
            _ => {}
        }
    }

    fn describe_step(&self, node: usize, step: usize) -> String {
        match &self.nodes[node].steps[step] {
            Step::Write(i, s, d) => format!("writing {} to {i:#06X}:{s:02X}", hex(d)),
            Step::Check(i, s, _) => format!("reading back {i:#06X}:{s:02X}"),
            Step::Name(_) => "reading the device name 0x1008:00".to_string(),
        }
    }

    fn issue(&mut self, now_ns: u64) {
        loop {
            let Phase::Configuring { node, step } = self.phase else {
                return;
            };
            if node == self.nodes.len() {
                for n in &mut self.nodes {
                    n.last_hb_ns = now_ns;
                    n.started = false;
                }
                self.started_ns = now_ns;
                for n in &self.nodes {
                    self.out.push_back(nmt_frame(NMT_START, n.id, now_ns));
                }
                self.sdo = None;
                self.phase = Phase::Operational;
                self.next_sync_ns = now_ns;
                self.events.push_back(MasterEvent::Ready);
                return;
            }
            if step == self.nodes[node].steps.len() {
                self.phase = Phase::Configuring {
                    node: node + 1,
                    step: 0,
                };
                continue;
            }
            let id = self.nodes[node].id;
            let client = self
                .sdo
                .get_or_insert_with(|| SdoClient::new(id, self.sdo_timeout_ns));
            if client_node(client) != id {
                *client = SdoClient::new(id, self.sdo_timeout_ns);
            }
            let f = match &self.nodes[node].steps[step] {
                Step::Write(i, s, d) => client.download(*i, *s, d, now_ns),
                Step::Check(i, s, _) => client.upload(*i, *s, now_ns),
                Step::Name(_) => client.upload(0x1008, 0, now_ns),
            };
            self.out.push_back(f);
            return;
        }
    }

    /// A received frame: heartbeats, SDO answers and EMCY of the managed nodes; others are ignored.
    pub fn handle_frame(&mut self, f: &Frame) {
        if f.is_error || f.is_rtr || f.is_extended {
            return;
        }
        let t = f.timestamp_ns;
        let id = f.id;
        if (HEARTBEAT_BASE + 1..=HEARTBEAT_BASE + 127).contains(&id) && f.dlc >= 1 {
            let node = (id - HEARTBEAT_BASE) as u8;
            let Some(i) = self.nodes.iter().position(|n| n.id == node) else {
                return;
            };
            let state = f.data[0] & 0x7F;
            match self.phase {
                Phase::Booting { .. } if state == HB_BOOT_UP => {
                    self.nodes[i].booted = true;
                    if self.nodes.iter().all(|n| n.booted) {
                        self.phase = Phase::Configuring { node: 0, step: 0 };
                        self.issue(t);
                    }
                }
                Phase::Operational => {
                    self.nodes[i].last_hb_ns = t;
                    if state == HB_OPERATIONAL {
                        self.nodes[i].started = true;
                    } else if !self.nodes[i].started && state == HB_PRE_OPERATIONAL {
                        // Sent before it took the NMT start; judged by the
                        // start timeout in `handle_timeout`.
                    } else if state == HB_BOOT_UP {
                        let m = format!("{} rebooted mid-plan (boot-up message)", self.label(i));
                        self.abort(AbortCause::NodeReset, m);
                    } else if state != HB_OPERATIONAL {
                        let m = format!(
                            "{} left operational: its heartbeat says {}",
                            self.label(i),
                            nmt_state_name(state)
                        );
                        self.abort(AbortCause::NodeReset, m);
                    }
                }
                _ => {}
            }
            return;
        }
        if (EMCY_BASE + 1..=EMCY_BASE + 127).contains(&id) {
            let node = (id - EMCY_BASE) as u8;
            if let Some(i) = self.nodes.iter().position(|n| n.id == node)
                && self.phase != Phase::Idle
                && let Some(e) = Emergency::decode(node, &f.data, f.dlc)
                && e.code != 0
            {
                let name = self.nodes[i].name.clone();
                self.events.push_back(MasterEvent::Emergency {
                    node: name,
                    emcy: e,
                });
            }
            return;
        }
        if let Phase::Configuring { node, step } = self.phase
            && id == SDO_TX_BASE + u32::from(self.nodes[node].id)
            && let Some(client) = self.sdo.as_mut()
        {
            let (next, outcome) = client.handle_frame(f);
            if let Some(n) = next {
                self.out.push_back(n);
            }
            let Some(outcome) = outcome else {
                return;
            };
            let what = self.describe_step(node, step);
            let fail = match (outcome, &self.nodes[node].steps[step]) {
                (SdoOutcome::Done(_), Step::Write(..)) => None,
                (SdoOutcome::Done(got), Step::Check(i, s, want)) => {
                    let mut g = got.clone();
                    g.resize(want.len(), 0);
                    (g != *want || got.len() > want.len()).then(|| {
                        format!(
                            "read back {i:#06X}:{s:02X} = {}, wrote {}",
                            hex(&got),
                            hex(want)
                        )
                    })
                }
                (SdoOutcome::Done(got), Step::Name(want)) => {
                    let text = String::from_utf8_lossy(&got);
                    let text = text.trim_end_matches('\0');
                    (text != want).then(|| {
                        format!("device name (0x1008) is \"{text}\", the config expects \"{want}\"")
                    })
                }
                (SdoOutcome::Abort(code), _) => Some(format!(
                    "{what} refused: SDO abort {code:#010x} ({})",
                    abort_text(code)
                )),
                (SdoOutcome::Timeout, _) => Some(format!("{what}: SDO timeout")),
                (SdoOutcome::Protocol(p), _) => Some(format!("{what}: {p}")),
            };
            match fail {
                Some(m) => {
                    let message = format!("{}: {m}", self.label(node));
                    self.abort(AbortCause::Startup, message);
                }
                None => {
                    self.phase = Phase::Configuring {
                        node,
                        step: step + 1,
                    };
                    self.issue(t);
                }
            }
        }
    }
}

fn client_node(c: &SdoClient) -> u8 {
    c.node()
}
