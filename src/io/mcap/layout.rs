//! The recording layout: encodings, topics, schema names and JSON Schemas
//! of a chainrig MCAP file, and the sizes of its record framing.

/// Schema encoding of the CAN frame channels (`can_msgs/msg/Frame` as a ROS 2 message definition).
pub const FRAME_SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of the CAN frame channels.
pub const FRAME_MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding of the JSON channels.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of the JSON channels.
pub const JSON_MESSAGE_ENCODING: &str = "json";

/// Topic of the rig's events (`RigEvent`, one JSON message each).
pub const EVENTS_TOPIC: &str = "/rig/events";
/// Topic of the run results computed while recording (`RunResult`).
pub const RESULTS_TOPIC: &str = "/rig/results";
/// Topic of the live signals (`SignalPoint`, about 100 Hz).
pub const SIGNALS_TOPIC: &str = "/rig/signals";

/// Schema name of `/rig/events`.
pub const EVENTS_SCHEMA_NAME: &str = "chainrig.Event";
/// Schema name of `/rig/results`.
pub const RESULTS_SCHEMA_NAME: &str = "chainrig.RunResult";
/// Schema name of `/rig/signals`.
pub const SIGNALS_SCHEMA_NAME: &str = "chainrig.Signals";

/// Deliberately loose: the event vocabulary grows with the test plan, and a
/// recording must never be rejected by its own schema.
pub const EVENTS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig rig event",
  "description": "Plan start/end, condition, run start/end, steady reached, faults, operator prompts.",
  "type": "object",
  "properties": {
    "type": { "type": "string", "description": "event kind, e.g. plan_start, run_start, steady_reached, fault, prompt" },
    "t_ns": { "type": "integer", "minimum": 0, "description": "event time, ns since the Unix epoch, on the frame time base" },
    "message": { "type": "string", "description": "human-readable text" }
  },
  "required": ["type"],
  "additionalProperties": true
}"#;

/// JSON Schema of `/rig/results`: loose, like the events'.
pub const RESULTS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig run result",
  "description": "One run's result as computed while recording.",
  "type": "object",
  "properties": {
    "type": { "type": "string" },
    "t_ns": { "type": "integer", "minimum": 0 },
    "efficiency": { "type": "number", "description": "energy ratio over the steady window" },
    "valid": { "type": "boolean" }
  },
  "additionalProperties": true
}"#;

/// The fields as the messages carry them, flat (`SignalPoint`), so that
/// Foxglove's Plot panel, which reads the schema to offer paths, offers the
/// paths that exist.
pub const SIGNALS_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "chainrig decoded signals",
  "description": "Tared, bearing-corrected sprocket values, decimated to about 100 Hz.",
  "type": "object",
  "properties": {
    "t_session_s": { "type": "number", "description": "seconds since the session's first frame (the message's log time is absolute)" },
    "torque_in_nm": { "type": "number" },
    "torque_out_nm": { "type": "number" },
    "speed_in_rpm": { "type": "number" },
    "speed_out_rpm": { "type": "number" },
    "power_in_w": { "type": "number" },
    "power_out_w": { "type": "number" },
    "efficiency": { "type": "number", "description": "causal 10 Hz Butterworth of P_out / P_in, as a ratio" }
  },
  "required": ["t_session_s", "torque_in_nm", "torque_out_nm", "speed_in_rpm", "speed_out_rpm", "power_in_w", "power_out_w", "efficiency"],
  "additionalProperties": false
}"#;

pub(super) const KNOWN_JSON_TOPICS: [(&str, &str, &str); 3] = [
    (EVENTS_TOPIC, EVENTS_SCHEMA_NAME, EVENTS_JSON_SCHEMA),
    (RESULTS_TOPIC, RESULTS_SCHEMA_NAME, RESULTS_JSON_SCHEMA),
    (SIGNALS_TOPIC, SIGNALS_SCHEMA_NAME, SIGNALS_JSON_SCHEMA),
];

/// Record opcode and length that precede every record body.
pub(super) const RECORD_PREFIX: u64 = 9;
/// channel_id, sequence, log_time, publish_time.
pub(super) const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;
