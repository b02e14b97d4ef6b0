//! The link between the supervisor's recorder and the live view's process (`live-proc`): one
//! `SOCK_SEQPACKET` socket pair, each datagram one message. The kernel keeps each message whole, and a
//! send that would wait is refused whole, so the recorder never waits on the viewer and never leaves
//! half a message behind. The supervisor sends [`Init`] first, then frames, then the run's last word
//! ([`Message::End`]); the live view answers the end with what its server did ([`ServerCounts`]).
//! The live view's listening socket is its descriptor [`LISTEN_FD`], the link [`LINK_FD`].

use serde::{Deserialize, Serialize};

/// The live view's listening TCP socket, bound by the supervisor (a port in use fails before
/// anything starts), as the live view inherits it.
pub const LISTEN_FD: i32 = 3;
/// The live view's end of the link, as it inherits it.
pub const LINK_FD: i32 = 4;
/// The largest message on the link (the [`Init`], with every channel's schema, is the largest).
pub const MAX_MESSAGE: usize = 192 << 10;
/// How long the end of the run gives the live view's clients to get their last word and close
/// frame, ms; the supervisor waits this and a margin for the live view's counts.
pub const CLOSE_GRACE_MS: u64 = 300;

/// A `status` line's level, as the Foxglove protocol numbers them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info = 0,
    Warning = 1,
    Error = 2,
}

impl Level {
    fn from_u8(b: u8) -> Option<Level> {
        [Level::Info, Level::Warning, Level::Error]
            .into_iter()
            .find(|l| *l as u8 == b)
    }
}

/// One channel the live view advertises.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    /// The messages' encoding: `protobuf` or `json`.
    pub encoding: String,
    pub schema_name: String,
    /// `protobuf` or `jsonschema`.
    pub schema_encoding: String,
    /// The schema as the protocol carries it: base64 for `protobuf`, the text for `jsonschema`.
    pub schema: String,
}

impl Channel {
    /// Channel `id` of `topic`, its schema `schema` in `schema_encoding` (encoded as the protocol
    /// carries it).
    pub fn new(
        id: u32,
        topic: &str,
        (encoding, schema_name, schema_encoding): (&str, &str, &str),
        schema: &[u8],
    ) -> Channel {
        use base64::Engine as _;
        let schema = match schema_encoding {
            "protobuf" => base64::engine::general_purpose::STANDARD.encode(schema),
            _ => String::from_utf8_lossy(schema).into_owned(),
        };
        Channel {
            id,
            topic: topic.into(),
            encoding: encoding.into(),
            schema_name: schema_name.into(),
            schema_encoding: schema_encoding.into(),
            schema,
        }
    }
}

/// What the live view serves, sent first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Init {
    /// Every channel of the recording, in the recorder's order (a frame names its index here).
    pub channels: Vec<Channel>,
    /// The run's metadata, in the server's `serverInfo`.
    pub metadata: serde_json::Map<String, serde_json::Value>,
    /// Connections served at once (as many more may be in their handshake).
    pub max_clients: usize,
    /// The channel (index) whose messages so far a client gets when it subscribes (the events).
    #[serde(default)]
    pub kept_for_late: Option<usize>,
}

/// What the live view's server did, counted as it went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServerCounts {
    /// Connections accepted.
    pub accepted: u64,
    /// Connections closed at once: the handshake or client limit was reached.
    pub refused: u64,
    /// Handshakes that did not finish in time.
    pub handshake_timeouts: u64,
    /// Handshakes that failed (not WebSocket, no Foxglove subprotocol, too large).
    pub handshake_failures: u64,
    /// Clients served (their handshake done).
    pub served: u64,
    /// Messages a slow client did not get (its backlog overran), summed over the clients.
    pub dropped: u64,
    /// Accept errors (such as no descriptor left); the listener went on.
    pub accept_errors: u64,
}

/// One message on the link.
#[derive(Debug, PartialEq)]
pub enum Message<'a> {
    Init(Init),
    /// A recorded message for the clients: its channel (index in [`Init::channels`]), its log time
    /// (ns since the epoch) and its bytes.
    Frame {
        channel: u16,
        log_time: u64,
        data: &'a [u8],
    },
    /// The run's last word to every client; the server closes.
    End {
        level: Level,
        text: &'a str,
    },
    /// The live view's answer to the end.
    Counts(ServerCounts),
}

const INIT: u8 = 0;
const FRAME: u8 = 1;
const END: u8 = 2;
const COUNTS: u8 = 3;
const FRAME_HEADER: usize = 11;

/// A message that is not one.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("an empty message")]
    Empty,
    #[error("a message of unknown kind {0}")]
    Kind(u8),
    #[error("a frame of {0} bytes, shorter than its header")]
    ShortFrame(usize),
    #[error("an end of unknown level {0}")]
    Level(u8),
    #[error("an end whose text is not UTF-8")]
    Text(#[source] std::str::Utf8Error),
    #[error("an unreadable init or counts")]
    Json(#[source] serde_json::Error),
}

/// `msg` as one datagram, in `buf` (cleared first: the recorder reuses one buffer).
pub fn encode(msg: &Message, buf: &mut Vec<u8>) {
    buf.clear();
    match msg {
        Message::Init(init) => {
            buf.push(INIT);
            // A map of strings and numbers: serializing it cannot fail.
            let _ = serde_json::to_writer(&mut *buf, init);
        }
        Message::Frame {
            channel,
            log_time,
            data,
        } => {
            buf.push(FRAME);
            buf.extend_from_slice(&channel.to_le_bytes());
            buf.extend_from_slice(&log_time.to_le_bytes());
            buf.extend_from_slice(data);
        }
        Message::End { level, text } => {
            buf.push(END);
            buf.push(*level as u8);
            buf.extend_from_slice(text.as_bytes());
        }
        Message::Counts(c) => {
            buf.push(COUNTS);
            let _ = serde_json::to_writer(&mut *buf, c);
        }
    }
}

/// The message `bytes` hold.
pub fn decode(bytes: &[u8]) -> Result<Message<'_>, LinkError> {
    let (&kind, rest) = bytes.split_first().ok_or(LinkError::Empty)?;
    match kind {
        INIT => Ok(Message::Init(
            serde_json::from_slice(rest).map_err(LinkError::Json)?,
        )),
        FRAME => {
            if bytes.len() < FRAME_HEADER {
                return Err(LinkError::ShortFrame(bytes.len()));
            }
            let (channel, rest) = rest.split_at(2);
            let (time, data) = rest.split_at(8);
            Ok(Message::Frame {
                channel: u16::from_le_bytes([channel[0], channel[1]]),
                log_time: u64::from_le_bytes(
                    time.try_into()
                        .map_err(|_| LinkError::ShortFrame(bytes.len()))?,
                ),
                data,
            })
        }
        END => {
            let (&level, text) = rest.split_first().ok_or(LinkError::Empty)?;
            Ok(Message::End {
                level: Level::from_u8(level).ok_or(LinkError::Level(level))?,
                text: std::str::from_utf8(text).map_err(LinkError::Text)?,
            })
        }
        COUNTS => Ok(Message::Counts(
            serde_json::from_slice(rest).map_err(LinkError::Json)?,
        )),
        k => Err(LinkError::Kind(k)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(m: &Message) {
        let mut buf = Vec::new();
        encode(m, &mut buf);
        assert_eq!(&decode(&buf).unwrap(), m);
    }

    #[test]
    fn every_message_comes_back_as_it_went() {
        let mut metadata = serde_json::Map::new();
        metadata.insert("run".into(), "r1".into());
        round_trip(&Message::Init(Init {
            channels: vec![Channel::new(
                1,
                "/t",
                ("protobuf", "s", "protobuf"),
                &[0xde, 0xad],
            )],
            metadata,
            max_clients: 3,
            kept_for_late: Some(0),
        }));
        round_trip(&Message::Frame {
            channel: 4,
            log_time: 0x1122_3344_5566_7788,
            data: b"xyz",
        });
        round_trip(&Message::Frame {
            channel: 0,
            log_time: 1,
            data: b"",
        });
        round_trip(&Message::End {
            level: Level::Error,
            text: "SAFE STOP: é",
        });
        round_trip(&Message::Counts(ServerCounts {
            served: 2,
            dropped: 7,
            ..ServerCounts::default()
        }));
    }

    #[test]
    fn a_protobuf_schema_is_base64_and_a_json_schema_text() {
        let p = Channel::new(1, "/t", ("protobuf", "s", "protobuf"), &[0xde, 0xad]);
        assert_eq!(p.schema, "3q0=");
        let j = Channel::new(2, "/j", ("json", "s", "jsonschema"), b"{}");
        assert_eq!(j.schema, "{}");
    }

    #[test]
    fn what_is_not_a_message_is_refused_with_the_reason() {
        assert!(matches!(decode(b""), Err(LinkError::Empty)));
        assert!(matches!(decode(&[9, 1]), Err(LinkError::Kind(9))));
        assert!(matches!(
            decode(&[FRAME, 0, 0, 1]),
            Err(LinkError::ShortFrame(4))
        ));
        assert!(matches!(decode(&[END, 7, b'a']), Err(LinkError::Level(7))));
        assert!(matches!(decode(&[END, 0, 0xff]), Err(LinkError::Text(_))));
        assert!(matches!(decode(&[INIT, b'{']), Err(LinkError::Json(_))));
    }
}
