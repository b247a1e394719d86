//! Frames that do not fit the DBC are counted per ID and kind, and never
//! decoded into garbage.

mod support;

use chainrig::core::frame::{Direction, Frame};
use chainrig::core::pipeline::SegmentMode;
use chainrig::core::session::Session;

fn frame(t_ns: u64, id: u32, dlc: u8, data: [u8; 8]) -> Frame {
    Frame {
        timestamp_ns: t_ns,
        id,
        is_extended: false,
        is_rtr: false,
        is_error: false,
        dlc,
        data,
    }
}

#[test]
fn odd_frames_are_counted_by_kind_and_id() {
    let loaded = support::rig::reference();
    let mut s = Session::new(&loaded, SegmentMode::Auto, false).unwrap();
    let torque = |counter: u8| [0x10, 0x27, 0, 0, counter, 0, 0, 0]; // 1.0000 N·m
    let mut t = 1_000_000_000u64;
    let feed = |s: &mut Session, f: Frame| {
        s.handle_frame(Direction::Rx, &f);
    };
    feed(&mut s, frame(t, 0x101, 8, torque(1)));
    t += 1_000_000;
    feed(&mut s, frame(t, 0x101, 6, torque(2))); // wrong DLC
    feed(&mut s, frame(t, 0x555, 8, [0; 8])); // not in the DBC
    feed(
        &mut s,
        Frame {
            is_rtr: true,
            ..frame(t, 0x101, 0, [0; 8])
        },
    );
    feed(
        &mut s,
        Frame {
            is_error: true,
            ..frame(t, 0x004, 8, [0; 8])
        },
    );
    feed(
        &mut s,
        Frame {
            is_extended: true,
            ..frame(t, 0x101, 8, torque(3))
        },
    ); // extended where standard is expected
    feed(&mut s, frame(t, 0x101, 8, torque(2)));
    feed(&mut s, frame(t, 0x101, 8, torque(2))); // counter repeated
    feed(&mut s, frame(t - 500_000, 0x101, 8, torque(3))); // earlier than the one before
    feed(&mut s, frame(t, 0x101, 8, torque(7))); // 4, 5, 6 lost
    feed(&mut s, frame(t, 0x201, 8, [0; 8])); // our own command, no role
    let r = s.finish();
    let f = &r.summary.frames;
    assert_eq!(f.frames, 11);
    assert_eq!(f.error_frames, 1);
    assert_eq!(f.remote_frames, 1);
    assert_eq!(f.unbound, 1);
    assert_eq!(f.unknown_ids.get("0x555"), Some(&1));
    assert_eq!(
        f.unknown_ids.get("0x00000101x"),
        Some(&1),
        "{:?}",
        f.unknown_ids
    );
    let id = &f.by_id["0x101"];
    assert_eq!(
        id.frames, 6,
        "standard data frames of 0x101, the odd ones included"
    );
    assert_eq!(id.wrong_dlc, 1);
    assert_eq!(id.duplicated, 1);
    assert_eq!(id.out_of_order, 1);
    assert_eq!(id.lost, 3);
    // Nothing of it became a run, and nothing panicked.
    assert!(r.runs.is_empty());
}

/// A role in a message with an extended (29-bit) id decodes through the
/// extended lookup, while the same number as a standard id stays unknown:
/// the decoder looks standard ids up in a table of its own, and must not
/// confuse the two.
#[test]
fn a_role_in_an_extended_id_message_decodes_and_its_standard_twin_is_unknown() {
    use chainrig::core::dbc::DecodeTable;
    use chainrig::core::samples::Decoder;
    let mut loaded = support::rig::reference();
    // SpeedIn (0x111) becomes extended: a DBC writes that as id | 2^31.
    loaded.dbc_text = loaded.dbc_text.replace(" 273 ", " 2147483921 ");
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, "extended.dbc").unwrap();
    let mut d = Decoder::new(table, &loaded.config, "rig.toml").unwrap();
    let counter = 5u8;
    // torque: raw 10000 = 1 N·m at bit 0, counter in byte 4.
    let torque = [0x10, 0x27, 0, 0, counter, 0, 0, 0];
    // speed: raw 60000 = 60 rpm at bit 0, angle raw 16384 = 90° at bit 32, counter in byte 6.
    let speed = |raw: i32| {
        let mut b = [0u8; 8];
        b[..4].copy_from_slice(&raw.to_le_bytes());
        b[4..6].copy_from_slice(&16384u16.to_le_bytes());
        b[6] = counter;
        b
    };
    let t = 2_000_000_000;
    assert_eq!(d.on_frame(&frame(t, 0x101, 8, torque)), None);
    assert_eq!(d.on_frame(&frame(t, 0x102, 8, torque)), None);
    // The standard 0x111 is no longer in the DBC: counted, not decoded.
    assert_eq!(d.on_frame(&frame(t, 0x111, 8, speed(99_000))), None);
    assert_eq!(d.on_frame(&frame(t, 0x112, 8, speed(-30_000))), None);
    let s = d
        .on_frame(&Frame {
            is_extended: true,
            ..frame(t + 1, 0x111, 8, speed(60_000))
        })
        .expect("the extended SpeedIn completes the cycle");
    assert_eq!(s.t_ns, t + 1);
    assert_eq!(s.speed_in_rpm, 60.0);
    assert_eq!(s.angle_in_deg, 90.0);
    assert_eq!(s.speed_out_rpm, -30.0);
    assert_eq!(s.torque_in_nm, 1.0);
    assert_eq!(s.torque_out_nm, 1.0);
    let stats = d.stats();
    assert_eq!(stats.unknown_ids.get(&0x111), Some(&1));
    assert_eq!(stats.by_id[&0x111].frames, 1, "{:?}", stats.by_id);
}

/// The rig's four transducer frames at `t_ns`: both torques, both speeds
/// (as the reference DBC lays them out), with the cycle counter `k`.
fn cycle(s: &mut Session, t_ns: u64, k: u32, rpm: f64, torque_nm: f64) {
    let c = (k % 256) as u8;
    let torque = |nm: f64| {
        let raw = ((nm * 10_000.0).round() as i32).to_le_bytes();
        [raw[0], raw[1], raw[2], raw[3], c, 0, 0, 0]
    };
    let angle = ((f64::from(k) * rpm / 60.0 / 1000.0).fract() * 65536.0) as u16;
    let speed = {
        let raw = ((rpm * 1000.0).round() as i32).to_le_bytes();
        let a = angle.to_le_bytes();
        [raw[0], raw[1], raw[2], raw[3], a[0], a[1], c, 0]
    };
    for (j, (id, data)) in [
        (0x101, torque(torque_nm)),
        (0x102, torque(0.95 * torque_nm)),
        (0x111, speed),
        (0x112, speed),
    ]
    .into_iter()
    .enumerate()
    {
        s.handle_frame(Direction::Rx, &frame(t_ns + j as u64 * 5_000, id, 8, data));
    }
}

#[test]
fn silence_before_a_run_is_not_the_runs_but_silence_inside_it_is() {
    use chainrig::core::events::{Condition, RigEvent};
    let loaded = support::rig::reference();
    let mut s = Session::new(&loaded, SegmentMode::Events, false).unwrap();
    let ms = 1_000_000u64;
    let t0 = 1_700_000_000_000 * ms;
    let condition = Condition {
        index: 0,
        speed_rpm: 120.0,
        torque_nm: 4.75, // the brake's: the output shaft's
        offset_deg: None,
    };
    let mut k = 0;
    let mut run = |s: &mut Session, from_ms: u64, to_ms: u64, rpm: f64| {
        for t in from_ms..to_ms {
            cycle(s, t0 + t * ms, k, rpm, if rpm > 0.0 { 5.0 } else { 0.0 });
            k += 1;
        }
    };
    // Standstill, then 5 s of silence; the run opens 1 ms before its
    // first frame.
    run(&mut s, 0, 1_000, 0.0);
    let start = |repeat| RigEvent::RunStart { condition, repeat };
    let end = |repeat| RigEvent::RunEnd { condition, repeat };
    s.handle_event(t0 + 5_999 * ms, &start(0));
    run(&mut s, 6_000, 9_000, 120.0);
    s.handle_event(t0 + 9_000 * ms, &end(0));
    // A second run with 200 ms of silence inside it (the limit is 50 ms).
    s.handle_event(t0 + 9_001 * ms, &start(1));
    run(&mut s, 9_001, 10_500, 120.0);
    run(&mut s, 10_700, 12_000, 120.0);
    s.handle_event(t0 + 12_000 * ms, &end(1));
    // A third that opens 200 ms before its first frame: silent from its
    // start, which is the run's own silence.
    s.handle_event(t0 + 12_001 * ms, &start(2));
    run(&mut s, 12_201, 15_000, 120.0);
    s.handle_event(t0 + 15_000 * ms, &end(2));
    let r = s.finish();
    let stale: Vec<bool> = r
        .runs
        .iter()
        .map(|r| r.flags.iter().any(|f| f.as_str() == "stale"))
        .collect();
    assert_eq!(
        stale,
        [false, true, true],
        "{:?}",
        r.runs.iter().map(|r| &r.flags).collect::<Vec<_>>()
    );
    assert!(r.runs[0].valid, "{:?}", r.runs[0].flags);
}
