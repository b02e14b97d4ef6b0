//! The live view's WebSocket server, bounded in every way another local user (or the network, with
//! `--live 0.0.0.0:PORT`) could strain it: at most `max_clients` connections in their handshake and
//! as many served, any more closed the moment they are accepted; a handshake has
//! [`HANDSHAKE_TIMEOUT`] to finish (tungstenite bounds its headers to 64 KiB); a client's message or
//! frame is at most [`MAX_CLIENT_MESSAGE`] bytes; each client's backlog is the broadcast channel's
//! bounded ring, whose overrun is counted as that client's drops; an accept error (no descriptor
//! left) never ends the listener. At the end every served client gets the run's last word (a status)
//! and a close frame with code 1000, for at most [`CLOSE_GRACE`]; then every task is dropped, so no
//! client, connected or half-open, delays the end of a run. Runs on the live view's one-thread tokio
//! runtime (see `main`).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use futures_util::{SinkExt as _, StreamExt as _};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, broadcast, watch};
use tokio::task::JoinSet;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::protocol::frame::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::{Message, http};

use ipc_types::live_link::{CLOSE_GRACE_MS, Level, ServerCounts};

use crate::backlog::Backlog;
use crate::protocol::{self, Request as Asked};

/// How long a connection may take to complete its WebSocket handshake.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
/// The largest message or frame a client may send (its requests are a few hundred bytes).
pub const MAX_CLIENT_MESSAGE: usize = 64 << 10;
/// How long the end of the run waits for the clients to get their last word and close frame.
pub const CLOSE_GRACE: Duration = Duration::from_millis(CLOSE_GRACE_MS);
/// How long the listener waits after an accept error (no descriptor left) before it tries again.
const ACCEPT_RETRY: Duration = Duration::from_millis(100);

/// One message for the clients: its channel (index), its number on the link, log time (ns since the
/// epoch) and bytes.
pub struct Frame {
    pub channel: usize,
    pub seq: u64,
    pub log_time: u64,
    pub data: Arc<[u8]>,
}

/// The run's last word to every client.
#[derive(Clone, Debug)]
pub struct End {
    pub level: Level,
    pub text: String,
    /// The supervisor is gone without a last word (killed): the close frame says so (1011).
    pub lost: bool,
}

/// What the server did, counted as it goes.
#[derive(Debug, Default)]
pub struct Counters {
    /// Connections accepted.
    pub accepted: AtomicU64,
    /// Connections closed at once: the handshake or client limit was reached.
    pub refused: AtomicU64,
    /// Handshakes that did not finish in time.
    pub handshake_timeouts: AtomicU64,
    /// Handshakes that failed (not WebSocket, no Foxglove subprotocol, too large).
    pub handshake_failures: AtomicU64,
    /// Clients served (their handshake done).
    pub served: AtomicU64,
    /// Messages a slow client did not get (its backlog overran), summed over the clients.
    pub dropped: AtomicU64,
    /// Accept errors (such as no descriptor left); the listener went on.
    pub accept_errors: AtomicU64,
}

impl Counters {
    /// What they say now.
    pub fn snapshot(&self) -> ServerCounts {
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ServerCounts {
            accepted: n(&self.accepted),
            refused: n(&self.refused),
            handshake_timeouts: n(&self.handshake_timeouts),
            handshake_failures: n(&self.handshake_failures),
            served: n(&self.served),
            dropped: n(&self.dropped),
            accept_errors: n(&self.accept_errors),
        }
    }
}

fn add(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

/// What every connection of the server shares.
pub struct Shared {
    pub server_info: String,
    pub advertise: String,
    /// The advertised channels' ids, by channel index.
    pub channel_ids: Vec<u32>,
    pub max_clients: usize,
    pub counters: Counters,
    /// The events so far, for a client that subscribes late.
    pub backlog: Arc<Backlog>,
}

/// Accepts until the run's end is said on `end`, then gives the clients their last word.
pub async fn serve(
    listener: TcpListener,
    shared: Arc<Shared>,
    frames: broadcast::Sender<Arc<Frame>>,
    mut end: watch::Receiver<Option<End>>,
) {
    let handshaking = Arc::new(Semaphore::new(shared.max_clients));
    let clients = Arc::new(Semaphore::new(shared.max_clients));
    let mut tasks = JoinSet::new();
    loop {
        tokio::select! {
            _ = end.changed() => break,
            Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
            accepted = listener.accept() => match accepted {
                Ok((sock, _peer)) => {
                    add(&shared.counters.accepted, 1);
                    match handshaking.clone().try_acquire_owned() {
                        Ok(permit) if clients.available_permits() > 0 => {
                            let c = Connection {
                                shared: shared.clone(),
                                frames: frames.clone(),
                                end: end.clone(),
                                clients: clients.clone(),
                            };
                            tasks.spawn(c.run(sock, permit));
                        }
                        _ => add(&shared.counters.refused, 1),
                    }
                }
                Err(_) => {
                    add(&shared.counters.accept_errors, 1);
                    tokio::time::sleep(ACCEPT_RETRY).await;
                }
            },
        }
    }
    drop(listener);
    let closing = async { while tasks.join_next().await.is_some() {} };
    let _ = tokio::time::timeout(CLOSE_GRACE, closing).await;
    tasks.abort_all();
}

/// One accepted connection.
struct Connection {
    shared: Arc<Shared>,
    frames: broadcast::Sender<Arc<Frame>>,
    end: watch::Receiver<Option<End>>,
    clients: Arc<Semaphore>,
}

type Ws = tokio_tungstenite::WebSocketStream<TcpStream>;

impl Connection {
    async fn run(mut self, sock: TcpStream, handshaking: OwnedSemaphorePermit) {
        let _ = sock.set_nodelay(true);
        let Some(mut ws) = self.handshake(sock).await else {
            return;
        };
        drop(handshaking);
        let Ok(_slot) = self.clients.clone().try_acquire_owned() else {
            add(&self.shared.counters.refused, 1);
            let _ = close(&mut ws, CloseCode::Again, "too many clients").await;
            return;
        };
        add(&self.shared.counters.served, 1);
        // Subscribed after the handshake: a client's backlog begins with its first message.
        let rx = self.frames.subscribe();
        let greeting = [
            self.shared.server_info.clone(),
            self.shared.advertise.clone(),
        ];
        for text in greeting {
            if ws.send(Message::text(text)).await.is_err() {
                return;
            }
        }
        self.serve(ws, rx).await;
    }

    /// The WebSocket handshake with a Foxglove subprotocol, within [`HANDSHAKE_TIMEOUT`].
    async fn handshake(&self, sock: TcpStream) -> Option<Ws> {
        let config = WebSocketConfig::default()
            .max_message_size(Some(MAX_CLIENT_MESSAGE))
            .max_frame_size(Some(MAX_CLIENT_MESSAGE));
        let negotiate = |req: &Request, mut resp: Response| -> Result<Response, ErrorResponse> {
            let offered = req
                .headers()
                .get_all("sec-websocket-protocol")
                .iter()
                .filter_map(|h| h.to_str().ok());
            match protocol::negotiate(offered) {
                Some(p) => {
                    resp.headers_mut()
                        .insert("sec-websocket-protocol", http::HeaderValue::from_static(p));
                    Ok(resp)
                }
                None => {
                    let mut refusal = ErrorResponse::new(Some(
                        "a Foxglove WebSocket subprotocol (foxglove.sdk.v1) is required".into(),
                    ));
                    *refusal.status_mut() = http::StatusCode::BAD_REQUEST;
                    Err(refusal)
                }
            }
        };
        let accepting =
            tokio_tungstenite::accept_hdr_async_with_config(sock, negotiate, Some(config));
        match tokio::time::timeout(HANDSHAKE_TIMEOUT, accepting).await {
            Ok(Ok(ws)) => Some(ws),
            Ok(Err(_)) => {
                add(&self.shared.counters.handshake_failures, 1);
                None
            }
            Err(_) => {
                add(&self.shared.counters.handshake_timeouts, 1);
                None
            }
        }
    }

    /// Sends each frame of a subscribed channel, reads the client's requests, until either side
    /// ends; at the run's end, the frames sent before it, the last word and a close frame.
    async fn serve(&mut self, mut ws: Ws, mut rx: broadcast::Receiver<Arc<Frame>>) {
        let backlog = self.shared.backlog.clone();
        let mut subs = Subscriptions {
            by_channel: vec![None; self.shared.channel_ids.len()],
            sent_upto: 0,
        };
        let ended = self.end.borrow().clone();
        if let Some(last) = ended {
            let _ = say_last(&mut ws, &last).await;
            return;
        }
        loop {
            tokio::select! {
                _ = self.end.changed() => {
                    // What the link sent before its end (the last word's log) goes first.
                    while let Ok(f) = rx.try_recv() {
                        if let Some(sub) = subs.of(&f, &backlog)
                            && ws.send(frame_message(sub, &f)).await.is_err()
                        {
                            return;
                        }
                    }
                    let ended = self.end.borrow().clone();
                    if let Some(last) = ended {
                        let _ = say_last(&mut ws, &last).await;
                    }
                    return;
                }
                asked = ws.next() => match asked {
                    Some(Ok(Message::Text(t))) => {
                        let asked = protocol::parse(&t);
                        if subs.on(asked, &self.shared.channel_ids, &backlog, &mut ws).await.is_none() {
                            return;
                        }
                    }
                    Some(Ok(Message::Close(_))) | Some(Err(_)) | None => return,
                    Some(Ok(_)) => {}
                },
                frame = rx.recv() => match frame {
                    Ok(f) => {
                        if let Some(sub) = subs.of(&f, &backlog)
                            && ws.send(frame_message(sub, &f)).await.is_err()
                        {
                            return;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        add(&self.shared.counters.dropped, n);
                    }
                    Err(broadcast::error::RecvError::Closed) => return,
                },
            }
        }
    }
}

/// One client's subscriptions by channel index, and the newest kept event it was sent from the
/// backlog (the same frame from its own backlog is not sent again).
struct Subscriptions {
    by_channel: Vec<Option<u32>>,
    sent_upto: u64,
}

impl Subscriptions {
    /// The subscription `f` goes out on, if the client wants it and has not had it.
    fn of(&self, f: &Frame, backlog: &Backlog) -> Option<u32> {
        let sub = self.by_channel.get(f.channel).copied().flatten()?;
        let had = Some(f.channel) == backlog.channel() && f.seq <= self.sent_upto;
        (!had).then_some(sub)
    }

    /// A request of the client (`ids`: the channels' ids by index); the first subscription of the
    /// events sends the events so far. None when the client is gone.
    async fn on(
        &mut self,
        asked: Asked,
        ids: &[u32],
        backlog: &Backlog,
        ws: &mut Ws,
    ) -> Option<()> {
        match asked {
            Asked::Subscribe(subs) => {
                for (sub, channel) in subs {
                    let Some(i) = ids.iter().position(|id| *id == channel) else {
                        continue;
                    };
                    let first = self.by_channel[i].replace(sub).is_none();
                    if first && Some(i) == backlog.channel() {
                        let upto = send_so_far(ws, backlog, sub).await?;
                        self.sent_upto = self.sent_upto.max(upto);
                    }
                }
            }
            Asked::Unsubscribe(subs) => {
                for s in self.by_channel.iter_mut() {
                    if s.is_some_and(|id| subs.contains(&id)) {
                        *s = None;
                    }
                }
            }
            Asked::Other => {}
        }
        Some(())
    }
}

fn frame_message(sub: u32, f: &Frame) -> Message {
    Message::binary(protocol::message_data(sub, f.log_time, &f.data))
}

/// Sends the events kept so far on subscription `sub`; the newest one's number, None when the
/// client is gone.
async fn send_so_far(ws: &mut Ws, backlog: &Backlog, sub: u32) -> Option<u64> {
    let mut upto = 0;
    for f in backlog.so_far() {
        ws.send(frame_message(sub, &f)).await.ok()?;
        upto = f.seq;
    }
    Some(upto)
}

/// The run's last word: a status, then a close frame with code 1000, or 1011 (`Error`) when the
/// supervisor was lost.
async fn say_last(ws: &mut Ws, last: &End) -> Result<(), tokio_tungstenite::tungstenite::Error> {
    ws.send(Message::text(protocol::status(
        last.level, &last.text, "run",
    )))
    .await?;
    match last.lost {
        true => close(ws, CloseCode::Error, "the supervisor was lost").await,
        false => close(ws, CloseCode::Normal, "the run ended").await,
    }
}

async fn close(
    ws: &mut Ws,
    code: CloseCode,
    reason: &'static str,
) -> Result<(), tokio_tungstenite::tungstenite::Error> {
    let frame = CloseFrame {
        code,
        reason: reason.into(),
    };
    ws.close(Some(frame)).await
}
