//! One period of the robot: the drive's state (running, braking, held), wired to the equations in
//! their own files: dynamics (1), friction, environment (3), scenarios, drive, RK4.

use robot_config::Config;

use crate::drive::{brake_torque, command_is_valid, holding_torque, motor_torques};
use crate::dynamics::FiveBarDynamics;
use crate::environment::{environment_force, wall_force};
use crate::friction::viscous_friction;
use crate::scenarios::{Noise, friction_factor_at, payload_at};
use crate::time_step::{self, Dynamics, Frame};
use crate::{M2, V2};

/// What the drive is doing, and why it brakes: the message contract's enums (one home), used here as
/// they go on the wire. `BrakeCause::None` is the wire's "no cause"; the plant holds `Option<BrakeCause>`.
pub use ipc_types::{BrakeCause, DriveMode};

/// What the robot's sensors and drive report after one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantSample {
    /// Simulated time, s.
    pub t: f64,
    /// Measured position of A0, m.
    pub x: V2,
    /// Measured velocity of A0 (with sensor noise), m/s.
    pub v: V2,
    /// Force-sensor reading f_h (with noise; includes the wall only when it is sensed), N.
    pub f_sensor: V2,
    /// The true total contact force on the robot, N.
    pub f_contact: V2,
    /// Motor torques applied over the period (at its start when the drive holds the force), N m.
    pub tau: [f64; 2],
    /// Whether motor i was at its torque limit over the period (its torque clipped).
    pub saturated: [bool; 2],
    /// The Cartesian force the motors applied at the period's start, J_q^T tau, N.
    pub u_applied: V2,
    pub mode: DriveMode,
}

/// What drives the joints over one integration step.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Actuation {
    /// These motor torques, held (`robot.drive_hold = torque`).
    Torque(V2),
    /// This Cartesian force, held: the torques J^T u of each pose, within the limit
    /// (`robot.drive_hold = force`).
    Force(V2),
    /// The controlled stop's joint damping.
    Brake,
}

/// The simulated robot and the world it touches.
pub struct Plant {
    model: FiveBarDynamics,
    cfg: PlantParams,
    t: f64,
    x: V2,
    v: V2,
    mode: DriveMode,
    cause: Option<BrakeCause>,
    tau: [f64; 2],
    saturated: [bool; 2],
    noise: Option<Noise>,
}

/// The copy of the configuration the plant needs (no heap).
#[derive(Clone, Debug)]
struct PlantParams {
    period: f64,
    substeps: u32,
    robot: robot_config::Robot,
    env: robot_config::Environment,
    scenario: robot_config::Scenario,
    max_command_force: f64,
    /// The torque each motor can give (infinite for an unlimited drive), N m.
    drive_limit: f64,
}

impl Plant {
    /// The robot at rest at `x0`.
    pub fn new(cfg: &Config, x0: V2) -> Plant {
        let noise = cfg.scenario.noise.as_ref().map(Noise::new);
        Plant {
            model: FiveBarDynamics::from_config(&cfg.robot),
            cfg: PlantParams {
                period: cfg.timing.period_s(),
                substeps: cfg.timing.rk4_substeps,
                robot: cfg.robot.clone(),
                env: cfg.environment.clone(),
                scenario: cfg.scenario.clone(),
                max_command_force: cfg.safety.max_command_force,
                drive_limit: cfg.robot.drive_limit(),
            },
            t: 0.0,
            x: x0,
            v: V2::zeros(),
            mode: DriveMode::Running,
            cause: None,
            tau: [0.0; 2],
            saturated: [false; 2],
            noise,
        }
    }

    pub fn model(&self) -> &FiveBarDynamics {
        &self.model
    }
    pub fn time(&self) -> f64 {
        self.t
    }
    pub fn position(&self) -> V2 {
        self.x
    }
    pub fn velocity(&self) -> V2 {
        self.v
    }
    pub fn mode(&self) -> DriveMode {
        self.mode
    }
    pub fn brake_cause(&self) -> Option<BrakeCause> {
        self.cause
    }

    /// Starts the controlled stop (latched; the first cause is kept).
    pub fn brake(&mut self, cause: BrakeCause) {
        if self.mode == DriveMode::Running {
            self.mode = DriveMode::Braking;
        }
        self.cause.get_or_insert(cause);
    }

    /// Whether a command may reach the motors: finite and within `max_command_force` on each axis.
    pub fn command_is_valid(&self, u: [f64; 2]) -> bool {
        command_is_valid(u, self.cfg.max_command_force)
    }

    /// Environment force (3) and the wall's force at (x, v, t).
    fn contact(&self, x: V2, v: V2, t: f64) -> (V2, V2) {
        let wall = match &self.cfg.scenario.wall {
            Some(w) => wall_force(w, x, v, t),
            None => V2::zeros(),
        };
        (environment_force(&self.cfg.env, x, v), wall)
    }

    /// Acceleration at (x, v, t) under `act`, with the viscous friction (the Coulomb friction is
    /// the step's impulse: `time_step`).
    fn acceleration(&self, x: V2, v: V2, t: f64, act: Actuation) -> Option<V2> {
        let terms = self.model.terms(x, v, payload_at(&self.cfg.scenario, t))?;
        let jq: M2 = terms.pose.active_jacobian();
        let qd = jq * v;
        let r = &self.cfg.robot;
        let tau = match act {
            Actuation::Torque(t) => t,
            Actuation::Force(u) => motor_torques(&terms.pose, [u.x, u.y], self.cfg.drive_limit).tau,
            Actuation::Brake => {
                let hold = holding_torque(&terms.pose, terms.gravity);
                brake_torque(qd, r.brake_damping, r.torque_limit, hold)
            }
        };
        let (env, wall) = self.contact(x, v, t);
        let friction = viscous_friction(r, friction_factor_at(&self.cfg.scenario, t), qd);
        let rhs = jq.transpose() * (tau - friction) + env + wall - terms.coriolis - terms.gravity;
        let m_inv = inverse_spd(terms.mass)?;
        Some(m_inv * rhs)
    }

    /// Integrates one period with the Cartesian force command `u` (when running), and returns what the
    /// sensors read at its end. A command that is not valid is never applied: the drive brakes.
    pub fn step(&mut self, u: [f64; 2]) -> PlantSample {
        if self.mode == DriveMode::Running && !self.command_is_valid(u) {
            self.brake(BrakeCause::InvalidCommand);
        }
        let mut u_applied = V2::zeros();
        let mut saturated = [false; 2];
        let act = match self.mode {
            DriveMode::Running => match self.model.geometry.inverse(self.x) {
                Some(p) => {
                    let m = motor_torques(&p, u, self.cfg.drive_limit);
                    (u_applied, saturated) = (m.applied, m.saturated);
                    Some(match self.cfg.robot.drive_hold {
                        robot_config::DriveHold::Torque => (Actuation::Torque(m.tau), m.tau),
                        robot_config::DriveHold::Force => {
                            (Actuation::Force(V2::new(u[0], u[1])), m.tau)
                        }
                    })
                }
                None => {
                    self.brake(BrakeCause::OutOfWorkspace);
                    None
                }
            },
            _ => None,
        };
        let t_end = self.t + self.cfg.period;
        if self.mode != DriveMode::Held {
            let drive = act.map_or(Actuation::Brake, |a| a.0);
            if self.integrate_period(drive).is_none() {
                self.brake(BrakeCause::OutOfWorkspace);
                self.hold();
            }
            if self.mode == DriveMode::Braking && self.joints_still() {
                self.hold();
            }
        }
        // Simulated time advances by exactly one period, held or not.
        self.t = t_end;
        self.tau = match (self.mode, act) {
            (DriveMode::Running, Some((_, t))) => [t[0], t[1]],
            (DriveMode::Held, _) => [0.0, 0.0],
            _ => self.brake_torque(),
        };
        self.saturated = if self.mode == DriveMode::Running {
            saturated
        } else {
            [false; 2]
        };
        self.sample(u_applied)
    }

    /// The period's integration steps under `act` (None: the robot left the workspace; the state is
    /// that of the last step inside).
    fn integrate_period(&mut self, act: Actuation) -> Option<()> {
        let h = self.cfg.period / self.cfg.substeps as f64;
        let robot = Actuated { plant: self, act };
        let mut frame = robot.frame(self.x, self.t)?;
        let (mut x, mut v, mut t) = (self.x, self.v, self.t);
        for _ in 0..self.cfg.substeps {
            let Some(s) = time_step::step(&robot, x, v, t, h, frame) else {
                (self.x, self.v, self.t) = (x, v, t);
                return None;
            };
            (x, v, frame) = s;
            t += h;
        }
        (self.x, self.v, self.t) = (x, v, t);
        Some(())
    }

    fn hold(&mut self) {
        self.mode = DriveMode::Held;
        self.v = V2::zeros();
    }

    fn joint_rates(&self) -> V2 {
        self.model
            .geometry
            .inverse(self.x)
            .map(|p| p.active_jacobian() * self.v)
            .unwrap_or_else(V2::zeros)
    }

    fn joints_still(&self) -> bool {
        let qd = self.joint_rates();
        qd.iter().all(|w| w.abs() < self.cfg.robot.hold_speed)
    }

    fn brake_torque(&self) -> [f64; 2] {
        let r = &self.cfg.robot;
        let payload = payload_at(&self.cfg.scenario, self.t);
        let hold = self
            .model
            .terms(self.x, V2::zeros(), payload)
            .map_or_else(V2::zeros, |t| holding_torque(&t.pose, t.gravity));
        let t = brake_torque(self.joint_rates(), r.brake_damping, r.torque_limit, hold);
        [t[0], t[1]]
    }

    /// What the sensors read now, without advancing time (the first state, at arming). The drive
    /// holds the robot at rest until then, so the force it applies is the holding force.
    pub fn sample_now(&mut self) -> PlantSample {
        let hold = self.holding_force();
        self.sample(hold)
    }

    /// The Cartesian force that holds the robot at rest where it is: G(x) - f_e(x) by (1) with
    /// x' = x'' = 0 (zero in the horizontal plane without contact). What the drive applies while
    /// the robot waits to be armed, and the TDE's u(-L).
    pub fn holding_force(&self) -> V2 {
        let Some(terms) =
            self.model
                .terms(self.x, V2::zeros(), payload_at(&self.cfg.scenario, self.t))
        else {
            return V2::zeros();
        };
        let (env, wall) = self.contact(self.x, V2::zeros(), self.t);
        terms.gravity - env - wall
    }

    fn sample(&mut self, u_applied: V2) -> PlantSample {
        let (env, wall) = self.contact(self.x, self.v, self.t);
        let sensed_wall = match &self.cfg.scenario.wall {
            Some(w) if w.sensed => wall,
            _ => V2::zeros(),
        };
        let mut f_sensor = env + sensed_wall;
        let mut v = self.v;
        if let Some(n) = &mut self.noise {
            n.apply(&mut f_sensor, &mut v);
        }
        PlantSample {
            t: self.t,
            x: self.x,
            v,
            f_sensor,
            f_contact: env + wall,
            tau: self.tau,
            saturated: self.saturated,
            u_applied,
            mode: self.mode,
        }
    }

    /// Total mechanical energy (kinetic + gravity), J.
    pub fn energy(&self) -> f64 {
        let p = payload_at(&self.cfg.scenario, self.t);
        let terms = self
            .model
            .terms(self.x, self.v, p)
            .expect("inside the workspace");
        0.5 * self.v.dot(&(terms.mass * self.v)) + self.model.potential_energy(&terms.pose, p)
    }

    /// The robot as a recorded state left it, for a re-simulation from a recording: simulated time
    /// `t`, position `x`, velocity `v` (a measured one: with sensor noise on, the true velocity is not
    /// recorded), the torques `tau` of the period that ended there, running, and the sensor noise
    /// advanced past the `samples` readings the run had drawn, so that the next reading draws what the
    /// run's did.
    pub fn resume(cfg: &Config, t: f64, x: V2, v: V2, tau: [f64; 2], samples: u64) -> Plant {
        let mut p = Plant::new(cfg, x);
        (p.t, p.v, p.tau) = (t, v, tau);
        if let Some(n) = &mut p.noise {
            let (mut f, mut w) = (V2::zeros(), V2::zeros());
            for _ in 0..samples {
                n.apply(&mut f, &mut w);
            }
        }
        p
    }

    /// Teleports the robot (tests and resets only).
    pub fn set_state(&mut self, x: V2, v: V2) {
        self.x = x;
        self.v = v;
    }
}

/// The plant under one actuation, as an integration step sees it.
struct Actuated<'a> {
    plant: &'a Plant,
    act: Actuation,
}

impl Dynamics for Actuated<'_> {
    fn acceleration(&self, x: V2, v: V2, t: f64) -> Option<V2> {
        self.plant.acceleration(x, v, t, self.act)
    }
    fn frame(&self, x: V2, t: f64) -> Option<Frame> {
        let p = self.plant;
        let terms = p
            .model
            .terms(x, V2::zeros(), payload_at(&p.cfg.scenario, t))?;
        Some(Frame {
            jq: terms.pose.active_jacobian(),
            m_inv: inverse_spd(terms.mass)?,
        })
    }
    fn coulomb_level(&self, t: f64) -> f64 {
        let p = self.plant;
        friction_factor_at(&p.cfg.scenario, t) * p.cfg.robot.coulomb_friction
    }
}

/// The inverse of a symmetric positive definite 2x2 matrix in closed form (None when it is not).
fn inverse_spd(m: M2) -> Option<M2> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    (det > 0.0).then(|| M2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det)
}

#[cfg(test)]
mod tests {
    use super::*;
    fn free_config(gravity: bool) -> Config {
        let mut c = Config::default();
        c.robot.gravity = gravity;
        c.robot.viscous_friction = 0.0;
        c.robot.coulomb_friction = 0.0;
        c.environment.stiffness = [0.0; 2];
        c.environment.damping = [0.0; 2];
        c
    }

    fn energy_drift(gravity: bool) -> f64 {
        let mut p = Plant::new(&free_config(gravity), V2::new(0.075, 0.55));
        p.set_state(V2::new(0.075, 0.55), V2::new(0.15, -0.1));
        let e0 = p.energy();
        let mut worst: f64 = 0.0;
        for _ in 0..400 {
            p.step([0.0, 0.0]);
            if !(p.position() - V2::new(0.075, 0.55)).norm().lt(&0.2) {
                break;
            }
            worst = worst.max((p.energy() - e0).abs());
        }
        worst / e0.abs().max(1e-9)
    }

    #[test]
    fn energy_is_conserved_in_frictionless_free_motion_horizontal() {
        let d = energy_drift(false);
        assert!(d < 1e-8, "relative drift {d}");
    }

    #[test]
    fn energy_is_conserved_in_frictionless_free_motion_vertical() {
        let d = energy_drift(true);
        assert!(d < 1e-8, "relative drift {d}");
    }

    #[test]
    fn friction_only_dissipates() {
        let mut c = free_config(false);
        c.robot.viscous_friction = 0.2;
        c.robot.coulomb_friction = 0.4;
        let mut p = Plant::new(&c, V2::new(0.075, 0.55));
        p.set_state(V2::new(0.075, 0.55), V2::new(0.2, 0.1));
        let mut e = p.energy();
        for _ in 0..300 {
            p.step([0.0, 0.0]);
            let en = p.energy();
            assert!(en <= e + 1e-12, "energy rose {e} -> {en}");
            e = en;
        }
        assert!(e < 0.5 * Plant::new(&c, V2::new(0.075, 0.55)).energy() + 1.0);
    }

    #[test]
    fn invalid_command_is_never_applied_and_brakes_to_held() {
        let c = Config::default();
        let mut p = Plant::new(&c, V2::new(0.075, 0.55));
        p.set_state(V2::new(0.075, 0.55), V2::new(0.1, 0.0));
        let s = p.step([f64::NAN, 0.0]);
        assert_eq!(p.brake_cause(), Some(BrakeCause::InvalidCommand));
        assert!(s.tau.iter().all(|t| t.is_finite()));
        assert_eq!(s.u_applied, V2::zeros());
        for _ in 0..2000 {
            let s = p.step([1.0, 1.0]);
            assert!(s.tau.iter().all(|t| t.abs() <= c.robot.torque_limit));
        }
        assert_eq!(p.mode(), DriveMode::Held);
        assert_eq!(p.velocity(), V2::zeros());
        // Latched: a good command does not release it.
        p.step([0.0, 0.0]);
        assert_eq!(p.mode(), DriveMode::Held);
        let out = p.step([1e6, 0.0]);
        assert_eq!(out.mode, DriveMode::Held);
    }

    #[test]
    fn torque_is_clipped_to_the_motor_limit() {
        let c = Config::default();
        let mut p = Plant::new(&c, V2::new(0.075, 0.55));
        let s = p.step([150.0, -150.0]);
        assert!(
            s.tau
                .iter()
                .all(|t| t.abs() <= c.robot.torque_limit + 1e-12)
        );
        assert!(s.tau.iter().any(|t| t.abs() == c.robot.torque_limit));
    }

    #[test]
    fn wall_pushes_back_and_is_sensed_only_when_configured() {
        for sensed in [true, false] {
            let mut c = Config::default();
            c.scenario.wall = Some(robot_config::Wall {
                at_s: 0.0,
                y: 0.54,
                stiffness: 2e4,
                damping: 0.0,
                sensed,
            });
            let mut p = Plant::new(&c, V2::new(0.075, 0.55));
            let s = p.step([0.0, 0.0]);
            assert!(s.f_contact.y < -150.0);
            assert_eq!(s.f_sensor.y < -150.0, sensed);
        }
    }
}
