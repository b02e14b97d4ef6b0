//! The latency and jitter metrics of docs/DESIGN.md section 4, each an HdrHistogram in nanoseconds with
//! fixed bounds and 3 significant digits (recording never allocates), for the whole run and for the
//! current 1 s interval (handed to the report thread for the `.hlog` interval logs).

use hdrhistogram::Histogram;
pub use report_format::{Metric, Percentiles};

/// One histogram per metric.
#[derive(Clone, Debug)]
pub struct HistogramSet {
    pub h: [Histogram<u32>; Metric::ALL.len()],
    /// Monotonic start and end of the interval the set covers, ns.
    pub start_ns: u64,
    pub end_ns: u64,
}

/// Largest value a histogram holds (larger values saturate here): 60 s.
const HIGHEST_NS: u64 = 60_000_000_000;

impl HistogramSet {
    pub fn new() -> Self {
        // 100 ns resolution floor (a clock read costs tens of ns), 32-bit counts: small enough to lock.
        let mk =
            || Histogram::<u32>::new_with_bounds(100, HIGHEST_NS, 3).expect("fixed valid bounds");
        HistogramSet {
            h: std::array::from_fn(|_| mk()),
            start_ns: 0,
            end_ns: 0,
        }
    }
    /// Records one value, ns (values below 100 ns are not told apart). Never allocates.
    pub fn record(&mut self, m: Metric, ns: u64) {
        self.h[m as usize].saturating_record(ns.max(1));
    }
    pub fn get(&self, m: Metric) -> &Histogram<u32> {
        &self.h[m as usize]
    }
    pub fn reset(&mut self) {
        for h in &mut self.h {
            h.reset();
        }
    }
}

impl Default for HistogramSet {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_values() {
        let mut s = HistogramSet::new();
        for v in 1..=1000u64 {
            s.record(Metric::PlantPeriod, v * 1000);
        }
        let p = Percentiles::of(s.get(Metric::PlantPeriod));
        assert_eq!(p.count, 1000);
        assert!((p.p50_ns as f64 - 500_000.0).abs() < 1000.0);
        assert!((p.max_ns as f64 - 1_000_000.0).abs() < 1000.0);
        s.record(Metric::PlantPeriod, u64::MAX);
        assert_eq!(s.get(Metric::PlantPeriod).len(), 1001);
    }
}
