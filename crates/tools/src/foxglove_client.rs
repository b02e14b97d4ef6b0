//! A client of the live view (`supervisor run --live`): the Foxglove WebSocket protocol
//! (`foxglove.sdk.v1`) spoken with tungstenite, independently of the server's SDK. It subscribes to
//! every channel as it is advertised and hands each message over as (topic, log time, JSON: a
//! protobuf channel decoded through its advertised descriptor). Used by `supervisor top`, the
//! bench's live client and the system tests.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::time::Duration;

use serde_json::{Value, json};

use crate::ToolError;
use report_format::Decoder;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The subprotocol the foxglove SDK's server speaks.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// What one read brought.
#[derive(Debug)]
pub enum Received {
    /// A message of a subscribed channel: its topic, log time (ns since the epoch) and JSON.
    Message(String, u64, Value),
    /// A control message (serverInfo, advertise, ...) as sent.
    Control(Value),
    /// Nothing within the read timeout.
    Nothing,
    /// The server closed the connection (the run ended).
    Closed,
}

/// A connected client.
pub struct Client {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    /// Subscription id -> topic, and its decoder (None: a schema it could not read).
    topics: BTreeMap<u32, (String, Option<Decoder>)>,
    /// The server's close frame (code and reason), once it came; None also for a connection that
    /// dropped without one (1006).
    pub close: Option<(u16, String)>,
}

impl Client {
    /// Connects to `ws://addr` (reads wait at most `timeout`).
    pub fn connect(addr: &str, timeout: Duration) -> Result<Client, ToolError> {
        let connect = |e: tungstenite::Error| ToolError::Connect {
            addr: addr.to_string(),
            source: Box::new(e),
        };
        let mut req = format!("ws://{addr}")
            .into_client_request()
            .map_err(connect)?;
        let proto = SUBPROTOCOL.parse().expect("a valid header value");
        req.headers_mut().insert("Sec-WebSocket-Protocol", proto);
        let (mut ws, resp) = tungstenite::connect(req).map_err(connect)?;
        let agreed = resp.headers().get("Sec-WebSocket-Protocol");
        if agreed.is_none_or(|p| p != SUBPROTOCOL) {
            return Err(ToolError::Protocol {
                addr: addr.to_string(),
            });
        }
        if let MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(timeout))
                .map_err(|source| ToolError::Socket {
                    addr: addr.to_string(),
                    source,
                })?;
        }
        Ok(Client {
            ws,
            topics: BTreeMap::new(),
            close: None,
        })
    }

    /// Reads one frame (subscribing to what an advertise names).
    pub fn read(&mut self) -> Received {
        let msg = match self.ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Received::Nothing;
            }
            Err(_) => return Received::Closed,
        };
        match msg {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap_or_default();
                if v["op"] == "advertise" {
                    self.subscribe(&v);
                }
                Received::Control(v)
            }
            Message::Binary(b) if b.len() >= 13 && b[0] == 1 => {
                let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
                let mut t = [0u8; 8];
                t.copy_from_slice(&b[5..13]);
                let (topic, v) = match self.topics.get(&sub) {
                    Some((topic, d)) => {
                        let v = d.as_ref().and_then(|d| d.decode(&b[13..]));
                        (topic.clone(), v.unwrap_or_default())
                    }
                    None => Default::default(),
                };
                Received::Message(topic, u64::from_le_bytes(t), v)
            }
            Message::Close(frame) => {
                self.close = frame.map(|f| (u16::from(f.code), f.reason.to_string()));
                Received::Closed
            }
            _ => Received::Nothing,
        }
    }

    fn subscribe(&mut self, advertise: &Value) {
        let mut subs = Vec::new();
        for c in advertise["channels"].as_array().into_iter().flatten() {
            let id = self.topics.len() as u32 + 1;
            let topic = c["topic"].as_str().unwrap_or_default().to_string();
            self.topics.insert(id, (topic, decoder_of(c)));
            subs.push(json!({"id": id, "channelId": c["id"]}));
        }
        let msg = json!({"op": "subscribe", "subscriptions": subs});
        let _ = self.ws.send(Message::text(msg.to_string()));
    }
}

/// The decoder of an advertised channel (a protobuf schema is base64 on the wire).
fn decoder_of(channel: &Value) -> Option<Decoder> {
    use base64::Engine as _;
    let s = |k: &str| channel[k].as_str().unwrap_or_default();
    let schema = match s("schemaEncoding") {
        "protobuf" => base64::engine::general_purpose::STANDARD
            .decode(s("schema"))
            .ok()?,
        _ => s("schema").as_bytes().to_vec(),
    };
    Decoder::new(s("schemaName"), s("schemaEncoding"), &schema).ok()
}

/// The address a run printed for its live view (`live view on ws://ADDR`), from its stderr.
pub fn address_in(stderr: &str) -> Option<String> {
    let at = stderr.find("live view on ws://")? + "live view on ws://".len();
    stderr[at..].split_whitespace().next().map(str::to_string)
}
