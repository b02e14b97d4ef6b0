//! The supervisor's 1 kHz monitor: wires the pure parts (fault schedule, child health, restart
//! budget, stall tracker, phase machine, telemetry observer) to the ports and the children, one
//! executed tick at a time. Every timeout counts executed ticks, so a stall of the whole machine
//! trips nothing. Allocation-free in the loop: an estimator restart is started by the restart thread
//! ([`Restarter`]), off this one.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};

pub mod exits;
pub mod fault_schedule;
pub mod metrics;
pub mod observer;
pub(crate) mod outbox;
pub mod phase;
pub mod real_time;
pub mod restart;
pub mod stall;

use ipc_types::{Loop, MONITOR_PERIOD_NS, PerProcess, Versioned};
use robot_config::processes::{Exhausted, OnDeath, OnHang, Resume, spec};
use robot_config::units::{ns_to_ms, ns_to_s, s_to_ns};
use robot_config::{Config, Process};
use rt::child::{ResumeEstimate, ResumePoint};
use rt::schedule::Watched;
use rt::steal::Stealer;
use triggers::{StopReason, Trip};

use crate::launch::LaunchError;
use crate::launch::children::Children;
use crate::launch::launcher::Restarter;
use crate::record::{Rec, RecordLink};
use crate::stack::hang_limits;
use crate::stack::health::ChildHealth;
use crate::stack::ports::{Ports, drain_heartbeats};
use exits::{ExitCause, Sent, exit_cause};
use fault_schedule::{FaultAction, FaultSchedule};
use metrics::{HistogramSet, Metric};
use observer::Observer;
use outbox::{Decision, Event, ShutdownWhy, Status, ToReporter};
use phase::{Phase, PhaseAction, PhaseInputs};
use real_time::{RealTimeJudge, Verdict};
use restart::{Backoff, RestartBudget};
use stall::{LATE_NS, StallEvent, StallTracker};

/// Monitor ticks a stall of the monitor waits for the plant's state that shows the same stall.
const STALL_SETTLE_TICKS: u32 = 50;

/// The trigger that stopped the run, and when.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SafeStop {
    pub(crate) trip: Trip,
    pub(crate) at_ns: u64,
    pub(crate) onset_ns: Option<u64>,
    /// Onset to trigger, in ticks of the detecting loop.
    pub(crate) detection_ticks: Option<u64>,
}

/// One death of a process its row restarts, and the degraded window that followed (the monitor's
/// record: plain data, allocation-free; the report's `RestartRecord` is made from it).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Restart {
    pub(crate) process: Process,
    pub(crate) died_ns: u64,
    /// When the new process's first output came (the estimator's profile; None: never).
    pub(crate) back_ns: Option<u64>,
    pub(crate) cause: ExitCause,
}

/// What the monitor records of the run as it goes: the report's facts that are not histograms,
/// counts or health, one struct that the report takes whole (`report::assemble::Finished`).
#[derive(Debug)]
pub(crate) struct RunRecords {
    /// The trigger that stopped the run, if one did.
    pub(crate) safe_stop: Option<SafeStop>,
    /// Whether the run ended on an interrupt (Ctrl-C, TERM) while it ran.
    pub(crate) interrupted: bool,
    /// Every death of a process its row restarts; each process's newest is degraded until its
    /// successor's first output.
    pub(crate) restarts: Vec<Restart>,
    /// Restarts that could not be started (fork or exec failed).
    pub(crate) restart_failures: u32,
    /// The processes whose restart budget was spent and that the run went on without (their row's
    /// `Exhausted::RunOn`: the bridge).
    pub(crate) given_up: Vec<Process>,
    /// The children still running when the shutdown's wait ran out, killed then.
    pub(crate) forced_stop: PerProcess<bool>,
    /// The supervisor's own error that ended the run after arming, if one did.
    pub(crate) internal_error: Option<LaunchError>,
}

impl Default for RunRecords {
    fn default() -> Self {
        RunRecords {
            safe_stop: None,
            interrupted: false,
            restarts: Vec::with_capacity(64),
            restart_failures: 0,
            given_up: Vec::with_capacity(Process::COUNT),
            forced_stop: PerProcess::default(),
            internal_error: None,
        }
    }
}

/// The channels to the report thread.
pub(crate) struct ReportLink {
    pub(crate) to: SyncSender<ToReporter>,
    pub(crate) empty: Receiver<Box<HistogramSet>>,
    /// The monitor's executed ticks, for the service manager's watchdog (a store: no lock).
    pub(crate) progress: Arc<std::sync::atomic::AtomicU64>,
    /// The stall tracker's horizon (`StallTracker::horizon`), stored after every pass's messages
    /// are sent (a release store: no lock), so the report thread says its lines in event order.
    pub(crate) horizon: Arc<std::sync::atomic::AtomicU64>,
}

pub(crate) struct Monitor<'a> {
    pub(crate) cfg: &'a Config,
    pub(crate) ports: Ports,
    pub(crate) children: Children,
    pub(crate) restarter: Restarter,
    /// A restart was asked for (of this process) and is not there yet.
    restart_pending: Option<Process>,
    /// A restart to ask for (of this process) once the back-off is over (monotonic ns).
    restart_due: PerProcess<Option<u64>>,
    backoff: PerProcess<Backoff>,
    /// The plant's and the monitor's real-time factors.
    pub(crate) real_time: RealTimeJudge,
    pub(crate) health: PerProcess<ChildHealth>,
    /// The fatal signal the monitor last sent each child, and why (to say who ended it).
    sent: PerProcess<Option<Sent>>,
    /// The stealers of the `steal:cpuN` faults, one per CPU.
    stealers: Vec<Stealer>,
    pub(crate) obs: Observer,
    pub(crate) faults: FaultSchedule,
    stalls: StallTracker,
    restarts: PerProcess<RestartBudget>,
    phase: Phase,
    /// What the run leaves for its report, taken whole when the monitor ends.
    pub(crate) records: RunRecords,
    pub(crate) armed_ns: u64,
    end_ns: u64,
    /// Executed monitor ticks since arming, and the plant's newest executed tick.
    tick: u64,
    plant_tick: u64,
    inject_nan: bool,
    /// When an injected fault stopped each child (SIGSTOP), and continued it (SIGCONT), ns.
    fault_stops: PerProcess<Option<(u64, Option<u64>)>>,
    /// The newest fault's onset: (ns, monitor tick).
    onset: Option<(u64, u64)>,
    degraded: PerProcess<bool>,
    interrupted: Arc<AtomicBool>,
    pub(crate) report: ReportLink,
    pub(crate) record: RecordLink,
}

impl<'a> Monitor<'a> {
    /// A monitor armed at `armed_ns`, running for `duration_s` of wall-clock time.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        cfg: &'a Config,
        ports: Ports,
        children: Children,
        restarter: Restarter,
        health: PerProcess<ChildHealth>,
        stealers: Vec<Stealer>,
        armed_ns: u64,
        duration_s: f64,
        interrupted: Arc<AtomicBool>,
        (report, record): (ReportLink, RecordLink),
    ) -> Self {
        let mut health = health;
        for (_, h) in health.iter_mut() {
            h.rearm();
        }
        let mut obs = Observer::new(cfg);
        obs.interval.start_ns = armed_ns;
        Monitor {
            cfg,
            ports,
            children,
            restarter,
            restart_pending: None,
            restart_due: PerProcess::default(),
            backoff: PerProcess::default(),
            real_time: RealTimeJudge::new(cfg, MONITOR_PERIOD_NS),
            health,
            sent: PerProcess::default(),
            stealers,
            obs,
            faults: FaultSchedule::new(
                &cfg.faults.inject,
                MONITOR_PERIOD_NS,
                cfg.timing.period_ns(),
            ),
            stalls: StallTracker::new(STALL_SETTLE_TICKS),
            restarts: PerProcess::from_fn(|p| RestartBudget::of_row(cfg, p)),
            phase: Phase::Running,
            records: RunRecords::default(),
            armed_ns,
            end_ns: armed_ns.saturating_add(s_to_ns(duration_s)),
            tick: 0,
            plant_tick: 0,
            inject_nan: false,
            fault_stops: PerProcess::default(),
            onset: None,
            degraded: PerProcess::default(),
            interrupted,
            report,
            record,
        }
    }

    /// One pass: a periodic tick (`w.tick`), a child's exit (`w.readable`: its pidfd), or both.
    pub(crate) fn on_wake(&mut self, w: Watched, now: u64) -> ControlFlow<()> {
        let periodic = w.tick.is_some();
        if let Some(t) = w.tick {
            self.tick += 1;
            self.report.progress.store(self.tick, Ordering::Relaxed);
            for (_, h) in self.health.iter_mut() {
                h.tick();
            }
            let own = t.stall(MONITOR_PERIOD_NS);
            let running = self.phase == Phase::Running;
            if let Some(e) = self
                .stalls
                .on_monitor_tick(t.deadline_ns, t.wake_ns(), own, running)
            {
                self.on_stall(e);
            }
        }
        self.inject_faults(now);
        let mut trip = self.drain_telemetry(now);
        if !matches!(self.phase, Phase::ShuttingDown { .. }) {
            trip = trip.or(self.process_faults(now, w.readable));
        }
        // The plant braked by itself (invalid command, lost heartbeat, out of workspace) while we ran.
        if self.phase == Phase::Running && trip.is_none() {
            trip = triggers::plant_braked_on_its_own(
                self.obs.plant_brake_cause,
                self.obs.control.sim_time_s,
            );
        }
        if periodic && self.phase == Phase::Running {
            trip = trip.or(self.judge_real_time(now));
        }
        let flow = self.decide(trip, now, w.readable);
        self.ports.publish(self.phase.mode(), self.inject_nan, now);
        if periodic && self.tick.is_multiple_of(1000) {
            self.status(now);
        }
        let horizon = self.stalls.horizon(now);
        self.report.horizon.store(horizon, Ordering::Release);
        flow
    }

    /// The triggers' warnings and missed-command streaks, to the report thread.
    fn forward_notices(&mut self, now: u64) {
        while let Some(n) = self.obs.safety.take_notice() {
            let _ = self
                .report
                .to
                .try_send(ToReporter::Event(now, Event::Notice(n)));
        }
    }

    /// The plant's and the monitor's real-time factors (each against the other) over the newest
    /// window: a warning to the report thread, or the trip of a stop.
    fn judge_real_time(&mut self, now: u64) -> Option<Trip> {
        match self.real_time.on_tick(now, [self.plant_tick, self.tick])? {
            v @ Verdict::Warning { .. } => {
                let _ = self
                    .report
                    .to
                    .try_send(ToReporter::Event(now, Event::RealTime(v)));
                None
            }
            Verdict::Stop {
                judged,
                factor,
                limit,
            } => Some(match judged {
                real_time::Judged::Plant => {
                    Trip::of(StopReason::RealTimeFactorLow, Process::Plant).values(factor, limit)
                }
                real_time::Judged::Monitor => {
                    Trip::new(StopReason::MonitorStarved).values(factor, limit)
                }
            }),
        }
    }

    fn on_stall(&mut self, mut e: StallEvent) {
        e.injected = injected_over(&self.fault_stops, &e);
        if e.injected.is_none() {
            self.obs.record(Metric::HostStall, e.length_ns());
        }
        let _ = self.report.to.try_send(ToReporter::Stall(e));
    }

    /// Faults due now, through real paths.
    fn inject_faults(&mut self, now: u64) {
        let children = &self.children;
        let nan = &mut self.inject_nan;
        let sent = &mut self.sent;
        let stealers = &self.stealers;
        let stops = &mut self.fault_stops;
        let to = &self.report.to;
        let fired = self.faults.poll(self.tick, self.plant_tick, |a| {
            // The event first: a steal of this CPU holds the monitor until it ends.
            let _ = to.try_send(ToReporter::Event(now, Event::FaultFired(a)));
            match a {
                FaultAction::Signal(p, sig) => {
                    if sig == rt::sys::SIGKILL {
                        sent[p] = Some(Sent::Fault);
                    }
                    if sig == rt::sys::SIGSTOP {
                        stops[p] = Some((now, None));
                    } else if let (true, Some((at, None))) = (sig == rt::sys::SIGCONT, stops[p]) {
                        stops[p] = Some((at, Some(now)));
                    }
                    children.signal(p, sig)
                }
                FaultAction::NanCommands => *nan = true,
                FaultAction::Steal { cpu, for_ns } => {
                    if let Some(s) = stealers.iter().find(|s| s.cpu() == cpu) {
                        s.fire(for_ns);
                    }
                }
            }
        });
        if fired {
            self.onset = Some((now, self.tick));
        }
    }

    /// Heartbeats, states, commands and profiles; the first data trigger, if any.
    fn drain_telemetry(&mut self, now: u64) -> Option<Trip> {
        let record = &mut self.record;
        let mut heard = PerProcess::<bool>::default();
        drain_heartbeats(&self.ports, &mut self.health, |p, h| {
            heard[p] = true;
            record.record(Rec::Heartbeat(now, p, *h))
        });
        // A restarted process that publishes nothing but its heartbeat is back at its first one.
        for p in Process::ALL {
            let restarting = self.restart_pending == Some(p) || self.restart_due[p].is_some();
            if heard[p] && !spec(p).publishes_output() && !restarting {
                self.came_back(p, now);
            }
        }
        let trip = self.drain_states(now);
        trip.or(self.drain_commands(now))
            .or(self.drain_profiles(now))
    }

    /// A wake-up of loop `l` for `deadline_ns` at `wake_ns`, to the stall tracker.
    fn observe(&mut self, l: Loop, deadline_ns: u64, wake_ns: u64, late: bool) {
        let running = self.phase == Phase::Running;
        if let Some(e) = self.stalls.observe(l, deadline_ns, wake_ns, late, running) {
            self.on_stall(e);
        }
    }

    /// The plant's states: its output, its stalls, the observer's triggers.
    fn drain_states(&mut self, now: u64) -> Option<Trip> {
        let (mut trip, period) = (None, self.cfg.timing.period_ns());
        while let Some(st) = rt::ipc::receive(&self.ports.states) {
            if st.check_version().is_err() {
                self.obs.counts.version_mismatches += 1;
                let (got, ours) = (
                    st.protocol_version as f64,
                    ipc_types::PROTOCOL_VERSION as f64,
                );
                let t = Trip::of(StopReason::ProtocolMismatch, Process::Plant).values(got, ours);
                trip = trip.or(Some(t));
                continue;
            }
            self.health[Process::Plant].on_output();
            self.plant_tick = st.seq;
            // The state of seq 0 is published at arming, not at a tick.
            if st.seq > 0 {
                let late = stall::of_plant_state(&st, period).is_some();
                self.observe(Loop::Plant, st.tick_ns, st.wake_ns, late);
            }
            self.record.record(Rec::State(now, st));
            trip = trip.or(self.obs.on_state(&st));
            self.forward_notices(now);
        }
        trip
    }

    /// The controller's commands: the observer's triggers.
    fn drain_commands(&mut self, now: u64) -> Option<Trip> {
        let mut trip = None;
        while let Some(c) = rt::ipc::receive(&self.ports.commands) {
            if c.check_version().is_err() {
                self.obs.counts.version_mismatches += 1;
                continue;
            }
            self.record.record(Rec::Command(now, c));
            trip = trip.or(self.obs.on_command(&c));
            self.forward_notices(now);
        }
        trip
    }

    /// The estimator's profiles: the end of a degraded window, its stalls, the observer's checks.
    fn drain_profiles(&mut self, now: u64) -> Option<Trip> {
        let mut trip = None;
        while let Some(p) = rt::ipc::receive(&self.ports.profiles) {
            if p.check_version().is_err() {
                self.obs.counts.version_mismatches += 1;
                continue;
            }
            self.came_back(Process::Estimator, now);
            // Stand-by profiles carry no tick: they are not timed.
            if p.tick_ns != 0 {
                let late = p.wake_ns.saturating_sub(p.tick_ns) >= LATE_NS;
                self.observe(Loop::Estimator, p.tick_ns, p.wake_ns, late);
            }
            self.record.record(Rec::Profile(now, p));
            trip = trip.or(self.obs.on_profile(&p));
        }
        trip
    }

    /// Exits (we are the parent: reaped at once) and hangs.
    fn process_faults(&mut self, now: u64, readable: bool) -> Option<Trip> {
        let mut trip = self.take_restarted(now);
        self.ask_due_restart(now);
        for p in Process::ALL {
            if let Some(st) = self.children.reap_on_wake(p, readable) {
                let cause = exit_cause(st, self.sent[p].take(), self.health[p].last);
                self.faults.on_exit(p);
                self.stalls.forget(Loop::of(p));
                let _ = self
                    .report
                    .to
                    .try_send(ToReporter::Event(now, Event::ChildExited(p, st, cause)));
                let ending = trip.is_some();
                trip = trip.or(self.on_child_exit(p, now, ending, cause));
            }
        }
        for p in Process::ALL {
            if self.children.pid(p).is_none() {
                continue;
            }
            let Some(silence) = self.health[p].hung(spec(p).output_watched) else {
                continue;
            };
            let ms = |t: u64| ns_to_ms(t * MONITOR_PERIOD_NS);
            let (silent_ms, limit_ms) = (ms(silence.ticks), ms(silence.limit));
            match spec(p).policy.on_hang {
                // Killed; its death is handled when it is reaped (the estimator: restarted).
                OnHang::Kill => {
                    self.children.signal(p, rt::sys::SIGKILL);
                    self.sent[p] = Some(Sent::Hung {
                        silent_ms,
                        limit_ms,
                    });
                    self.health[p].watched = false;
                    let hung = Event::KilledAsHung {
                        process: p,
                        silent_ms,
                        limit_ms,
                    };
                    let _ = self.report.to.try_send(ToReporter::Event(now, hung));
                }
                OnHang::SafeStop if self.phase == Phase::Running => {
                    let t = Trip::of(StopReason::ChildHung, p).values(silent_ms, limit_ms);
                    trip = trip.or(Some(t));
                }
                OnHang::SafeStop => {}
            }
        }
        trip
    }

    /// A child exited: what its death means is its process table policy. A safe stop, or a restart from
    /// its last estimates while the budget lasts (by the restart thread: see [`Self::take_restarted`];
    /// not when the run is `ending`: another child's exit tripped in the same tick).
    fn on_child_exit(
        &mut self,
        p: Process,
        now: u64,
        ending: bool,
        cause: ExitCause,
    ) -> Option<Trip> {
        match spec(p).policy.on_death {
            OnDeath::SafeStop => Some(Trip::of(StopReason::ChildDied, p)),
            OnDeath::Restart(_) if self.phase == Phase::Running && !ending => {
                // The one before came back (it ran and sent its output), or this is the first death.
                let came_back = !self.degraded[p];
                if came_back {
                    self.degraded[p] = true;
                    self.records.restarts.push(Restart {
                        process: p,
                        died_ns: now,
                        back_ns: None,
                        cause,
                    });
                }
                self.obs.restarted(p);
                if let Err(n) = self.restarts[p].take(now) {
                    return self.restarts_exhausted(p, n, now);
                }
                let wait = if came_back {
                    self.backoff[p].came_back();
                    0
                } else {
                    self.backoff[p].failed()
                };
                self.restart_due[p] = Some(now + wait);
                let d = Decision::RestartDue {
                    process: p,
                    wait_ns: wait,
                    came_back,
                };
                let _ = (self.report.to).try_send(ToReporter::Event(now, Event::Decision(d)));
                None
            }
            OnDeath::Restart(_) | OnDeath::Ignore => None,
        }
    }

    /// `p`'s first output since its restart (the estimator's profile, or the first heartbeat of a
    /// process that publishes nothing else) ends its degraded window.
    fn came_back(&mut self, p: Process, now: u64) {
        if !self.degraded[p] {
            return;
        }
        self.degraded[p] = false;
        if let Some(r) = self
            .records
            .restarts
            .iter_mut()
            .rev()
            .find(|r| r.process == p)
        {
            r.back_ns = Some(now);
        }
    }

    /// `p`'s restart budget is spent (`n` restarts in its window): a safe stop, or the run goes on
    /// without it, as its row says.
    fn restarts_exhausted(&mut self, p: Process, n: u32, now: u64) -> Option<Trip> {
        let r = spec(p).policy.on_death.restart()?;
        let max = r.budget.max(&self.cfg.safety);
        match r.exhausted {
            Exhausted::SafeStop => {
                Some(Trip::of(StopReason::RestartsExhausted, p).values(n as f64, max as f64))
            }
            Exhausted::RunOn => {
                self.records.given_up.push(p);
                let ev = Event::GivenUp {
                    process: p,
                    restarts: n - 1,
                    max,
                };
                let _ = self.report.to.try_send(ToReporter::Event(now, ev));
                None
            }
        }
    }

    /// A restart whose back-off is over, asked of the restart thread (while the run runs; one at a
    /// time, in process order).
    fn ask_due_restart(&mut self, now: u64) {
        if self.restart_pending.is_some() || self.phase != Phase::Running {
            return;
        }
        let Some(p) = Process::ALL
            .into_iter()
            .find(|p| self.restart_due[*p].is_some_and(|at| now >= at))
        else {
            return;
        };
        let point = match spec(p).policy.on_death.restart().map(|r| r.resume) {
            Some(Resume::LastEstimate) => ResumePoint::Estimate(ResumeEstimate {
                stiffness: self.obs.control.stiffness_estimate,
                damping: self.obs.control.damping_estimate,
            }),
            Some(Resume::Afresh) | None => ResumePoint::Afresh,
        };
        if self.restarter.ask(p, point) {
            self.restart_due[p] = None;
            self.restart_pending = Some(p);
            let ev = Event::Restart(p, point.kind());
            let _ = self.report.to.try_send(ToReporter::Event(now, ev));
        } else {
            self.records.internal_error = Some(LaunchError::RestartThreadGone);
        }
    }

    /// The estimator the restart thread started, once it is there. One it could not start (fork or
    /// exec failed: no descriptor left, say) is a restart that did not come back: it takes from the
    /// budget, and the next try waits for the back-off; the budget spent is a safe stop.
    fn take_restarted(&mut self, now: u64) -> Option<Trip> {
        let p = self.restart_pending?;
        match self.restarter.take()? {
            Ok(c) => {
                self.restart_pending = None;
                self.children.set(p, c);
                self.health[p] = ChildHealth::started(hang_limits(self.cfg, p));
                None
            }
            Err(e) => {
                self.restart_pending = None;
                self.records.restart_failures += 1;
                let error = crate::launch::SpawnFailure::of(&e);
                if let Err(n) = self.restarts[p].take(now) {
                    return self.restarts_exhausted(p, n, now);
                }
                let wait = self.backoff[p].failed();
                self.restart_due[p] = Some(now + wait);
                let ev = Event::RestartFailed {
                    process: p,
                    error,
                    retry_ms: ns_to_ms(wait),
                };
                let _ = self.report.to.try_send(ToReporter::Event(now, ev));
                None
            }
        }
    }

    /// The phase machine's tick, and what it asks for.
    fn decide(&mut self, trip: Option<Trip>, now: u64, readable: bool) -> ControlFlow<()> {
        let interrupted = self.interrupted.load(Ordering::Relaxed);
        if matches!(self.phase, Phase::ShuttingDown { .. }) {
            self.reap_on_shutdown(now, readable);
        }
        let inputs = PhaseInputs {
            now_ns: now,
            tripped: trip.is_some(),
            end_requested: interrupted
                || now >= self.end_ns
                || self.records.internal_error.is_some(),
            plant_held_or_gone: self.obs.held_ns.is_some()
                || self.children.pid(Process::Plant).is_none(),
            children_gone: self.children.all_gone(),
        };
        let (running, from) = (self.phase == Phase::Running, self.phase);
        let action = self.phase.step(inputs);
        if action != PhaseAction::Nothing {
            let d = Decision::Phase {
                from,
                action,
                inputs,
            };
            let _ = (self.report.to).try_send(ToReporter::Event(now, Event::Decision(d)));
        }
        self.act(action, trip, now, (running, interrupted))
    }

    /// While shutting down: each child that exited, reaped and told with its cause.
    fn reap_on_shutdown(&mut self, now: u64, readable: bool) {
        for p in Process::ALL {
            if let Some(st) = self.children.reap_on_wake(p, readable) {
                let cause = exit_cause(st, self.sent[p].take(), self.health[p].last);
                let ev = Event::ChildExited(p, st, cause);
                let _ = self.report.to.try_send(ToReporter::Event(now, ev));
            }
        }
    }

    /// Carries out what the phase machine asked; `running`: the phase was Running before this tick;
    /// `interrupted`: a signal asked for the end (read once a tick).
    fn act(
        &mut self,
        action: PhaseAction,
        trip: Option<Trip>,
        now: u64,
        (running, interrupted): (bool, bool),
    ) -> ControlFlow<()> {
        match action {
            PhaseAction::Nothing => {}
            PhaseAction::BeginSafeStop => {
                if let Some(t) = trip {
                    self.records.safe_stop = Some(self.safe_stop_record(t, now));
                    // The dump keeps four fifths of its cycles from before the trigger's row.
                    let after = (self.cfg.safety.dump_cycles / 5).saturating_sub(1);
                    self.obs.ring.freeze_after(after);
                    let _ = self.report.to.try_send(ToReporter::SafeStop(now, t));
                }
            }
            PhaseAction::BeginShutdown => {
                if running && interrupted {
                    self.records.interrupted = true;
                }
                let why = match () {
                    _ if self.records.internal_error.is_some() => ShutdownWhy::InternalError,
                    _ if self.records.safe_stop.is_some() => ShutdownWhy::AfterSafeStop,
                    _ if interrupted => ShutdownWhy::Asked,
                    _ => ShutdownWhy::DurationOver,
                };
                let ev = Event::ShutdownBegan(why);
                let _ = self.report.to.try_send(ToReporter::Event(now, ev));
                // Stopped (SIGSTOPped) children are continued once, so they hear it.
                for p in Process::ALL {
                    self.children.signal(p, rt::sys::SIGCONT);
                }
            }
            PhaseAction::KillChildren => {
                let _ = self
                    .report
                    .to
                    .try_send(ToReporter::Event(now, Event::ChildrenKilled));
                // One that outlasts the run (the bridge) is ended after the report.
                for p in Process::ALL.into_iter().filter(|p| !spec(*p).outlasts_run) {
                    if self.children.pid(p).is_some() {
                        self.sent[p] = Some(Sent::Shutdown);
                        self.records.forced_stop[p] = true;
                    }
                    self.children.signal(p, rt::sys::SIGKILL);
                }
            }
            PhaseAction::Done => {
                if let Some(e) = self.stalls.flush() {
                    self.on_stall(e);
                }
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    }

    /// The onset of a deadline miss is its first missed period, counted in plant ticks; of any other
    /// trigger the newest fault, in monitor ticks.
    fn safe_stop_record(&self, t: Trip, now: u64) -> SafeStop {
        let fault_onset = self.onset.map(|(ns, _)| ns);
        let (onset_ns, detection_ticks) = match t.reason {
            StopReason::CommandDeadlineMissed => {
                let streak = t.value as u64;
                let first_miss = now.saturating_sub(streak * self.cfg.timing.period_ns());
                (
                    Some(first_miss).max(fault_onset).map(|o| o.min(now)),
                    Some(streak),
                )
            }
            _ => (fault_onset, self.onset.map(|(_, k)| self.tick - k)),
        };
        // A trigger on a process (death, hang) happens at the newest state's simulated time.
        let sim_time_s = t.sim_time_s.unwrap_or(self.obs.control.sim_time_s);
        SafeStop {
            trip: t.at_sim_time(sim_time_s),
            at_ns: now,
            onset_ns,
            detection_ticks,
        }
    }

    /// Once a second: the status line and the interval histograms.
    fn status(&mut self, now: u64) {
        let armed_s = self.since_armed_s(now);
        let mut status = Status::of(&mut self.obs, armed_s);
        status.pids = PerProcess::from_fn(|p| self.children.pid(p).unwrap_or(0));
        let _ = self.report.to.try_send(ToReporter::Status(status));
        if let Ok(mut fresh) = self.report.empty.try_recv() {
            self.obs.interval.end_ns = now;
            std::mem::swap(&mut self.obs.interval, &mut fresh);
            self.obs.interval.start_ns = now;
            let _ = self.report.to.try_send(ToReporter::Interval(fresh));
        }
    }

    pub(crate) fn since_armed_s(&self, t: u64) -> f64 {
        ns_to_s(t.saturating_sub(self.armed_ns))
    }
}

/// The child an injected stop held over stall `e` and that was late in it, if any: its stop (to its
/// continuation, or on) overlaps the stall.
fn injected_over(
    stops: &PerProcess<Option<(u64, Option<u64>)>>,
    e: &StallEvent,
) -> Option<Process> {
    Process::ALL.into_iter().find(|p| {
        stops[*p].is_some_and(|(from, to)| {
            from <= e.end_ns && to.is_none_or(|t| t >= e.start_ns) && e.late(Loop::of(*p)) > 0
        })
    })
}
