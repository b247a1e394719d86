//! The virtual rig: a seeded, deterministic physical simulation of the
//! Zhang–Tak stand that emits the reference rig's CAN frames at their real
//! rates, much faster than real time.
//!
//! Its ground truth (`Truth`, `TruthReport`) goes into recordings as
//! metadata for tests to compare against; the measurement path never reads it.
//!
//! One concern a file: `truth` (what is true, and the report of it),
//! `schedule` (the plan's course and its events), `physics` (the drive and
//! brake, the true efficiency, what the transducers read), `frames` (the
//! reference protocol: the frames sent, the commands followed), `follow`
//! (the actuators' state when driven from outside), `state` (the rig
//! itself), `build` (its constructors), `phase`, `item` (what it emits),
//! `error`. This file only names them.

mod build;
mod error;
mod follow;
mod frames;
mod item;
mod phase;
mod physics;
mod schedule;
mod state;
mod truth;

pub use error::SimError;
pub use follow::{Actuator, DRIVE_ACCEL_RPM_PER_S, FollowState};
pub use item::SimItem;
pub use state::VirtualRig;
pub use truth::{ConditionTruth, DragLaw, Noise, Ripple, RunTruth, Truth, TruthReport};
