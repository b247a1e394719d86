//! What the virtual rig emits: a frame on the bus or an event of its plan.

use crate::core::events::RigEvent;
use crate::core::frame::{Direction, Frame};

/// One thing the virtual rig emits.
#[derive(Debug, Clone, PartialEq)]
pub enum SimItem {
    /// A frame on the bus: a transducer frame (`Rx`) or, on the fixed schedule, a command (`Tx`).
    Frame(Direction, Frame),
    /// An event of the plan, at its time in ns since the Unix epoch.
    Event(u64, RigEvent),
}
