//! What can go wrong designing, building or running a filter, each message
//! naming the parameter and the range it must be in.

use crate::math::filter::limits::{MAX_ORDER, MIN_ORDER};

/// Error from filter design, construction or zero-phase filtering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// The requested order is outside `MIN_ORDER..=MAX_ORDER`.
    #[error("order must be in {MIN_ORDER}..={MAX_ORDER}, got {order}")]
    OrderOutOfRange {
        /// The order asked for.
        order: usize,
    },
    /// The sample rate is zero, negative, infinite or NaN.
    #[error("sample_rate_hz must be finite and > 0, got {sample_rate_hz}")]
    InvalidSampleRate {
        /// The sample rate given, Hz.
        sample_rate_hz: f64,
    },
    /// The cutoff is zero, negative, infinite or NaN.
    #[error("cutoff_hz must be finite and > 0, got {cutoff_hz}")]
    InvalidCutoff {
        /// The cutoff given, Hz.
        cutoff_hz: f64,
    },
    /// The cutoff is at or above the Nyquist frequency.
    #[error(
        "cutoff_hz must be below the Nyquist frequency \
         (sample_rate_hz / 2 = {nyquist_hz} Hz), got {cutoff_hz} Hz"
    )]
    CutoffAboveNyquist {
        /// The cutoff given, Hz.
        cutoff_hz: f64,
        /// Half the sample rate, Hz.
        nyquist_hz: f64,
    },
    /// A section list given to [`Sos::from_sections`](super::Sos::from_sections) was empty.
    #[error("sections must contain at least one section, got none")]
    NoSections,
    /// A section given to [`Sos::from_sections`](super::Sos::from_sections) is unusable.
    #[error("sections[{index}] is invalid: {reason}")]
    InvalidSection {
        /// Position of the section in the list, from 0.
        index: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The input to zero-phase filtering is not longer than the edge padding.
    #[error(
        "input must be longer than padlen = {padlen} samples for \
         zero-phase filtering (at least {} samples), got {len}",
        .padlen + 1
    )]
    InputTooShort {
        /// Samples given.
        len: usize,
        /// The edge padding, samples.
        padlen: usize,
    },
}
