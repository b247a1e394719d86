//! The rig configuration: what a rig is made of, as a TOML file beside its
//! DBC. Every error names the file, the key (as a dotted path), the line and
//! column when the parser knows them, and what was expected.

use serde::{Deserialize, Serialize};

use crate::config::chain::{ChainGeometry, ModelOptions};

/// A whole rig configuration, as read from `rig-configs/<rig>.toml`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// `[rig]`: the rig's name and description.
    pub rig: RigSection,
    /// `[can]`: interfaces, DBC and the transducers' frame rate.
    pub can: CanSection,
    /// `[signals]`: which DBC signal is which torque, speed and angle.
    pub signals: SignalRoles,
    /// `[transducers]`: the torque and speed transducers' data sheets, for the Type-B budget.
    pub transducers: Transducers,
    /// `[chain]`: the chain and sprockets (Zhang & Tak, Table 1).
    pub chain: ChainGeometry,
    /// `[model]`: the Zhang–Tak preset and switches the predictions use.
    #[serde(default)]
    pub model: ModelOptions,
    /// `[steady]`: the bands and times that make an operating point steady.
    #[serde(default)]
    pub steady: SteadyBands,
    /// `[validity]`: the lost-frame, staleness and speed-ratio limits that flag a run.
    #[serde(default)]
    pub validity: ValidityLimits,
    /// `[grouping]`: how steady-state runs are rounded into conditions.
    #[serde(default)]
    pub grouping: Grouping,
    /// `[tare]`: the torque zero taken at standstill before the plan.
    #[serde(default)]
    pub tare: TareConfig,
    /// `[limits]`: the rig's largest speed and torque; plans and setpoints stay within them.
    pub limits: Limits,
    /// `[plan]`: the test matrix the sequencer runs.
    pub plan: TestPlan,
    /// The chain-off bearing-calibration plan the sequencer runs on request.
    #[serde(default)]
    pub calibration: CalibrationPlan,
    /// `[bearings]`: the bearing calibration applied, and how old it may be.
    #[serde(default)]
    pub bearings: BearingsSection,
    /// `[safety]`: when the live sequencer stops the rig, and its ramps and command rate.
    #[serde(default)]
    pub safety: Safety,
    /// `[daemon]`: settings of `chainrig daemon`.
    #[serde(default)]
    pub daemon: DaemonSection,
    /// The rig's CANopen nodes (none: the reference protocol's free-running frames).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub canopen: Option<crate::config::canopen::CanopenSection>,
    /// How the drive and the brake are commanded.
    #[serde(default)]
    pub actuators: crate::config::canopen::ActuatorsSection,
    /// Another tool's run events, mapped to ours (none: chainrig's own
    /// `/rig/events`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub events: Option<EventsMapping>,
}

/// `[events]`: how another recorder's JSON run events read as ours. Each
/// `*_field` names a top-level field of its messages.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EventsMapping {
    /// The JSON channel carrying them.
    pub topic: String,
    /// The field holding the event's kind, and the kinds that start and end a run.
    pub kind_field: String,
    /// Kind value that starts a run.
    pub start: String,
    /// Kind value that ends a run.
    pub end: String,
    /// A kind that discards the run in progress (kept flagged `aborted`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abort: Option<String>,
    /// The event's time; without it, the message's log time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_field: Option<String>,
    /// Unit of the values in `time_field`.
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// Integer identifying the condition (runs of one condition share it).
    pub condition_field: String,
    /// The repeat number; without it, repeats are counted per condition.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat_field: Option<String>,
    /// The set points the run is held to.
    pub speed_rpm_field: String,
    /// The field holding the run's torque set point, N·m (`speed_rpm_field`: its speed, rpm).
    pub torque_nm_field: String,
    /// The shaft whose torque `torque_nm_field` sets: a run is held to it.
    #[serde(default)]
    pub torque_shaft: TorqueShaft,
}

/// Which shaft a recorded torque set point belongs to (`[events] torque_shaft`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum TorqueShaft {
    /// The driven (input) shaft: a drive in torque control.
    Input,
    /// The braked (output) shaft: chainrig's own plans set the brake.
    #[default]
    Output,
}

/// Unit of `[events] time_field`: nanoseconds to seconds since the Unix epoch.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimeUnit {
    /// Nanoseconds.
    #[default]
    Ns,
    /// Microseconds.
    Us,
    /// Milliseconds.
    Ms,
    /// Seconds.
    S,
}

impl TimeUnit {
    /// Nanoseconds in one unit: the factor that turns a `time_field` value into ns.
    pub fn ns_per_unit(self) -> f64 {
        match self {
            TimeUnit::Ns => 1.0,
            TimeUnit::Us => 1e3,
            TimeUnit::Ms => 1e6,
            TimeUnit::S => 1e9,
        }
    }
}

/// `[rig]`: which rig this is.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    /// The rig's name; recordings, results and bearing calibrations carry it.
    pub name: String,
    /// Free text describing the rig, for people.
    #[serde(default)]
    pub description: String,
}

/// `[can]`: where the frames come from and how to read them.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CanSection {
    /// SocketCAN interface names (at least one). The daemon drives one: the
    /// only one named here, or the one `--iface` chooses.
    pub interfaces: Vec<String>,
    /// Path of the DBC, relative to the config file.
    pub dbc: String,
    /// Nominal transducer frame rate. Used to design filters and size buffers;
    /// integration always uses the frames' own timestamps.
    pub transducer_rate_hz: f64,
}

/// Which DBC signal plays which role. Signals are named `Message.Signal`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SignalRoles {
    /// Input shaft torque transducer, N·m.
    pub torque_in: Channel,
    /// Output shaft torque transducer, N·m.
    pub torque_out: Channel,
    /// Input shaft speed, rpm.
    pub speed_in: Channel,
    /// Output shaft speed, rpm.
    pub speed_out: Channel,
    /// Input shaft angle, degrees.
    pub angle_in: Channel,
    /// Output shaft angle, degrees.
    pub angle_out: Channel,
    /// Bit numbers inside a status signal that invalidate data.
    #[serde(default = "default_status_bits")]
    pub status_bits: StatusBits,
}

/// One role's DBC binding: its value signal, optional rolling counter and
/// status, scale, sign and how its message is sent.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    /// The value's signal, `Message.Signal`.
    pub signal: String,
    /// Rolling-counter signal (`Message.Signal`) that counts lost and repeated frames.
    #[serde(default)]
    pub counter: Option<String>,
    /// Status signal (`Message.Signal`) whose `status_bits` invalidate the data.
    #[serde(default)]
    pub status: Option<String>,
    /// Multiplier from the DBC's physical unit to the role's unit
    /// (N·m, rpm, degrees): a rig with kgf·m transducers sets 9.80665.
    #[serde(default = "one")]
    pub scale: f64,
    /// Sign convention of the transducer relative to the rig's (rig config, not code).
    #[serde(default = "one")]
    pub sign: f64,
    /// The message is sent only when its value changes (a TIM40's TPDO1):
    /// its last value holds until the next, and it is judged stale by
    /// `stale_timeout_ms`, not by counters or by the cycle.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub send_on_change: bool,
    /// How long a send-on-change message may stay silent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stale_timeout_ms: Option<f64>,
}

/// Bit numbers, inside a role's status signal, that invalidate its data.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StatusBits {
    /// Bit set when the transducer is overloaded.
    pub overload: u8,
    /// Bit set when the transducer reports a fault.
    pub fault: u8,
}

fn default_status_bits() -> StatusBits {
    StatusBits {
        overload: 0,
        fault: 1,
    }
}

fn one() -> f64 {
    1.0
}

/// What a data sheet's accuracy percentage is a percentage of.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AccuracyOf {
    /// Of the rated capacity (full scale): one absolute limit at any reading.
    FullScale,
    /// Of the reading itself.
    Reading,
}

/// A transducer's data sheet, as far as uncertainty needs it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DataSheet {
    /// The transducer's model, as the data sheet names it; reports print it.
    pub model: String,
    /// Rated capacity in the role's unit (N·m for torque, rpm for speed).
    pub rated_capacity: f64,
    /// Accuracy class in percent, a ± limit.
    pub accuracy_percent: f64,
    /// Whether `accuracy_percent` is of full scale or of the reading.
    pub accuracy_of: AccuracyOf,
}

impl DataSheet {
    /// Standard uncertainty of one reading: the data sheet's ± limit read as
    /// a rectangular distribution (GUM 4.3.7), hence the √3.
    pub fn standard_uncertainty(&self, reading: f64) -> f64 {
        let basis = match self.accuracy_of {
            AccuracyOf::FullScale => self.rated_capacity,
            AccuracyOf::Reading => reading.abs(),
        };
        basis * self.accuracy_percent / 100.0 / 3f64.sqrt()
    }
}

/// `[transducers]`: the data sheet of each torque and speed transducer.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Transducers {
    /// Input torque transducer (rated capacity in N·m).
    pub torque_in: DataSheet,
    /// Output torque transducer (rated capacity in N·m).
    pub torque_out: DataSheet,
    /// Input speed encoder (rated capacity in rpm).
    pub speed_in: DataSheet,
    /// Output speed encoder (rated capacity in rpm).
    pub speed_out: DataSheet,
}

/// When an operating point counts as steady, and what "in band" means.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SteadyBands {
    /// Speed band: the larger of the absolute and the relative band.
    pub speed_band_rpm: f64,
    /// Relative speed band, percent of the speed.
    pub speed_band_percent: f64,
    /// Torque band: the larger of this absolute band, N·m, and the relative one.
    pub torque_band_nm: f64,
    /// Relative torque band, percent of the torque.
    pub torque_band_percent: f64,
    /// Time in band before a steady window may start.
    pub settle_s: f64,
    /// Granularity of the band checks; run lengths are whole blocks.
    pub block_s: f64,
    /// Below this speed a shaft counts as standing still.
    pub standstill_rpm: f64,
}

impl Default for SteadyBands {
    fn default() -> Self {
        SteadyBands {
            speed_band_rpm: 0.5,
            speed_band_percent: 1.0,
            torque_band_nm: 0.05,
            torque_band_percent: 2.0,
            settle_s: 2.0,
            block_s: 0.5,
            standstill_rpm: 0.5,
        }
    }
}

impl SteadyBands {
    /// Half-width of the speed band at a speed, rpm: the larger of the absolute and relative band.
    pub fn speed_band(&self, speed_rpm: f64) -> f64 {
        self.speed_band_rpm
            .max(speed_rpm.abs() * self.speed_band_percent / 100.0)
    }
    /// Half-width of the torque band at a torque, N·m: the larger of the
    /// absolute and relative band.
    pub fn torque_band(&self, torque_nm: f64) -> f64 {
        self.torque_band_nm
            .max(torque_nm.abs() * self.torque_band_percent / 100.0)
    }
}

/// `[validity]`: what flags a run as invalid (it is kept, not dropped).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ValidityLimits {
    /// Lost frames (from rolling counters) above this share invalidate a run.
    pub max_lost_frames_percent: f64,
    /// A role with no frame for this long makes its data stale.
    pub stale_timeout_ms: f64,
    /// Allowed departure of ω_out/ω_in from N_s1/N_s2, per block.
    pub ratio_tolerance_percent: f64,
}

impl Default for ValidityLimits {
    fn default() -> Self {
        ValidityLimits {
            max_lost_frames_percent: 1.0,
            stale_timeout_ms: 50.0,
            ratio_tolerance_percent: 1.0,
        }
    }
}

/// How repeats found by steady-state detection are grouped into conditions.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Grouping {
    /// Step a steady run's mean speed is rounded to for its condition, rpm.
    pub speed_round_rpm: f64,
    /// Step a steady run's mean torque is rounded to for its condition, N·m.
    pub torque_round_nm: f64,
}

impl Default for Grouping {
    fn default() -> Self {
        Grouping {
            speed_round_rpm: 5.0,
            torque_round_nm: 0.5,
        }
    }
}

/// `[tare]`: how the torque zero offsets are taken at standstill.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TareConfig {
    /// Take the zero and subtract it; off, torques are used as read.
    pub enabled: bool,
    /// Longest standstill at the start of a recording that is averaged.
    pub duration_s: f64,
    /// Shortest standstill that still gives a usable zero.
    pub min_duration_s: f64,
    /// A zero beyond this is a sensor problem, not an offset to subtract.
    pub max_zero_nm: f64,
    /// Largest change of the zero between the plan's start and end.
    pub max_drift_nm: f64,
}

impl Default for TareConfig {
    fn default() -> Self {
        TareConfig {
            enabled: true,
            duration_s: 2.0,
            min_duration_s: 0.2,
            max_zero_nm: 0.5,
            max_drift_nm: 0.02,
        }
    }
}

/// `[limits]`: the rig's own limits. Plan speeds and torques must lie within
/// them, and the sequencer clamps its setpoints to them.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest input shaft speed, rpm.
    pub max_speed_rpm: f64,
    /// Largest brake torque, N·m.
    pub max_torque_nm: f64,
}

/// How the live sequencer drives the rig and when it stops it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// No complete transducer cycle for this long aborts the plan. Longer than
    /// `validity.stale_timeout_ms`: that one flags a run, this one stops the rig.
    pub stale_abort_ms: f64,
    /// A block mean of ω_out/ω_in this far from the tooth ratio aborts
    /// (chain skip or snap); smaller departures only flag the run.
    pub ratio_abort_percent: f64,
    /// Length of the blocks whose mean ω_out/ω_in the sequencer checks, ms.
    pub ratio_block_ms: f64,
    /// Below this input speed the ratio says nothing.
    pub ratio_min_speed_rpm: f64,
    /// Setpoint ramps while the plan runs.
    pub speed_ramp_rpm_per_s: f64,
    /// Torque setpoint ramp while the plan runs, N·m/s.
    pub torque_ramp_nm_per_s: f64,
    /// Drive ramp of a safe stop (the brake goes to zero at once).
    pub stop_speed_ramp_rpm_per_s: f64,
    /// After a stop ramp, how long to wait for standstill before disabling anyway.
    pub stop_timeout_s: f64,
    /// A condition not steady after this long aborts the plan.
    pub steady_timeout_s: f64,
    /// DriveCommand/BrakeCommand rate; the drive and brake watchdogs trip
    /// after 200 ms without one.
    pub command_rate_hz: f64,
    /// Our own commands this late (the daemon stalled) aborts the plan,
    /// before the actuators' watchdogs stop the rig mid-run.
    pub command_gap_abort_ms: f64,
    /// The drive's and brake's own command watchdog (the reference rig's:
    /// 200 ms); the virtual rig models the one configured here.
    pub actuator_watchdog_ms: f64,
    /// At a CiA 402 plan's end, how long to command disable voltage and
    /// wait for both statuswords to show it before the nodes are stopped
    /// (NMT) anyway.
    pub disable_timeout_ms: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            stale_abort_ms: 100.0,
            ratio_abort_percent: 5.0,
            ratio_block_ms: 50.0,
            ratio_min_speed_rpm: 5.0,
            speed_ramp_rpm_per_s: 60.0,
            torque_ramp_nm_per_s: 5.0,
            stop_speed_ramp_rpm_per_s: 600.0,
            stop_timeout_s: 5.0,
            steady_timeout_s: 60.0,
            command_rate_hz: 50.0,
            command_gap_abort_ms: 100.0,
            actuator_watchdog_ms: 200.0,
            disable_timeout_ms: 500.0,
        }
    }
}

/// Settings of `chainrig daemon` (the command line overrides them).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonSection {
    /// File holding the bearer token for the control endpoints, relative
    /// to the config file. Without one, the control endpoints refuse everything.
    pub token_file: Option<String>,
    /// Where recordings and results go, relative to the config file.
    pub data_dir: String,
    /// HTTP listen address, `host:port`.
    pub listen: String,
    /// Nominal bus bit rate, for the bus-load estimate.
    pub bitrate_bit_s: f64,
    /// The recorder making no progress for this long while messages wait
    /// (a stalled disk) aborts the plan safely; what was written stays.
    pub recorder_stall_abort_ms: f64,
    /// Anonymous connections held at once, HTTP (with `/stream`) and
    /// Foxglove live together; past it the oldest anonymous one of the
    /// port holding the most is closed, so a flood of idle connections
    /// cannot lock the operator out.
    #[serde(alias = "http_max_connections")]
    pub max_connections: u32,
    /// Slots kept for connections that showed the bearer token (the
    /// operator's dashboard, scripts), which anonymous ones never take.
    pub authorised_connections: u32,
    /// A request's headers, or a WebSocket handshake, must arrive within
    /// this time; an idle keep-alive connection is closed after it.
    #[serde(alias = "http_header_timeout_s")]
    pub handshake_timeout_s: f64,
    /// A client that takes nothing the daemon writes for this long (a
    /// `/stream` or Foxglove subscriber that does not read) is closed.
    pub idle_timeout_s: f64,
    /// File descriptors kept back from the connection cap under
    /// `RLIMIT_NOFILE`, for the CAN socket, recordings, reports and logs.
    pub fd_reserve: u32,
    /// Host names (besides IP literals and `localhost`) the API answers
    /// to; anything else is refused, against DNS rebinding.
    pub allowed_hosts: Vec<String>,
    /// Lock the daemon's pages in RAM at start-up (`mlockall`), so that no
    /// code path run for the first time mid-plan waits for its pages to be
    /// read from the executable. Needs `RLIMIT_MEMLOCK` above the process's
    /// size (`LimitMEMLOCK=infinity` in deploy/chainrig.service) or
    /// CAP_IPC_LOCK; without, the daemon runs unlocked and `/status` says why.
    pub lock_memory: bool,
    /// The control thread's `SCHED_FIFO` priority (1–99; 0: normal
    /// scheduling). Granted by `LimitRTPRIO=` (deploy/chainrig.service) or
    /// CAP_SYS_NICE; refused, the daemon warns and `/status` `realtime`
    /// says why. rig-sim's bus loop asks for the same.
    pub realtime_priority: u8,
}

impl Default for DaemonSection {
    fn default() -> Self {
        DaemonSection {
            token_file: None,
            data_dir: "/var/lib/chainrig".into(),
            listen: "127.0.0.1:8080".into(),
            bitrate_bit_s: 1_000_000.0,
            recorder_stall_abort_ms: 2000.0,
            max_connections: 256,
            authorised_connections: 16,
            handshake_timeout_s: 5.0,
            idle_timeout_s: 30.0,
            fd_reserve: 64,
            allowed_hosts: Vec::new(),
            lock_memory: true,
            realtime_priority: 20,
        }
    }
}

/// `[plan]`: the test matrix, speeds × torques × lateral offsets × repeats.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TestPlan {
    /// Input shaft speed set points, rpm.
    pub speeds_rpm: Vec<f64>,
    /// Brake torque set points, N·m.
    pub torques_nm: Vec<f64>,
    /// Lateral offsets between the sprockets, degrees; set by hand when the plan prompts.
    pub offsets_deg: Vec<f64>,
    /// How many runs each condition is repeated.
    #[serde(default = "default_repeats")]
    pub repeats: u32,
    /// Length of one run's acquisition, s.
    #[serde(default = "default_run_length")]
    pub run_length_s: f64,
    /// Time the sequencer waits after a setpoint change before acquiring.
    #[serde(default = "default_plan_settle")]
    pub settle_s: f64,
}

fn default_repeats() -> u32 {
    7
}
fn default_run_length() -> f64 {
    20.0
}
fn default_plan_settle() -> f64 {
    4.0
}

/// The bearing-calibration sweep: with the chain off, the input shaft is
/// held at each speed until steady and its drag recorded for `hold_s`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationPlan {
    /// Input shaft speeds of the sweep, rpm.
    pub speeds_rpm: Vec<f64>,
    /// How long each speed's drag is recorded once steady, s.
    pub hold_s: f64,
    /// Sweep back down after going up, to catch hysteresis.
    pub up_and_down: bool,
}

impl Default for CalibrationPlan {
    /// The paper's 50–280 rpm, in 10 steps.
    fn default() -> Self {
        CalibrationPlan {
            speeds_rpm: (0..10).map(|i| 50.0 + f64::from(i) * 230.0 / 9.0).collect(),
            hold_s: 5.0,
            up_and_down: true,
        }
    }
}

/// `[bearings]`: the bearing-loss correction.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BearingsSection {
    /// Calibration file, relative to the config file. None: no correction,
    /// which every result then says.
    #[serde(default)]
    pub calibration: Option<String>,
    /// A calibration older than this (at the recording's date) is flagged.
    #[serde(default = "default_max_age_days")]
    pub max_age_days: f64,
}

fn default_max_age_days() -> f64 {
    365.0
}

impl Default for BearingsSection {
    fn default() -> Self {
        BearingsSection {
            calibration: None,
            max_age_days: default_max_age_days(),
        }
    }
}

impl RigConfig {
    /// Tooth ratio ω_out/ω_in the chain enforces.
    pub fn speed_ratio(&self) -> f64 {
        self.chain.n_s1 as f64 / self.chain.n_s2 as f64
    }
}
