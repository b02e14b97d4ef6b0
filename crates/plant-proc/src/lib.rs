//! The simulated robot: the 2-DOF five-bar parallel robot of Table 1, its joint friction, the
//! environment it touches, its drive with torque limits and brake, and disturbance scenarios.
//!
//! Pure: no I/O, no clocks, no threads. [`Plant::step`] integrates exactly one period; one file per
//! equation: the robot model is the `five-bar` crate's (`dynamics` (1), `kinematics`), then
//! `friction`, `environment` (3), `scenarios`, `drive`, `integrator` (RK4), `time_step` (RK4 with the
//! set-valued Coulomb friction), and `driver` (the per-tick decisions of the plant process).

pub mod drive;
pub mod driver;
pub mod environment;
pub mod friction;
pub mod integrator;
pub mod plant;
pub mod scenarios;
pub mod time_step;

pub use five_bar::{DynamicTerms, FiveBar, FiveBarDynamics, M2, Pose, V2, dynamics, kinematics};
pub use plant::{BrakeCause, DriveMode, Plant, PlantSample};
