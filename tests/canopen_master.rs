//! The sans-IO CANopen master and its parts against hand-built frames
//! (CiA 301's byte layouts written out by hand), the send-on-change
//! decoding, the EDS-to-DBC tool against the committed DBC, and the
//! config's CANopen errors.

mod support;

use chainrig::config::eds::Eds;
use chainrig::config::{CanopenNode, CanopenSection, LoadedConfig, RigConfig};
use chainrig::core::canopen::emcy::Emergency;
use chainrig::core::canopen::sdo::{SdoClient, SdoOutcome, abort_text};
use chainrig::core::canopen::{Master, MasterEvent};
use chainrig::core::dbc::DecodeTable;
use chainrig::core::events::AbortCause;
use chainrig::core::frame::Frame;
use chainrig::core::samples::{Decoder, FAULT, STALE};
use chainrig::testing::canopen_config_path;

const T0: u64 = 1_767_225_600_000_000_000;
const MS: u64 = 1_000_000;

fn f(id: u32, bytes: &[u8], t: u64) -> Frame {
    let mut data = [0u8; 8];
    data[..bytes.len()].copy_from_slice(bytes);
    Frame {
        timestamp_ns: t,
        id,
        dlc: bytes.len() as u8,
        data,
        ..Frame::default()
    }
}

fn sdo(id: u32, bytes: [u8; 8], t: u64) -> Frame {
    f(id, &bytes, t)
}

#[test]
fn a_segmented_download_and_upload_go_as_cia_301_lays_them_out() {
    let mut c = SdoClient::new(5, 500 * MS);
    // 10 bytes to 0x2000:00: initiate with the size, then 7 + 3 bytes.
    let r = c.download(0x2000, 0, b"chainrig-1", T0);
    assert_eq!(
        (r.id, r.data),
        (0x605, [0x21, 0x00, 0x20, 0x00, 10, 0, 0, 0])
    );
    let (next, done) = c.handle_frame(&sdo(0x585, [0x60, 0x00, 0x20, 0x00, 0, 0, 0, 0], T0 + MS));
    assert_eq!(done, None);
    assert_eq!(
        next.unwrap().data,
        [0x00, b'c', b'h', b'a', b'i', b'n', b'r', b'i']
    );
    let (next, done) = c.handle_frame(&sdo(0x585, [0x20, 0, 0, 0, 0, 0, 0, 0], T0 + 2 * MS));
    assert_eq!(done, None);
    // Toggle 1, 4 bytes unused, last segment: 0x10 | 4 << 1 | 1.
    assert_eq!(next.unwrap().data, [0x19, b'g', b'-', b'1', 0, 0, 0, 0]);
    let (next, done) = c.handle_frame(&sdo(0x585, [0x30, 0, 0, 0, 0, 0, 0, 0], T0 + 3 * MS));
    assert_eq!((next, done), (None, Some(SdoOutcome::Done(vec![]))));
    // The device name 0x1008: 5 bytes announced, one segment with 2 unused.
    let r = c.upload(0x1008, 0, T0 + 4 * MS);
    assert_eq!(r.data, [0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0]);
    let (next, _) = c.handle_frame(&sdo(
        0x585,
        [0x41, 0x08, 0x10, 0x00, 5, 0, 0, 0],
        T0 + 5 * MS,
    ));
    assert_eq!(next.unwrap().data, [0x60, 0, 0, 0, 0, 0, 0, 0]);
    let (next, done) = c.handle_frame(&sdo(
        0x585,
        [0x05, b'T', b'I', b'M', b'4', b'0', 0, 0],
        T0 + 6 * MS,
    ));
    assert_eq!(
        (next, done),
        (None, Some(SdoOutcome::Done(b"TIM40".to_vec())))
    );
    // Expedited: 0x6060 = 3 (one byte: 0x2F), its answer 0x60.
    let r = c.download(0x6060, 0, &[3], T0 + 7 * MS);
    assert_eq!(r.data, [0x2F, 0x60, 0x60, 0x00, 3, 0, 0, 0]);
}

#[test]
fn aborts_bad_toggles_and_timeouts_end_a_transfer_with_what_went_wrong() {
    let mut c = SdoClient::new(5, 500 * MS);
    c.download(0x607F, 0, &180_000u32.to_le_bytes(), T0);
    let (_, done) = c.handle_frame(&sdo(
        0x585,
        [0x80, 0x7F, 0x60, 0x00, 0x31, 0x00, 0x09, 0x06],
        T0 + MS,
    ));
    assert_eq!(done, Some(SdoOutcome::Abort(0x0609_0031)));
    assert_eq!(
        abort_text(0x0609_0031),
        "value of parameter written too high"
    );
    assert_eq!(
        abort_text(0x0602_0000),
        "object does not exist in the object dictionary"
    );
    // A segment with the wrong toggle: the client aborts (0x05040001).
    c.upload(0x1008, 0, T0);
    c.handle_frame(&sdo(0x585, [0x41, 0x08, 0x10, 0x00, 9, 0, 0, 0], T0 + MS));
    let (abort, done) = c.handle_frame(&sdo(0x585, [0x10, b'x', 0, 0, 0, 0, 0, 0], T0 + 2 * MS));
    assert!(matches!(done, Some(SdoOutcome::Protocol(m)) if m.contains("toggle 0")));
    assert_eq!(
        abort.unwrap().data,
        [0x80, 0x08, 0x10, 0x00, 0x01, 0x00, 0x04, 0x05]
    );
    // No answer: at the deadline, abort 0x05040000 and a timeout.
    c.upload(0x1017, 0, T0);
    assert_eq!(c.poll_timeout(), Some(T0 + 500 * MS));
    assert!(c.handle_timeout(T0 + 499 * MS).is_none());
    let (abort, outcome) = c.handle_timeout(T0 + 500 * MS).unwrap();
    assert_eq!(outcome, SdoOutcome::Timeout);
    assert_eq!(abort.data[4..8], 0x0504_0000u32.to_le_bytes());
}

#[test]
fn an_emergency_is_decoded_into_its_code_register_and_vendor_bytes() {
    let e = Emergency::decode(5, &[0x00, 0x84, 0x21, 1, 2, 0, 0, 0], 8).unwrap();
    assert_eq!((e.code, e.register), (0x8400, 0x21));
    assert_eq!(
        e.describe(),
        "EMCY 0x8400 (velocity speed controller (over-speed)), error register 0x21 (generic, device profile specific), vendor data 0x01 0x02 0x00 0x00 0x00"
    );
    let e = Emergency::decode(1, &[0x10, 0x42, 0x09, 0, 0, 0, 0, 0], 8).unwrap();
    assert!(e.describe().starts_with(
        "EMCY 0x4210 (excess temperature device), error register 0x09 (generic, temperature)"
    ));
    // Unlisted codes are named by their class.
    let e = Emergency::decode(1, &[0x34, 0x56, 0x01, 0, 0, 0, 0, 0], 8).unwrap();
    assert!(
        e.describe().contains("(device hardware)"),
        "{}",
        e.describe()
    );
    assert!(Emergency::decode(1, &[0; 8], 2).is_none());
}

fn one_node(timeout_ms: f64) -> CanopenSection {
    CanopenSection {
        master_node_id: 0x7F,
        heartbeat_ms: 50,
        sync_period_ms: 10.0,
        boot_timeout_ms: 1000.0,
        sdo_timeout_ms: 200.0,
        nodes: vec![CanopenNode {
            name: "encoder_in".into(),
            node_id: 3,
            eds: None,
            heartbeat_ms: 100,
            heartbeat_timeout_ms: timeout_ms,
            device_name: None,
            sdo: vec![],
        }],
    }
}

fn drain(m: &mut Master) -> (Vec<Frame>, Vec<MasterEvent>) {
    let frames = std::iter::from_fn(|| m.poll_transmit()).collect();
    let events = std::iter::from_fn(|| m.poll_event()).collect();
    (frames, events)
}

/// Reset, boot-up, 0x1017 written and read back, NMT start.
fn started(m: &mut Master) -> u64 {
    m.start(T0);
    let (frames, _) = drain(m);
    assert_eq!(
        frames
            .iter()
            .map(|f| (f.id, f.dlc, f.data[0], f.data[1]))
            .collect::<Vec<_>>(),
        [(0, 2, 0x81, 3)]
    );
    m.handle_frame(&f(0x703, &[0x00], T0 + 20 * MS));
    let (frames, _) = drain(m);
    assert_eq!(frames[0].id, 0x603);
    assert_eq!(frames[0].data, [0x2B, 0x17, 0x10, 0x00, 100, 0, 0, 0]);
    m.handle_frame(&sdo(
        0x583,
        [0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0],
        T0 + 21 * MS,
    ));
    let (frames, _) = drain(m);
    assert_eq!(frames[0].data, [0x40, 0x17, 0x10, 0x00, 0, 0, 0, 0]);
    m.handle_frame(&sdo(
        0x583,
        [0x4B, 0x17, 0x10, 0x00, 100, 0, 0, 0],
        T0 + 22 * MS,
    ));
    let (frames, events) = drain(m);
    assert_eq!(
        frames
            .iter()
            .map(|f| (f.id, f.data[0], f.data[1]))
            .collect::<Vec<_>>(),
        [(0, 0x01, 3)]
    );
    assert_eq!(events, [MasterEvent::Ready]);
    T0 + 22 * MS
}

#[test]
fn a_node_is_started_only_after_its_boot_up_and_its_checked_configuration() {
    let mut m = Master::new(&one_node(300.0), &[]);
    let t = started(&mut m);
    assert!(m.is_operational());
    // chainrig's heartbeat (0x77F, operational) and SYNC at their periods.
    m.handle_timeout(t);
    let (frames, _) = drain(&mut m);
    assert!(
        frames
            .iter()
            .any(|f| f.id == 0x77F && f.dlc == 1 && f.data[0] == 0x05)
    );
    assert!(frames.iter().any(|f| f.id == 0x080 && f.dlc == 0));
}

#[test]
fn a_missing_heartbeat_aborts_once_its_timeout_is_over_naming_the_node() {
    let mut m = Master::new(&one_node(300.0), &[]);
    let t = started(&mut m);
    for k in 1..=5 {
        m.handle_frame(&f(0x703, &[0x05], t + k * 100 * MS));
        m.handle_timeout(t + k * 100 * MS + MS);
    }
    let last = t + 500 * MS;
    assert!(drain(&mut m).1.is_empty());
    assert!(m.poll_timeout().is_some_and(|d| d <= last + 300 * MS + 1));
    m.handle_timeout(last + 300 * MS);
    assert!(drain(&mut m).1.is_empty(), "not before the timeout");
    m.handle_timeout(last + 301 * MS);
    let (_, events) = drain(&mut m);
    assert_eq!(
        events,
        [MasterEvent::Abort {
            cause: AbortCause::HeartbeatLost,
            message: "node 3 (encoder_in): no heartbeat for 301 ms (heartbeat_timeout_ms = 300)"
                .into()
        }]
    );
}

#[test]
fn a_heartbeat_sent_before_the_nmt_start_took_is_no_reset_but_one_after_it_is() {
    let mut m = Master::new(&one_node(300.0), &[]);
    let t = started(&mut m);
    // In flight as the start went out: still pre-operational.
    m.handle_frame(&f(0x703, &[0x7F], t + MS));
    m.handle_timeout(t + 2 * MS);
    assert!(drain(&mut m).1.is_empty());
    m.handle_frame(&f(0x703, &[0x05], t + 100 * MS));
    m.handle_frame(&f(0x703, &[0x7F], t + 200 * MS));
    let (_, events) = drain(&mut m);
    assert!(
        matches!(&events[..], [MasterEvent::Abort { cause: AbortCause::NodeReset, message }]
            if message == "node 3 (encoder_in) left operational: its heartbeat says pre-operational"),
        "{events:?}"
    );
    // A node that never takes the start.
    let mut m = Master::new(&one_node(300.0), &[]);
    let t = started(&mut m);
    for k in 1..=3 {
        m.handle_frame(&f(0x703, &[0x7F], t + k * 100 * MS));
        m.handle_timeout(t + k * 100 * MS + MS);
    }
    let (_, events) = drain(&mut m);
    assert!(
        matches!(&events[..], [MasterEvent::Abort { cause: AbortCause::NodeReset, message }]
            if message == "node 3 (encoder_in) did not become operational within 300 ms of NMT start (heartbeat_timeout_ms)"),
        "{events:?}"
    );
}

#[test]
fn start_up_failures_name_the_node_and_what_it_did() {
    // No boot-up.
    let mut m = Master::new(&one_node(300.0), &[]);
    m.start(T0);
    m.handle_timeout(T0 + 1000 * MS);
    let (_, events) = drain(&mut m);
    assert_eq!(
        events,
        [MasterEvent::Abort {
            cause: AbortCause::Startup,
            message: "node 3 (encoder_in) sent no boot-up within 1000 ms of the NMT reset".into()
        }]
    );
    // A value read back that is not what was written.
    let mut m = Master::new(&one_node(300.0), &[]);
    m.start(T0);
    m.handle_frame(&f(0x703, &[0x00], T0 + MS));
    m.handle_frame(&sdo(
        0x583,
        [0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0],
        T0 + 2 * MS,
    ));
    m.handle_frame(&sdo(
        0x583,
        [0x4B, 0x17, 0x10, 0x00, 50, 0, 0, 0],
        T0 + 3 * MS,
    ));
    let (_, events) = drain(&mut m);
    assert_eq!(
        events,
        [MasterEvent::Abort {
            cause: AbortCause::Startup,
            message: "node 3 (encoder_in): read back 0x1017:00 = 0x32, wrote 0x64".into()
        }]
    );
    // A node that reboots once operational.
    let mut m = Master::new(&one_node(300.0), &[]);
    let t = started(&mut m);
    m.handle_frame(&f(0x703, &[0x00], t + 50 * MS));
    let (_, events) = drain(&mut m);
    assert!(
        matches!(&events[..], [MasterEvent::Abort { cause: AbortCause::NodeReset, message }] if message == "node 3 (encoder_in) rebooted mid-plan (boot-up message)"),
        "{events:?}"
    );
    // An EMCY is handed up with its node; an error reset (code 0) is not.
    m.handle_frame(&f(0x083, &[0, 0, 0, 0, 0, 0, 0, 0], t + 60 * MS));
    m.handle_frame(&f(0x083, &[0x10, 0x73, 0x81, 0, 0, 0, 0, 0], t + 61 * MS));
    let (_, events) = drain(&mut m);
    assert!(
        matches!(&events[..], [MasterEvent::Emergency { node, emcy }] if node == "encoder_in" && emcy.code == 0x7310),
        "{events:?}"
    );
}

fn canopen_loaded() -> LoadedConfig {
    chainrig::io::config_files::load_config(&canopen_config_path()).unwrap()
}

#[test]
fn a_send_on_change_value_holds_and_is_stale_only_after_its_own_timeout() {
    let loaded = canopen_loaded();
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
    let mut dec = Decoder::new(table, &loaded.config, "canopen-rig.toml").unwrap();
    let torque = |id: u32, nm: f64, t: u64| f(id, &(((nm / 1e-4).round() as i32).to_le_bytes()), t);
    // TorqueOut says 2.5 N·m once; the others keep coming every 1 ms.
    assert!(dec.on_frame(&torque(0x182, 2.5, T0)).is_none());
    let mut samples = Vec::new();
    for k in 1..=6000u64 {
        let t = T0 + k * MS;
        dec.on_frame(&torque(0x181, 3.0, t));
        dec.on_frame(&f(0x183, &[0, 0x40, 0, 0, 0x60, 0xEA, 0, 0], t + 1000));
        if let Some(s) = dec.on_frame(&f(0x184, &[0, 0x40, 0, 0, 0x60, 0xEA, 0, 0], t + 2000)) {
            samples.push(s);
        }
    }
    assert_eq!(samples.len(), 6000, "a cycle every millisecond");
    assert!(
        samples
            .iter()
            .all(|s| s.torque_out_nm == 2.5 && s.speed_in_rpm == 60.0)
    );
    let stale_from = samples.iter().position(|s| s.status & STALE != 0).unwrap();
    // stale_timeout_ms = 5000 of the config.
    let t = samples[stale_from].t_ns - T0;
    assert!(
        (5000 * MS..=5001 * MS + 2000).contains(&t),
        "stale after {} ms",
        t / MS
    );
    // A steady torque that sends nothing is not a lost frame.
    let stats = dec.stats();
    assert!(stats.by_id.values().all(|s| s.lost == 0));
    // The status comes in TPDO2 and holds until the next one.
    dec.on_frame(&f(0x281, &[0x02], T0 + 7000 * MS));
    dec.on_frame(&torque(0x182, 2.5, T0 + 7000 * MS));
    let mut faults = 0;
    for k in 1..=3u64 {
        let t = T0 + 7000 * MS + k * MS;
        dec.on_frame(&torque(0x181, 3.0, t));
        dec.on_frame(&f(0x183, &[0; 8], t));
        let s = dec.on_frame(&f(0x184, &[0; 8], t)).unwrap();
        assert_eq!(s.status & STALE, 0, "fresh again");
        faults += usize::from(s.status & FAULT != 0);
    }
    assert_eq!(faults, 3);
}

#[test]
fn chainrig_canopen_dbc_gives_the_committed_dbc_layouts_from_the_eds_files() {
    let loaded = canopen_loaded();
    let committed = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
    let dir = canopen_config_path().parent().unwrap().join("canopen");
    for (file, prefix, node) in [
        ("tim40.eds", "TorqueIn", 1u8),
        ("tim40.eds", "TorqueOut", 2),
        ("encoder406.eds", "EncoderIn", 3),
        ("encoder406.eds", "EncoderOut", 4),
        ("drive402.eds", "Drive", 5),
        ("brake402.eds", "Brake", 6),
    ] {
        let eds = Eds::parse(&std::fs::read_to_string(dir.join(file)).unwrap(), file).unwrap();
        let dbc = eds.dbc(node, prefix).unwrap();
        let made = DecodeTable::from_dbc_str(&dbc, "made.dbc").unwrap();
        for p in eds.pdos(node).unwrap() {
            let msg = format!(
                "{prefix}{}pdo{}",
                if p.transmit { "T" } else { "R" },
                p.number
            );
            let mut at = 0u32;
            for e in &p.entries {
                let name: String = e
                    .name
                    .split(' ')
                    .map(|w| {
                        let mut c = w.chars();
                        c.next()
                            .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
                            .unwrap_or_default()
                    })
                    .collect();
                let a = made.signal(&msg, &name).unwrap();
                let b = committed
                    .signal(&msg, &name)
                    .unwrap_or_else(|e| panic!("{file} {msg}.{name}: {e}"));
                assert_eq!(made.message_id(a), committed.message_id(b), "{msg}");
                assert_eq!(made.expected_dlc(a), committed.expected_dlc(b), "{msg}");
                // Same bits: a raw value put in by one comes out of the other.
                let raw =
                    (0x5A5A_5A5Au64 >> (32 - u32::from(e.bits).min(32))) & ((1u64 << e.bits) - 1);
                let mut data = [0u8; 8];
                let word = raw << at;
                data.copy_from_slice(&word.to_le_bytes());
                assert_eq!(made.decode_bits(a, &data), raw, "{msg}.{name}");
                assert_eq!(committed.decode_bits(b, &data), raw, "{msg}.{name}");
                at += u32::from(e.bits);
            }
        }
    }
}

#[test]
fn bad_canopen_settings_name_the_file_and_the_key() {
    let text = std::fs::read_to_string(canopen_config_path()).unwrap();
    let err = |from: &str, to: &str| {
        assert!(text.contains(from), "{from}");
        RigConfig::from_toml_str(&text.replacen(from, to, 1), "canopen-rig.toml")
            .unwrap_err()
            .to_string()
    };
    for (from, to, want) in [
        (
            "stale_timeout_ms = 5000.0\n",
            "",
            "key `signals.torque_out.stale_timeout_ms`: a send-on-change channel needs its own stale timeout",
        ),
        (
            "node = \"drive\"",
            "node = \"drve\"",
            "key `actuators.drive.node`: no [[canopen.nodes]] is named \"drve\"",
        ),
        (
            "max_profile_velocity_rpm = 1800.0",
            "max_profile_velocity_rpm = 1000.0",
            "key `actuators.drive.max_profile_velocity_rpm`: expected at least limits.max_speed_rpm (1700)",
        ),
        (
            "node_id = 2\n",
            "node_id = 1\n",
            "key `canopen.nodes[1].node_id`: node \"torque_out\" (id 1) repeats node 0",
        ),
        (
            "{ index = 0x6085, sub = 0, size = 4,",
            "{ index = 0x6085, sub = 0, size = 3,",
            "key `canopen.nodes[4].sdo[0].size`: expected 1, 2 or 4 bytes, found 3",
        ),
        (
            "mode = \"profile_torque\"",
            "mode = \"profile_velocity\"",
            "key `actuators.brake.mode`: the brake needs a torque mode",
        ),
        (
            "rated_torque_nm = 20.0",
            "rated_torque_nm = 10.0",
            "key `actuators.brake.rated_torque_nm`: expected the brake's rated torque, at least limits.max_torque_nm (13)",
        ),
        (
            "heartbeat_consumer_ms = 200\n",
            "heartbeat_consumer_ms = 60\n",
            "key `actuators.drive.heartbeat_consumer_ms`: expected at least twice canopen.heartbeat_ms (50 ms)",
        ),
        (
            "mode = \"profile_velocity\"",
            "mode = \"velocity\"",
            "unknown variant `velocity`",
        ),
    ] {
        let e = err(from, to);
        assert!(e.starts_with("canopen-rig.toml"), "{e}");
        assert!(e.contains(want), "«{e}» lacks «{want}»");
    }
    // A DBC signal the actuators name but the DBC lacks.
    let mut loaded = canopen_loaded();
    loaded.config.actuators.drive.as_mut().unwrap().statusword = "DriveTpdo1.Status".into();
    let e = chainrig::core::sequencer::Sequencer::new(&loaded, false)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("actuators.drive.statusword") && e.contains("Status"),
        "{e}"
    );
}

/// CiA 301 lets a PDO's inhibit time, mapping and COB-ID change only while
/// the PDO does not exist (bit 31 of its COB-ID set). The virtual devices
/// refuse what a strict device refuses, and every start-up write of the
/// shipped CANopen config goes through them in its order.
#[test]
fn the_shipped_config_writes_pdo_parameters_in_the_order_cia_301_requires() {
    use chainrig::core::canopen::od::ObjectDictionary;
    const REFUSED: u32 = 0x0609_0030;
    let path = canopen_config_path();
    let loaded = chainrig::io::config_files::load_config(&path).unwrap();
    let co = loaded.config.canopen.as_ref().unwrap();
    let dir = path.parent().unwrap();
    let od_of = |node: &CanopenNode| {
        let file = dir.join(node.eds.as_ref().unwrap());
        let eds = Eds::parse(&std::fs::read_to_string(&file).unwrap(), "eds").unwrap();
        ObjectDictionary::from_eds(&eds, node.node_id)
    };
    let mut writes = 0;
    for node in &co.nodes {
        let mut od = od_of(node);
        for w in &node.sdo {
            if let Err(code) = od.write(w.index, w.sub, &w.bytes()) {
                panic!(
                    "node {} ({}): writing {:#06X}:{:02X} refused with {code:#010x} ({})",
                    node.name,
                    node.node_id,
                    w.index,
                    w.sub,
                    abort_text(code)
                );
            }
            writes += 1;
        }
    }
    assert!(writes >= 20, "{writes} writes");
    // The same device refuses each forbidden change while its TPDO1 exists…
    let tim40 = co.node("torque_in").unwrap();
    let mut od = od_of(tim40);
    assert_eq!(od.write(0x1800, 3, &10u16.to_le_bytes()), Err(REFUSED));
    assert_eq!(od.write(0x1A00, 0, &[0]), Err(REFUSED));
    assert_eq!(od.write(0x1800, 1, &0x190u32.to_le_bytes()), Err(REFUSED));
    // …and takes them once it does not; a mapping entry only while the
    // mapping itself is off.
    assert_eq!(od.write(0x1800, 1, &0x8000_0181u32.to_le_bytes()), Ok(()));
    assert_eq!(od.write(0x1800, 3, &10u16.to_le_bytes()), Ok(()));
    assert_eq!(
        od.write(0x1A00, 1, &0x6000_0020u32.to_le_bytes()),
        Err(REFUSED)
    );
    assert_eq!(od.write(0x1A00, 0, &[0]), Ok(()));
    assert_eq!(od.write(0x1A00, 1, &0x6000_0020u32.to_le_bytes()), Ok(()));
    assert_eq!(od.write(0x1A00, 0, &[1]), Ok(()));
    assert_eq!(od.write(0x1800, 1, &0x181u32.to_le_bytes()), Ok(()));
    assert_eq!(od.get(0x1800, 3), 10);
}

/// A CiA 402 axis's heartbeat consumer is its command watchdog: the
/// daemon's own command-gap abort must come before it.
#[test]
fn a_heartbeat_consumer_shorter_than_the_command_gap_is_refused() {
    let path = canopen_config_path();
    let text = std::fs::read_to_string(&path).unwrap();
    // Under the actuator watchdog (300 ms), over the drive's consumer.
    let edited = text
        .replacen(
            "command_gap_abort_ms = 100.0",
            "command_gap_abort_ms = 150.0\nactuator_watchdog_ms = 300.0",
            1,
        )
        .replacen(
            "heartbeat_consumer_ms = 200",
            "heartbeat_consumer_ms = 100",
            1,
        );
    assert_ne!(edited, text);
    let dir = support::cli::scratch("consumer-vs-gap");
    let src = path.parent().unwrap();
    for f in ["canopen-rig.dbc", "canopen-rig-bearings.toml"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let _ = std::os::unix::fs::symlink(src.join("canopen"), dir.join("canopen"));
    let bad = dir.join("rig.toml");
    std::fs::write(&bad, edited).unwrap();
    let e = chainrig::io::config_files::load_config(&bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("actuators.drive.heartbeat_consumer_ms")
            && e.contains("safety.command_gap_abort_ms (150 ms)")
            && e.contains("found 100"),
        "{e}"
    );
}
