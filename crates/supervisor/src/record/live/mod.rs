//! `supervisor run --live`: the live view, a Foxglove WebSocket server that streams what the recorder
//! writes, read-only (no capability: a client can only subscribe), in a process of its own
//! (`live-proc`), so that the real-time supervisor links no WebSocket server and no async runtime.
//! The supervisor binds the listening socket (a port in use fails before anything starts) and starts
//! the live view with it and one end of a `SOCK_SEQPACKET` link (`ipc_types::live_link`). The
//! recorder hands each message it has already encoded for run.mcap to the link, after writing it,
//! never waiting: a message the link has no room for is dropped and counted, so a slow viewer costs
//! the recorder nothing and the loops never see it. The high-rate channels (states, commands) are
//! decimated to `rate_hz` here, before the link; the file keeps every one.
//!
//! The server is ours (`live-proc`'s `server`, over tokio-tungstenite), not the foxglove SDK's: the
//! SDK (0.30) accepts connections without limit, never times out a handshake, takes no frame-size
//! limit and waits for every client task at its stop, so one half-open connection kept a finished
//! run's supervisor alive, and 1500 took its descriptors. Ours bounds each.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::os::fd::{AsFd as _, OwnedFd};
use std::path::PathBuf;

use ipc_types::live_link::{self, CLOSE_GRACE_MS, Init, MAX_MESSAGE, Message, ServerCounts};
use serde::{Deserialize, Serialize};

pub use ipc_types::live_link::Level;

use super::{CHANNELS, N};

/// The channels that are decimated for the viewer: the per-period ones (the plant's states and the
/// controller's commands).
const DECIMATED: [usize; 2] = [
    ipc_types::Process::Plant as usize,
    ipc_types::Process::Controller as usize,
];

/// The default of `--live-clients`.
pub const DEFAULT_MAX_CLIENTS: usize = 16;

/// The live view's binary, beside the supervisor's.
pub const BINARY: &str = "live-proc";

/// How long the live view has to say it serves, once started, ns.
const READY_TIMEOUT_NS: u64 = 10_000_000_000;
/// How long a message to the live view that must arrive (its init, the run's last word) may wait for
/// room on the link, ns.
const SEND_TIMEOUT_NS: u64 = 1_000_000_000;
/// How long the live view has, beyond its clients' close grace, to answer the end and exit, ns.
const END_MARGIN_NS: u64 = 2_000_000_000;

/// What the live view is asked for.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    pub address: SocketAddr,
    /// The states' and commands' rate for the viewer, Hz.
    pub rate_hz: u32,
    /// The plant's rate, Hz.
    pub period_hz: u32,
    /// Connections served at once (as many more may be in their handshake).
    pub max_clients: usize,
    /// The live view's executable (`live-proc`, checked).
    pub exe: PathBuf,
    /// The run's prefix (on the live view's command line).
    pub prefix: ipc_types::RunPrefix,
}

/// What the live view did, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveReport {
    /// Where it listened.
    pub address: String,
    /// The states' and commands' rate for the viewer, Hz.
    pub rate_hz: u32,
    /// Messages handed to the live view per channel.
    pub sent: BTreeMap<String, u64>,
    /// Messages the link to the live view had no room for (so not sent), summed over the channels.
    #[serde(default)]
    pub link_dropped: u64,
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
    /// What went wrong with the live view's process, if anything (its counts above are then zero).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("--live {0}: {1}")]
    Bind(SocketAddr, #[source] std::io::Error),
    #[error("--live: starting {0}: {1}")]
    Spawn(PathBuf, #[source] std::io::Error),
    #[error("--live: {0} did not start serving: {1}")]
    NotReady(PathBuf, String),
}

/// The running live view.
pub struct Live {
    link: OwnedFd,
    child: Option<std::process::Child>,
    buf: Vec<u8>,
    every: [u64; N],
    seen: [u64; N],
    sent: [u64; N],
    link_dropped: u64,
    /// The link's first failure (the live view gone): nothing more is sent.
    failed: Option<String>,
    address: SocketAddr,
    rate_hz: u32,
    max_clients: usize,
}

impl Live {
    /// Binds `opts.address` (its port 0: any free one) now, so a port in use fails before anything
    /// starts, and starts the live view on it at the housekeeping priority on `cpus`, with every
    /// channel of the recording advertised (`schemas`) and `metadata` in its `serverInfo`; returns
    /// once it serves.
    pub fn start(
        opts: LiveOptions,
        schemas: &[super::ChannelSchema; N],
        metadata: serde_json::Map<String, serde_json::Value>,
        (cpus, fifo): (Vec<usize>, bool),
    ) -> Result<Live, LiveError> {
        let bind = |e: std::io::Error| LiveError::Bind(opts.address, e);
        let listener = std::net::TcpListener::bind(opts.address).map_err(bind)?;
        let address = listener.local_addr().map_err(bind)?;
        let spawn = |e: std::io::Error| LiveError::Spawn(opts.exe.clone(), e);
        let (ours, theirs) = rt::sys::seqpacket_pair().map_err(spawn)?;
        let fds = (OwnedFd::from(listener), theirs);
        let child = spawn_live(&opts, fds, (&cpus, fifo)).map_err(spawn)?;
        let every = std::array::from_fn(|i| {
            if DECIMATED.contains(&i) {
                u64::from((opts.period_hz / opts.rate_hz.max(1)).max(1))
            } else {
                1
            }
        });
        let mut live = Live {
            link: ours,
            child: Some(child),
            buf: Vec::with_capacity(MAX_MESSAGE),
            every,
            seen: [0; N],
            sent: [0; N],
            link_dropped: 0,
            failed: None,
            address,
            rate_hz: opts.rate_hz,
            max_clients: opts.max_clients.max(1),
        };
        let init = Init {
            channels: (CHANNELS.iter().zip(schemas).enumerate())
                .map(|(i, (topic, s))| {
                    let encodings = (s.message_encoding, s.name.as_str(), s.encoding);
                    live_link::Channel::new(i as u32 + 1, topic, encodings, &s.data)
                })
                .collect(),
            metadata,
            max_clients: live.max_clients,
            kept_for_late: Some(super::EVENTS),
        };
        let not_ready = |why: String| LiveError::NotReady(opts.exe.clone(), why);
        live.send_within(&Message::Init(init), SEND_TIMEOUT_NS)
            .map_err(not_ready)?;
        live.counts(READY_TIMEOUT_NS).map_err(not_ready)?;
        Ok(live)
    }

    /// The address it listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Hands message `data` of channel `ch` (wall-clock time `log_time`, ns) to the live view,
    /// unless decimated away. Never waits: a message the link has no room for is dropped, and
    /// counted.
    pub(crate) fn log(&mut self, ch: usize, log_time: u64, data: &[u8]) {
        self.seen[ch] += 1;
        if self.failed.is_some() || !(self.seen[ch] - 1).is_multiple_of(self.every[ch]) {
            return;
        }
        let frame = Message::Frame {
            channel: ch as u16,
            log_time,
            data,
        };
        live_link::encode(&frame, &mut self.buf);
        match rt::sys::send_now(self.link.as_fd(), &self.buf) {
            Ok(true) => self.sent[ch] += 1,
            Ok(false) => self.link_dropped += 1,
            Err(e) => self.fail(format!("the link to the live view: {e}")),
        }
    }

    /// Ends the live view: each client gets `last` (a status line) and a close frame with code
    /// 1000, for at most its close grace, then every connection is dropped and it exits. What it
    /// did.
    pub(crate) fn finish(mut self, last: Option<(Level, String)>) -> LiveReport {
        let counts = self.shut_down(last);
        LiveReport {
            address: self.address.to_string(),
            rate_hz: self.rate_hz,
            sent: CHANNELS
                .iter()
                .zip(self.sent)
                .map(|(c, n)| (c.to_string(), n))
                .collect(),
            link_dropped: self.link_dropped,
            max_clients: self.max_clients,
            connections: counts.accepted,
            clients_served: counts.served,
            refused: counts.refused,
            handshake_timeouts: counts.handshake_timeouts,
            handshake_failures: counts.handshake_failures,
            dropped: counts.dropped,
            accept_errors: counts.accept_errors,
            failed: self.failed.take(),
        }
    }

    /// Says the run's end (or that it ended) to the live view, takes its counts, and reaps it (killed
    /// when it does not exit in time).
    fn shut_down(&mut self, last: Option<(Level, String)>) -> ServerCounts {
        let Some(mut child) = self.child.take() else {
            return ServerCounts::default();
        };
        let (level, text) = last.unwrap_or((Level::Info, "the run ended".into()));
        let end = Message::End { level, text: &text };
        let counts = match self.send_within(&end, SEND_TIMEOUT_NS) {
            Ok(()) => self.counts(CLOSE_GRACE_MS * 1_000_000 + END_MARGIN_NS),
            Err(e) => Err(e),
        };
        let counts = counts.unwrap_or_else(|e| {
            self.fail(e);
            ServerCounts::default()
        });
        if let Err(why) = reap(&mut child, END_MARGIN_NS) {
            self.fail(why);
        }
        counts
    }

    fn send_within(&mut self, msg: &Message, timeout_ns: u64) -> Result<(), String> {
        live_link::encode(msg, &mut self.buf);
        match rt::sys::send_within(self.link.as_fd(), &self.buf, timeout_ns) {
            Ok(true) => Ok(()),
            Ok(false) => Err("the link to the live view had no room in time".into()),
            Err(e) => Err(format!("the link to the live view: {e}")),
        }
    }

    /// The live view's answer (its counts), within `timeout_ns`.
    fn counts(&mut self, timeout_ns: u64) -> Result<ServerCounts, String> {
        let mut buf = [0u8; 4096];
        match rt::sys::recv_within(self.link.as_fd(), &mut buf, Some(timeout_ns)) {
            Ok(Some(0)) => Err(self.exit_status("exited")),
            Ok(Some(n)) => match live_link::decode(&buf[..n]) {
                Ok(Message::Counts(c)) => Ok(c),
                Ok(_) => Err("the live view answered with something else than its counts".into()),
                Err(e) => Err(format!("the live view's answer: {e}")),
            },
            Ok(None) => Err("no answer in time".into()),
            Err(e) => Err(format!("the link to the live view: {e}")),
        }
    }

    /// How the live view ended, once its end of the link closed.
    fn exit_status(&mut self, what: &str) -> String {
        match self.child.as_mut().map(|c| reap(c, END_MARGIN_NS)) {
            Some(Err(why)) => why,
            _ => format!("{what} (its stderr says why)"),
        }
    }

    /// Records the live view's first failure, and says it once.
    fn fail(&mut self, why: String) {
        if self.failed.is_none() {
            rt::warn!("supervisor: warning: the live view: {why}");
            self.failed = Some(why);
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.shut_down(None);
    }
}

/// Starts the live view (`opts.exe`) with `fds` (the listener, its end of the link) as its
/// descriptors 3 and 4, on `cpus`, FIFO or not. It dies with the supervisor.
fn spawn_live(
    opts: &LiveOptions,
    (listener, link): (OwnedFd, OwnedFd),
    (cpus, fifo): (&[usize], bool),
) -> std::io::Result<std::process::Child> {
    let mut cmd = std::process::Command::new(&opts.exe);
    cmd.arg("--prefix").arg(opts.prefix.as_str());
    if !cpus.is_empty() {
        cmd.arg("--cpus").arg(rt::priority::cpu_list_text(cpus));
    }
    if fifo {
        cmd.arg("--fifo");
    }
    cmd.stdin(std::process::Stdio::null());
    rt::sys::without_supervisor_env(&mut cmd);
    rt::sys::die_with_parent(&mut cmd);
    let fds = vec![(listener, live_link::LISTEN_FD), (link, live_link::LINK_FD)];
    rt::sys::pass_fds(&mut cmd, fds)?;
    cmd.spawn()
}

/// Waits up to `timeout_ns` for `child` to exit, then kills it: Err with what went wrong, if it
/// did not exit with 0.
fn reap(child: &mut std::process::Child, timeout_ns: u64) -> Result<(), String> {
    let deadline = rt::sys::monotonic_ns().saturating_add(timeout_ns);
    loop {
        match child.try_wait() {
            Ok(Some(s)) if s.success() => return Ok(()),
            Ok(Some(s)) => return Err(format!("the live view's process ended: {s}")),
            Ok(None) if rt::sys::monotonic_ns() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            Ok(None) | Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err("the live view's process did not exit in time: killed".into());
            }
        }
    }
}
