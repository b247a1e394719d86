//! `chainrig rig-sim`: the virtual rig as a real-time process on a CAN
//! interface. It follows DriveCommand and BrakeCommand, emits the
//! transducer and status frames at their real rates, and stops on its own
//! (drive and brake watchdogs) when commands stop for more than 200 ms —
//! the rig is safe whether or not chainrig is alive. Faults are injected
//! from the command line, timed from the first enabled DriveCommand.

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use socketcan::Socket;

use crate::config::LoadedConfig;
use crate::core::dbc::DecodeTable;
use crate::core::frame::{CAN_ERR_BUSOFF, Frame};
use crate::core::protocol::{STATE_DISABLED, STATE_ENABLED, STATE_FAULT, STATE_WATCHDOG};
use crate::io::can::{from_socketcan, open_blocking, to_socketcan};
use crate::math::units::NS_PER_S;
use crate::sim::rig::{Actuator, SimItem, Truth, VirtualRig};

/// The reference rig's drive and brake watchdog (`safety.actuator_watchdog_ms`).
pub const WATCHDOG: Duration = Duration::from_millis(200);

/// A fault `rig-sim --fault KIND@SECONDS` injects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// TorqueIn status: fault bit.
    Sensor,
    /// TorqueIn status: overload bit.
    Overload,
    /// SpeedIn frames stop.
    Stale,
    /// The output shaft slows to 80 % of the tooth ratio.
    ChainSkip,
    /// One error frame saying bus-off.
    BusOff,
    /// DriveStatus fault code 7; the drive disables itself.
    DriveFault,
    /// BrakeStatus fault code 9; the brake releases.
    BrakeFault,
    /// 2 % of transducer frames lost from then on.
    Drops,
    /// CANopen: torque_in sends an EMCY (0x5000, device hardware).
    Emcy,
    /// CANopen: encoder_out's heartbeat stops.
    HeartbeatLoss,
    /// CANopen: encoder_in reboots mid-plan.
    Reboot,
    /// CANopen: the drive refuses the start-up write of 0x607F (SDO abort);
    /// in force from the start, whatever the time.
    SdoAbort,
    /// CANopen: the drive trips on over-speed (EMCY 0x8400, Fault).
    Overspeed,
    /// The drive's command watchdog trips, as if its commands were lost on
    /// the wire; it stays stopped until a disabled command re-arms it.
    DriveWatchdog,
}

/// A `--fault` that is not `KIND@SECONDS` with a known kind and a time ≥ 0.
#[derive(Debug, thiserror::Error)]
#[error(
    "--fault {found}: expected KIND@SECONDS with KIND one of sensor, overload, stale, chain-skip, bus-off, drive-fault, brake-fault, drops, drive-watchdog, and with --canopen emcy, heartbeat-loss, reboot, sdo-abort, overspeed (e.g. sensor@6.5)"
)]
pub struct FaultSpecError {
    /// The `--fault` value as given.
    pub found: String,
}

impl std::str::FromStr for FaultKind {
    type Err = ();
    fn from_str(s: &str) -> Result<FaultKind, ()> {
        Ok(match s {
            "sensor" => FaultKind::Sensor,
            "overload" => FaultKind::Overload,
            "stale" => FaultKind::Stale,
            "chain-skip" => FaultKind::ChainSkip,
            "bus-off" => FaultKind::BusOff,
            "drive-fault" => FaultKind::DriveFault,
            "brake-fault" => FaultKind::BrakeFault,
            "drops" => FaultKind::Drops,
            "emcy" => FaultKind::Emcy,
            "heartbeat-loss" => FaultKind::HeartbeatLoss,
            "reboot" => FaultKind::Reboot,
            "sdo-abort" => FaultKind::SdoAbort,
            "overspeed" => FaultKind::Overspeed,
            "drive-watchdog" => FaultKind::DriveWatchdog,
            _ => return Err(()),
        })
    }
}

/// `KIND@SECONDS`, seconds after the first enabled DriveCommand.
pub fn parse_fault(spec: &str) -> Result<(FaultKind, f64), FaultSpecError> {
    let err = || FaultSpecError {
        found: spec.to_string(),
    };
    let (k, t) = spec.split_once('@').ok_or_else(err)?;
    let kind = k.parse().map_err(|_| err())?;
    let t: f64 = t.parse().map_err(|_| err())?;
    if !(t.is_finite() && t >= 0.0) {
        return Err(err());
    }
    Ok((kind, t))
}

/// Why `chainrig rig-sim` stopped.
#[derive(Debug, thiserror::Error)]
pub enum RigSimError {
    /// The CAN interface could not be opened.
    #[error(transparent)]
    Open(#[from] crate::io::can::CanOpenError),
    /// The virtual rig could not be built or stepped.
    #[error(transparent)]
    Sim(#[from] crate::sim::rig::SimError),
    /// The DBC could not be loaded, or lacks a reference-protocol signal.
    #[error(transparent)]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    /// The CANopen personality could not be built.
    #[error(transparent)]
    Canopen(#[from] crate::sim::canopen::CanopenSimError),
    /// Reading or writing the CAN socket failed.
    #[error("CAN interface `{iface}`: {source}")]
    Io {
        /// The interface's name.
        iface: String,
        /// The IO error.
        source: std::io::Error,
    },
}

/// The drive's and brake's own watchdogs: each stops its actuator when its
/// command has not come for more than 200 ms, and stays stopped (State 2)
/// until it is sent a disabled command: a tripped drive restarts only on a
/// fresh enable, never at the old setpoint by itself.
#[derive(Debug, Clone, Copy)]
pub struct Watchdogs {
    /// `safety.actuator_watchdog_ms`: what the rig's drive and brake have.
    limit: Duration,
    last: [Option<Instant>; 2],
    latched: [bool; 2],
    /// Fault injection: trip as if the commands had been lost on the wire.
    pub force_trip: [bool; 2],
}

impl Default for Watchdogs {
    fn default() -> Self {
        Watchdogs::new(WATCHDOG)
    }
}

impl Watchdogs {
    /// Watchdogs that trip after `limit` without a command.
    pub fn new(limit: Duration) -> Watchdogs {
        Watchdogs {
            limit,
            last: [None; 2],
            latched: [false; 2],
            force_trip: [false; 2],
        }
    }

    /// The configured watchdog of `config`'s actuators.
    pub fn of(config: &crate::config::RigConfig) -> Watchdogs {
        Watchdogs::new(Duration::from_secs_f64(
            config.safety.actuator_watchdog_ms * 1e-3,
        ))
    }

    /// How long an actuator may go without a command.
    pub fn limit(&self) -> Duration {
        self.limit
    }

    /// A command for `a`; `enable` is its Enable bit.
    pub fn on_command(&mut self, a: Actuator, enable: bool, now: Instant) {
        let k = a as usize;
        self.last[k] = Some(now);
        if !enable {
            self.latched[k] = false;
        }
    }

    /// Sets the actuators' enables and states from commands, faults and
    /// watchdogs; returns (drive state, brake state).
    pub fn apply(&mut self, rig: &mut VirtualRig, now: Instant) -> (u8, u8) {
        for k in 0..2 {
            let late = self.last[k].is_some_and(|l| now.duration_since(l) > self.limit);
            if late || std::mem::take(&mut self.force_trip[k]) {
                self.latched[k] = true;
            }
        }
        let f = rig.follow_mut();
        let state = |k: usize, fault: u8, enable: bool| {
            if fault != 0 {
                STATE_FAULT
            } else if self.latched[k] {
                STATE_WATCHDOG
            } else if self.last[k].is_none() || !enable {
                STATE_DISABLED
            } else {
                STATE_ENABLED
            }
        };
        let d = state(0, f.drive_fault, f.drive_enable);
        let b = state(1, f.brake_fault, f.brake_enable);
        f.drive_enable &= d == STATE_ENABLED;
        f.brake_enable &= b == STATE_ENABLED;
        f.drive_state = d;
        f.brake_state = b;
        (d, b)
    }
}

/// How `chainrig rig-sim` runs.
pub struct RigSimOptions {
    /// The CAN interface to run on.
    pub iface: String,
    /// The rig's physics and imperfections.
    pub truth: Truth,
    /// Faults to inject: (kind, seconds after the start).
    pub faults: Vec<(FaultKind, f64)>,
    /// The lateral offset the rig is set to, degrees (set by hand on a real rig).
    pub offset_deg: f64,
    /// Stop after this long, s; None runs until interrupted.
    pub duration_s: Option<f64>,
    /// The CANopen personality (the config needs `[canopen]`).
    pub canopen: bool,
}

fn apply(rig: &mut VirtualRig, kind: FaultKind) -> Option<Frame> {
    let f = rig.follow_mut();
    match kind {
        FaultKind::Sensor => f.sensor_fault = true,
        FaultKind::Overload => f.sensor_overload = true,
        FaultKind::Stale => f.stale_speed_in = true,
        FaultKind::ChainSkip => f.output_speed_factor = 0.8,
        FaultKind::DriveFault => f.drive_fault = 7,
        FaultKind::BrakeFault => f.brake_fault = 9,
        FaultKind::Drops => f.extra_drop_probability = 0.02,
        FaultKind::Emcy
        | FaultKind::HeartbeatLoss
        | FaultKind::Reboot
        | FaultKind::SdoAbort
        | FaultKind::Overspeed => {
            eprintln!("rig-sim: {kind:?} needs --canopen; ignored");
        }
        // The caller trips the watchdog itself.
        FaultKind::DriveWatchdog => {}
        FaultKind::BusOff => {
            return Some(Frame {
                id: CAN_ERR_BUSOFF,
                is_error: true,
                dlc: 8,
                ..Frame::default()
            });
        }
    }
    None
}

/// Runs until `duration_s` (or forever). Reports state changes on stderr.
pub fn run(loaded: &LoadedConfig, opts: RigSimOptions) -> Result<(), RigSimError> {
    // The rig's time is kept by this loop as the daemon's is by its own:
    // real-time where the system grants it, like the daemon.
    let rt = crate::io::realtime::request(loaded.config.daemon.realtime_priority);
    match (&rt.error, rt.granted) {
        (Some(e), _) => eprintln!("rig-sim: daemon.realtime_priority: {e}"),
        (None, true) => eprintln!("rig-sim: bus loop at SCHED_FIFO priority {}", rt.priority),
        _ => {}
    }
    if opts.canopen {
        return run_canopen(loaded, opts);
    }
    let iface = opts.iface.clone();
    let sock = open_blocking(&iface, "--iface")?;
    let io = |source| RigSimError::Io {
        iface: iface.clone(),
        source,
    };
    sock.set_nonblocking(true).map_err(io)?;
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
    let mut truth = opts.truth;
    truth.start_ns = crate::io::can::now_ns();
    let dt = Duration::from_nanos((NS_PER_S / truth.rate_hz).round() as u64);
    let mut rig = VirtualRig::follower(&loaded.config, table, truth)?;
    rig.follow_mut().offset_deg = opts.offset_deg;
    let start = Instant::now();
    let mut pacer = Pacer::new(start, rig.truth().start_ns, dt);
    let mut watchdogs = Watchdogs::of(&loaded.config);
    let mut t0: Option<Instant> = None;
    let mut pending: Vec<(FaultKind, f64)> = opts.faults.clone();
    let mut items = Vec::with_capacity(16);
    let mut states = (u8::MAX, u8::MAX);
    let mut tx_full = 0u64;
    eprintln!(
        "rig-sim: on {iface} at {} Hz, watchdogs {} ms",
        NS_PER_S / dt.as_nanos() as f64,
        watchdogs.limit().as_millis()
    );
    loop {
        let now = Instant::now();
        pacer.wake(now);
        loop {
            match sock.read_frame() {
                Ok(f) => {
                    let frame = from_socketcan(&f, 0);
                    if let Some(a) = rig.on_command(&frame) {
                        let enable = match a {
                            Actuator::Drive => rig.follow().drive_enable,
                            Actuator::Brake => rig.follow().brake_enable,
                        };
                        watchdogs.on_command(a, enable, now);
                        if a == Actuator::Drive && rig.follow().drive_enable && t0.is_none() {
                            t0 = Some(now);
                            eprintln!("rig-sim: drive enabled: fault clock starts");
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // Interface down and similar: the watchdogs take care of it.
                Err(_) => break,
            }
        }
        if let Some(t0) = t0 {
            let since = now.duration_since(t0).as_secs_f64();
            let mut i = 0;
            while i < pending.len() {
                if since >= pending[i].1 {
                    let (kind, at) = pending.remove(i);
                    eprintln!("rig-sim: injecting {kind:?} at {at} s");
                    if kind == FaultKind::DriveWatchdog {
                        watchdogs.force_trip[Actuator::Drive as usize] = true;
                    }
                    if let Some(err) = apply(&mut rig, kind) {
                        let _ = sock.write_frame(&to_socketcan(&err));
                    }
                } else {
                    i += 1;
                }
            }
        }
        let (drive_state, brake_state) = watchdogs.apply(&mut rig, now);
        if (drive_state, brake_state) != states {
            states = (drive_state, brake_state);
            eprintln!(
                "rig-sim: t={:.3} s drive state {drive_state}, brake state {brake_state}, {:.1} rpm",
                start.elapsed().as_secs_f64(),
                rig.speed_in_rpm()
            );
        }
        items.clear();
        rig.step(&mut items)?;
        for item in &items {
            if let SimItem::Frame(_, f) = item {
                let frame = to_socketcan(f);
                // A full send queue is back-pressure, as on a real controller:
                // wait a little rather than lose the frame.
                for _ in 0..100 {
                    match sock.write_frame(&frame) {
                        // ENOBUFS is how a full CAN queue usually says it.
                        Err(e)
                            if e.kind() == ErrorKind::WouldBlock
                                || e.raw_os_error() == Some(libc::ENOBUFS) =>
                        {
                            tx_full += 1;
                            std::thread::sleep(Duration::from_micros(100));
                        }
                        _ => break,
                    }
                }
            }
        }
        if !pacer.next_step(opts.duration_s, tx_full) {
            return Ok(());
        }
    }
}

/// The rig's real-time pace: one step per `dt`, and the clock that
/// received frames are stamped by.
///
/// Rig time is stepped, so after a stall it runs behind the wall clock
/// until the loop has caught up. A frame stamped with the lagging rig
/// time would start a heartbeat consumer early: caught up, the rig would
/// trip it sooner than its consumer time after the bus saw the heartbeat
/// (seen in a slow guest: 589 ms for a 600 ms consumer). Frames are
/// therefore stamped with the time elapsed at reading, which is never
/// before the kernel's own stamp, less the ticks given up after long
/// stalls: the clock the rig steps by.
struct Pacer {
    start: Instant,
    start_ns: u64,
    dt: Duration,
    next: Instant,
    dropped_ns: u64,
}

impl Pacer {
    /// Far behind (a stopped process, an overloaded machine), the missed
    /// time is not replayed in one burst; less than this is caught up.
    const GIVE_UP: Duration = Duration::from_millis(250);

    fn new(start: Instant, start_ns: u64, dt: Duration) -> Pacer {
        Pacer {
            start,
            start_ns,
            dt,
            next: start,
            dropped_ns: 0,
        }
    }

    /// At the top of each pass, before frames are read and stamped: far
    /// behind, the missed ticks are given up here, so that a frame read
    /// just after a long stall is stamped on the rig's new time.
    fn wake(&mut self, now: Instant) {
        if self.next + Self::GIVE_UP < now {
            self.dropped_ns += (now - self.next).as_nanos() as u64;
            self.next = now;
        }
    }

    /// After a step: how long to sleep before the next one, if at all.
    fn tick(&mut self, now: Instant) -> Option<Duration> {
        self.next += self.dt;
        (self.next > now).then(|| self.next - now)
    }

    /// After a step: false once `duration_s` is over (said on stderr, with
    /// how often the send queue was full), else sleeps until the next step
    /// is due and says true.
    fn next_step(&mut self, duration_s: Option<f64>, tx_full: u64) -> bool {
        if let Some(d) = duration_s
            && self.start.elapsed().as_secs_f64() >= d
        {
            eprintln!("rig-sim: done ({tx_full} times the send queue was full)");
            return false;
        }
        if let Some(wait) = self.tick(Instant::now()) {
            std::thread::sleep(wait);
        }
        true
    }

    /// The stamp of a frame read at `now`; never before the rig's own time.
    fn stamp_ns(&self, now: Instant, rig_now_ns: u64) -> u64 {
        let elapsed_ns =
            (now.duration_since(self.start).as_nanos() as u64).saturating_sub(self.dropped_ns);
        (self.start_ns + elapsed_ns).max(rig_now_ns)
    }
}

/// Writes a frame, waiting a little on a full send queue (back-pressure,
/// as on a real controller) rather than losing it.
fn write_waiting(sock: &socketcan::CanSocket, f: &Frame, tx_full: &mut u64) {
    let frame = to_socketcan(f);
    for _ in 0..100 {
        match sock.write_frame(&frame) {
            Err(e)
                if e.kind() == ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                *tx_full += 1;
                std::thread::sleep(Duration::from_micros(100));
            }
            _ => break,
        }
    }
}

/// `rig-sim --canopen`: the CANopen devices in real time. Their own
/// heartbeat consumers are the watchdogs; faults are timed from the
/// drive's first "operation enabled".
fn run_canopen(loaded: &LoadedConfig, opts: RigSimOptions) -> Result<(), RigSimError> {
    use crate::sim::canopen::{CanopenFault, CanopenRig};
    let iface = opts.iface.clone();
    let sock = open_blocking(&iface, "--iface")?;
    let io = |source| RigSimError::Io {
        iface: iface.clone(),
        source,
    };
    sock.set_nonblocking(true).map_err(io)?;
    let mut truth = opts.truth;
    truth.start_ns = crate::io::can::now_ns();
    let dt = Duration::from_nanos((NS_PER_S / truth.rate_hz).round() as u64);
    let mut rig = CanopenRig::new(&loaded.config, truth, &loaded.source)?;
    rig.physics().follow_mut().offset_deg = opts.offset_deg;
    let mut pending: Vec<(FaultKind, f64)> = Vec::new();
    for (kind, at) in opts.faults {
        match kind {
            FaultKind::SdoAbort => {
                eprintln!("rig-sim: the drive refuses writes of 0x607F:00");
                rig.refuse_drive_write(0x607F, 0);
            }
            k => pending.push((k, at)),
        }
    }
    let start = Instant::now();
    let mut pacer = Pacer::new(start, rig.physics().truth().start_ns, dt);
    let mut t0: Option<Instant> = None;
    let mut items = Vec::with_capacity(32);
    let mut answers = Vec::with_capacity(8);
    let mut states = rig.axis_states();
    let mut tx_full = 0u64;
    eprintln!(
        "rig-sim: CANopen personality on {iface} at {} Hz",
        NS_PER_S / dt.as_nanos() as f64
    );
    loop {
        let now = Instant::now();
        pacer.wake(now);
        loop {
            match sock.read_frame() {
                Ok(f) => {
                    let at_ns = pacer.stamp_ns(Instant::now(), rig.now_ns());
                    let frame = from_socketcan(&f, at_ns);
                    answers.clear();
                    rig.on_frame(&frame, &mut answers);
                    for a in &answers {
                        write_waiting(&sock, a, &mut tx_full);
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(_) => break,
            }
        }
        if t0.is_none() && rig.drive_enabled_once {
            t0 = Some(now);
            eprintln!("rig-sim: drive operation enabled: fault clock starts");
        }
        if let Some(t0) = t0 {
            let since = now.duration_since(t0).as_secs_f64();
            let mut i = 0;
            while i < pending.len() {
                if since >= pending[i].1 {
                    let (kind, at) = pending.remove(i);
                    eprintln!("rig-sim: injecting {kind:?} at {at} s");
                    let c = match kind {
                        FaultKind::Emcy => Some(CanopenFault::Emcy),
                        FaultKind::HeartbeatLoss => Some(CanopenFault::HeartbeatLoss),
                        FaultKind::Reboot => Some(CanopenFault::Reboot),
                        FaultKind::Overspeed => Some(CanopenFault::Overspeed),
                        _ => None,
                    };
                    match c {
                        Some(c) => {
                            answers.clear();
                            rig.inject(c, &mut answers);
                            for a in &answers {
                                write_waiting(&sock, a, &mut tx_full);
                            }
                        }
                        None => {
                            if let Some(err) = apply(rig.physics(), kind) {
                                let _ = sock.write_frame(&to_socketcan(&err));
                            }
                        }
                    }
                } else {
                    i += 1;
                }
            }
        }
        let s = rig.axis_states();
        if s != states {
            states = s;
            eprintln!(
                "rig-sim: t={:.3} s drive {}, brake {}, {:.1} rpm",
                start.elapsed().as_secs_f64(),
                s.0.name(),
                s.1.name(),
                rig.speed_in_rpm()
            );
        }
        items.clear();
        rig.step(&mut items)?;
        for item in &items {
            if let SimItem::Frame(_, f) = item {
                write_waiting(&sock, f, &mut tx_full);
            }
        }
        if !pacer.next_step(opts.duration_s, tx_full) {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rig::DRIVE_ACCEL_RPM_PER_S;

    /// The follower rig and its watchdogs stepped in simulated time; a
    /// drive command every 20 ms while `commanding`.
    struct Stand {
        rig: VirtualRig,
        dogs: Watchdogs,
        t0: Instant,
        items: Vec<SimItem>,
    }

    impl Stand {
        fn new() -> Stand {
            let loaded = LoadedConfig::reference();
            let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
            let truth = Truth::realistic(5, loaded.config.can.transducer_rate_hz);
            Stand {
                rig: VirtualRig::follower(&loaded.config, table, truth).unwrap(),
                dogs: Watchdogs::default(),
                t0: Instant::now(),
                items: Vec::new(),
            }
        }

        fn now(&self) -> Instant {
            self.t0 + Duration::from_nanos(self.rig.now_ns() - self.rig.truth().start_ns)
        }

        /// `s` seconds; `cmd` is (enable, rpm) of the drive command, if one is sent.
        fn run(&mut self, s: f64, cmd: Option<(bool, f64)>) -> u8 {
            let end = self.rig.now_ns() + (s * 1e9) as u64;
            let mut next_cmd = self.rig.now_ns();
            let mut state = 0;
            while self.rig.now_ns() < end {
                if let Some((enable, rpm)) = cmd
                    && self.rig.now_ns() >= next_cmd
                {
                    next_cmd += 20_000_000;
                    let f = self.rig.follow_mut();
                    f.drive_enable = enable;
                    f.speed_setpoint_rpm = rpm;
                    let now = self.now();
                    self.dogs.on_command(Actuator::Drive, enable, now);
                    self.dogs.on_command(Actuator::Brake, false, now);
                }
                let now = self.now();
                state = self.dogs.apply(&mut self.rig, now).0;
                self.items.clear();
                self.rig.step(&mut self.items).unwrap();
            }
            state
        }
    }

    #[test]
    fn a_tripped_drive_stays_stopped_until_a_fresh_enable_and_then_ramps_up() {
        let mut s = Stand::new();
        assert_eq!(s.run(3.0, Some((true, 300.0))), STATE_ENABLED);
        assert!(
            (s.rig.speed_in_rpm() - 300.0).abs() < 5.0,
            "{}",
            s.rig.speed_in_rpm()
        );
        // 300 ms without a command: the watchdog trips and the drive stops.
        assert_eq!(s.run(0.3, None), STATE_WATCHDOG);
        // Commands come back at the old setpoint: the drive does not follow.
        assert_eq!(s.run(3.0, Some((true, 300.0))), STATE_WATCHDOG);
        assert!(s.rig.speed_in_rpm() < 5.0, "{}", s.rig.speed_in_rpm());
        // A disabled command re-arms it; a fresh enable starts it, ramped.
        assert_eq!(s.run(0.1, Some((false, 0.0))), STATE_DISABLED);
        assert_eq!(s.run(0.1, Some((true, 300.0))), STATE_ENABLED);
        let limit = DRIVE_ACCEL_RPM_PER_S * 0.1;
        assert!(
            s.rig.speed_in_rpm() <= limit,
            "{} rpm after 0.1 s, above the drive's {limit} rpm ramp",
            s.rig.speed_in_rpm()
        );
        s.run(3.0, Some((true, 300.0)));
        assert!((s.rig.speed_in_rpm() - 300.0).abs() < 5.0);
    }

    #[test]
    fn an_injected_watchdog_trip_latches_like_a_lost_command() {
        let mut s = Stand::new();
        s.run(1.0, Some((true, 100.0)));
        s.dogs.force_trip[Actuator::Drive as usize] = true;
        assert_eq!(s.run(1.0, Some((true, 100.0))), STATE_WATCHDOG);
        assert!(!s.rig.follow().drive_enable);
    }

    /// The real-time loop with its clock fed by hand: 100 steps on time,
    /// then one stall of `stall`; the bus sees a heartbeat 50 ms into it,
    /// and the loop reads it when the stall ends. Returns (the heartbeat's
    /// stamp − the rig time at the stall's start, how long after the bus
    /// saw it a 600 ms consumer started at that stamp trips). `rig_stamp`
    /// stamps it with the rig's own time instead, as rig-sim once did.
    fn consumer_after_a_stall(stall: Duration, rig_stamp: bool) -> (u64, Duration) {
        const START_NS: u64 = 1_000_000_000_000;
        const CONSUMER_NS: u64 = 600_000_000;
        let dt = Duration::from_millis(1);
        let start = Instant::now();
        let mut p = Pacer::new(start, START_NS, dt);
        let mut wall = start;
        let mut rig_ns = START_NS;
        for _ in 0..100 {
            p.wake(wall);
            rig_ns += 1_000_000;
            let wait = p.tick(wall).expect("on time, the loop sleeps");
            wall += wait;
        }
        let stalled_at_ns = rig_ns;
        let bus_saw = wall + Duration::from_millis(50);
        wall += stall;
        p.wake(wall);
        let hb = if rig_stamp {
            rig_ns
        } else {
            p.stamp_ns(wall, rig_ns)
        };
        loop {
            // Checked before each step, as CanopenRig::step does.
            if rig_ns > hb + CONSUMER_NS {
                return (hb - stalled_at_ns, wall - bus_saw);
            }
            rig_ns += 1_000_000;
            // A step costs 10 µs: caught up once rig time has reached the loop's.
            wall += Duration::from_micros(10);
            if let Some(wait) = p.tick(wall) {
                wall += wait;
            }
            p.wake(wall);
        }
    }

    #[test]
    fn a_heartbeat_read_after_a_stall_starts_its_consumer_no_earlier_than_the_bus_saw_it() {
        let ms = Duration::from_millis;
        // Caught up afterwards (under GIVE_UP): stamped when read, 100 ms
        // on; the consumer trips 650 ms after the bus saw the heartbeat.
        let (stamp_ns, trips) = consumer_after_a_stall(ms(100), false);
        assert_eq!(stamp_ns, 100_000_000);
        assert!((ms(650)..ms(653)).contains(&trips), "{trips:?}");
        // Stamped with the lagging rig time, it tripped 50 ms early: the
        // 589 ms of a 600 ms consumer seen in a slow guest.
        let (stamp_ns, trips) = consumer_after_a_stall(ms(100), true);
        assert_eq!(stamp_ns, 0);
        assert!((ms(550)..ms(553)).contains(&trips), "{trips:?}");
        // Given up (over GIVE_UP): the stall's ticks are dropped before the
        // reading, so its stamp is the rig's new time and the consumer
        // waits its 600 ms after the reading, no longer.
        let (stamp_ns, trips) = consumer_after_a_stall(ms(400), false);
        assert_eq!(stamp_ns, 0);
        assert!((ms(950)..ms(953)).contains(&trips), "{trips:?}");
    }
}
