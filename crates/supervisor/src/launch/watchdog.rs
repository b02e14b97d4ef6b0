//! A start-up watchdog: iceoryx2 0.10 can wait forever on a shared-memory file another process
//! created and never initialised (a 0-byte file: its open loop has no timeout for that case). No
//! such call may hold the supervisor beyond its start-up timeout: when the watchdog is not disarmed
//! in time it says what hung, removes the run's files and ends the process (exit 1); the children
//! die with it (PR_SET_PDEATHSIG).

use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::time::Duration;

/// Disarms the watchdog when dropped.
pub(crate) struct Watchdog {
    _disarm: Sender<()>,
}

impl Watchdog {
    /// Arms a watchdog of `limit` for `what`; `on_fire` runs before the process exits.
    pub(crate) fn arm(
        limit: Duration,
        what: &'static str,
        on_fire: impl FnOnce() + Send + 'static,
    ) -> std::io::Result<Watchdog> {
        let (tx, rx) = channel::<()>();
        std::thread::Builder::new()
            .name("watchdog".into())
            .spawn(move || {
                if let Err(RecvTimeoutError::Timeout) = rx.recv_timeout(limit) {
                    rt::error!(
                        "error: {what} did not finish within {} ms (a foreign or corrupt iceoryx2 \
                         file?); giving up",
                        limit.as_millis()
                    );
                    on_fire();
                    std::process::exit(1);
                }
            })?;
        Ok(Watchdog { _disarm: tx })
    }
}
