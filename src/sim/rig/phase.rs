//! Where the rig is in its course: taring, settling a condition, running
//! one, ramping down, done, or driven from outside.

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Phase {
    Tare,
    Settle {
        cond: usize,
    },
    Run {
        cond: usize,
        repeat: u32,
    },
    RampDown,
    Done,
    /// Driven from outside (`chainrig rig-sim`): no schedule of its own.
    Follow,
}
