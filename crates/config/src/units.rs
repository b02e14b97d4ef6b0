//! Durations: the config states them in ms or s; the loops count ns and ticks. Every conversion goes
//! through these (no hand-written `* 1_000_000` elsewhere).

/// `ms` milliseconds in ns.
pub const fn ms_to_ns(ms: u32) -> u64 {
    ms as u64 * 1_000_000
}

/// `s` seconds in ns, saturating (a negative or NaN input is 0; validation keeps them out).
pub fn s_to_ns(s: f64) -> u64 {
    (s * 1e9) as u64
}

/// `ns` in seconds.
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// `ns` in milliseconds.
pub fn ns_to_ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// A duration of `ms` as whole ticks of a loop of period `period_ns`, rounded up (at least the
/// duration).
pub fn ms_to_ticks(ms: u32, period_ns: u64) -> u64 {
    ms_to_ns(ms).div_ceil(period_ns.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions() {
        assert_eq!(ms_to_ns(75), 75_000_000);
        assert_eq!(ms_to_ticks(20, 1_000_000), 20);
        assert_eq!(ms_to_ticks(75, 10_000_000), 8);
        assert_eq!(s_to_ns(1.5), 1_500_000_000);
        assert_eq!(s_to_ns(f64::NAN), 0);
        assert_eq!(ns_to_ms(2_500_000), 2.5);
        assert_eq!(ns_to_s(3_000_000_000), 3.0);
    }
}
