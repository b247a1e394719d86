//! One signal's recipe for the hot path: a shift and a mask in the frame's
//! little- or big-endian word, the raw kind, and a scaling that gives back
//! the decimal the sensor encoded; `CompiledSignal` is a signal's own copy
//! of it for a decoder's per-frame loop.

/// A signal's raw value as carried on the bus, before factor and offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RawValue {
    /// An unsigned integer signal.
    Unsigned(u64),
    /// A signed (two's complement) integer signal, sign-extended.
    Signed(i64),
    /// An IEEE float (`SIG_VALTYPE_` 1) or double (2) signal.
    Float(f64),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Unsigned,
    Signed,
    F32,
    F64,
}

/// How raw values become physical ones.
///
/// DBC factors are nearly always decimal fractions (0.01, 0.0001) that f64
/// cannot represent, so `raw * 0.0001` is often one ulp off the decimal the
/// sensor meant (−123456 × 0.0001 ≠ −12.3456 in f64). Dividing by the exact
/// integer 10000 is correctly rounded and gives back the literal the sensor
/// encoded, which keeps thresholds, tests and reports free of 1e-15 noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Scale {
    Mul(f64),
    Div(f64),
}

impl Scale {
    pub(super) fn new(factor: f64) -> Scale {
        let divisor = (1.0 / factor).round();
        // The check `1 / divisor == factor` means the file's factor is the
        // f64 nearest to 1/divisor, i.e. the author meant exactly 1/divisor.
        if divisor.is_finite()
            && divisor != 0.0
            && divisor.abs() <= 9_007_199_254_740_992.0
            && 1.0 / divisor == factor
        {
            Scale::Div(divisor)
        } else {
            Scale::Mul(factor)
        }
    }

    #[inline]
    fn to_physical(self, raw: f64) -> f64 {
        match self {
            Scale::Mul(f) => raw * f,
            Scale::Div(d) => raw / d,
        }
    }

    #[inline]
    fn to_raw(self, scaled: f64) -> f64 {
        match self {
            Scale::Mul(f) => scaled / f,
            Scale::Div(d) => scaled * d,
        }
    }
}

/// The per-signal recipe of the hot path. Both byte orders reduce to a
/// shift and a mask: Intel signals are contiguous in the little-endian view
/// of the 8 data bytes, Motorola signals are contiguous in the big-endian
/// view, so the Motorola start bit (MSB, DBC numbering) is converted once to
/// the position of the LSB in that view.
#[derive(Clone, Copy, Debug)]
pub(super) struct Extractor {
    pub(super) big_endian: bool,
    pub(super) shift: u8,
    pub(super) size: u8,
    pub(super) mask: u64,
    pub(super) kind: Kind,
    pub(super) scale: Scale,
    pub(super) offset: f64,
}

impl Extractor {
    #[inline]
    fn word(&self, data: &[u8; 8]) -> u64 {
        if self.big_endian {
            u64::from_be_bytes(*data)
        } else {
            u64::from_le_bytes(*data)
        }
    }

    #[inline]
    pub(super) fn bits(&self, data: &[u8; 8]) -> u64 {
        self.bits_of(Words::of(data))
    }

    /// [`bits`](Self::bits) from the frame's two words, loaded once per
    /// frame for all its signals.
    #[inline]
    fn bits_of(&self, w: Words) -> u64 {
        (if self.big_endian { w.be } else { w.le } >> self.shift) & self.mask
    }

    /// The one formula from bits to the physical value, for every decode path.
    #[inline]
    pub(super) fn physical(&self, bits: u64) -> f64 {
        self.scale.to_physical(self.raw_as_f64(bits)) + self.offset
    }

    #[inline]
    pub(super) fn sign_extend(&self, bits: u64) -> i64 {
        let unused = 64 - u32::from(self.size);
        ((bits << unused) as i64) >> unused
    }

    #[inline]
    pub(super) fn raw_as_f64(&self, bits: u64) -> f64 {
        // Tests in the order of how common the kinds are, rather than a
        // `match` the compiler turns into a jump table: an indirect jump per
        // signal was one of the per-frame costs in the profile.
        if self.kind == Kind::Signed {
            self.sign_extend(bits) as f64
        } else if self.kind == Kind::Unsigned {
            bits as f64
        } else if self.kind == Kind::F32 {
            f64::from(f32::from_bits(bits as u32))
        } else {
            f64::from_bits(bits)
        }
    }

    pub(super) fn physical_to_bits(&self, physical: f64) -> u64 {
        let raw = self.scale.to_raw(physical - self.offset);
        match self.kind {
            // `as` from f64 saturates and maps NaN to 0; the clamp then
            // narrows from the 64-bit range to the signal's own range. The
            // clamp is done on integers because 2^63 - 1 and friends are not
            // representable as f64.
            Kind::Unsigned => (raw.round() as u64).min(self.mask),
            Kind::Signed => {
                let max = (self.mask >> 1) as i64;
                ((raw.round() as i64).clamp(-max - 1, max) as u64) & self.mask
            }
            Kind::F32 => u64::from((raw as f32).to_bits()),
            Kind::F64 => raw.to_bits(),
        }
    }

    pub(super) fn put_bits(&self, bits: u64, data: &mut [u8; 8]) {
        let field = self.mask << self.shift;
        let word = (self.word(data) & !field) | ((bits << self.shift) & field);
        *data = if self.big_endian {
            word.to_be_bytes()
        } else {
            word.to_le_bytes()
        };
    }
}

/// A frame's 8 data bytes as the two 64-bit words its signals are
/// contiguous in: Intel signals in the little-endian one, Motorola signals
/// in the big-endian one.
#[derive(Clone, Copy, Debug)]
pub struct Words {
    le: u64,
    be: u64,
}

impl Words {
    /// Both views of a frame's data, loaded once.
    #[inline]
    pub fn of(data: &[u8; 8]) -> Words {
        let le = u64::from_le_bytes(*data);
        Words {
            le,
            be: le.swap_bytes(),
        }
    }
}

/// One bound signal compiled into a copy of its own: the decoder's
/// per-frame loop reads it without a table lookup or bounds check, from
/// [`Words`] loaded once per frame. The arithmetic is the table's
/// ([`DecodeTable::decode`], [`DecodeTable::decode_bits`],
/// [`DecodeTable::carries`]): the same extractor does both.
///
/// [`DecodeTable::decode`]: super::DecodeTable::decode
/// [`DecodeTable::decode_bits`]: super::DecodeTable::decode_bits
/// [`DecodeTable::carries`]: super::DecodeTable::carries
#[derive(Clone, Copy, Debug)]
pub struct CompiledSignal {
    pub(super) x: Extractor,
    /// For an `m<k>` signal: the switch and k.
    pub(super) switch: Option<(Extractor, u64)>,
}

impl CompiledSignal {
    /// Whether the frame carries the signal (always, unless multiplexed).
    #[inline]
    pub fn carries(&self, w: Words) -> bool {
        match &self.switch {
            None => true,
            Some((switch, value)) => switch.bits_of(w) == *value,
        }
    }

    /// The physical value, as
    /// [`DecodeTable::decode`](super::DecodeTable::decode).
    #[inline]
    pub fn decode(&self, w: Words) -> f64 {
        self.x.physical(self.x.bits_of(w))
    }

    /// The bits as on the wire, as
    /// [`DecodeTable::decode_bits`](super::DecodeTable::decode_bits).
    #[inline]
    pub fn bits(&self, w: Words) -> u64 {
        self.x.bits_of(w)
    }
}
