//! The plant process's per-tick decisions, pure: which command to apply (the fresh answer to the
//! previous state, else the zero-order hold of the last good one, counted as a miss), the command
//! timeout in executed ticks, the ticks a late wake-up executes (`timing.overrun`), and the state
//! message it publishes.

use ipc_types::PlantState;
use robot_config::Config;
use robot_config::silence::Silence;
use robot_config::units::ms_to_ticks;

use crate::V2;
use crate::plant::{BrakeCause, DriveMode, Plant};

/// A command as received: the seq of the state it answers, the force, its publish stamp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandIn {
    pub seq: u64,
    pub u: [f64; 2],
    pub publish_ns: u64,
}

/// One tick's inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickIn {
    /// The newest command received since the last tick, if any.
    pub command: Option<CommandIn>,
    /// Brake now, for this reason (the supervisor's word, a signal, an invalid message).
    pub brake: Option<BrakeCause>,
    /// The supervisor's silence as the link judged it: executed ticks without a new heartbeat, this
    /// wake-up's `ticks` included, against the heartbeat timeout in ticks. The drive brakes on
    /// HeartbeatLost at the tick where it is over.
    pub supervisor: Silence,
    /// Ticks to execute: 1, or after a late wake-up under `catch-up` 1 + the missed periods (they are
    /// integrated with the held command).
    pub ticks: u64,
}

/// The plant's drive logic around the physics.
pub struct PlantDriver {
    plant: Plant,
    held_command: [f64; 2],
    state: PlantState,
    since_fresh: u64,
    timeout_ticks: u64,
}

impl PlantDriver {
    /// The robot at rest at `x0`; the first state (seq 0) is ready to publish.
    pub fn new(cfg: &Config, x0: V2) -> Self {
        let mut plant = Plant::new(cfg, x0);
        let mut state = PlantState::new();
        fill(&mut state, &plant.sample_now(), &plant);
        PlantDriver {
            plant,
            held_command: [0.0; 2],
            state,
            since_fresh: 0,
            timeout_ticks: ms_to_ticks(cfg.safety.command_timeout_ms, cfg.timing.period_ns()),
        }
    }

    /// The drive as a recorded running state `state` left it (a re-simulation from a recording):
    /// the plant resumed there ([`Plant::resume`]), `held` the last valid command, a fresh command
    /// expected for `state`.
    pub fn resume(cfg: &Config, state: &PlantState, held: [f64; 2]) -> Self {
        let [x, v] = [state.x, state.v].map(|a| V2::new(a[0], a[1]));
        // One reading at arming, then one a tick.
        let plant = Plant::resume(cfg, state.t, x, v, state.tau, state.seq + 1);
        PlantDriver {
            plant,
            held_command: held,
            state: *state,
            since_fresh: 0,
            timeout_ticks: ms_to_ticks(cfg.safety.command_timeout_ms, cfg.timing.period_ns()),
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The state last produced (seq k), to publish.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Advances by `input.ticks` periods and returns the new state to publish.
    pub fn tick(&mut self, input: TickIn) -> &PlantState {
        if let Some(cause) = input.brake {
            self.brake(cause, 0);
        }
        let n = input.ticks.max(1);
        // The supervisor's silence at executed tick j of this wake-up (0-based).
        let silence_at = |j: u64| input.supervisor.before(n - 1 - j);
        self.check_heartbeat(silence_at(0));
        let fresh = input.command.filter(|c| c.seq == self.state.seq);
        let s = &mut self.state;
        let mut u = self.held_command;
        match fresh {
            Some(c) => {
                u = c.u;
                if self.plant.command_is_valid(c.u) {
                    self.held_command = c.u;
                }
                s.applied_command_seq = c.seq;
                s.applied_command_publish_ns = c.publish_ns;
                s.miss_streak = 0;
                self.since_fresh = 0;
            }
            // A stopping drive expects no commands: nothing is missed.
            None if self.plant.mode() == DriveMode::Running => self.miss(1),
            None => {}
        }
        self.check_command_timeout();
        let mut sample = self.plant.step(u);
        self.count_saturation(sample.saturated);
        // Catch-up: the missed periods run with the held command, each a miss.
        for j in 1..n {
            self.check_heartbeat(silence_at(j));
            if self.plant.mode() == DriveMode::Running {
                self.miss(1);
            }
            self.check_command_timeout();
            sample = self.plant.step(self.held_command);
            self.count_saturation(sample.saturated);
        }
        if self.plant.mode() != DriveMode::Running && self.state.brake_seq == u64::MAX {
            // Braked inside the physics (invalid command, out of workspace).
            self.state.brake_seq = self.state.seq;
        }
        self.state.seq += n;
        fill(&mut self.state, &sample, &self.plant);
        &self.state
    }

    /// Heartbeat loss: `heartbeat_timeout` of executed ticks without a new supervisor heartbeat.
    fn check_heartbeat(&mut self, silence: Silence) {
        if silence.is_over() {
            self.brake(
                BrakeCause::HeartbeatLost,
                silence.ticks.min(u32::MAX as u64) as u32,
            );
        }
    }

    /// Command timeout: `command_timeout` of executed ticks without a fresh command.
    fn check_command_timeout(&mut self) {
        if self.since_fresh >= self.timeout_ticks {
            self.brake(BrakeCause::CommandTimeout, self.since_fresh as u32);
        }
    }

    /// Starts the controlled stop; the first cause, its tick and the count that tripped it are kept.
    fn brake(&mut self, cause: BrakeCause, after_ticks: u32) {
        if self.plant.mode() != DriveMode::Running {
            return;
        }
        self.plant.brake(cause);
        self.state.brake_seq = self.state.seq;
        self.state.brake_after_ticks = match cause {
            BrakeCause::CommandTimeout | BrakeCause::HeartbeatLost => after_ticks,
            _ => 0,
        };
    }

    /// One executed tick's torque saturation, per motor: the total and the current run.
    fn count_saturation(&mut self, saturated: [bool; 2]) {
        let s = &mut self.state;
        for (i, at_limit) in saturated.into_iter().enumerate() {
            s.saturated_ticks[i] += u64::from(at_limit);
            s.saturation_streak[i] = if at_limit {
                s.saturation_streak[i].saturating_add(1)
            } else {
                0
            };
        }
    }

    fn miss(&mut self, n: u64) {
        let s = &mut self.state;
        s.missed_commands += n;
        s.miss_streak = s.miss_streak.saturating_add(n as u32);
        s.max_miss_streak = s.max_miss_streak.max(s.miss_streak);
        self.since_fresh += n;
    }
}

fn fill(s: &mut PlantState, p: &crate::PlantSample, plant: &Plant) {
    s.t = p.t;
    s.x = [p.x.x, p.x.y];
    s.v = [p.v.x, p.v.y];
    s.f_sensor = [p.f_sensor.x, p.f_sensor.y];
    s.tau = p.tau;
    s.u_applied = [p.u_applied.x, p.u_applied.y];
    s.mode = p.mode.wire();
    s.brake_cause = plant.brake_cause().unwrap_or(BrakeCause::None).wire();
}

/// The brake a tick asks for: another protocol version on the commands (never applied), SIGTERM, the
/// supervisor gone or speaking another protocol, or its word (SafeStop, Shutdown). The drive also brakes
/// by itself on a lost heartbeat and a command timeout ([`PlantDriver::tick`]).
pub fn brake_for(
    mode: ipc_types::SupervisorMode,
    supervisor_gone: bool,
    stop_requested: bool,
    bad_version: bool,
) -> Option<BrakeCause> {
    use ipc_types::SupervisorMode::{SafeStop, Shutdown};
    match mode {
        _ if bad_version => Some(BrakeCause::InvalidCommand),
        _ if stop_requested => Some(BrakeCause::Commanded),
        _ if supervisor_gone => Some(BrakeCause::HeartbeatLost),
        SafeStop | Shutdown => Some(BrakeCause::Commanded),
        _ => None,
    }
}

impl PlantDriver {
    /// The plant's last line: ticks, final mode and brake, misses, and the loop's `overruns` and
    /// `stalls`.
    pub fn describe_end(&self, overruns: u64, stalls: u64, hot_allocations: u64) -> String {
        let s = &self.state;
        let name = |m: Option<&'static str>| m.unwrap_or("?");
        // The count that tripped the brake, for the causes that count (0: none did).
        let after = match s.brake_after_ticks {
            0 => String::new(),
            1 => " (after 1 tick)".to_string(),
            n => format!(" (after {n} ticks)"),
        };
        format!(
            "stopped after {} ticks: mode {}, brake cause {}{after}, missed commands {}, \
             overruns {overruns}, stalls {stalls}, hot-loop allocations {hot_allocations}",
            s.seq,
            name(DriveMode::from_wire(s.mode).map(|m| m.name())),
            name(BrakeCause::from_wire(s.brake_cause).map(|m| m.name())),
            s.missed_commands,
        )
    }
}

/// When a plant told to end is done: once the robot is held, the held state is published for 20
/// periods more so every reader sees it; it gives up waiting for held 1 s after the brake began.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EndOfRun {
    braking_since: Option<u64>,
    held_since: Option<u64>,
}

impl EndOfRun {
    /// With the state `msg` just published by a plant that is ending (period `period_ns`): whether it
    /// is done.
    pub fn reached(&mut self, msg: &PlantState, period_ns: u64) -> bool {
        let braking_since = *self.braking_since.get_or_insert(msg.wake_ns);
        if msg.mode == DriveMode::Held.wire() {
            let since = *self.held_since.get_or_insert(msg.wake_ns);
            if msg.wake_ns.saturating_sub(since) > 20 * period_ns {
                return true;
            }
        }
        msg.wake_ns.saturating_sub(braking_since) > 1_000_000_000
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_config::OverrunPolicy;

    /// The supervisor silent for `ticks`, against the default heartbeat timeout (75 ms = 75 ticks).
    fn silent(ticks: u64) -> Silence {
        Silence { ticks, limit: 75 }
    }

    /// A tick's input without a brake request, the supervisor heard.
    fn on_time(command: Option<CommandIn>, ticks: u64) -> TickIn {
        TickIn {
            command,
            brake: None,
            supervisor: silent(0),
            ticks,
        }
    }

    fn driver() -> PlantDriver {
        PlantDriver::new(&Config::default(), V2::new(0.075, 0.65))
    }

    /// A drive resumed from one of its own states goes on as it did, bit for bit; with sensor noise
    /// on, the force reading draws what it drew (the velocity is resumed from a measured one, so
    /// the reading is only close).
    #[test]
    fn a_drive_resumed_from_its_state_goes_on_as_it_did() {
        for noise in [None, Some((0.05, 1e-4))] {
            let mut cfg = Config::default();
            cfg.scenario.noise = noise.map(|(force_std, velocity_std)| robot_config::SensorNoise {
                force_std,
                velocity_std,
                seed: 7,
            });
            let mut a = PlantDriver::new(&cfg, V2::new(0.075, 0.65));
            let u = |k: u64| [0.5 * (k as f64 * 0.01).sin(), 0.3];
            for k in 0..300 {
                let c = answer(&a, u(k));
                a.tick(on_time(c, 1));
            }
            let mut b = PlantDriver::resume(&cfg, a.state(), u(299));
            for k in 300..400 {
                let (ca, cb) = (answer(&a, u(k)), answer(&b, u(k)));
                let (sa, sb) = (*a.tick(on_time(ca, 1)), *b.tick(on_time(cb, 1)));
                assert_eq!(sa.seq, sb.seq);
                assert_eq!(sa.t, sb.t);
                if noise.is_none() {
                    assert_eq!(sa, sb, "tick {k}");
                } else if k == 300 {
                    // The same draw (another would differ by about its 0.05 N std); what is left is
                    // the environment's damping of the velocity's noise.
                    let df = (0..2).map(|i| (sa.f_sensor[i] - sb.f_sensor[i]).abs());
                    assert!(df.fold(0.0, f64::max) < 1e-6, "{sa:?}\n{sb:?}");
                }
            }
        }
    }

    fn answer(d: &PlantDriver, u: [f64; 2]) -> Option<CommandIn> {
        Some(CommandIn {
            seq: d.state().seq,
            u,
            publish_ns: 1,
        })
    }

    #[test]
    fn fresh_commands_are_applied_and_stale_ones_count_as_misses() {
        let mut d = driver();
        let c = answer(&d, [1.0, 0.0]);
        let s = *d.tick(on_time(c, 1));
        assert_eq!(s.seq, 1);
        assert_eq!(s.missed_commands, 0);
        assert_eq!(s.applied_command_seq, 0);
        // An answer to an older state is not fresh.
        let s = *d.tick(TickIn {
            command: Some(CommandIn {
                seq: 0,
                u: [5.0, 5.0],
                publish_ns: 2,
            }),
            brake: None,
            supervisor: silent(0),
            ticks: 1,
        });
        assert_eq!(s.missed_commands, 1);
        assert_eq!(s.miss_streak, 1);
    }

    #[test]
    fn command_timeout_brakes_after_20_ms_without_a_fresh_command() {
        let mut d = driver();
        for k in 0..19 {
            d.tick(on_time(None, 1));
            assert_eq!(d.plant().mode(), DriveMode::Running, "tick {k}");
        }
        d.tick(on_time(None, 1));
        assert_eq!(d.plant().brake_cause(), Some(BrakeCause::CommandTimeout));
        assert_eq!(d.state().max_miss_streak, 20);
        // Braked at the 20th executed tick without a fresh command, and it says so.
        assert_eq!(d.state().brake_after_ticks, 20);
        assert_eq!(d.state().brake_seq, 19);
        // Latched: fresh commands do not release it.
        for _ in 0..3000 {
            let c = answer(&d, [1.0, 1.0]);
            d.tick(on_time(c, 1));
        }
        assert_eq!(d.plant().mode(), DriveMode::Held);
    }

    #[test]
    fn catch_up_integrates_the_missed_ticks_so_simulated_time_keeps_up() {
        let mut d = driver();
        let c = answer(&d, [0.0, 0.0]);
        let s = *d.tick(on_time(c, 5));
        assert_eq!(s.seq, 5);
        assert!((s.t - 0.005).abs() < 1e-12);
        assert_eq!(s.missed_commands, 4);
        // A catch-up of more than the command timeout brakes, counted in executed ticks.
        let s = *d.tick(on_time(None, 30));
        assert_eq!(s.brake_cause, ipc_types::BrakeCause::CommandTimeout.wire());
        assert_eq!(s.brake_after_ticks, 20);
    }

    #[test]
    fn a_paused_stall_is_one_tick_and_misses_nothing() {
        // Under `pause` a wake-up 100 periods late executes one tick: the controller answered the
        // state before the machine stalled, so the command is fresh and the robot simply did not move.
        let mut d = driver();
        for _ in 0..3 {
            let c = answer(&d, [0.5, 0.0]);
            d.tick(on_time(c, OverrunPolicy::Pause.ticks(100)));
        }
        let s = d.state();
        assert_eq!(s.seq, 3);
        assert!((s.t - 0.003).abs() < 1e-12);
        assert_eq!((s.missed_commands, s.brake_seq), (0, u64::MAX));
        assert_eq!(OverrunPolicy::CatchUp.ticks(100), 101);
    }

    #[test]
    fn a_lost_heartbeat_records_its_tick_count() {
        let mut d = driver();
        let c = answer(&d, [0.0, 0.0]);
        d.tick(TickIn {
            command: c,
            brake: None,
            supervisor: silent(74),
            ticks: 1,
        });
        assert_eq!(d.plant().mode(), DriveMode::Running);
        let c = answer(&d, [0.0, 0.0]);
        d.tick(TickIn {
            command: c,
            brake: None,
            supervisor: silent(75),
            ticks: 1,
        });
        let s = d.state();
        assert_eq!(s.brake_cause, ipc_types::BrakeCause::HeartbeatLost.wire());
        assert_eq!((s.brake_after_ticks, s.brake_seq), (75, 1));
    }

    #[test]
    fn a_caught_up_stall_times_out_the_command_before_the_heartbeat() {
        // Catch-up of a 100 ms stall of the whole machine: the supervisor was silent through it too,
        // but the drive meets the command timeout (20 ticks) long before the heartbeat's (75).
        let mut d = driver();
        let c = answer(&d, [0.0, 0.0]);
        let s = *d.tick(TickIn {
            command: c,
            brake: None,
            supervisor: silent(101),
            ticks: 101,
        });
        assert_eq!(s.brake_cause, ipc_types::BrakeCause::CommandTimeout.wire());
        assert_eq!(s.brake_after_ticks, 20);
        assert_eq!(s.max_miss_streak, 20);
    }

    #[test]
    fn the_brake_a_tick_asks_for_puts_a_bad_command_first() {
        use ipc_types::SupervisorMode::*;
        assert_eq!(brake_for(Run, false, false, false), None);
        assert_eq!(
            brake_for(SafeStop, false, false, false),
            Some(BrakeCause::Commanded)
        );
        assert_eq!(
            brake_for(Run, true, false, false),
            Some(BrakeCause::HeartbeatLost)
        );
        assert_eq!(
            brake_for(Run, true, true, false),
            Some(BrakeCause::Commanded)
        );
        assert_eq!(
            brake_for(Shutdown, true, true, true),
            Some(BrakeCause::InvalidCommand)
        );
    }

    #[test]
    fn nan_command_never_reaches_the_motors() {
        let mut d = driver();
        let c = answer(&d, [f64::NAN, 1.0]);
        let s = *d.tick(on_time(c, 1));
        assert!(s.tau.iter().all(|t| t.is_finite()));
        assert_eq!(s.u_applied, [0.0, 0.0]);
        assert_eq!(s.brake_cause, ipc_types::BrakeCause::InvalidCommand.wire());
    }
}
