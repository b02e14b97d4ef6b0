//! The supervisor of the real-time multi-process stack, a folder per job:
//!
//! - [`launch`]: finding and starting the children one after another, the run's private directory and
//!   its process record (and the sweep of dead runs), the start-up watchdog, the restart thread;
//! - [`monitor`]: the 1 kHz monitor, wired from small pure parts (fault schedule, restart budget, stall
//!   tracker, phase machine, telemetry observer; the data triggers are the `triggers` crate's), which
//!   asks the process table what a death, a hang or a silence means, and its messages out (`outbox`);
//! - [`stack`]: the running stack's handles, below the launch and the monitor: the supervisor's ports,
//!   each child's health, its hang limits;
//! - [`report`]: the report's own types, made from the monitor's records by one function
//!   (`report::assemble`), the report thread (status and event lines, stall classification), events,
//!   `.hlog`/`.hgrm`, the safe-stop dump;
//! - [`record`]: `run.mcap`, every message recorded off the monitor;
//! - [`output`]: the report directory's safe writes and their error, below the report and the record;
//! - [`run`]: one run from start to report.
//!
//! The tools, `compare` and `top`, are the `stack-tools` crate's: this real-time binary runs them but
//! links neither them nor their terminal and WebSocket client libraries.

pub mod launch;
pub mod monitor;
pub mod output;
pub mod record;
pub mod report;
pub mod run;
pub mod stack;
