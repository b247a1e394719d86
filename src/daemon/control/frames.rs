//! Frames in: the batch bound, the bus they come from, each received
//! frame counted and handed to the sequencer, and read errors (the link
//! down, or logged and waited out). Apart from the outputs, which go the
//! other way.

use std::time::Duration;

use crate::core::frame::Frame;
use crate::daemon::control::state::Loop;
use crate::daemon::counters::frame_bits;
use crate::daemon::log::log;
use crate::io::bus::FrameBus;
use crate::io::can;

/// Frames handled between two looks at the deadline, the signals and the
/// API. At a full bus some 8 ms of frames; worked through in well under a
/// millisecond, so the deadline is never late by a batch.
pub const FRAME_BATCH: usize = 64;

/// Where frames come from and commands go.
pub type Bus = dyn FrameBus;

/// The frames of one batch, and the read errors in a row.
pub(super) struct Reads {
    pub(super) frames: Vec<Frame>,
    read_errors: u32,
}

impl Reads {
    pub(super) fn new() -> Reads {
        Reads {
            read_errors: 0,
            frames: Vec::with_capacity(FRAME_BATCH),
        }
    }
}

impl Loop {
    pub(super) fn count_bits(&mut self, dlc: u8) {
        self.bits_window += frame_bits(dlc);
        self.frames_window += 1;
    }

    fn on_frame(&mut self, f: &Frame) {
        self.bus.frames_rx += 1;
        if let Some(fx) = &mut self.foxglove {
            fx.frame(crate::core::frame::Direction::Rx, f);
        }
        if f.is_error {
            self.bus.error_frames += 1;
        } else {
            self.count_bits(f.dlc);
        }
        self.seq.handle_frame(f);
    }

    /// A batch received: each frame to the sequencer, its outputs handled
    /// before the next.
    pub(super) fn on_batch(&mut self, bus: &mut Bus, reads: &mut Reads) {
        reads.read_errors = 0;
        if self.link_down {
            self.link_down = false;
        }
        for f in reads.frames.drain(..) {
            self.on_frame(&f);
            self.process(bus);
        }
    }

    /// A read failed: the link is down, or the error is logged (the first
    /// three in a row) and waited out.
    pub(super) async fn on_read_error(&mut self, e: std::io::Error, reads: &mut Reads) {
        reads.frames.clear();
        if can::is_link_down(&e) {
            if !self.link_down {
                log!("chainrig: {}: {e}", self.iface);
                self.link_down = true;
                self.seq.handle_link(can::now_ns(), false);
            }
        } else {
            reads.read_errors += 1;
            if reads.read_errors <= 3 {
                log!("chainrig: {}: read: {e}", self.iface);
            }
        }
        // Do not spin on a persistent error; the deadline still
        // comes first on the next turn.
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}
