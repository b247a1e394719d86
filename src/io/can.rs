//! SocketCAN edge: opening interfaces with kernel receive timestamps,
//! converting frames to and from the core's `Frame`, and the interface's
//! kernel statistics.
//!
//! `unsafe` here: `setsockopt` for the receive buffer and a zeroed
//! `can_frame` (ARCHITECTURE.md lists every file allowed `unsafe`).
#![allow(unsafe_code)]

use std::time::{SystemTime, UNIX_EPOCH};

use socketcan::{CanFrame, SocketOptions};

use crate::core::frame::Frame;

/// A CAN interface that could not be opened, with what to do about it.
#[derive(Debug, thiserror::Error)]
#[error("CAN interface `{iface}` (from {origin}): {message}")]
pub struct CanOpenError {
    /// The interface's name.
    pub iface: String,
    /// Where the name came from (`--iface`, the config's key).
    pub origin: String,
    /// What went wrong, and what was expected.
    pub message: String,
}

fn open_error(iface: &str, origin: &str, e: &std::io::Error) -> CanOpenError {
    let message = match e.raw_os_error() {
        Some(libc::ENODEV) => format!(
            "no such interface ({e}); expected the name of a CAN interface such as can0 or vcan0 (`ip link` lists them)"
        ),
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => format!(
            "this kernel has no SocketCAN ({e}); expected the can and can_raw modules (`modprobe can_raw`)"
        ),
        Some(libc::EPERM) | Some(libc::EACCES) => format!("not permitted ({e})"),
        _ => e.to_string(),
    };
    CanOpenError {
        iface: iface.into(),
        origin: origin.into(),
        message,
    }
}

/// Receive buffer asked for. The default (~200 kB) holds only ~250 CAN
/// frames, 30 ms of a full bus: one scheduling hiccup and frames are lost.
pub const RECV_BUFFER_BYTES: libc::c_int = 8 << 20;

/// Applies what every chainrig socket needs: kernel receive timestamps,
/// all error frames (bus-off, error-passive) delivered, and a receive
/// buffer that rides out a stalled process.
fn configure<S: SocketOptions + std::os::fd::AsRawFd>(
    s: &S,
    iface: &str,
    origin: &str,
) -> Result<(), CanOpenError> {
    s.set_recv_timestamp(true)
        .map_err(|e| open_error(iface, origin, &e))?;
    s.set_error_filter_accept_all()
        .map_err(|e| open_error(iface, origin, &e))?;
    let fd = s.as_raw_fd();
    let size = RECV_BUFFER_BYTES;
    for opt in [libc::SO_RCVBUFFORCE, libc::SO_RCVBUF] {
        // SAFETY: setsockopt with a c_int value on a socket we own. FORCE
        // needs CAP_NET_ADMIN and may fail; plain RCVBUF is capped by rmem_max.
        let rc = unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                opt,
                (&size as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc == 0 {
            break;
        }
    }
    Ok(())
}

/// A tokio CAN socket with kernel receive timestamps on. `origin` says
/// where the name came from, for the error message.
pub fn open_async(iface: &str, origin: &str) -> Result<socketcan::tokio::CanSocket, CanOpenError> {
    let s = socketcan::tokio::CanSocket::open(iface).map_err(|e| open_error(iface, origin, &e))?;
    configure(&s, iface, origin)?;
    Ok(s)
}

/// A blocking (or, after `set_nonblocking`, polling) CAN socket.
pub fn open_blocking(iface: &str, origin: &str) -> Result<socketcan::CanSocket, CanOpenError> {
    use socketcan::Socket;
    let s = socketcan::CanSocket::open(iface).map_err(|e| open_error(iface, origin, &e))?;
    configure(&s, iface, origin)?;
    Ok(s)
}

/// A system time as ns since the Unix epoch (0 before it).
pub fn system_time_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The wall clock now, ns since the Unix epoch: the time base of the
/// kernel's receive timestamps.
pub fn now_ns() -> u64 {
    system_time_ns(SystemTime::now())
}

/// A SocketCAN frame as the core sees it, with its kernel timestamp.
pub fn from_socketcan(f: &CanFrame, timestamp_ns: u64) -> Frame {
    let raw: &libc::can_frame = f.as_ref();
    let word = raw.can_id;
    let is_error = word & libc::CAN_ERR_FLAG != 0;
    let is_extended = !is_error && word & libc::CAN_EFF_FLAG != 0;
    let id = if is_error {
        word & libc::CAN_ERR_MASK
    } else if is_extended {
        word & libc::CAN_EFF_MASK
    } else {
        word & libc::CAN_SFF_MASK
    };
    Frame {
        timestamp_ns,
        id,
        is_extended,
        is_rtr: !is_error && word & libc::CAN_RTR_FLAG != 0,
        is_error,
        dlc: raw.can_dlc.min(8),
        data: raw.data,
    }
}

/// The core's frame as a SocketCAN frame (the timestamp is the kernel's business).
pub fn to_socketcan(f: &Frame) -> CanFrame {
    // SAFETY: can_frame is plain old data; all-zero is a valid value.
    let mut raw: libc::can_frame = unsafe { std::mem::zeroed() };
    raw.can_id = if f.is_error {
        (f.id & libc::CAN_ERR_MASK) | libc::CAN_ERR_FLAG
    } else if f.is_extended {
        (f.id & libc::CAN_EFF_MASK) | libc::CAN_EFF_FLAG
    } else {
        f.id & libc::CAN_SFF_MASK
    } | if f.is_rtr { libc::CAN_RTR_FLAG } else { 0 };
    raw.can_dlc = f.dlc.min(8);
    raw.data = f.data;
    CanFrame::from(raw)
}

/// The error means the interface is down or gone (ENETDOWN, ENXIO), not a failed socket.
pub fn is_link_down(e: &std::io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENETDOWN) | Some(libc::ENXIO))
}

/// The interface's kernel counters of frames it could not deliver.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct KernelDrops {
    /// `rx_dropped`: frames the kernel dropped on receive.
    pub rx_dropped: u64,
    /// `rx_over_errors`: receive overruns.
    pub rx_over_errors: u64,
    /// `rx_fifo_errors`: receive FIFO overruns.
    pub rx_fifo_errors: u64,
    /// `tx_dropped`: frames the kernel dropped on send.
    pub tx_dropped: u64,
}

impl KernelDrops {
    /// Every receive drop counter together.
    pub fn total_rx(&self) -> u64 {
        self.rx_dropped + self.rx_over_errors + self.rx_fifo_errors
    }
}

/// Reads `/sys/class/net/<iface>/statistics`; None where sysfs does not have them.
pub fn kernel_drops(iface: &str) -> Option<KernelDrops> {
    let dir = std::path::Path::new("/sys/class/net")
        .join(iface)
        .join("statistics");
    let read = |name: &str| -> Option<u64> {
        std::fs::read_to_string(dir.join(name))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    Some(KernelDrops {
        rx_dropped: read("rx_dropped")?,
        rx_over_errors: read("rx_over_errors").unwrap_or(0),
        rx_fifo_errors: read("rx_fifo_errors").unwrap_or(0),
        tx_dropped: read("tx_dropped").unwrap_or(0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_survive_the_round_trip_through_socketcan() {
        for f in [
            Frame {
                timestamp_ns: 7,
                id: 0x101,
                dlc: 8,
                data: [1, 2, 3, 4, 5, 6, 7, 8],
                ..Frame::default()
            },
            Frame {
                timestamp_ns: 7,
                id: 0x1234_5678,
                is_extended: true,
                dlc: 3,
                data: [9, 8, 7, 0, 0, 0, 0, 0],
                ..Frame::default()
            },
            Frame {
                timestamp_ns: 7,
                id: 0x40,
                is_error: true,
                dlc: 8,
                ..Frame::default()
            },
        ] {
            assert_eq!(from_socketcan(&to_socketcan(&f), 7), f);
        }
    }
}
