//! The one child skeleton, in the spirit of copper-rs's task life cycle: a child says how to open its
//! ports and core, when it is ready, how it is clocked, what one step does and what it says at the end
//! ([`Task`]); [`run`] owns everything every child does the same way: the start-up (config, real time,
//! node), the stand-by heartbeat, the loop and its clock (absolute deadlines on the run's grid, or
//! woken by its input), the supervisor's word and the judgment of its silence in the loop's own ticks,
//! the stop condition (the process table's policy), the heartbeat, the allocation counter, and the
//! last heartbeat that says why the run ended.

use std::ops::ControlFlow;

use ipc_types::{ChildState, EndCause, Loop, Process, RunId, SupervisorMode};
use robot_config::Config;
use robot_config::processes::{OnSupervisorDeath, Resume, spec};

use crate::child::{Child, ChildArgs, LinkHealth, StartError, SupervisorView};
use crate::clock::monotonic_ns;
use crate::ipc::IpcError;
use crate::schedule::{Schedule, Wake};

/// How a child's loop is clocked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// Absolute CLOCK_MONOTONIC deadlines of `period_ns`, on the run's grid at the loop's phase
    /// (`timing.*_phase`) after the plant's tick.
    Periodic { period_ns: u64 },
    /// Woken by its input ([`Task::wait`], at most `wait_ns`); each wake-up stands for one period of
    /// `period_ns` of the supervisor's silence.
    Paced { period_ns: u64, wait_ns: u64 },
}

/// One iteration of a child's loop, as the runtime hands it to [`Task::step`].
#[derive(Clone, Copy, Debug)]
pub struct Iteration<'a> {
    /// The wake-up: its deadline and lateness (a paced loop's deadline is its wake-up).
    pub wake: Wake,
    /// The periodic schedule (None for a paced loop).
    pub schedule: Option<&'a Schedule>,
    pub view: SupervisorView,
    pub health: LinkHealth,
    /// Why the run ends, once it does (only a task that finishes itself sees this set).
    pub end: Option<EndCause>,
    pub stop_requested: bool,
}

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    Continue,
    /// The run ends for this reason (a task that finishes itself goes on until [`Step::Finished`]).
    End(EndCause),
    /// The task is done (it had an end to finish).
    Finished,
}

/// What a child process is besides the skeleton: its ports and pure core.
pub trait Task: Sized {
    const PROCESS: Process;
    /// Its command line: every child's options (`AsRef<ChildArgs>`), and its own.
    type Args: clap::Parser + AsRef<ChildArgs> + AsRef<crate::verbosity::Verbosity>;
    /// Whether it goes on stepping after its run was told to end, until it says [`Step::Finished`]
    /// (the plant: it brakes and holds the robot first). Others end at once.
    const FINISHES_ITSELF: bool = false;
    /// What it can be restarted from (its `Args` parse what `ResumePoint::args` writes for each):
    /// none by default, so a row of the process table that marks it Restart is refused at its start
    /// and by the process-table test.
    const RESUMES: &'static [Resume] = &[];
    /// Opens its ports and builds its core.
    fn open(ch: &Child, args: &Self::Args) -> Result<Self, IpcError>;
    /// In stand-by, every 2 ms until the supervisor says Run: whether it is ready.
    fn ready(&mut self, _ch: &Child) -> bool {
        true
    }
    /// How its loop is clocked.
    fn clock(cfg: &Config) -> Clock;
    /// Armed, just before its loop, with its first deadline (the plant publishes its first state).
    fn armed(&mut self, _ch: &mut Child, _first_deadline_ns: u64) {}
    /// A paced task waits for its next input here, at most `timeout`.
    fn wait(&mut self, _timeout: std::time::Duration) {}
    /// The ticks a wake-up executes: 1; more for a plant that catches up after a stall. The
    /// supervisor's silence counts these.
    fn ticks(&self, _wake: &Wake) -> u64 {
        1
    }
    /// One iteration. Allocation-free.
    fn step(&mut self, ch: &mut Child, it: &Iteration) -> Step;
    /// What it says when it stopped, after `iterations` of its loop.
    fn finish(&self, iterations: u64) -> String;
}

/// The whole life of a child: start, open, stand by, loop, last heartbeat.
pub fn run<T: Task>(args: &T::Args) -> Result<(), StartError> {
    const {
        assert!(
            robot_config::processes::supports_restart(spec(T::PROCESS), T::RESUMES),
            "the process table marks this process Restart from what its Task::RESUMES does not support"
        )
    };
    let mut ch = Child::start(T::PROCESS, args.as_ref())?;
    let mut task = T::open(&ch, args)?;
    hold_to_its_row(T::PROCESS, &ch.run)?;

    if let Err(cause) = ch.standby(|c| task.ready(c)) {
        ch.last_beat(0, 0, cause);
        return Ok(());
    }
    arm(T::PROCESS);
    let (iterations, overruns, cause) = match T::clock(&ch.cfg) {
        Clock::Periodic { period_ns } => periodic(&mut ch, &mut task, period_ns),
        Clock::Paced { period_ns, wait_ns } => paced(&mut ch, &mut task, period_ns, wait_ns),
    };
    ch.last_beat(iterations, overruns, cause);
    crate::say!("{}: {}", T::PROCESS.binary(), task.finish(iterations));
    Ok(())
}

/// Every restart `T` supports (`T::RESUMES`), as the supervisor writes it (`ResumePoint::args`),
/// parses with its command line; panics naming the one that does not (`child_binary!` makes this a
/// test of every child binary).
pub fn assert_parses_its_restarts<T: Task>() {
    use crate::child::{ResumeEstimate, ResumePoint};
    for r in T::RESUMES {
        let point = match r {
            Resume::Afresh => ResumePoint::Afresh,
            Resume::LastEstimate => ResumePoint::Estimate(ResumeEstimate {
                stiffness: [1000.0, 2000.0],
                damping: [10.0, 20.0],
            }),
        };
        let child = ChildArgs {
            run_id: "test_0000abcd".into(),
            config: None,
            ipc_root: "/nonexistent".into(),
            no_rt: true,
            report_dir: None,
        };
        let line = std::iter::once(T::PROCESS.binary().into()).chain(point.args(child));
        if let Err(e) = <T::Args as clap::Parser>::try_parse_from(line) {
            panic!(
                "{} does not parse its restart {r:?}: {e}",
                T::PROCESS.binary()
            );
        }
    }
}

/// The ports this child opened ([`crate::ipc::opened_ports`]: its task's and the skeleton's) must be
/// exactly its row's of the process table, so the table's ports are what runs; a child that opens
/// another, or leaves one out, does not start (its error names both).
fn hold_to_its_row(who: Process, run: &RunId) -> Result<(), StartError> {
    use crate::ipc::PortKind;
    use robot_config::processes::Port;
    let mut opened = Vec::new();
    for (kind, name) in crate::ipc::opened_ports() {
        let Some(s) = run.service_named(&name) else {
            return Err(StartError::UnknownService(name));
        };
        opened.push(match kind {
            PortKind::Publisher => Port::Publishes(s),
            PortKind::Subscriber => Port::Reads(s),
            PortKind::Notifier => Port::Notifies(s),
            PortKind::Listener => Port::Listens(s),
        });
    }
    Ok(robot_config::processes::check_ports(who, &opened)?)
}

/// What the loop carries from one iteration to the next.
struct Looping {
    end: Option<EndCause>,
    /// Iterations so far.
    wakes: u64,
}

impl Looping {
    /// The supervisor's word, the stop condition, the task's step and the heartbeat. Break when done.
    fn iterate<T: Task>(
        &mut self,
        ch: &mut Child,
        task: &mut T,
        wake: Wake,
        schedule: Option<&Schedule>,
    ) -> ControlFlow<()> {
        self.wakes += 1;
        let ticks = task.ticks(&wake);
        let (view, health) = ch.supervisor.poll(ticks);
        ch.term
            .poll(ticks.saturating_mul(ch.supervisor.loop_period_ns()));
        let policy = spec(T::PROCESS).policy.on_supervisor_silence;
        if self.end.is_none() {
            self.end = ch.end_cause(&view, health, policy);
        }
        if self.end.is_some() && !T::FINISHES_ITSELF {
            return ControlFlow::Break(());
        }
        let it = Iteration {
            wake,
            schedule,
            view,
            health,
            end: self.end,
            stop_requested: ch.stop_requested(),
        };
        match task.step(ch, &it) {
            Step::Continue => {}
            Step::End(cause) => {
                self.end.get_or_insert(cause);
                if !T::FINISHES_ITSELF {
                    return ControlFlow::Break(());
                }
            }
            Step::Finished => return ControlFlow::Break(()),
        }
        let state = if self.end.is_some() || view.mode != SupervisorMode::Run {
            ChildState::Stopping
        } else {
            ChildState::Running
        };
        let (wakes, overruns) = schedule.map_or((self.wakes, 0), |s| (s.wakes, s.overruns));
        ch.heartbeat
            .beat(monotonic_ns(), state, wakes, overruns, false);
        ControlFlow::Continue(())
    }

    fn cause(&self) -> EndCause {
        self.end.unwrap_or(EndCause::Shutdown)
    }
}

/// Armed: the supervisor's death, from now on, is what the process table says (until now every child
/// died with it: the launcher's `PR_SET_PDEATHSIG` SIGKILL).
fn arm(who: Process) {
    if spec(who).policy.on_supervisor_death == OnSupervisorDeath::EndsItself
        && let Err(e) = crate::sys::set_parent_death_signal(crate::sys::SIGCONT)
    {
        crate::warn!(
            "{}: warning: cannot set the parent-death signal: {e}",
            who.binary()
        );
    }
}

/// An absolute-deadline loop on the run's grid.
fn periodic<T: Task>(ch: &mut Child, task: &mut T, period_ns: u64) -> (u64, u64, EndCause) {
    let phase = ch.cfg.timing.phase_ns(Loop::of(T::PROCESS));
    let first =
        crate::schedule::first_deadline(ch.supervisor.armed_ns(), period_ns, phase, monotonic_ns());
    ch.supervisor.begin_loop(period_ns);
    task.armed(ch, first);
    let mut l = Looping {
        end: None,
        wakes: 0,
    };
    let s = crate::schedule::run_periodic(period_ns, first, |w, s| l.iterate(ch, task, w, Some(s)));
    (s.wakes, s.overruns, l.cause())
}

/// A loop woken by its input, each wake-up one period.
fn paced<T: Task>(
    ch: &mut Child,
    task: &mut T,
    period_ns: u64,
    wait_ns: u64,
) -> (u64, u64, EndCause) {
    ch.supervisor.begin_loop(period_ns);
    task.armed(ch, monotonic_ns());
    let mut l = Looping {
        end: None,
        wakes: 0,
    };
    crate::alloc_count::arm_this_thread();
    loop {
        task.wait(std::time::Duration::from_nanos(wait_ns));
        let now = monotonic_ns();
        let wake = Wake {
            deadline_ns: now,
            latency_ns: 0,
            missed_periods: 0,
        };
        if l.iterate(ch, task, wake, None).is_break() {
            break;
        }
    }
    crate::alloc_count::disarm_this_thread();
    (l.wakes, 0, l.cause())
}
