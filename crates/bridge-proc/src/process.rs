//! The bridge as an `rt::task::Task`: each period it drains every service it reads, lets through
//! what its gates pass, and hands it to the Zenoh thread (`link`) with `try_send` on a bounded,
//! preallocated queue: it never blocks, never allocates, and what did not fit is counted.

use std::sync::mpsc::{SyncSender, TrySendError};

use ipc_types::fleet::RunState;
use ipc_types::{
    ControlCommand, EndCause, Heartbeat, ImpedanceProfile, PerProcess, PlantState, Process,
    SupervisorJson, SupervisorMode, Versioned,
};
use robot_config::Config;
use rt::child::Child;
use rt::ipc::{JSON_BUFFER, MAX_SUBSCRIBER_BUFFER, Sub, telemetry_buffer};
use rt::task::{Clock, Iteration, Step, Task};

use crate::Args;
use crate::gate::Gate;
use crate::link::{Link, Out};

/// The bridge's period: it drains its services at 100 Hz.
const PERIOD_NS: u64 = 10_000_000;

pub(crate) struct BridgeProcess {
    states: Sub<PlantState>,
    commands: Sub<ControlCommand>,
    profiles: Sub<ImpedanceProfile>,
    /// The other processes' heartbeats (None: its own).
    heartbeats: PerProcess<Option<Sub<Heartbeat>>>,
    status: Sub<SupervisorJson>,
    events: Sub<SupervisorJson>,
    gates: Gates,
    out: SyncSender<Out>,
    link: Option<Link>,
    state: RunState,
    /// When it opened, and its CPU time then (CLOCK_MONOTONIC, CLOCK_PROCESS_CPUTIME_ID; ns).
    opened: (u64, u64),
    /// Messages that did not fit in the queue to Zenoh.
    dropped: u64,
    passed: u64,
}

struct Gates {
    state: Gate,
    command: Gate,
    heartbeat: PerProcess<Gate>,
}

impl Task for BridgeProcess {
    const PROCESS: Process = Process::Bridge;
    /// It answers the queries for the report until the supervisor ends it (TERM, after the report
    /// is written and `fleet.linger_s` passed).
    const FINISHES_ITSELF: bool = true;
    const RESUMES: &'static [robot_config::processes::Resume] =
        &[robot_config::processes::Resume::Afresh];
    type Args = Args;

    fn open(ch: &Child, args: &Args) -> Result<Self, rt::ipc::IpcError> {
        let (node, run) = (&ch.node, &ch.run);
        let big = telemetry_buffer(ch.cfg.timing.period_ns());
        let small = MAX_SUBSCRIBER_BUFFER;
        let heartbeats = PerProcess::try_from_fn(|p| match p {
            Process::Bridge => Ok(None),
            p => rt::ipc::subscriber(node, &run.heartbeat(p), small, 16).map(Some),
        })?;
        let json = |s| rt::ipc::subscriber(node, &run.service(s), JSON_BUFFER, JSON_BUFFER);
        let (link, out) =
            Link::start(&ch.cfg, run, &args.args).map_err(|e| rt::ipc::IpcError::Port {
                port: "zenoh session",
                service: "robot-stack/**".into(),
                cause: e.into(),
            })?;
        let rate = ch.cfg.fleet.rate_hz;
        Ok(BridgeProcess {
            states: rt::ipc::subscriber(node, &run.plant_state(), big, big)?,
            commands: rt::ipc::subscriber(node, &run.control_command(), big, big)?,
            profiles: rt::ipc::subscriber(node, &run.impedance_profile(), small, 16)?,
            heartbeats,
            status: json(ipc_types::Service::SupervisorStatus)?,
            events: json(ipc_types::Service::SupervisorEvents)?,
            gates: Gates {
                state: Gate::new(rate),
                command: Gate::new(rate),
                heartbeat: PerProcess::from_fn(|_| Gate::new(rate)),
            },
            out,
            link: Some(link),
            state: RunState::Starting,
            opened: (rt::clock::monotonic_ns(), rt::clock::process_cpu_ns()),
            dropped: 0,
            passed: 0,
        })
    }

    fn clock(_: &Config) -> Clock {
        Clock::Periodic {
            period_ns: PERIOD_NS,
        }
    }

    fn step(&mut self, _: &mut Child, it: &Iteration) -> Step {
        let state = run_state(it.view.mode, it.end);
        if state != self.state {
            self.state = state;
            self.send(Out::State(state));
        }
        self.drain();
        match it.end {
            // Killed with the supervisor, or TERMed by it once the report was served for its time.
            Some(EndCause::Orphaned | EndCause::Terminated | EndCause::ProtocolMismatch) => {
                Step::Finished
            }
            _ if it.stop_requested => Step::Finished,
            _ => Step::Continue,
        }
    }

    fn finish(&self, iterations: u64) -> String {
        let wall = rt::clock::monotonic_ns().saturating_sub(self.opened.0) as f64 / 1e9;
        let cpu = rt::clock::process_cpu_ns().saturating_sub(self.opened.1) as f64 / 1e9;
        format!(
            "stopped after {iterations} periods; {} messages passed to Zenoh, {} dropped (its \
             queue full), hot-loop allocations {}, CPU {cpu:.3} s in {wall:.1} s ({:.2} %)",
            self.passed,
            self.dropped,
            rt::alloc_count::hot_allocations(),
            100.0 * cpu / wall.max(1e-9)
        )
    }
}

impl Drop for BridgeProcess {
    fn drop(&mut self) {
        if let Some(l) = self.link.take() {
            l.close(&self.out);
        }
    }
}

/// The fleet's state of the run, from the supervisor's word and the end of this process's run.
fn run_state(mode: SupervisorMode, end: Option<EndCause>) -> RunState {
    match (mode, end) {
        (_, Some(_)) | (SupervisorMode::Shutdown, _) => RunState::Ended,
        (SupervisorMode::Standby, None) => RunState::Starting,
        (SupervisorMode::Run, None) => RunState::Armed,
        (SupervisorMode::SafeStop, None) => RunState::SafeStopped,
    }
}

impl BridgeProcess {
    fn send(&mut self, m: Out) {
        match self.out.try_send(m) {
            Ok(()) => self.passed += 1,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// Every service, drained; what the gates pass goes to Zenoh.
    fn drain(&mut self) {
        while let Some(s) = rt::ipc::receive(&self.states) {
            if s.check_version().is_ok() && self.gates.state.pass(s.publish_ns) {
                self.send(Out::Plant(s));
            }
        }
        while let Some(c) = rt::ipc::receive(&self.commands) {
            if c.check_version().is_ok() && self.gates.command.pass(c.publish_ns) {
                self.send(Out::Command(c));
            }
        }
        while let Some(p) = rt::ipc::receive(&self.profiles) {
            if p.check_version().is_ok() {
                self.send(Out::Profile(p));
            }
        }
        for p in Process::ALL {
            while let Some(h) = self.heartbeats[p].as_ref().and_then(rt::ipc::receive) {
                let last = h.end_cause != EndCause::Running.wire();
                if h.check_version().is_ok() && (self.gates.heartbeat[p].pass(h.stamp_ns) || last) {
                    self.send(Out::Heartbeat(p, h));
                }
            }
        }
        while let Some(s) = rt::ipc::receive(&self.status) {
            if s.check_version().is_ok() {
                self.send(Out::Status(s));
            }
        }
        while let Some(e) = rt::ipc::receive(&self.events) {
            if e.check_version().is_ok() {
                self.send(Out::Event(e));
            }
        }
    }
}
