//! Host stalls, pure: a wake-up two periods or more late, of the plant (seen in its states) or of the
//! supervisor's own monitor. The tracker tells a stall of the whole machine (both late over the same
//! interval) from a stall of one of them; [`classify_with_steal`] then tells, from the hypervisor's
//! steal time per CPU (/proc/stat), one stalled vCPU from one process that did not run.

use rt::schedule::Stall;
use serde::{Deserialize, Serialize};

/// Who was late.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StallKind {
    /// The plant and the supervisor's monitor were late together: every process, the whole machine.
    WholeMachine,
    /// One vCPU of the VM was stalled by the hypervisor (its steal time grew by the stall) while the
    /// other ran: the processes on that CPU were late together.
    OneVcpu,
    /// Only the plant was late, and no CPU's steal time accounts for it (preempted or stopped).
    PlantOnly,
    /// Only the supervisor's monitor was late, and no CPU's steal time accounts for it.
    SupervisorOnly,
}

impl StallKind {
    /// The words of the status line.
    pub fn describe(self) -> &'static str {
        match self {
            StallKind::WholeMachine => "every process late (the whole machine)",
            StallKind::OneVcpu => "one vCPU stalled by the hypervisor",
            StallKind::PlantOnly => "the plant alone late",
            StallKind::SupervisorOnly => "the supervisor alone late",
        }
    }
}

/// One stall as the monitor saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StallEvent {
    /// The earliest late deadline, and the latest late wake-up, ns.
    pub start_ns: u64,
    pub end_ns: u64,
    /// The plant's and the monitor's own lateness in this stall, ns (0: that one was on time).
    pub plant_ns: u64,
    pub monitor_ns: u64,
    pub kind: StallKind,
    /// Whether the run was still running normally when the stall was seen (nothing had tripped).
    pub while_running: bool,
}

impl StallEvent {
    pub fn length_ns(&self) -> u64 {
        self.plant_ns.max(self.monitor_ns)
    }
}

/// The stall a plant state shows, if its wake-up was two periods or more late.
pub fn of_plant_state(s: &ipc_types::PlantState, period_ns: u64) -> Option<Stall> {
    // The state of seq 0 is published at arming, not at a tick.
    Stall::of(s.tick_ns, s.wake_ns, period_ns).filter(|_| s.seq > 0)
}

fn overlaps(a: Stall, b: Stall) -> bool {
    let lo = a.deadline_ns.max(b.deadline_ns);
    let hi = a.wake_ns.min(b.wake_ns);
    let shorter = a.length_ns().min(b.length_ns());
    hi > lo && (hi - lo) * 2 >= shorter
}

/// Pairs the plant's stalls with the monitor's own. A monitor stall waits `settle_ticks` monitor ticks
/// for the plant's state that shows the same stall (the plant's state arrives after the monitor has
/// resumed); a plant stall is matched at once against the monitor's recent ones.
pub struct StallTracker {
    settle_ticks: u32,
    pending: Option<(Stall, u32)>,
    /// The newest monitor stall already emitted alone (a late plant state may still pair with it).
    recent: Option<Stall>,
}

impl StallTracker {
    pub fn new(settle_ticks: u32) -> Self {
        StallTracker {
            settle_ticks,
            pending: None,
            recent: None,
        }
    }

    /// Each executed monitor tick, with the monitor's own stall of this wake-up if it was one.
    /// Returns a monitor stall that no plant stall matched within the settle time.
    pub fn on_monitor_tick(&mut self, own: Option<Stall>, running: bool) -> Option<StallEvent> {
        let mut out = None;
        if let Some((s, waited)) = self.pending.as_mut() {
            *waited += 1;
            if *waited > self.settle_ticks || own.is_some() {
                let s = *s;
                self.pending = None;
                self.recent = Some(s);
                out = Some(StallEvent {
                    start_ns: s.deadline_ns,
                    end_ns: s.wake_ns,
                    plant_ns: 0,
                    monitor_ns: s.length_ns(),
                    kind: StallKind::SupervisorOnly,
                    while_running: running,
                });
            }
        }
        if let Some(s) = own {
            self.pending = Some((s, 0));
        }
        out
    }

    /// A plant state that shows a stall.
    pub fn on_plant_stall(&mut self, p: Stall, running: bool) -> StallEvent {
        let with = |m: Stall, kind| StallEvent {
            start_ns: p.deadline_ns.min(m.deadline_ns),
            end_ns: p.wake_ns.max(m.wake_ns),
            plant_ns: p.length_ns(),
            monitor_ns: m.length_ns(),
            kind,
            while_running: running,
        };
        if let Some((m, _)) = self.pending
            && overlaps(p, m)
        {
            self.pending = None;
            return with(m, StallKind::WholeMachine);
        }
        StallEvent {
            start_ns: p.deadline_ns,
            end_ns: p.wake_ns,
            plant_ns: p.length_ns(),
            monitor_ns: 0,
            kind: StallKind::PlantOnly,
            while_running: running,
        }
    }
}

/// Steal time of every CPU at one instant (from /proc/stat, in ns).
#[derive(Clone, Debug, PartialEq)]
pub struct StealSample {
    pub at_ns: u64,
    pub steal_ns: Vec<u64>,
}

/// Parses the per-CPU steal column of /proc/stat (USER_HZ ticks) into ns.
pub fn parse_steal(proc_stat: &str, user_hz: u64) -> Vec<u64> {
    proc_stat
        .lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .map(|l| {
            l.split_whitespace()
                .nth(8)
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
                * (1_000_000_000 / user_hz.max(1))
        })
        .collect()
}

/// A stall of one side is a stalled vCPU when one CPU's steal time grew by at least half the stall
/// between the samples that bracket it. Returns the kind and the CPU with the most steal (if any).
pub fn classify_with_steal(
    e: &StallEvent,
    before: &StealSample,
    after: &StealSample,
) -> (StallKind, Option<(usize, u64)>) {
    let steal: Vec<u64> = before
        .steal_ns
        .iter()
        .zip(&after.steal_ns)
        .map(|(b, a)| a.saturating_sub(*b))
        .collect();
    let most = steal
        .iter()
        .copied()
        .enumerate()
        .max_by_key(|(_, d)| *d)
        .filter(|(_, d)| *d > 0);
    // CPUs whose steal accounts for at least half the stall.
    let stolen = steal.iter().filter(|d| **d * 2 >= e.length_ns()).count();
    let kind = match (e.kind, most) {
        // One side late alone, or both late together (the monitor shares the plant's CPU under
        // `auto_placement`), with one CPU's steal accounting for it: that vCPU was stalled.
        (
            StallKind::PlantOnly | StallKind::SupervisorOnly | StallKind::WholeMachine,
            Some((_, d)),
        ) if d * 2 >= e.length_ns() && stolen == 1 => StallKind::OneVcpu,
        (k, _) => k,
    };
    (kind, most)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn st(from_ms: u64, to_ms: u64) -> Stall {
        Stall {
            deadline_ns: from_ms * MS,
            wake_ns: to_ms * MS,
        }
    }

    #[test]
    fn the_plant_and_the_monitor_late_together_is_the_whole_machine() {
        let mut t = StallTracker::new(20);
        // The monitor wakes first, 100 ms late; the plant's state with the same stall comes a tick later.
        assert_eq!(t.on_monitor_tick(Some(st(3000, 3101)), true), None);
        assert_eq!(t.on_monitor_tick(None, true), None);
        let e = t.on_plant_stall(st(3000, 3100), true);
        assert_eq!(e.kind, StallKind::WholeMachine);
        assert_eq!((e.plant_ns, e.monitor_ns), (100 * MS, 101 * MS));
        assert_eq!(e.length_ns(), 101 * MS);
        // Nothing is left pending.
        for _ in 0..30 {
            assert_eq!(t.on_monitor_tick(None, true), None);
        }
    }

    #[test]
    fn one_side_late_alone_is_named_for_it() {
        let mut t = StallTracker::new(20);
        let e = t.on_plant_stall(st(1000, 1030), true);
        assert_eq!(e.kind, StallKind::PlantOnly);
        assert_eq!(t.on_monitor_tick(Some(st(2000, 2040)), false), None);
        let mut out = None;
        for _ in 0..21 {
            out = out.or(t.on_monitor_tick(None, false));
        }
        let e = out.expect("emitted after the settle time");
        assert_eq!(e.kind, StallKind::SupervisorOnly);
        assert_eq!(e.monitor_ns, 40 * MS);
        assert!(!e.while_running);
        // Disjoint intervals do not pair.
        t.on_monitor_tick(Some(st(5000, 5050)), true);
        assert_eq!(
            t.on_plant_stall(st(5100, 5150), true).kind,
            StallKind::PlantOnly
        );
    }

    #[test]
    fn steal_time_on_one_cpu_names_a_stalled_vcpu() {
        let text =
            "cpu  1 2 3 4 5 6 7 8 0 0\ncpu0 1 0 0 0 0 0 0 3 0 0\ncpu1 1 0 0 0 0 0 0 100 0 0\n";
        assert_eq!(parse_steal(text, 100), vec![30 * MS, 1000 * MS]);
        let e = StallEvent {
            start_ns: 0,
            end_ns: 40 * MS,
            plant_ns: 40 * MS,
            monitor_ns: 0,
            kind: StallKind::PlantOnly,
            while_running: true,
        };
        let before = StealSample {
            at_ns: 0,
            steal_ns: vec![30 * MS, 1000 * MS],
        };
        let after = StealSample {
            at_ns: 60 * MS,
            steal_ns: vec![30 * MS, 1030 * MS],
        };
        assert_eq!(
            classify_with_steal(&e, &before, &after),
            (StallKind::OneVcpu, Some((1, 30 * MS)))
        );
        // No steal: the plant alone.
        assert_eq!(
            classify_with_steal(&e, &before, &before).0,
            StallKind::PlantOnly
        );
        // Both late together with one CPU's steal: that vCPU (the plant and the monitor share it);
        // without steal, or with steal on every CPU, the whole machine.
        let w = StallEvent {
            kind: StallKind::WholeMachine,
            ..e
        };
        assert_eq!(
            classify_with_steal(&w, &before, &after).0,
            StallKind::OneVcpu
        );
        assert_eq!(
            classify_with_steal(&w, &before, &before).0,
            StallKind::WholeMachine
        );
        let both = StealSample {
            at_ns: 60 * MS,
            steal_ns: vec![60 * MS, 1030 * MS],
        };
        assert_eq!(
            classify_with_steal(&w, &before, &both).0,
            StallKind::WholeMachine
        );
    }
}
