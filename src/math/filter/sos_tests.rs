//! `Sos` checked against SciPy: its gain, its padding, its validation.
//! A file of its own because the cases design a filter first, and the
//! design imports `Sos`.

use crate::math::filter::design::Butterworth;
use crate::math::filter::error::FilterError;
use crate::math::filter::limits::{MAX_ORDER, MIN_ORDER};
use crate::math::filter::scipy_reference::{GAIN_N3_FS1000, assert_close, assert_sections};
use crate::math::filter::sos::Sos;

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
