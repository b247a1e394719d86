//! What the virtual rig emits: a frame on the bus or an event of its plan.

use crate::core::events::RigEvent;
use crate::core::frame::{Direction, Frame};

/// One thing the virtual rig emits.
#[derive(Debug, Clone, PartialEq)]
pub enum SimItem {
    Frame(Direction, Frame),
    Event(u64, RigEvent),
}
