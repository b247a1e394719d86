//! The virtual rig's CANopen personality: the same physics (`rig`), with
//! CANopen devices in front of it. Per shaft a TIM40-like torque module
//! (TPDO1 torque, TPDO2 status) and a CiA 406 encoder; a CiA 402 drive
//! (profile velocity) and brake (profile torque) with the real power
//! state machine. Every device answers SDO from its own object dictionary
//! — its committed EDS (`rig-configs/canopen/`) at its defaults — obeys
//! NMT, boots with a boot-up message, produces its heartbeat (0x1017),
//! and transmits its PDOs by their communication and mapping parameters
//! only when operational. The drive and brake watch chainrig's heartbeat
//! (0x1016) and stop by themselves when it goes missing.
//!
//! The physics speaks the reference protocol in memory; its transducer
//! frames are decoded here (at the reference DBC's resolution, the same
//! as these devices') and become the devices' process values.

use crate::config::eds::Eds;
use crate::config::{CanopenSection, RigConfig};
use crate::core::canopen::cia402::State402;
use crate::core::canopen::emcy::{EMCY_BASE, Emergency};
use crate::core::canopen::od::ObjectDictionary;
use crate::core::canopen::sdo::SdoServer;
use crate::core::canopen::{
    HB_BOOT_UP, HB_OPERATIONAL, HB_PRE_OPERATIONAL, HB_STOPPED, HEARTBEAT_BASE, NMT_ID,
    NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION, NMT_RESET_NODE, NMT_START, NMT_STOP, SYNC_ID,
    heartbeat_frame,
};
use crate::core::dbc::DecodeTable;
use crate::core::frame::{Direction, Frame};
use crate::core::protocol::TransducerSignals;
use crate::math::units::{NS_PER_MS, S_PER_NS};
use crate::sim::rig::{SimError, SimItem, Truth, VirtualRig};

/// The virtual torque modules' EDS (TIM40-like), compiled in.
pub const TIM40_EDS: &str = include_str!("../../rig-configs/canopen/tim40.eds");
/// The virtual CiA 406 encoders' EDS, compiled in.
pub const ENCODER_EDS: &str = include_str!("../../rig-configs/canopen/encoder406.eds");
/// The virtual CiA 402 drive's EDS, compiled in.
pub const DRIVE_EDS: &str = include_str!("../../rig-configs/canopen/drive402.eds");
/// The virtual CiA 402 brake's EDS, compiled in.
pub const BRAKE_EDS: &str = include_str!("../../rig-configs/canopen/brake402.eds");
const REFERENCE_DBC: &str = include_str!("../../rig-configs/reference-rig.dbc");

/// The devices by the `[[canopen.nodes]]` names the virtual rig answers to.
pub const DEVICE_NAMES: [&str; 6] = [
    "torque_in",
    "torque_out",
    "encoder_in",
    "encoder_out",
    "drive",
    "brake",
];
const DRIVE: usize = 4;
const BRAKE: usize = 5;

/// How long a device takes from an NMT reset to its boot-up message.
const BOOT_NS: u64 = 20_000_000;

/// Faults the CANopen personality can be told to show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanopenFault {
    /// torque_in sends EMCY 0x5000 (device hardware).
    Emcy,
    /// encoder_out stops its heartbeat (its PDOs go on).
    HeartbeatLoss,
    /// encoder_in reboots (boot-up message, pre-operational, silent).
    Reboot,
    /// The drive trips on over-speed: EMCY 0x8400, Fault.
    Overspeed,
}

/// Why the CANopen virtual rig could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CanopenSimError {
    /// The rig's physics could not be built.
    #[error("virtual CANopen rig: {0}")]
    Sim(#[from] SimError),
    /// `[[canopen.nodes]]` lacks a device the virtual rig provides.
    #[error("virtual CANopen rig: {file}: key `canopen.nodes`: expected a node named \"{name}\" (the virtual rig's devices are {})", DEVICE_NAMES.join(", "))]
    MissingNode {
        /// The config's file name.
        file: String,
        /// The node name expected.
        name: &'static str,
    },
    /// The config has no `[canopen]` section.
    #[error("virtual CANopen rig: the config has no [canopen] section")]
    NoCanopen,
    /// A compiled-in EDS could not be read.
    #[error("virtual CANopen rig: {0}")]
    Eds(#[from] crate::config::eds::EdsError),
    /// The reference DBC could not be loaded.
    #[error("virtual CANopen rig: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
}

#[derive(Debug, Clone)]
struct Device {
    id: u8,
    eds: Eds,
    od: ObjectDictionary,
    sdo: SdoServer,
    nmt: u8,
    /// Booting after a reset: the boot-up message is due then.
    boot_at_ns: Option<u64>,
    next_hb_ns: u64,
    /// Per TPDO: when last sent, what, and SYNCs counted.
    last_tx_ns: [u64; 2],
    last_data: [Option<[u8; 8]>; 2],
    syncs: [u32; 2],
    /// Fault injection: no heartbeat.
    mute_heartbeat: bool,
    /// Heartbeat consumer: the producer's last heartbeat, and tripped.
    consumer_last_ns: Option<u64>,
    consumer_tripped: bool,
}

impl Device {
    fn new(eds_text: &str, file: &str, id: u8) -> Result<Device, CanopenSimError> {
        let eds = Eds::parse(eds_text, file)?;
        let od = ObjectDictionary::from_eds(&eds, id);
        Ok(Device {
            id,
            eds,
            od,
            sdo: SdoServer::new(id),
            nmt: HB_BOOT_UP,
            boot_at_ns: None,
            next_hb_ns: 0,
            last_tx_ns: [0; 2],
            last_data: [None; 2],
            syncs: [0; 2],
            mute_heartbeat: false,
            consumer_last_ns: None,
            consumer_tripped: false,
        })
    }

    /// Power-on or NMT reset node: the dictionary back to its defaults.
    fn reset(&mut self, now_ns: u64, application: bool) {
        if application {
            let refuse = self.od.refuse;
            self.od = ObjectDictionary::from_eds(&self.eds, self.id);
            self.od.refuse = refuse;
        }
        self.nmt = HB_BOOT_UP;
        self.boot_at_ns = Some(now_ns + BOOT_NS);
        self.last_data = [None; 2];
        self.consumer_last_ns = None;
        self.consumer_tripped = false;
    }

    fn operational(&self) -> bool {
        self.nmt == HB_OPERATIONAL
    }

    /// Heartbeat consumer 0x1016:01: (producer node, time in ns).
    fn consumer(&self) -> Option<(u8, u64)> {
        let v = self.od.get(0x1016, 1) as u32;
        let ms = u64::from(v & 0xFFFF);
        (ms > 0).then_some(((v >> 16) as u8, ms * NS_PER_MS as u64))
    }
}

/// A CiA 402 axis as the device runs it.
#[derive(Debug, Clone, Copy)]
struct Axis {
    state: State402,
    last_cw: u16,
    /// Quick stop: the speed the ramp has reached (drive), rpm.
    ramp_rpm: f64,
}

impl Axis {
    fn new() -> Axis {
        Axis {
            state: State402::SwitchOnDisabled,
            last_cw: 0,
            ramp_rpm: 0.0,
        }
    }

    /// CiA 402 figure 12 for the commands of table 28.
    fn on_controlword(&mut self, cw: u16, speed_rpm: f64) {
        use State402::*;
        let reset_edge = cw & 0x80 != 0 && self.last_cw & 0x80 == 0;
        self.last_cw = cw;
        let s = self.state;
        self.state = match s {
            Fault if reset_edge => SwitchOnDisabled,
            Fault | FaultReactionActive | NotReadyToSwitchOn => s,
            _ if cw & 0x80 != 0 => s,
            _ if cw & 0x02 == 0 => SwitchOnDisabled,
            OperationEnabled if cw & 0x04 == 0 => {
                self.ramp_rpm = speed_rpm;
                QuickStopActive
            }
            QuickStopActive => QuickStopActive,
            _ if cw & 0x04 == 0 => SwitchOnDisabled,
            SwitchOnDisabled if cw & 0x01 == 0 => ReadyToSwitchOn,
            SwitchOnDisabled => s,
            _ if cw & 0x01 == 0 => ReadyToSwitchOn,
            ReadyToSwitchOn => SwitchedOn,
            SwitchedOn if cw & 0x08 != 0 => OperationEnabled,
            OperationEnabled if cw & 0x08 == 0 => SwitchedOn,
            other => other,
        };
    }
}

/// The CANopen virtual rig: step it like [`VirtualRig`], feed it what is
/// on the bus with [`on_frame`](Self::on_frame).
pub struct CanopenRig {
    rig: VirtualRig,
    ref_table: DecodeTable,
    tx: TransducerSignals,
    devices: Vec<Device>,
    axes: [Axis; 2],
    items: Vec<SimItem>,
    master_id: u8,
    overspeed: bool,
    /// The drive first reached operation enabled (rig-sim's fault clock).
    pub drive_enabled_once: bool,
}

fn frame(id: u32, data: [u8; 8], dlc: u8, t_ns: u64) -> Frame {
    Frame {
        timestamp_ns: t_ns,
        id,
        dlc,
        data,
        ..Frame::default()
    }
}

impl CanopenRig {
    /// The CANopen personality for a config with `[canopen]`, its devices at
    /// the configured node ids, over `truth`'s physics; `file` names the config in errors.
    pub fn new(
        config: &RigConfig,
        truth: Truth,
        file: &str,
    ) -> Result<CanopenRig, CanopenSimError> {
        let co: &CanopenSection = config.canopen.as_ref().ok_or(CanopenSimError::NoCanopen)?;
        let ref_table = DecodeTable::from_dbc_str(REFERENCE_DBC, "reference-rig.dbc")?;
        let tx = TransducerSignals::bind(&ref_table)?;
        let rig = VirtualRig::follower(config, ref_table.clone(), truth)?;
        let start = rig.now_ns();
        let mut devices = Vec::new();
        for (k, name) in DEVICE_NAMES.iter().enumerate() {
            let node = co.node(name).ok_or(CanopenSimError::MissingNode {
                file: file.into(),
                name,
            })?;
            let (text, eds_file) = match k {
                0 | 1 => (TIM40_EDS, "tim40.eds"),
                2 | 3 => (ENCODER_EDS, "encoder406.eds"),
                DRIVE => (DRIVE_EDS, "drive402.eds"),
                _ => (BRAKE_EDS, "brake402.eds"),
            };
            let mut d = Device::new(text, eds_file, node.node_id)?;
            // Powered on with the rig: each boots once by itself.
            d.reset(start, false);
            devices.push(d);
        }
        Ok(CanopenRig {
            rig,
            ref_table,
            tx,
            devices,
            axes: [Axis::new(); 2],
            items: Vec::with_capacity(16),
            master_id: co.master_node_id,
            overspeed: false,
            drive_enabled_once: false,
        })
    }

    /// The rig's clock, ns since the Unix epoch.
    pub fn now_ns(&self) -> u64 {
        self.rig.now_ns()
    }

    /// The physics underneath, for fault injection and the offset.
    pub fn physics(&mut self) -> &mut VirtualRig {
        &mut self.rig
    }

    /// The input shaft's true speed, rpm.
    pub fn speed_in_rpm(&self) -> f64 {
        self.rig.speed_in_rpm()
    }

    /// The drive's and brake's CiA 402 states.
    pub fn axis_states(&self) -> (State402, State402) {
        (self.axes[0].state, self.axes[1].state)
    }

    /// Fault injection at start-up: the drive refuses writes to `index:sub`
    /// with an SDO abort (0x06090031, value too high).
    pub fn refuse_drive_write(&mut self, index: u16, sub: u8) {
        self.devices[DRIVE].od.refuse = Some(((index, sub), 0x0609_0031));
    }

    /// Inject a fault now; frames it causes at once go to `out`.
    pub fn inject(&mut self, fault: CanopenFault, out: &mut Vec<Frame>) {
        let now = self.now_ns();
        match fault {
            CanopenFault::Emcy => {
                let d = &self.devices[0];
                let e = Emergency {
                    node: d.id,
                    code: 0x5000,
                    register: 0x81,
                    vendor: [0; 5],
                };
                out.push(frame(EMCY_BASE + u32::from(d.id), e.encode(), 8, now));
            }
            CanopenFault::HeartbeatLoss => self.devices[3].mute_heartbeat = true,
            CanopenFault::Reboot => self.devices[2].reset(now, true),
            CanopenFault::Overspeed => self.overspeed = true,
        }
    }

    fn axis_fault(&mut self, k: usize, code: u16, register: u8, out: &mut Vec<Frame>, t_ns: u64) {
        let dev = if k == 0 { DRIVE } else { BRAKE };
        if self.axes[k].state == State402::Fault {
            return;
        }
        self.axes[k].state = State402::Fault;
        let d = &mut self.devices[dev];
        d.od.set(0x603F, 0, i64::from(code));
        d.od.set(0x1001, 0, i64::from(register));
        let e = Emergency {
            node: d.id,
            code,
            register,
            vendor: [0; 5],
        };
        out.push(frame(EMCY_BASE + u32::from(d.id), e.encode(), 8, t_ns));
    }

    /// A frame on the bus (from chainrig): NMT, SYNC, SDO, RPDOs,
    /// heartbeats. Answers go to `out`, stamped just after `f`.
    pub fn on_frame(&mut self, f: &Frame, out: &mut Vec<Frame>) {
        if f.is_error || f.is_rtr || f.is_extended {
            return;
        }
        let t = f.timestamp_ns + 100_000;
        if f.id == NMT_ID && f.dlc >= 2 {
            let (cmd, node) = (f.data[0], f.data[1]);
            let was_operational = [DRIVE, BRAKE].map(|dev| self.devices[dev].operational());
            for d in self
                .devices
                .iter_mut()
                .filter(|d| node == 0 || d.id == node)
            {
                if d.boot_at_ns.is_some()
                    && !matches!(cmd, NMT_RESET_NODE | NMT_RESET_COMMUNICATION)
                {
                    continue;
                }
                match cmd {
                    NMT_START => {
                        if d.nmt != HB_OPERATIONAL {
                            d.last_data = [None; 2];
                        }
                        d.nmt = HB_OPERATIONAL;
                    }
                    NMT_STOP => d.nmt = HB_STOPPED,
                    NMT_PRE_OPERATIONAL => d.nmt = HB_PRE_OPERATIONAL,
                    NMT_RESET_NODE => d.reset(f.timestamp_ns, true),
                    NMT_RESET_COMMUNICATION => d.reset(f.timestamp_ns, false),
                    _ => {}
                }
            }
            for (k, dev) in [(0, DRIVE), (1, BRAKE)] {
                if self.devices[dev].boot_at_ns.is_some() {
                    self.axes[k] = Axis::new();
                } else if was_operational[k]
                    && !self.devices[dev].operational()
                    && matches!(
                        self.axes[k].state,
                        State402::OperationEnabled | State402::QuickStopActive
                    )
                {
                    // A drive that applies its RPDOs on its own cycle has
                    // lost its master while powered: CiA 402's fault
                    // reaction, as a strict device does.
                    self.axis_fault(k, 0x8100, 0x11, out, t);
                }
            }
            return;
        }
        if f.id == SYNC_ID {
            for d in self.devices.iter_mut().filter(|d| d.operational()) {
                for n in 0..2u16 {
                    let ttype = d.od.get(0x1800 + n, 2);
                    if !(1..=240).contains(&ttype) {
                        continue;
                    }
                    d.syncs[n as usize] += 1;
                    if d.syncs[n as usize] as i64 >= ttype {
                        d.syncs[n as usize] = 0;
                        if let Some((cob, data, dlc)) = d.od.pack_tpdo(n) {
                            out.push(frame(cob, data, dlc, t));
                        }
                    }
                }
            }
            return;
        }
        if f.id == HEARTBEAT_BASE + u32::from(self.master_id) {
            for d in &mut self.devices {
                if d.consumer().is_some_and(|(p, _)| p == self.master_id) {
                    d.consumer_last_ns = Some(f.timestamp_ns);
                }
            }
            return;
        }
        let speed = self.rig.speed_in_rpm();
        for (k, d) in self.devices.iter_mut().enumerate() {
            if d.boot_at_ns.is_some() {
                continue;
            }
            if let Some((answer, _)) = d.sdo.handle_frame(f, &mut d.od) {
                out.push(Frame {
                    timestamp_ns: t,
                    ..answer
                });
                return;
            }
            if d.operational() && d.od.unpack_rpdo(0, f.id, &f.data, f.dlc) {
                if k == DRIVE || k == BRAKE {
                    let cw = d.od.get(0x6040, 0) as u16;
                    self.axes[k - DRIVE].on_controlword(cw, speed);
                }
                return;
            }
        }
    }

    /// One transducer period: physics, then every device's frames.
    pub fn step(&mut self, out: &mut Vec<SimItem>) -> Result<(), SimError> {
        let now = self.now_ns();
        let mut extra: Vec<Frame> = Vec::new();
        self.drive_axes(now, &mut extra);
        self.items.clear();
        self.rig.step(&mut self.items)?;
        let ref_ids = [0x101u32, 0x102, 0x111, 0x112];
        for item in std::mem::take(&mut self.items) {
            let SimItem::Frame(Direction::Rx, f) = item else {
                continue;
            };
            let Some(k) = ref_ids.iter().position(|&i| i == f.id) else {
                continue;
            };
            let d = &mut self.devices[k];
            let tb = &self.ref_table;
            if k < 2 {
                let x = self.tx.torque[k];
                d.od.set(0x2010, 0, tb.decode_bits(x.torque, &f.data) as i32 as i64);
                d.od.set(0x2011, 0, tb.decode_bits(x.status, &f.data) as i64);
            } else {
                let x = self.tx.speed[k - 2];
                d.od.set(0x6004, 0, tb.decode_bits(x.angle, &f.data) as i64);
                d.od.set(0x6030, 1, tb.decode_bits(x.speed, &f.data) as i32 as i64);
            }
            if d.operational() {
                Self::event_tpdos(d, f.timestamp_ns, &mut extra);
            }
        }
        for d in &mut self.devices {
            if let Some(at) = d.boot_at_ns
                && now >= at
            {
                d.boot_at_ns = None;
                d.nmt = HB_PRE_OPERATIONAL;
                extra.push(heartbeat_frame(d.id, HB_BOOT_UP, at));
                d.next_hb_ns = at;
            }
            let hb = d.od.get(0x1017, 0) as u64 * NS_PER_MS as u64;
            if d.boot_at_ns.is_none() && hb > 0 && now >= d.next_hb_ns {
                if d.next_hb_ns > 0 && !d.mute_heartbeat && d.nmt != HB_BOOT_UP {
                    extra.push(heartbeat_frame(d.id, d.nmt, now));
                }
                d.next_hb_ns = now.max(d.next_hb_ns) + hb;
            }
        }
        extra.sort_by_key(|f| f.timestamp_ns);
        out.extend(extra.into_iter().map(|f| SimItem::Frame(Direction::Rx, f)));
        Ok(())
    }

    /// Event-driven TPDOs (types 254/255): on change once the inhibit
    /// time is over, and when the event timer expires.
    fn event_tpdos(d: &mut Device, t_ns: u64, out: &mut Vec<Frame>) {
        for n in 0..2u16 {
            let ttype = d.od.get(0x1800 + n, 2);
            if ttype < 254 {
                continue;
            }
            let Some((cob, data, dlc)) = d.od.pack_tpdo(n) else {
                continue;
            };
            let i = n as usize;
            let since = t_ns.saturating_sub(d.last_tx_ns[i]);
            let inhibit_ns = d.od.get(0x1800 + n, 3) as u64 * 100_000;
            let timer_ns = d.od.get(0x1800 + n, 5) as u64 * NS_PER_MS as u64;
            let changed = d.last_data[i] != Some(data);
            if (changed && since >= inhibit_ns) || (timer_ns > 0 && since + 50_000 >= timer_ns) {
                d.last_tx_ns[i] = t_ns;
                d.last_data[i] = Some(data);
                out.push(frame(cob, data, dlc, t_ns));
            }
        }
    }

    /// The drive's and brake's state machines onto the physics: what they
    /// do with their targets, quick stops, heartbeat consumers and faults.
    fn drive_axes(&mut self, now: u64, out: &mut Vec<Frame>) {
        let dt_s = 1.0 / self.rig.truth().rate_hz;
        let speed = self.rig.speed_in_rpm();
        for (k, dev) in [(0usize, DRIVE), (1, BRAKE)] {
            let d = &self.devices[dev];
            if let Some((_, limit_ns)) = d.consumer()
                && d.operational()
                && !d.consumer_tripped
                && let Some(last) = d.consumer_last_ns
                && now > last + limit_ns
            {
                self.devices[dev].consumer_tripped = true;
                // Heartbeat consumer error: quick stop, then fault.
                if self.axes[k].state == State402::OperationEnabled {
                    self.axes[k].state = State402::QuickStopActive;
                    self.axes[k].ramp_rpm = speed;
                }
                let d = &mut self.devices[dev];
                d.od.set(0x603F, 0, 0x8130);
                d.od.set(0x1001, 0, 0x11);
                let e = Emergency {
                    node: d.id,
                    code: 0x8130,
                    register: 0x11,
                    vendor: [0; 5],
                };
                out.push(frame(EMCY_BASE + u32::from(d.id), e.encode(), 8, now));
            }
        }
        let max_raw = self.devices[DRIVE].od.get(0x607F, 0) as f64;
        if self.overspeed || (max_raw > 0.0 && speed.abs() > 1.1 * max_raw * 0.01) {
            self.overspeed = false;
            self.axis_fault(0, 0x8400, 0x21, out, now);
        }
        let d = &self.devices[DRIVE];
        let mode_ok = matches!(d.od.get(0x6060, 0), 3 | 9);
        let target_rpm = (d.od.get(0x60FF, 0) as f64 * 0.01).clamp(-max_raw * 0.01, max_raw * 0.01);
        let decel = d.od.get(0x6085, 0) as f64 * 0.01;
        let tripped = d.consumer_tripped;
        let a = &mut self.axes[0];
        let (enable, setpoint) = match a.state {
            State402::OperationEnabled => (true, if mode_ok { target_rpm } else { 0.0 }),
            State402::QuickStopActive => {
                a.ramp_rpm = (a.ramp_rpm - decel * dt_s).max(0.0);
                if a.ramp_rpm <= 0.0 {
                    a.state = if tripped {
                        State402::Fault
                    } else {
                        State402::SwitchOnDisabled
                    };
                }
                (true, a.ramp_rpm)
            }
            _ => (false, 0.0),
        };
        if enable && !self.drive_enabled_once && a.state == State402::OperationEnabled {
            self.drive_enabled_once = true;
        }
        let b = &self.devices[BRAKE];
        let rated_nm = b.od.get(0x6076, 0) as f64 * 1e-3;
        let max_pm = b.od.get(0x6072, 0) as f64;
        let brake_mode_ok = matches!(b.od.get(0x6060, 0), 4 | 10);
        let torque_nm = (b.od.get(0x6071, 0) as f64).clamp(0.0, max_pm) * rated_nm / 1000.0;
        let brake_tripped = b.consumer_tripped;
        let ba = &mut self.axes[1];
        let (brake_enable, brake_nm) = match ba.state {
            State402::OperationEnabled => (true, if brake_mode_ok { torque_nm } else { 0.0 }),
            State402::QuickStopActive => {
                // A brake's quick stop releases it.
                ba.state = if brake_tripped {
                    State402::Fault
                } else {
                    State402::SwitchOnDisabled
                };
                (false, 0.0)
            }
            _ => (false, 0.0),
        };
        let f = self.rig.follow_mut();
        f.drive_enable = enable;
        f.speed_setpoint_rpm = setpoint;
        f.brake_enable = brake_enable;
        f.torque_setpoint_nm = brake_nm;
        let sw = [
            self.axes[0].state.statusword(),
            self.axes[1].state.statusword(),
        ];
        let dd = &mut self.devices[DRIVE];
        dd.od.set(0x6041, 0, i64::from(sw[0]));
        dd.od.set(0x606C, 0, (speed / 0.01).round() as i64);
        let m = dd.od.get(0x6060, 0);
        dd.od.set(0x6061, 0, m);
        let bd = &mut self.devices[BRAKE];
        bd.od.set(0x6041, 0, i64::from(sw[1]));
        let actual_pm = if rated_nm > 0.0 {
            brake_nm / rated_nm * 1000.0
        } else {
            0.0
        };
        bd.od.set(0x6077, 0, actual_pm.round() as i64);
        let m = bd.od.get(0x6060, 0);
        bd.od.set(0x6061, 0, m);
    }

    /// Seconds of simulated time per step.
    pub fn dt_s(&self) -> f64 {
        (1.0 / self.rig.truth().rate_hz).max(S_PER_NS)
    }
}
