//! `supervisor run --live`: a Foxglove WebSocket server that streams what the recorder writes,
//! read-only (no capability: a client can only subscribe). The recorder hands it each message it has
//! already encoded for run.mcap, after writing it; the server's own thread (a one-thread tokio
//! runtime, at the housekeeping priority, away from the loops' CPUs) sends to the clients, each
//! through a bounded backlog (the oldest dropped, and counted), so a slow or stuck client costs the
//! recorder nothing and the loops never see it. The high-rate channels (states, commands) are
//! decimated to `rate_hz` for the viewer; the file keeps every one.
//!
//! The server is ours (`server`, over tokio-tungstenite), not the foxglove SDK's: the SDK (0.30)
//! accepts connections without limit, never times out a handshake, takes no frame-size limit and
//! waits for every client task at its stop, so one half-open connection kept a finished run's
//! supervisor alive, and 1500 took its descriptors. Ours bounds each (see `server`), and speaks the
//! same protocol (`protocol`).

pub mod protocol;
mod server;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use serde::{Deserialize, Serialize};
use tokio::sync::{broadcast, watch};

pub use protocol::Level;
pub use server::{CLOSE_GRACE, HANDSHAKE_TIMEOUT, MAX_CLIENT_MESSAGE};
use server::{End, Frame, Shared};

use super::{CHANNELS, N};

/// The channels that are decimated for the viewer: the per-period ones (the plant's states and the
/// controller's commands).
const DECIMATED: [usize; 2] = [
    ipc_types::Process::Plant as usize,
    ipc_types::Process::Controller as usize,
];

/// Messages each client may have queued before the oldest are dropped: about a second of the
/// decimated streams.
const BACKLOG: usize = 1024;

/// The default of `--live-clients`.
pub const DEFAULT_MAX_CLIENTS: usize = 16;

/// What the live view is asked for.
#[derive(Clone, Copy, Debug)]
pub struct LiveOptions {
    pub address: SocketAddr,
    /// The states' and commands' rate for the viewer, Hz.
    pub rate_hz: u32,
    /// The plant's rate, Hz.
    pub period_hz: u32,
    /// Connections served at once (as many more may be in their handshake).
    pub max_clients: usize,
}

/// What the live view did, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveReport {
    /// Where it listened.
    pub address: String,
    /// The states' and commands' rate for the viewer, Hz.
    pub rate_hz: u32,
    /// Messages handed to the server per channel.
    pub sent: BTreeMap<String, u64>,
    /// Connections served at once at most (as many more may be in their handshake).
    #[serde(default)]
    pub max_clients: usize,
    /// Connections accepted, and of them: served, refused at once (a limit reached), whose
    /// handshake timed out, whose handshake failed.
    #[serde(default)]
    pub connections: u64,
    #[serde(default)]
    pub clients_served: u64,
    #[serde(default)]
    pub refused: u64,
    #[serde(default)]
    pub handshake_timeouts: u64,
    #[serde(default)]
    pub handshake_failures: u64,
    /// Messages slow clients did not get (their backlog overran), summed over the clients.
    #[serde(default)]
    pub dropped: u64,
    /// Accept errors (no descriptor left, say): the listener went on.
    #[serde(default)]
    pub accept_errors: u64,
}

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("--live {0}: {1}")]
    Start(SocketAddr, #[source] std::io::Error),
}

/// The running server.
pub struct Live {
    frames: broadcast::Sender<Arc<Frame>>,
    end: watch::Sender<Option<End>>,
    shared: Arc<Shared>,
    every: [u64; N],
    seen: [u64; N],
    sent: [u64; N],
    address: SocketAddr,
    rate_hz: u32,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Live {
    /// Binds `opts.address` (its port 0: any free one) now, so a port in use fails before anything
    /// starts, and serves it from a thread of its own at the housekeeping priority on `cpus`, with
    /// every channel of the recording advertised (`schemas`) and `metadata` in its `serverInfo`.
    pub fn start(
        opts: LiveOptions,
        schemas: &[super::ChannelSchema; N],
        metadata: serde_json::Map<String, serde_json::Value>,
        (cpus, fifo): (Vec<usize>, bool),
    ) -> Result<Live, LiveError> {
        let fail = |e: std::io::Error| LiveError::Start(opts.address, e);
        let listener = server::bind(opts.address).map_err(fail)?;
        let address = listener.local_addr().map_err(fail)?;
        let channels: Vec<protocol::Channel> = (CHANNELS.iter().zip(schemas).enumerate())
            .map(|(i, (topic, s))| protocol::Channel {
                id: i as u32 + 1,
                topic: topic.to_string(),
                encoding: s.message_encoding.into(),
                schema_name: s.name.clone(),
                schema_encoding: s.encoding.into(),
                schema: s.data.clone(),
            })
            .collect();
        let session = format!("{:016x}", rt::sys::random_u64().map_err(fail)?);
        let shared = Arc::new(Shared {
            server_info: protocol::server_info("robot-stack", &session, &metadata),
            advertise: protocol::advertise(&channels),
            channel_ids: channels.iter().map(|c| c.id).collect(),
            max_clients: opts.max_clients.max(1),
            counters: server::Counters::default(),
        });
        let (frames, _) = broadcast::channel(BACKLOG);
        let (end, ended) = watch::channel(None);
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(fail)?;
        let (s, f) = (shared.clone(), frames.clone());
        let thread = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                rt::priority::make_housekeeping_thread(&cpus, fifo);
                runtime.block_on(async move {
                    match tokio::net::TcpListener::from_std(listener) {
                        Ok(l) => server::serve(l, s, f, ended).await,
                        Err(e) => rt::say!("supervisor: error: the live view: {e}"),
                    }
                });
                // Whatever a client task still holds is dropped, not waited for.
                runtime.shutdown_timeout(std::time::Duration::ZERO);
            })
            .map_err(fail)?;
        let every = std::array::from_fn(|i| {
            if DECIMATED.contains(&i) {
                u64::from((opts.period_hz / opts.rate_hz.max(1)).max(1))
            } else {
                1
            }
        });
        Ok(Live {
            frames,
            end,
            shared,
            every,
            seen: [0; N],
            sent: [0; N],
            address,
            rate_hz: opts.rate_hz,
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Hands message `data` of channel `ch` (wall-clock time `log_time`, ns) to the clients, unless
    /// decimated away. Never waits: a client that lags loses its oldest messages.
    pub(crate) fn log(&mut self, ch: usize, log_time: u64, data: &[u8]) {
        self.seen[ch] += 1;
        if !(self.seen[ch] - 1).is_multiple_of(self.every[ch]) {
            return;
        }
        self.sent[ch] += 1;
        let frame = Frame {
            channel: ch,
            log_time,
            data: data.into(),
        };
        // No client connected is no error.
        let _ = self.frames.send(Arc::new(frame));
    }

    /// Ends the server: each client gets `last` (a status line) and a close frame with code 1000,
    /// for at most [`CLOSE_GRACE`], then every connection is dropped. What it did.
    pub(crate) fn finish(mut self, last: Option<(Level, String)>) -> LiveReport {
        self.shut_down(last);
        let c = &self.shared.counters;
        let n = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        LiveReport {
            address: self.address.to_string(),
            rate_hz: self.rate_hz,
            sent: CHANNELS
                .iter()
                .zip(self.sent)
                .map(|(c, n)| (c.to_string(), n))
                .collect(),
            max_clients: self.shared.max_clients,
            connections: n(&c.accepted),
            clients_served: n(&c.served),
            refused: n(&c.refused),
            handshake_timeouts: n(&c.handshake_timeouts),
            handshake_failures: n(&c.handshake_failures),
            dropped: n(&c.dropped),
            accept_errors: n(&c.accept_errors),
        }
    }

    fn shut_down(&mut self, last: Option<(Level, String)>) {
        let (level, text) = last.unwrap_or((Level::Info, "the run ended".into()));
        self.end.send_replace(Some(End { level, text }));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.shut_down(None);
    }
}
