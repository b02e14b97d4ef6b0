//! The run's CPU shield (`realtime.shield`, `rt::shield`): raised before the first child starts,
//! over the CPUs of the loops that share the control CPU, and held to the run's end; its keeper
//! (`supervisor shield --keep`, `rt::shield::keeper`) started first, so that a supervisor that dies
//! cannot leave it up.

use robot_config::Config;
use rt::shield::{Shield, ShieldReport};

/// Shields the control CPU for a real-time run that asks for it: the guard (None: no shield), and
/// what the report says of it. A refusal (no root, no cpuset hierarchy, another run's shield) is
/// said once, as for SCHED_FIFO, and the run goes on unshielded.
pub fn raise(cfg: &Config, realtime: bool, run: &str) -> (Option<Shield>, ShieldReport) {
    if !realtime {
        return (None, ShieldReport::off("not a real-time run"));
    }
    if !cfg.realtime.shield {
        return (
            None,
            ShieldReport::off("turned off: realtime.shield = false or --no-shield"),
        );
    }
    let cpus = cfg.realtime.control_cpus();
    if cpus.is_empty() {
        return (
            None,
            ShieldReport::off("the control loops are not pinned to a CPU"),
        );
    }
    if rt::sys::euid() == 0
        && let Err(e) = rt::shield::keeper::spawn(std::path::Path::new("/proc/self/exe"))
    {
        rt::warn!(
            "supervisor: warning: the CPU shield's keeper did not start ({e}): a supervisor killed \
             now leaves the shield up until `supervisor shield --restore` or the next run"
        );
    }
    match rt::shield::raise(&cpus, run) {
        Ok(s) => {
            let report = s.report.clone();
            (Some(s), report)
        }
        Err(why) => {
            rt::warn!(
                "supervisor: warning: the control CPU is not shielded ({why}); other tasks and IRQs \
                 may run there"
            );
            (None, ShieldReport::off(why))
        }
    }
}
