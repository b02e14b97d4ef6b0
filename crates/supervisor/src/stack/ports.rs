//! The supervisor's iceoryx2 ports and the children's heartbeats.

use iceoryx2::prelude::*;
use ipc_types::{
    ControlCommand, Heartbeat, ImpedanceProfile, PerProcess, PlantState, RunId, SupervisorCommand,
    SupervisorMode, Versioned,
};
use rt::ipc::{IpcError, MAX_SUBSCRIBER_BUFFER, Pub, Sub};

use crate::stack::health::ChildHealth;

/// The supervisor's iceoryx2 ports.
pub(crate) struct Ports {
    pub(crate) command: Pub<SupervisorCommand>,
    pub(crate) states: Sub<PlantState>,
    pub(crate) commands: Sub<ControlCommand>,
    pub(crate) profiles: Sub<ImpedanceProfile>,
    pub(crate) heartbeats: PerProcess<Sub<Heartbeat>>,
    pub(crate) msg: SupervisorCommand,
}

impl Ports {
    /// The supervisor's ports; its states and commands subscribers hold
    /// [`rt::ipc::TELEMETRY_SLACK_NS`] of periods of `period_ns`.
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        period_ns: u64,
    ) -> Result<Ports, IpcError> {
        let (big, small) = (rt::ipc::telemetry_buffer(period_ns), MAX_SUBSCRIBER_BUFFER);
        Ok(Ports {
            command: rt::ipc::publisher(node, &run.supervisor_command(), small)?,
            states: rt::ipc::subscriber(node, &run.plant_state(), big, big)?,
            commands: rt::ipc::subscriber(node, &run.control_command(), big, big)?,
            profiles: rt::ipc::subscriber(node, &run.impedance_profile(), small, 16)?,
            heartbeats: PerProcess::try_from_fn(|p| {
                rt::ipc::subscriber(node, &run.heartbeat(p), small, 16)
            })?,
            msg: SupervisorCommand::new(SupervisorMode::Standby, 0, 0),
        })
    }

    /// Drops what was published before arming (stand-by states, commands and profiles).
    pub(crate) fn discard_pending(&self) {
        while rt::ipc::receive(&self.states).is_some() {}
        while rt::ipc::receive(&self.commands).is_some() {}
        while rt::ipc::receive(&self.profiles).is_some() {}
    }

    /// Publishes the supervisor's word; the first `Run` is the arming instant every loop's deadline
    /// grid starts from.
    pub(crate) fn publish(&mut self, mode: SupervisorMode, inject_nan: bool, now: u64) {
        if mode == SupervisorMode::Run && self.msg.armed_ns == 0 {
            self.msg.armed_ns = now;
        }
        self.msg.mode = mode.wire();
        self.msg.inject_nan_command = inject_nan as u8;
        self.msg.seq += 1;
        self.msg.stamp_ns = now;
        rt::ipc::send(&self.command, self.msg);
    }
}

/// Drains every child's heartbeats into its health; each is handed to `seen` (the recorder).
pub(crate) fn drain_heartbeats(
    ports: &Ports,
    health: &mut PerProcess<ChildHealth>,
    mut seen: impl FnMut(ipc_types::Process, &Heartbeat),
) {
    for (p, sub) in ports.heartbeats.iter() {
        while let Some(h) = rt::ipc::receive(sub) {
            if h.check_version().is_ok() {
                health[p].on_heartbeat(h);
                seen(p, &h);
            }
        }
    }
}
