//! CLOCK_MONOTONIC: the one clock of every process on the machine.

/// Now, in nanoseconds of CLOCK_MONOTONIC.
pub fn monotonic_ns() -> u64 {
    crate::sys::monotonic_ns()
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
}
