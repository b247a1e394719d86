//! What can go wrong designing, building or running a filter, each message
//! naming the parameter and the range it must be in.

// Only the docs name it.
#[cfg(doc)]
use crate::math::filter::Sos;
use crate::math::filter::{MAX_ORDER, MIN_ORDER};

/// Error from filter design, construction or zero-phase filtering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// The requested order is outside `MIN_ORDER..=MAX_ORDER`.
    #[error("order must be in {MIN_ORDER}..={MAX_ORDER}, got {order}")]
    OrderOutOfRange { order: usize },
    /// The sample rate is zero, negative, infinite or NaN.
    #[error("sample_rate_hz must be finite and > 0, got {sample_rate_hz}")]
    InvalidSampleRate { sample_rate_hz: f64 },
    /// The cutoff is zero, negative, infinite or NaN.
    #[error("cutoff_hz must be finite and > 0, got {cutoff_hz}")]
    InvalidCutoff { cutoff_hz: f64 },
    /// The cutoff is at or above the Nyquist frequency.
    #[error(
        "cutoff_hz must be below the Nyquist frequency \
         (sample_rate_hz / 2 = {nyquist_hz} Hz), got {cutoff_hz} Hz"
    )]
    CutoffAboveNyquist { cutoff_hz: f64, nyquist_hz: f64 },
    /// A section list given to [`Sos::from_sections`] was empty.
    #[error("sections must contain at least one section, got none")]
    NoSections,
    /// A section given to [`Sos::from_sections`] is unusable.
    #[error("sections[{index}] is invalid: {reason}")]
    InvalidSection { index: usize, reason: &'static str },
    /// The input to zero-phase filtering is not longer than the edge padding.
    #[error(
        "input must be longer than padlen = {padlen} samples for \
         zero-phase filtering (at least {} samples), got {len}",
        .padlen + 1
    )]
    InputTooShort { len: usize, padlen: usize },
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    use crate::math::filter::Butterworth;

    #[test]
    fn design_errors_name_the_parameter() {
        let cases = [
            (Butterworth::lowpass(0, 10.0, 1000.0), "order"),
            (Butterworth::lowpass(9, 10.0, 1000.0), "order"),
            (Butterworth::lowpass(3, 500.0, 1000.0), "Nyquist"),
            (Butterworth::lowpass(3, 600.0, 1000.0), "Nyquist"),
            (Butterworth::lowpass(3, 0.0, 1000.0), "cutoff_hz"),
            (Butterworth::lowpass(3, -1.0, 1000.0), "cutoff_hz"),
            (Butterworth::lowpass(3, f64::NAN, 1000.0), "cutoff_hz"),
            (Butterworth::lowpass(3, f64::INFINITY, 1000.0), "cutoff_hz"),
            (Butterworth::lowpass(3, 10.0, 0.0), "sample_rate_hz"),
            (Butterworth::lowpass(3, 10.0, -5.0), "sample_rate_hz"),
            (Butterworth::lowpass(3, 10.0, f64::NAN), "sample_rate_hz"),
            (
                Butterworth::lowpass(3, 10.0, f64::INFINITY),
                "sample_rate_hz",
            ),
        ];
        for (result, word) in cases {
            let err = result.unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(word), "{msg:?} should mention {word}");
            let _: &dyn Error = &err;
        }
        assert_eq!(
            Butterworth::lowpass(9, 10.0, 1000.0)
                .unwrap_err()
                .to_string(),
            "order must be in 1..=8, got 9"
        );
        assert_eq!(
            Butterworth::lowpass(3, 500.0, 1000.0).unwrap_err(),
            FilterError::CutoffAboveNyquist {
                cutoff_hz: 500.0,
                nyquist_hz: 500.0
            }
        );
    }
}
