//! The table checked against an independent model of the DBC layout.
//!
//! These helpers follow the DBC bit numbering one bit at a time, the way
//! the format is specified, and share nothing with the decoder's
//! byte-order views and shifts. If both agree on random layouts, the
//! shift/mask arithmetic is right.

use proptest::prelude::*;

use crate::core::dbc::test_dbc::{probe_dbc, signal_line};
use crate::core::dbc::{DbcLoadError, DecodeTable, RawValue, Words};

/// The DBC bit numbers a signal occupies, LSB first.
fn spec_positions(start: u64, size: u64, motorola: bool) -> Vec<u64> {
    if !motorola {
        return (start..start + size).collect();
    }
    let mut msb_first = Vec::new();
    let mut pos = start;
    for _ in 0..size {
        msb_first.push(pos);
        // Down within the byte; from bit 0 on to bit 7 of the next byte.
        pos = if pos.is_multiple_of(8) {
            pos + 15
        } else {
            pos - 1
        };
    }
    msb_first.reverse();
    msb_first
}

/// How many bits a signal starting at `start` can have in 8 bytes.
fn capacity(start: u64, motorola: bool) -> u64 {
    let mut n = 0;
    while spec_positions(start, n + 1, motorola)
        .iter()
        .all(|&p| p < 64)
        && n < 64
    {
        n += 1;
    }
    n
}

fn get_bit(data: &[u8; 8], pos: u64) -> u64 {
    u64::from(data[(pos / 8) as usize] >> (pos % 8)) & 1
}

fn set_bit(data: &mut [u8; 8], pos: u64, value: u64) {
    let byte = &mut data[(pos / 8) as usize];
    if value & 1 == 1 {
        *byte |= 1 << (pos % 8);
    } else {
        *byte &= !(1 << (pos % 8));
    }
}

fn spec_encode(data: &mut [u8; 8], positions: &[u64], raw: u64) {
    for (i, &pos) in positions.iter().enumerate() {
        set_bit(data, pos, raw >> i);
    }
}

fn spec_decode(data: &[u8; 8], positions: &[u64]) -> u64 {
    positions
        .iter()
        .enumerate()
        .map(|(i, &pos)| get_bit(data, pos) << i)
        .sum()
}

/// Two's complement by arithmetic rather than by shifting.
fn spec_signed(bits: u64, size: u64) -> i64 {
    if (bits >> (size - 1)) & 1 == 1 {
        (i128::from(bits) - (1i128 << size)) as i64
    } else {
        bits as i64
    }
}

fn mask(size: u64) -> u64 {
    if size == 64 {
        u64::MAX
    } else {
        (1 << size) - 1
    }
}

#[derive(Clone, Debug)]
struct Layout {
    start: u64,
    size: u64,
    motorola: bool,
    signed: bool,
}

fn layout() -> impl Strategy<Value = Layout> {
    let any_fit =
        (0u64..64, any::<bool>(), any::<bool>()).prop_flat_map(|(start, motorola, signed)| {
            (1..=capacity(start, motorola)).prop_map(move |size| Layout {
                start,
                size,
                motorola,
                signed,
            })
        });
    // Full-width signals have exactly one start bit per byte order, so
    // uniform sampling would almost never try them.
    let full = (any::<bool>(), any::<bool>()).prop_map(|(motorola, signed)| Layout {
        start: if motorola { 7 } else { 0 },
        size: 64,
        motorola,
        signed,
    });
    prop_oneof![6 => any_fit, 1 => full]
}

fn factor() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(1.0),
        Just(0.1),
        Just(0.01),
        Just(0.001),
        Just(0.0001),
        Just(0.0054931640625),
        Just(-0.5),
        1e-6f64..1e3,
        -1e3f64..-1e-6,
    ]
}

fn offset() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), -1e4f64..1e4]
}

fn raw_bits() -> impl Strategy<Value = u64> {
    prop_oneof![
        any::<u64>(),
        (-1000i64..1000).prop_map(|v| v as u64),
        Just(0u64),
        Just(u64::MAX),
        // The sign bit alone (most negative value) for every size.
        (1u64..=64).prop_map(|s| 1u64 << (s - 1)),
    ]
}

fn bit_differs_outside(a: &[u8; 8], b: &[u8; 8], positions: &[u64]) -> Option<u64> {
    (0..64).find(|p| !positions.contains(p) && get_bit(a, *p) != get_bit(b, *p))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Independent encoder → decoder gives back the raw value and the
    /// physical value, whatever the other bits hold; the public encoder
    /// writes only the signal's bits and inverts the decoder.
    #[test]
    fn integer_signals_decode_what_the_spec_encodes(
        l in layout(),
        factor in factor(),
        offset in offset(),
        raw in raw_bits(),
        fill in any::<[u8; 8]>(),
        background in any::<[u8; 8]>(),
    ) {
        let line = signal_line("S", l.start, l.size, l.motorola, l.signed, factor, offset);
        let text = probe_dbc(8, &[line], "");
        let table = DecodeTable::from_dbc_str(&text, "prop.dbc").unwrap();
        let sig = table.signal("Probe", "S").unwrap();
        let positions = spec_positions(l.start, l.size, l.motorola);
        let bits = raw & mask(l.size);

        let mut data = fill;
        spec_encode(&mut data, &positions, bits);
        let mut inverted = fill.map(|b| !b);
        spec_encode(&mut inverted, &positions, bits);

        prop_assert_eq!(table.decode_bits(sig, &data), bits);
        prop_assert_eq!(table.decode_bits(sig, &inverted), bits);
        let expected_raw = if l.signed {
            RawValue::Signed(spec_signed(bits, l.size))
        } else {
            RawValue::Unsigned(bits)
        };
        prop_assert_eq!(table.decode_raw(sig, &data), expected_raw);
        prop_assert_eq!(table.decode_raw(sig, &inverted), expected_raw);

        let raw_f = match expected_raw {
            RawValue::Signed(v) => v as f64,
            RawValue::Unsigned(v) => v as f64,
            RawValue::Float(_) => unreachable!(),
        };
        let expected = raw_f * factor + offset;
        let physical = table.decode(sig, &data);
        // The decoder's compiled copy reads the same bits into the same value.
        let compiled = table.compiled(sig);
        for d in [&data, &inverted] {
            prop_assert_eq!(compiled.bits(Words::of(d)), bits);
            prop_assert_eq!(compiled.decode(Words::of(d)).to_bits(), table.decode(sig, d).to_bits());
            prop_assert!(compiled.carries(Words::of(d)));
        }
        let tolerance = 4.0 * f64::EPSILON * ((raw_f * factor).abs() + offset.abs());
        prop_assert!(
            (physical - expected).abs() <= tolerance,
            "decoded {physical}, expected {expected}"
        );
        prop_assert_eq!(table.decode(sig, &inverted).to_bits(), physical.to_bits());

        let mut out = background;
        table.encode(sig, physical, &mut out);
        prop_assert_eq!(bit_differs_outside(&out, &background, &positions), None);
        // Where f64 carries the raw value exactly, encode(decode(x)) == x.
        let exact = raw_f.abs() <= 2f64.powi(40) && (offset / factor).abs() <= 2f64.powi(40);
        if exact {
            prop_assert_eq!(spec_decode(&out, &positions), bits);
            prop_assert_eq!(table.decode(sig, &out).to_bits(), physical.to_bits());
        }
    }

    /// IEEE float and double signals, both byte orders, every start bit
    /// that fits.
    #[test]
    fn float_signals_decode_what_the_spec_encodes(
        (double, motorola, start) in (any::<bool>(), any::<bool>()).prop_flat_map(|(double, motorola)| {
            let size = if double { 64 } else { 32 };
            let starts: Vec<u64> = (0..64).filter(|&s| capacity(s, motorola) >= size).collect();
            (Just(double), Just(motorola), proptest::sample::select(starts))
        }),
        raw in any::<u64>(),
        fill in any::<[u8; 8]>(),
    ) {
        let size = if double { 64 } else { 32 };
        let bits = raw & mask(size);
        let value = if double {
            f64::from_bits(bits)
        } else {
            f64::from(f32::from_bits(bits as u32))
        };
        prop_assume!(!value.is_nan());
        let line = signal_line("F", start, size, motorola, true, 1.0, 0.0);
        let valtype = format!("SIG_VALTYPE_ 291 F : {};\n", if double { 2 } else { 1 });
        let table = DecodeTable::from_dbc_str(&probe_dbc(8, &[line], &valtype), "f.dbc").unwrap();
        let sig = table.signal("Probe", "F").unwrap();
        let positions = spec_positions(start, size, motorola);

        let mut data = fill;
        spec_encode(&mut data, &positions, bits);
        prop_assert_eq!(table.decode(sig, &data).to_bits(), value.to_bits());
        prop_assert_eq!(table.compiled(sig).decode(Words::of(&data)).to_bits(), value.to_bits());
        prop_assert_eq!(table.decode_raw(sig, &data), RawValue::Float(value));

        let mut out = fill.map(|b| !b);
        table.encode(sig, value, &mut out);
        prop_assert_eq!(spec_decode(&out, &positions), bits);
        prop_assert_eq!(bit_differs_outside(&out, &fill.map(|b| !b), &positions), None);
    }

    /// A signal is accepted exactly when every one of its bits lies in
    /// the message's declared bytes, and then decodes from there.
    #[test]
    fn signals_are_accepted_iff_they_fit_the_message(
        start in 0u64..80,
        size in 1u64..=72,
        motorola in any::<bool>(),
        dlc in 0u64..=8,
        raw in any::<u64>(),
        fill in any::<[u8; 8]>(),
    ) {
        let line = signal_line("S", start, size, motorola, false, 1.0, 0.0);
        let table = DecodeTable::from_dbc_str(&probe_dbc(dlc, &[line], ""), "fit.dbc").unwrap();
        let positions = spec_positions(start, size, motorola);
        let fits = size <= 64 && positions.iter().all(|&p| p < 8 * dlc);
        match table.signal("Probe", "S") {
            Ok(sig) => {
                prop_assert!(fits, "accepted a signal outside the message");
                prop_assert_eq!(u64::from(table.expected_dlc(sig)), dlc);
                let bits = raw & mask(size);
                let mut data = fill;
                spec_encode(&mut data, &positions, bits);
                prop_assert_eq!(table.decode_bits(sig, &data), bits);
            }
            Err(DbcLoadError::SignalUnusable { .. }) => prop_assert!(!fits, "refused a signal that fits"),
            Err(other) => prop_assert!(false, "unexpected error {other}"),
        }
    }
}
