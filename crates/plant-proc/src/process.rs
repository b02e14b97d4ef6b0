//! The plant process: its ports around the pure `PlantDriver`, as an `rt::task::Task`.

use ipc_types::{EndCause, Process};
use plant_proc::V2;
use plant_proc::driver::{EndOfRun, PlantDriver, TickIn, brake_for};
use robot_config::Config;
use rt::child::{Child, LinkHealth};
use rt::schedule::Wake;
use rt::task::{Clock, Iteration, Step, Task};

use crate::Args;
use crate::ports::Ports;

/// Above this share of the period, the plant's integration of one period strains its deadline.
const COMPUTE_WARNING_SHARE: f64 = 0.25;

/// The plant's integration of one period, timed on a model of its own before anything runs (the
/// fastest of 5 batches of 20 periods, so a stall of the machine cannot raise it): a config whose
/// integration takes a good share of the period (`timing.rk4_substeps` far above what the period
/// needs) is said at start, naming the field, as it will overrun its deadlines.
fn compute_warning(cfg: &Config, x0: V2) -> Option<String> {
    let mut model = plant_proc::Plant::new(cfg, x0);
    let per_step_ns = (0..5)
        .map(|_| {
            let t0 = rt::clock::monotonic_ns();
            for _ in 0..20 {
                model.step([0.0; 2]);
            }
            (rt::clock::monotonic_ns() - t0) / 20
        })
        .min()
        .unwrap_or(0);
    let period_ns = cfg.timing.period_ns();
    (per_step_ns as f64 > COMPUTE_WARNING_SHARE * period_ns as f64).then(|| {
        format!(
            "timing.rk4_substeps = {}: one period's integration takes {:.0} us of the {:.0} us \
             period (measured at start), more than {:.0} %: the plant will overrun its deadlines \
             (2 to 10 sub-steps give the same figures at 1 kHz: docs/RESULTS.md)",
            cfg.timing.rk4_substeps,
            per_step_ns as f64 / 1e3,
            period_ns as f64 / 1e3,
            COMPUTE_WARNING_SHARE * 100.0
        )
    })
}

pub(crate) struct PlantProcess {
    ports: Ports,
    driver: PlantDriver,
    cfg: Config,
    bad_version: bool,
    end: EndOfRun,
    /// The schedule's overruns and stalls, as last seen.
    late: (u64, u64),
}

impl Task for PlantProcess {
    const PROCESS: Process = Process::Plant;
    const FINISHES_ITSELF: bool = true;
    type Args = Args;

    fn open(ch: &Child, _: &Args) -> Result<Self, rt::ipc::IpcError> {
        let x0 = ch.cfg.reference.at(0.0).x; // at rest at x_d(0)
        let (driver, cfg) = (
            PlantDriver::new(&ch.cfg, V2::new(x0[0], x0[1])),
            ch.cfg.clone(),
        );
        if let Some(w) = compute_warning(&cfg, V2::new(x0[0], x0[1])) {
            rt::warn!("plant-proc: warning: {w}");
        }
        let ports = Ports::open(ch)?;
        let (bad_version, end, late) = (false, EndOfRun::default(), (0, 0));
        Ok(PlantProcess {
            ports,
            driver,
            cfg,
            bad_version,
            end,
            late,
        })
    }

    fn clock(cfg: &Config) -> Clock {
        Clock::Periodic {
            period_ns: cfg.timing.period_ns(),
        }
    }

    /// The first state (the robot at rest), so the first tick has an answer to apply.
    fn armed(&mut self, _: &mut Child, first_deadline_ns: u64) {
        let (mut first, now) = (*self.driver.state(), rt::clock::monotonic_ns());
        (first.tick_ns, first.wake_ns, first.next_tick_ns) = (now, now, first_deadline_ns);
        self.ports.publish(first);
    }

    fn ticks(&self, w: &Wake) -> u64 {
        self.cfg.timing.overrun.ticks(w.missed_periods)
    }

    /// The newest command, the drive's ticks, the state out; once told to end, until held.
    fn step(&mut self, _: &mut Child, it: &Iteration) -> Step {
        let (command, bad_version) = self.ports.newest_command();
        self.bad_version |= bad_version;
        let gone = matches!(it.health, LinkHealth::Incompatible | LinkHealth::Orphaned);
        let brake = brake_for(it.view.mode, gone, it.stop_requested, self.bad_version);
        let (ticks, supervisor) = (self.ticks(&it.wake), it.view.silence);
        let mut msg = *self.driver.tick(TickIn {
            command,
            brake,
            supervisor,
            ticks,
        });
        let s = it.schedule.expect("a periodic loop");
        (msg.tick_ns, msg.wake_ns) = (it.wake.deadline_ns, it.wake.wake_ns());
        (msg.next_tick_ns, msg.overruns) = (s.next_tick_ns, s.overruns);
        (msg.stalls, self.late) = (s.stalls.min(u32::MAX as u64) as u32, (s.overruns, s.stalls));
        let msg = self.ports.publish(msg);
        match (brake, it.end) {
            (None, None) => Step::Continue,
            _ if self.end.reached(&msg, self.cfg.timing.period_ns()) => Step::Finished,
            (_, None) => Step::End(EndCause::Braked),
            _ => Step::Continue,
        }
    }

    fn finish(&self, _: u64) -> String {
        let hot = rt::alloc_count::hot_allocations();
        self.driver.describe_end(self.late.0, self.late.1, hot)
    }
}
