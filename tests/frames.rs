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
