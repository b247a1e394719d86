//! Numerics with no knowledge of the rig: unit factors, the Butterworth
//! filter, the bearing-loss least-squares fit and the small linear solver
//! the fits share. A leaf: nothing here imports another layer.

pub mod bearing_fit;
pub mod dates;
pub mod filter;
pub(crate) mod linalg;
pub mod units;
