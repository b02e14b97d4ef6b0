//! The supervisor of the real-time multi-process stack: launcher, 1 kHz monitor (wired from small pure
//! parts: fault schedule, child health, restart budget, stall tracker, phase machine, telemetry
//! observer and data triggers), and the latency/jitter report.

mod children;
pub mod compare;
pub mod dump;
mod events;
pub mod exits;
pub mod fault_schedule;
pub mod health;
pub mod hlog;
pub mod launcher;
pub mod metadata;
pub mod metrics;
mod monitor;
pub mod observer;
pub mod phase;
pub mod plot;
mod ports;
pub mod recorder;
pub mod report;
pub mod report_dir;
mod reporter;
pub mod restart;
pub mod run;
mod run_dir;
pub mod safety;
pub mod stall;
mod watchdog;
