//! The latency and jitter metrics of docs/DESIGN.md section 4, each an HdrHistogram in nanoseconds with
//! fixed bounds and 3 significant digits (recording never allocates), for the whole run and for the
//! current 1 s interval (handed to the report thread for the `.hlog` interval logs).

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Every histogram metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// Actual wake-up minus the deadline slept for, however late (cyclictest's definition).
    PlantWakeLatency,
    /// Wake-up k minus wake-up k-1.
    PlantPeriod,
    /// State publish minus plant wake-up: the plant's tick before the state is out (the supervisor's
    /// word, the newest command, the integration).
    PlantCompute,
    /// Controller wake-up minus state publish.
    ControllerReaction,
    /// Command publish minus controller wake-up.
    ControllerCompute,
    /// Command publish minus state sample time (plant wake-up).
    SenseToCommand,
    /// Next plant tick minus command publish (late commands are counted apart).
    CommandSlack,
    EstimatorWakeLatency,
    EstimatorPeriod,
    /// Length of each host stall (a wake-up of the plant or the monitor two periods or more late).
    HostStall,
}

impl Metric {
    pub const ALL: [Metric; 10] = [
        Metric::PlantWakeLatency,
        Metric::PlantPeriod,
        Metric::PlantCompute,
        Metric::ControllerReaction,
        Metric::ControllerCompute,
        Metric::SenseToCommand,
        Metric::CommandSlack,
        Metric::EstimatorWakeLatency,
        Metric::EstimatorPeriod,
        Metric::HostStall,
    ];
    /// A period or a stall length (around the loop's period, or milliseconds), not a latency:
    /// plotted apart from the latencies.
    pub fn is_period_or_stall(self) -> bool {
        matches!(
            self,
            Metric::PlantPeriod | Metric::EstimatorPeriod | Metric::HostStall
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            Metric::PlantWakeLatency => "plant_wake_latency",
            Metric::PlantPeriod => "plant_period",
            Metric::PlantCompute => "plant_compute",
            Metric::ControllerReaction => "controller_reaction",
            Metric::ControllerCompute => "controller_compute",
            Metric::SenseToCommand => "sense_to_command",
            Metric::CommandSlack => "command_slack",
            Metric::EstimatorWakeLatency => "estimator_wake_latency",
            Metric::EstimatorPeriod => "estimator_period",
            Metric::HostStall => "host_stall",
        }
    }
}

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

/// The percentiles of one histogram, as reported.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Smallest sample, ns.
    pub min_ns: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 90th percentile, ns.
    pub p90_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p99_9_ns: u64,
    /// 99.99th percentile, ns.
    pub p99_99_ns: u64,
    /// Largest sample, ns.
    pub max_ns: u64,
}

impl Percentiles {
    pub fn of<T: hdrhistogram::Counter>(h: &Histogram<T>) -> Percentiles {
        let q = |p: f64| {
            if h.is_empty() {
                0
            } else {
                h.value_at_quantile(p)
            }
        };
        Percentiles {
            count: h.len(),
            min_ns: if h.is_empty() { 0 } else { h.min() },
            p50_ns: q(0.5),
            p90_ns: q(0.9),
            p99_ns: q(0.99),
            p99_9_ns: q(0.999),
            p99_99_ns: q(0.9999),
            max_ns: if h.is_empty() { 0 } else { h.max() },
        }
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
