//! The control loop: one tokio current-thread loop, on a thread of its own,
//! reads the CAN interface with kernel receive timestamps, feeds the
//! sans-IO sequencer (frames, a 50 Hz tick, operator commands, signals),
//! sends the commands it emits and hands everything to be recorded to the
//! recorder thread. Nothing here waits on the disk, the HTTP server or
//! stderr: the recorder and the log take messages without blocking, the
//! results files are written by the recorder thread, and the HTTP server
//! runs on another thread and only exchanges messages with this one.
//!
//! Nothing starves the deadline either. Each wake-up serves, in this
//! order, a signal, the control deadline, an API command, a recorder
//! notice, housekeeping, and only then frames, at most [`FRAME_BATCH`] of
//! them; after a batch the deadline is checked against the clock before
//! anything else. A backlog after a stall (the kernel holds seconds of
//! frames) is worked through between 50 Hz commands, never instead of them.
//!
//! One concern a file: `state` (`Loop`, what the loop holds, and how it is
//! made), `main_loop` (the loop itself: what woke it, in which order, and
//! the steps of a turn), `deadline` (the sequencer's deadline on the loop's
//! timer), `signals` (TERM, INT, HUP, QUIT and the safe stop they start),
//! `commands` (operator commands from the API), `frames` (frames in, read
//! errors and the batch bound), `outputs` (the sequencer's outputs to the
//! bus and the recorder), `notices` (what the recorder and the report
//! thread say back), `housekeeping` (the 10 Hz and 1 Hz chores),
//! `recorder_watch` (the recorder's stall and death watch) and `snapshot`
//! (the status, chart point and results the API and `/stream` read).
//! `Loop`'s methods live in the file of their concern, as `impl Loop`
//! blocks. This file only declares the modules and re-exports.

mod commands;
mod deadline;
mod frames;
mod housekeeping;
mod main_loop;
mod notices;
mod outputs;
mod recorder_watch;
mod signals;
mod snapshot;
mod state;

pub use frames::FRAME_BATCH;
pub(super) use main_loop::main_loop;
pub(super) use state::{Loop, LoopParts};
