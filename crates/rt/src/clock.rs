//! CLOCK_MONOTONIC: the one clock of every process on the machine.

/// Now, in nanoseconds of CLOCK_MONOTONIC.
pub fn monotonic_ns() -> u64 {
    crate::sys::monotonic_ns()
}

/// The CPU time the calling thread has used so far, ns (CLOCK_THREAD_CPUTIME_ID): what a
/// housekeeping thread costs, measured by itself.
pub fn thread_cpu_ns() -> u64 {
    crate::sys::thread_cpu_ns()
}

/// The CPU time the whole process (every thread) has used so far, ns (CLOCK_PROCESS_CPUTIME_ID).
pub fn process_cpu_ns() -> u64 {
    crate::sys::process_cpu_ns()
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (restarts after signals).
pub fn sleep_until_ns(deadline_ns: u64) {
    crate::sys::sleep_until_monotonic(deadline_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_never_returns_early() {
        let start = monotonic_ns();
        let deadline = start + 2_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
        // A deadline in the past returns at once.
        sleep_until_ns(start);
    }

    #[test]
    fn a_thread_cpu_clock_counts_work_not_sleep() {
        let before = thread_cpu_ns();
        let mut x = 0u64;
        while thread_cpu_ns() - before < 3_000_000 {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let worked = thread_cpu_ns();
        sleep_until_ns(monotonic_ns() + 20_000_000);
        // 20 ms asleep cost (far) less than 5 ms of CPU.
        assert!(thread_cpu_ns() - worked < 5_000_000);
        assert!(x > 0);
    }
}
