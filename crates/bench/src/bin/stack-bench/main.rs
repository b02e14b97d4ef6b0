//! Benchmarks of the real stack that print percentiles (not timed tests):
//!
//! - `stack-bench latency`: a run of the stack beside cyclictest (rt-tests, 1 kHz, SCHED_FIFO 80) measured
//!   the same way in the same session, idle and with `stress-ng --cpu 2`; CPU use and resident memory of
//!   every process.
//! - `stack-bench faults`: a seeded random campaign of faults (SIGKILL / SIGSTOP of a process at a random
//!   time, NaN commands), with detection and stop latency per fault kind.
//! - `stack-bench faults --external`: a seeded campaign of external signals to every process and the
//!   supervisor, each followed by a relaunch: orphans, stale files, relaunch failures.
//! - `stack-bench soak`: the nominal scenario again and again for a given time (with `--steal`, while a
//!   random CPU is stolen for 50-300 ms every 2-10 s); counts safe stops, restarts by cause, warnings
//!   and host stalls (every stall accounted for by kind).
//! - `stack-bench steal`: that steal generator alone (run it beside the test suite).
//! - `stack-bench pauses`: the machine's own pauses with the stack off (a clock reader per CPU), the
//!   floor the stack's stalls are judged against.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::Result;
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use rand::RngExt as _;
use system_tests::campaign_rng;

mod external;
mod latency;
mod live_client;
mod pauses;
mod soak;
mod steal;

#[derive(Parser)]
#[command(
    name = "stack-bench",
    version = rt::VERSION,
    about = "Benchmarks of the real-time stack (latency beside cyclictest, soak, fault campaign, steal generator)"
)]
struct Cli {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The stack's latency percentiles beside the machine's limit measured back to back (cyclictest,
    /// and ipc-ping: raw iceoryx2 between two processes on one CPU and across CPUs), idle and under
    /// stress-ng --cpu 2, with the ratios and one percentile plot per half.
    Latency {
        /// Seconds per measurement (the stack, cyclictest and ipc-ping's two, idle and stressed:
        /// about 8.5 minutes in all at the default).
        #[arg(long, default_value_t = 60)]
        duration: u64,
        /// Output directory (reports of each run).
        #[arg(long, default_value = "bench-out/latency")]
        out: PathBuf,
        /// Only the idle half, or only the stress-ng half.
        #[arg(long, value_parser = ["idle", "stress"])]
        only: Option<String>,
        /// The stack's preset; its period sets cyclictest's interval and ipc-ping's (`paper-10k`:
        /// 100 us).
        #[arg(long, default_value = "default")]
        preset: robot_config::Preset,
        /// The stack's recording: `on` (run.mcap, the default), `off` (`--no-record`), or `live`
        /// (run.mcap and `--live`, with a client here that subscribes to every channel).
        #[arg(long, value_enum, default_value_t = latency::Recording::On)]
        recording: latency::Recording,
        /// Measure the stack alone: no cyclictest and ipc-ping limits (for cost comparisons).
        #[arg(long)]
        stack_only: bool,
        /// No CPU shield: the stack runs with `--no-shield`, and cyclictest only unshielded (by
        /// default, as root, the stack shields its control CPU, and cyclictest is measured both
        /// outside and inside a shield of the same CPU).
        #[arg(long)]
        no_shield: bool,
        /// The stack's `--scene-hz` (the robot in 3D in the recording and the live view; 0: none).
        /// Default: the supervisor's for the preset's rate.
        #[arg(long)]
        scene_hz: Option<u32>,
    },
    /// The nominal scenario, run after run (each `--run-length` s, a fresh launch), for `--duration` s:
    /// safe stops, estimator restarts by cause, warnings and host stalls by kind.
    Soak {
        /// Total seconds.
        #[arg(long, default_value_t = 1200)]
        duration: u64,
        /// Seconds per run (the paper's scenario is 40 s).
        #[arg(long, default_value_t = 40)]
        run_length: u64,
        /// Output directory (each run's report, and the soak's summary).
        #[arg(long, default_value = "bench-out/soak")]
        out: PathBuf,
        /// A config file each run takes over the defaults (as `supervisor run --config`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Steal a random CPU the whole time (as `stack-bench steal`; needs root).
        #[arg(long)]
        steal: bool,
        #[command(flatten)]
        steals: steal::StealArgs,
    },
    /// Steal a random CPU (a SCHED_FIFO 99 busy loop pinned to it) for 50-300 ms every 2-10 s: what
    /// this VM's hypervisor does. Run it beside the test suite or a run to rehearse a noisy host.
    /// Needs root (or CAP_SYS_NICE).
    Steal {
        /// Seconds to run; 0 until Ctrl-C.
        #[arg(long, default_value_t = 0)]
        duration: u64,
        #[command(flatten)]
        steals: steal::StealArgs,
    },
    /// The machine's own pauses with the stack off: one SCHED_FIFO 1 reader of CLOCK_MONOTONIC
    /// pinned to each CPU, its gaps by length per CPU, beside the steal the kernel counted. Run it on
    /// an otherwise idle machine.
    Pauses {
        /// Seconds to probe.
        #[arg(long, default_value_t = 30)]
        duration: u64,
    },
    /// A seeded random campaign of faults, with detection and stop latency per fault kind; with
    /// `--external`, of signals from outside (KILL, STOP, TERM, INT, QUIT, HUP, USR1, USR2 to each
    /// process, the supervisor and the whole group, and twin stacks started at the same instant,
    /// each followed by a relaunch): orphans, stale files, relaunch failures, hangs.
    Faults {
        /// How many faults (or external signals), each in a run of its own.
        #[arg(long, default_value_t = 200)]
        count: u32,
        /// External signals instead of injected faults.
        #[arg(long)]
        external: bool,
        /// The campaign's seed: the same seed draws the same faults at the same times.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output directory (each run's report, and the campaign's summary).
        #[arg(long, default_value = "bench-out/faults")]
        out: PathBuf,
    },
}

fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .to_path_buf()
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {tool}"))
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn faults(count: u32, seed: u64, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let mut rng = campaign_rng(seed);
    let mut det: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let mut brk: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let mut outcomes: BTreeMap<String, BTreeMap<String, u32>> = BTreeMap::new();
    let new_h = || Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
    let bar = progress::Progress::counted("stack-bench faults", u64::from(count), "faults");
    for i in 0..count {
        let kind = match rng.random_range(0..7) {
            0 | 1 => "kill:controller",
            2 => "kill:plant",
            3 => "kill:estimator",
            4 | 5 => "stop:controller",
            _ => "nan-command",
        };
        let at = 1.0 + rng.random_range(0..1000) as f64 / 1000.0;
        let prefix = format!("fc{}_{i}", std::process::id() % 100000);
        let dir = out.join(format!("run{i}"));
        bar.say(format!("{kind}@{at:.3}"));
        bar.inc();
        let st = Command::new(bin_dir().join("supervisor"))
            .args([
                "run",
                "--prefix",
                &prefix,
                "--duration",
                "2.5",
                "--inject",
                &format!("{kind}@{at:.3}"),
                "--report-dir",
            ])
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
        let reason = rep["safe_stop"]["reason"]
            .as_str()
            .unwrap_or("recovered")
            .to_string();
        *outcomes
            .entry(kind.into())
            .or_default()
            .entry(format!("{reason} (exit {})", st.code().unwrap_or(-1)))
            .or_default() += 1;
        if let Some(d) = rep["safe_stop"]["detection_latency_ms"].as_f64() {
            det.entry(kind.into())
                .or_insert_with(new_h)
                .record(((d * 1e6) as u64).max(1))?;
        }
        if let Some(b) = rep["safe_stop"]["stop_latency_braking_ms"].as_f64() {
            brk.entry(kind.into())
                .or_insert_with(new_h)
                .record(((b * 1e6) as u64).max(1))?;
        }
        let _ = std::fs::remove_dir_all(&dir);
        if (i + 1) % 20 == 0 {
            rt::say!("stack-bench: {} of {count} faults", i + 1);
        }
    }
    print_campaign(count, seed, &outcomes, &det, &brk);
    Ok(())
}

/// The campaign's table: outcomes per fault kind, detection and brake latencies.
fn print_campaign(
    count: u32,
    seed: u64,
    outcomes: &BTreeMap<String, BTreeMap<String, u32>>,
    det: &BTreeMap<String, Histogram<u64>>,
    brk: &BTreeMap<String, Histogram<u64>>,
) {
    rt::outln!("fault campaign: {count} faults, seed {seed}");
    let header = [
        "fault",
        "n",
        "det p50",
        "det p99",
        "det max",
        "brake p50",
        "brake p99",
        "brake max",
        "outcomes",
    ];
    let ms = |h: Option<&Histogram<u64>>, q: f64| {
        h.map(|h| {
            format!(
                "{:.3}",
                if q >= 1.0 {
                    h.max()
                } else {
                    h.value_at_quantile(q)
                } as f64
                    / 1e6
            )
        })
        .unwrap_or_else(|| "-".into())
    };
    let rows = outcomes.iter().map(|(kind, o)| {
        let n: u32 = o.values().sum();
        let (d, b) = (det.get(kind), brk.get(kind));
        let said: Vec<String> = o.iter().map(|(r, c)| format!("{c} x {r}")).collect();
        [
            kind.clone(),
            n.to_string(),
            ms(d, 0.5),
            ms(d, 0.99),
            ms(d, 1.0),
            ms(b, 0.5),
            ms(b, 0.99),
            ms(b, 1.0),
            said.join(", "),
        ]
    });
    rt::out!("{}", rt::table::render_aligned(header, rows, &[0, 8]));
    rt::outln!(
        "(latencies in ms: detection = fault onset to trigger; brake = trigger to the first state showing the plant braking)"
    );
}

fn main() -> Result<()> {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    match cli.cmd {
        Cmd::Soak {
            duration,
            run_length,
            out,
            config,
            steal,
            steals,
        } => soak::soak(
            (duration, run_length),
            &out,
            config.as_deref(),
            steal.then_some(&steals),
        ),
        Cmd::Steal { duration, steals } => steal::run(&steals, duration),
        Cmd::Pauses { duration } => pauses::run(duration),
        Cmd::Latency {
            duration,
            out,
            only,
            preset,
            recording,
            stack_only,
            no_shield,
            scene_hz,
        } => latency::latency(
            duration,
            &out,
            only.as_deref(),
            latency::StackHow {
                preset,
                recording,
                shield: !no_shield,
                scene_hz,
            },
            stack_only,
        ),
        Cmd::Faults {
            count,
            seed,
            out,
            external: false,
        } => faults(count, seed, &out),
        Cmd::Faults {
            count,
            seed,
            out,
            external: true,
        } => external::campaign(count, seed, &out),
    }
}
