//! The supervisor's iceoryx2 ports and the children's heartbeats.

use anyhow::{Result, anyhow};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::{
    ControlCommand, Heartbeat, ImpedanceProfile, PlantState, Process, RunId, SupervisorCommand,
    SupervisorMode, Versioned,
};
use rt::ipc::pubsub;

use crate::health::ChildHealth;

/// The supervisor's iceoryx2 ports.
pub(crate) struct Ports {
    pub(crate) command: iceoryx2::port::publisher::Publisher<ipc::Service, SupervisorCommand, ()>,
    pub(crate) states: Subscriber<ipc::Service, PlantState, ()>,
    pub(crate) commands: Subscriber<ipc::Service, ControlCommand, ()>,
    pub(crate) profiles: Subscriber<ipc::Service, ImpedanceProfile, ()>,
    pub(crate) heartbeats: [Subscriber<ipc::Service, Heartbeat, ()>; 3],
    pub(crate) msg: SupervisorCommand,
}

impl Ports {
    /// The supervisor's ports; its states and commands subscribers hold
    /// [`rt::ipc::TELEMETRY_SLACK_NS`] of periods of `period_ns`.
    pub(crate) fn open(node: &Node<ipc::Service>, run: &RunId, period_ns: u64) -> Result<Ports> {
        let e = |what: &str| {
            let what = what.to_string();
            move |err: &dyn std::fmt::Debug| anyhow!("{what}: {err:?}")
        };
        let sub_err = e("subscriber");
        let command = pubsub::<SupervisorCommand>(node, &run.supervisor_command())?
            .publisher_builder()
            .create()
            .map_err(|x| e("supervisor publisher")(&x))?;
        let big = rt::ipc::telemetry_buffer(period_ns);
        let states = rt::ipc::pubsub_sized::<PlantState>(node, &run.plant_state(), big)?
            .subscriber_builder()
            .buffer_size(big)
            .create()
            .map_err(|x| sub_err(&x))?;
        let commands = rt::ipc::pubsub_sized::<ControlCommand>(node, &run.control_command(), big)?
            .subscriber_builder()
            .buffer_size(big)
            .create()
            .map_err(|x| sub_err(&x))?;
        let profiles = pubsub::<ImpedanceProfile>(node, &run.impedance_profile())?
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|x| sub_err(&x))?;
        let hb = |p: Process| -> Result<Subscriber<ipc::Service, Heartbeat, ()>> {
            pubsub::<Heartbeat>(node, &run.heartbeat(p))?
                .subscriber_builder()
                .buffer_size(16)
                .create()
                .map_err(|x| anyhow!("heartbeat subscriber: {x:?}"))
        };
        Ok(Ports {
            command,
            states,
            commands,
            profiles,
            heartbeats: [
                hb(Process::Plant)?,
                hb(Process::Controller)?,
                hb(Process::Estimator)?,
            ],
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
    health: &mut [ChildHealth; 3],
    mut seen: impl FnMut(&Heartbeat),
) {
    for (i, sub) in ports.heartbeats.iter().enumerate() {
        while let Some(h) = rt::ipc::receive(sub) {
            if h.check_version().is_ok() {
                health[i].on_heartbeat(h);
                seen(&h);
            }
        }
    }
}
