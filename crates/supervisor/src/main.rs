use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};
use ipc_types::RunPrefix;
use robot_config::{Config, Fault, FaultKind, Preset, Process};
use rt::cli::{ConfigArgs, usage_error};
use supervisor::run::{RunError, RunOptions, run};

/// Supervisor of the real-time adaptive robust admittance control stack (TDE, duality-principle
/// impedance selection) for a simulated 2-DOF five-bar parallel robot.
///
/// `run` starts plant-proc, estimator-proc and controller-proc as separate processes over iceoryx2
/// shared memory, watches every deadline, stops the robot safely on a fault, and reports loop latency
/// and jitter. Exit codes: 0 the run ended as asked (Ctrl-C included, at any moment); 2 invalid
/// usage, config or report directory, or a run's resource refused: nothing started; 3 a safe stop
/// was triggered (even when the report could not be written: it then goes to stderr); 1 an internal
/// error, or a report that could not be written.
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Launch the three processes, run the paper's scenario in real time, print the latency/jitter
    /// report (also written to the report directory as report.json and one .hlog per metric).
    Run {
        #[command(flatten)]
        params: ConfigArgs,
        /// How long to run after arming, s (Ctrl-C ends earlier, in order).
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        /// Where the report goes: a directory of this user that nobody else can write (refused
        /// otherwise, exit 2). The files of an earlier run there are replaced.
        #[arg(long, default_value = "report")]
        report_dir: PathBuf,
        /// The run's name prefix ([A-Za-z0-9_-], 1-24 characters, default: rs<pid>). Each run adds a
        /// random nonce to it for its iceoryx2 names (`<prefix>_<8 hex digits>`), so runs never see
        /// each other and nobody can create a run's files first. One live run per prefix.
        #[arg(long)]
        prefix: Option<String>,
        /// Do not ask for SCHED_FIFO or mlockall.
        #[arg(long)]
        no_rt: bool,
        /// Do not record every message to run.mcap in the report directory.
        #[arg(long)]
        no_record: bool,
        /// Directory of plant-proc, controller-proc, estimator-proc (default: next to this binary).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        /// Inject a fault: `kill:PROCESS@SECONDS`, `stop:PROCESS@SECONDS[+SECONDS]` (SIGKILL / SIGSTOP of
        /// plant, controller or estimator; a stop with `+D` is continued after D s),
        /// `steal:cpuN@SECONDS+SECONDS` (a SCHED_FIFO 99 busy loop pinned to CPU N for D s, at most
        /// 0.9: what a hypervisor that takes one vCPU away does; needs a real-time run),
        /// `nan-command@SECONDS` (the controller sends NaN), or `wall@SECONDS` (a stiff wall at
        /// y = 0.62 m, 2e4 N/m, seen by the force sensor). Times count the stack's executed ticks, so a
        /// stall of the machine neither brings a fault forward nor shortens a stop. Repeatable.
        #[arg(long, value_name = "FAULT")]
        inject: Vec<String>,
    },
    /// Two reports side by side: every metric's percentiles and the ratio B / A. Exit code 1 when a
    /// `--fail-if` threshold is crossed (for CI regression checks), 2 when a report cannot be read.
    Compare {
        /// The report directory of the reference run.
        a: PathBuf,
        /// The report directory of the run compared with it.
        b: PathBuf,
        /// Fail when B / A of METRIC at PERCENTILE (min, p50, p90, p99, p99.9, p99.99, max) is
        /// above RATIO, e.g. `plant_wake_latency:p99>1.2`. Repeatable.
        #[arg(long = "fail-if", value_name = "METRIC:PERCENTILE>RATIO")]
        fail_if: Vec<supervisor::compare::Threshold>,
        /// Also draw both runs' percentile distributions, one panel per metric, into this PNG file
        /// (created or replaced; a symlink there is refused).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// Print the full configuration of a preset (every field, with its value) as TOML.
    PrintConfig {
        #[arg(long, default_value = "default")]
        preset: Preset,
    },
}

#[global_allocator]
static ALLOC: rt::alloc_count::CountingAllocator = rt::alloc_count::CountingAllocator;

/// `kill:controller@3.5` and friends.
fn parse_fault(s: &str, cfg: &mut Config) -> Result<(), String> {
    let (what, when) = s
        .rsplit_once('@')
        .ok_or_else(|| format!("--inject '{s}': expected KIND[:PROCESS]@SECONDS[+SECONDS]"))?;
    let seconds = |v: &str| {
        v.parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| format!("--inject '{s}': '{v}' is not a time in seconds >= 0"))
    };
    let (at, for_s) = match when.split_once('+') {
        Some((at, d)) => (at, Some(seconds(d)?)),
        None => (when, None),
    };
    let at_s: f64 = seconds(at)?;
    if let Some(cpu) = what.strip_prefix("steal:") {
        let cpu = cpu
            .strip_prefix("cpu")
            .and_then(|n| n.parse::<usize>().ok())
            .ok_or_else(|| format!("--inject '{s}': expected steal:cpuN@SECONDS+SECONDS"))?;
        if for_s.is_none() {
            return Err(format!(
                "--inject '{s}': a steal needs its duration: steal:cpu{cpu}@{at}+SECONDS"
            ));
        }
        cfg.faults.inject.push(Fault {
            at_s,
            kind: FaultKind::Steal,
            target: None,
            cpu: Some(cpu),
            for_s,
        });
        return Ok(());
    }
    let (kind, target) = match what.split_once(':') {
        Some((k, t)) => (
            k,
            Some(
                t.parse::<Process>()
                    .map_err(|e| format!("--inject '{s}': {e}"))?,
            ),
        ),
        None => (what, None),
    };
    let kind = match (kind, target) {
        ("kill", Some(_)) => FaultKind::Kill,
        ("stop", Some(_)) => FaultKind::Stop,
        ("nan-command", None) => FaultKind::NanCommand,
        ("wall", None) => {
            cfg.scenario.wall = Some(robot_config::Wall {
                at_s,
                y: 0.62,
                stiffness: 2e4,
                damping: 0.0,
                sensed: true,
            });
            return Ok(());
        }
        _ => {
            return Err(format!(
                "--inject '{s}': expected kill:PROCESS, stop:PROCESS, steal:cpuN, nan-command or wall"
            ));
        }
    };
    cfg.faults.inject.push(Fault {
        at_s,
        kind,
        target,
        cpu: None,
        for_s,
    });
    Ok(())
}

/// Resolves `realtime.auto_placement` into the CPU of each loop, and checks every pinned CPU against
/// the CPUs this process may use.
fn place_loops(cfg: &mut Config) -> Result<(), String> {
    let allowed = rt::priority::allowed_cpus();
    let placed = cfg
        .realtime
        .placement(&allowed, &rt::priority::isolated_cpus());
    let names = [
        "realtime.plant_cpu",
        "realtime.controller_cpu",
        "realtime.estimator_cpu",
        "realtime.monitor_cpu",
    ];
    let steals = cfg
        .faults
        .inject
        .iter()
        .enumerate()
        .filter_map(|(i, f)| f.cpu.map(|c| (format!("faults.inject[{i}].cpu"), Some(c))));
    let loops = names.iter().map(|n| n.to_string()).zip(placed);
    for (name, cpu) in loops.chain(steals) {
        if let Some(c) = cpu
            && !allowed.is_empty()
            && !allowed.contains(&c)
        {
            return Err(format!(
                "{name}: CPU {c} is not one this process may use (allowed: {allowed:?})"
            ));
        }
    }
    let r = &mut cfg.realtime;
    [
        r.plant_cpu,
        r.controller_cpu,
        r.estimator_cpu,
        r.monitor_cpu,
    ] = placed;
    if let Some(w) = placement_warning(placed, allowed.len()) {
        rt::say!("supervisor: warning: {w}");
    }
    Ok(())
}

/// The plant, the controller and the monitor judge each other within 75 ms: on several CPUs they must
/// share one, or a stall of one CPU (a hypervisor steal) trips a heartbeat or hang timeout.
fn placement_warning(placed: [Option<usize>; 4], cpus: usize) -> Option<String> {
    let [plant, controller, _, monitor] = placed;
    let together = plant.is_some() && plant == controller && plant == monitor;
    (cpus >= 2 && !together).then(|| {
        format!(
            "the plant, the controller and the monitor are not pinned to one CPU (plant {}, \
             controller {}, monitor {}): a stall of one CPU may trip their 75 ms heartbeat and hang \
             timeouts (realtime.auto_placement pins them together)",
            cpu_name(plant),
            cpu_name(controller),
            cpu_name(monitor)
        )
    })
}

fn cpu_name(c: Option<usize>) -> String {
    c.map_or_else(|| "unpinned".into(), |c| format!("CPU {c}"))
}

/// `supervisor compare`.
fn compare(
    a: &std::path::Path,
    b: &std::path::Path,
    fail_if: &[supervisor::compare::Threshold],
    plot: Option<&std::path::Path>,
) -> ExitCode {
    use supervisor::compare::{crossed, ratios, read_report, table};
    let (ra, rb) = match (read_report(a), read_report(b)) {
        (Ok(x), Ok(y)) => (x, y),
        (Err(e), _) | (_, Err(e)) => return usage_error(format!("{e:#}")),
    };
    let r = ratios(&ra, &rb);
    rt::out!(
        "A: {} ({})\nB: {} ({})\n{}",
        a.display(),
        ra.run_id,
        b.display(),
        rb.run_id,
        table(&r)
    );
    if let Some(p) = plot {
        let drawn = supervisor::plot::compare_png(a, b)
            .and_then(|png| supervisor::compare::write_plot(p, &png));
        if let Err(e) = drawn {
            return usage_error(format!("{e:#}"));
        }
        rt::out!("plot: {}", p.display());
    }
    match crossed(&r, fail_if) {
        Err(e) => usage_error(format!("{e:#}")),
        Ok(c) if c.is_empty() => ExitCode::SUCCESS,
        Ok(c) => {
            for line in c {
                rt::say!("compare: threshold crossed: {line}");
            }
            ExitCode::from(1)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Compare {
            a,
            b,
            fail_if,
            plot,
        } => compare(&a, &b, &fail_if, plot.as_deref()),
        Command::PrintConfig { preset } => {
            rt::out!("{}", Config::preset(preset).to_toml());
            ExitCode::SUCCESS
        }
        Command::Run {
            params,
            duration,
            report_dir,
            prefix,
            no_rt,
            no_record,
            bin_dir,
            inject,
        } => {
            // Everything is checked before any process starts.
            let mut cfg = match params.load(duration) {
                Ok(c) => c,
                Err(code) => return code,
            };
            for f in &inject {
                if let Err(e) = parse_fault(f, &mut cfg) {
                    return usage_error(e);
                }
            }
            if let Err(e) = cfg.validate_run(duration) {
                return usage_error(e);
            }
            if let Err(e) = place_loops(&mut cfg) {
                return usage_error(e);
            }
            let prefix = match RunPrefix::new(
                &prefix.unwrap_or_else(|| format!("rs{}", std::process::id())),
            ) {
                Ok(p) => p,
                Err(e) => return usage_error(format!("--prefix: {e}")),
            };
            let bin_dir = match supervisor::launcher::binary_dir(bin_dir.as_deref())
                .and_then(|d| supervisor::launcher::check_binaries(&d).map(|_| d))
            {
                Ok(d) => d,
                Err(e) => return usage_error(e),
            };
            let report = match supervisor::report_dir::ReportDir::open(&report_dir) {
                Ok(r) => r,
                Err(e) => return usage_error(format!("--report-dir: {e:#}")),
            };
            for w in plant_proc::checks::stability_warnings(&cfg) {
                rt::say!("supervisor: warning: {w}");
            }
            let interrupted = Arc::new(AtomicBool::new(false));
            let flag = interrupted.clone();
            if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)) {
                rt::say!("error: cannot install the Ctrl-C handler: {e}");
                return ExitCode::from(1);
            }
            let opts = RunOptions {
                metadata: supervisor::metadata::RunMetadata::now(),
                record: !no_record,
                cfg,
                duration_s: duration,
                report,
                prefix,
                no_rt,
                bin_dir,
            };
            match run(opts, interrupted) {
                Ok(report) => {
                    rt::out!("{}", report.table());
                    if !report.files.is_empty() {
                        rt::out!("report written to {}\n", report_dir.display());
                    }
                    ExitCode::from(report.exit_code)
                }
                Err(RunError::InterruptedDuringStartup) => {
                    rt::say!("supervisor: {}", RunError::InterruptedDuringStartup);
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    rt::say!("error: {e}");
                    ExitCode::from(e.exit_code())
                }
            }
        }
    }
}
