//! Foxglove live: the daemon on its virtual rig with `--foxglove`, and a
//! real WebSocket client speaking Foxglove's protocol (`foxglove.sdk.v1`).
//! The server must advertise the recording's channels with the schemas a
//! recording carries, and what it sends must decode: frames as ROS 2 CDR
//! with the rig's speed in them, signals that fit their schema, the plan's
//! events and a run result.

mod support;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use chainrig::io::cdr::{FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT, decode_frame};
use chainrig::io::mcap::layout::{EVENTS_JSON_SCHEMA, RESULTS_JSON_SCHEMA, SIGNALS_JSON_SCHEMA};
use serde_json::{Value, json};
use support::cli::scratch;
use support::daemon::{free_port, virtual_daemon_with, wait_listening};
use support::rig::{Plan, SHORT};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

const TOKEN: &str = "foxglove-live-token-0123";
const TIMEOUT: Duration = Duration::from_secs(120);

#[test]
fn foxglove_live_advertises_the_recordings_channels_and_what_it_sends_decodes() {
    let r = Plan {
        speeds: &[40.0],
        ..SHORT
    }
    .rig_dir(scratch("foxglove-live"), TOKEN, |_| {});
    let port = free_port();
    let fx = free_port();
    let fx_addr = format!("127.0.0.1:{fx}");
    let _d = virtual_daemon_with(
        &r,
        port,
        &["--start", "--auto-confirm", "--foxglove", &fx_addr],
    );
    wait_listening(&r, port, TIMEOUT);

    let mut req = format!("ws://{fx_addr}").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, resp) = tungstenite::connect(req).expect("the Foxglove server answers");
    assert_eq!(
        resp.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1",
        "subprotocol"
    );
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }

    // The advertisements: every channel of a recording, with its schema.
    let want = [
        "/can/can0/rx",
        "/can/can0/tx",
        "/rig/events",
        "/rig/results",
        "/rig/signals",
    ];
    let mut channels: BTreeMap<String, Value> = BTreeMap::new();
    let end = Instant::now() + TIMEOUT;
    while !want.iter().all(|t| channels.contains_key(*t)) {
        assert!(
            Instant::now() < end,
            "advertised only {:?}",
            channels.keys()
        );
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    channels.insert(c["topic"].as_str().unwrap().to_string(), c.clone());
                }
            }
        }
    }
    for dir in ["rx", "tx"] {
        let c = &channels[&format!("/can/can0/{dir}")];
        assert_eq!(c["encoding"], "cdr", "{c}");
        assert_eq!(c["schemaName"], FRAME_SCHEMA_NAME, "{c}");
        assert_eq!(c["schemaEncoding"], "ros2msg", "{c}");
        assert_eq!(c["schema"], FRAME_SCHEMA_TEXT, "{c}");
    }
    for (topic, schema) in [
        ("/rig/events", EVENTS_JSON_SCHEMA),
        ("/rig/results", RESULTS_JSON_SCHEMA),
        ("/rig/signals", SIGNALS_JSON_SCHEMA),
    ] {
        let c = &channels[topic];
        assert_eq!(c["encoding"], "json", "{c}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
        let got: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        let want: Value = serde_json::from_str(schema).unwrap();
        assert_eq!(got, want, "{topic}");
    }

    // Subscribe to everything; subscription id k+1 for the k-th topic.
    let subs: Vec<Value> = want
        .iter()
        .enumerate()
        .map(|(k, t)| json!({"id": k + 1, "channelId": channels[*t]["id"]}))
        .collect();
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .unwrap();

    let table = &r.table;
    let speed = table.signal("SpeedIn", "Speed").unwrap();
    let signal_fields: Vec<String> =
        serde_json::from_str::<Value>(SIGNALS_JSON_SCHEMA).unwrap()["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
    let mut n = [0u64; 5];
    let mut max_speed_rpm = f64::MIN;
    let mut event_kinds: Vec<String> = Vec::new();
    let mut result: Option<Value> = None;
    let end = Instant::now() + TIMEOUT;
    while result.is_none() || n[0] < 500 || n[1] < 20 || n[4] < 20 {
        assert!(
            Instant::now() < end,
            "received {n:?}, events {event_kinds:?}, result {result:?}"
        );
        let Message::Binary(b) = ws.read().unwrap() else {
            continue;
        };
        assert_eq!(b[0], 1, "message data opcode");
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as usize;
        let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let payload = &b[13..];
        n[sub - 1] += 1;
        match sub {
            1 | 2 => {
                let (f, frame_id) = decode_frame(payload).unwrap();
                assert_eq!(frame_id, b"can0");
                assert_eq!(f.timestamp_ns, log_time, "log time is the frame's stamp");
                if sub == 1 && f.id == 0x111 {
                    max_speed_rpm = max_speed_rpm.max(table.decode(speed, &f.data));
                }
                if sub == 2 {
                    assert!(matches!(f.id, 0x201 | 0x202), "tx id {:#x}", f.id);
                }
            }
            3 => {
                let v: Value = serde_json::from_slice(payload).unwrap();
                event_kinds.push(v["type"].as_str().unwrap_or("?").to_string());
            }
            4 => result = Some(serde_json::from_slice(payload).unwrap()),
            5 => {
                let v: Value = serde_json::from_slice(payload).unwrap();
                for k in v.as_object().unwrap().keys() {
                    assert!(signal_fields.contains(k), "{k} is not in the schema: {v}");
                }
                for k in &signal_fields {
                    assert!(v[k].is_number(), "{k} missing: {v}");
                }
                // 2023-11-14 or later: the absolute time, not the session's.
                assert!(log_time > 1_700_000_000_000_000_000, "log time {log_time}");
            }
            _ => panic!("subscription {sub}"),
        }
    }
    // The rig's own speed, from the live frames: the plan's 40 rpm.
    assert!((max_speed_rpm - 40.0).abs() < 2.0, "{max_speed_rpm}");
    assert!(
        event_kinds.iter().any(|k| k == "run_start"),
        "{event_kinds:?}"
    );
    let result = result.unwrap();
    assert!(result["efficiency"].as_f64().unwrap() > 0.5, "{result}");

    // The layout in deploy/ plots fields that exist, on topics served.
    let layout_path =
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("deploy/foxglove-rig.json");
    let layout: Value =
        serde_json::from_str(&std::fs::read_to_string(&layout_path).unwrap()).unwrap();
    let mut plotted = Vec::new();
    let mut raw = Vec::new();
    for (id, panel) in layout["configById"].as_object().unwrap() {
        if id.starts_with("Plot!") {
            for p in panel["paths"].as_array().unwrap() {
                let v = p["value"].as_str().unwrap();
                let (topic, field) = v.split_once('.').unwrap();
                assert_eq!(topic, "/rig/signals", "{id}: {v}");
                assert!(
                    signal_fields.iter().any(|f| f == field),
                    "{id}: {v} is not in the schema"
                );
                plotted.push(field.to_string());
            }
        } else if id.starts_with("RawMessages!") {
            let t = panel["topicPath"].as_str().unwrap();
            assert!(channels.contains_key(t), "{id}: {t} is not served");
            raw.push(t.to_string());
        } else {
            panic!("{id}: unexpected panel");
        }
    }
    for want in [
        "speed_in_rpm",
        "speed_out_rpm",
        "torque_in_nm",
        "torque_out_nm",
        "efficiency",
    ] {
        assert!(
            plotted.iter().any(|p| p == want),
            "the layout does not plot {want}"
        );
    }
    assert_eq!(raw, ["/rig/events"]);
}
