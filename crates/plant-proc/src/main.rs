//! plant-proc: the simulated robot as a process. The stand-in for the hardware and the clock master:
//! every period, on an absolute CLOCK_MONOTONIC deadline, it applies the command that answers the
//! previous state, integrates one period, publishes the state and wakes the controller. It brakes by
//! itself on command timeout, invalid command, the supervisor's word, or the supervisor's silence.

use std::ops::ControlFlow;

use anyhow::{Result, anyhow};
use clap::Parser;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::{
    ChildState, ControlCommand, DriveMode, EndCause, PlantState, Process, SupervisorMode, Versioned,
};
use plant_proc::driver::{CommandIn, PlantDriver, TickIn};
use plant_proc::{BrakeCause, V2};
use rt::child::{Child, ChildArgs, EndsOn, LinkHealth};
use rt::clock::monotonic_ns;
use rt::ipc::{event_service, pubsub_sized, telemetry_buffer};
use rt::schedule::{Schedule, Wake};

/// The simulated five-bar robot (Table 1), its friction and environment, at 1 kHz. Started by the
/// supervisor.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    child: ChildArgs,
}

rt::child_main!("plant-proc", Args, run);

/// The plant's ports.
struct Ports {
    state_pub: Publisher<ipc::Service, PlantState, ()>,
    notifier: Notifier<ipc::Service>,
    cmd_sub: Subscriber<ipc::Service, ControlCommand, ()>,
}

impl Ports {
    fn open(ch: &Child) -> Result<Ports> {
        let max = telemetry_buffer(ch.cfg.timing.period_ns());
        Ok(Ports {
            state_pub: pubsub_sized::<PlantState>(&ch.node, &ch.run.plant_state(), max)?
                .publisher_builder()
                .create()
                .map_err(|e| anyhow!("state publisher: {e:?}"))?,
            notifier: event_service(&ch.node, &ch.run.plant_state())?
                .notifier_builder()
                .create()
                .map_err(|e| anyhow!("state notifier: {e:?}"))?,
            cmd_sub: pubsub_sized::<ControlCommand>(&ch.node, &ch.run.control_command(), max)?
                .subscriber_builder()
                .buffer_size(8)
                .create()
                .map_err(|e| anyhow!("command subscriber: {e:?}"))?,
        })
    }

    /// Publishes a state, stamped, and wakes the controller.
    fn publish(&self, mut msg: PlantState, published: u64) -> PlantState {
        msg.published = published;
        msg.publish_ns = monotonic_ns();
        rt::ipc::send(&self.state_pub, msg);
        let _ = rt::alloc_count::ipc_scope(|| self.notifier.notify());
        msg
    }

    /// The newest command (largest seq) received since the last tick; whether one had another
    /// protocol version.
    fn newest_command(&self) -> (Option<CommandIn>, bool) {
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

/// The plant's loop state.
struct PlantLoop {
    ch: Child,
    ports: Ports,
    driver: PlantDriver,
    period: u64,
    overrun: robot_config::OverrunPolicy,
    published: u64,
    bad_version: bool,
    /// A run is over once the robot is held after the end was asked for; give up waiting after 1 s.
    ending_since: Option<u64>,
    held_since: Option<u64>,
    /// Why the run ends, from the first tick that said so.
    end: Option<EndCause>,
}

impl PlantLoop {
    /// One wake-up: the supervisor's word, the newest command, the drive's ticks, the state out.
    fn tick(&mut self, w: Wake, sched: &Schedule) -> ControlFlow<()> {
        let ticks = self.overrun.ticks(w.missed_periods);
        // The heartbeat loss counts executed ticks, never the wall-clock time of a stall; the drive
        // decides it tick by tick (`PlantDriver::tick`).
        let (view, health) = self.ch.supervisor.poll(ticks * self.period);
        let mut brake = match (view.mode, health) {
            (_, LinkHealth::Incompatible | LinkHealth::Orphaned) => Some(BrakeCause::HeartbeatLost),
            (SupervisorMode::SafeStop, _) | (SupervisorMode::Shutdown, _) => {
                Some(BrakeCause::Commanded)
            }
            _ => None,
        };
        if self.ch.stop_requested() {
            brake = Some(BrakeCause::Commanded);
        }
        let (command, bad_version) = self.ports.newest_command();
        self.bad_version |= bad_version;
        if self.bad_version {
            brake = Some(BrakeCause::InvalidCommand);
        }
        let state = self.driver.tick(TickIn {
            command,
            brake,
            supervisor_silent_ticks: (view.silent_ns / self.period).min(u32::MAX as u64) as u32,
            ticks,
        });
        let mut msg = *state;
        msg.tick_ns = w.deadline_ns;
        msg.wake_ns = w.wake_ns();
        msg.next_tick_ns = sched.next_tick_ns;
        msg.overruns = sched.overruns;
        msg.stalls = sched.stalls.min(u32::MAX as u64) as u32;
        self.published += 1;
        let msg = self.ports.publish(msg, self.published);
        // The run ends for the plant when it was told to brake, or when its supervisor is gone (its
        // silence reached the heartbeat timeout, whatever the drive braked for first).
        let ending = brake.is_some() || matches!(health, LinkHealth::Lost | LinkHealth::Orphaned);
        if ending && self.end.is_none() {
            let cause = self.ch.end_cause(&view, health, EndsOn::SupervisorSilence);
            self.end = Some(cause.unwrap_or(EndCause::Braked));
        }
        let child_state = if ending {
            ChildState::Stopping
        } else {
            ChildState::Running
        };
        self.ch.heartbeat.beat(
            msg.publish_ns,
            child_state,
            sched.wakes,
            sched.overruns,
            false,
        );
        if ending && self.end_reached(&msg) {
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    }

    /// Once held, the held state is published 20 periods more so every reader sees it; the plant gives
    /// up waiting for held 1 s after the brake began.
    fn end_reached(&mut self, msg: &PlantState) -> bool {
        let braking_since = *self.ending_since.get_or_insert(msg.wake_ns);
        if msg.mode == DriveMode::Held.wire() {
            let since = *self.held_since.get_or_insert(msg.wake_ns);
            if msg.wake_ns.saturating_sub(since) > 20 * self.period {
                return true;
            }
        }
        msg.wake_ns.saturating_sub(braking_since) > 1_000_000_000
    }
}

fn run(args: &Args) -> Result<()> {
    let mut ch = Child::start(Process::Plant, &args.child, |c| {
        (c.realtime.plant_priority, c.realtime.plant_cpu)
    })?;
    let cfg = ch.cfg.clone();
    let ports = Ports::open(&ch)?;
    // The robot starts at rest at x_d(0).
    let x0 = cfg.reference.at(0.0).x;
    let driver = PlantDriver::new(&cfg, V2::new(x0[0], x0[1]));
    if let Err(cause) = ch.standby(|_| true) {
        ch.last_beat(0, 0, cause);
        return Ok(());
    }
    // Until now the plant died with its supervisor (SIGKILL, set by the launcher). From now on its
    // supervisor's death continues it (SIGCONT: even a stopped plant wakes), and the plant sees at its
    // next tick that it was orphaned, brakes and ends: the stand-in for a drive's own safe stop.
    // (A supervisor already gone by now is `Orphaned` at the first tick.)
    if let Err(e) = rt::sys::set_parent_death_signal(rt::sys::SIGCONT) {
        rt::say!("plant-proc: warning: cannot set the parent-death signal: {e}");
    }
    let period = cfg.timing.period_ns();
    // The first state (the robot at rest), so the first tick has an answer to apply.
    // Its ticks are on the run's grid, phase 0: every other loop's phase is counted from them.
    let now = monotonic_ns();
    let start = rt::schedule::first_deadline(ch.supervisor.armed_ns(), period, 0, now);
    let mut first = *driver.state();
    (first.tick_ns, first.wake_ns, first.next_tick_ns) = (now, now, start);
    ports.publish(first, 1);
    let mut lp = PlantLoop {
        ch,
        ports,
        driver,
        period,
        overrun: cfg.timing.overrun,
        published: 1,
        bad_version: false,
        ending_since: None,
        held_since: None,
        end: None,
    };
    let sched = rt::schedule::run_periodic(period, start, |w, sched| lp.tick(w, sched));
    let end = lp.end.unwrap_or(EndCause::Braked);
    lp.ch.last_beat(sched.wakes, sched.overruns, end);
    let s = lp.driver.state();
    rt::say!(
        "plant-proc: stopped after {} ticks: mode {}, brake cause {} (after {} ticks), missed commands {}, \
         overruns {}, stalls {}, hot-loop allocations {}",
        s.seq,
        DriveMode::from_wire(s.mode)
            .map(|m| m.name())
            .unwrap_or("?"),
        BrakeCause::from_wire(s.brake_cause)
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
