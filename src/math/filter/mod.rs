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
//! `zero_phase` (`filtfilt` and `filtfilt_pair`), `sos` (the sections),
//! `limits` (the orders). This file only names them.

mod cascade;
mod causal;
mod complex;
mod design;
mod error;
mod limits;
#[cfg(test)]
mod scipy_reference;
mod sos;
#[cfg(test)]
mod sos_tests;
mod zero_phase;

pub use causal::CausalFilter;
pub use design::Butterworth;
pub use error::FilterError;
pub use limits::{MAX_ORDER, MIN_ORDER};
pub use sos::Sos;
pub use zero_phase::{ZeroPhase, filtfilt};
