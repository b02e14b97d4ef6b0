//! The supervisor's status and events on iceoryx2 (`Service::SupervisorStatus`,
//! `Service::SupervisorEvents`), for the processes that pass them on (the fleet bridge). Sent by
//! the report thread, never by the monitor: one JSON text per message, whole or not at all (a text
//! over `SUPERVISOR_JSON_CAPACITY` is counted, never cut).

use ipc_types::{RunId, Service, SupervisorJson};
use rt::ipc::{IpcError, JSON_BUFFER, Pub};

/// One of the two services, with its message count.
pub(crate) struct JsonOutlet {
    publisher: Pub<SupervisorJson>,
    /// The message, filled in place (16 KiB: not on the report thread's small stack).
    buf: Box<SupervisorJson>,
    seq: u64,
    /// Texts too long to send.
    pub(crate) too_long: u64,
}

impl JsonOutlet {
    pub(crate) fn open(
        node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
        run: &RunId,
        s: Service,
    ) -> Result<JsonOutlet, IpcError> {
        Ok(JsonOutlet {
            publisher: rt::ipc::publisher(node, &run.service(s), JSON_BUFFER)?,
            buf: Box::new(SupervisorJson::empty()),
            seq: 0,
            too_long: 0,
        })
    }

    /// Sends `json`, stamped `at_ns` (never blocks: newest wins when a reader is behind).
    pub(crate) fn send(&mut self, at_ns: u64, json: &str) {
        if self.buf.fill(self.seq, at_ns, json) {
            rt::ipc::send_ref(&self.publisher, &self.buf);
            self.seq += 1;
        } else {
            self.too_long += 1;
        }
    }
}

/// The report thread's own node and the two outlets (iceoryx2 ports stay on the thread that opened
/// them); a refusal costs the fleet its view of the supervisor, not the run, and is said once.
pub(crate) fn open_both(
    run: &RunId,
    root: &std::path::Path,
) -> Option<(
    iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    JsonOutlet,
    JsonOutlet,
)> {
    let opened = rt::ipc::ipc_config(run, root).and_then(|c| {
        let node = rt::ipc::create_node(&c, "supervisor-report")?;
        let status = JsonOutlet::open(&node, run, Service::SupervisorStatus)?;
        let events = JsonOutlet::open(&node, run, Service::SupervisorEvents)?;
        Ok((node, status, events))
    });
    opened
        .map_err(|e| {
            rt::warn!("supervisor: warning: {e}: no status and events on iceoryx2 this run")
        })
        .ok()
}
