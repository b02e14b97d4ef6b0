//! Host stalls, pure. A loop that wakes at least 2 ms (and for the 1 kHz loops two periods) after its
//! deadline did not run meanwhile. The monitor's [`StallTracker`] gathers the late wake-ups of the
//! plant (from its states), of the monitor itself and of the estimator (from its profiles) that
//! overlap into one [`StallEvent`], and remembers when each of them was seen on time. [`classify`]
//! then says what stalled, CPU by CPU: each CPU's loops (and the report thread, the sentinel of the
//! housekeeping CPU) all late, or its hypervisor steal time grown by the stall, is a stalled CPU;
//! every CPU stalled is the whole machine; one late loop whose CPU ran is that process alone. The
//! [`book`] (kept by the report thread, off the monitor) samples the steal time and the sentinel and
//! turns each stall into its [`record`].

pub mod book;
pub mod record;

use ipc_types::{Loop, PerLoop};
use rt::schedule::{STALL_MIN_NS, Stall};
use serde::{Deserialize, Serialize};

/// What stalled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StallKind {
    /// Every CPU of the stack stalled together: the whole machine (or the whole process group).
    WholeMachine,
    /// One CPU stalled while the others ran: its loops were late together (the hypervisor took that
    /// vCPU, or a task above the loops held it); the record names the CPU and its steal.
    #[serde(alias = "one-vcpu")]
    OneCpu,
    /// Only the plant was late; its CPU ran (the plant was stopped or preempted).
    PlantOnly,
    /// Only the supervisor's monitor was late; its CPU ran.
    SupervisorOnly,
    /// Only the estimator was late; its CPU ran (the report thread there was on time).
    EstimatorOnly,
}

impl StallKind {
    /// Its name in the report (`plant-only`).
    pub fn name(self) -> &'static str {
        match self {
            StallKind::WholeMachine => "whole-machine",
            StallKind::OneCpu => "one-cpu",
            StallKind::PlantOnly => "plant-only",
            StallKind::SupervisorOnly => "supervisor-only",
            StallKind::EstimatorOnly => "estimator-only",
        }
    }

    /// The words of the event line (the CPU, when there is one, follows).
    pub fn describe(self) -> &'static str {
        match self {
            StallKind::WholeMachine => "every process late (the whole machine)",
            StallKind::OneCpu => "one CPU stalled",
            StallKind::PlantOnly => "the plant alone late",
            StallKind::SupervisorOnly => "the supervisor alone late",
            StallKind::EstimatorOnly => "the estimator alone late",
        }
    }
}

/// The loops whose lateness the supervisor sees, from the process table: the plant (its states'
/// stamps), the estimator (its profiles' stamps) and the monitor (its own). The controller has no
/// clock of its own.
pub const SOURCES: [Loop; robot_config::processes::STALL_SOURCES.len()] =
    robot_config::processes::STALL_SOURCES;

/// What one loop showed over a stall.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Seen {
    /// How late it woke inside the stall, ns (0: not late).
    pub late_ns: u64,
    /// Whether it woke on time for a deadline inside the stall's core (so its CPU ran).
    pub on_time: bool,
}

/// One loop's late wake-ups in a stall: its first late deadline and its last late wake-up, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Late {
    from_ns: u64,
    to_ns: u64,
    longest_ns: u64,
}

/// One stall as the monitor saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StallEvent {
    /// The earliest late deadline, and the latest late wake-up, ns.
    pub start_ns: u64,
    pub end_ns: u64,
    /// Where every late loop was late together, less 2 ms at its end: a loop of a stalled CPU cannot
    /// wake on time for a deadline in there (empty, `from > to`, when they did not overlap so long).
    pub core_ns: (u64, u64),
    /// Per loop of [`SOURCES`] (the controller's stays empty).
    pub seen: PerLoop<Seen>,
    /// Whether the run was still running normally when the stall was seen (nothing had tripped).
    pub while_running: bool,
    /// The process an injected fault (`stop:P@T+D`) held stopped over the stall, late in it: the
    /// stack's own doing, not the host's (set by the monitor).
    pub injected: Option<ipc_types::Process>,
}

impl StallEvent {
    pub fn length_ns(&self) -> u64 {
        self.seen.values().map(|s| s.late_ns).max().unwrap_or(0)
    }
    pub fn late(&self, l: Loop) -> u64 {
        self.seen[l].late_ns
    }
    /// Where a loop of a stalled CPU cannot have woken on time: see `core_ns`. (The loops of one
    /// process group stop a moment apart when it is stopped, so the union of the late intervals would
    /// hold on-time wake-ups of a loop that stopped a little later.)
    pub fn core(&self) -> (u64, u64) {
        self.core_ns
    }
}

/// The stall a plant state shows, if its wake-up was two periods or more late.
pub fn of_plant_state(s: &ipc_types::PlantState, period_ns: u64) -> Option<Stall> {
    // The state of seq 0 is published at arming, not at a tick.
    Stall::of(s.tick_ns, s.wake_ns, period_ns).filter(|_| s.seq > 0)
}

/// Slots of [`OnTime`], 1 ms each: about 2 s of history, longer than the longest steal (0.9 s) and
/// the settle time together.
const SLOTS: u64 = 2048;
const SLOT_NS: u64 = 1_000_000;

/// The ms slots in which a loop woke on time, over the last [`SLOTS`] ms; fixed size, no allocation.
#[derive(Clone, Debug)]
pub struct OnTime {
    bits: [u64; (SLOTS / 64) as usize],
    /// The newest slot marked or cleared (absolute ms).
    upto: u64,
}

impl Default for OnTime {
    fn default() -> Self {
        OnTime {
            bits: [0; (SLOTS / 64) as usize],
            upto: 0,
        }
    }
}

impl OnTime {
    fn slot(ms: u64) -> (usize, u64) {
        let i = ms % SLOTS;
        ((i / 64) as usize, 1 << (i % 64))
    }
    /// A wake-up on time for a deadline at `deadline_ns`.
    pub fn mark(&mut self, deadline_ns: u64) {
        let ms = deadline_ns / SLOT_NS;
        if ms > self.upto {
            // The slots from the newest one to this one are older than the ring: cleared.
            for m in (self.upto + 1).max(ms.saturating_sub(SLOTS - 1))..ms {
                let (w, b) = Self::slot(m);
                self.bits[w] &= !b;
            }
            let (w, b) = Self::slot(ms);
            self.bits[w] &= !b;
            self.upto = ms;
        }
        if ms + SLOTS > self.upto {
            let (w, b) = Self::slot(ms);
            self.bits[w] |= b;
        }
    }
    /// Whether a deadline in `[from_ns, to_ns]` was met on time (within the ring's history).
    pub fn any_in(&self, from_ns: u64, to_ns: u64) -> bool {
        let (lo, hi) = (from_ns / SLOT_NS, (to_ns / SLOT_NS).min(self.upto));
        let lo = lo.max(self.upto.saturating_sub(SLOTS - 1));
        (lo..=hi).any(|m| {
            let (w, b) = Self::slot(m);
            hi >= lo && self.bits[w] & b != 0
        })
    }
}

/// A stall being gathered.
#[derive(Clone, Copy, Debug)]
struct Cluster {
    start_ns: u64,
    end_ns: u64,
    late: PerLoop<Option<Late>>,
    /// Monitor ticks since it last grew.
    waited: u32,
    running: bool,
}

/// Gathers the late wake-ups of the plant, the monitor and the estimator into stalls. A stall is
/// emitted `settle_ticks` monitor ticks after it last grew (the late loops' messages come after they
/// resumed, the estimator's up to one of its periods later). Allocation-free.
pub struct StallTracker {
    settle_ticks: u32,
    open: Option<Cluster>,
    on_time: PerLoop<OnTime>,
    /// The deadline of each loop's newest wake-up seen, ns (0: none yet).
    newest: PerLoop<u64>,
}

/// A loop not seen for this long no longer holds the [`StallTracker::horizon`] back (it is gone,
/// stopped for good or not run), ns.
pub const HORIZON_GONE_NS: u64 = 500_000_000;

impl StallTracker {
    pub fn new(settle_ticks: u32) -> Self {
        StallTracker {
            settle_ticks,
            open: None,
            on_time: Default::default(),
            newest: Default::default(),
        }
    }

    /// Loop `l`'s process exited: it holds the horizon back no more, until it is seen again.
    pub fn forget(&mut self, l: Loop) {
        self.newest[l] = 0;
    }

    /// The instant before which no stall can still be found, at `now_ns`: the open stall's start,
    /// and the deadline of each loop's newest wake-up (its next one, late or not, is for a later
    /// deadline), for the loops seen within [`HORIZON_GONE_NS`]. The report thread says its lines
    /// before it (`report::in_order`). Allocation-free.
    pub fn horizon(&self, now_ns: u64) -> u64 {
        let mut h = self.open.as_ref().map_or(now_ns, |c| c.start_ns);
        for l in SOURCES {
            let seen = self.newest[l];
            if seen != 0 && seen.saturating_add(HORIZON_GONE_NS) >= now_ns {
                h = h.min(seen);
            }
        }
        h
    }

    /// A wake-up of `source` for `deadline_ns` at `wake_ns`; `late` is whether it counts as a stall of
    /// that loop. Returns a stall it closes (a new one that does not overlap the open one).
    pub fn observe(
        &mut self,
        source: Loop,
        deadline_ns: u64,
        wake_ns: u64,
        late: bool,
        running: bool,
    ) -> Option<StallEvent> {
        self.newest[source] = self.newest[source].max(deadline_ns);
        if !late {
            self.on_time[source].mark(deadline_ns);
            return None;
        }
        let length = wake_ns.saturating_sub(deadline_ns);
        let mut closed = None;
        if let Some(c) = &self.open
            && (deadline_ns > c.end_ns || wake_ns < c.start_ns)
        {
            closed = self.close();
        }
        let c = self.open.get_or_insert(Cluster {
            start_ns: deadline_ns,
            end_ns: wake_ns,
            late: PerLoop::default(),
            waited: 0,
            running,
        });
        c.start_ns = c.start_ns.min(deadline_ns);
        c.end_ns = c.end_ns.max(wake_ns);
        let l = c.late[source].get_or_insert(Late {
            from_ns: deadline_ns,
            to_ns: wake_ns,
            longest_ns: 0,
        });
        l.from_ns = l.from_ns.min(deadline_ns);
        l.to_ns = l.to_ns.max(wake_ns);
        l.longest_ns = l.longest_ns.max(length);
        c.waited = 0;
        c.running &= running;
        closed
    }

    /// The monitor's own wake-up (one executed tick); returns the stall that settled, if any.
    pub fn on_monitor_tick(
        &mut self,
        deadline_ns: u64,
        wake_ns: u64,
        own: Option<Stall>,
        running: bool,
    ) -> Option<StallEvent> {
        let closed = self.observe(Loop::Monitor, deadline_ns, wake_ns, own.is_some(), running);
        if closed.is_some() {
            return closed;
        }
        let c = self.open.as_mut()?;
        c.waited += 1;
        if c.waited > self.settle_ticks {
            return self.close();
        }
        None
    }

    /// The stall still settling when the run ends (its last monitor ticks came before the settle
    /// time): a stall right before a safe stop must not be lost from the report.
    pub fn flush(&mut self) -> Option<StallEvent> {
        self.close()
    }

    fn close(&mut self) -> Option<StallEvent> {
        let c = self.open.take()?;
        let late = || c.late.values().flatten();
        let from = late().map(|l| l.from_ns).max().unwrap_or(c.start_ns);
        let to = late().map(|l| l.to_ns).min().unwrap_or(c.end_ns);
        let (lo, hi) = (from, to.saturating_sub(STALL_MIN_NS));
        let mut e = StallEvent {
            start_ns: c.start_ns,
            end_ns: c.end_ns,
            core_ns: (lo, hi),
            seen: PerLoop::default(),
            while_running: c.running,
            injected: None,
        };
        for l in SOURCES {
            e.seen[l] = Seen {
                late_ns: c.late[l].map_or(0, |x| x.longest_ns),
                on_time: hi >= lo && self.on_time[l].any_in(lo, hi),
            };
        }
        Some(e)
    }
}

/// The lateness at which the estimator (or the report thread) counts as not having run, ns.
pub const LATE_NS: u64 = STALL_MIN_NS;

/// Where each source of lateness runs: the CPU of each loop, and the one CPU of the report thread
/// (the sentinel of the housekeeping CPU), each None when not pinned to one CPU.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Placement {
    pub loops: PerLoop<Option<usize>>,
    pub sentinel: Option<usize>,
}

/// A classified stall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Classified {
    pub kind: StallKind,
    /// The stalled CPU of a [`StallKind::OneCpu`] stall.
    pub cpu: Option<usize>,
    /// The CPU whose steal time grew most over the stall, and by how much, ns.
    pub steal: Option<(usize, u64)>,
}

/// What each CPU did over a stall, for loops pinned to one CPU each: `(cpu, stalled, ran)`.
fn cpu_verdicts(
    e: &StallEvent,
    loops: &[usize],
    at: &Placement,
    sentinel: Seen,
    steal_ns: &[u64],
) -> Vec<(usize, bool, bool)> {
    let mut sources: Vec<(usize, Seen)> = loops
        .iter()
        .copied()
        .zip(SOURCES.map(|l| e.seen[l]))
        .collect();
    if let Some(c) = at.sentinel {
        sources.push((c, sentinel));
    }
    let mut cpus: Vec<usize> = sources.iter().map(|(c, _)| *c).collect();
    cpus.sort_unstable();
    cpus.dedup();
    let half = (e.length_ns() / 2).max(1);
    cpus.into_iter()
        .map(|cpu| {
            let mine = || sources.iter().filter(|(c, _)| *c == cpu).map(|(_, s)| s);
            let late = mine().any(|s| s.late_ns > 0);
            let ran = mine().any(|s| s.on_time);
            let stolen = steal_ns.get(cpu).is_some_and(|d| *d >= half);
            (cpu, (late && !ran) || stolen, ran && !stolen)
        })
        .collect()
}

/// What stalled, from the lateness of every loop, the report thread's own (`sentinel`), where each of
/// them runs, and the hypervisor's steal time of each CPU over the stall (`steal_ns`). A CPU is
/// stalled when its loops were all late, none on time, or when its steal time grew by half the stall.
/// One stalled CPU is named when another CPU is seen to have run meanwhile, or when its steal alone
/// accounts for the stall; every CPU stalled (or no evidence either way) is the whole machine; no CPU
/// stalled is the one late process alone. Loops not pinned to a CPU are told apart by the steal time
/// only.
pub fn classify(e: &StallEvent, at: &Placement, sentinel: Seen, steal_ns: &[u64]) -> Classified {
    let steal = steal_ns
        .iter()
        .copied()
        .enumerate()
        .max_by_key(|(_, d)| *d)
        .filter(|(_, d)| *d > 0);
    let half = (e.length_ns() / 2).max(1);
    let stolen: Vec<usize> = (0..steal_ns.len())
        .filter(|c| steal_ns[*c] >= half)
        .collect();
    let stolen_alone = match stolen.as_slice() {
        [c] if steal_ns.len() > 1 => Some(*c),
        _ => None,
    };
    let pinned: Option<Vec<usize>> = SOURCES.iter().map(|l| at.loops[*l]).collect();
    let (kind, cpu) = match pinned {
        Some(loops) => {
            let verdicts = cpu_verdicts(e, &loops, at, sentinel, steal_ns);
            let stalled: Vec<usize> = verdicts
                .iter()
                .filter(|(_, s, _)| *s)
                .map(|(c, _, _)| *c)
                .collect();
            let another_ran = |c: usize| verdicts.iter().any(|(o, _, ran)| *o != c && *ran);
            match stalled.as_slice() {
                [] => (alone(e), None),
                [c] if another_ran(*c) || stolen_alone == Some(*c) => (StallKind::OneCpu, Some(*c)),
                _ => (StallKind::WholeMachine, None),
            }
        }
        None => {
            let late = SOURCES.iter().filter(|l| e.late(**l) > 0).count();
            match (stolen_alone, late) {
                (Some(c), _) => (StallKind::OneCpu, Some(c)),
                (None, 0 | 1) => (alone(e), None),
                _ => (StallKind::WholeMachine, None),
            }
        }
    };
    Classified { kind, cpu, steal }
}

/// The process that was late alone: the latest of them.
fn alone(e: &StallEvent) -> StallKind {
    let most = SOURCES
        .into_iter()
        .max_by_key(|l| e.late(*l))
        .unwrap_or(Loop::Plant);
    match most {
        Loop::Monitor => StallKind::SupervisorOnly,
        // The bridge is no source (no clock of its own in its row): never the latest.
        Loop::Estimator | Loop::Bridge => StallKind::EstimatorOnly,
        Loop::Plant | Loop::Controller => StallKind::PlantOnly,
    }
}

/// Steal time of every CPU at one instant (from /proc/stat, in ns).
#[derive(Clone, Debug, PartialEq)]
pub struct StealSample {
    pub at_ns: u64,
    pub steal_ns: Vec<u64>,
}

impl StealSample {
    /// The steal of each CPU from `self` to `later`, ns.
    pub fn delta(&self, later: &StealSample) -> Vec<u64> {
        self.steal_ns
            .iter()
            .zip(&later.steal_ns)
            .map(|(b, a)| a.saturating_sub(*b))
            .collect()
    }
}

/// Each CPU's steal time since boot, ns, in CPU order (the `cpuN` lines of /proc/stat, through
/// procfs); 0 for a CPU whose kernel reports none.
pub fn steal_per_cpu(stats: &procfs::KernelStats) -> Vec<u64> {
    stats
        .cpu_time
        .iter()
        .map(|c| c.steal_duration().map_or(0, |d| d.as_nanos() as u64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// Feeds `ms` milliseconds of 1 kHz ticks of the plant and the monitor (the monitor half a period
    /// after the plant) and 100 Hz wakes of the estimator, each late over `[from, to)` ms when its
    /// flag says so; returns every stall emitted.
    fn run(ms: u64, from: u64, to: u64, late: [bool; 3]) -> Vec<StallEvent> {
        let mut t = StallTracker::new(50);
        let mut out = Vec::new();
        let wake = |d: u64, s: Loop| {
            // `late` is [plant, monitor, estimator].
            let flag = match s {
                Loop::Plant => late[0],
                Loop::Monitor => late[1],
                Loop::Estimator => late[2],
                Loop::Controller | Loop::Bridge => false,
            };
            if flag && d >= from * MS && d < to * MS {
                to * MS + 100_000
            } else {
                d + 20_000
            }
        };
        let mut skip = PerLoop::<u64>::default();
        for k in 1..ms {
            for s in SOURCES {
                let d = match s {
                    Loop::Plant => k * MS,
                    Loop::Monitor => k * MS + MS / 2,
                    Loop::Estimator if k % 10 == 0 => k * MS + MS / 2,
                    Loop::Estimator | Loop::Controller | Loop::Bridge => continue,
                };
                // A late loop wakes once for the first deadline it missed; the others are skipped.
                if d < skip[s] {
                    continue;
                }
                let w = wake(d, s);
                if w - d > MS {
                    skip[s] = w;
                }
                let is_late = w - d >= 2 * MS;
                let got = match s {
                    Loop::Monitor => {
                        let own = is_late.then_some(Stall {
                            deadline_ns: d,
                            wake_ns: w,
                        });
                        t.on_monitor_tick(d, w, own, true)
                    }
                    _ => t.observe(s, d, w, is_late, true),
                };
                out.extend(got);
            }
        }
        out
    }

    fn only(v: &[StallEvent]) -> StallEvent {
        assert_eq!(v.len(), 1, "{v:?}");
        v[0]
    }

    const TWO_CPUS: Placement = Placement {
        loops: PerLoop([Some(1), Some(1), Some(0), Some(0), Some(1)]),
        sentinel: Some(0),
    };
    const ON_TIME: Seen = Seen {
        late_ns: 0,
        on_time: true,
    };
    const LATE: Seen = Seen {
        late_ns: 150 * MS,
        on_time: false,
    };

    #[test]
    fn a_stall_of_the_plants_cpu_is_one_stall_of_that_cpu() {
        // The plant and the monitor (CPU 1) late 150 ms together, the estimator (CPU 0) on time.
        let e = only(&run(1000, 300, 450, [true, true, false]));
        assert!(e.late(Loop::Plant) >= 149 * MS && e.late(Loop::Monitor) >= 149 * MS);
        assert_eq!(e.late(Loop::Estimator), 0);
        assert!(e.seen[Loop::Estimator].on_time);
        let c = classify(&e, &TWO_CPUS, ON_TIME, &[0, 0]);
        assert_eq!((c.kind, c.cpu), (StallKind::OneCpu, Some(1)));
        // With the hypervisor's steal of CPU 1, the same; the steal is reported.
        let c = classify(&e, &TWO_CPUS, ON_TIME, &[0, 150 * MS]);
        assert_eq!(
            (c.kind, c.cpu, c.steal),
            (StallKind::OneCpu, Some(1), Some((1, 150 * MS)))
        );
    }

    #[test]
    fn a_stall_of_the_estimators_cpu_is_a_stall_of_that_cpu_unless_the_sentinel_ran() {
        let e = only(&run(1000, 300, 450, [false, false, true]));
        assert!(e.late(Loop::Estimator) >= 140 * MS, "{e:?}");
        assert!(e.seen[Loop::Plant].on_time && e.seen[Loop::Monitor].on_time);
        let c = classify(&e, &TWO_CPUS, LATE, &[0, 0]);
        assert_eq!((c.kind, c.cpu), (StallKind::OneCpu, Some(0)));
        // The report thread on that CPU ran: the estimator alone (stopped).
        let c = classify(&e, &TWO_CPUS, ON_TIME, &[0, 0]);
        assert_eq!((c.kind, c.cpu), (StallKind::EstimatorOnly, None));
    }

    #[test]
    fn every_cpu_late_together_is_the_whole_machine() {
        let e = only(&run(1000, 300, 400, [true, true, true]));
        let c = classify(&e, &TWO_CPUS, LATE, &[0, 0]);
        assert_eq!(c.kind, StallKind::WholeMachine);
        // A VM paused whole: the steal of both CPUs says so even without the estimator's evidence.
        let mut short = only(&run(1000, 300, 306, [true, true, false]));
        short.seen[Loop::Estimator] = Seen::default();
        let c = classify(&short, &TWO_CPUS, Seen::default(), &[6 * MS, 6 * MS]);
        assert_eq!(c.kind, StallKind::WholeMachine);
    }

    #[test]
    fn a_process_group_stopped_a_moment_apart_is_still_the_whole_machine() {
        // SIGSTOP of the group: the monitor stops at 300 ms, the plant 2 ms later (it woke on time
        // twice more), the estimator with them; all resume at 400 ms.
        let mut t = StallTracker::new(50);
        let mut out = Vec::new();
        for k in 290..300u64 {
            t.observe(Loop::Plant, k * MS, k * MS + 20_000, false, true);
            out.extend(t.on_monitor_tick(k * MS + MS / 2, k * MS + MS / 2 + 20_000, None, true));
        }
        for k in [300u64, 301] {
            t.observe(Loop::Plant, k * MS, k * MS + 20_000, false, true);
        }
        let st = |d: u64, w: u64| Stall {
            deadline_ns: d,
            wake_ns: w,
        };
        out.extend(t.observe(Loop::Plant, 302 * MS, 400 * MS, true, true));
        out.extend(t.on_monitor_tick(
            300 * MS + MS / 2,
            400 * MS,
            Some(st(300 * MS + MS / 2, 400 * MS)),
            true,
        ));
        out.extend(t.observe(Loop::Estimator, 305 * MS, 401 * MS, true, true));
        for k in 401..460u64 {
            t.observe(Loop::Plant, k * MS, k * MS + 20_000, false, true);
            out.extend(t.on_monitor_tick(k * MS + MS / 2, k * MS + MS / 2 + 20_000, None, true));
        }
        let e = only(&out);
        assert!(!e.seen[Loop::Plant].on_time, "{e:?}");
        let c = classify(&e, &TWO_CPUS, LATE, &[0, 0]);
        assert_eq!(c.kind, StallKind::WholeMachine, "{e:?}");
    }

    #[test]
    fn one_late_loop_whose_cpu_ran_is_that_process_alone() {
        let e = only(&run(1000, 300, 350, [true, false, false]));
        let c = classify(&e, &TWO_CPUS, ON_TIME, &[0, 0]);
        assert_eq!(c.kind, StallKind::PlantOnly);
        let e = only(&run(1000, 300, 350, [false, true, false]));
        assert_eq!(
            classify(&e, &TWO_CPUS, ON_TIME, &[0, 0]).kind,
            StallKind::SupervisorOnly
        );
    }

    #[test]
    fn unpinned_loops_are_named_by_the_steal_time() {
        let free = Placement::default();
        let e = only(&run(1000, 300, 350, [true, true, false]));
        let c = classify(&e, &free, Seen::default(), &[0, 50 * MS]);
        assert_eq!((c.kind, c.cpu), (StallKind::OneCpu, Some(1)));
        let c = classify(&e, &free, Seen::default(), &[0, 0]);
        assert_eq!(c.kind, StallKind::WholeMachine);
    }

    #[test]
    fn two_stalls_apart_are_two_events_and_nothing_is_left_pending() {
        let v = run(2000, 300, 350, [true, true, false]);
        assert_eq!(v.len(), 1);
        let mut t = StallTracker::new(5);
        let st = |a: u64, b: u64| Stall {
            deadline_ns: a * MS,
            wake_ns: b * MS,
        };
        assert!(
            t.on_monitor_tick(100 * MS, 140 * MS, Some(st(100, 140)), true)
                .is_none()
        );
        // A plant stall that does not overlap closes the first one at once.
        let first = t
            .observe(Loop::Plant, 200 * MS, 230 * MS, true, true)
            .unwrap();
        assert_eq!(first.late(Loop::Monitor), 40 * MS);
        let mut second = None;
        for k in 0..10 {
            second = second.or(t.on_monitor_tick((231 + k) * MS, (231 + k) * MS, None, true));
        }
        assert_eq!(second.unwrap().late(Loop::Plant), 30 * MS);
        assert!(t.on_monitor_tick(300 * MS, 300 * MS, None, true).is_none());
        assert!(t.flush().is_none());
        // A stall the run ends on, before it settled, is flushed, once.
        t.observe(Loop::Plant, 400 * MS, 425 * MS, true, true);
        assert!(t.on_monitor_tick(426 * MS, 426 * MS, None, true).is_none());
        assert_eq!(t.flush().unwrap().late(Loop::Plant), 25 * MS);
        assert!(t.flush().is_none());
    }

    #[test]
    fn a_kinds_name_is_its_name_in_the_report() {
        for k in [
            StallKind::WholeMachine,
            StallKind::OneCpu,
            StallKind::PlantOnly,
            StallKind::SupervisorOnly,
            StallKind::EstimatorOnly,
        ] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
    }

    #[test]
    fn the_horizon_waits_for_every_loop_seen_and_for_the_open_stall() {
        let mut t = StallTracker::new(5);
        assert_eq!(
            t.horizon(7 * MS),
            7 * MS,
            "nothing seen: nothing to wait for"
        );
        t.observe(Loop::Plant, 100 * MS, 100 * MS, false, true);
        t.observe(Loop::Estimator, 95 * MS, 95 * MS, false, true);
        t.on_monitor_tick(101 * MS, 101 * MS, None, true);
        assert_eq!(
            t.horizon(101 * MS),
            95 * MS,
            "the estimator's newest wake-up"
        );
        // The plant is stopped: the horizon stays at its newest wake-up until it shows the stall.
        t.observe(Loop::Estimator, 105 * MS, 105 * MS, false, true);
        t.on_monitor_tick(180 * MS, 180 * MS, None, true);
        assert_eq!(t.horizon(180 * MS), 100 * MS);
        t.observe(Loop::Plant, 101 * MS, 200 * MS, true, true);
        t.observe(Loop::Estimator, 200 * MS, 200 * MS, false, true);
        t.on_monitor_tick(201 * MS, 201 * MS, None, true);
        assert_eq!(t.horizon(201 * MS), 101 * MS, "the open stall's start");
        let mut closed = None;
        for k in 2..10 {
            closed = closed.or(t.on_monitor_tick((200 + k) * MS, (200 + k) * MS, None, true));
            t.observe(Loop::Plant, (200 + k) * MS, (200 + k) * MS, false, true);
        }
        assert!(closed.is_some());
        assert_eq!(t.horizon(209 * MS), 200 * MS, "the estimator again");
        // A loop that exited holds nothing back, until it is seen again.
        t.forget(Loop::Estimator);
        assert_eq!(
            t.horizon(210 * MS),
            209 * MS,
            "the estimator holds it no more"
        );
        t.observe(Loop::Estimator, 210 * MS, 210 * MS, false, true);
        assert_eq!(t.horizon(211 * MS), 209 * MS);
        // A loop gone for longer than HORIZON_GONE_NS holds nothing back.
        let later = 211 * MS + HORIZON_GONE_NS;
        t.on_monitor_tick(later, later, None, true);
        assert_eq!(t.horizon(later), later);
    }

    #[test]
    fn the_on_time_ring_forgets_what_is_older_than_it() {
        let mut r = OnTime::default();
        r.mark(5 * MS);
        assert!(r.any_in(5 * MS, 5 * MS) && !r.any_in(6 * MS, 9 * MS));
        r.mark(5 * MS + SLOTS * MS);
        assert!(!r.any_in(5 * MS, 5 * MS + 10));
        assert!(r.any_in(5 * MS + SLOTS * MS, 5 * MS + SLOTS * MS));
        r.mark(4 * MS);
        assert!(!r.any_in(4 * MS, 4 * MS), "older than the ring: ignored");
    }

    #[test]
    fn steal_time_is_read_per_cpu() {
        let text = "cpu  1 2 3 4 5 6 7 8 0 0\ncpu0 1 0 0 0 0 0 0 3 0 0\n\
                    cpu1 1 0 0 0 0 0 0 100 0 0\nctxt 1\nbtime 0\nprocesses 1\n";
        let info = procfs::ExplicitSystemInfo {
            boot_time_secs: 0,
            ticks_per_second: 100,
            page_size: 4096,
            is_little_endian: true,
        };
        let stats =
            <procfs::KernelStats as procfs::FromBufReadSI>::from_buf_read(text.as_bytes(), &info)
                .unwrap();
        assert_eq!(steal_per_cpu(&stats), vec![30 * MS, 1000 * MS]);
        let a = StealSample {
            at_ns: 0,
            steal_ns: vec![30 * MS, 1000 * MS],
        };
        let b = StealSample {
            at_ns: 1,
            steal_ns: vec![30 * MS, 1030 * MS],
        };
        assert_eq!(a.delta(&b), vec![0, 30 * MS]);
    }
}
