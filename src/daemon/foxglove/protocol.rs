//! The Foxglove WebSocket protocol (v1), as much of it as a read-only live
//! source needs: the server's `serverInfo`, `advertise` and `status`, the
//! client's `subscribe` and `unsubscribe`, and binary message data (opcode
//! 1: subscription id, log time, payload). Pure: text and bytes in and out.

use serde::{Deserialize, Serialize};

/// The subprotocols a client may ask for, the newest name first: the SDK's
/// and the original `ws-protocol`'s, which carry the same v1 messages.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// Binary opcode of a message-data frame.
pub const MESSAGE_DATA: u8 = 0x01;

/// One channel as advertised.
#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub encoding: &'static str,
    pub schema_name: &'static str,
    pub schema: &'static str,
    pub schema_encoding: &'static str,
}

#[derive(Serialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ServerMessage<'a> {
    #[serde(rename_all = "camelCase")]
    ServerInfo {
        name: &'a str,
        capabilities: [&'a str; 0],
        supported_encodings: [&'a str; 0],
        metadata: std::collections::BTreeMap<&'a str, &'a str>,
        session_id: &'a str,
    },
    Advertise {
        channels: &'a [Channel],
    },
    Status {
        level: u8,
        message: &'a str,
    },
}

fn text(m: &ServerMessage<'_>) -> String {
    serde_json::to_string(m).expect("server messages serialise")
}

/// `serverInfo`: a source with no capabilities beyond publishing.
pub fn server_info(name: &str, session_id: &str) -> String {
    text(&ServerMessage::ServerInfo {
        name,
        capabilities: [],
        supported_encodings: [],
        metadata: Default::default(),
        session_id,
    })
}

pub fn advertise(channels: &[Channel]) -> String {
    text(&ServerMessage::Advertise { channels })
}

/// A `status` message: 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    text(&ServerMessage::Status { level, message })
}

/// What a client asks.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ClientMessage {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Subscription {
    pub id: u32,
    pub channel_id: u32,
}

/// A client's text message; `Err` names what was wrong, for a status
/// reply. Operations a read-only source does not offer are refused.
pub fn parse_client(text: &str) -> Result<ClientMessage, String> {
    serde_json::from_str(text).map_err(|e| {
        let op = serde_json::from_str::<serde_json::Value>(text)
            .ok()
            .and_then(|v| v.get("op").and_then(|o| o.as_str()).map(str::to_owned));
        match op {
            Some(op) if op != "subscribe" && op != "unsubscribe" => {
                format!("operation \"{op}\" is not offered: this server only publishes")
            }
            _ => format!("expected a subscribe or unsubscribe message: {e}"),
        }
    })
}

/// A message-data frame for subscription `sub`.
pub fn message_data(sub: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::with_capacity(13 + payload.len());
    b.push(MESSAGE_DATA);
    b.extend_from_slice(&sub.to_le_bytes());
    b.extend_from_slice(&log_time_ns.to_le_bytes());
    b.extend_from_slice(payload);
    b
}

/// The subprotocol to answer with, from what the client offered (comma
/// lists in one or more headers), preferring the newest name.
pub fn choose_subprotocol<'a>(offered: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    let offered: Vec<&str> = offered
        .into_iter()
        .flat_map(|h| h.split(','))
        .map(str::trim)
        .collect();
    SUBPROTOCOLS.into_iter().find(|p| offered.contains(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_have_the_protocols_shape() {
        let info: serde_json::Value = serde_json::from_str(&server_info("chainrig", "s1")).unwrap();
        assert_eq!(
            info,
            serde_json::json!({"op": "serverInfo", "name": "chainrig", "capabilities": [],
                "supportedEncodings": [], "metadata": {}, "sessionId": "s1"})
        );
        let ad: serde_json::Value = serde_json::from_str(&advertise(&[Channel {
            id: 3,
            topic: "/rig/events".into(),
            encoding: "json",
            schema_name: "chainrig.RigEvent",
            schema: "{}",
            schema_encoding: "jsonschema",
        }]))
        .unwrap();
        assert_eq!(
            ad,
            serde_json::json!({"op": "advertise", "channels": [{"id": 3, "topic": "/rig/events",
                "encoding": "json", "schemaName": "chainrig.RigEvent", "schema": "{}",
                "schemaEncoding": "jsonschema"}]})
        );
        let st: serde_json::Value = serde_json::from_str(&status(1, "slow")).unwrap();
        assert_eq!(
            st,
            serde_json::json!({"op": "status", "level": 1, "message": "slow"})
        );
        assert_eq!(
            message_data(0x0102_0304, 0x1122_3344_5566_7788, b"ab"),
            [
                1, 4, 3, 2, 1, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, b'a', b'b'
            ]
        );
    }

    #[test]
    fn client_messages_parse_and_others_are_refused_by_name() {
        assert_eq!(
            parse_client(r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":4}]}"#),
            Ok(ClientMessage::Subscribe {
                subscriptions: vec![Subscription {
                    id: 1,
                    channel_id: 4
                }]
            })
        );
        assert_eq!(
            parse_client(r#"{"op":"unsubscribe","subscriptionIds":[1,2]}"#),
            Ok(ClientMessage::Unsubscribe {
                subscription_ids: vec![1, 2]
            })
        );
        let e = parse_client(r#"{"op":"advertise","channels":[]}"#).unwrap_err();
        assert!(e.contains("\"advertise\" is not offered"), "{e}");
        let e = parse_client("not json").unwrap_err();
        assert!(e.starts_with("expected a subscribe"), "{e}");
    }

    #[test]
    fn the_newest_offered_subprotocol_is_chosen() {
        assert_eq!(
            choose_subprotocol(["foxglove.websocket.v1, foxglove.sdk.v1"]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(
            choose_subprotocol(["foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(choose_subprotocol(["foxglove.sdk.v1.1"]), None);
        assert_eq!(choose_subprotocol([]), None);
    }
}
