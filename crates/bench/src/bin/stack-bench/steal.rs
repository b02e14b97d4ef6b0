//! `stack-bench steal`: what this VM's hypervisor does to it, on purpose and at random. A SCHED_FIFO 99
//! busy loop pinned to a random CPU for 50-300 ms, every 2-10 s (`rt::steal`), until the duration is
//! over or the generator is stopped. Run it beside the test suite or a soak to rehearse a host that
//! steals one vCPU at a time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use rand::RngExt as _;
use rand::rngs::StdRng;

/// The random steals: their length and the pause between them.
#[derive(Clone, Debug, clap::Args)]
pub struct StealArgs {
    /// Shortest steal, ms.
    #[arg(long, default_value_t = 50)]
    pub min_ms: u64,
    /// Longest steal, ms (at most 900: the kernel's real-time throttling).
    #[arg(long, default_value_t = 300)]
    pub max_ms: u64,
    /// Shortest pause between two steals, s.
    #[arg(long, default_value_t = 2.0)]
    pub every_min_s: f64,
    /// Longest pause between two steals, s.
    #[arg(long, default_value_t = 10.0)]
    pub every_max_s: f64,
    /// Seed of the generator (the same seed draws the same CPUs, lengths and pauses).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl StealArgs {
    pub fn check(&self) -> Result<()> {
        let max = rt::steal::MAX_STEAL_NS / 1_000_000;
        if self.min_ms == 0 || self.min_ms > self.max_ms || self.max_ms > max {
            bail!("--min-ms and --max-ms: need 0 < min <= max <= {max} ms");
        }
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.every_min_s) && ok(self.every_max_s) && self.every_min_s <= self.every_max_s) {
            bail!("--every-min-s and --every-max-s: need 0 < min <= max");
        }
        Ok(())
    }
}

/// What the generator did.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stolen {
    pub steals: u64,
    pub total_ms: u64,
}

/// Steals a random CPU for a random time, again and again, until `stop` is set or `duration` is over
/// (`None`: until stopped). Each steal is printed on stderr when `verbose`. Refused (at the first
/// steal) without the privilege of SCHED_FIFO.
pub fn generate(
    a: &StealArgs,
    duration: Option<Duration>,
    stop: &AtomicBool,
    verbose: bool,
) -> Result<Stolen> {
    a.check()?;
    let cpus = rt::priority::allowed_cpus();
    let mut rng: StdRng = system_tests::campaign_rng(a.seed);
    let t0 = Instant::now();
    let mut done = Stolen::default();
    let over =
        |t0: Instant| stop.load(Ordering::Relaxed) || duration.is_some_and(|d| t0.elapsed() >= d);
    while !over(t0) {
        let pause = rng.random_range(a.every_min_s..=a.every_max_s);
        let until = Instant::now() + Duration::from_secs_f64(pause);
        while Instant::now() < until && !over(t0) {
            std::thread::sleep(Duration::from_millis(20));
        }
        if over(t0) {
            break;
        }
        let cpu = cpus[rng.random_range(0..cpus.len())];
        let ms = rng.random_range(a.min_ms..=a.max_ms);
        if verbose {
            rt::say!(
                "stack-bench steal: cpu{cpu} for {ms} ms at {:.1} s",
                t0.elapsed().as_secs_f64()
            );
        }
        // It stands for the hypervisor, which no CPU shield confines: out of any cpuset first.
        rt::shield::cpuset::leave_any_set();
        rt::steal::steal_once(cpu, ms * 1_000_000).map_err(anyhow::Error::msg)?;
        done.steals += 1;
        done.total_ms += ms;
    }
    Ok(done)
}

/// `stack-bench steal`: the generator in the foreground, until `--duration` (0: until Ctrl-C).
pub fn run(a: &StealArgs, duration_s: u64) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))?;
    let d = (duration_s > 0).then(|| Duration::from_secs(duration_s));
    let bar = (duration_s > 0).then(|| progress::Progress::timed("stack-bench steal", duration_s));
    let done = generate(a, d, &stop, true);
    drop(bar);
    let done = done?;
    rt::outln!(
        "stack-bench steal: {} steals, {} ms stolen in all",
        done.steals,
        done.total_ms
    );
    Ok(())
}
