//! Zero-phase (forward-backward) filtering as SciPy's `sosfiltfilt`, with
//! its odd-extension padding, for a run's series; `filtfilt_pair` runs two
//! signals' recurrences side by side, each lane exactly as `filtfilt`.

use crate::math::filter::cascade::{
    load_scaled, load_scaled_pair, steady_state_into, step_sections, step_sections_pair,
};
// Only the docs name it.
#[cfg(doc)]
use crate::math::filter::Butterworth;
use crate::math::filter::{FilterError, MAX_ORDER, Sos};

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    use crate::math::filter::scipy_reference::{
        FILTFILT_N3, FILTFILT_N3_SHORT13, FILTFILT_N4, OUTPUT_ABS_TOL, amplitude, analytic_gain,
        assert_close, test_signal,
    };
    use crate::math::filter::{Butterworth, CausalFilter};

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
}
