//! The classic CAN frame as it enters the core: what SocketCAN, an MCAP
//! `can_msgs/msg/Frame` message and the virtual rig all reduce to.

/// One classic CAN frame with its receive timestamp.
///
/// `timestamp_ns` is the kernel receive time (or the MCAP `log_time`), in
/// nanoseconds since the Unix epoch. The core takes all time from here.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Frame {
    pub timestamp_ns: u64,
    /// 11-bit or 29-bit identifier, without flag bits.
    pub id: u32,
    pub is_extended: bool,
    pub is_rtr: bool,
    pub is_error: bool,
    pub dlc: u8,
    pub data: [u8; 8],
}

/// Which way a frame crossed the interface, as in the `/can/<iface>/rx|tx` topics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Direction {
    Rx,
    Tx,
}

impl Direction {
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
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
pub const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
pub const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
pub const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
