//! The fault schedule, pure: which injected fault is due, and when a stopped process is continued.
//!
//! Times are on the stack's own clocks, never on wall-clock time read after a stall: a fault fires at
//! `at_s` of the monitor's executed ticks since arming, and a stop that lasts `for_s` is continued after
//! that long on the clock of the loop that detects it: the plant's executed ticks for the controller
//! (its command timeout), the monitor's for the plant and the estimator (hang detection). Then a stall
//! of the machine during the stop shortens neither the stop nor the detection.

use robot_config::{Fault, FaultKind, Process};

/// What the monitor must do now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultAction {
    Signal(Process, i32),
    NanCommands,
    /// Take this CPU for this long, ns (the supervisor's stealer of that CPU).
    Steal {
        cpu: usize,
        for_ns: u64,
    },
}

/// One scheduled fault and its progress.
#[derive(Clone, Debug, PartialEq)]
pub struct ScheduledFault {
    pub fault: Fault,
    pub at_tick: u64,
    /// Monitor tick at which it fired.
    pub fired_at_tick: Option<u64>,
    /// For a stop with a duration: the tick (on the detecting clock) at which to continue, and
    /// whether it was.
    resume: Option<Resume>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Resume {
    after_ticks: u64,
    on_plant_clock: bool,
    from: Option<u64>,
    done: bool,
}

/// The faults of a run, in firing order.
pub struct FaultSchedule {
    faults: Vec<ScheduledFault>,
}

impl FaultSchedule {
    /// `monitor_period_ns` and `plant_period_ns` turn seconds into ticks.
    pub fn new(faults: &[Fault], monitor_period_ns: u64, plant_period_ns: u64) -> Self {
        let ticks = |s: f64, p: u64| (s * 1e9 / p as f64).round() as u64;
        let mut v: Vec<ScheduledFault> = faults
            .iter()
            .map(|f| {
                let on_plant_clock = f.target == Some(Process::Controller);
                ScheduledFault {
                    fault: f.clone(),
                    at_tick: ticks(f.at_s, monitor_period_ns),
                    fired_at_tick: None,
                    resume: f
                        .for_s
                        .filter(|_| f.kind == FaultKind::Stop)
                        .map(|d| Resume {
                            after_ticks: ticks(
                                d,
                                if on_plant_clock {
                                    plant_period_ns
                                } else {
                                    monitor_period_ns
                                },
                            ),
                            on_plant_clock,
                            from: None,
                            done: false,
                        }),
                }
            })
            .collect();
        v.sort_by_key(|f| f.at_tick);
        FaultSchedule { faults: v }
    }

    /// At monitor tick `tick`, with the plant's newest executed tick `plant_tick`: calls `act` for
    /// every action due. Returns whether a fault fired (its onset).
    pub fn poll(&mut self, tick: u64, plant_tick: u64, mut act: impl FnMut(FaultAction)) -> bool {
        let mut fired = false;
        for f in &mut self.faults {
            if f.fired_at_tick.is_none() && tick >= f.at_tick {
                f.fired_at_tick = Some(tick);
                fired = true;
                match (f.fault.kind, f.fault.target) {
                    (FaultKind::Kill, Some(t)) => act(FaultAction::Signal(t, rt::sys::SIGKILL)),
                    (FaultKind::Stop, Some(t)) => act(FaultAction::Signal(t, rt::sys::SIGSTOP)),
                    (FaultKind::NanCommand, _) => act(FaultAction::NanCommands),
                    (FaultKind::Steal, _) => {
                        if let (Some(cpu), Some(d)) = (f.fault.cpu, f.fault.for_s) {
                            act(FaultAction::Steal {
                                cpu,
                                for_ns: (d * 1e9) as u64,
                            });
                        }
                    }
                    _ => {}
                }
                if let Some(r) = f.resume.as_mut() {
                    r.from = Some(if r.on_plant_clock { plant_tick } else { tick });
                }
            }
            if let (Some(r), Some(t)) = (f.resume.as_mut(), f.fault.target)
                && let Some(from) = r.from
                && !r.done
            {
                let now = if r.on_plant_clock { plant_tick } else { tick };
                if now.saturating_sub(from) >= r.after_ticks {
                    r.done = true;
                    act(FaultAction::Signal(t, rt::sys::SIGCONT));
                }
            }
        }
        fired
    }

    /// `p` exited: a stop of it that fired is over (its successor, if restarted, was never stopped).
    pub fn on_exit(&mut self, p: Process) {
        for f in &mut self.faults {
            if f.fault.target == Some(p)
                && f.fired_at_tick.is_some()
                && let Some(r) = f.resume.as_mut()
            {
                r.done = true;
            }
        }
    }

    pub fn faults(&self) -> &[ScheduledFault] {
        &self.faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: FaultKind, target: Option<Process>, at_s: f64, for_s: Option<f64>) -> Fault {
        Fault {
            at_s,
            kind,
            target,
            cpu: None,
            for_s,
        }
    }

    #[test]
    fn faults_fire_in_order_on_monitor_ticks() {
        let mut s = FaultSchedule::new(
            &[
                fault(FaultKind::NanCommand, None, 3.0, None),
                fault(FaultKind::Kill, Some(Process::Plant), 2.0, None),
            ],
            1_000_000,
            1_000_000,
        );
        let mut got = Vec::new();
        assert!(!s.poll(1999, 0, |a| got.push(a)));
        assert!(s.poll(2000, 0, |a| got.push(a)));
        assert!(!s.poll(2500, 0, |a| got.push(a)));
        assert!(s.poll(3000, 0, |a| got.push(a)));
        assert_eq!(
            got,
            vec![
                FaultAction::Signal(Process::Plant, rt::sys::SIGKILL),
                FaultAction::NanCommands
            ]
        );
        assert_eq!(s.faults()[0].fired_at_tick, Some(2000));
        assert!(s.faults().iter().all(|f| f.fired_at_tick.is_some()));
    }

    #[test]
    fn a_controller_stop_lasts_its_duration_in_plant_ticks() {
        let mut s = FaultSchedule::new(
            &[fault(
                FaultKind::Stop,
                Some(Process::Controller),
                2.0,
                Some(0.03),
            )],
            1_000_000,
            1_000_000,
        );
        let mut got = Vec::new();
        s.poll(2000, 1990, |a| got.push(a));
        assert_eq!(
            got,
            vec![FaultAction::Signal(Process::Controller, rt::sys::SIGSTOP)]
        );
        // 100 monitor ticks pass but the plant was stalled: only 29 plant ticks. Not yet.
        s.poll(2100, 2019, |a| got.push(a));
        assert_eq!(got.len(), 1);
        s.poll(2101, 2020, |a| got.push(a));
        assert_eq!(
            got[1],
            FaultAction::Signal(Process::Controller, rt::sys::SIGCONT)
        );
        s.poll(2200, 2200, |a| got.push(a));
        assert_eq!(got.len(), 2);
    }

    #[test]
    fn a_stopped_process_that_exits_is_not_continued() {
        let mut s = FaultSchedule::new(
            &[fault(
                FaultKind::Stop,
                Some(Process::Estimator),
                1.0,
                Some(2.0),
            )],
            1_000_000,
            1_000_000,
        );
        let mut got = Vec::new();
        s.poll(1000, 1000, |a| got.push(a));
        s.on_exit(Process::Estimator);
        s.poll(3000, 3000, |a| got.push(a));
        assert_eq!(
            got,
            vec![FaultAction::Signal(Process::Estimator, rt::sys::SIGSTOP)]
        );
    }

    #[test]
    fn a_steal_fires_once_with_its_cpu_and_duration() {
        let mut f = fault(FaultKind::Steal, None, 1.0, Some(0.25));
        f.cpu = Some(1);
        let mut s = FaultSchedule::new(&[f], 1_000_000, 1_000_000);
        let mut got = Vec::new();
        s.poll(1000, 1000, |a| got.push(a));
        s.poll(1300, 1300, |a| got.push(a));
        assert_eq!(
            got,
            vec![FaultAction::Steal {
                cpu: 1,
                for_ns: 250_000_000
            }]
        );
    }

    #[test]
    fn a_plant_stop_lasts_its_duration_in_monitor_ticks() {
        let mut s = FaultSchedule::new(
            &[fault(FaultKind::Stop, Some(Process::Plant), 1.0, Some(0.1))],
            1_000_000,
            1_000_000,
        );
        let mut got = Vec::new();
        s.poll(1000, 1000, |a| got.push(a));
        s.poll(1099, 1000, |a| got.push(a));
        assert_eq!(got.len(), 1);
        s.poll(1100, 1000, |a| got.push(a));
        assert_eq!(
            got[1],
            FaultAction::Signal(Process::Plant, rt::sys::SIGCONT)
        );
    }
}
