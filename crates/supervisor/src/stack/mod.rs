//! The running stack's handles, below everything that starts, watches or reports it: the supervisor's
//! ports ([`ports`]), each child's health as its heartbeats say ([`health`]) and the hang limits the
//! process table gives it ([`hang_limits`]).

pub mod health;
pub(crate) mod ports;

use ipc_types::MONITOR_PERIOD_NS;
use robot_config::processes::spec;
use robot_config::units::ms_to_ticks;
use robot_config::{Config, Process};

use health::HangLimits;

/// The hang limits of process `p` under a config, in monitor ticks: its own (the process table's
/// `hang_limit`: the estimator's is longer than any stall of one CPU; the loops that share the
/// monitor's CPU have 75 ms).
pub(crate) fn hang_limits(cfg: &Config, p: Process) -> HangLimits {
    let hung_ms = spec(p).hang_limit.ms(&cfg.safety);
    HangLimits {
        startup_ticks: ms_to_ticks(cfg.safety.startup_timeout_ms, MONITOR_PERIOD_NS),
        hung_ticks: ms_to_ticks(hung_ms, MONITOR_PERIOD_NS),
    }
}
