//! The controller process: its ports around the pure `AdmittanceController`, as an `rt::task::Task`.
//! Each wake-up answers the newest plant state once, with the newest usable impedance profile (the last
//! one stays in force while the estimator is gone).

use controller_proc::{AdmittanceController, ControllerInput, ControllerOutput};
use ipc_types::{ControlCommand, ImpedanceProfile, PlantState, Process, Versioned};
use robot_config::Config;
use rt::child::Child;
use rt::ipc::{EventListener, MAX_SUBSCRIBER_BUFFER, Pub, Sub, telemetry_buffer};
use rt::task::{Clock, Iteration, Step, Task};

use crate::Args;

pub(crate) struct ControllerProcess {
    states: Sub<PlantState>,
    listener: EventListener,
    profiles: Sub<ImpedanceProfile>,
    commands: Pub<ControlCommand>,
    controller: AdmittanceController,
    profile: Option<ImpedanceProfile>,
    last_answered: Option<u64>,
    cmd: ControlCommand,
    /// Commands sent, states and profiles refused.
    counts: (u64, u64, u64),
}

impl Task for ControllerProcess {
    const PROCESS: Process = Process::Controller;
    type Args = Args;

    fn open(ch: &Child, _: &Args) -> Result<Self, rt::ipc::IpcError> {
        let (node, max) = (&ch.node, telemetry_buffer(ch.cfg.timing.period_ns()));
        let (state, profile) = (ch.run.plant_state(), ch.run.impedance_profile());
        Ok(ControllerProcess {
            states: rt::ipc::subscriber(node, &state, max, 4)?,
            listener: rt::ipc::listener(node, &state)?,
            profiles: rt::ipc::subscriber(node, &profile, MAX_SUBSCRIBER_BUFFER, 2)?,
            commands: rt::ipc::publisher(node, &ch.run.control_command(), max)?,
            controller: AdmittanceController::new(&ch.cfg),
            profile: None,
            last_answered: None,
            cmd: ControlCommand::new(),
            counts: (0, 0, 0),
        })
    }

    /// Ready once it has a profile to answer with.
    fn ready(&mut self, _: &Child) -> bool {
        self.drain_profiles();
        self.profile.is_some()
    }

    /// Each wake-up stands for one plant period (2 ms waits when the states stop).
    fn clock(cfg: &Config) -> Clock {
        let period_ns = cfg.timing.period_ns();
        Clock::Paced {
            period_ns,
            wait_ns: 2_000_000,
        }
    }

    fn wait(&mut self, timeout: std::time::Duration) {
        let _ = self.listener.timed_wait(|_| {}, timeout);
    }

    fn step(&mut self, _: &mut Child, it: &Iteration) -> Step {
        self.drain_profiles();
        let newest = self.newest_state();
        let (Some(st), Some(p)) = (newest, self.profile) else {
            return Step::Continue;
        };
        if self.last_answered.is_some_and(|l| st.seq <= l) {
            return Step::Continue;
        }
        self.last_answered = Some(st.seq);
        let input = ControllerInput {
            t: st.t,
            x: st.x,
            v: st.v,
            f_h: st.f_sensor,
            u_applied: st.u_applied,
        };
        match self.controller.step(&input, &p) {
            // A state with a non-finite value gets no answer: the plant holds, then brakes.
            None => self.counts.1 += 1,
            Some(out) => self.answer(&st, &out, p.seq, it),
        }
        Step::Continue
    }

    fn finish(&self, _: u64) -> String {
        let (answered, states, profiles) = self.counts;
        format!(
            "stopped after {answered} commands; refused states {states}, refused profiles \
             {profiles}, hot-loop allocations {}",
            rt::alloc_count::hot_allocations()
        )
    }
}

impl ControllerProcess {
    /// The newest usable profile; the others are counted.
    fn drain_profiles(&mut self) {
        while let Some(p) = rt::ipc::receive(&self.profiles) {
            if p.check_version().is_ok() && p.is_usable() {
                self.profile = Some(p);
            } else {
                self.counts.2 += 1;
            }
        }
    }

    /// The newest plant state (largest seq) received since the last wake-up; refused ones are counted.
    fn newest_state(&mut self) -> Option<PlantState> {
        let mut newest: Option<PlantState> = None;
        while let Some(st) = rt::ipc::receive(&self.states) {
            if st.check_version().is_err() {
                self.counts.1 += 1;
            } else if newest.is_none_or(|n| st.seq >= n.seq) {
                newest = Some(st);
            }
        }
        newest
    }

    /// The command answering `st`, with the stamps the supervisor times it by, sent.
    fn answer(
        &mut self,
        st: &PlantState,
        out: &ControllerOutput,
        impedance_seq: u64,
        it: &Iteration,
    ) {
        let c = &mut self.cmd;
        out.write_to(c);
        (c.seq, c.impedance_seq) = (st.seq, impedance_seq);
        (c.state_wake_ns, c.state_publish_ns, c.wake_ns) =
            (st.wake_ns, st.publish_ns, it.wake.deadline_ns);
        if it.view.inject_nan_command {
            c.u = [f64::NAN; 2];
        }
        self.counts.0 += 1;
        c.published = self.counts.0;
        c.publish_ns = rt::clock::monotonic_ns();
        rt::ipc::send(&self.commands, *c);
    }
}
