//! The missed-command rate over a sliding window of plant ticks: a controller starved on most
//! periods (answering late, but never 20 periods in a row) passes the consecutive-tick deadline, and
//! this catches it. Pure, fixed size: the supervisor's monitor runs it on every state it reads.

/// How many buckets the window is cut into: the rate is judged over the window to 1/`BUCKETS` of it.
const BUCKETS: usize = 20;

/// The share of missed commands among the plant's periods over the newest window.
#[derive(Clone, Debug)]
pub struct CommandRate {
    bucket_ticks: u64,
    /// (plant seq, missed commands) at the start of each of the newest buckets, oldest first.
    marks: [(u64, u64); BUCKETS],
    len: usize,
}

impl CommandRate {
    /// A window of `window_ticks` plant periods (at least `BUCKETS`).
    pub fn new(window_ticks: u64) -> Self {
        CommandRate {
            bucket_ticks: (window_ticks / BUCKETS as u64).max(1),
            marks: [(0, 0); BUCKETS],
            len: 0,
        }
    }

    /// Takes the plant's counters of one state (its tick count `seq` and its running total of missed
    /// commands, both from the state itself, so a state the reader skipped loses nothing). Returns the
    /// missed share of the newest full window, once a full window has passed.
    pub fn push(&mut self, seq: u64, missed: u64) -> Option<f64> {
        let newest = self.len.checked_sub(1).map(|i| self.marks[i]);
        match newest {
            // A plant that started again (a new seq count) starts a new window.
            Some((s, m)) if seq < s || missed < m => {
                self.len = 0;
                return self.push(seq, missed);
            }
            Some((s, _)) if seq - s < self.bucket_ticks => {}
            _ => {
                if self.len == BUCKETS {
                    self.marks.rotate_left(1);
                    self.len -= 1;
                }
                self.marks[self.len] = (seq, missed);
                self.len += 1;
            }
        }
        let (s0, m0) = self.marks[0];
        let span = seq - s0;
        (self.len == BUCKETS && span >= self.bucket_ticks * (BUCKETS as u64 - 1))
            .then(|| (missed - m0) as f64 / span.max(1) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `ticks` periods, one state a period, missing `miss_of(k)` at tick k.
    fn feed(
        r: &mut CommandRate,
        from: u64,
        ticks: u64,
        missed: &mut u64,
        miss: impl Fn(u64) -> bool,
    ) -> Option<f64> {
        let mut last = None;
        for k in from..from + ticks {
            *missed += u64::from(miss(k));
            last = r.push(k + 1, *missed);
        }
        last
    }

    #[test]
    fn a_full_window_is_judged_and_its_rate_is_the_share_missed() {
        let mut r = CommandRate::new(1000);
        let mut missed = 0;
        // Nothing is judged before a window has passed.
        assert_eq!(feed(&mut r, 0, 900, &mut missed, |_| true), None);
        let mut r = CommandRate::new(1000);
        let mut missed = 0;
        let rate = feed(&mut r, 0, 3000, &mut missed, |k| k % 2 == 0).unwrap();
        assert!((rate - 0.5).abs() < 0.01, "{rate}");
        // One period in 20 missed, steadily.
        let rate = feed(&mut r, 3000, 3000, &mut missed, |k| k % 20 == 0).unwrap();
        assert!((rate - 0.05).abs() < 0.005, "{rate}");
        // Nothing missed for a window: the rate falls to zero, the old misses are forgotten.
        let rate = feed(&mut r, 6000, 1100, &mut missed, |_| false).unwrap();
        assert_eq!(rate, 0.0);
    }

    #[test]
    fn skipped_states_lose_nothing_and_a_restarted_count_starts_a_new_window() {
        let mut r = CommandRate::new(1000);
        // One state every 7 ticks, 3 of each 7 periods missed.
        let mut rate = None;
        for k in 1..=500u64 {
            rate = r.push(7 * k, 3 * k).or(rate);
        }
        assert!((rate.unwrap() - 3.0 / 7.0).abs() < 0.01);
        // The counters start again from zero: no rate until a new window has passed.
        assert_eq!(r.push(1, 0), None);
        let mut missed = 0;
        assert!(feed(&mut r, 1, 800, &mut missed, |_| false).is_none());
        assert_eq!(feed(&mut r, 801, 400, &mut missed, |_| false), Some(0.0));
    }

    #[test]
    fn one_long_stall_is_judged_over_the_whole_window() {
        // 300 catch-up misses in one burst within an otherwise clean second: 0.3 of one window.
        let mut r = CommandRate::new(1000);
        let mut missed = 0;
        feed(&mut r, 0, 2000, &mut missed, |_| false);
        let rate = feed(&mut r, 2000, 1000, &mut missed, |k| {
            (2100..2400).contains(&k)
        })
        .unwrap();
        assert!((rate - 0.3).abs() < 0.03, "{rate}");
    }
}
