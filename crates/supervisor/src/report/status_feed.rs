//! `/supervisor/status`: once a second, what the status line says and more, as a message for the
//! recording, the live view and the dashboard: the run's rate and counts, the estimates and the
//! trigger signals against their limits, and every metric's latency percentiles over the last
//! interval and over the run so far, and each process's pid, CPU and memory (`usage`). Built in the
//! report thread (it may allocate), never on a loop.

use std::collections::BTreeMap;
use std::sync::mpsc::SyncSender;

use crate::monitor::metrics::{HistogramSet, Metric, Percentiles};
use crate::monitor::outbox::Status;
use crate::record::Rec;

pub use report_format::{Limits, StatusMessage};

/// Builds the status messages and hands them to the recorder (and so to the live view).
pub(crate) struct StatusFeed {
    limits: Limits,
    interval: BTreeMap<String, Percentiles>,
    record: Option<SyncSender<Rec>>,
    usage: super::usage::Usage,
}

impl StatusFeed {
    pub(crate) fn new(limits: Limits, record: Option<SyncSender<Rec>>) -> StatusFeed {
        StatusFeed {
            limits,
            interval: BTreeMap::new(),
            record,
            usage: super::usage::Usage::new(),
        }
    }

    /// An interval of the histograms ended: its percentiles go in the next message.
    pub(crate) fn on_interval(&mut self, set: &HistogramSet) {
        self.interval = Metric::ALL
            .iter()
            .map(|m| (m.name().to_string(), Percentiles::of(set.get(*m))))
            .collect();
    }

    /// The message of the second that ended (`s`), with `stalls` classified so far and the
    /// processes' usage.
    pub(crate) fn message(
        &self,
        s: &Status,
        stalls: u64,
        processes: BTreeMap<String, report_format::ProcessUsage>,
    ) -> StatusMessage {
        StatusMessage {
            armed_s: (s.armed_s * 1e3).round() / 1e3,
            rate_hz: s.states,
            missed_commands: s.missed,
            overruns: s.overruns,
            stalls,
            worst_wake_us: s.worst_wake_ns as f64 / 1e3,
            worst_wake_so_far_us: s.worst_wake_so_far_ns as f64 / 1e3,
            stiffness_estimate: s.k_hat,
            damping_estimate: s.d_hat,
            adaptive_gain: s.w,
            tde_error: s.tde_error,
            limits: self.limits.clone(),
            latency_interval: self.interval.clone(),
            processes,
        }
    }

    /// Sends the message of `s` at `at_ns` to the recorder (dropped, not waited for, when it is
    /// behind); its JSON, for iceoryx2.
    pub(crate) fn send(&mut self, at_ns: u64, s: &Status, stalls: u64) -> String {
        let processes = self.usage.sample(at_ns, &s.pids);
        let json = serde_json::to_string(&self.message(s, stalls, processes)).unwrap_or_default();
        if let Some(r) = &self.record {
            let _ = r.try_send(Rec::Status(at_ns, json.clone()));
        }
        json
    }
}
