//! Period and overrun arithmetic of a loop on absolute deadlines, as free functions over a small
//! state struct (the ros2_control way): no clock inside, so it is tested without sleeping.

/// What one wake-up was, relative to the schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wake {
    /// The tick this wake-up serves (its absolute deadline), ns.
    pub tick_ns: u64,
    /// Wake-up minus that tick, ns (the cyclictest figure).
    pub latency_ns: u64,
    /// Periods that passed since the previous wake-up's tick: 1 when on time, more when late by more
    /// than a period (the missed ticks are to be caught up, not skipped in simulated time).
    pub ticks: u64,
}

/// A periodic schedule on absolute deadlines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    pub period_ns: u64,
    /// The next deadline to sleep until, ns.
    pub next_tick_ns: u64,
    /// Wake-ups so far, and those that came more than one period late.
    pub wakes: u64,
    pub overruns: u64,
}

impl Schedule {
    /// First deadline at `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        Schedule {
            period_ns,
            next_tick_ns: start_ns,
            wakes: 0,
            overruns: 0,
        }
    }

    /// Accounts a wake-up at `now_ns` for the deadline `next_tick_ns`, and moves the deadline on to the
    /// first tick after `now_ns` (never in the past, so a stall does not cause a burst of wake-ups).
    pub fn on_wake(&mut self, now_ns: u64) -> Wake {
        let tick = self.next_tick_ns;
        let late = now_ns.saturating_sub(tick);
        let behind = late / self.period_ns;
        self.wakes += 1;
        if behind > 0 {
            self.overruns += 1;
        }
        // The served tick is the newest one that is due; `ticks` counts the periods it advances.
        let served = tick + behind * self.period_ns;
        self.next_tick_ns = served + self.period_ns;
        Wake {
            tick_ns: served,
            latency_ns: now_ns.saturating_sub(served),
            ticks: 1 + behind,
        }
    }
}

/// The periodic loop of the plant and the estimator, written once: sleeps until each absolute
/// CLOCK_MONOTONIC deadline, accounts the wake-up, runs `body` until it breaks. The allocation counter
/// is armed for the whole loop.
pub fn run_periodic(
    period_ns: u64,
    start_ns: u64,
    mut body: impl FnMut(Wake, &Schedule) -> std::ops::ControlFlow<()>,
) -> Schedule {
    let mut s = Schedule::new(period_ns, start_ns);
    crate::alloc_count::arm_this_thread();
    loop {
        crate::clock::sleep_until_ns(s.next_tick_ns);
        let w = s.on_wake(crate::clock::monotonic_ns());
        if body(w, &s).is_break() {
            break;
        }
    }
    crate::alloc_count::disarm_this_thread();
    s
}

/// [`run_periodic`] that also wakes at once when one of `fds` becomes readable (pidfds of children:
/// readable when the child exits). `body` gets `Some(wake)` on a periodic tick and `None` on such an
/// early wake, with the current time; the schedule's deadlines stay absolute either way. Negative fds
/// are ignored.
pub fn run_periodic_watching<const N: usize>(
    period_ns: u64,
    start_ns: u64,
    fds: &[std::cell::Cell<i32>; N],
    mut body: impl FnMut(Option<Wake>, u64, &Schedule) -> std::ops::ControlFlow<()>,
) -> Schedule {
    let mut s = Schedule::new(period_ns, start_ns);
    crate::alloc_count::arm_this_thread();
    loop {
        let now = crate::clock::monotonic_ns();
        let early = now < s.next_tick_ns && wait_readable(fds, s.next_tick_ns - now);
        let now = crate::clock::monotonic_ns();
        let flow = if early || now < s.next_tick_ns {
            body(None, now, &s)
        } else {
            let w = s.on_wake(now);
            body(Some(w), now, &s)
        };
        if flow.is_break() {
            break;
        }
    }
    crate::alloc_count::disarm_this_thread();
    s
}

/// ppoll on `fds` for at most `timeout_ns`; true when one is readable.
fn wait_readable<const N: usize>(fds: &[std::cell::Cell<i32>; N], timeout_ns: u64) -> bool {
    let mut p: [libc::pollfd; N] = std::array::from_fn(|i| libc::pollfd {
        fd: fds[i].get(),
        events: libc::POLLIN,
        revents: 0,
    });
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: the pollfd array and timespec are ours and live across the call.
    let n = unsafe { libc::ppoll(p.as_mut_ptr(), N as libc::nfds_t, &ts, std::ptr::null()) };
    n > 0 && p.iter().any(|x| x.revents != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_wakes_advance_one_period() {
        let mut s = Schedule::new(1_000_000, 10_000_000);
        let w = s.on_wake(10_020_000);
        assert_eq!(
            w,
            Wake {
                tick_ns: 10_000_000,
                latency_ns: 20_000,
                ticks: 1
            }
        );
        assert_eq!(s.next_tick_ns, 11_000_000);
        let w = s.on_wake(11_999_999);
        assert_eq!(w.ticks, 1);
        assert_eq!(w.latency_ns, 999_999);
        assert_eq!(s.overruns, 0);
    }

    #[test]
    fn a_stall_counts_one_overrun_and_catches_up_the_missed_ticks() {
        let mut s = Schedule::new(1_000_000, 0);
        s.on_wake(5_000);
        let w = s.on_wake(4_300_000);
        // deadline was 1 ms; woke at 4.3 ms: ticks 1, 2, 3, 4 are due, 4 is served.
        assert_eq!(w.ticks, 4);
        assert_eq!(w.tick_ns, 4_000_000);
        assert_eq!(w.latency_ns, 300_000);
        assert_eq!(s.overruns, 1);
        assert_eq!(s.next_tick_ns, 5_000_000);
    }

    #[test]
    fn an_early_wake_is_not_negative() {
        let mut s = Schedule::new(1_000_000, 2_000_000);
        let w = s.on_wake(1_999_000);
        assert_eq!(w.latency_ns, 0);
        assert_eq!(w.ticks, 1);
    }
}
