//! Butterworth low-pass design as SciPy's `butter(..., output='sos')`: the
//! analog prototype, the bilinear transform, and ports of SciPy's `zpk2sos`
//! pairing and `_cplxreal`, so each section matches SciPy's, not only their
//! product.

use std::f64::consts::PI;

use crate::math::filter::complex::Complex;
use crate::math::filter::error::FilterError;
use crate::math::filter::limits::{MAX_ORDER, MIN_ORDER};
use crate::math::filter::sos::{Sos, check_sample_rate};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::filter::scipy_reference::{
        SOS_N1_FS1000, SOS_N2_FS1000, SOS_N3_FS21, SOS_N3_FS200, SOS_N3_FS1000, SOS_N4_FS1000,
        SOS_N5_FS21, SOS_N5_FS200, SOS_N5_FS1000, SOS_N6_FS1000, SOS_N7_FS1000, SOS_N8_FS1000,
        analytic_gain, assert_close, assert_sections,
    };
    use std::error::Error;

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
