//! The classic CAN frame as it enters the core: what SocketCAN, an MCAP
//! `can_msgs/msg/Frame` message and the virtual rig all reduce to.

/// One classic CAN frame with its receive timestamp.
///
/// `timestamp_ns` is the kernel receive time (or the MCAP `log_time`), in
/// nanoseconds since the Unix epoch. The core takes all time from here.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Frame {
    /// Receive time, ns since the Unix epoch (kernel timestamp or MCAP log time).
    pub timestamp_ns: u64,
    /// 11-bit or 29-bit identifier, without flag bits.
    pub id: u32,
    /// A 29-bit (extended) identifier.
    pub is_extended: bool,
    /// A remote-transmission request (no data).
    pub is_rtr: bool,
    /// A SocketCAN error frame: `id` holds the error class bits.
    pub is_error: bool,
    /// Data length, 0–8 bytes.
    pub dlc: u8,
    /// The data bytes; those past `dlc` are zero.
    pub data: [u8; 8],
}

/// Which way a frame crossed the interface, as in the `/can/<iface>/rx|tx` topics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Direction {
    /// Received from the bus.
    Rx,
    /// Sent by chainrig (its commands).
    Tx,
}

impl Direction {
    /// The direction as the topics spell it (`rx`, `tx`).
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Rx => "rx",
            Direction::Tx => "tx",
        }
    }
}

/// The error-frame flag of a SocketCAN id, as candump writes it.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// SocketCAN error-frame classes (linux/can/error.h) that chainrig acts on:
/// in an error frame, `id` holds the class bits.
pub const CAN_ERR_CRTL: u32 = 0x0000_0004;
/// The controller went bus-off.
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// The controller restarted after bus-off.
pub const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
/// In a controller-problem error frame's data\[1\]: receive error-passive.
pub const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
/// In a controller-problem error frame's data\[1\]: transmit error-passive.
pub const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
