//! The lockstep simulation: the same plant driver, controller and estimator types as the processes,
//! wired in one process in lockstep (deterministic, faster than real time), with the figures of merit
//! of the closed loop and the paper's Figures 3-8.

pub mod error;
pub mod lockstep;
pub mod plots;
pub mod results;
pub mod results_cmd;
pub mod simulate;
pub mod summary;
