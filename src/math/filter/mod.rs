//! Butterworth low-pass filtering of the chain-efficiency time series.
//!
//! The rig's efficiency signal is smoothed with a 3rd-order 10 Hz Butterworth
//! low-pass, the filter used in the multibody chain-drive study the rig is
//! compared against. Two uses share one design:
//!
//! * live display: [`CausalFilter`], one sample in, one sample out, no
//!   allocation per sample;
//! * per-run post-processing: [`ZeroPhase::filtfilt`] (or the convenience
//!   [`filtfilt`]), forward-backward filtering with no phase lag.
//!
//! Everything is built to reproduce SciPy numerically, because the study's
//! reference results were produced with `scipy.signal`:
//!
//! * [`Butterworth::lowpass`] follows `butter(N, fc, fs=fs, output='sos')`,
//!   including SciPy's `zpk2sos` pole/zero pairing and section order, so the
//!   individual sections (not only their product) match;
//! * [`CausalFilter`] uses the same transposed direct form II recurrence as
//!   `sosfilt`, and [`CausalFilter::reset_to_steady`] the same initial state
//!   as `sosfilt_zi(sos) * x`;
//! * [`ZeroPhase::filtfilt`] follows `sosfiltfilt(sos, x)` with its defaults
//!   (`padtype='odd'`, default `padlen`). Inputs with `len <= padlen` are
//!   rejected with [`FilterError::InputTooShort`], exactly where SciPy raises,
//!   rather than silently padding less: a shorter pad would give results that
//!   no longer match the offline reference, and a run that short carries no
//!   usable efficiency data anyway.
//!
//! Beyond `std` it uses only `thiserror`, for its error type.
//!
//! One concern a file: `error`, `design` (Butterworth, SciPy's pole/zero
//! pairing), `complex` (the design's own complex numbers), `cascade` (the
//! second-order sections' recurrence both filters run), `causal`,
//! `zero_phase` (`filtfilt` and `filtfilt_pair`). This file holds `Sos`.

mod cascade;
mod causal;
mod complex;
mod design;
mod error;
#[cfg(test)]
mod scipy_reference;
mod zero_phase;

pub use causal::CausalFilter;
pub use design::Butterworth;
pub use error::FilterError;
pub use zero_phase::{ZeroPhase, filtfilt};

use std::f64::consts::PI;

use complex::Complex;
use design::check_sample_rate;

/// Lowest Butterworth order accepted by [`Butterworth::lowpass`].
pub const MIN_ORDER: usize = 1;
/// Highest Butterworth order accepted by [`Butterworth::lowpass`]: the range
/// checked against SciPy in the tests; the rig itself uses order 3.
pub const MAX_ORDER: usize = 8;

/// Digital filter as a cascade of second-order sections.
///
/// Each section is `[b0, b1, b2, a0, a1, a2]` with `a0 == 1`, the layout of
/// SciPy's `sos` arrays, so coefficient tables can be compared one to one.
#[derive(Debug, Clone, PartialEq)]
pub struct Sos {
    sections: Vec<[f64; 6]>,
    sample_rate_hz: f64,
}

impl Sos {
    /// Wraps externally designed sections, normalising each to `a0 == 1`.
    ///
    /// Rejects non-finite coefficients, `a0 == 0`, and sections with a pole
    /// exactly at DC, because the steady state that [`CausalFilter`] and
    /// [`ZeroPhase`] start from does not exist for those.
    pub fn from_sections(sections: Vec<[f64; 6]>, sample_rate_hz: f64) -> Result<Sos, FilterError> {
        check_sample_rate(sample_rate_hz)?;
        if sections.is_empty() {
            return Err(FilterError::NoSections);
        }
        let mut sections = sections;
        for (index, s) in sections.iter_mut().enumerate() {
            if s.iter().any(|c| !c.is_finite()) {
                return Err(FilterError::InvalidSection {
                    index,
                    reason: "coefficients must be finite",
                });
            }
            if s[3] == 0.0 {
                return Err(FilterError::InvalidSection {
                    index,
                    reason: "a0 must be non-zero",
                });
            }
            let a0 = s[3];
            for c in s.iter_mut() {
                *c /= a0;
            }
            if s[3] + s[4] + s[5] == 0.0 {
                return Err(FilterError::InvalidSection {
                    index,
                    reason: "a pole at z = 1 (DC) leaves no steady state",
                });
            }
        }
        Ok(Sos {
            sections,
            sample_rate_hz,
        })
    }

    /// The sections, `[b0, b1, b2, 1, a1, a2]` each, first applied first.
    pub fn sections(&self) -> &[[f64; 6]] {
        &self.sections
    }

    /// Sample rate the coefficients were designed for.
    pub fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    /// Magnitude response `|H(e^{jω})|` at `freq_hz` (one pass, causal).
    ///
    /// A forward-backward pass has magnitude `gain_at(f)²`.
    pub fn gain_at(&self, freq_hz: f64) -> f64 {
        let w = 2.0 * PI * freq_hz / self.sample_rate_hz;
        let z1 = Complex::new(w.cos(), -w.sin());
        let z2 = Complex::new((2.0 * w).cos(), -(2.0 * w).sin());
        self.sections
            .iter()
            .map(|s| {
                let num = Complex::real(s[0]) + z1 * s[1] + z2 * s[2];
                let den = Complex::real(s[3]) + z1 * s[4] + z2 * s[5];
                num.abs() / den.abs()
            })
            .product()
    }

    /// Edge padding [`ZeroPhase::filtfilt`] adds at each end; inputs must be
    /// strictly longer than this.
    ///
    /// SciPy's `sosfiltfilt` default: `3 * (2 * n_sections + 1 - min(#b2 == 0,
    /// #a2 == 0))`. The correction keeps a padded first-order section from
    /// inflating the pad, so odd orders get the same `3 * (order + 1)` as
    /// the equivalent transfer function would.
    pub fn filtfilt_padlen(&self) -> usize {
        let b2_zero = self.sections.iter().filter(|s| s[2] == 0.0).count();
        let a2_zero = self.sections.iter().filter(|s| s[5] == 0.0).count();
        3 * (2 * self.sections.len() + 1 - b2_zero.min(a2_zero))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::filter::scipy_reference::{GAIN_N3_FS1000, assert_close, assert_sections};

    #[test]
    fn gain_matches_scipy_sosfreqz() {
        let sos = Butterworth::lowpass(3, 10.0, 1000.0).unwrap();
        for &(f, want) in GAIN_N3_FS1000 {
            assert_close(
                sos.gain_at(f),
                want,
                1e-9 * want + 1e-15,
                &format!("|H({f})|"),
            );
        }
    }

    #[test]
    fn padlen_matches_scipy_default() {
        // 3 * (2 * sections + 1 - min(#b2 == 0, #a2 == 0)) = 3 * (order + 1)
        // for Butterworth; odd orders exercise the zero-count correction.
        for order in MIN_ORDER..=MAX_ORDER {
            let sos = Butterworth::lowpass(order, 10.0, 1000.0).unwrap();
            assert_eq!(sos.filtfilt_padlen(), 3 * (order + 1), "order {order}");
        }
    }

    #[test]
    fn from_sections_normalises_and_validates() {
        let designed = Butterworth::lowpass(3, 10.0, 1000.0).unwrap();
        let scaled: Vec<[f64; 6]> = designed
            .sections()
            .iter()
            .map(|s| s.map(|c| 2.0 * c))
            .collect();
        let sos = Sos::from_sections(scaled, 1000.0).unwrap();
        assert_sections(&sos, designed.sections(), "normalised");

        assert_eq!(
            Sos::from_sections(vec![], 1000.0),
            Err(FilterError::NoSections)
        );
        let bad = [
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 1.0, -1.0, 0.0],
        ];
        for s in bad {
            let err = Sos::from_sections(vec![s], 1000.0).unwrap_err();
            assert!(
                matches!(err, FilterError::InvalidSection { index: 0, .. }),
                "{err}"
            );
        }
        assert!(matches!(
            Sos::from_sections(designed.sections().to_vec(), 0.0),
            Err(FilterError::InvalidSampleRate { .. })
        ));
    }
}
