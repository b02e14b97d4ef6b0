//! The plant process's iceoryx2 ports (part of the binary: the library is pure): the state it publishes
//! and notifies every tick, and the commands it reads.

use ipc_types::{ControlCommand, PlantState, Versioned};
use plant_proc::driver::CommandIn;
use rt::child::Child;
use rt::clock::monotonic_ns;
use rt::ipc::{EventNotifier, IpcError, Pub, Sub, telemetry_buffer};

pub(crate) struct Ports {
    state_pub: Pub<PlantState>,
    notifier: EventNotifier,
    cmd_sub: Sub<ControlCommand>,
    /// States published so far.
    published: u64,
}

impl Ports {
    pub(crate) fn open(ch: &Child) -> Result<Ports, IpcError> {
        let max = telemetry_buffer(ch.cfg.timing.period_ns());
        let (node, state) = (&ch.node, ch.run.plant_state());
        Ok(Ports {
            state_pub: rt::ipc::publisher(node, &state, max)?,
            notifier: rt::ipc::notifier(node, &state)?,
            cmd_sub: rt::ipc::subscriber(node, &ch.run.control_command(), max, 8)?,
            published: 0,
        })
    }

    /// Publishes a state, counted and stamped, and wakes the controller; the state as sent.
    pub(crate) fn publish(&mut self, mut msg: PlantState) -> PlantState {
        self.published += 1;
        msg.published = self.published;
        msg.publish_ns = monotonic_ns();
        rt::ipc::send(&self.state_pub, msg);
        let _ = rt::alloc_count::ipc_scope(|| self.notifier.notify());
        msg
    }

    /// The newest command (largest seq) received since the last tick; whether one had another
    /// protocol version.
    pub(crate) fn newest_command(&self) -> (Option<CommandIn>, bool) {
        let (mut command, mut bad_version) = (None::<CommandIn>, false);
        while let Some(c) = rt::ipc::receive(&self.cmd_sub) {
            if c.check_version().is_err() {
                bad_version = true;
                continue;
            }
            if command.is_none_or(|n| c.seq >= n.seq) {
                command = Some(CommandIn {
                    seq: c.seq,
                    u: c.u,
                    publish_ns: c.publish_ns,
                });
            }
        }
        (command, bad_version)
    }
}
