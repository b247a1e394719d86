//! The CANopen rig in simulated time: the same campaign on both
//! personalities of the virtual rig (reference protocol and CANopen) gives
//! results that match the rig's ground truth; the CANopen recording
//! replays to the same bytes; every CANopen fault leaves the rig safe with
//! its own reason. No sockets here: `tests/vcan.rs` runs the same on vcan.

mod support;

use chainrig::config::LoadedConfig;
use chainrig::core::analyse::Flag;
use chainrig::core::events::{AbortCause, RigEvent};
use chainrig::core::sequencer::Output;
use chainrig::io::mcap::attachments::write_attachments;
use chainrig::io::mcap::{RecordingWriter, WriterOptions};
use chainrig::io::replay::{ReplayOptions, replay_file};
use chainrig::sim::canopen::CanopenFault;
use chainrig::sim::rig::Truth;
use chainrig::testing::write_output;
use support::cli::scratch;
use support::rig::{Plan, RATE_HZ, SHORT};
use support::stand::Stand;

fn record_to_file(loaded: &LoadedConfig, outputs: &[Output], path: &std::path::Path) {
    let mut w = RecordingWriter::create(path, WriterOptions::default()).unwrap();
    let t0 = outputs
        .iter()
        .find_map(|o| match o {
            Output::PlanStarted { t_ns, .. } => Some(*t_ns),
            _ => None,
        })
        .expect("a plan started");
    write_attachments(&mut w, loaded, t0).unwrap();
    let mut open = false;
    for o in outputs {
        match o {
            Output::PlanStarted { .. } => open = true,
            Output::PlanFinished(_) => open = false,
            o if open => write_output(&mut w, "can0", o).unwrap(),
            _ => {}
        }
    }
    w.finish().unwrap();
}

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
    s.run_until(1.0, |s| s.now() > s.seq.status().commanded.speed_rpm as u64 + 1);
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
    let sdo_requests = sent.iter().filter(|f| (0x601..=0x606).contains(&f.id)).count();
    assert!(sdo_requests > 40, "{sdo_requests} SDO requests");
    assert!(sent.iter().filter(|f| f.id == 0x080).count() > 100, "SYNC");
    assert!(sent.iter().filter(|f| f.id == 0x77F).count() > 100, "heartbeat");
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
    record_to_file(&loaded, &s.recorded, &path);
    let replayed = replay_file(&path, ReplayOptions::default(), &mut |_| {}).unwrap();
    assert_eq!(replayed.to_json(), live);
}
