//! The stall book, off the monitor (the report thread keeps it): the hypervisor's steal samples, the
//! keeping thread's own wake-ups (the sentinel of its CPU), where every loop runs, and the stalls the
//! monitor's tracker saw, waiting for the steal sample that closes them; then each classified
//! ([`super::classify`]) into its record. The tracker (`super`) finds a stall, allocation-free on the
//! monitor; the book names it.

use std::collections::VecDeque;

use robot_config::units::{ns_to_ms, ns_to_s};

use super::record::{LateMs, StallRecord};
use super::{Placement, Seen, StallEvent, StealSample, classify, steal_per_cpu};

/// How often the book samples the steal time, and how long after a stall the sample that closes it
/// is taken, ns.
const STEAL_EVERY_NS: u64 = 20_000_000;
const STEAL_AFTER_NS: u64 = 30_000_000;
/// What is kept of the steal samples and of the sentinel's wake-ups, ns of history.
const KEPT_NS: u64 = 4_000_000_000;

fn steal_now() -> Option<StealSample> {
    let stats = <procfs::KernelStats as procfs::CurrentSI>::current().ok()?;
    Some(StealSample {
        at_ns: rt::clock::monotonic_ns(),
        steal_ns: steal_per_cpu(&stats),
    })
}

/// The report thread's book of stalls: the steal samples, its own wake-ups (the sentinel of its
/// CPU), where every loop runs, and the stalls waiting for the steal sample that closes them.
pub(crate) struct StallBook {
    placement: Placement,
    base_ns: u64,
    samples: VecDeque<StealSample>,
    /// The report thread's own wake-ups: (deadline, wake), ns.
    sentinel: VecDeque<(u64, u64)>,
    pub(crate) pending: Vec<StallEvent>,
    pub(crate) stalls: Vec<StallRecord>,
    pub(crate) safe_stop_ns: Option<u64>,
}

impl StallBook {
    pub(crate) fn new(placement: Placement, base_ns: u64) -> Self {
        StallBook {
            placement,
            base_ns,
            samples: VecDeque::new(),
            sentinel: VecDeque::new(),
            pending: Vec::new(),
            stalls: Vec::new(),
            safe_stop_ns: None,
        }
    }

    /// A wake-up of the report thread for `deadline_ns` at `wake_ns`; takes a steal sample when due.
    pub(crate) fn on_wake(&mut self, deadline_ns: u64, wake_ns: u64) {
        self.sentinel.push_back((deadline_ns, wake_ns));
        while self
            .sentinel
            .front()
            .is_some_and(|(d, _)| d + KEPT_NS < wake_ns)
        {
            self.sentinel.pop_front();
        }
        let last = self.samples.back().map_or(0, |s| s.at_ns);
        if wake_ns.saturating_sub(last) >= STEAL_EVERY_NS {
            self.sample();
        }
    }

    fn sample(&mut self) {
        if let Some(s) = steal_now() {
            let at = s.at_ns;
            self.samples.push_back(s);
            while self.samples.front().is_some_and(|f| f.at_ns + KEPT_NS < at) {
                self.samples.pop_front();
            }
        }
    }

    /// What the report thread's own wake-ups show over a stall.
    fn sentinel_over(&self, e: &StallEvent) -> Seen {
        let (lo, hi) = e.core();
        let overlaps = |d: u64, w: u64| d < e.end_ns && w > e.start_ns;
        Seen {
            late_ns: self
                .sentinel
                .iter()
                .filter(|(d, w)| w - d >= super::LATE_NS && overlaps(*d, *w))
                .map(|(d, w)| w - d)
                .max()
                .unwrap_or(0),
            on_time: self
                .sentinel
                .iter()
                .any(|(d, w)| w - d < super::LATE_NS && *d >= lo && *d <= hi),
        }
    }

    /// The steal of each CPU over a stall: from the newest sample before it to the oldest after it.
    fn steal_over(&self, e: &StallEvent) -> Vec<u64> {
        let before = self.samples.iter().rev().find(|s| s.at_ns <= e.start_ns);
        let after = self.samples.iter().find(|s| s.at_ns >= e.end_ns);
        match (before, after) {
            (Some(b), Some(a)) => b.delta(a),
            _ => Vec::new(),
        }
    }

    fn record(&self, e: &StallEvent) -> StallRecord {
        let c = classify(
            e,
            &self.placement,
            self.sentinel_over(e),
            &self.steal_over(e),
        );
        let ms = |s: ipc_types::Loop| ns_to_ms(e.late(s));
        StallRecord {
            at_s: ns_to_s(e.start_ns.saturating_sub(self.base_ns)),
            length_ms: ns_to_ms(e.length_ns()),
            late_ms: LateMs(ipc_types::PerLoop::from_fn(ms)),
            kind: c.kind,
            cpu: c.cpu,
            steal_cpu: c.steal.map(|(c, _)| c),
            steal_ms: c.steal.map(|(_, d)| ns_to_ms(d)),
            while_running: e.while_running,
            safe_stop_followed: followed(e, self.safe_stop_ns),
            injected: e.injected.map(|p| p.name().to_string()),
        }
    }

    /// Classifies the stalls whose closing steal sample exists (all of them when `all`), keeps their
    /// records, and returns each new one with its start (ns), for the event log.
    pub(crate) fn settle(&mut self, all: bool) -> Vec<(u64, StallRecord)> {
        if all {
            self.sample();
        }
        let last = self.samples.back().map_or(0, |s| s.at_ns);
        let (done, wait): (Vec<StallEvent>, Vec<StallEvent>) = self
            .pending
            .drain(..)
            .partition(|e| all || last >= e.end_ns + STEAL_AFTER_NS);
        self.pending = wait;
        let mut new = Vec::with_capacity(done.len());
        for e in done {
            let r = self.record(&e);
            new.push((e.start_ns, r.clone()));
            self.stalls.push(r);
        }
        new
    }
}

/// Whether a safe stop began within 1 s after the stall ended.
fn followed(e: &StallEvent, safe_stop_ns: Option<u64>) -> bool {
    safe_stop_ns.is_some_and(|t| t + 1_000_000 >= e.end_ns && t <= e.end_ns + 1_000_000_000)
}
