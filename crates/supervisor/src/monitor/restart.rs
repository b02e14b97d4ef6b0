//! The estimator's restart budget, pure: at most `max` restarts within a sliding window; one more is a
//! safe stop. Allocation-free after construction (the monitor calls it).

/// Restarts granted in the window.
pub struct RestartBudget {
    max: u32,
    window_ns: u64,
    times: Vec<u64>,
}

impl RestartBudget {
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

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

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
