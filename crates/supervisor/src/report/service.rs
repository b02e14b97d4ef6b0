//! The supervisor as a systemd service (`Type=notify`, see deploy/robot-stack.service): READY=1 once
//! the run is armed, WATCHDOG=1 while the 1 kHz monitor makes progress, STOPPING=1 when the shutdown
//! begins, and STATUS= lines on the way. Sent by the report thread, never by the monitor: the monitor
//! only stores its tick count in an atomic, which the report thread compares at each ping, so a stuck
//! monitor stops the pings and the service manager acts. Nothing is sent without `NOTIFY_SOCKET`
//! (`sd_notify` does nothing then), and the children never see that variable (the launcher removes it).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use sd_notify::NotifyState;

/// Notifications the service manager's socket refused (the report's `counts.notify_failures`).
static FAILURES: AtomicU64 = AtomicU64::new(0);
/// Whether the first refusal was said.
static WARNED: AtomicBool = AtomicBool::new(false);

/// How many notifications the service manager's socket refused so far.
pub(crate) fn failures() -> u64 {
    FAILURES.load(Ordering::Relaxed)
}

/// Says `states` to the service manager, if there is one; the first failure is said on stderr, every
/// one counted.
fn notify(states: &[NotifyState]) {
    let Some(socket) = std::env::var_os("NOTIFY_SOCKET") else {
        return;
    };
    let msg: String = states.iter().map(|s| format!("{s}\n")).collect();
    if let Err(e) = send(&socket, msg.as_bytes()) {
        FAILURES.fetch_add(1, Ordering::Relaxed);
        if !WARNED.swap(true, Ordering::Relaxed) {
            rt::warn!(
                "supervisor: warning: the service manager's socket (NOTIFY_SOCKET={}): {e}; said \
                 once, every failure counted in the report (counts.notify_failures)",
                rt::text::field(&socket.to_string_lossy())
            );
        }
    }
}

/// Sends one datagram to the notification socket `socket`: a path, or, with a leading `@`, a name
/// in the abstract namespace (as systemd may give; `sd-notify` 0.5 knows only paths).
fn send(socket: &std::ffi::OsStr, msg: &[u8]) -> std::io::Result<()> {
    use std::os::linux::net::SocketAddrExt as _;
    use std::os::unix::ffi::OsStrExt as _;
    use std::os::unix::net::{SocketAddr, UnixDatagram};
    let addr = match socket.as_bytes() {
        [b'@', name @ ..] => SocketAddr::from_abstract_name(name)?,
        _ => SocketAddr::from_pathname(socket)?,
    };
    let sent = UnixDatagram::unbound()?.send_to_addr(msg, &addr)?;
    match sent == msg.len() {
        true => Ok(()),
        false => Err(std::io::ErrorKind::WriteZero.into()),
    }
}

/// A `STATUS=` line (one line: no newline reaches the service manager).
pub(crate) fn status(text: &str) {
    let line: String = text
        .chars()
        .map(|c| if c == '\n' { ' ' } else { c })
        .collect();
    notify(&[NotifyState::Status(&line)]);
}

/// The run is armed.
pub(crate) fn ready(text: &str) {
    notify(&[NotifyState::Ready, NotifyState::Status(text)]);
}

/// The shutdown began.
pub(crate) fn stopping(text: &str) {
    notify(&[NotifyState::Stopping, NotifyState::Status(text)]);
}

/// The watchdog's pings: at half the service manager's `WATCHDOG_USEC`, each only when the monitor
/// executed ticks since the one before.
pub(crate) struct Watchdog {
    every_ns: Option<u64>,
    progress: Arc<AtomicU64>,
    last_ns: u64,
    last_ticks: u64,
    /// Pings sent.
    pub(crate) sent: u64,
}

impl Watchdog {
    /// From the environment (`WATCHDOG_USEC`, `WATCHDOG_PID`); `progress` is the monitor's tick count.
    pub(crate) fn from_env(progress: Arc<AtomicU64>) -> Watchdog {
        let every_ns = sd_notify::watchdog_enabled()
            .filter(|_| std::env::var_os("NOTIFY_SOCKET").is_some())
            .map(|d| (d.as_nanos() as u64 / 2).max(1_000_000));
        Watchdog {
            every_ns,
            progress,
            last_ns: 0,
            last_ticks: 0,
            sent: 0,
        }
    }

    /// At `now_ns`: a ping when one is due and the monitor moved on.
    pub(crate) fn poll(&mut self, now_ns: u64) {
        let Some(every) = self.every_ns else {
            return;
        };
        if now_ns.saturating_sub(self.last_ns) < every {
            return;
        }
        let ticks = self.progress.load(Ordering::Relaxed);
        if ticks == self.last_ticks {
            return;
        }
        self.last_ns = now_ns;
        self.last_ticks = ticks;
        self.sent += 1;
        notify(&[NotifyState::Watchdog]);
    }
}
