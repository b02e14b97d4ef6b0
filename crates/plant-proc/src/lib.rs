//! The simulated robot: the 2-DOF five-bar parallel robot of Table 1, its joint friction, the
//! environment it touches, its drive with torque limits and brake, and disturbance scenarios.
//!
//! Pure: no I/O, no clocks, no threads. [`Plant::step`] integrates exactly one period; one file per
//! equation: `dynamics` (1), `kinematics`, `friction`, `environment` (3), `scenarios`, `drive`,
//! `integrator` (RK4), `time_step` (RK4 with the set-valued Coulomb friction), and `driver` (the per-tick decisions of the plant process).

pub mod checks;
pub mod drive;
pub mod driver;
pub mod dynamics;
pub mod environment;
pub mod friction;
pub mod integrator;
pub mod kinematics;
pub mod plant;
pub mod scenarios;
pub mod time_step;

pub use dynamics::{DynamicTerms, FiveBarDynamics};
pub use kinematics::{FiveBar, Pose};
pub use plant::{BrakeCause, DriveMode, Plant, PlantSample};

/// 2-vectors and 2x2 matrices of the Cartesian coordinate x of A0.
pub type V2 = nalgebra::Vector2<f64>;
pub type M2 = nalgebra::Matrix2<f64>;
