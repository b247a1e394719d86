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
//! The module has no dependencies beyond `std`.

use std::error::Error;
use std::f64::consts::PI;
use std::fmt;
use std::ops::{Add, Div, Mul, Sub};

/// Lowest Butterworth order accepted by [`Butterworth::lowpass`].
pub const MIN_ORDER: usize = 1;
/// Highest Butterworth order accepted by [`Butterworth::lowpass`]: the range
/// checked against SciPy in the tests; the rig itself uses order 3.
pub const MAX_ORDER: usize = 8;

/// Error from filter design, construction or zero-phase filtering.
#[derive(Debug, Clone, PartialEq)]
pub enum FilterError {
    /// The requested order is outside `MIN_ORDER..=MAX_ORDER`.
    OrderOutOfRange { order: usize },
    /// The sample rate is zero, negative, infinite or NaN.
    InvalidSampleRate { sample_rate_hz: f64 },
    /// The cutoff is zero, negative, infinite or NaN.
    InvalidCutoff { cutoff_hz: f64 },
    /// The cutoff is at or above the Nyquist frequency.
    CutoffAboveNyquist { cutoff_hz: f64, nyquist_hz: f64 },
    /// A section list given to [`Sos::from_sections`] was empty.
    NoSections,
    /// A section given to [`Sos::from_sections`] is unusable.
    InvalidSection { index: usize, reason: &'static str },
    /// The input to zero-phase filtering is not longer than the edge padding.
    InputTooShort { len: usize, padlen: usize },
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FilterError::OrderOutOfRange { order } => {
                write!(f, "order must be in {MIN_ORDER}..={MAX_ORDER}, got {order}")
            }
            FilterError::InvalidSampleRate { sample_rate_hz } => write!(
                f,
                "sample_rate_hz must be finite and > 0, got {sample_rate_hz}"
            ),
            FilterError::InvalidCutoff { cutoff_hz } => {
                write!(f, "cutoff_hz must be finite and > 0, got {cutoff_hz}")
            }
            FilterError::CutoffAboveNyquist {
                cutoff_hz,
                nyquist_hz,
            } => write!(
                f,
                "cutoff_hz must be below the Nyquist frequency \
                 (sample_rate_hz / 2 = {nyquist_hz} Hz), got {cutoff_hz} Hz"
            ),
            FilterError::NoSections => {
                write!(f, "sections must contain at least one section, got none")
            }
            FilterError::InvalidSection { index, reason } => {
                write!(f, "sections[{index}] is invalid: {reason}")
            }
            FilterError::InputTooShort { len, padlen } => write!(
                f,
                "input must be longer than padlen = {padlen} samples for \
                 zero-phase filtering (at least {} samples), got {len}",
                padlen + 1
            ),
        }
    }
}

impl Error for FilterError {}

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

/// Butterworth filter design.
pub struct Butterworth;

impl Butterworth {
    /// Digital Butterworth low-pass of `order` with −3 dB at `cutoff_hz`,
    /// equivalent to `scipy.signal.butter(order, cutoff_hz,
    /// fs=sample_rate_hz, output='sos')`.
    ///
    /// Analog prototype poles on the unit circle, pre-warped cutoff, bilinear
    /// transform (all zeros at Nyquist), then SciPy's `zpk2sos` "nearest"
    /// pairing; odd orders carry one first-order section padded to a biquad
    /// (`b2 == a2 == 0`).
    pub fn lowpass(order: usize, cutoff_hz: f64, sample_rate_hz: f64) -> Result<Sos, FilterError> {
        if !(MIN_ORDER..=MAX_ORDER).contains(&order) {
            return Err(FilterError::OrderOutOfRange { order });
        }
        check_sample_rate(sample_rate_hz)?;
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
            return Err(FilterError::InvalidCutoff { cutoff_hz });
        }
        let nyquist_hz = sample_rate_hz / 2.0;
        let wn = cutoff_hz / nyquist_hz;
        // The ratio can round up to 1 for a cutoff a hair below Nyquist, and
        // tan() blows up there, so the check is on the normalised value.
        if wn >= 1.0 {
            return Err(FilterError::CutoffAboveNyquist {
                cutoff_hz,
                nyquist_hz,
            });
        }
        if wn <= 0.0 {
            // Underflow of a tiny but positive cutoff.
            return Err(FilterError::InvalidCutoff { cutoff_hz });
        }

        // SciPy designs at a normalised fs = 2, so 2*fs = 4; keeping the same
        // constants keeps the rounding the same.
        let fs2 = 4.0;
        let warped = fs2 * (PI * wn / 2.0).tan();

        let n = order as f64;
        let analog: Vec<Complex> = (0..order)
            .map(|i| {
                // m = -N+1, -N+3, ..., N-1; the middle m = 0 of odd orders
                // yields an exactly real pole.
                let m = -n + 1.0 + 2.0 * i as f64;
                let theta = PI * m / (2.0 * n);
                Complex::new(-theta.cos() * warped, -theta.sin() * warped)
            })
            .collect();

        let fs2c = Complex::real(fs2);
        let denom = analog
            .iter()
            .fold(Complex::real(1.0), |acc, &p| acc * (fs2c - p));
        // Prototype gain 1, times wo^N from the frequency scaling, times the
        // bilinear transform's gain change (no finite analog zeros).
        let gain = warped.powf(n) * (Complex::real(1.0) / denom).re;
        let poles: Vec<Complex> = analog.iter().map(|&p| (fs2c + p) / (fs2c - p)).collect();
        // Every analog zero at infinity lands at z = -1 (Nyquist).
        let zeros = vec![-1.0; order];

        Ok(Sos {
            sections: zpk2sos_nearest(zeros, poles, gain),
            sample_rate_hz,
        })
    }
}

fn check_sample_rate(sample_rate_hz: f64) -> Result<(), FilterError> {
    if sample_rate_hz.is_finite() && sample_rate_hz > 0.0 {
        Ok(())
    } else {
        Err(FilterError::InvalidSampleRate { sample_rate_hz })
    }
}

/// Port of `scipy.signal.zpk2sos(z, p, k, pairing='nearest')` for real zeros
/// (all a Butterworth low-pass has).
///
/// Reproducing SciPy's pairing and ordering, rather than any valid
/// factorisation, is what lets the per-section coefficients be checked
/// against SciPy and keeps the default `padlen` identical (it counts zero
/// coefficients per section).
fn zpk2sos_nearest(mut z: Vec<f64>, poles: Vec<Complex>, k: f64) -> Vec<[f64; 6]> {
    let n_sections = poles.len().max(z.len()).div_ceil(2);
    let mut p = poles;
    while z.len() < p.len() {
        z.push(0.0);
    }
    while p.len() < z.len() {
        p.push(Complex::real(0.0));
    }
    if p.len() % 2 == 1 {
        // An odd count gets a pole and zero at the origin so every section
        // is a biquad; they cancel.
        p.push(Complex::real(0.0));
        z.push(0.0);
    }

    // Stable sort, as numpy's lexsort; zeros are real, so only the real key.
    z.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let mut p = cplxreal(p);

    // "Worst" = closest to the unit circle: placed last, where its high Q
    // sees input already attenuated by the other sections.
    let worst = |v: &[Complex], only_real: bool| -> Option<usize> {
        argmin_first(
            v.iter()
                .enumerate()
                .filter(|(_, c)| !only_real || c.is_real())
                .map(|(i, c)| (i, (1.0 - c.abs()).abs())),
        )
    };
    let nearest_zero = |z: &[f64], to: Complex| -> Option<usize> {
        argmin_first(
            z.iter()
                .enumerate()
                .map(|(i, &zr)| (i, (Complex::real(zr) - to).abs())),
        )
    };

    let mut sos = vec![[0.0; 6]; n_sections];
    for si in (0..n_sections).rev() {
        let Some(i1) = worst(&p, false) else { break };
        let p1 = p.remove(i1);

        let section = if p1.is_real() && !p.iter().any(|c| c.is_real()) {
            // Last lone real pole: pair with the nearest real zero and pad
            // with the origin, as SciPy's special case (1) does.
            match nearest_zero(&z, p1) {
                Some(iz) => {
                    let z1 = z.remove(iz);
                    single_section(&[z1, 0.0], p1, Complex::real(0.0))
                }
                None => single_section(&[], p1, Complex::real(0.0)),
            }
        } else {
            let p2 = if p1.is_real() {
                let i2 = worst(&p, true).expect("checked: a real pole remains");
                p.remove(i2)
            } else {
                p1.conj()
            };
            match nearest_zero(&z, p1) {
                None => single_section(&[], p1, p2),
                Some(iz1) => {
                    let z1 = z.remove(iz1);
                    match nearest_zero(&z, p1) {
                        None => single_section(&[z1], p1, p2),
                        Some(iz2) => {
                            let z2 = z.remove(iz2);
                            single_section(&[z1, z2], p1, p2)
                        }
                    }
                }
            }
        };
        sos[si] = section;
    }

    for c in &mut sos[0][..3] {
        *c *= k;
    }
    sos
}

/// First index of the smallest value, matching numpy's argmin / stable
/// argsort tie-breaking.
fn argmin_first(it: impl Iterator<Item = (usize, f64)>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in it {
        if best.is_none_or(|(_, bv)| v < bv) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// `_single_zpksos` for at most two real zeros and one pole pair:
/// polynomials right-aligned, so a missing zero shows up as a leading 0.
fn single_section(zeros: &[f64], p1: Complex, p2: Complex) -> [f64; 6] {
    let mut s = [0.0; 6];
    match *zeros {
        [] => s[2] = 1.0,
        [z1] => {
            s[1] = 1.0;
            s[2] = -z1;
        }
        [z1, z2] => {
            s[0] = 1.0;
            s[1] = -(z1 + z2);
            s[2] = z1 * z2;
        }
        _ => unreachable!("a section has at most two zeros"),
    }
    // Conjugate or real pairs give a real polynomial; the imaginary parts
    // are rounding noise, which numpy's poly() drops the same way.
    s[3] = 1.0;
    s[4] = -(p1 + p2).re;
    s[5] = (p1 * p2).re;
    s
}

/// `scipy.signal._cplxreal`: one representative (positive imaginary part)
/// per conjugate pair, sorted by real part, followed by the real values.
fn cplxreal(mut v: Vec<Complex>) -> Vec<Complex> {
    let tol = 100.0 * f64::EPSILON;
    let key = |c: &Complex| (c.re, c.im.abs());
    v.sort_by(|a, b| {
        key(a)
            .partial_cmp(&key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
    });

    let is_real = |c: &Complex| c.im.abs() <= tol * c.abs();
    let reals: Vec<f64> = v.iter().filter(|c| is_real(c)).map(|c| c.re).collect();
    let mut zp: Vec<Complex> = v
        .iter()
        .filter(|c| !is_real(c) && c.im > 0.0)
        .copied()
        .collect();
    let mut zn: Vec<Complex> = v
        .iter()
        .filter(|c| !is_real(c) && c.im < 0.0)
        .copied()
        .collect();
    debug_assert_eq!(
        zp.len(),
        zn.len(),
        "complex values must come in conjugate pairs"
    );

    // Within runs of (almost) equal real parts, order by |imag| so the two
    // halves of each pair line up.
    let mut start = 0;
    while start < zp.len() {
        let mut stop = start + 1;
        while stop < zp.len() && zp[stop].re - zp[stop - 1].re <= tol * zp[stop - 1].abs() {
            stop += 1;
        }
        let by_imag = |a: &Complex, b: &Complex| {
            a.im.abs()
                .partial_cmp(&b.im.abs())
                .unwrap_or(std::cmp::Ordering::Equal)
        };
        zp[start..stop].sort_by(by_imag);
        if stop <= zn.len() {
            zn[start..stop].sort_by(by_imag);
        }
        start = stop;
    }

    // Averaging the halves removes rounding asymmetry between them.
    let mut out: Vec<Complex> = zp
        .iter()
        .zip(&zn)
        .map(|(&a, &b)| (a + b.conj()) * 0.5)
        .collect();
    out.extend(reals.into_iter().map(Complex::real));
    out
}

/// `scipy.signal.sosfilt_zi`: per-section state of the step response's
/// steady state, each section scaled by the DC gain of the ones before it.
fn steady_state_into(sections: &[[f64; 6]], zi: &mut Vec<[f64; 2]>) {
    zi.clear();
    let mut scale = 1.0;
    for s in sections {
        let (b0, b1, b2, a0, a1, a2) = (s[0], s[1], s[2], s[3], s[4], s[5]);
        // lfilter_zi for a biquad: solve (I - companion(a)^T) zi = b[1:] - a[1:] b0.
        let r0 = b1 - a1 * b0;
        let r1 = b2 - a2 * b0;
        let z0 = (r0 + r1) / (a0 + a1 + a2);
        let z1 = r1 - a2 * z0;
        zi.push([scale * z0, scale * z1]);
        scale *= (b0 + b1 + b2) / (a0 + a1 + a2);
    }
}

/// One sample through the cascade, transposed direct form II with the same
/// operation order as SciPy's `_sosfilt`, so results agree to the last bits.
#[inline]
fn step_sections(sections: &[[f64; 6]], state: &mut [[f64; 2]], x: f64) -> f64 {
    let mut x_cur = x;
    for (s, z) in sections.iter().zip(state.iter_mut()) {
        let y = s[0] * x_cur + z[0];
        z[0] = s[1] * x_cur - s[4] * y + z[1];
        z[1] = s[2] * x_cur - s[5] * y;
        x_cur = y;
    }
    x_cur
}

/// [`step_sections`] for two independent signals (lanes) at once: the same
/// operations in the same order for each lane.
#[inline]
fn step_sections_pair(sections: &[[f64; 6]], state: &mut [[[f64; 2]; 2]], x: [f64; 2]) -> [f64; 2] {
    let mut x_cur = x;
    for (s, z) in sections.iter().zip(state.iter_mut()) {
        let mut y = [0.0; 2];
        for l in 0..2 {
            y[l] = s[0] * x_cur[l] + z[l][0];
            z[l][0] = s[1] * x_cur[l] - s[4] * y[l] + z[l][1];
            z[l][1] = s[2] * x_cur[l] - s[5] * y[l];
        }
        x_cur = y;
    }
    x_cur
}

fn load_scaled_pair(state: &mut [[[f64; 2]; 2]], zi: &[[f64; 2]], x: [f64; 2]) {
    for (z, zi) in state.iter_mut().zip(zi) {
        *z = [[zi[0] * x[0], zi[1] * x[0]], [zi[0] * x[1], zi[1] * x[1]]];
    }
}

fn load_scaled(state: &mut [[f64; 2]], zi: &[[f64; 2]], x: f64) {
    for (z, zi) in state.iter_mut().zip(zi) {
        *z = [zi[0] * x, zi[1] * x];
    }
}

/// Sample-by-sample causal filter (like `scipy.signal.sosfilt` with state
/// carried across calls).
///
/// All memory is taken in [`CausalFilter::new`]; [`CausalFilter::step`] only
/// reads coefficients and updates two state values per section.
#[derive(Debug, Clone)]
pub struct CausalFilter {
    sections: Vec<[f64; 6]>,
    state: Vec<[f64; 2]>,
    // Precomputed so re-priming on a reconnect is as cheap as a reset.
    steady: Vec<[f64; 2]>,
}

impl CausalFilter {
    /// Filter for `sos` with zero initial state.
    pub fn new(sos: &Sos) -> CausalFilter {
        let sections = sos.sections().to_vec();
        let mut steady = Vec::with_capacity(sections.len());
        steady_state_into(&sections, &mut steady);
        CausalFilter {
            state: vec![[0.0; 2]; sections.len()],
            sections,
            steady,
        }
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        step_sections(&self.sections, &mut self.state, x)
    }

    /// Zero state, as if the input had been 0 forever: the output starts
    /// with the step response's rise.
    pub fn reset(&mut self) {
        self.state.fill([0.0; 2]);
    }

    /// State as if `x` had been the input forever (`sosfilt_zi(sos) * x`),
    /// so a display starting mid-run does not show a spurious rise from 0.
    pub fn reset_to_steady(&mut self, x: f64) {
        load_scaled(&mut self.state, &self.steady, x);
    }
}

/// Reusable zero-phase (forward-backward) filter, `scipy.signal.sosfiltfilt`
/// with its defaults.
///
/// Holds the padded working buffer and the per-section state between calls,
/// so filtering run after run of similar length does not reallocate.
#[derive(Debug, Clone, Default)]
pub struct ZeroPhase {
    scratch: Vec<f64>,
    zi: Vec<[f64; 2]>,
    state: Vec<[f64; 2]>,
    /// [`filtfilt_pair`](Self::filtfilt_pair)'s buffer and per-lane state.
    pairs: Vec<[f64; 2]>,
    pair_state: Vec<[[f64; 2]; 2]>,
}

/// The odd extension's length for `n` samples, or why `n` is too few.
fn padlen_for(sos: &Sos, n: usize) -> Result<usize, FilterError> {
    let edge = sos.filtfilt_padlen();
    if n <= edge {
        return Err(FilterError::InputTooShort {
            len: n,
            padlen: edge,
        });
    }
    Ok(edge)
}

impl ZeroPhase {
    /// Empty buffers; they grow on first use.
    pub fn new() -> ZeroPhase {
        ZeroPhase::default()
    }

    /// Buffers sized for inputs up to `max_input_len` samples with any
    /// filter from [`Butterworth::lowpass`], so even the first run does not
    /// allocate inside [`ZeroPhase::filtfilt`].
    pub fn with_capacity(max_input_len: usize) -> ZeroPhase {
        let max_sections = MAX_ORDER.div_ceil(2);
        let max_padlen = 3 * (2 * max_sections + 1);
        ZeroPhase {
            scratch: Vec::with_capacity(max_input_len + 2 * max_padlen),
            zi: Vec::with_capacity(max_sections),
            state: Vec::with_capacity(max_sections),
            pairs: Vec::new(),
            pair_state: Vec::new(),
        }
    }

    /// Zero-phase filters `input` into `out` (cleared first, capacity kept).
    ///
    /// Odd extension of `padlen = sos.filtfilt_padlen()` samples at both
    /// ends; the forward pass starts in steady state for the first padded
    /// sample, the backward pass in steady state for the last forward output
    /// (as SciPy does). The result has the magnitude response
    /// `sos.gain_at(f)²` and no phase shift.
    ///
    /// # Errors
    /// [`FilterError::InputTooShort`] if `input.len() <= padlen`; `out` is
    /// then left untouched.
    pub fn filtfilt(
        &mut self,
        sos: &Sos,
        input: &[f64],
        out: &mut Vec<f64>,
    ) -> Result<(), FilterError> {
        let sections = sos.sections();
        let (n, edge) = (input.len(), padlen_for(sos, input.len())?);

        // Odd extension: a point reflection through each end sample, which
        // continues the local trend instead of creating a step.
        let (first, last) = (input[0], input[n - 1]);
        let buf = &mut self.scratch;
        buf.clear();
        buf.extend((1..=edge).rev().map(|i| 2.0 * first - input[i]));
        buf.extend_from_slice(input);
        buf.extend((2..=edge + 1).map(|i| 2.0 * last - input[n - i]));

        steady_state_into(sections, &mut self.zi);
        self.state.clear();
        self.state.resize(sections.len(), [0.0; 2]);

        load_scaled(&mut self.state, &self.zi, buf[0]);
        for v in buf.iter_mut() {
            *v = step_sections(sections, &mut self.state, *v);
        }

        // Filtering the reversed signal in place, back to front, leaves the
        // result already in forward order.
        let y_last = buf[buf.len() - 1];
        load_scaled(&mut self.state, &self.zi, y_last);
        for v in buf.iter_mut().rev() {
            *v = step_sections(sections, &mut self.state, *v);
        }

        out.clear();
        out.extend_from_slice(&buf[edge..edge + n]);
        Ok(())
    }
}

impl ZeroPhase {
    /// [`filtfilt`](Self::filtfilt) of two signals of the same length at
    /// once, read from `input` by `lanes`, into `out` as pairs (cleared
    /// first): each lane gets exactly the operations `filtfilt` does, so
    /// exactly its result, but the two recurrences (each bound by its
    /// latency) run side by side.
    ///
    /// # Errors
    /// [`FilterError::InputTooShort`] if `input.len() <= padlen`; `out` is
    /// then left untouched.
    pub fn filtfilt_pair<T>(
        &mut self,
        sos: &Sos,
        input: &[T],
        lanes: impl Fn(&T) -> [f64; 2],
        out: &mut Vec<[f64; 2]>,
    ) -> Result<(), FilterError> {
        let sections = sos.sections();
        let (n, edge) = (input.len(), padlen_for(sos, input.len())?);
        let at = |i: usize| lanes(&input[i]);
        let odd = |end: [f64; 2], x: [f64; 2]| [2.0 * end[0] - x[0], 2.0 * end[1] - x[1]];
        let (first, last) = (at(0), at(n - 1));
        let buf = &mut self.pairs;
        buf.clear();
        buf.extend((1..=edge).rev().map(|i| odd(first, at(i))));
        buf.extend(input.iter().map(&lanes));
        buf.extend((2..=edge + 1).map(|i| odd(last, at(n - i))));

        steady_state_into(sections, &mut self.zi);
        let state = &mut self.pair_state;
        state.clear();
        state.resize(sections.len(), [[0.0; 2]; 2]);

        load_scaled_pair(state, &self.zi, buf[0]);
        for v in buf.iter_mut() {
            *v = step_sections_pair(sections, state, *v);
        }
        let y_last = buf[buf.len() - 1];
        load_scaled_pair(state, &self.zi, y_last);
        for v in buf.iter_mut().rev() {
            *v = step_sections_pair(sections, state, *v);
        }

        out.clear();
        out.extend_from_slice(&buf[edge..edge + n]);
        Ok(())
    }
}

/// One-off zero-phase filtering; allocates its working buffer each call.
/// Use a long-lived [`ZeroPhase`] where runs are filtered repeatedly.
pub fn filtfilt(sos: &Sos, input: &[f64], out: &mut Vec<f64>) -> Result<(), FilterError> {
    ZeroPhase::new().filtfilt(sos, input, out)
}

/// Minimal complex number for the design step; arithmetic follows numpy's
/// (including Smith's division) so designs round like SciPy's.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Complex {
    re: f64,
    im: f64,
}

impl Complex {
    const fn new(re: f64, im: f64) -> Complex {
        Complex { re, im }
    }

    const fn real(re: f64) -> Complex {
        Complex { re, im: 0.0 }
    }

    fn conj(self) -> Complex {
        Complex::new(self.re, -self.im)
    }

    fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }

    /// Exact test, like `np.isreal`: after `cplxreal` real values carry an
    /// imaginary part of exactly 0.
    fn is_real(&self) -> bool {
        self.im == 0.0
    }
}

impl Add for Complex {
    type Output = Complex;
    fn add(self, o: Complex) -> Complex {
        Complex::new(self.re + o.re, self.im + o.im)
    }
}

impl Sub for Complex {
    type Output = Complex;
    fn sub(self, o: Complex) -> Complex {
        Complex::new(self.re - o.re, self.im - o.im)
    }
}

impl Mul for Complex {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        Complex::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}

impl Mul<f64> for Complex {
    type Output = Complex;
    fn mul(self, k: f64) -> Complex {
        Complex::new(self.re * k, self.im * k)
    }
}

impl Div for Complex {
    type Output = Complex;
    // Smith's algorithm avoids overflow in |o|² and is what numpy uses.
    fn div(self, o: Complex) -> Complex {
        if o.re.abs() >= o.im.abs() {
            let rat = o.im / o.re;
            let scl = 1.0 / (o.re + o.im * rat);
            Complex::new(
                (self.re + self.im * rat) * scl,
                (self.im - self.re * rat) * scl,
            )
        } else {
            let rat = o.re / o.im;
            let scl = 1.0 / (o.im + o.re * rat);
            Complex::new(
                (self.re * rat + self.im) * scl,
                (self.im * rat - self.re) * scl,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values from SciPy 1.17.1 / numpy 2.4.6, produced by:
    //
    //   import numpy as np
    //   from scipy import signal
    //   sos = lambda n, fs: signal.butter(n, 10, fs=fs, output='sos')
    //   # SOS_N{n}_FS{fs}:   sos(n, fs) for n in 1..8 at fs=1000; n in (3, 5)
    //   #                    at fs=200 and fs=21 (near Nyquist, other pairing)
    //   # STEP_N3_FS1000:    signal.sosfilt(sos(3, 1000), np.ones(200))[idx]
    //   # STEP_N3_FS200:     signal.sosfilt(sos(3, 200), np.ones(100))[idx]
    //   t = np.arange(1000) / 1000.0
    //   x = np.sin(2*np.pi*2*t) + 0.5*np.sin(2*np.pi*40*t) + 0.1*t
    //   # FILTFILT_N3:       signal.sosfiltfilt(sos(3, 1000), x)[idx]
    //   # FILTFILT_N4:       signal.sosfiltfilt(sos(4, 1000), x)[idx]
    //   # FILTFILT_N3_SHORT13: signal.sosfiltfilt(sos(3, 1000), x[:13])
    //   #                    (x[:12] raises: "must be greater than padlen, which is 12")
    //   # SOSFILT_ZI_N3:     signal.sosfilt(sos(3, 1000), x,
    //   #                        zi=signal.sosfilt_zi(sos(3, 1000)) * x[0])[0][idx]
    //   # GAIN_N3_FS1000:    np.abs(signal.sosfreqz(sos(3, 1000), worN=f, fs=1000)[1])
    //
    // `idx` is the list of indices in each (index, value) table. Floats were
    // printed with repr() (shortest round-trip form). With this port the
    // agreement is ~4e-15 relative for coefficients and ~2e-14 for outputs,
    // so the tolerances below leave ample margin for libm differences.

    const SOS_N1_FS1000: &[[f64; 6]] = &[[
        0.03046874709125383,
        0.03046874709125383,
        0.0,
        1.0,
        -0.9390625058174923,
        0.0,
    ]];

    const SOS_N2_FS1000: &[[f64; 6]] = &[[
        0.0009446918438401507,
        0.0018893836876803015,
        0.0009446918438401507,
        1.0,
        -1.911197067426073,
        0.9149758348014336,
    ]];

    const SOS_N3_FS1000: &[[f64; 6]] = &[
        [
            2.914649446569766e-05,
            5.829298893139532e-05,
            2.914649446569766e-05,
            1.0,
            -0.9390625058174923,
            0.0,
        ],
        [1.0, 1.0, 0.0, 1.0, -1.9352943868599919, 0.939120798806424],
    ];

    const SOS_N4_FS1000: &[[f64; 6]] = &[
        [
            8.984861463970648e-07,
            1.7969722927941296e-06,
            8.984861463970648e-07,
            1.0,
            -1.8866095826215064,
            0.8903397362840242,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.9492159580258417, 0.9530698953278909],
    ];

    const SOS_N5_FS1000: &[[f64; 6]] = &[
        [
            2.768871412401303e-08,
            5.537742824802606e-08,
            2.768871412401303e-08,
            1.0,
            -0.9390625058174923,
            0.0,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.899558547017649, 0.9033143030238702],
        [1.0, 1.0, 0.0, 1.0, -1.958060546982665, 0.961931971567825],
    ];

    const SOS_N6_FS1000: &[[f64; 6]] = &[
        [
            8.53159525744206e-10,
            1.706319051488412e-09,
            8.53159525744206e-10,
            1.0,
            -1.8819135475311612,
            0.8856344163195573,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.911197067426073, 0.9149758348014336],
        [1.0, 2.0, 1.0, 1.0, -1.964133571289337, 0.9680170032946165],
    ];

    const SOS_N7_FS1000: &[[f64; 6]] = &[
        [
            2.628584764006304e-11,
            5.257169528012608e-11,
            2.628584764006304e-11,
            1.0,
            -0.9390625058174923,
            0.0,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.8891782896741445, 0.8929135221150745],
        [1.0, 2.0, 1.0, 1.0, -1.9208534862381639, 0.9246513460247634],
        [1.0, 1.0, 0.0, 1.0, -1.968548493653791, 0.9724406547246806],
    ];

    const SOS_N8_FS1000: &[[f64; 6]] = &[
        [
            8.098259786747707e-13,
            1.6196519573495413e-12,
            8.098259786747707e-13,
            1.0,
            -1.8802595219238372,
            0.8839771204173436,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.8970134052508192, 0.9007641290712767],
        [1.0, 2.0, 1.0, 1.0, -1.928769222871887, 0.9325827334397969],
        [1.0, 2.0, 1.0, 1.0, -1.971898055346293, 0.9757968390803613],
    ];

    const SOS_N3_FS200: &[[f64; 6]] = &[
        [
            0.00289819463372143,
            0.00579638926744286,
            0.00289819463372143,
            1.0,
            -0.726542528005361,
            0.0,
        ],
        [1.0, 1.0, 0.0, 1.0, -1.647552215703991, 0.7323389172728038],
    ];

    const SOS_N3_FS21: &[[f64; 6]] = &[
        [
            0.8609319144983227,
            0.8609319144983227,
            0.0,
            1.0,
            0.860569585064783,
            0.0,
        ],
        [1.0, 2.0, 1.0, 1.0, 1.8405051250752198, 0.8612942439318628],
    ];

    const SOS_N5_FS200: &[[f64; 6]] = &[
        [
            5.979578037000323e-05,
            0.00011959156074000646,
            5.979578037000323e-05,
            1.0,
            -0.726542528005361,
            0.0,
        ],
        [1.0, 2.0, 1.0, 1.0, -1.521690426072246, 0.6000000000000001],
        [1.0, 1.0, 0.0, 1.0, -1.7363101655347295, 0.8256645486206606],
    ];

    const SOS_N5_FS21: &[[f64; 6]] = &[
        [
            0.7847917861363274,
            0.7847917861363274,
            0.0,
            1.0,
            0.860569585064783,
            0.0,
        ],
        [1.0, 2.0, 1.0, 1.0, 1.764858970673354, 0.7847936410019908],
        [1.0, 2.0, 1.0, 1.0, 1.8905876273246163, 0.9119424447374413],
    ];

    const STEP_N3_FS1000: &[(usize, f64)] = &[
        (0, 2.914649446569766e-05),
        (1, 0.00020036340512765485),
        (2, 0.0006995995736344551),
        (3, 0.001717476546393579),
        (5, 0.0059407223837619205),
        (10, 0.03423851416118362),
        (20, 0.17968635239969236),
        (50, 0.8676256676120503),
        (100, 1.0339117657176515),
        (199, 1.0021703745985298),
    ];

    const STEP_N3_FS200: &[(usize, f64)] = &[
        (0, 0.00289819463372143),
        (1, 0.018473367181050415),
        (2, 0.058553238112494466),
        (5, 0.33937019396825313),
        (10, 0.9045053868399233),
        (30, 0.9912400222169174),
        (99, 0.9999998213093919),
    ];

    const FILTFILT_N3: &[(usize, f64)] = &[
        (0, -0.04091153054449495),
        (1, -0.029327734328728844),
        (2, -0.017516341846340273),
        (10, 0.08345697042082907),
        (11, 0.09668979305189591),
        (12, 0.11001855792659448),
        (13, 0.12343252958925759),
        (100, 0.9612647476975863),
        (250, 0.024976435964613616),
        (333, -0.8304610710171024),
        (500, 0.05000001048684198),
        (667, 0.9304572483475964),
        (750, 0.0749678686241615),
        (900, -0.8663156023926116),
        (985, -0.2011021429273268),
        (986, -0.19800934508888005),
        (987, -0.19517971934281766),
        (997, -0.17902239607928225),
        (998, -0.17834950762170948),
        (999, -0.17779612485442425),
    ];

    const FILTFILT_N4: &[(usize, f64)] = &[
        (0, 0.03250742944637716),
        (1, 0.03831883269801819),
        (2, 0.04450188008541913),
        (10, 0.10668327823571407),
        (11, 0.1159336831995737),
        (12, 0.12548189017635333),
        (13, 0.1353172363146106),
        (100, 0.9642891490759861),
        (250, 0.02481822406684777),
        (333, -0.8306267005345128),
        (500, 0.05000112487179527),
        (667, 0.9305667789691336),
        (750, 0.07501085880816365),
        (900, -0.8694645533996745),
        (985, -0.2617231197613782),
        (986, -0.25999557902609266),
        (987, -0.25843967572109183),
        (997, -0.25020940805015707),
        (998, -0.24990679751675102),
        (999, -0.24966240986514057),
    ];

    const FILTFILT_N3_SHORT13: [f64; 13] = [
        -0.1510129107169951,
        -0.14933784839154784,
        -0.14776423245836479,
        -0.1462977060648136,
        -0.14494270841264006,
        -0.14370234257505174,
        -0.1425782748025818,
        -0.1415706707111872,
        -0.14067817219306142,
        -0.13989791714051528,
        -0.13922560223628583,
        -0.1386555872555063,
        -0.1381810376592169,
    ];

    const SOSFILT_ZI_N3: &[(usize, f64)] = &[
        (1, 3.9933898713251505e-06),
        (2, 3.121759620043976e-05),
        (3, 0.00012506332187342688),
        (10, 0.009065082870568765),
        (100, 0.76358697896438),
        (999, -0.29921414063283597),
    ];

    const GAIN_N3_FS1000: &[(f64, f64)] = &[
        (0.0, 0.9999999999999947),
        (2.0, 0.9999680621260412),
        (10.0, 0.7071067811865491),
        (40.0, 0.015392664887688527),
        (100.0, 0.0009047947144491314),
        (499.0, 9.623482318307592e-13),
    ];

    const SECTION_REL_TOL: f64 = 1e-12;
    const OUTPUT_ABS_TOL: f64 = 1e-9;

    fn test_signal() -> Vec<f64> {
        (0..1000)
            .map(|i| {
                let t = i as f64 / 1000.0;
                (2.0 * PI * 2.0 * t).sin() + 0.5 * (2.0 * PI * 40.0 * t).sin() + 0.1 * t
            })
            .collect()
    }

    fn assert_sections(actual: &Sos, expected: &[[f64; 6]], what: &str) {
        let got = actual.sections();
        assert_eq!(got.len(), expected.len(), "{what}: section count");
        for (i, (g, e)) in got.iter().zip(expected).enumerate() {
            for j in 0..6 {
                // A reference 0 must come out exactly 0: padlen counts them.
                let tol = SECTION_REL_TOL * e[j].abs();
                assert!(
                    (g[j] - e[j]).abs() <= tol,
                    "{what}: section {i} coef {j}: got {:e}, scipy {:e}",
                    g[j],
                    e[j]
                );
            }
        }
    }

    fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
        assert!(
            (got - want).abs() <= tol,
            "{what}: got {got:e}, want {want:e}, diff {:e} > {tol:e}",
            (got - want).abs()
        );
    }

    /// Closed-form magnitude of a bilinear-transformed Butterworth, an
    /// independent check of the pole/zero/gain construction.
    fn analytic_gain(order: usize, fc: f64, fs: f64, f: f64) -> f64 {
        let r = (PI * f / fs).tan() / (PI * fc / fs).tan();
        1.0 / (1.0 + r.powi(2 * order as i32)).sqrt()
    }

    /// Amplitude of the `freq` component over whole periods of `y[range]`.
    fn amplitude(y: &[f64], freq: f64, fs: f64, range: std::ops::Range<usize>) -> f64 {
        let m = range.len() as f64;
        let (mut s, mut c) = (0.0, 0.0);
        for i in range {
            let ph = 2.0 * PI * freq * i as f64 / fs;
            s += y[i] * ph.sin();
            c += y[i] * ph.cos();
        }
        2.0 / m * s.hypot(c)
    }

    // --- design vs SciPy ---------------------------------------------------

    #[test]
    fn coefficients_match_scipy_orders_1_to_8_at_1khz() {
        let refs = [
            SOS_N1_FS1000,
            SOS_N2_FS1000,
            SOS_N3_FS1000,
            SOS_N4_FS1000,
            SOS_N5_FS1000,
            SOS_N6_FS1000,
            SOS_N7_FS1000,
            SOS_N8_FS1000,
        ];
        for (i, r) in refs.iter().enumerate() {
            let order = i + 1;
            let sos = Butterworth::lowpass(order, 10.0, 1000.0).unwrap();
            assert_sections(&sos, r, &format!("order {order} fs 1000"));
        }
    }

    #[test]
    fn coefficients_match_scipy_at_200hz_and_near_nyquist() {
        let cases: [(usize, f64, &[[f64; 6]]); 4] = [
            (3, 200.0, SOS_N3_FS200),
            (5, 200.0, SOS_N5_FS200),
            (3, 21.0, SOS_N3_FS21),
            (5, 21.0, SOS_N5_FS21),
        ];
        for (order, fs, r) in cases {
            let sos = Butterworth::lowpass(order, 10.0, fs).unwrap();
            assert_sections(&sos, r, &format!("order {order} fs {fs}"));
            assert_eq!(sos.sample_rate_hz(), fs);
        }
    }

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

    // --- causal filter vs SciPy --------------------------------------------

    #[test]
    fn step_response_matches_scipy_sosfilt() {
        for (fs, reference, len) in [(1000.0, STEP_N3_FS1000, 200), (200.0, STEP_N3_FS200, 100)] {
            let mut filt = CausalFilter::new(&Butterworth::lowpass(3, 10.0, fs).unwrap());
            let y: Vec<f64> = (0..len).map(|_| filt.step(1.0)).collect();
            for &(i, want) in reference {
                assert_close(y[i], want, OUTPUT_ABS_TOL, &format!("step fs {fs} [{i}]"));
            }
        }
    }

    #[test]
    fn reset_to_steady_matches_scipy_sosfilt_zi() {
        let x = test_signal();
        let mut filt = CausalFilter::new(&Butterworth::lowpass(3, 10.0, 1000.0).unwrap());
        // Dirty the state first so the test also proves the reset overwrites it.
        for _ in 0..10 {
            filt.step(5.0);
        }
        filt.reset_to_steady(x[0]);
        let y: Vec<f64> = x.iter().map(|&v| filt.step(v)).collect();
        for &(i, want) in SOSFILT_ZI_N3 {
            assert_close(y[i], want, OUTPUT_ABS_TOL, &format!("zi-primed [{i}]"));
        }
    }

    #[test]
    fn reset_restarts_from_zero_state() {
        let mut filt = CausalFilter::new(&Butterworth::lowpass(3, 10.0, 1000.0).unwrap());
        for _ in 0..50 {
            filt.step(1.0);
        }
        filt.reset();
        assert_close(
            filt.step(1.0),
            STEP_N3_FS1000[0].1,
            1e-15,
            "first step after reset",
        );
    }

    // --- zero-phase vs SciPy -----------------------------------------------

    #[test]
    fn filtfilt_matches_scipy_sosfiltfilt() {
        let x = test_signal();
        let mut zp = ZeroPhase::new();
        let mut y = Vec::new();
        for (order, reference) in [(3, FILTFILT_N3), (4, FILTFILT_N4)] {
            let sos = Butterworth::lowpass(order, 10.0, 1000.0).unwrap();
            zp.filtfilt(&sos, &x, &mut y).unwrap();
            assert_eq!(y.len(), x.len());
            for &(i, want) in reference {
                assert_close(y[i], want, OUTPUT_ABS_TOL, &format!("order {order} [{i}]"));
            }
        }
    }

    #[test]
    fn filtfilt_at_minimum_length_matches_scipy() {
        let x = test_signal();
        let sos = Butterworth::lowpass(3, 10.0, 1000.0).unwrap();
        let mut y = Vec::new();
        filtfilt(&sos, &x[..13], &mut y).unwrap();
        assert_eq!(y.len(), 13);
        for (i, (&g, &w)) in y.iter().zip(&FILTFILT_N3_SHORT13).enumerate() {
            assert_close(g, w, OUTPUT_ABS_TOL, &format!("short [{i}]"));
        }
    }

    /// Two signals filtered as a pair come out bit for bit as each filtered
    /// alone, for each design and length, down to the shortest accepted.
    #[test]
    fn filtfilt_pair_is_filtfilt_per_lane_to_the_bit() {
        let x = test_signal();
        let other: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v * 3.7 - (i as f64).sqrt())
            .collect();
        let mut zp = ZeroPhase::new();
        let (mut a, mut b, mut pair) = (Vec::new(), Vec::new(), Vec::new());
        for (order, fs) in [
            (1, 1000.0),
            (3, 1000.0),
            (4, 1000.0),
            (5, 200.0),
            (8, 1000.0),
        ] {
            let sos = Butterworth::lowpass(order, 10.0, fs).unwrap();
            let shortest = sos.filtfilt_padlen() + 1;
            for n in [shortest, shortest + 1, 100, x.len()] {
                let input: Vec<(f64, f64)> = x[..n]
                    .iter()
                    .copied()
                    .zip(other[..n].iter().copied())
                    .collect();
                zp.filtfilt(&sos, &x[..n], &mut a).unwrap();
                zp.filtfilt(&sos, &other[..n], &mut b).unwrap();
                zp.filtfilt_pair(&sos, &input, |p| [p.0, p.1], &mut pair)
                    .unwrap();
                assert_eq!(pair.len(), n);
                for (i, p) in pair.iter().enumerate() {
                    assert_eq!(
                        p[0].to_bits(),
                        a[i].to_bits(),
                        "order {order} n {n} [{i}] lane 0"
                    );
                    assert_eq!(
                        p[1].to_bits(),
                        b[i].to_bits(),
                        "order {order} n {n} [{i}] lane 1"
                    );
                }
            }
            let short: Vec<(f64, f64)> = vec![(1.0, 2.0); shortest - 1];
            let mut untouched = vec![[42.0; 2]];
            assert_eq!(
                zp.filtfilt_pair(&sos, &short, |p| [p.0, p.1], &mut untouched),
                Err(FilterError::InputTooShort {
                    len: shortest - 1,
                    padlen: shortest - 1
                })
            );
            assert_eq!(untouched, [[42.0; 2]]);
        }
    }

    #[test]
    fn filtfilt_rejects_input_not_longer_than_padlen() {
        let x = test_signal();
        let sos = Butterworth::lowpass(3, 10.0, 1000.0).unwrap();
        let mut y = vec![42.0];
        let err = filtfilt(&sos, &x[..12], &mut y).unwrap_err();
        assert_eq!(
            err,
            FilterError::InputTooShort {
                len: 12,
                padlen: 12
            }
        );
        assert_eq!(y, [42.0], "out untouched on error");
        let msg = err.to_string();
        assert!(
            msg.contains("padlen = 12") && msg.contains("got 12"),
            "{msg}"
        );
        assert!(filtfilt(&sos, &[], &mut y).is_err());
    }

    #[test]
    fn zero_phase_reuses_buffers() {
        let x = test_signal();
        let sos = Butterworth::lowpass(3, 10.0, 1000.0).unwrap();
        let mut zp = ZeroPhase::with_capacity(x.len());
        let scratch_ptr = zp.scratch.as_ptr();
        let mut y = Vec::with_capacity(x.len());
        let out_ptr = y.as_ptr();
        zp.filtfilt(&sos, &x, &mut y).unwrap();
        let first = y.clone();
        zp.filtfilt(&sos, &x, &mut y).unwrap();
        assert_eq!(y, first, "state from the previous call must not leak");
        assert_eq!(y.as_ptr(), out_ptr, "out was reallocated");
        assert_eq!(zp.scratch.as_ptr(), scratch_ptr, "scratch was reallocated");

        let mut once = Vec::new();
        filtfilt(&sos, &x, &mut once).unwrap();
        assert_eq!(once, first);
    }

    // --- physics -------------------------------------------------------------

    #[test]
    fn minus_3db_at_cutoff_for_all_orders() {
        for order in MIN_ORDER..=MAX_ORDER {
            for fs in [200.0, 1000.0] {
                let g = Butterworth::lowpass(order, 10.0, fs).unwrap().gain_at(10.0);
                assert_close(
                    g,
                    std::f64::consts::FRAC_1_SQRT_2,
                    1e-12,
                    &format!("order {order} fs {fs}"),
                );
                assert_close(20.0 * g.log10(), -3.0103, 1e-4, "dB");
            }
        }
    }

    #[test]
    fn magnitude_matches_closed_form_butterworth() {
        for order in MIN_ORDER..=MAX_ORDER {
            for fs in [200.0, 1000.0] {
                let sos = Butterworth::lowpass(order, 10.0, fs).unwrap();
                for f in [0.5, 2.0, 5.0, 15.0, 40.0, 0.4 * fs] {
                    let want = analytic_gain(order, 10.0, fs, f);
                    let got = sos.gain_at(f);
                    assert_close(
                        got,
                        want,
                        1e-9 * want,
                        &format!("order {order} fs {fs} f {f}"),
                    );
                }
            }
        }
    }

    #[test]
    fn dc_gain_is_one() {
        for order in MIN_ORDER..=MAX_ORDER {
            let sos = Butterworth::lowpass(order, 10.0, 1000.0).unwrap();
            assert_close(sos.gain_at(0.0), 1.0, 1e-12, &format!("order {order}"));
            let mut filt = CausalFilter::new(&sos);
            let mut y = 0.0;
            for _ in 0..5000 {
                y = filt.step(1.0);
            }
            assert_close(y, 1.0, 1e-9, &format!("settled step, order {order}"));
        }
    }

    #[test]
    fn reset_to_steady_holds_constant_input() {
        for order in MIN_ORDER..=MAX_ORDER {
            let mut filt = CausalFilter::new(&Butterworth::lowpass(order, 10.0, 1000.0).unwrap());
            filt.reset_to_steady(0.937);
            for i in 0..1000 {
                assert_close(
                    filt.step(0.937),
                    0.937,
                    1e-12,
                    &format!("order {order} [{i}]"),
                );
            }
        }
    }

    #[test]
    fn filtfilt_has_zero_phase_where_causal_lags() {
        let fs = 1000.0;
        let sine: Vec<f64> = (0..1000)
            .map(|i| (2.0 * PI * 2.0 * i as f64 / fs).sin())
            .collect();
        let sos = Butterworth::lowpass(3, 10.0, fs).unwrap();
        let mut y = Vec::new();
        filtfilt(&sos, &sine, &mut y).unwrap();
        for i in 200..800 {
            assert_close(y[i], sine[i], 1e-3, &format!("filtfilt 2 Hz [{i}]"));
        }
        // Contrast: the causal pass delays 2 Hz by tens of ms, so the same
        // comparison fails clearly, proving the check above is not vacuous.
        let mut filt = CausalFilter::new(&sos);
        let causal: Vec<f64> = sine.iter().map(|&v| filt.step(v)).collect();
        let worst = (200..800)
            .map(|i| (causal[i] - sine[i]).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.1, "causal lag too small: {worst}");
    }

    #[test]
    fn forty_hz_is_attenuated_as_designed() {
        let fs = 1000.0;
        let tone: Vec<f64> = (0..1000)
            .map(|i| (2.0 * PI * 40.0 * i as f64 / fs).sin())
            .collect();
        let sos = Butterworth::lowpass(3, 10.0, fs).unwrap();
        let h = analytic_gain(3, 10.0, fs, 40.0);
        // ≈ -36.3 dB per pass for a 3rd-order 10 Hz design at 40 Hz.
        assert_close(20.0 * h.log10(), -36.25, 0.05, "single-pass dB");

        let mut filt = CausalFilter::new(&sos);
        let causal: Vec<f64> = tone.iter().map(|&v| filt.step(v)).collect();
        // 500..1000 is 20 whole periods, well after the start transient.
        let a = amplitude(&causal, 40.0, fs, 500..1000);
        assert_close(a / h, 1.0, 1e-2, "causal 40 Hz amplitude / |H|");

        let mut y = Vec::new();
        filtfilt(&sos, &tone, &mut y).unwrap();
        let a = amplitude(&y, 40.0, fs, 250..750);
        assert_close(a / (h * h), 1.0, 1e-2, "filtfilt 40 Hz amplitude / |H|^2");
    }

    // --- errors ------------------------------------------------------------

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
