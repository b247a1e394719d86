//! Where the daemon's frames come from and its commands go: a CAN
//! interface (SocketCAN with kernel receive timestamps), or whatever else
//! the binary wires in (the in-process virtual rig). Reads come in bounded
//! batches: the loop takes what is ready, up to a limit, and then serves
//! its deadline, signals and API before it reads more, so a backlog of
//! frames never holds up control.

use std::io;
use std::task::{Context, Poll};

use crate::core::frame::Frame;
use crate::io::can::{self, CanOpenError};

/// A source of received frames and a sink for commands, polled by the
/// daemon's control loop.
pub trait FrameBus {
    /// Appends to `out` at least one frame once one is there, and then
    /// whatever else is ready without waiting, `max` in all. `Pending`
    /// registers `cx` to be woken when a frame arrives.
    fn poll_recv(
        &mut self,
        cx: &mut Context<'_>,
        out: &mut Vec<Frame>,
        max: usize,
    ) -> Poll<io::Result<()>>;

    /// Sends a frame without waiting (a full transmit queue is an error).
    fn send(&mut self, frame: &Frame) -> io::Result<()>;
}

/// The frames of `bus` that are ready, awaited: at least one, at most `max`.
pub async fn recv_batch(
    bus: &mut dyn FrameBus,
    out: &mut Vec<Frame>,
    max: usize,
) -> io::Result<()> {
    std::future::poll_fn(|cx| bus.poll_recv(cx, out, max)).await
}

/// A SocketCAN interface, non-blocking, registered with the tokio reactor
/// of the runtime that opened it.
pub struct CanBus {
    sock: socketcan::tokio::CanSocket,
}

impl CanBus {
    /// Opens `iface` (see [`can::open_async`]: timestamps, error frames,
    /// the large receive buffer). Must be called inside a tokio runtime.
    pub fn open(iface: &str, origin: &str) -> Result<CanBus, CanOpenError> {
        Ok(CanBus {
            sock: can::open_async(iface, origin)?,
        })
    }
}

impl FrameBus for CanBus {
    fn poll_recv(
        &mut self,
        cx: &mut Context<'_>,
        out: &mut Vec<Frame>,
        max: usize,
    ) -> Poll<io::Result<()>> {
        let start = out.len();
        while out.len() - start < max {
            // A read that would block registers `cx` with the reactor and
            // is dropped unfinished, which the socket's reads allow.
            let read = std::pin::pin!(self.sock.read_frame_with_timestamp());
            match read.poll(cx) {
                Poll::Ready(Ok((f, ts))) => {
                    out.push(can::from_socketcan(&f, can::system_time_ns(ts)));
                }
                // The frames read so far first; the error comes again on
                // the next read.
                Poll::Ready(Err(_)) if out.len() > start => break,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => break,
            }
        }
        if out.len() > start {
            Poll::Ready(Ok(()))
        } else {
            Poll::Pending
        }
    }

    fn send(&mut self, frame: &Frame) -> io::Result<()> {
        self.sock.try_write_frame(can::to_socketcan(frame))
    }
}
