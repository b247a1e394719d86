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
use chainrig::io::mcap::layout::{SIGNALS_TOPIC, json_topic, json_topics};
use serde_json::{Value, json};
use support::cli::scratch;
use support::daemon::{free_port, http, virtual_daemon_with, wait_listening};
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

    let mut req = format!("ws://{fx_addr}/?token={TOKEN}")
        .into_client_request()
        .unwrap();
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
    // The same schemas as a recording's, byte for byte.
    for t in json_topics() {
        let c = &channels[t.topic];
        assert_eq!(c["encoding"], "json", "{c}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
        assert_eq!(c["schemaName"], t.schema_name, "{c}");
        assert_eq!(c["schema"], t.schema.as_str(), "{}", t.topic);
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
    let signal_fields = signal_fields();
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

/// The fields `/rig/signals`' schema declares.
fn signal_fields() -> Vec<String> {
    let schema: Value = serde_json::from_str(&json_topic(SIGNALS_TOPIC).unwrap().schema).unwrap();
    schema["properties"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect()
}

/// Between plans the pipeline makes no signals; Foxglove still gets
/// `/rig/signals` (at the dashboard's 10 Hz) from the live transducer
/// cycles, so a layout's plots are not empty while the rig waits. Counted,
/// not timed: enough points arrive while `/status` says idle, each one a
/// new cycle with every field of the schema.
#[test]
fn foxglove_live_carries_signals_between_plans() {
    let r = SHORT.rig_dir(scratch("foxglove-idle"), TOKEN, |_| {});
    let port = free_port();
    let fx = free_port();
    let fx_addr = format!("127.0.0.1:{fx}");
    let _d = virtual_daemon_with(&r, port, &["--foxglove", &fx_addr]);
    wait_listening(&r, port, TIMEOUT);
    // The older protocol name, as Lichtblick and older Foxglove offer it.
    let mut req = format!("ws://{fx_addr}/?token={TOKEN}")
        .into_client_request()
        .unwrap();
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (mut ws, resp) = tungstenite::connect(req).expect("the Foxglove server answers");
    assert_eq!(
        resp.headers()["Sec-WebSocket-Protocol"],
        "foxglove.websocket.v1"
    );
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let signals_id = loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                let c = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == SIGNALS_TOPIC);
                break c.expect("/rig/signals is advertised")["id"].clone();
            }
        }
    };
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": signals_id}]})
            .to_string(),
    ))
    .unwrap();
    let fields = signal_fields();
    let mut times: Vec<u64> = Vec::new();
    let end = Instant::now() + TIMEOUT;
    while times.len() < 20 {
        assert!(Instant::now() < end, "only {} idle signals", times.len());
        let Message::Binary(b) = ws.read().unwrap() else {
            continue;
        };
        assert_eq!(b[0], 1, "message data opcode");
        assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 1);
        let v: Value = serde_json::from_slice(&b[13..]).unwrap();
        for k in v.as_object().unwrap().keys() {
            assert!(fields.contains(k), "{k} is not in the schema: {v}");
        }
        for k in &fields {
            assert!(v[k].is_number(), "{k} missing: {v}");
        }
        times.push(u64::from_le_bytes(b[5..13].try_into().unwrap()));
    }
    // Each a cycle of its own, in order, on the frames' clock.
    assert!(times.windows(2).all(|w| w[0] < w[1]), "{times:?}");
    assert!(
        times[0] > 1_700_000_000_000_000_000,
        "log time {}",
        times[0]
    );
    let s: Value = serde_json::from_str(&http(port, "GET", "/status", None).1).unwrap();
    assert_eq!(s["plan"]["state"], "idle", "no plan was started");
    assert!(s["recording"].is_null(), "{}", s["recording"]);
}

/// A raw WebSocket handshake to the Foxglove port: the status line of the
/// answer (101 when let in). `path` carries the query; `extra` headers
/// end in CRLF.
fn handshake(fx: u16, path: &str, extra: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", fx)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n{extra}\r\n"
    )
    .unwrap();
    let mut buf = vec![0u8; 4096];
    let n = s.read(&mut buf).unwrap_or(0);
    let head = String::from_utf8_lossy(&buf[..n]).into_owned();
    head.lines().next().unwrap_or_default().to_string() + "\n" + &head
}

/// Foxglove live sits behind the same door as HTTP: the token on the URL,
/// an Origin of this daemon's own names (any web page the operator opens
/// must not read the rig live), a Host of this daemon, and the protocol.
#[test]
fn foxglove_live_lets_in_only_the_token_from_our_own_origins() {
    let r = SHORT.rig_dir(scratch("foxglove-door"), TOKEN, |_| {});
    let port = free_port();
    let fx = free_port();
    let fx_addr = format!("127.0.0.1:{fx}");
    let _d = virtual_daemon_with(&r, port, &["--foxglove", &fx_addr]);
    wait_listening(&r, port, TIMEOUT);
    let proto = "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n";
    let good = format!("/?token={TOKEN}");
    let cases = [
        (
            "no token",
            "/".to_string(),
            format!("Host: {fx_addr}\r\n{proto}"),
            "401",
        ),
        (
            "a wrong token",
            "/?token=foxglove-live-token-0124".to_string(),
            format!("Host: {fx_addr}\r\n{proto}"),
            "401",
        ),
        (
            "a foreign page",
            good.clone(),
            format!("Host: {fx_addr}\r\nOrigin: http://evil.example\r\n{proto}"),
            "403",
        ),
        (
            "a rebound name",
            good.clone(),
            format!("Host: evil.example:{fx}\r\n{proto}"),
            "421",
        ),
        (
            "no subprotocol",
            good.clone(),
            format!("Host: {fx_addr}\r\n"),
            "400",
        ),
        (
            "the dashboard's origin",
            good.clone(),
            format!("Host: {fx_addr}\r\nOrigin: http://127.0.0.1:{port}\r\n{proto}"),
            "101",
        ),
        (
            "a tool with no origin, the older protocol name",
            good.clone(),
            format!("Host: localhost:{fx}\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n"),
            "101",
        ),
    ];
    for (what, path, headers, want) in cases {
        let got = handshake(fx, &path, &headers);
        let status = got.lines().next().unwrap_or_default();
        assert!(
            status.split_whitespace().nth(1) == Some(want),
            "{what}: expected {want}, got:\n{got}"
        );
        if want != "101" {
            // The refusal says what was expected.
            assert!(
                got.contains("expected") || got.contains("not this daemon"),
                "{what}: {got}"
            );
        }
    }
}

/// Subscribers that never read: the plan runs to its end with no abort,
/// what they lose is counted in `/status` and `/metrics`, each is closed
/// once it has taken nothing for `daemon.idle_timeout_s`, the daemon's
/// memory stays bounded, and a client that does read gets its messages.
#[test]
fn silent_foxglove_subscribers_lose_messages_and_never_cost_the_rig() {
    const SILENT: usize = 200;
    let r = Plan {
        speeds: &[40.0],
        ..SHORT
    }
    .rig_dir(scratch("foxglove-silent"), TOKEN, |c| {
        c.daemon.authorised_connections = 256;
        c.daemon.idle_timeout_s = 5.0;
    });
    let port = free_port();
    let fx = free_port();
    let fx_addr = format!("127.0.0.1:{fx}");
    let d = virtual_daemon_with(&r, port, &["--auto-confirm", "--foxglove", &fx_addr]);
    wait_listening(&r, port, TIMEOUT);
    let connect = || {
        let mut req = format!("ws://{fx_addr}/?token={TOKEN}")
            .into_client_request()
            .unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        // A small receive window, as a client far away or stuck has.
        let tcp = std::net::TcpStream::connect(&fx_addr).unwrap();
        let small: libc::c_int = 4096;
        // SAFETY: setsockopt with a c_int on a socket this test owns.
        unsafe {
            libc::setsockopt(
                std::os::fd::AsRawFd::as_raw_fd(&tcp),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&small as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
        let (mut ws, _) = tungstenite::client(req, tungstenite::stream::MaybeTlsStream::Plain(tcp))
            .expect("the Foxglove server answers");
        let subs: Vec<Value> = (1..=5).map(|k| json!({"id": k, "channelId": k})).collect();
        ws.send(Message::text(
            json!({"op": "subscribe", "subscriptions": subs}).to_string(),
        ))
        .unwrap();
        ws
    };
    // Silent ones: subscribed to everything, never read again.
    let silent: Vec<_> = (0..SILENT).map(|_| connect()).collect();
    let rss_kb = |pid: u32| -> u64 {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap()
    };
    let rss_before = rss_kb(d.id());
    let (code, body) = http(port, "POST", "/plan/start", Some(TOKEN));
    assert_eq!(code, 200, "{body}");
    // And one that reads all along.
    let mut reader = connect();
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = reader.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let end = Instant::now() + TIMEOUT;
    let mut read = 0u64;
    let mut rss_max = rss_before;
    let status = loop {
        assert!(Instant::now() < end, "the plan did not end");
        for _ in 0..200 {
            if let Ok(Message::Binary(_)) = reader.read() {
                read += 1;
            }
        }
        rss_max = rss_max.max(rss_kb(d.id()));
        let s: Value = serde_json::from_str(&http(port, "GET", "/status", None).1).unwrap();
        if s["plan"]["state"] == "idle" && s["plan"]["runs_done"].as_u64() > Some(0) {
            break s;
        }
    };
    assert!(
        status["plan"]["last_abort"].is_null(),
        "the plan was aborted: {}",
        status["plan"]["last_abort"]
    );
    let fox = &status["foxglove"];
    assert!(
        fox["client_dropped"].as_u64().unwrap() > 0,
        "silent subscribers lost nothing? {fox}"
    );
    let (_, metrics) = http(port, "GET", "/metrics", None);
    let dropped_metric = metrics
        .lines()
        .find(|l| l.starts_with("chainrig_foxglove_client_dropped_total{"))
        .and_then(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no client_dropped metric:\n{metrics}"));
    assert!(dropped_metric > 0.0, "{metrics}");
    assert!(read > 1000, "the reading client got only {read} messages");
    // Each silent client is closed once it has taken nothing for 5 s.
    let end = Instant::now() + TIMEOUT;
    loop {
        let s: Value = serde_json::from_str(&http(port, "GET", "/status", None).1).unwrap();
        let held = s["connections"]["foxglove_authorised"].as_u64().unwrap();
        if held <= 1 {
            assert!(
                s["connections"]["timed_out"].as_u64().unwrap() >= SILENT as u64,
                "{}",
                s["connections"]
            );
            break;
        }
        assert!(Instant::now() < end, "{held} Foxglove clients still held");
        let _ = reader.read();
        std::thread::sleep(Duration::from_millis(200));
    }
    drop(silent);
    // A bound per client, not a queue that grows with what they miss.
    let grown_mb = (rss_max.saturating_sub(rss_before)) as f64 / 1024.0;
    assert!(
        grown_mb < 64.0,
        "the daemon grew {grown_mb:.1} MB with {SILENT} silent subscribers"
    );
    eprintln!(
        "{SILENT} silent subscribers: {} messages lost, {read} read by the one that reads, RSS +{grown_mb:.1} MB; control {}",
        fox["client_dropped"], status["control_timing"]
    );
}
