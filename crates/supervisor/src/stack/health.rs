//! Child health and hang detection, pure: a child is hung after K of the supervisor's own executed
//! monitor ticks without its heartbeat (for the plant: without its heartbeat or without a new state),
//! K of its own (75 ms for the plant and the controller, which share the monitor's CPU; 1 s for the
//! estimator, which does not). Counting ticks, never wall-clock time, makes a stall of the whole
//! machine, or of the monitor's CPU (the monitor late too), trip nothing, while one stopped child
//! trips after the same K ticks.

use ipc_types::{ChildState, Heartbeat};
pub use robot_config::silence::Silence;

/// What the supervisor knows of one child's liveness.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChildHealth {
    /// The newest heartbeat.
    pub last: Option<Heartbeat>,
    /// Ticks since the newest heartbeat.
    pub heartbeat: Silence,
    /// Ticks since the newest output (the plant's states; unused for the others).
    pub output: Silence,
    /// Whether the child is watched at all (not between its death and its restart).
    pub watched: bool,
    /// Its limits.
    pub limits: HangLimits,
}

/// Hang limits in monitor ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HangLimits {
    /// Allowance before the first heartbeat of a (re)started child.
    pub startup_ticks: u64,
    /// K: ticks without a heartbeat (or plant state) before a running child is hung.
    pub hung_ticks: u64,
}

impl ChildHealth {
    /// A child just (re)started: it has the start-up allowance for its first heartbeat and output.
    pub fn started(limits: HangLimits) -> Self {
        ChildHealth {
            last: None,
            heartbeat: Silence::new(limits.startup_ticks),
            output: Silence::new(limits.startup_ticks),
            watched: true,
            limits,
        }
    }
    pub fn on_heartbeat(&mut self, h: Heartbeat) {
        self.last = Some(h);
        self.heartbeat.heard(self.limits.hung_ticks);
    }
    pub fn on_output(&mut self) {
        self.output.heard(self.limits.hung_ticks);
    }
    /// One executed monitor tick.
    pub fn tick(&mut self) {
        self.heartbeat.pass(1);
        self.output.pass(1);
    }
    /// Re-arms both counts at arming, when the loops begin: a child heard from in stand-by (every
    /// child the start-up waited for) has its hang limit from now, for it was alive a moment ago and
    /// its loop's first heartbeat comes within a period; only a child never heard keeps the
    /// start-up allowance. (A child stopped between its last stand-by heartbeat and the arming is
    /// named within its hang limit, not the 5 s start-up allowance.)
    pub fn rearm(&mut self) {
        let limit = if self.last.is_some() {
            self.limits.hung_ticks
        } else {
            self.limits.startup_ticks
        };
        self.heartbeat = Silence::new(limit);
        self.output = Silence::new(limit);
    }
    /// Whether the child said it is ready.
    pub fn is_ready(&self) -> bool {
        self.last
            .is_some_and(|h| h.state == ChildState::Ready.wire())
    }
    /// The silence that makes the child hung, if any: (ticks silent, the limit). `watch_output` for
    /// the plant, whose states are its output.
    pub fn hung(&self, watch_output: bool) -> Option<Silence> {
        if !self.watched {
            return None;
        }
        if self.heartbeat.is_over() {
            return Some(self.heartbeat);
        }
        (watch_output && self.output.is_over()).then_some(self.output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Process;

    const L: HangLimits = HangLimits {
        startup_ticks: 5000,
        hung_ticks: 75,
    };

    #[test]
    fn hung_after_exactly_k_ticks_without_a_heartbeat() {
        let mut h = ChildHealth::started(L);
        h.on_heartbeat(Heartbeat::new(Process::Controller));
        for _ in 0..74 {
            h.tick();
            assert_eq!(h.hung(false), None);
        }
        h.tick();
        assert_eq!(
            h.hung(false),
            Some(Silence {
                ticks: 75,
                limit: 75
            })
        );
        // A heartbeat clears it.
        h.on_heartbeat(Heartbeat::new(Process::Controller));
        assert_eq!(h.hung(false), None);
    }

    #[test]
    fn a_stall_of_the_whole_machine_is_one_tick() {
        // The monitor itself did not run for 100 ms: it executes one tick when it wakes, so a child
        // that heartbeats on its first iteration after the stall is never hung.
        let mut h = ChildHealth::started(L);
        h.on_heartbeat(Heartbeat::new(Process::Plant));
        h.on_output();
        for _ in 0..60 {
            h.tick();
        }
        h.tick(); // the one tick of the wake-up 100 ms late
        assert_eq!(h.hung(true), None);
        h.on_heartbeat(Heartbeat::new(Process::Plant));
        h.on_output();
        assert_eq!(h.hung(true), None);
    }

    #[test]
    fn the_plant_is_hung_when_its_states_stop_even_if_it_heartbeats() {
        let mut h = ChildHealth::started(L);
        h.on_output();
        for _ in 0..75 {
            h.on_heartbeat(Heartbeat::new(Process::Plant));
            h.tick();
        }
        assert_eq!(h.hung(false), None);
        assert_eq!(h.hung(true).map(|s| s.ticks), Some(75));
    }

    #[test]
    fn at_arming_a_child_heard_in_stand_by_has_its_hang_limit_and_one_never_heard_the_allowance() {
        let mut heard = ChildHealth::started(L);
        heard.on_heartbeat(Heartbeat::new(Process::Estimator));
        let mut never = ChildHealth::started(L);
        for h in [&mut heard, &mut never] {
            for _ in 0..40 {
                h.tick();
            }
            h.rearm();
            for _ in 0..74 {
                h.tick();
            }
            assert_eq!(h.hung(false), None);
            h.tick();
        }
        assert_eq!(heard.hung(true).map(|s| (s.ticks, s.limit)), Some((75, 75)));
        assert_eq!(never.hung(true), None);
    }

    #[test]
    fn a_started_child_has_the_startup_allowance_and_unwatched_is_never_hung() {
        let mut h = ChildHealth::started(L);
        for _ in 0..4999 {
            h.tick();
        }
        assert_eq!(h.hung(true), None);
        h.tick();
        assert!(h.hung(false).is_some());
        h.watched = false;
        assert_eq!(h.hung(true), None);
        assert!(!h.is_ready());
    }
}
