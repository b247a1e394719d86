//! The causal filter: one sample in, one out, state carried across calls,
//! for the live display.

use crate::math::filter::Sos;
use crate::math::filter::cascade::{load_scaled, steady_state_into, step_sections};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::filter::scipy_reference::{
        OUTPUT_ABS_TOL, SOSFILT_ZI_N3, STEP_N3_FS200, STEP_N3_FS1000, assert_close, test_signal,
    };
    use crate::math::filter::{Butterworth, MAX_ORDER, MIN_ORDER};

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
}
