//! The plant process's per-tick decisions, pure: which command to apply (the fresh answer to the
//! previous state, else the zero-order hold of the last good one, counted as a miss), the command
//! timeout, catching up missed ticks, and the state message it publishes.

use ipc_types::PlantState;
use robot_config::Config;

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
    /// Brake now, for this reason (supervisor's safe stop, lost heartbeat).
    pub brake: Option<BrakeCause>,
    /// Periods since the previous tick (1 on time; more after a stall: the missed ones are integrated
    /// with the held command).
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
            timeout_ticks: (cfg.safety.command_timeout_ms as u64 * 1000)
                .div_ceil(cfg.timing.period_us as u64),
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
            self.plant.brake(cause);
        }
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
        // Command timeout: no fresh command for `command_timeout`.
        if self.since_fresh >= self.timeout_ticks && self.plant.mode() == DriveMode::Running {
            self.plant.brake(BrakeCause::CommandTimeout);
        }
        let mut sample = self.plant.step(u);
        let late = input.ticks.saturating_sub(1);
        if late > 0 {
            self.state.overruns += 1;
            if self.plant.mode() == DriveMode::Running {
                self.miss(late);
            }
            for _ in 0..late {
                if self.since_fresh >= self.timeout_ticks && self.plant.mode() == DriveMode::Running
                {
                    self.plant.brake(BrakeCause::CommandTimeout);
                }
                sample = self.plant.step(self.held_command);
            }
        }
        self.state.seq += input.ticks.max(1);
        fill(&mut self.state, &sample, &self.plant);
        &self.state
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
    s.mode = match p.mode {
        DriveMode::Running => ipc_types::DriveMode::Running,
        DriveMode::Braking => ipc_types::DriveMode::Braking,
        DriveMode::Held => ipc_types::DriveMode::Held,
    }
    .wire();
    s.brake_cause = match plant.brake_cause() {
        None => ipc_types::BrakeCause::None,
        Some(BrakeCause::Commanded) => ipc_types::BrakeCause::Commanded,
        Some(BrakeCause::CommandTimeout) => ipc_types::BrakeCause::CommandTimeout,
        Some(BrakeCause::InvalidCommand) => ipc_types::BrakeCause::InvalidCommand,
        Some(BrakeCause::HeartbeatLost) => ipc_types::BrakeCause::HeartbeatLost,
        Some(BrakeCause::OutOfWorkspace) => ipc_types::BrakeCause::OutOfWorkspace,
    }
    .wire();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn driver() -> PlantDriver {
        PlantDriver::new(&Config::default(), V2::new(0.075, 0.65))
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
        let s = *d.tick(TickIn {
            command: c,
            brake: None,
            ticks: 1,
        });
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
            ticks: 1,
        });
        assert_eq!(s.missed_commands, 1);
        assert_eq!(s.miss_streak, 1);
    }

    #[test]
    fn command_timeout_brakes_after_20_ms_without_a_fresh_command() {
        let mut d = driver();
        for k in 0..19 {
            d.tick(TickIn {
                command: None,
                brake: None,
                ticks: 1,
            });
            assert_eq!(d.plant().mode(), DriveMode::Running, "tick {k}");
        }
        d.tick(TickIn {
            command: None,
            brake: None,
            ticks: 1,
        });
        assert_eq!(d.plant().brake_cause(), Some(BrakeCause::CommandTimeout));
        assert_eq!(d.state().max_miss_streak, 20);
        // Latched: fresh commands do not release it.
        for _ in 0..3000 {
            let c = answer(&d, [1.0, 1.0]);
            d.tick(TickIn {
                command: c,
                brake: None,
                ticks: 1,
            });
        }
        assert_eq!(d.plant().mode(), DriveMode::Held);
    }

    #[test]
    fn a_stall_integrates_the_missed_ticks_so_simulated_time_keeps_up() {
        let mut d = driver();
        let c = answer(&d, [0.0, 0.0]);
        let s = *d.tick(TickIn {
            command: c,
            brake: None,
            ticks: 5,
        });
        assert_eq!(s.seq, 5);
        assert!((s.t - 0.005).abs() < 1e-12);
        assert_eq!(s.overruns, 1);
        assert_eq!(s.missed_commands, 4);
    }

    #[test]
    fn nan_command_never_reaches_the_motors() {
        let mut d = driver();
        let c = answer(&d, [f64::NAN, 1.0]);
        let s = *d.tick(TickIn {
            command: c,
            brake: None,
            ticks: 1,
        });
        assert!(s.tau.iter().all(|t| t.is_finite()));
        assert_eq!(s.u_applied, [0.0, 0.0]);
        assert_eq!(s.brake_cause, ipc_types::BrakeCause::InvalidCommand.wire());
    }
}
