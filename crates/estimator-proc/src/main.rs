//! estimator-proc: the environment-impedance estimator and duality-principle impedance selector as a
//! process, on its own absolute-deadline clock (100 Hz default). Each period it integrates every plant
//! state buffered since the last one, then publishes the newest impedance profile.

use std::ops::ControlFlow;

use anyhow::{Result, anyhow};
use clap::Parser;
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use ipc_types::{ChildState, EndCause, ImpedanceProfile, PlantState, Process, Versioned};
use rt::child::{Child, ChildArgs, EndsOn};
use rt::clock::monotonic_ns;
use rt::ipc::{pubsub, pubsub_sized, telemetry_buffer};

/// The environment-impedance estimator (projection gradient or RLS) and impedance selector.
/// Started by the supervisor.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    child: ChildArgs,
    /// Start from these estimates `k_x,k_y,d_x,d_y` (the supervisor passes the last ones on a restart);
    /// clipped into the bounds.
    #[arg(long, value_name = "K_X,K_Y,D_X,D_Y", value_parser = parse_estimate)]
    resume_estimate: Option<[f64; 4]>,
}

fn parse_estimate(s: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    match v.as_slice() {
        [a, b, c, d] if v.iter().all(|x| x.is_finite()) => Ok([*a, *b, *c, *d]),
        _ => Err(format!(
            "expected four finite numbers k_x,k_y,d_x,d_y, got '{s}'"
        )),
    }
}

rt::child_main!("estimator-proc", Args, run);

fn run(args: &Args) -> Result<()> {
    let mut ch = Child::start(Process::Estimator, &args.child, |c| {
        (c.realtime.estimator_priority, c.realtime.estimator_cpu)
    })?;
    let cfg = ch.cfg.clone();
    // Room for the states of 256 ms (the service's most): a stalled estimator CPU loses none of
    // them in a steal of up to that long (the loss of a longer one is counted, `lost_samples`).
    let max = telemetry_buffer(cfg.timing.period_ns());
    let state_sub = pubsub_sized::<PlantState>(&ch.node, &ch.run.plant_state(), max)?
        .subscriber_builder()
        .buffer_size(max)
        .create()
        .map_err(|e| anyhow!("state subscriber: {e:?}"))?;
    let profile_pub = pubsub::<ImpedanceProfile>(&ch.node, &ch.run.impedance_profile())?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("impedance publisher: {e:?}"))?;

    let mut estimator = EnvironmentEstimator::new(&cfg.estimator, cfg.timing.period_s());
    if let Some(e) = args.resume_estimate {
        estimator.resume_from([e[0], e[1]], [e[2], e[3]]);
    }
    let selector = ImpedanceSelector::new(&cfg.estimator);
    let mut seq = 0u64;
    let mut publish =
        |est: &EnvironmentEstimator, samples: u32, t: f64, tick: u64, wake: u64, lost: u64| {
            let mut p = selector.select(est.stiffness(), est.damping());
            p.seq = seq;
            p.samples = samples;
            p.t = t;
            p.tick_ns = tick;
            p.wake_ns = wake;
            p.lost_samples = lost;
            seq += 1;
            rt::ipc::send(&profile_pub, p);
        };
    // The initial profile (estimates at their lower bounds), until the controller has it.
    let ready = ch.standby(|_| {
        // Stand-by profiles carry no tick (tick 0): the supervisor does not time them.
        publish(&estimator, 0, 0.0, 0, monotonic_ns(), 0);
        true
    });
    if let Err(cause) = ready {
        ch.last_beat(0, 0, cause);
        return Ok(());
    }

    let period = cfg.timing.estimator_period_ns();
    let (mut last_seq, mut lost, mut t) = (None::<u64>, 0u64, 0.0);
    // On the run's grid, `timing.estimator_phase` of a plant period after the plant's tick.
    let start = rt::schedule::first_deadline(
        ch.supervisor.armed_ns(),
        period,
        cfg.timing.estimator_phase_ns(),
        monotonic_ns(),
    );
    let mut end = EndCause::Shutdown;
    let sched = rt::schedule::run_periodic(period, start, |w, sched| {
        let wake = w.wake_ns();
        // One executed period per wake-up. The supervisor's silence does not end the estimator (its
        // death does, and the plant keeps the robot safe): a stalled CPU must not cost a restart.
        let (view, health) = ch.supervisor.poll(period);
        if let Some(cause) = ch.end_cause(&view, health, EndsOn::SupervisorWordOrDeath) {
            end = cause;
            return ControlFlow::Break(());
        }
        let mut samples = 0u32;
        while let Some(st) = rt::ipc::receive(&state_sub) {
            if st.check_version().is_err() || last_seq.is_some_and(|l| st.seq <= l) {
                continue;
            }
            if let Some(l) = last_seq {
                lost += st.seq - l - 1;
            }
            last_seq = Some(st.seq);
            // Only the running robot's samples carry information about the environment.
            if st.mode == ipc_types::DriveMode::Running.wire()
                && estimator.update(st.x, st.v, st.f_sensor)
            {
                samples += 1;
                t = st.t;
            }
        }
        publish(&estimator, samples, t, w.deadline_ns, wake, lost);
        ch.heartbeat.beat(
            monotonic_ns(),
            ChildState::Running,
            sched.wakes,
            sched.overruns,
            false,
        );
        ControlFlow::Continue(())
    });
    ch.last_beat(sched.wakes, sched.overruns, end);
    rt::say!(
        "estimator-proc: stopped after {} periods; k_hat {:?}, d_hat {:?}, lost samples {lost}, \
         hot-loop allocations {}",
        sched.wakes,
        estimator.stiffness(),
        estimator.damping(),
        rt::alloc_count::hot_allocations()
    );
    Ok(())
}
