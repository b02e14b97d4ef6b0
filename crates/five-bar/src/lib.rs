//! The robot model of Table 1, pure: the 2-DOF five-bar parallel robot's kinematics and dynamics
//! (equation 1), and the checks of a configuration that need the model (`stability`: the range of
//! M_bar the sampled TDE loop holds). The plant integrates it; the lockstep and the supervisor's
//! start-up warnings use it without a process around it.

pub mod dynamics;
pub mod kinematics;
pub mod stability;

pub use dynamics::{DynamicTerms, FiveBarDynamics};
pub use kinematics::{FiveBar, Pose};

/// 2-vectors and 2x2 matrices of the Cartesian coordinate x of A0.
pub type V2 = nalgebra::Vector2<f64>;
pub type M2 = nalgebra::Matrix2<f64>;
