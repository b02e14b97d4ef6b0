//! Silence: executed ticks of the judging loop without news from the judged one, against a limit. The
//! one unit and the one comparison of every liveness judgment of the stack: a child's of its
//! supervisor's heartbeat (`rt::child::SupervisorLink`, and the plant's brake in `PlantDriver`), the
//! monitor's of each child's heartbeat and output (`supervisor::stack::health`). Counting executed
//! ticks, never wall-clock time, makes a stall of the judge's CPU count as one tick.

use crate::units::ms_to_ticks;

/// Executed ticks since something was last heard, against a limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Silence {
    pub ticks: u64,
    pub limit: u64,
}

impl Silence {
    pub const fn new(limit: u64) -> Self {
        Silence { ticks: 0, limit }
    }
    /// A limit of `ms` for a judge of period `period_ns`, in its ticks (rounded up).
    pub fn of_ms(ms: u32, period_ns: u64) -> Self {
        Silence::new(ms_to_ticks(ms, period_ns))
    }
    /// Never over: a judge that does not judge (the lockstep, which has no supervisor).
    pub const fn never() -> Self {
        Silence::new(u64::MAX)
    }
    /// `n` executed ticks without news.
    pub fn pass(&mut self, n: u64) {
        self.ticks = self.ticks.saturating_add(n);
    }
    /// News: the count starts again, against `limit` from now on.
    pub fn heard(&mut self, limit: u64) {
        self.ticks = 0;
        self.limit = limit;
    }
    /// The limit is reached.
    pub fn is_over(&self) -> bool {
        self.ticks >= self.limit
    }
    /// The silence `back` ticks ago (for a wake-up that executes several ticks: the earlier ones).
    pub fn before(&self, back: u64) -> Silence {
        Silence {
            ticks: self.ticks.saturating_sub(back),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_at_exactly_the_limit_and_heard_starts_again() {
        let mut s = Silence::of_ms(75, 1_000_000);
        assert_eq!(s.limit, 75);
        s.pass(74);
        assert!(!s.is_over());
        s.pass(1);
        assert!(s.is_over());
        assert!(!s.before(1).is_over());
        s.heard(10);
        assert_eq!((s.ticks, s.limit, s.is_over()), (0, 10, false));
        assert!(!Silence::never().is_over());
    }
}
