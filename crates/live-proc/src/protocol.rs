//! The Foxglove WebSocket protocol, as much of it as a read-only server speaks (`foxglove.sdk.v1`,
//! the same messages as the older `foxglove.websocket.v1`): `serverInfo`, `advertise` and `status`
//! from the server, `subscribe` and `unsubscribe` from a client, and the binary `messageData`
//! frame. Pure: text and bytes in, text and bytes out.

use ipc_types::live_link::{Channel, Level};
use serde::Deserialize;
use serde_json::json;

/// The subprotocols accepted, most preferred first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// The subprotocol to answer with, of those a client offered (`Sec-WebSocket-Protocol`, comma
/// separated, possibly in several headers), if any is ours.
pub fn negotiate<'a>(offered: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    let offered: Vec<&str> = offered
        .into_iter()
        .flat_map(|h| h.split(','))
        .map(str::trim)
        .collect();
    SUBPROTOCOLS.into_iter().find(|p| offered.contains(p))
}

/// `serverInfo`: the server's name, no capability (a client can only subscribe), and `metadata`.
pub fn server_info(
    name: &str,
    session: &str,
    metadata: &serde_json::Map<String, serde_json::Value>,
) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": metadata,
        "sessionId": session,
    })
    .to_string()
}

/// `advertise` of every channel (each schema already as the protocol carries it).
pub fn advertise(channels: &[Channel]) -> String {
    let channels: Vec<serde_json::Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": c.encoding,
                "schemaName": c.schema_name,
                "schemaEncoding": c.schema_encoding,
                "schema": c.schema,
            })
        })
        .collect();
    json!({"op": "advertise", "channels": channels}).to_string()
}

/// `status`: a line a Foxglove user sees in the app.
pub fn status(level: Level, message: &str, id: &str) -> String {
    json!({"op": "status", "level": level as u8, "message": message, "id": id}).to_string()
}

/// The binary `messageData` frame: opcode 1, the subscription id, the log time (ns), the payload.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::with_capacity(13 + payload.len());
    b.push(1);
    b.extend_from_slice(&subscription.to_le_bytes());
    b.extend_from_slice(&log_time_ns.to_le_bytes());
    b.extend_from_slice(payload);
    b
}

/// What a client asked.
#[derive(Debug, PartialEq, Eq)]
pub enum Request {
    /// (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u32)>),
    Unsubscribe(Vec<u32>),
    /// Anything else (another op, or text that is not one): ignored.
    Other,
}

#[derive(Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum Incoming {
    Subscribe {
        subscriptions: Vec<Sub>,
    },
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

#[derive(Deserialize)]
struct Sub {
    id: u32,
    #[serde(rename = "channelId")]
    channel_id: u32,
}

/// A client's text message, read (its size is bounded before it gets here).
pub fn parse(text: &str) -> Request {
    match serde_json::from_str::<Incoming>(text) {
        Ok(Incoming::Subscribe { subscriptions }) => Request::Subscribe(
            subscriptions
                .into_iter()
                .map(|s| (s.id, s.channel_id))
                .collect(),
        ),
        Ok(Incoming::Unsubscribe { subscription_ids }) => Request::Unsubscribe(subscription_ids),
        Err(_) => Request::Other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sdk_subprotocol_is_preferred_and_a_foreign_one_refused() {
        assert_eq!(
            negotiate(["foxglove.websocket.v1, foxglove.sdk.v1"]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(
            negotiate(["x", "foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(negotiate(["foxglove.sdk.v1.1x", "chat"]), None);
        assert_eq!(negotiate([]), None);
    }

    #[test]
    fn requests_are_read_and_anything_else_ignored() {
        assert_eq!(
            parse(r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2}]}"#),
            Request::Subscribe(vec![(7, 2)])
        );
        assert_eq!(
            parse(r#"{"op":"unsubscribe","subscriptionIds":[7,8]}"#),
            Request::Unsubscribe(vec![7, 8])
        );
        for junk in [
            "",
            "{}",
            "[1]",
            r#"{"op":"advertise","channels":[]}"#,
            "\u{1b}[2J",
        ] {
            assert_eq!(parse(junk), Request::Other, "{junk:?}");
        }
    }

    #[test]
    fn a_message_frame_is_opcode_subscription_time_payload() {
        let b = message_data(0x0102_0304, 0x1122_3344_5566_7788, b"xy");
        assert_eq!(b[0], 1);
        assert_eq!(&b[1..5], &[4, 3, 2, 1]);
        assert_eq!(
            u64::from_le_bytes(b[5..13].try_into().unwrap()),
            0x1122_3344_5566_7788
        );
        assert_eq!(&b[13..], b"xy");
    }

    #[test]
    fn every_channel_is_advertised_with_its_schema_as_given() {
        let a: serde_json::Value = serde_json::from_str(&advertise(&[
            Channel::new(1, "/t", ("protobuf", "s", "protobuf"), &[0xde, 0xad]),
            Channel::new(2, "/j", ("json", "j", "jsonschema"), b"{}"),
        ]))
        .unwrap();
        assert_eq!(a["op"], "advertise");
        assert_eq!(a["channels"][0]["schema"], "3q0=");
        assert_eq!(a["channels"][0]["schemaName"], "s");
        assert_eq!(a["channels"][1]["schema"], "{}");
        assert_eq!(a["channels"][1]["id"], 2);
    }
}
