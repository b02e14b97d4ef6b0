//! Period and overrun arithmetic of a loop on absolute deadlines, as free functions over a small
//! state struct (the ros2_control way): no clock inside, so it is tested without sleeping.

/// What one wake-up was, relative to the schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wake {
    /// The deadline the loop slept for, ns.
    pub deadline_ns: u64,
    /// Wake-up minus that deadline, however late, ns (cyclictest's definition).
    pub latency_ns: u64,
    /// Whole periods the wake-up came late: 0 when on time. What a loop does with them is its
    /// overrun policy (`OverrunPolicy::ticks`).
    pub missed_periods: u64,
}

impl Wake {
    /// The wake-up instant, ns.
    pub fn wake_ns(&self) -> u64 {
        self.deadline_ns + self.latency_ns
    }
    /// This wake-up's stall, if it was one, for a loop of period `period_ns`.
    pub fn stall(&self, period_ns: u64) -> Option<Stall> {
        Stall::of(self.deadline_ns, self.wake_ns(), period_ns)
    }
}

/// A stall is at least this late, ns, whatever the period: a pause of the machine or of a process
/// (10-50 ms on these VMs), not the latency of a fast loop (a 10 kHz plant woken 200 us late is not
/// stalled). Equal to two periods at 1 kHz.
pub const STALL_MIN_NS: u64 = 2_000_000;

/// A stall: a wake-up two periods or more late, and at least [`STALL_MIN_NS`] (the machine, or this
/// process, did not run).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stall {
    /// The deadline that was slept for, and the wake-up that came instead, ns.
    pub deadline_ns: u64,
    pub wake_ns: u64,
}

impl Stall {
    /// The stall of a loop of period `period_ns` that slept for `deadline_ns` and woke at `wake_ns`,
    /// if it was one: two periods or more late, and at least [`STALL_MIN_NS`]. The one definition of
    /// a stall.
    pub fn of(deadline_ns: u64, wake_ns: u64, period_ns: u64) -> Option<Stall> {
        let late = wake_ns.saturating_sub(deadline_ns);
        (late >= (2 * period_ns).max(STALL_MIN_NS)).then_some(Stall {
            deadline_ns,
            wake_ns,
        })
    }

    pub fn length_ns(&self) -> u64 {
        self.wake_ns - self.deadline_ns
    }
}

/// A periodic schedule on absolute deadlines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    pub period_ns: u64,
    /// The next deadline to sleep until, ns.
    pub next_tick_ns: u64,
    /// Wake-ups so far, those that came more than one period late, and the stalls among them.
    pub wakes: u64,
    pub overruns: u64,
    pub stalls: u64,
    /// The newest stall, if any.
    pub last_stall: Option<Stall>,
}

impl Schedule {
    /// First deadline at `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        Schedule {
            period_ns,
            next_tick_ns: start_ns,
            wakes: 0,
            overruns: 0,
            stalls: 0,
            last_stall: None,
        }
    }

    /// Accounts a wake-up at `now_ns` for the deadline `next_tick_ns`, and moves the deadline on to the
    /// first tick of the grid after `now_ns` (never in the past, so a stall does not cause a burst of
    /// wake-ups; the grid keeps its phase).
    pub fn on_wake(&mut self, now_ns: u64) -> Wake {
        let deadline = self.next_tick_ns;
        let late = now_ns.saturating_sub(deadline);
        let missed = late / self.period_ns;
        self.wakes += 1;
        if missed > 0 {
            self.overruns += 1;
        }
        if let Some(stall) = Stall::of(deadline, now_ns, self.period_ns) {
            self.stalls += 1;
            self.last_stall = Some(stall);
        }
        self.next_tick_ns = deadline + (missed + 1) * self.period_ns;
        Wake {
            deadline_ns: deadline,
            latency_ns: late,
            missed_periods: missed,
        }
    }
}

/// The first deadline of a loop of period `period_ns` on the run's grid: the earliest
/// `armed_ns + phase_ns + n * period_ns` (n >= 0) after `now_ns`. Every loop's grid starts at the
/// arming instant, so its phase after the plant's tick is what the configuration says, whenever the
/// loop itself started. Without an arming instant (0), one period from now.
pub fn first_deadline(armed_ns: u64, period_ns: u64, phase_ns: u64, now_ns: u64) -> u64 {
    if armed_ns == 0 || period_ns == 0 {
        return now_ns + period_ns;
    }
    let origin = armed_ns + phase_ns;
    if now_ns < origin {
        return origin;
    }
    origin + ((now_ns - origin) / period_ns + 1) * period_ns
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

/// One pass of [`run_periodic_watching`]'s loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Watched {
    /// The periodic tick, when its deadline has passed (even if an fd woke the loop too: a wake-up
    /// after a stall is a tick, with its lateness, whatever else is ready).
    pub tick: Option<Wake>,
    /// One of the fds is readable (woke the loop, or was found readable at a tick).
    pub readable: bool,
}

/// [`run_periodic`] that also wakes at once when one of `fds` becomes readable (pidfds of children:
/// readable when the child exits). `body` gets the pass ([`Watched`]) and the current time; the
/// deadlines stay absolute either way (`timer`, a timerfd armed for each absolute deadline and
/// polled with the fds). Negative fds are ignored.
pub fn run_periodic_watching<const N: usize>(
    (period_ns, start_ns): (u64, u64),
    fds: &[std::cell::Cell<i32>; N],
    timer: &crate::sys::DeadlineTimer,
    mut body: impl FnMut(Watched, u64, &Schedule) -> std::ops::ControlFlow<()>,
) -> Schedule {
    let mut s = Schedule::new(period_ns, start_ns);
    crate::alloc_count::arm_this_thread();
    loop {
        let readable = crate::sys::wait_readable_until(fds, timer, s.next_tick_ns);
        let now = crate::clock::monotonic_ns();
        let tick = (now >= s.next_tick_ns).then(|| s.on_wake(now));
        let flow = body(Watched { tick, readable }, now, &s);
        if flow.is_break() {
            break;
        }
    }
    crate::alloc_count::disarm_this_thread();
    s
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
                deadline_ns: 10_000_000,
                latency_ns: 20_000,
                missed_periods: 0
            }
        );
        assert_eq!(s.next_tick_ns, 11_000_000);
        let w = s.on_wake(11_999_999);
        assert_eq!(w.missed_periods, 0);
        assert_eq!(w.latency_ns, 999_999);
        assert_eq!((s.overruns, s.stalls), (0, 0));
    }

    #[test]
    fn the_latency_over_a_stall_of_many_periods_is_the_whole_lateness() {
        let mut s = Schedule::new(1_000_000, 0);
        s.on_wake(5_000);
        // Slept for 1 ms, woke at 53.9 ms: 52.9 ms late, not 0.9 ms.
        let w = s.on_wake(53_900_000);
        assert_eq!(w.deadline_ns, 1_000_000);
        assert_eq!(w.latency_ns, 52_900_000);
        assert_eq!(w.missed_periods, 52);
        assert_eq!(w.wake_ns(), 53_900_000);
        assert_eq!(s.overruns, 1);
        // The next deadline is the next tick of the grid, in the future.
        assert_eq!(s.next_tick_ns, 54_000_000);
        let w = s.on_wake(54_010_000);
        assert_eq!((w.latency_ns, w.missed_periods), (10_000, 0));
    }

    #[test]
    fn a_stall_is_recorded_from_two_periods_late() {
        let mut s = Schedule::new(1_000_000, 0);
        // 1.9 periods late: an overrun, not a stall.
        s.on_wake(1_900_000);
        assert_eq!((s.overruns, s.stalls, s.last_stall), (1, 0, None));
        // Deadline 2 ms; woke at 4 ms: exactly two periods late is a stall.
        let w = s.on_wake(4_000_000);
        assert_eq!(w.missed_periods, 2);
        assert_eq!(s.stalls, 1);
        let st = s.last_stall.unwrap();
        assert_eq!(
            st,
            Stall {
                deadline_ns: 2_000_000,
                wake_ns: 4_000_000
            }
        );
        assert_eq!(st.length_ns(), 2_000_000);
    }

    #[test]
    fn an_early_wake_is_not_negative() {
        let mut s = Schedule::new(1_000_000, 2_000_000);
        let w = s.on_wake(1_999_000);
        assert_eq!(w.latency_ns, 0);
        assert_eq!(w.missed_periods, 0);
        assert_eq!(s.next_tick_ns, 3_000_000);
    }

    #[test]
    fn the_first_deadline_is_on_the_runs_grid_with_its_phase() {
        let (armed, p) = (1_000_000_000u64, 1_000_000u64);
        // A loop that starts 2.3 periods after arming, in phase 0 and in phase 0.5.
        let now = armed + 2_300_000;
        assert_eq!(first_deadline(armed, p, 0, now), armed + 3 * p);
        assert_eq!(first_deadline(armed, p, p / 2, now), armed + 2 * p + p / 2);
        // Right at arming: one period on, or the phase; never in the past.
        assert_eq!(first_deadline(armed, p, 0, armed), armed + p);
        assert_eq!(first_deadline(armed, p, p / 2, armed), armed + p / 2);
        for now in [armed, armed + 1, armed + p - 1, armed + 5 * p + 7] {
            for phase in [0, p / 4, p / 2] {
                let d = first_deadline(armed, p, phase, now);
                assert!(d > now && d <= now + p, "{now} {phase} {d}");
                assert_eq!((d - armed) % p, phase);
            }
        }
        assert_eq!(first_deadline(0, p, p / 2, 42), 42 + p);
    }
}
