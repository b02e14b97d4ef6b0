//! Values that are valid but disarm a check or strain it: said at start, each naming its field and
//! the reason; the run still starts (a user may mean it, as the `paper` preset means its limit cycle).

use crate::Config;

/// The longest stall of one CPU the stack is rehearsed to pass through without a restart, ms: the
/// VMs it runs on take one vCPU for 100-160 ms, and `stack-bench steal` takes up to 300 ms.
pub const ONE_CPU_STALL_MS: u32 = 300;

/// A command timeout above this leaves a robot on a stale command far longer than drives allow
/// (libfranka stops after 20 lost packets, 20 ms), ms.
pub const LONG_COMMAND_TIMEOUT_MS: u32 = 100;

/// A supervisor heartbeat timeout above this lets the plant run on, unwatched, for longer than the
/// stack's other judgments take to act, ms.
pub const LONG_HEARTBEAT_TIMEOUT_MS: u32 = 500;

impl Config {
    /// Every value of this config that disarms a check, or strains one, in a run of `duration_s`:
    /// one sentence each, naming the field, its value and why.
    pub fn strain_warnings(&self, duration_s: f64) -> Vec<String> {
        let s = &self.safety;
        let mut w = Vec::new();
        if s.missed_rate_limit >= 1.0 {
            w.push(format!(
                "safety.missed_rate_limit = {}: the share of periods run on a stale command is at \
                 most 1, so CommandRateLow can never trip (disarmed): a starved controller that \
                 never misses {} ms in a row goes unstopped",
                s.missed_rate_limit, s.command_timeout_ms
            ));
        }
        if s.missed_rate_warning >= 1.0 {
            w.push(format!(
                "safety.missed_rate_warning = {}: the missed-command rate can never exceed it, so \
                 its warning is disarmed",
                s.missed_rate_warning
            ));
        }
        if s.estimator_hang_timeout_ms <= ONE_CPU_STALL_MS {
            w.push(format!(
                "safety.estimator_hang_timeout_ms = {} ms is not above one stall of one CPU (up to \
                 {ONE_CPU_STALL_MS} ms on these machines, 100-160 ms from their hypervisor): a \
                 healthy estimator may be killed as hung and restarted, and 4 such stalls in {} s \
                 are a safe stop",
                s.estimator_hang_timeout_ms, s.estimator_restart_window_s
            ));
        }
        if s.command_timeout_ms > LONG_COMMAND_TIMEOUT_MS {
            w.push(format!(
                "safety.command_timeout_ms = {} ms: a stopped controller leaves the robot on its \
                 last command that long before the plant brakes (drives allow tens of ms: \
                 libfranka stops after 20 lost packets)",
                s.command_timeout_ms
            ));
        }
        if s.heartbeat_timeout_ms > LONG_HEARTBEAT_TIMEOUT_MS {
            w.push(format!(
                "safety.heartbeat_timeout_ms = {} ms: the plant runs on that long after its \
                 supervisor stopped watching it",
                s.heartbeat_timeout_ms
            ));
        }
        if s.tde_arm_delay_s >= duration_s {
            w.push(format!(
                "safety.tde_arm_delay_s = {} s is not shorter than the run ({duration_s} s): the \
                 TDE-error trigger never arms (disarmed)",
                s.tde_arm_delay_s
            ));
        }
        if s.real_time_stop <= 0.0 {
            w.push(format!(
                "safety.real_time_stop = {}: a real-time factor is never below it, so \
                 RealTimeFactorLow can never trip (disarmed): a plant or a monitor slowed to a \
                 crawl goes unstopped",
                s.real_time_stop
            ));
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use crate::{Config, Preset};

    #[test]
    fn the_presets_strain_nothing() {
        for p in [
            Preset::Default,
            Preset::Paper,
            Preset::Paper10k,
            Preset::Vertical,
        ] {
            assert_eq!(
                Config::preset(p).strain_warnings(40.0),
                Vec::<String>::new()
            );
        }
    }

    /// A change to a config, and the words its warning must hold.
    type Case = (fn(&mut Config), &'static str);

    #[test]
    fn each_disarming_or_straining_value_is_named() {
        let cases: [Case; 6] = [
            (
                |c| c.safety.missed_rate_limit = 1.0,
                "safety.missed_rate_limit",
            ),
            (
                |c| c.safety.estimator_hang_timeout_ms = 74,
                "safety.estimator_hang_timeout_ms = 74",
            ),
            (
                |c| c.safety.command_timeout_ms = 1000,
                "safety.command_timeout_ms = 1000",
            ),
            (
                |c| c.safety.heartbeat_timeout_ms = 5000,
                "safety.heartbeat_timeout_ms",
            ),
            (|c| c.safety.tde_arm_delay_s = 50.0, "never arms"),
            (|c| c.safety.real_time_stop = 0.0, "RealTimeFactorLow"),
        ];
        for (change, named) in cases {
            let mut c = Config::default();
            change(&mut c);
            let w = c.strain_warnings(40.0);
            assert_eq!(w.len(), 1, "{named}: {w:?}");
            assert!(w[0].contains(named), "{named}: {w:?}");
        }
    }
}
