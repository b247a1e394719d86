//! The CANopen rig in simulated time: the same campaign on both
//! personalities of the virtual rig (reference protocol and CANopen) gives
//! results that match the rig's ground truth; the CANopen recording
//! replays to the same bytes; every CANopen fault leaves the rig safe with
//! its own reason. No sockets here: `tests/vcan.rs` runs the same on vcan.

mod support;

use chainrig::config::LoadedConfig;
use chainrig::core::analyse::Flag;
use chainrig::core::dbc::DecodeTable;
use chainrig::core::events::{AbortCause, RigEvent};
use chainrig::core::sequencer::Output;
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::sim::canopen::CanopenFault;
use chainrig::sim::rig::Truth;
use support::cli::scratch;
use support::recording::record_outputs;
use support::rig::{Plan, RATE_HZ, SHORT};
use support::stand::Stand;

/// Two speeds, two torques, two repeats of 3 s: long enough to measure.
const CAMPAIGN: Plan = Plan {
    speeds: &[40.0, 80.0],
    torques: &[5.0, 9.0],
    offsets: &[0.0],
    repeats: 2,
    run_length_s: 3.0,
    rate_hz: 500.0,
    short_settling: true,
};

fn campaign(loaded: &LoadedConfig, truth: Truth) -> Stand {
    let mut s = Stand::new(loaded, truth);
    let t = s.now() + 300_000_000;
    s.run_until(1.0, |s| s.now() >= t);
    s.start();
    s.run_until(400.0, |s| s.finished);
    s
}

#[test]
fn the_same_campaign_on_both_personalities_matches_the_ground_truth() {
    let truth = Truth::noise_free(5, CAMPAIGN.rate_hz);
    for loaded in [
        CAMPAIGN.calibrated(&truth),
        CAMPAIGN.canopen_calibrated(&truth),
    ] {
        let rig = loaded.config.rig.name.clone();
        let mut s = campaign(&loaded, truth.clone());
        let runs = s.runs();
        assert_eq!(runs.len(), 8, "{rig}: {:?}", s.events());
        let t = s.truth();
        for r in &runs {
            assert!(r.valid, "{rig}: {:?}", r.flags);
            let want = t
                .conditions
                .iter()
                .find(|c| c.condition.index == r.condition.index)
                .unwrap()
                .efficiency;
            let err = (r.efficiency - want) * 100.0;
            eprintln!(
                "{rig}: condition {} repeat {}: η {:.4} %, truth {:.4} %, error {err:+.4} points",
                r.condition.index,
                r.repeat,
                r.efficiency * 100.0,
                want * 100.0
            );
            assert!(err.abs() < 0.05, "{rig}: {err} points from the truth");
        }
        assert!(matches!(
            s.events().last().unwrap().1,
            RigEvent::PlanEnd { completed: true }
        ));
    }
}

#[test]
fn a_canopen_plan_starts_its_nodes_and_its_recording_replays_to_the_same_bytes() {
    let loaded = SHORT.canopen(|_| {});
    let mut s = Stand::new(&loaded, Truth::realistic(31, RATE_HZ));
    s.start();
    assert_eq!(s.seq.state_name(), "startup");
    s.run_until(200.0, |s| s.finished);
    let runs = s.runs();
    assert_eq!(runs.len(), 4, "{:?}", s.events());
    for r in &runs {
        assert!(r.valid, "{:?}", r.flags);
    }
    // The start-up on the bus: NMT reset of the six nodes first, their
    // boot-ups, SDO, then NMT start; NMT stop at the end.
    let sent: Vec<_> = s.sent().copied().collect();
    let nmt: Vec<(u8, u8)> = sent
        .iter()
        .filter(|f| f.id == 0)
        .map(|f| (f.data[0], f.data[1]))
        .collect();
    let ids = [1, 2, 3, 4, 5, 6];
    let expect: Vec<(u8, u8)> = [0x81u8, 0x01, 0x02]
        .iter()
        .flat_map(|&c| ids.iter().map(move |&n| (c, n)))
        .collect();
    assert_eq!(nmt, expect);
    let boot_ups = s
        .received()
        .filter(|f| (0x701..=0x706).contains(&f.id) && f.data[0] == 0)
        .count();
    assert_eq!(boot_ups, 6);
    let sdo_requests = sent
        .iter()
        .filter(|f| (0x601..=0x606).contains(&f.id))
        .count();
    assert!(sdo_requests > 40, "{sdo_requests} SDO requests");
    assert!(sent.iter().filter(|f| f.id == 0x080).count() > 100, "SYNC");
    assert!(
        sent.iter().filter(|f| f.id == 0x77F).count() > 100,
        "heartbeat"
    );
    let live = s
        .recorded
        .iter()
        .find_map(|o| match o {
            Output::PlanFinished(r) => Some(r.to_json()),
            _ => None,
        })
        .unwrap();
    let dir = scratch("canopen-replay");
    let path = dir.join("plan.mcap");
    record_outputs(&loaded, &s.recorded, &path);
    let replayed = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert_eq!(replayed.to_json(), live);
}

/// The drive's and brake's RPDOs as sent: (time, controlword, target).
fn rpdos(s: &Stand, table: &DecodeTable, msg: &str, target: &str) -> Vec<(u64, u16, f64)> {
    let cw = table.signal(msg, "Controlword").unwrap();
    let tg = table.signal(msg, target).unwrap();
    let id = table.message_id(cw);
    s.sent()
        .filter(|f| f.id == id)
        .map(|f| {
            (
                f.timestamp_ns,
                table.decode_bits(cw, &f.data) as u16,
                table.decode(tg, &f.data),
            )
        })
        .collect()
}

/// After `t_abort`: the brake's first RPDO releases it (controlword
/// "disable voltage", target 0) within 200 ms of `t_fault`; the drive
/// quick-stops (or is already disabled), its target never rises, it ends
/// disabled, and the rig stands still.
fn assert_safe_402(s: &Stand, table: &DecodeTable, t_fault: u64, t_abort: u64, what: &str) {
    let brake = rpdos(s, table, "BrakeRpdo1", "TargetTorque");
    let first = brake
        .iter()
        .find(|b| b.0 >= t_abort)
        .unwrap_or_else(|| panic!("{what}: no brake command after the abort"));
    assert_eq!((first.1, first.2), (0x0000, 0.0), "{what}: brake released");
    assert!(
        first.0 - t_fault <= 200_000_000,
        "{what}: brake released {} ms after the fault",
        (first.0 - t_fault) / 1_000_000
    );
    let drive: Vec<_> = rpdos(s, table, "DriveRpdo1", "TargetVelocity")
        .into_iter()
        .filter(|d| d.0 >= t_abort)
        .collect();
    assert!(
        drive.iter().all(|d| [0x0002, 0x0000].contains(&d.1)),
        "{what}: the drive gets only quick stop or disable voltage: {:?}",
        drive.iter().map(|d| d.1).collect::<Vec<_>>()
    );
    for w in drive.windows(2) {
        assert!(w[1].2 <= w[0].2, "{what}: drive target rose while stopping");
    }
    assert_eq!(drive.last().unwrap().1, 0x0000, "{what}: ends disabled");
    assert!(
        s.speed_in_rpm().abs() < 1.0,
        "{what}: {} rpm",
        s.speed_in_rpm()
    );
}

/// A CANopen fault a second into the first run (or, with `inject` None,
/// at start-up): the abort has `cause` and says `message`, the rig ends
/// safe, the plan ends incomplete. Returns the stand.
fn canopen_case(
    name: &str,
    cause: AbortCause,
    message: &str,
    setup: impl FnOnce(&mut Stand),
    fault: Option<CanopenFault>,
) -> Stand {
    let loaded = SHORT.canopen(|_| {});
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, "dbc").unwrap();
    let mut s = Stand::new(&loaded, Truth::realistic(41, RATE_HZ));
    setup(&mut s);
    s.start();
    let mut t_fault = s.now();
    if let Some(f) = fault {
        s.run_until(60.0, |s| {
            s.events()
                .iter()
                .any(|(_, e)| matches!(e, RigEvent::RunStart { .. }))
        });
        let t = s.now() + 1_000_000_000;
        s.run_until(5.0, |s| s.now() >= t);
        t_fault = s.now();
        let mut frames = Vec::new();
        s.canopen().inject(f, &mut frames);
        for f in frames {
            s.seq.handle_frame(&f);
        }
    }
    s.run_until(30.0, |s| s.finished);
    let t_end = s.now() + 1_000_000_000;
    s.run_until(5.0, |s| s.now() >= t_end);
    let events = s.events();
    let (t_abort, said) = events
        .iter()
        .find_map(|(t, e)| match e {
            RigEvent::Abort { cause: c, message } if *c == cause => Some((*t, message.clone())),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{name}: no abort for {cause:?}: {events:?}"));
    eprintln!("{name}: {said}");
    assert!(
        said.contains(message),
        "{name}: the abort says «{said}», not «{message}»"
    );
    assert!(matches!(
        events.last().unwrap().1,
        RigEvent::PlanEnd { completed: false }
    ));
    if fault.is_some() {
        // A missing heartbeat is a fault only once its timeout is over.
        if cause == AbortCause::HeartbeatLost {
            t_fault = t_abort;
        }
        assert_safe_402(&s, &table, t_fault, t_abort, name);
        let runs = s.runs();
        assert!(
            runs.iter().any(|r| r.flags.contains(&Flag::Aborted)),
            "{name}"
        );
    } else {
        // Refused at start-up: the drive was never enabled, nothing turned.
        assert!(s.runs().is_empty());
        assert!(
            rpdos(&s, &table, "DriveRpdo1", "TargetVelocity")
                .iter()
                .all(|d| d.1 == 0 && d.2 == 0.0),
            "{name}: the drive was commanded"
        );
    }
    // The nodes are stopped at the end.
    let stops = s.sent().filter(|f| f.id == 0 && f.data[0] == 0x02).count();
    assert_eq!(stops, 6, "{name}: NMT stop to every node");
    s
}

#[test]
fn an_emergency_from_a_torque_module_stops_the_rig() {
    canopen_case(
        "emcy",
        AbortCause::Emergency,
        "node 1 (torque_in): EMCY 0x5000 (device hardware), error register 0x81 (generic, manufacturer specific)",
        |_| {},
        Some(CanopenFault::Emcy),
    );
}

#[test]
fn a_missing_heartbeat_stops_the_rig_naming_the_node() {
    canopen_case(
        "heartbeat",
        AbortCause::HeartbeatLost,
        "node 4 (encoder_out): no heartbeat for",
        |_| {},
        Some(CanopenFault::HeartbeatLoss),
    );
}

#[test]
fn a_node_rebooting_mid_plan_stops_the_rig() {
    canopen_case(
        "reboot",
        AbortCause::NodeReset,
        "node 3 (encoder_in) rebooted mid-plan (boot-up message)",
        |_| {},
        Some(CanopenFault::Reboot),
    );
}

#[test]
fn a_drive_over_speed_fault_stops_the_rig_and_the_drive_refuses_to_restart_without_a_reset() {
    let mut s = canopen_case(
        "overspeed",
        AbortCause::DriveFault,
        "node 5 (drive): EMCY 0x8400 (velocity speed controller (over-speed))",
        |_| {},
        Some(CanopenFault::Overspeed),
    );
    use chainrig::core::canopen::cia402::State402;
    assert_eq!(s.canopen().axis_states().0, State402::Fault);
    // Started again by hand and told to enable: it stays in Fault.
    let t = s.now();
    let mut answers = Vec::new();
    let nmt = chainrig::core::canopen::nmt_frame(0x01, 5, t);
    s.canopen().on_frame(&nmt, &mut answers);
    let rpdo = |cw: u16, t: u64| chainrig::core::frame::Frame {
        timestamp_ns: t,
        id: 0x205,
        dlc: 6,
        data: [cw as u8, (cw >> 8) as u8, 0, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    for (k, cw) in [0x06u16, 0x07, 0x0F].into_iter().enumerate() {
        s.canopen().on_frame(&rpdo(cw, t + k as u64), &mut answers);
    }
    assert_eq!(s.canopen().axis_states().0, State402::Fault);
    // A fault reset (bit 7's rising edge) clears it; then it enables.
    for (k, cw) in [0x80u16, 0x06, 0x07, 0x0F].into_iter().enumerate() {
        s.canopen()
            .on_frame(&rpdo(cw, t + 10 + k as u64), &mut answers);
    }
    assert_eq!(s.canopen().axis_states().0, State402::OperationEnabled);
}

#[test]
fn an_sdo_abort_during_start_up_refuses_the_plan_before_anything_moves() {
    canopen_case(
        "sdo-abort",
        AbortCause::Startup,
        "node 5 (drive): writing 0x2bf20 to 0x607F:00 refused: SDO abort 0x06090031 (value of parameter written too high)",
        |s| s.canopen().refuse_drive_write(0x607F, 0),
        None,
    );
}

#[test]
fn the_drive_stops_by_itself_when_chainrigs_heartbeat_stops() {
    let loaded = SHORT.canopen(|_| {});
    let mut s = Stand::new(&loaded, Truth::realistic(42, RATE_HZ));
    s.start();
    s.run_until(60.0, |s| s.seq.state_name() == "run");
    let t = s.now() + 500_000_000;
    s.run_until(5.0, |s| s.now() >= t);
    assert!(s.speed_in_rpm() > 30.0);
    let last_hb = s
        .sent()
        .filter(|f| f.id == 0x77F)
        .last()
        .unwrap()
        .timestamp_ns;
    // chainrig dies: nothing more from it.
    s.alive = false;
    let mut emcy_at = None;
    let end = s.now() + 3_000_000_000;
    while s.now() < end {
        let n = s.recorded.len();
        s.step();
        if emcy_at.is_none() {
            emcy_at = s.recorded[n..].iter().find_map(|o| match o {
                Output::RecordRx(f) if f.id == 0x085 && f.data[..2] == [0x30, 0x81] => {
                    Some(f.timestamp_ns)
                }
                _ => None,
            });
        }
    }
    let after_ms =
        (emcy_at.expect("the drive's heartbeat consumer tripped") - last_hb) as f64 * 1e-6;
    eprintln!("drive stopped itself {after_ms:.0} ms after chainrig's last heartbeat");
    let consumer_ms = f64::from(
        loaded
            .config
            .actuators
            .drive
            .as_ref()
            .unwrap()
            .heartbeat_consumer_ms,
    );
    assert!(
        after_ms >= consumer_ms && after_ms <= consumer_ms + 10.0,
        "tripped {after_ms:.0} ms after the last heartbeat (consumer time {consumer_ms} ms)"
    );
    assert!(
        s.speed_in_rpm().abs() < 1.0,
        "still at {} rpm",
        s.speed_in_rpm()
    );
}
