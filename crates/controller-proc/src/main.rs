//! controller-proc: the 1 kHz adaptive robust admittance controller (TDE) as a process. Paced by the
//! plant's state notification: it answers each state with one command, computed from the newest
//! impedance profile the estimator published.

use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Parser;
use controller_proc::{AdmittanceController, ControllerInput, ControllerOutput};
use ipc_types::{
    ChildState, ControlCommand, EndCause, ImpedanceProfile, PlantState, Process, SupervisorMode,
    Versioned,
};
use rt::child::{Child, ChildArgs, EndsOn};
use rt::clock::monotonic_ns;
use rt::ipc::{event_service, pubsub, pubsub_sized, telemetry_buffer};

/// The adaptive robust admittance controller with time-delay estimation. Started by the supervisor.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    child: ChildArgs,
}

rt::child_main!("controller-proc", Args, run);

fn run(args: &Args) -> Result<()> {
    let mut ch = Child::start(Process::Controller, &args.child, |c| {
        (c.realtime.controller_priority, c.realtime.controller_cpu)
    })?;
    let cfg = ch.cfg.clone();
    let max = telemetry_buffer(cfg.timing.period_ns());
    let state_sub = pubsub_sized::<PlantState>(&ch.node, &ch.run.plant_state(), max)?
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .map_err(|e| anyhow!("state subscriber: {e:?}"))?;
    let listener = event_service(&ch.node, &ch.run.plant_state())?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("state listener: {e:?}"))?;
    let profile_sub = pubsub::<ImpedanceProfile>(&ch.node, &ch.run.impedance_profile())?
        .subscriber_builder()
        .buffer_size(2)
        .create()
        .map_err(|e| anyhow!("impedance subscriber: {e:?}"))?;
    let cmd_pub = pubsub_sized::<ControlCommand>(&ch.node, &ch.run.control_command(), max)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("command publisher: {e:?}"))?;

    let mut controller = AdmittanceController::new(&cfg);
    let mut profile: Option<ImpedanceProfile> = None;
    let mut refused_profiles = 0u64;
    // Newest usable profile; the last one stays in force when the estimator is gone.
    let mut drain_profiles = |profile: &mut Option<ImpedanceProfile>| {
        while let Some(p) = rt::ipc::receive(&profile_sub) {
            if p.check_version().is_ok() && p.is_usable() {
                *profile = Some(p);
            } else {
                refused_profiles += 1;
            }
        }
    };
    let ready = ch.standby(|_| {
        drain_profiles(&mut profile);
        profile.is_some()
    });
    if let Err(cause) = ready {
        ch.last_beat(0, 0, cause);
        return Ok(());
    }

    let wait = Duration::from_millis(2);
    let period = cfg.timing.period_ns();
    let mut last_answered: Option<u64> = None;
    let (mut answered, mut refused_states) = (0u64, 0u64);
    let mut cmd = ControlCommand::new();
    let end: EndCause;
    rt::alloc_count::arm_this_thread();
    loop {
        let _ = listener.timed_wait(|_| {}, wait);
        let wake = monotonic_ns();
        // Each wake-up stands for one plant period (it is paced by the plant's states; 2 ms waits
        // when they stop): a stall of the machine does not count as the supervisor's silence.
        let (view, health) = ch.supervisor.poll(period);
        if let Some(cause) = ch.end_cause(&view, health, EndsOn::SupervisorSilence) {
            end = cause;
            break;
        }
        drain_profiles(&mut profile);
        let newest = newest_state(&state_sub, &mut refused_states);
        if let (Some(st), Some(p)) = (newest, profile.as_ref())
            && last_answered.is_none_or(|l| st.seq > l)
        {
            last_answered = Some(st.seq);
            let input = ControllerInput {
                t: st.t,
                x: st.x,
                v: st.v,
                f_h: st.f_sensor,
                u_applied: st.u_applied,
            };
            match controller.step(&input, p) {
                // A state with a non-finite value gets no answer: the plant holds, then brakes.
                None => refused_states += 1,
                Some(out) => {
                    fill_command(&mut cmd, &st, &out, p.seq, wake);
                    if view.inject_nan_command {
                        cmd.u = [f64::NAN; 2];
                    }
                    answered += 1;
                    cmd.published = answered;
                    cmd.publish_ns = monotonic_ns();
                    rt::ipc::send(&cmd_pub, cmd);
                }
            }
        }
        let state = if view.mode == SupervisorMode::Run {
            ChildState::Running
        } else {
            ChildState::Stopping
        };
        ch.heartbeat.beat(monotonic_ns(), state, answered, 0, false);
    }
    rt::alloc_count::disarm_this_thread();
    ch.last_beat(answered, 0, end);
    rt::say!(
        "controller-proc: stopped after {answered} commands; refused states {refused_states}, refused \
         profiles {refused_profiles}, hot-loop allocations {}",
        rt::alloc_count::hot_allocations()
    );
    Ok(())
}

/// The newest plant state (largest seq) received since the last wake-up; refused ones are counted.
fn newest_state(
    sub: &iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, PlantState, ()>,
    refused: &mut u64,
) -> Option<PlantState> {
    let mut newest: Option<PlantState> = None;
    while let Some(st) = rt::ipc::receive(sub) {
        if st.check_version().is_err() {
            *refused += 1;
        } else if newest.is_none_or(|n| st.seq >= n.seq) {
            newest = Some(st);
        }
    }
    newest
}

/// The command answering `st`: the controller's output and the stamps the supervisor times it by.
fn fill_command(
    cmd: &mut ControlCommand,
    st: &PlantState,
    out: &ControllerOutput,
    impedance_seq: u64,
    wake_ns: u64,
) {
    cmd.seq = st.seq;
    cmd.u = out.u;
    cmd.state_wake_ns = st.wake_ns;
    cmd.state_publish_ns = st.publish_ns;
    cmd.wake_ns = wake_ns;
    cmd.tde_error = out.tde_error;
    cmd.adaptive_gain = out.adaptive_gain;
    cmd.admittance_error = out.admittance_error;
    cmd.admittance_trajectory = out.admittance_trajectory;
    cmd.desired_trajectory = out.desired_trajectory;
    cmd.desired_force = out.desired_force;
    cmd.filtered_error = out.filtered_error;
    cmd.impedance_seq = impedance_seq;
}
