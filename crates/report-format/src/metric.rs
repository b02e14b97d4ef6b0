//! The latency and jitter metrics of docs/DESIGN.md section 4, and the percentiles a report gives of
//! each (ns).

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
