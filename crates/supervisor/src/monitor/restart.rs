//! A process's restart budget, pure: at most `max` restarts within a sliding window (its row's
//! `RestartLimit`); one more is a safe stop. And its back-off: a restart that never came back (it died before its first profile, or
//! could not be started at all: iceoryx2 refusing its node, no descriptor left) waits before the next
//! try, twice as long each time, so a cause that passes gets the time to pass instead of the whole
//! budget going in 60 ms. Allocation-free after construction (the monitor calls both).

/// Restarts granted in the window.
pub struct RestartBudget {
    max: u32,
    window_ns: u64,
    times: Vec<u64>,
}

impl RestartBudget {
    /// The budget of `p`'s row (none when its death is no restart).
    pub fn of_row(cfg: &robot_config::Config, p: robot_config::Process) -> Self {
        match robot_config::processes::spec(p).policy.on_death.restart() {
            Some(r) => RestartBudget::new(
                r.budget.max(&cfg.safety),
                robot_config::units::s_to_ns(r.budget.window_s(&cfg.safety)),
            ),
            None => RestartBudget::new(0, 1),
        }
    }

    pub fn new(max: u32, window_ns: u64) -> Self {
        RestartBudget {
            max,
            window_ns,
            times: Vec::with_capacity(max as usize + 1),
        }
    }

    /// Asks for a restart at `now_ns`: Ok when granted, else Err(restarts that would be in the
    /// window, counting this one).
    pub fn take(&mut self, now_ns: u64) -> Result<(), u32> {
        let w = self.window_ns;
        self.times.retain(|t| now_ns.saturating_sub(*t) < w);
        if self.times.len() as u32 >= self.max {
            return Err(self.times.len() as u32 + 1);
        }
        self.times.push(now_ns);
        Ok(())
    }
}

/// The first wait after a restart that did not come back, ns; each next one doubles, up to
/// [`BACKOFF_MAX_NS`].
pub const BACKOFF_FIRST_NS: u64 = 100_000_000;
/// The longest wait between two restarts, ns.
pub const BACKOFF_MAX_NS: u64 = 2_000_000_000;

/// How long the next restart waits.
#[derive(Clone, Copy, Debug, Default)]
pub struct Backoff {
    /// Restarts in a row that did not come back.
    failed: u32,
}

impl Backoff {
    /// The restart before this one came back (its process ran): the next waits for nothing.
    pub fn came_back(&mut self) {
        self.failed = 0;
    }

    /// A restart did not come back: how long to wait before the next, ns.
    pub fn failed(&mut self) -> u64 {
        self.failed = self.failed.saturating_add(1);
        let doubled = BACKOFF_FIRST_NS.saturating_mul(1u64 << (self.failed - 1).min(20));
        doubled.min(BACKOFF_MAX_NS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn restarts_that_never_come_back_wait_twice_as_long_each_time_up_to_2_s() {
        let mut b = Backoff::default();
        let waits: Vec<u64> = (0..7).map(|_| b.failed() / 1_000_000).collect();
        assert_eq!(waits, [100, 200, 400, 800, 1600, 2000, 2000]);
        b.came_back();
        assert_eq!(b.failed(), BACKOFF_FIRST_NS);
        for _ in 0..100 {
            b.failed();
        }
        assert_eq!(b.failed(), BACKOFF_MAX_NS);
    }

    #[test]
    fn three_restarts_in_10_s_then_the_fourth_is_refused() {
        let mut b = RestartBudget::new(3, 10 * S);
        assert_eq!(b.take(S), Ok(()));
        assert_eq!(b.take(2 * S), Ok(()));
        assert_eq!(b.take(3 * S), Ok(()));
        assert_eq!(b.take(4 * S), Err(4));
    }

    #[test]
    fn old_restarts_leave_the_window() {
        let mut b = RestartBudget::new(3, 10 * S);
        for t in [0, S, 2 * S] {
            b.take(t).unwrap();
        }
        // At 10.5 s the restart at 0 has left the window.
        assert_eq!(b.take(10 * S + S / 2), Ok(()));
        assert_eq!(b.take(10 * S + S / 2 + 1), Err(4));
    }

    #[test]
    fn a_zero_budget_refuses_the_first() {
        let mut b = RestartBudget::new(0, S);
        assert_eq!(b.take(5), Err(1));
    }
}
