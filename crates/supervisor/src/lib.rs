//! The supervisor: the lockstep simulation of the three cores, and (in the binary) the launcher,
//! monitor, safety triggers and latency/jitter report of the real-time multi-process stack.

pub mod checks;
mod children;
pub mod fault_schedule;
pub mod health;
pub mod launcher;
pub mod lockstep;
pub mod metrics;
mod monitor;
pub mod observer;
pub mod phase;
pub mod plots;
mod ports;
pub mod procs;
pub mod report;
mod reporter;
pub mod restart;
pub mod run;
pub mod safety;
pub mod simulate;
pub mod stall;
pub mod summary;
pub mod tde_monitor;
