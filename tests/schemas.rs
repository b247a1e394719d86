//! The JSON Schemas of the recordings' JSON channels: generated from the
//! message types, published under docs/schemas/, and obeyed by every
//! message a real plan records. The judge is an independent validator
//! (Python's `jsonschema`, reading the files with the official `mcap`
//! library), fed the schema each recording carries.

mod support;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use chainrig::core::events::{RigEvent, TimedEvent};
use chainrig::core::sequencer::Command as SeqCommand;
use chainrig::io::mcap::layout::{
    EVENTS_TOPIC, RESULTS_TOPIC, SIGNALS_TOPIC, json_topic, json_topics,
};
use chainrig::io::mcap::schemas::json_schema_text;
use chainrig::io::mcap::{RecordingWriter, WriterOptions};
use chainrig::model::multibody::{SAMPLE_SCHEMA_NAME, SAMPLE_SCHEMA_TITLE, SeriesSample};
use chainrig::sim::rig::Truth;
use serde_json::Value;
use support::cli::{scratch, validate_schemas as validate};
use support::recording::record_outputs;
use support::rig::{RATE_HZ, SHORT, record};
use support::stand::Stand;

/// Set to rewrite docs/schemas/ from the types.
const WRITE_ENV: &str = "CHAINRIG_WRITE_SCHEMAS";

fn published_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/schemas")
}

/// docs/schemas/ holds each channel's schema as recordings carry it
/// (the rig's, and `chainrig multibody --mcap`'s), and nothing else; `CHAINRIG_WRITE_SCHEMAS=1` brings it up to date.
#[test]
fn the_published_schemas_are_the_generated_ones() {
    let dir = published_dir();
    let write = std::env::var_os(WRITE_ENV).is_some();
    if write {
        std::fs::create_dir_all(&dir).unwrap();
    }
    let mut want = BTreeSet::new();
    let mut stale = Vec::new();
    let multibody = (
        SAMPLE_SCHEMA_NAME,
        json_schema_text::<SeriesSample>(SAMPLE_SCHEMA_TITLE),
    );
    let schemas = json_topics()
        .iter()
        .map(|t| (t.schema_name, t.schema.clone()))
        .chain([multibody]);
    for (schema_name, schema) in schemas {
        let name = format!("{schema_name}.json");
        let text = format!("{schema}\n");
        let path = dir.join(&name);
        if write {
            std::fs::write(&path, &text).unwrap();
        } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            stale.push(name.clone());
        }
        want.insert(name);
    }
    let found: BTreeSet<String> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let extra: Vec<_> = found.difference(&want).collect();
    assert!(
        stale.is_empty() && extra.is_empty(),
        "docs/schemas/ is stale ({stale:?} differ, {extra:?} are not generated): \
         run `{WRITE_ENV}=1 cargo test --release --test schemas`"
    );
}

/// The `type` of every variant the events' schema declares.
fn event_kinds_declared() -> BTreeSet<String> {
    let schema: Value = serde_json::from_str(&json_topic(EVENTS_TOPIC).unwrap().schema).unwrap();
    schema["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            b["properties"]["type"]["const"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect()
}

/// The sequencer on the virtual rig through two plans, recorded as the
/// daemon records them: one that runs to its end through a pause, a fault
/// and a link outage, and one the operator aborts mid-run.
fn sequencer_recordings(dir: &Path) -> Vec<PathBuf> {
    let loaded = SHORT.loaded();
    let in_run = |s: &Stand| {
        s.events()
            .iter()
            .any(|(_, e)| matches!(e, RigEvent::RunStart { .. }))
    };
    let mut s = Stand::new(&loaded, Truth::realistic(51, RATE_HZ));
    s.start();
    s.run_until(60.0, in_run);
    s.command(SeqCommand::Pause);
    let t = s.now() + 1_000_000_000;
    s.run_until(5.0, |s| s.now() >= t);
    s.command(SeqCommand::Resume);
    let now = s.now();
    s.seq
        .handle_fault(now, "kernel", "can0: the kernel dropped 3 frames".into());
    s.seq.handle_link(now, false);
    s.run_until(300.0, |s| s.finished);
    let full = dir.join("full.mcap");
    record_outputs(&loaded, &s.recorded, &full);

    let mut s = Stand::new(&loaded, Truth::realistic(52, RATE_HZ));
    s.start();
    s.run_until(60.0, in_run);
    let t = s.now() + 500_000_000;
    s.run_until(5.0, |s| s.now() >= t);
    s.command(SeqCommand::Abort);
    s.run_until(60.0, |s| s.finished);
    let aborted = dir.join("aborted.mcap");
    record_outputs(&loaded, &s.recorded, &aborted);
    vec![full, aborted]
}

/// Every message of every JSON channel, in recordings of real plans (the
/// daemon's sequencer and `chainrig simulate`), fits the schema stored in
/// its recording; between them they carry every event kind the schema
/// declares, results and signals.
#[test]
fn every_recorded_message_fits_the_schema_its_recording_carries() {
    let dir = scratch("schemas-recorded");
    let mut paths = sequencer_recordings(&dir);
    let simulated = dir.join("simulated.mcap");
    record(&SHORT.loaded(), Truth::realistic(53, RATE_HZ), &simulated);
    paths.push(simulated);
    let (ok, summary) = validate(&paths);
    eprintln!("{summary}");
    assert!(ok, "{summary:#}");
    assert_eq!(summary["problems"], 0, "{summary:#}");
    for t in json_topics() {
        let got = &summary["topics"][t.topic];
        assert_eq!(got["schema_name"], t.schema_name, "{summary:#}");
        assert!(
            got["messages"].as_u64().unwrap() > 0,
            "{}: no message validated: {summary:#}",
            t.topic
        );
    }
    // Every run result of the plans, and many signals each.
    assert!(
        summary["topics"][RESULTS_TOPIC]["messages"]
            .as_u64()
            .unwrap()
            >= 8
    );
    assert!(
        summary["topics"][SIGNALS_TOPIC]["messages"]
            .as_u64()
            .unwrap()
            > 1000
    );
    let seen: BTreeSet<String> = summary["kinds"][EVENTS_TOPIC]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    let declared = event_kinds_declared();
    assert_eq!(declared.len(), 16, "{declared:?}");
    let missing: Vec<_> = declared.difference(&seen).collect();
    assert!(missing.is_empty(), "no {missing:?} event was recorded");
}

/// The schemas are closed: a message with a field its type does not
/// declare, or without one it does, fails the independent validator, on
/// each channel.
#[test]
fn a_message_that_drifts_from_its_type_fails_validation() {
    let dir = scratch("schemas-drift");
    let event = serde_json::to_value(TimedEvent {
        t_ns: 1_700_000_000_000_000_000,
        event: RigEvent::Tare {
            torque_in_zero_nm: 0.01,
            torque_out_zero_nm: -0.02,
            duration_s: 1.0,
        },
    })
    .unwrap();
    let signal = serde_json::to_value(chainrig::core::pipeline::SignalPoint {
        t_session_s: 1.0,
        torque_in_nm: 5.0,
        torque_out_nm: 9.5,
        speed_in_rpm: 60.0,
        speed_out_rpm: 30.0,
        power_in_w: 31.4,
        power_out_w: 29.8,
        efficiency: 0.95,
    })
    .unwrap();
    // A real run's result, as the simulated plan wrote it.
    let sim = dir.join("sim.mcap");
    record(&SHORT.loaded(), Truth::realistic(54, RATE_HZ), &sim);
    let result: Value = support::recording::json_of(&sim, RESULTS_TOPIC)
        .into_iter()
        .next()
        .expect("a run result");

    let write = |name: &str, topic: &str, v: &Value| {
        let path = dir.join(name);
        let mut w = RecordingWriter::create(&path, WriterOptions::default()).unwrap();
        w.write_json(topic, 1, v.to_string().as_bytes()).unwrap();
        w.finish().unwrap();
        path
    };
    let mut cases = Vec::new();
    for (topic, v, field) in [
        (EVENTS_TOPIC, &event, "duration_s"),
        (RESULTS_TOPIC, &result, "efficiency"),
        (SIGNALS_TOPIC, &signal, "power_in_w"),
    ] {
        let tag = topic.trim_start_matches("/rig/");
        cases.push((
            format!("{topic} as written"),
            write(&format!("{tag}-ok.mcap"), topic, v),
            true,
        ));
        let mut extra = v.clone();
        extra["torque_mid_nm"] = 1.0.into();
        cases.push((
            format!("{topic} with a field more"),
            write(&format!("{tag}-extra.mcap"), topic, &extra),
            false,
        ));
        let mut less = v.clone();
        less.as_object_mut().unwrap().remove(field);
        cases.push((
            format!("{topic} without {field}"),
            write(&format!("{tag}-less.mcap"), topic, &less),
            false,
        ));
    }
    // Inside a nested object too: the run's condition.
    let mut nested = result.clone();
    nested["condition"]["offset_rad"] = 0.0.into();
    cases.push((
        "a result's condition with a field more".into(),
        write("results-nested.mcap", RESULTS_TOPIC, &nested),
        false,
    ));
    for (what, path, fits) in cases {
        let (ok, summary) = validate(std::slice::from_ref(&path));
        assert_eq!(ok, fits, "{what}: {summary:#}");
        assert_eq!(summary["problems"], u64::from(!fits), "{what}: {summary:#}");
    }
}
