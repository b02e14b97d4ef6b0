//! `supervisor run --live`: a Foxglove WebSocket server (the official `foxglove` SDK) that streams
//! what the recorder writes, read-only (no client publishing, no services, no parameters). The
//! recorder hands it each message it has already encoded for run.mcap, after writing it; the
//! server's own thread (a one-thread tokio runtime, at the housekeeping priority, away from the
//! loops' CPUs) sends to the clients, each through the SDK's bounded queue (oldest dropped), so a
//! slow or stuck client costs the recorder nothing and the loops never see it. The high-rate
//! channels (states, commands) are decimated to `rate_hz` for the viewer; the file keeps every one.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::{Context, PartialMetadata, RawChannel, Schema};
use serde::{Deserialize, Serialize};

use super::{CHANNELS, COMMANDS, N, STATES};

/// The channels that are decimated for the viewer: the per-period ones.
const DECIMATED: [usize; 2] = [STATES, COMMANDS];

/// Messages each client may have queued before the oldest are dropped: about a second of the
/// decimated streams.
const BACKLOG: usize = 1024;

/// What the live view did, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveReport {
    /// Where it listened.
    pub address: String,
    /// The states' and commands' rate for the viewer, Hz.
    pub rate_hz: u32,
    /// Messages handed to the server per channel (a client's queue may have dropped some).
    pub sent: BTreeMap<String, u64>,
}

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("--live {0}: {1}")]
    Start(SocketAddr, String),
}

/// The running server and its channels.
pub struct Live {
    /// The SDK's context: the server only holds it weakly.
    _ctx: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    every: [u64; N],
    seen: [u64; N],
    sent: [u64; N],
    address: SocketAddr,
    rate_hz: u32,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Live {
    /// Starts the server on `address` (its port 0: any free one) with every channel of the
    /// recording advertised (its schema: `schemas`), states and commands at `rate_hz` of the
    /// plant's `period_hz`; its thread runs at the housekeeping priority on `cpus`.
    pub fn start(
        address: SocketAddr,
        (rate_hz, period_hz): (u32, u32),
        schemas: &[super::ChannelSchema; N],
        (cpus, fifo): (Vec<usize>, bool),
    ) -> Result<Live, LiveError> {
        let fail = |e: &dyn std::fmt::Display| LiveError::Start(address, e.to_string());
        let ctx = Context::new();
        let mut channels = Vec::with_capacity(N);
        for (topic, s) in CHANNELS.iter().zip(schemas) {
            let ch = ctx
                .channel_builder(*topic)
                .message_encoding(s.message_encoding)
                .schema(Schema::new(&s.name, s.encoding, s.data.clone()))
                .build_raw()
                .map_err(|e| fail(&e))?;
            channels.push(ch);
        }
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (bound_tx, bound_rx) = std::sync::mpsc::channel::<Result<SocketAddr, String>>();
        let server = ctx
            .websocket_server()
            .name("robot-stack")
            .bind(address.ip().to_string(), address.port())
            .message_backlog_size(BACKLOG);
        let thread = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || serve(server, (cpus, fifo), (address, bound_tx), stopped))
            .map_err(|e| fail(&e))?;
        let address = bound_rx
            .recv()
            .map_err(|e| fail(&e))?
            .map_err(|e| fail(&e))?;
        let every = std::array::from_fn(|i| {
            if DECIMATED.contains(&i) {
                u64::from((period_hz / rate_hz.max(1)).max(1))
            } else {
                1
            }
        });
        Ok(Live {
            _ctx: ctx,
            channels,
            every,
            seen: [0; N],
            sent: [0; N],
            address,
            rate_hz,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Hands message `data` of channel `ch` (wall-clock time `log_time`, ns) to the clients, unless
    /// decimated away.
    pub(crate) fn log(&mut self, ch: usize, log_time: u64, data: &[u8]) {
        self.seen[ch] += 1;
        if !(self.seen[ch] - 1).is_multiple_of(self.every[ch]) {
            return;
        }
        self.sent[ch] += 1;
        let meta = PartialMetadata {
            log_time: Some(log_time),
        };
        self.channels[ch].log_with_meta(data, meta);
    }

    /// Stops the server (its clients are disconnected); what it sent.
    pub(crate) fn finish(mut self) -> LiveReport {
        self.shut_down();
        LiveReport {
            address: self.address.to_string(),
            rate_hz: self.rate_hz,
            sent: CHANNELS
                .iter()
                .zip(self.sent)
                .map(|(c, n)| (c.to_string(), n))
                .collect(),
        }
    }

    fn shut_down(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The server's thread: a one-thread tokio runtime that serves until `stopped`.
fn serve(
    server: foxglove::WebSocketServer,
    (cpus, fifo): (Vec<usize>, bool),
    (asked, bound): (
        SocketAddr,
        std::sync::mpsc::Sender<Result<SocketAddr, String>>,
    ),
    stopped: tokio::sync::oneshot::Receiver<()>,
) {
    rt::priority::make_housekeeping_thread(&cpus, fifo);
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            let _ = bound.send(Err(e.to_string()));
            return;
        }
    };
    runtime.block_on(async move {
        let handle = match server.start().await {
            Ok(h) => h,
            Err(e) => {
                let _ = bound.send(Err(e.to_string()));
                return;
            }
        };
        let _ = bound.send(Ok(SocketAddr::new(asked.ip(), handle.port())));
        let _ = stopped.await;
        handle.stop().wait().await;
    });
}
