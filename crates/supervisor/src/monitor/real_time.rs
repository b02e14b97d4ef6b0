//! How fast the stack really runs, pure, over a sliding window of `safety.real_time_window_ms`: the
//! plant and the monitor that watches it, each judged against the other (their executed ticks times
//! their periods), which share a CPU (`realtime.auto_placement`):
//! - the plant's real-time factor, its time against the monitor's: a plant stopped 50 of every
//!   60 ms, or throttled by a CPU quota, falls behind its watcher;
//! - the monitor's real-time factor, its time against the plant's: a monitor stopped 70 of every
//!   75 ms watched a plant that ran on.
//!
//! A stall of their CPU or of the whole machine pauses both, harms nothing under
//! `timing.overrun = "pause"` (the robot waits with its controller) and is the stalls' to report, not
//! a fault of either: so it is counted against neither, however much of a window it takes (a host
//! that took 52 % of the control CPU for a second had the monitor, judged against wall-clock time
//! then, stop a nominal run). Under `pause` a stall trips no deadline, by design; this is what still
//! notices a plant or a monitor slowed to a crawl, which no stall alone betrays. Below
//! `safety.real_time_warning` a warning (once, re-armed when it recovers); below
//! `safety.real_time_stop` a safe stop. Fixed-size and allocation-free (the monitor calls it every
//! tick); the clock is an argument.

use robot_config::Config;
use robot_config::units::ms_to_ns;

/// Samples kept: one every window / `STEPS`, so the window slides in steps of 5 % of it.
const STEPS: usize = 20;
const SLOTS: usize = STEPS + 2;

/// What is judged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Judged {
    /// The plant's real-time factor.
    Plant,
    /// The monitor's real-time factor.
    Monitor,
}

impl Judged {
    const ALL: [Judged; 2] = [Judged::Plant, Judged::Monitor];

    /// Its key in events.jsonl.
    pub fn key(self) -> &'static str {
        match self {
            Judged::Plant => "real_time_factor",
            Judged::Monitor => "monitor_real_time_factor",
        }
    }

    /// As the report and the lines name it.
    pub fn name(self) -> &'static str {
        match self {
            Judged::Plant => "the plant's real-time factor",
            Judged::Monitor => "the monitor's real-time factor",
        }
    }
}

/// A verdict of one window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// Below the warning level (said once until it recovers).
    Warning {
        judged: Judged,
        factor: f64,
        level: f64,
    },
    /// Below the stop level: a safe stop.
    Stop {
        judged: Judged,
        factor: f64,
        limit: f64,
    },
}

impl Verdict {
    /// What was judged, its factor, and the level or limit it fell below.
    pub fn parts(self) -> (Judged, f64, f64) {
        match self {
            Verdict::Warning {
                judged,
                factor,
                level,
            } => (judged, factor, level),
            Verdict::Stop {
                judged,
                factor,
                limit,
            } => (judged, factor, limit),
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Sample {
    wall_ns: u64,
    /// Ticks executed, each its loop's period: [plant, monitor].
    ticks: [u64; 2],
}

/// The loops' indices in a sample.
const PLANT: usize = 0;
const MONITOR: usize = 1;

/// The judge of both.
#[derive(Clone, Debug)]
pub struct RealTimeJudge {
    window_ns: u64,
    step_ns: u64,
    periods_ns: [u64; 2],
    warning: f64,
    stop: f64,
    slots: [Sample; SLOTS],
    /// Samples held, and where the newest is.
    len: usize,
    newest: usize,
    warned: [bool; 2],
    /// The lowest factor of a full window so far, and the whole run's.
    pub worst: [f64; 2],
    first: Option<Sample>,
    last: Sample,
}

impl RealTimeJudge {
    /// The judge of a run of `cfg` whose monitor ticks every `monitor_period_ns`.
    pub fn new(cfg: &Config, monitor_period_ns: u64) -> Self {
        let window_ns = ms_to_ns(cfg.safety.real_time_window_ms).max(1);
        RealTimeJudge {
            window_ns,
            step_ns: (window_ns / STEPS as u64).max(1),
            periods_ns: [cfg.timing.period_ns(), monitor_period_ns],
            warning: cfg.safety.real_time_warning,
            stop: cfg.safety.real_time_stop,
            slots: [Sample::default(); SLOTS],
            len: 0,
            newest: 0,
            warned: [false; 2],
            worst: [1.0; 2],
            first: None,
            last: Sample::default(),
        }
    }

    /// One monitor tick at `now_ns`, with the plant's and the monitor's executed ticks so far: the
    /// verdict of the window that ended, if one did and says something (a stop before a warning).
    pub fn on_tick(&mut self, now_ns: u64, ticks: [u64; 2]) -> Option<Verdict> {
        let s = Sample {
            wall_ns: now_ns,
            ticks,
        };
        self.first.get_or_insert(s);
        self.last = s;
        if self.len > 0 && now_ns < self.slots[self.newest].wall_ns + self.step_ns {
            return None;
        }
        self.push(s);
        let then = self.window_start(now_ns)?;
        let mut verdict = None;
        for j in Judged::ALL {
            let i = j as usize;
            let Some(f) = self.judged(then, s, j) else {
                continue;
            };
            self.worst[i] = self.worst[i].min(f);
            if f < self.stop {
                return Some(Verdict::Stop {
                    judged: j,
                    factor: f,
                    limit: self.stop,
                });
            }
            if f < self.warning {
                // One verdict per step: a second loop's warning waits for the next step.
                if !self.warned[i] && verdict.is_none() {
                    self.warned[i] = true;
                    verdict = Some(Verdict::Warning {
                        judged: j,
                        factor: f,
                        level: self.warning,
                    });
                }
            } else {
                self.warned[i] = false;
            }
        }
        verdict
    }

    /// Over the whole run so far: [plant's real-time factor, monitor's] (1 where it could not be
    /// judged).
    pub fn overall(&self) -> [f64; 2] {
        match self.first {
            Some(first) if self.last.wall_ns > first.wall_ns => {
                Judged::ALL.map(|j| self.judged(first, self.last, j).unwrap_or(1.0))
            }
            _ => [1.0; 2],
        }
    }

    /// What `j` ran at between `then` and `now`, against the other loop (None: the other did not
    /// run, and its own limits judge it; see the module's doc).
    fn judged(&self, then: Sample, now: Sample, j: Judged) -> Option<f64> {
        let (own, other) = match j {
            Judged::Plant => (PLANT, MONITOR),
            Judged::Monitor => (MONITOR, PLANT),
        };
        let other = self.ran_ns(then, now, other);
        (other > 0.0).then(|| self.ran_ns(then, now, own) / other)
    }

    /// The time loop `i` executed between `then` and `now`: its ticks times its period, ns.
    fn ran_ns(&self, then: Sample, now: Sample, i: usize) -> f64 {
        now.ticks[i].saturating_sub(then.ticks[i]) as f64 * self.periods_ns[i] as f64
    }

    fn push(&mut self, s: Sample) {
        self.newest = (self.newest + 1) % SLOTS;
        self.slots[self.newest] = s;
        self.len = (self.len + 1).min(SLOTS);
    }

    /// The newest sample at least a window before `now_ns` (None: the run is younger than one).
    fn window_start(&self, now_ns: u64) -> Option<Sample> {
        (1..self.len)
            .map(|back| self.slots[(self.newest + SLOTS - back) % SLOTS])
            .find(|s| s.wall_ns + self.window_ns <= now_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn judge() -> RealTimeJudge {
        RealTimeJudge::new(&Config::default(), MS)
    }

    /// Feeds `ms` of 1 ms monitor ticks from `t` where the plant runs `plant_runs(t)`; every
    /// verdict.
    fn run(
        j: &mut RealTimeJudge,
        t: &mut u64,
        ticks: &mut [u64; 2],
        ms: u64,
        plant_runs: impl Fn(u64) -> bool,
    ) -> Vec<Verdict> {
        let mut out = Vec::new();
        for _ in 0..ms {
            *t += MS;
            ticks[MONITOR] += 1;
            if plant_runs(*t / MS) {
                ticks[PLANT] += 1;
            }
            out.extend(j.on_tick(*t, *ticks));
        }
        out
    }

    #[test]
    fn a_plant_in_real_time_says_nothing_and_its_factor_is_one() {
        let mut j = judge();
        let (mut t, mut k) = (0, [0, 0]);
        assert!(run(&mut j, &mut t, &mut k, 5000, |_| true).is_empty());
        let [plant, monitor] = j.overall();
        assert!((plant - 1.0).abs() < 1e-3 && (monitor - 1.0).abs() < 1e-3);
        assert!(j.worst[0] > 0.99, "{:?}", j.worst);
    }

    #[test]
    fn a_plant_stopped_50_of_every_60_ms_is_stopped_within_a_window() {
        let mut j = judge();
        let (mut t, mut k) = (0, [0, 0]);
        run(&mut j, &mut t, &mut k, 2000, |_| true);
        let v = run(&mut j, &mut t, &mut k, 4000, |ms| ms % 60 >= 50);
        let stop = v.iter().position(|v| matches!(v, Verdict::Stop { .. }));
        let Some(at) = stop else {
            panic!("no stop: {v:?}")
        };
        assert!(matches!(
            v[at],
            Verdict::Stop { judged: Judged::Plant, factor, limit: 0.5 } if factor < 0.5
        ));
        // A warning came first, as the window filled with the slow ticks.
        assert!(
            matches!(
                v[0],
                Verdict::Warning {
                    judged: Judged::Plant,
                    ..
                }
            ),
            "{v:?}"
        );
    }

    /// The control CPU (or the whole machine) stops `stall_ms` at 2 s (the plant and the monitor
    /// pause, and each then skips the ticks it missed: one tick of each after it), and runs on 3 s:
    /// the verdicts, and the judge.
    fn stall_of_the_control_cpu(stall_ms: u64) -> (Vec<Verdict>, RealTimeJudge) {
        let mut j = judge();
        let (mut t, mut k) = (0, [0, 0]);
        run(&mut j, &mut t, &mut k, 2000, |_| true);
        t += stall_ms * MS;
        let mut v: Vec<Verdict> = j.on_tick(t, [k[0] + 1, k[1] + 1]).into_iter().collect();
        k = [k[0] + 1, k[1] + 1];
        v.extend(run(&mut j, &mut t, &mut k, 3000, |_| true));
        (v, j)
    }

    /// A stall of the control CPU or of the whole machine pauses the plant and the monitor together:
    /// neither loop is at fault, and nothing is said (the stall is reported as a stall), whatever its
    /// length within a window. 600 ms of a second is the CI run of c59f066, whose host took 52 % of
    /// the control CPU for a second while the estimator's ran on.
    #[test]
    fn a_stall_of_the_control_cpu_or_the_whole_machine_says_nothing() {
        for stall_ms in [300, 600, 900] {
            let (v, j) = stall_of_the_control_cpu(stall_ms);
            assert!(v.is_empty(), "{stall_ms} ms: {v:?}");
            assert!(j.worst[0] > 0.99 && j.worst[1] > 0.99, "{:?}", j.worst);
        }
    }

    /// A monitor starved while the plant runs on: 300 ms lost in a second warns once, not once per
    /// window step.
    #[test]
    fn a_300_ms_starved_monitor_warns_once_and_does_not_stop() {
        let mut j = judge();
        let (mut t, mut k) = (0, [0, 0]);
        run(&mut j, &mut t, &mut k, 2000, |_| true);
        // The monitor does not run 300 ms; the plant ticks on meanwhile.
        t += 300 * MS;
        let mut v: Vec<Verdict> = j.on_tick(t, [k[0] + 300, k[1] + 1]).into_iter().collect();
        k = [k[0] + 300, k[1] + 1];
        v.extend(run(&mut j, &mut t, &mut k, 3000, |_| true));
        assert!(
            !v.iter().any(|v| matches!(v, Verdict::Stop { .. })),
            "{v:?}"
        );
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            matches!(
                v[0],
                Verdict::Warning {
                    judged: Judged::Monitor,
                    ..
                }
            ),
            "{v:?}"
        );
        assert!(j.worst[1] < 0.75 && j.worst[1] > 0.65, "{:?}", j.worst);
        assert!(
            j.worst[0] > 0.99,
            "the plant ran on, ahead of its monitor: {:?}",
            j.worst
        );
    }

    #[test]
    fn a_monitor_that_runs_5_of_every_75_ms_is_stopped() {
        let mut j = judge();
        let (mut t, mut monitor) = (0u64, 0u64);
        let mut v = Vec::new();
        for _ in 0..80 {
            // Stopped 70 ms; then 5 ticks on time. The plant runs on in real time meanwhile.
            t += 70 * MS;
            for _ in 0..5 {
                t += MS;
                monitor += 1;
                v.extend(j.on_tick(t, [t / MS, monitor]));
            }
        }
        assert!(
            v.iter().any(|v| matches!(
                v,
                Verdict::Stop {
                    judged: Judged::Monitor,
                    ..
                }
            )),
            "{v:?}"
        );
    }

    #[test]
    fn a_zero_stop_level_never_stops() {
        let mut cfg = Config::default();
        cfg.safety.real_time_stop = 0.0;
        let mut j = RealTimeJudge::new(&cfg, MS);
        let (mut t, mut k) = (0, [0, 0]);
        let v = run(&mut j, &mut t, &mut k, 5000, |ms| ms % 10 == 0);
        assert!(
            !v.iter().any(|v| matches!(v, Verdict::Stop { .. })),
            "{v:?}"
        );
    }
}
