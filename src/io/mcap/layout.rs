//! The recording layout: encodings, topics, schema names and JSON Schemas
//! of a chainrig MCAP file, and the sizes of its record framing.

use std::sync::LazyLock;

use crate::core::analyse::RunResult;
use crate::core::events::TimedEvent;
use crate::core::pipeline::SignalPoint;
use crate::io::mcap::schemas::{
    json_schema_for, json_schema_text, numbers_may_be_null, schema_text,
};

/// Schema encoding of the CAN frame channels (`can_msgs/msg/Frame` as a ROS 2 message definition).
pub const FRAME_SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of the CAN frame channels.
pub const FRAME_MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding of the JSON channels.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of the JSON channels.
pub const JSON_MESSAGE_ENCODING: &str = "json";

/// Topic of the rig's events (`TimedEvent`, one JSON message each).
pub const EVENTS_TOPIC: &str = "/rig/events";
/// Topic of the run results computed while recording (`RunResult`).
pub const RESULTS_TOPIC: &str = "/rig/results";
/// Topic of the live signals (`SignalPoint`, about 100 Hz during a plan).
pub const SIGNALS_TOPIC: &str = "/rig/signals";

/// Schema name of `/rig/events`.
pub const EVENTS_SCHEMA_NAME: &str = "chainrig.Event";
/// Schema name of `/rig/results`.
pub const RESULTS_SCHEMA_NAME: &str = "chainrig.RunResult";
/// Schema name of `/rig/signals`.
pub const SIGNALS_SCHEMA_NAME: &str = "chainrig.Signals";

/// One JSON channel of a chainrig recording, as the writer registers it and
/// Foxglove live advertises it.
#[derive(Debug)]
pub struct JsonTopic {
    /// The channel's topic.
    pub topic: &'static str,
    /// Its schema's name.
    pub schema_name: &'static str,
    /// Its JSON Schema (draft 2020-12), generated from the message type.
    pub schema: String,
}

static JSON_TOPICS: LazyLock<[JsonTopic; 3]> = LazyLock::new(|| {
    let mut results = json_schema_for::<RunResult>("chainrig run result");
    numbers_may_be_null(&mut results);
    [
        JsonTopic {
            topic: EVENTS_TOPIC,
            schema_name: EVENTS_SCHEMA_NAME,
            schema: json_schema_text::<TimedEvent>("chainrig rig event"),
        },
        JsonTopic {
            topic: RESULTS_TOPIC,
            schema_name: RESULTS_SCHEMA_NAME,
            schema: schema_text(&results),
        },
        JsonTopic {
            topic: SIGNALS_TOPIC,
            schema_name: SIGNALS_SCHEMA_NAME,
            schema: json_schema_text::<SignalPoint>("chainrig signals"),
        },
    ]
});

/// Every JSON channel a chainrig recording may have (the CAN frames'
/// channels aside), with the schema it carries.
pub fn json_topics() -> &'static [JsonTopic] {
    JSON_TOPICS.as_slice()
}

/// `topic`'s channel, if it is one of [`json_topics`].
pub fn json_topic(topic: &str) -> Option<&'static JsonTopic> {
    json_topics().iter().find(|t| t.topic == topic)
}

/// Record opcode and length that precede every record body.
pub(super) const RECORD_PREFIX: u64 = 9;
/// channel_id, sequence, log_time, publish_time.
pub(super) const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;
