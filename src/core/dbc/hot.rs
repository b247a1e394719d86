//! The per-frame path over the table: a frame's slot by its id, whether it
//! carries a signal, its value, raw value or bits, and the encoding the
//! virtual rig sends. Nothing here can fail, allocate or touch a string.

use crate::core::dbc::bind::NO_MUX;
use crate::core::dbc::bind::SignalRef;
use crate::core::dbc::extract::Kind;
use crate::core::dbc::extract::{CompiledSignal, RawValue};
use crate::core::dbc::table::{DecodeTable, NO_SLOT};
use crate::core::frame::Frame;

impl DecodeTable {
    /// Hot path: the message slot for a received frame's id, if the DBC
    /// knows it.
    #[inline]
    pub fn slot(&self, id: u32, is_extended: bool) -> Option<u16> {
        if is_extended {
            let i = self
                .extended
                .binary_search_by_key(&id, |&(ext, _)| ext)
                .ok()?;
            Some(self.extended[i].1)
        } else {
            match self.standard.get(id as usize) {
                Some(&slot) if slot != NO_SLOT => Some(slot),
                _ => None,
            }
        }
    }

    /// Hot path: whether a frame carries the signal: always for a plain
    /// signal, when the switch reads its value for an `m<k>` one.
    #[inline]
    pub fn carries(&self, sig: SignalRef, data: &[u8; 8]) -> bool {
        if sig.mux == NO_MUX {
            return true;
        }
        let (switch, value) = self.mux_conditions[sig.mux as usize];
        self.extractors[switch as usize].bits(data) == value
    }

    /// Hot path: the physical value (`raw * factor + offset`).
    #[inline]
    pub fn decode(&self, sig: SignalRef, data: &[u8; 8]) -> f64 {
        let x = &self.extractors[sig.signal as usize];
        x.physical(x.bits(data))
    }

    /// The signal's own copy of what decoding it takes, for a per-frame
    /// loop that should not look anything up (see [`CompiledSignal`]).
    pub fn compiled(&self, sig: SignalRef) -> CompiledSignal {
        CompiledSignal {
            x: self.extractors[sig.signal as usize],
            switch: (sig.mux != NO_MUX).then(|| {
                let (switch, value) = self.mux_conditions[sig.mux as usize];
                (self.extractors[switch as usize], value)
            }),
        }
    }

    /// The raw value, sign-extended for signed signals.
    #[inline]
    pub fn decode_raw(&self, sig: SignalRef, data: &[u8; 8]) -> RawValue {
        let x = &self.extractors[sig.signal as usize];
        let bits = x.bits(data);
        match x.kind {
            Kind::Unsigned => RawValue::Unsigned(bits),
            Kind::Signed => RawValue::Signed(x.sign_extend(bits)),
            Kind::F32 | Kind::F64 => RawValue::Float(x.raw_as_f64(bits)),
        }
    }

    /// The signal's bits as on the wire, zero-extended. This is what rolling
    /// counters and status bit fields want: no sign, no scaling.
    #[inline]
    pub fn decode_bits(&self, sig: SignalRef, data: &[u8; 8]) -> u64 {
        self.extractors[sig.signal as usize].bits(data)
    }

    /// [`decode`](Self::decode) after checking that `frame` actually carries
    /// the signal: same id and id kind, a data frame, and at least the DLC
    /// the DBC declares. `None` otherwise.
    #[inline]
    pub fn decode_frame(&self, sig: SignalRef, frame: &Frame) -> Option<f64> {
        let hot = &self.hot[usize::from(sig.slot)];
        let carries = !frame.is_rtr
            && !frame.is_error
            && frame.id == hot.id
            && frame.is_extended == hot.is_extended
            && frame.dlc >= hot.dlc
            && self.carries(sig, &frame.data);
        carries.then(|| self.decode(sig, &frame.data))
    }

    /// A zeroed data frame of the signal's message (id, id kind and DLC set),
    /// for the virtual rig to fill with [`encode`](Self::encode).
    pub fn empty_frame(&self, sig: SignalRef, timestamp_ns: u64) -> Frame {
        let hot = &self.hot[usize::from(sig.slot)];
        Frame {
            timestamp_ns,
            id: hot.id,
            is_extended: hot.is_extended,
            dlc: hot.dlc,
            ..Frame::default()
        }
    }

    /// Writes `physical` into the signal's bits of `data`, leaving every
    /// other bit alone.
    ///
    /// Integer signals get the nearest raw value (halves away from zero),
    /// **saturated** to the signal's raw range — an out-of-range setpoint
    /// becomes the largest sendable one rather than wrapping to the opposite
    /// sign; NaN encodes as raw 0. Float signals store `(physical - offset) /
    /// factor` as f32/f64 without saturation (f32 overflow gives ±inf).
    pub fn encode(&self, sig: SignalRef, physical: f64, data: &mut [u8; 8]) {
        let x = &self.extractors[sig.signal as usize];
        x.put_bits(x.physical_to_bits(physical), data);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::dbc::Words;
    use crate::core::dbc::test_dbc::{header, probe_dbc, reference, signal_line};

    /// −12.3456 N·m is raw −123456 = 0xFFFE1DC0 (two's complement of
    /// 0x0001E240), little-endian C0 1D FE FF; Counter 200 = 0xC8 in byte 4;
    /// Status 2 (fault) in byte 5.
    const TORQUE_IN_FRAME: [u8; 8] = [0xC0, 0x1D, 0xFE, 0xFF, 0xC8, 0x02, 0x00, 0x00];

    #[test]
    fn torque_in_frame_decodes_exactly() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let counter = t.signal("TorqueIn", "Counter").unwrap();
        let status = t.signal("TorqueIn", "Status").unwrap();

        assert_eq!(t.decode(torque, &TORQUE_IN_FRAME), -12.3456);
        // Why the table divides by 10000 instead of multiplying by 0.0001:
        assert_ne!(-123456.0 * 0.0001, -12.3456);
        assert_eq!(
            t.decode_raw(torque, &TORQUE_IN_FRAME),
            RawValue::Signed(-123456)
        );
        assert_eq!(t.decode(counter, &TORQUE_IN_FRAME), 200.0);
        assert_eq!(t.decode_bits(counter, &TORQUE_IN_FRAME), 200);
        assert_eq!(t.decode(status, &TORQUE_IN_FRAME), 2.0);
        assert_eq!(
            t.decode_bits(status, &TORQUE_IN_FRAME) & 0b10,
            0b10,
            "fault bit"
        );
        assert_eq!(
            t.decode_bits(status, &TORQUE_IN_FRAME) & 0b01,
            0,
            "no overload"
        );
        assert_eq!(t.unit(torque), "N.m");
        assert_eq!(t.message_id(torque), 0x101);
        assert!(!t.is_extended(torque));
        assert_eq!(t.expected_dlc(torque), 8);
        assert_eq!(t.message_name(status), "TorqueIn");
        assert_eq!(t.signal_name(status), "Status");
    }

    #[test]
    fn torque_in_frame_encodes_to_the_hand_worked_bytes() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let mut frame = t.empty_frame(torque, 42);
        t.encode(torque, -12.3456, &mut frame.data);
        t.encode(
            t.signal("TorqueIn", "Counter").unwrap(),
            200.0,
            &mut frame.data,
        );
        t.encode(
            t.signal("TorqueIn", "Status").unwrap(),
            2.0,
            &mut frame.data,
        );
        assert_eq!(frame.data, TORQUE_IN_FRAME);
        assert_eq!((frame.id, frame.is_extended, frame.dlc), (0x101, false, 8));
        assert_eq!(frame.timestamp_ns, 42);
        assert_eq!(t.decode_frame(torque, &frame), Some(-12.3456));
    }

    /// 123.456 rpm is raw 123456 = 0x0001E240 → 40 E2 01 00; 90° is
    /// 90 / (360/65536) = 16384 = 0x4000 → 00 40; Counter 7; Status 0.
    #[test]
    fn speed_in_frame_decodes_exactly() {
        let t = reference();
        let data = [0x40, 0xE2, 0x01, 0x00, 0x00, 0x40, 0x07, 0x00];
        assert_eq!(
            t.decode(t.signal("SpeedIn", "Speed").unwrap(), &data),
            123.456
        );
        assert_eq!(t.decode(t.signal("SpeedIn", "Angle").unwrap(), &data), 90.0);
        assert_eq!(
            t.decode(t.signal("SpeedIn", "Counter").unwrap(), &data),
            7.0
        );
        assert_eq!(t.decode(t.signal("SpeedIn", "Status").unwrap(), &data), 0.0);
        let last_count = [0, 0, 0, 0, 0xFF, 0xFF, 0, 0];
        assert_eq!(
            t.decode(t.signal("SpeedOut", "Angle").unwrap(), &last_count),
            359.9945068359375
        );
    }

    /// 1500 rpm at 0.01 rpm/bit is 150000 = 0x000249F0 → F0 49 02 00;
    /// Enable is bit 0 of byte 4; Counter 3 in byte 6.
    #[test]
    fn drive_command_encodes_to_the_hand_worked_bytes() {
        let t = reference();
        let setpoint = t.signal("DriveCommand", "SpeedSetpoint").unwrap();
        let mut data = [0; 8];
        t.encode(setpoint, 1500.0, &mut data);
        t.encode(t.signal("DriveCommand", "Enable").unwrap(), 1.0, &mut data);
        t.encode(t.signal("DriveCommand", "Counter").unwrap(), 3.0, &mut data);
        assert_eq!(data, [0xF0, 0x49, 0x02, 0x00, 0x01, 0x00, 0x03, 0x00]);
        assert_eq!(t.message_id(setpoint), 0x201);
    }

    #[test]
    fn reference_rig_has_every_message_of_the_protocol_table() {
        let t = reference();
        for (message, signal, id) in [
            ("TorqueIn", "Torque", 0x101),
            ("TorqueOut", "Status", 0x102),
            ("SpeedIn", "Angle", 0x111),
            ("SpeedOut", "Counter", 0x112),
            ("DriveCommand", "Enable", 0x201),
            ("BrakeCommand", "TorqueSetpoint", 0x202),
            ("DriveStatus", "Fault", 0x181),
            ("BrakeStatus", "State", 0x182),
        ] {
            let sig = t.signal(message, signal).unwrap();
            assert_eq!(t.message_id(sig), id, "{message}");
            assert_eq!(t.expected_dlc(sig), 8, "{message}");
            assert_eq!(t.slot(id, false), Some(sig.slot()), "{message}");
        }
    }

    #[test]
    fn encode_rounds_and_saturates() {
        let t = reference();
        let counter = t.signal("TorqueIn", "Counter").unwrap();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let enable = t.signal("DriveCommand", "Enable").unwrap();
        let raw_after = |sig, x: f64| {
            let mut data = [0; 8];
            t.encode(sig, x, &mut data);
            t.decode_raw(sig, &data)
        };
        assert_eq!(raw_after(counter, 199.5), RawValue::Unsigned(200));
        assert_eq!(raw_after(counter, 300.0), RawValue::Unsigned(255));
        assert_eq!(raw_after(counter, -5.0), RawValue::Unsigned(0));
        assert_eq!(raw_after(counter, f64::NAN), RawValue::Unsigned(0));
        assert_eq!(raw_after(enable, 0.6), RawValue::Unsigned(1));
        assert_eq!(raw_after(enable, 7.0), RawValue::Unsigned(1));
        assert_eq!(
            raw_after(torque, 1e9),
            RawValue::Signed(i64::from(i32::MAX))
        );
        assert_eq!(
            raw_after(torque, -1e9),
            RawValue::Signed(i64::from(i32::MIN))
        );
        assert_eq!(
            raw_after(torque, f64::INFINITY),
            RawValue::Signed(i64::from(i32::MAX))
        );
        assert_eq!(raw_after(torque, -0.00004), RawValue::Signed(0));
        assert_eq!(raw_after(torque, -0.00005), RawValue::Signed(-1));

        let lines = [
            signal_line("S64", 0, 64, false, true, 1.0, 0.0),
            signal_line("U64", 7, 64, true, false, 1.0, 0.0),
        ];
        let wide = DecodeTable::from_dbc_str(&probe_dbc(8, &lines[..1], ""), "w.dbc").unwrap();
        let s64 = wide.signal("Probe", "S64").unwrap();
        let mut data = [0; 8];
        wide.encode(s64, 1e300, &mut data);
        assert_eq!(wide.decode_raw(s64, &data), RawValue::Signed(i64::MAX));
        wide.encode(s64, -1e300, &mut data);
        assert_eq!(wide.decode_raw(s64, &data), RawValue::Signed(i64::MIN));
        let wide = DecodeTable::from_dbc_str(&probe_dbc(8, &lines[1..], ""), "w.dbc").unwrap();
        let u64_sig = wide.signal("Probe", "U64").unwrap();
        wide.encode(u64_sig, 1e300, &mut data);
        assert_eq!(
            wide.decode_raw(u64_sig, &data),
            RawValue::Unsigned(u64::MAX)
        );

        let line = signal_line("S60", 0, 60, false, true, 1.0, 0.0);
        let t60 = DecodeTable::from_dbc_str(&probe_dbc(8, &[line], ""), "w.dbc").unwrap();
        let s60 = t60.signal("Probe", "S60").unwrap();
        let mut data = [0xFF; 8];
        t60.encode(s60, 1e30, &mut data);
        assert_eq!(t60.decode_raw(s60, &data), RawValue::Signed((1 << 59) - 1));
        assert_eq!(data[7] >> 4, 0xF, "bits above the signal untouched");
    }

    #[test]
    fn frame_lookup_and_frame_checks() {
        let t = reference();
        let torque = t.signal("TorqueIn", "Torque").unwrap();
        let torque_out = t.signal("TorqueOut", "Torque").unwrap();
        assert_eq!(t.slot(0x101, false), Some(torque.slot()));
        assert_eq!(t.slot(0x102, false), Some(torque_out.slot()));
        assert_ne!(torque.slot(), torque_out.slot());
        assert_eq!(t.slot(0x101, true), None);
        assert_eq!(t.slot(0x7FF, false), None);
        assert_eq!(t.slot(0x800, false), None);
        assert_eq!(t.slot(u32::MAX, false), None);

        let frame = Frame {
            id: 0x101,
            dlc: 8,
            data: TORQUE_IN_FRAME,
            ..Frame::default()
        };
        assert_eq!(t.decode_frame(torque, &frame), Some(-12.3456));
        assert_eq!(t.decode_frame(torque_out, &frame), None, "other id");
        let short = Frame { dlc: 6, ..frame };
        assert_eq!(t.decode_frame(torque, &short), None, "short frame");
        let rtr = Frame {
            is_rtr: true,
            ..frame
        };
        assert_eq!(t.decode_frame(torque, &rtr), None, "remote frame");
        let extended = Frame {
            is_extended: true,
            ..frame
        };
        assert_eq!(t.decode_frame(torque, &extended), None, "extended id");
    }

    #[test]
    fn extended_ids_are_looked_up_separately() {
        // 0x18FEF100 with bit 31 set, as DBC files write extended ids.
        let id = 0x18FE_F100u32;
        let text = format!(
            "{}BO_ {} Ext: 8 Node\n SG_ V : 0|8@1+ (1,0) [0|0] \"\" Node\n\n\
             BO_ 256 Std: 8 Node\n SG_ W : 0|8@1+ (1,0) [0|0] \"\" Node\n",
            header(),
            id | 1 << 31
        );
        let t = DecodeTable::from_dbc_str(&text, "ext.dbc").unwrap();
        let v = t.signal("Ext", "V").unwrap();
        let w = t.signal("Std", "W").unwrap();
        assert_eq!((t.message_id(v), t.is_extended(v)), (id, true));
        assert_eq!(t.slot(id, true), Some(v.slot()));
        assert_eq!(t.slot(id, false), None);
        assert_eq!(t.slot(0x100, true), None);
        assert_eq!(t.slot(0x100, false), Some(w.slot()));
    }

    fn mux_dbc() -> String {
        format!(
            "{}BO_ 257 TorqueIn: 8 Node\n\
             \x20SG_ Mux M : 0|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ X m1 : 8|16@1+ (1,0) [0|0] \"\" Node\n\
             \x20SG_ Plain : 56|8@1+ (1,0) [0|0] \"\" Node\n\n\
             BO_ 258 TorqueOut: 8 Node\n\
             \x20SG_ Torque : 0|32@1- (0.0001,0) [0|0] \"N.m\" Node\n",
            header()
        )
    }

    #[test]
    fn simple_multiplexing_decodes_switch_muxed_and_plain_signals() {
        let t = DecodeTable::from_dbc_str(&mux_dbc(), "mux.dbc").expect("the file itself loads");
        let x = t.signal("TorqueIn", "X").unwrap();
        let mux = t.signal("TorqueIn", "Mux").unwrap();
        let plain = t.signal("TorqueIn", "Plain").unwrap();
        assert!(x.is_multiplexed() && !mux.is_multiplexed() && !plain.is_multiplexed());
        let frame = |switch: u8| Frame {
            id: 0x101,
            dlc: 8,
            // X = 0x1234 little-endian at bit 8, Plain = 0x56 at byte 7.
            data: [switch, 0x34, 0x12, 0, 0, 0, 0, 0x56],
            ..Frame::default()
        };
        assert_eq!(t.decode_frame(x, &frame(1)), Some(f64::from(0x1234)));
        assert_eq!(
            t.decode_frame(x, &frame(2)),
            None,
            "mux value 2 does not carry X"
        );
        assert_eq!(t.decode_frame(mux, &frame(2)), Some(2.0));
        assert_eq!(t.decode_frame(plain, &frame(2)), Some(f64::from(0x56)));
        assert!(t.signal("TorqueOut", "Torque").is_ok());
        // The decoder's compiled copy follows the switch the same way.
        let cx = t.compiled(x);
        assert!(cx.carries(Words::of(&frame(1).data)));
        assert!(!cx.carries(Words::of(&frame(2).data)));
        assert_eq!(cx.decode(Words::of(&frame(1).data)), f64::from(0x1234));
        assert!(t.compiled(plain).carries(Words::of(&frame(2).data)));
    }

    /// Motorola signals worked bit by bit.
    ///
    /// `A : 7|16@0+` has its MSB at byte 0 bit 7, so 0x1234 is 12 34.
    /// `B : 13|12@0- (0.5,0)` starts at byte 1 bit 5: bits 5..0 of byte 1
    /// hold the top six bits, bits 7..2 of byte 2 the low six. −100 in 12-bit
    /// two's complement is 0xF9C = 111110 011100 → byte 1 = 0x3E,
    /// byte 2 = 0b0111_0000 = 0x70; physical −50.
    /// `C : 27|8@0+` straddles bytes 3 and 4: 0xA5 → low nibble of byte 3
    /// = 0xA, high nibble of byte 4 = 0x5.
    #[test]
    fn motorola_signals_decode_the_hand_worked_bytes() {
        let lines = [
            "SG_ A : 7|16@0+ (1,0) [0|0] \"\" Node".to_string(),
            "SG_ B : 13|12@0- (0.5,0) [0|0] \"\" Node".to_string(),
            "SG_ C : 27|8@0+ (1,0) [0|0] \"\" Node".to_string(),
        ];
        let t = DecodeTable::from_dbc_str(&probe_dbc(8, &lines, ""), "moto.dbc").unwrap();
        let a = t.signal("Probe", "A").unwrap();
        let b = t.signal("Probe", "B").unwrap();
        let c = t.signal("Probe", "C").unwrap();

        assert_eq!(
            t.decode(a, &[0x12, 0x34, 0, 0, 0, 0, 0, 0]),
            f64::from(0x1234)
        );
        let b_frame = [0x00, 0x3E, 0x70, 0, 0, 0, 0, 0];
        assert_eq!(t.decode_raw(b, &b_frame), RawValue::Signed(-100));
        assert_eq!(t.decode(b, &b_frame), -50.0);
        assert_eq!(
            t.decode(c, &[0, 0, 0, 0x0A, 0x50, 0, 0, 0]),
            f64::from(0xA5)
        );

        let mut data = [0; 8];
        t.encode(a, f64::from(0x1234), &mut data);
        t.encode(b, -50.0, &mut data);
        t.encode(c, f64::from(0xA5), &mut data);
        assert_eq!(data, [0x12, 0x34 | 0x3E, 0x70, 0x0A, 0x50, 0, 0, 0]);
    }

    /// 1.5f32 is 0x3FC00000; 1.0f64 is 0x3FF0000000000000.
    #[test]
    fn ieee_signals_decode_the_hand_worked_bytes() {
        let lines = [
            "SG_ Le : 0|32@1- (1,0) [0|0] \"\" Node".to_string(),
            "SG_ Be : 39|32@0- (1,0) [0|0] \"\" Node".to_string(),
        ];
        let valtypes = "SIG_VALTYPE_ 291 Le : 1;\nSIG_VALTYPE_ 291 Be : 1;\n";
        let t = DecodeTable::from_dbc_str(&probe_dbc(8, &lines, valtypes), "f.dbc").unwrap();
        let data = [0x00, 0x00, 0xC0, 0x3F, 0x3F, 0xC0, 0x00, 0x00];
        assert_eq!(t.decode(t.signal("Probe", "Le").unwrap(), &data), 1.5);
        assert_eq!(t.decode(t.signal("Probe", "Be").unwrap(), &data), 1.5);

        let line = "SG_ D : 7|64@0- (1,0) [0|0] \"\" Node".to_string();
        let t =
            DecodeTable::from_dbc_str(&probe_dbc(8, &[line], "SIG_VALTYPE_ 291 D : 2;\n"), "d.dbc")
                .unwrap();
        let d = t.signal("Probe", "D").unwrap();
        assert_eq!(t.decode(d, &[0x3F, 0xF0, 0, 0, 0, 0, 0, 0]), 1.0);
    }
}
