//! `[canopen]` and `[actuators]`: a rig whose transducers, drive and brake
//! are CANopen nodes. The DBC stays the signal contract (PDO payloads are
//! decoded by it); this says which node is which, what the master writes
//! to each at start, the heartbeat periods and SYNC, and how the CiA 402
//! drive and brake are commanded.

use serde::{Deserialize, Serialize};

/// The master's side of the bus: chainrig's own heartbeat, SYNC, start-up
/// timeouts and the nodes it manages.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CanopenSection {
    /// chainrig's own node id: its heartbeat goes out on 0x700 + this id,
    /// and the drive's heartbeat consumer (0x1016) watches it.
    #[serde(default = "default_master_id")]
    pub master_node_id: u8,
    /// chainrig's heartbeat period (the producer).
    #[serde(default = "default_master_heartbeat")]
    pub heartbeat_ms: u16,
    /// SYNC period for synchronous PDOs; 0: no SYNC.
    #[serde(default)]
    pub sync_period_ms: f64,
    /// After the NMT reset, every node must send its boot-up within this.
    #[serde(default = "default_boot_timeout")]
    pub boot_timeout_ms: f64,
    /// One SDO request without an answer for this long fails the start-up.
    #[serde(default = "default_sdo_timeout")]
    pub sdo_timeout_ms: f64,
    /// The nodes the master resets, configures by SDO, starts and watches (`[[canopen.nodes]]`).
    pub nodes: Vec<CanopenNode>,
}

fn default_master_id() -> u8 {
    0x7f
}
fn default_master_heartbeat() -> u16 {
    50
}
fn default_boot_timeout() -> f64 {
    3000.0
}
fn default_sdo_timeout() -> f64 {
    500.0
}

/// One node of the rig.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CanopenNode {
    /// What chainrig calls it in messages (and `[actuators]` refers to).
    pub name: String,
    /// The node's CANopen id (1–127): its NMT, SDO, heartbeat and PDO COB-IDs follow from it.
    pub node_id: u8,
    /// The device's EDS or DCF, relative to the config (for `chainrig
    /// canopen dbc` and the reader; the master does not need it).
    #[serde(default)]
    pub eds: Option<String>,
    /// The node's heartbeat producer time, written to 0x1017 at start.
    pub heartbeat_ms: u16,
    /// No heartbeat from the node for this long aborts the plan.
    pub heartbeat_timeout_ms: f64,
    /// When set, 0x1008 (manufacturer device name) is read at start (a
    /// segmented upload) and must equal this.
    #[serde(default)]
    pub device_name: Option<String>,
    /// Start-up SDO writes, in order (PDO transmission type, event timer,
    /// inhibit time, mapping …); each is read back and checked afterwards.
    #[serde(default)]
    pub sdo: Vec<SdoWrite>,
}

/// One start-up write: `size` bytes (1, 2 or 4) of `value` to `index:sub`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SdoWrite {
    /// Object dictionary index written to.
    pub index: u16,
    /// Subindex written to.
    pub sub: u8,
    /// Size of the value in bytes: 1, 2 or 4.
    pub size: u8,
    /// The value written, taken as `size` little-endian bytes.
    pub value: i64,
    /// Read back and compare after the writes (off for objects a device
    /// changes by itself, such as a COB-ID's valid bit).
    #[serde(default = "yes")]
    pub check: bool,
}

fn yes() -> bool {
    true
}

impl SdoWrite {
    /// Little-endian bytes of the value at its size.
    pub fn bytes(&self) -> Vec<u8> {
        self.value.to_le_bytes()[..self.size as usize].to_vec()
    }
}

/// How the drive and the brake are commanded.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ActuatorProtocol {
    /// DriveCommand/BrakeCommand and DriveStatus/BrakeStatus (docs/design.md).
    #[default]
    Reference,
    /// CiA 402 nodes: controlword/statusword, a target and an actual value.
    Cia402,
}

/// CiA 402 modes of operation (0x6060) chainrig can command.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Cia402Mode {
    /// Profile velocity mode (3).
    ProfileVelocity,
    /// Profile torque mode (4).
    ProfileTorque,
    /// Cyclic synchronous velocity mode (9).
    CyclicSyncVelocity,
    /// Cyclic synchronous torque mode (10).
    CyclicSyncTorque,
}

impl Cia402Mode {
    /// The value of 0x6060.
    pub fn code(self) -> i8 {
        match self {
            Cia402Mode::ProfileVelocity => 3,
            Cia402Mode::ProfileTorque => 4,
            Cia402Mode::CyclicSyncVelocity => 9,
            Cia402Mode::CyclicSyncTorque => 10,
        }
    }
    /// Whether the mode commands a velocity (a drive) rather than a torque (a brake).
    pub fn is_velocity(self) -> bool {
        matches!(
            self,
            Cia402Mode::ProfileVelocity | Cia402Mode::CyclicSyncVelocity
        )
    }
}

/// `[actuators]`: how the drive and brake are commanded, and for CiA 402 which nodes and signals.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct ActuatorsSection {
    /// Reference protocol or CiA 402.
    #[serde(default)]
    pub protocol: ActuatorProtocol,
    /// A drive or brake found in Fault at plan start gets a fault reset
    /// (controlword bit 7); without it, the plan refuses to start.
    #[serde(default)]
    pub fault_reset: bool,
    /// The CiA 402 drive (velocity), when `protocol` is `cia402`.
    #[serde(default)]
    pub drive: Option<Cia402Axis>,
    /// The CiA 402 brake (torque), when `protocol` is `cia402`.
    #[serde(default)]
    pub brake: Option<Cia402Axis>,
}

/// A CiA 402 drive (velocity) or brake (torque) and the DBC signals that
/// carry its process data (`Message.Signal`, RPDO and TPDO).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Cia402Axis {
    /// A `[[canopen.nodes]]` name.
    pub node: String,
    /// Mode of operation written to 0x6060.
    pub mode: Cia402Mode,
    /// RPDO: controlword (0x6040) and the target (0x60FF velocity in rpm
    /// through the DBC, or 0x6071 torque in per mille of rated torque).
    pub controlword: String,
    /// The target signal, `Message.Signal`, in the RPDO with the controlword.
    pub target: String,
    /// TPDO: statusword (0x6041), the actual value, and the error code
    /// (0x603F) if mapped.
    pub statusword: String,
    /// The actual-value signal (velocity or torque), `Message.Signal`, in the TPDO.
    pub actual: String,
    /// The error-code (0x603F) signal, `Message.Signal`, when mapped.
    #[serde(default)]
    pub error_code: Option<String>,
    /// Drive: 0x607F max profile velocity, in rpm (a second layer under
    /// `limits.max_speed_rpm`), written in the target signal's increments.
    #[serde(default)]
    pub max_profile_velocity_rpm: Option<f64>,
    /// 0x6072 max torque, per mille of rated torque.
    #[serde(default)]
    pub max_torque_permille: Option<u16>,
    /// Brake: the rated torque that 1000 ‰ of 0x6071 means.
    #[serde(default)]
    pub rated_torque_nm: Option<f64>,
    /// 0x1016:01 written at start: the axis stops by itself when
    /// chainrig's heartbeat is missing this long (the CANopen form of the
    /// 200 ms watchdog).
    pub heartbeat_consumer_ms: u16,
}

impl CanopenSection {
    /// The node named `name` in `[[canopen.nodes]]`, if there is one.
    pub fn node(&self, name: &str) -> Option<&CanopenNode> {
        self.nodes.iter().find(|n| n.name == name)
    }
}
