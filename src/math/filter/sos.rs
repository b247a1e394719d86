//! `Sos`, a filter as a cascade of second-order sections, in SciPy's
//! layout: building one from given sections, its gain and its padding.

use std::f64::consts::PI;

use crate::math::filter::complex::Complex;
use crate::math::filter::error::FilterError;

/// Digital filter as a cascade of second-order sections.
///
/// Each section is `[b0, b1, b2, a0, a1, a2]` with `a0 == 1`, the layout of
/// SciPy's `sos` arrays, so coefficient tables can be compared one to one.
#[derive(Debug, Clone, PartialEq)]
pub struct Sos {
    pub(super) sections: Vec<[f64; 6]>,
    pub(super) sample_rate_hz: f64,
}

impl Sos {
    /// Wraps externally designed sections, normalising each to `a0 == 1`.
    ///
    /// Rejects non-finite coefficients, `a0 == 0`, and sections with a pole
    /// exactly at DC, because the steady state that [`CausalFilter`](super::CausalFilter) and
    /// [`ZeroPhase`](super::ZeroPhase) start from does not exist for those.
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

    /// Edge padding [`ZeroPhase::filtfilt`](super::ZeroPhase::filtfilt) adds at each end; inputs must be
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

pub(super) fn check_sample_rate(sample_rate_hz: f64) -> Result<(), FilterError> {
    if sample_rate_hz.is_finite() && sample_rate_hz > 0.0 {
        Ok(())
    } else {
        Err(FilterError::InvalidSampleRate { sample_rate_hz })
    }
}
