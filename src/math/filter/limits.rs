//! The orders the design accepts: the range checked against SciPy.

/// Lowest Butterworth order accepted by [`Butterworth::lowpass`](super::Butterworth::lowpass).
pub const MIN_ORDER: usize = 1;
/// Highest Butterworth order accepted by [`Butterworth::lowpass`](super::Butterworth::lowpass): the range
/// checked against SciPy in the tests; the rig itself uses order 3.
pub const MAX_ORDER: usize = 8;
