//! plant-proc: the simulated robot as a process. The stand-in for the hardware and the clock master:
//! every period, on an absolute CLOCK_MONOTONIC deadline, it applies the command that answers the
//! previous state, integrates one period, publishes the state and wakes the controller. It brakes by
//! itself on command timeout, invalid command, the supervisor's word, or the supervisor's silence.

use std::ops::ControlFlow;

use anyhow::{Result, anyhow};
use clap::Parser;
use ipc_types::{
    ChildState, ControlCommand, DriveMode, PlantState, ProcessId, SupervisorMode, Versioned,
};
use plant_proc::driver::{CommandIn, PlantDriver, TickIn};
use plant_proc::{BrakeCause, V2};
use rt::child::{Child, ChildArgs, LinkHealth};
use rt::clock::monotonic_ns;
use rt::ipc::{event_service, pubsub};

/// The simulated five-bar robot (Table 1), its friction and environment, at 1 kHz. Started by the
/// supervisor.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    child: ChildArgs,
}

rt::child_main!("plant-proc", Args, run);

fn run(args: &Args) -> Result<()> {
    let mut ch = Child::start(ProcessId::Plant, &args.child, |c| {
        (c.realtime.plant_priority, c.realtime.plant_cpu)
    })?;
    let cfg = ch.cfg.clone();
    let state_pub = pubsub::<PlantState>(&ch.node, &ch.prefix.plant_state())?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("state publisher: {e:?}"))?;
    let notifier = event_service(&ch.node, &ch.prefix.plant_state())?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("state notifier: {e:?}"))?;
    let cmd_sub = pubsub::<ControlCommand>(&ch.node, &ch.prefix.control_command())?
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .map_err(|e| anyhow!("command subscriber: {e:?}"))?;

    // The robot starts at rest at x_d(0).
    let x0 = cfg.reference.at(0.0).x;
    let mut driver = PlantDriver::new(&cfg, V2::new(x0[0], x0[1]));
    if !ch.standby(|_| true) {
        ch.heartbeat.last_beat(0, 0);
        return Ok(());
    }

    let period = cfg.timing.period_ns();
    // A run is over once the robot is held after the end was asked for; give up waiting after 1 s.
    let (mut ending_since, mut held_since): (Option<u64>, Option<u64>) = (None, None);
    let mut published = 0u64;
    let mut bad_version = false;
    // The first state (the robot at rest), so the first tick has an answer to apply.
    let now = monotonic_ns();
    let mut first = *driver.state();
    published += 1;
    (
        first.tick_ns,
        first.wake_ns,
        first.published,
        first.publish_ns,
    ) = (now, now, published, now);
    rt::ipc::send(&state_pub, first);
    let _ = rt::alloc_count::ipc_scope(|| notifier.notify());
    let start = now + period;
    let overrun = cfg.timing.overrun;
    let sched = rt::schedule::run_periodic(period, start, |w, sched| {
        let ticks = overrun.ticks(w.missed_periods);
        // The heartbeat loss counts executed ticks, never the wall-clock time of a stall; the drive
        // decides it tick by tick (`PlantDriver::tick`).
        let (view, health) = ch.supervisor.poll(ticks * period);
        let mut brake = match (view.mode, health) {
            (_, LinkHealth::Incompatible) => Some(BrakeCause::HeartbeatLost),
            (SupervisorMode::SafeStop, _) | (SupervisorMode::Shutdown, _) => {
                Some(BrakeCause::Commanded)
            }
            _ => None,
        };
        if ch.stop_requested() {
            brake = Some(BrakeCause::Commanded);
        }
        // The newest command (largest seq) received since the last tick.
        let mut command: Option<CommandIn> = None;
        while let Some(c) = rt::ipc::receive(&cmd_sub) {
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
        if bad_version {
            brake = Some(BrakeCause::InvalidCommand);
        }
        let wake_ns = w.wake_ns();
        let state = driver.tick(TickIn {
            command,
            brake,
            supervisor_silent_ticks: (view.silent_ns / period).min(u32::MAX as u64) as u32,
            ticks,
        });
        let mut msg = *state;
        msg.tick_ns = w.deadline_ns;
        msg.wake_ns = wake_ns;
        msg.next_tick_ns = sched.next_tick_ns;
        msg.overruns = sched.overruns;
        msg.stalls = sched.stalls.min(u32::MAX as u64) as u32;
        published += 1;
        msg.published = published;
        msg.publish_ns = monotonic_ns();
        rt::ipc::send(&state_pub, msg);
        let _ = rt::alloc_count::ipc_scope(|| notifier.notify());

        // The run ends for the plant when it was told to brake, or when its supervisor is gone (the
        // drive has braked on the same count of silent ticks).
        let ending = brake.is_some() || health == LinkHealth::Lost;
        let running = !ending;
        let child_state = if running {
            ChildState::Running
        } else {
            ChildState::Stopping
        };
        ch.heartbeat.beat(
            msg.publish_ns,
            child_state,
            sched.wakes,
            sched.overruns,
            false,
        );
        // The end: once held, publish the held state 20 periods more so every reader sees it; give up
        // waiting for held 1 s after the brake began.
        if ending {
            let braking_since = *ending_since.get_or_insert(wake_ns);
            if msg.mode == DriveMode::Held.wire() {
                let since = *held_since.get_or_insert(wake_ns);
                if wake_ns.saturating_sub(since) > 20 * period {
                    return ControlFlow::Break(());
                }
            }
            if wake_ns.saturating_sub(braking_since) > 1_000_000_000 {
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    });
    ch.heartbeat.last_beat(sched.wakes, sched.overruns);
    let s = driver.state();
    eprintln!(
        "plant-proc: stopped after {} ticks: mode {}, brake cause {} (after {} ticks), missed commands {}, \
         overruns {}, stalls {}, hot-loop allocations {}",
        s.seq,
        DriveMode::from_wire(s.mode)
            .map(|m| m.name())
            .unwrap_or("?"),
        ipc_types::BrakeCause::from_wire(s.brake_cause)
            .map(|m| m.name())
            .unwrap_or("?"),
        s.brake_after_ticks,
        s.missed_commands,
        sched.overruns,
        sched.stalls,
        rt::alloc_count::hot_allocations()
    );
    Ok(())
}
