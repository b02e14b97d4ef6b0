//! The estimator process: its ports around the pure `EnvironmentEstimator` and `ImpedanceSelector`,
//! as an `rt::task::Task`. Each period it integrates every plant state of the running robot buffered
//! since the last one, then publishes one profile.

use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use ipc_types::{DriveMode, ImpedanceProfile, PlantState, Process, Versioned};
use robot_config::Config;
use robot_config::processes::Resume;
use rt::child::Child;
use rt::ipc::{MAX_SUBSCRIBER_BUFFER, Pub, Sub, telemetry_buffer};
use rt::task::{Clock, Iteration, Step, Task};

use crate::Args;

pub(crate) struct EstimatorProcess {
    states: Sub<PlantState>,
    profiles: Pub<ImpedanceProfile>,
    estimator: EnvironmentEstimator,
    selector: ImpedanceSelector,
    seq: u64,
    last_seq: Option<u64>,
    /// Plant states lost (gaps in seq), and the simulated time of the newest sample used.
    lost: u64,
    t: f64,
    /// Plant states integrated since the start.
    integrated: u64,
}

impl Task for EstimatorProcess {
    const PROCESS: Process = Process::Estimator;
    const RESUMES: &'static [Resume] = &[Resume::Afresh, Resume::LastEstimate];
    type Args = Args;

    fn open(ch: &Child, args: &Args) -> Result<Self, rt::ipc::IpcError> {
        // Room for the states of 256 ms (the service's most): a stalled estimator CPU loses none of
        // them in a steal of up to that long (the loss of a longer one is counted, `lost_samples`).
        let (node, max) = (&ch.node, telemetry_buffer(ch.cfg.timing.period_ns()));
        let mut estimator = EnvironmentEstimator::new(&ch.cfg.estimator, ch.cfg.timing.period_s());
        if let Some(e) = args.args.resume_estimate {
            estimator.resume_from(e.stiffness, e.damping);
        }
        Ok(EstimatorProcess {
            states: rt::ipc::subscriber(node, &ch.run.plant_state(), max, max)?,
            profiles: rt::ipc::publisher(node, &ch.run.impedance_profile(), MAX_SUBSCRIBER_BUFFER)?,
            estimator,
            selector: ImpedanceSelector::new(&ch.cfg.estimator),
            seq: 0,
            last_seq: None,
            lost: 0,
            t: 0.0,
            integrated: 0,
        })
    }

    /// The initial profile (estimates at their lower bounds) until the controller has it. Stand-by
    /// profiles carry no tick (tick 0): the supervisor does not time them.
    fn ready(&mut self, _: &Child) -> bool {
        self.publish(0, None, 0, rt::clock::monotonic_ns());
        true
    }

    fn clock(cfg: &Config) -> Clock {
        Clock::Periodic {
            period_ns: cfg.timing.estimator_period_ns(),
        }
    }

    fn step(&mut self, _: &mut Child, it: &Iteration) -> Step {
        let (mut samples, mut first) = (0u32, None);
        while let Some(st) = rt::ipc::receive(&self.states) {
            if st.check_version().is_err() || self.last_seq.is_some_and(|l| st.seq <= l) {
                continue;
            }
            first = first.or(Some(st.seq));
            if let Some(l) = self.last_seq {
                self.lost += st.seq - l - 1;
            }
            self.last_seq = Some(st.seq);
            // Only the running robot's samples carry information about the environment.
            if st.mode == DriveMode::Running.wire()
                && self.estimator.update(st.x, st.v, st.f_sensor)
            {
                samples += 1;
                self.t = st.t;
            }
        }
        let drained = first.zip(self.last_seq);
        self.publish(samples, drained, it.wake.deadline_ns, it.wake.wake_ns());
        Step::Continue
    }

    fn finish(&self, iterations: u64) -> String {
        format!(
            "stopped after {iterations} periods; k_hat [{:.3}, {:.3}], d_hat [{:.3}, {:.3}], lost \
             samples {}, hot-loop allocations {}",
            self.estimator.stiffness()[0],
            self.estimator.stiffness()[1],
            self.estimator.damping()[0],
            self.estimator.damping()[1],
            self.lost,
            rt::alloc_count::hot_allocations()
        )
    }
}

impl EstimatorProcess {
    /// The profile of the current estimates, stamped with the period's deadline and wake-up, and the
    /// seqs of the first and the newest state it `drained`.
    fn publish(&mut self, samples: u32, drained: Option<(u64, u64)>, tick_ns: u64, wake_ns: u64) {
        let e = &self.estimator;
        let mut p = self.selector.select(e.stiffness(), e.damping());
        (p.seq, p.samples, p.t) = (self.seq, samples, self.t);
        (p.tick_ns, p.wake_ns, p.lost_samples) = (tick_ns, wake_ns, self.lost);
        (p.first_state_seq, p.last_state_seq) = drained.unwrap_or((u64::MAX, u64::MAX));
        self.integrated += u64::from(samples);
        p.integrated_samples = self.integrated;
        self.seq += 1;
        rt::ipc::send(&self.profiles, p);
    }
}
