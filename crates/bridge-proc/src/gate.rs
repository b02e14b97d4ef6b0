//! Decimation, pure: at most one message per period of the configured rate, judged on the
//! message's own CLOCK_MONOTONIC stamp (so the bridge's own lateness changes nothing of which pass).

/// One stream's gate.
#[derive(Clone, Copy, Debug)]
pub struct Gate {
    period_ns: u64,
    /// The stamp from which the next message passes.
    next_ns: u64,
}

impl Gate {
    /// A gate of `rate_hz` (> 0; the config is validated: at most 1000 Hz).
    pub fn new(rate_hz: f64) -> Gate {
        Gate {
            period_ns: (1e9 / rate_hz).max(1.0) as u64,
            next_ns: 0,
        }
    }

    /// Whether the message stamped `stamp_ns` passes: the first at or after each period's start,
    /// on the grid of the period (a burst after a stall passes one, not all).
    pub fn pass(&mut self, stamp_ns: u64) -> bool {
        if stamp_ns < self.next_ns {
            return false;
        }
        self.next_ns = (stamp_ns / self.period_ns + 1) * self.period_ns;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_1_khz_stream_at_50_hz_passes_one_in_20() {
        let mut g = Gate::new(50.0);
        let passed = (0..1000u64).filter(|i| g.pass(i * 1_000_000)).count();
        assert_eq!(passed, 50);
    }

    #[test]
    fn a_burst_after_a_stall_passes_one() {
        let mut g = Gate::new(50.0);
        assert!(g.pass(0));
        // 100 ms of stamps arrive at once after a stall: the first passes, then the grid resumes.
        let burst = (1..=100u64).filter(|i| g.pass(i * 1_000_000)).count();
        assert_eq!(burst, 5);
    }

    #[test]
    fn a_slower_stream_passes_whole() {
        let mut g = Gate::new(50.0);
        assert!((0..10u64).all(|i| g.pass(i * 100_000_000)));
    }
}
