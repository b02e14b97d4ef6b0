//! The adaptive robust admittance controller with time-delay estimation (TDE) of Sun et al. (2022),
//! as corrected in docs/DESIGN.md section 6.
//!
//! Pure: [`AdmittanceController::step`] maps one plant sample and the newest impedance profile to one
//! command. No I/O, no clock, no allocation after construction.

pub mod admittance;
pub mod control_law;
pub mod robust;

pub use admittance::AdmittanceFilter;
pub use control_law::{AdmittanceController, ControllerInput, ControllerOutput};
pub use robot_config::{DesiredTrajectory, Reference};
pub use robust::RobustTerm;
