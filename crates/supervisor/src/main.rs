use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};
use ipc_types::{Loop, PerLoop, RunPrefix};
use robot_config::{Config, Fault, FaultKind, Preset, Process};
use rt::cli::{ConfigArgs, usage_error};
use supervisor::launch::isolate::SharedMemory;
use supervisor::run::{RunError, RunOptions, run};

/// Supervisor of the real-time adaptive robust admittance control stack (TDE, duality-principle
/// impedance selection) for a simulated 2-DOF five-bar parallel robot.
///
/// `run` starts plant-proc, estimator-proc and controller-proc as separate processes over iceoryx2
/// shared memory, watches every deadline, stops the robot safely on a fault, and reports loop latency
/// and jitter. Exit codes: 0 the run ended as asked (Ctrl-C included, at any moment); 2 invalid
/// usage, config or report directory, or a run's resource refused: nothing started; 3 a safe stop
/// was triggered (even when the report could not be written: it then goes to stderr); 4 the run
/// ended, but a process still running 3 s into the shutdown was killed (a forced stop); 1 a start-up
/// that failed (nothing ran), an internal error, or a report that could not be written. `run --live`
/// serves the run to Foxglove; `top` shows it on a terminal.
#[derive(Parser)]
#[command(version = rt::VERSION, about, long_about)]
struct Cli {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Launch the three processes, run the paper's scenario in real time, print the latency/jitter
    /// report (also written to the report directory as report.json and one .hlog per metric).
    Run(Box<RunArgs>),
    /// Two reports side by side, gates for CI: `stack-tools compare` (this runs it; its own
    /// `--help` says everything).
    #[command(disable_help_flag = true)]
    Compare {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// The terminal dashboard of a live run or a recording: `stack-tools top` (this runs it; its
    /// own `--help` says everything).
    #[command(disable_help_flag = true)]
    Top {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Print the full configuration of a preset as TOML: every field with its value, its
    /// documentation, its unit and (for a physical field) its range, as comments. The output is a
    /// valid config file.
    PrintConfig {
        /// The preset printed: default, paper, paper-10k or vertical.
        #[arg(long, default_value = "default")]
        preset: Preset,
        /// Only the fields and their values, without the comments.
        #[arg(long)]
        bare: bool,
    },
    /// The CPU shield of a real-time run as root (`realtime.shield`): whether one is up and whose
    /// (`--status`), or undo one whose run is gone (`--restore`, idempotent; the unit's
    /// `ExecStopPost=`). Exit codes: 0 done (or no shield up, or one held by a live run, with
    /// `--status`); 1 `--status`: a shield whose run is gone is up; `--restore`: a live run holds
    /// it, left alone; 2 no privilege (root only) or a state that cannot be read.
    Shield(ShieldArgs),
}

/// `supervisor shield`'s arguments.
#[derive(clap::Args)]
#[command(arg_required_else_help = true)]
struct ShieldArgs {
    /// Say whether a shield is up, whose run it was (and whether that run is alive) and what it moved.
    #[arg(long, conflicts_with_all = ["restore", "keep"])]
    status: bool,
    /// Undo a shield whose run is gone: every task and IRQ back where it was, its cpuset removed.
    #[arg(long, conflicts_with = "keep")]
    restore: bool,
    /// The keeper of the shield of the supervisor PID (started by `run` itself): waits for that
    /// supervisor's end and restores what it left up.
    #[arg(long, value_name = "PID", hide = true, requires = "start")]
    keep: Option<i32>,
    /// The start time of the kept supervisor (field 22 of its /proc stat).
    #[arg(long, value_name = "TICKS", hide = true)]
    start: Option<u64>,
}

/// `supervisor run`'s arguments.
#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    params: ConfigArgs,
    /// How long to run after arming, s (Ctrl-C ends earlier, in order).
    #[arg(long, default_value_t = 40.0, allow_negative_numbers = true)]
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
    /// Do not shield the control CPU (as `realtime.shield = false`): other tasks and IRQs stay
    /// free to run there.
    #[arg(long)]
    no_shield: bool,
    /// Keep the run's shared memory in the system's /dev/shm, as without root (by default a root
    /// supervisor gives the stack a private tmpfs there, in a mount namespace nobody else sees).
    #[arg(long)]
    system_shm: bool,
    /// Do not record every message to run.mcap in the report directory.
    #[arg(long)]
    no_record: bool,
    /// Serve the run live to Foxglove (open a connection, "Foxglove WebSocket", ws://ADDR): every
    /// channel of the recording, read-only. Default address 127.0.0.1:8765 (this machine only);
    /// any other must be given, e.g. `--live 0.0.0.0:8765` (port 0: any free port). The address
    /// is printed on stderr, even with -q.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765",
          conflicts_with = "no_record")]
    live: Option<std::net::SocketAddr>,
    /// The rate of the states and commands sent to the live view, Hz (the file keeps every
    /// period). The heartbeats, profiles, status and events are sent whole.
    #[arg(long, value_name = "HZ", default_value_t = 200,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    live_rate: u32,
    /// The rate of the robot in 3D (`/robot/scene`, `foxglove.SceneUpdate`, and `/robot/tf`,
    /// `foxglove.FrameTransform`), in the recording and the live view, Hz of simulated time; 0: none.
    /// Default 30 for a loop of 1 kHz or slower, none faster (at 10 kHz the scene went with more
    /// missed commands in one measurement: docs/RESULTS.md).
    #[arg(long, value_name = "HZ", value_parser = clap::value_parser!(u32).range(0..=1000))]
    scene_hz: Option<u32>,
    /// Live-view clients served at once (as many more may be in their WebSocket handshake, which
    /// has 2 s); a connection beyond either is closed at once. No client, connected or half-open,
    /// delays the end of a run.
    #[arg(long, value_name = "N", default_value_t = supervisor::record::live::DEFAULT_MAX_CLIENTS,
          value_parser = clap::builder::TypedValueParser::map(
              clap::value_parser!(u16).range(1..=1024), usize::from))]
    live_clients: usize,
    /// Publish the run to Zenoh through the bridge process (bridge-proc), as the config's `[fleet]`
    /// does (`fleet.enabled`): listening on ENDPOINT; without one, on the config's `fleet.listen`,
    /// else the --zenoh-config file's, else tcp/127.0.0.1:7447 (Zenoh's port, loopback only; plain
    /// TCP, which any local user can read and forge). Past loopback the fleet needs mutual TLS and
    /// access control (--zenoh-config), or it is refused, exit 2: docs/ZENOH.md. See `stack-tools
    /// fleet`.
    #[arg(long, value_name = "ENDPOINT", num_args = 0..=1, default_missing_value = "")]
    zenoh: Option<String>,
    /// The Zenoh config file (JSON5) the bridge starts from, as `fleet.zenoh_config` (TLS
    /// certificates, access rules: `stack-tools fleet certs` writes one). Turns the fleet on.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Directory of plant-proc, controller-proc, estimator-proc, bridge-proc, live-proc and stack-plot (default: next to
    /// this binary). It, each binary and every directory above them must be owned by root or by
    /// this user and writable by nobody else (as root, they run next to the robot): refused
    /// otherwise, exit 2 (`--allow-foreign` makes that a warning).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Inject a fault: `kill:PROCESS@SECONDS`, `stop:PROCESS@SECONDS[+SECONDS]` (SIGKILL / SIGSTOP of
    /// plant, controller, estimator or bridge; a stop with `+D` is continued after D s),
    /// `steal:cpuN@SECONDS+SECONDS` (a SCHED_FIFO 99 busy loop pinned to CPU N for D s, at most
    /// 0.9: what a hypervisor that takes one vCPU away does; needs a real-time run),
    /// `nan-command@SECONDS` (the controller sends NaN), or `wall@SECONDS` (a stiff wall at
    /// y = 0.62 m, 2e4 N/m, seen by the force sensor). Times count the stack's executed ticks, so a
    /// stall of the machine neither brings a fault forward nor shortens a stop. Repeatable.
    #[arg(long, value_name = "FAULT")]
    inject: Vec<String>,
}

#[global_allocator]
static ALLOC: rt::alloc_count::CountingAllocator = rt::alloc_count::CountingAllocator;

/// What is wrong with an `--inject` argument.
#[derive(Debug, thiserror::Error)]
enum BadInject {
    #[error("expected KIND[:PROCESS]@SECONDS[+SECONDS]")]
    Syntax,
    #[error("'{0}' is not a time in seconds >= 0")]
    Seconds(String),
    #[error("expected steal:cpuN@SECONDS+SECONDS")]
    StealSyntax,
    #[error("a steal needs its duration: steal:cpu{cpu}@{at}+SECONDS")]
    StealDuration { cpu: usize, at: String },
    #[error(transparent)]
    Process(#[from] ipc_types::UnknownProcess),
    #[error("expected kill:PROCESS, stop:PROCESS, steal:cpuN, nan-command or wall")]
    Kind,
}

/// An `--inject` argument that is not a fault, and why.
#[derive(Debug, thiserror::Error)]
#[error("--inject '{arg}': {why}")]
struct InjectError {
    arg: String,
    #[source]
    why: BadInject,
}

/// `kill:controller@3.5` and friends.
fn parse_fault(s: &str, cfg: &mut Config) -> Result<(), InjectError> {
    parse_fault_into(s, cfg).map_err(|why| InjectError {
        arg: s.to_string(),
        why,
    })
}

fn parse_fault_into(s: &str, cfg: &mut Config) -> Result<(), BadInject> {
    let (what, when) = s.rsplit_once('@').ok_or(BadInject::Syntax)?;
    let seconds = |v: &str| {
        v.parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| BadInject::Seconds(v.to_string()))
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
            .ok_or(BadInject::StealSyntax)?;
        if for_s.is_none() {
            return Err(BadInject::StealDuration {
                cpu,
                at: at.to_string(),
            });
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
        Some((k, t)) => (k, Some(t.parse::<Process>()?)),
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
        _ => return Err(BadInject::Kind),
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

/// Resolves `realtime.auto_placement` into the CPU of each loop, and checks every CPU the run will
/// pin something to against the CPUs this process may use (`Config::validate_cpus`).
fn place_loops(cfg: &mut Config) -> Result<(), robot_config::ConfigError> {
    let allowed = rt::priority::allowed_cpus();
    let placed = cfg
        .realtime
        .placement(&allowed, &rt::priority::isolated_cpus());
    for (l, cpu) in placed.iter() {
        cfg.realtime.set_cpu(l, *cpu);
    }
    cfg.validate_cpus(&allowed)?;
    if let Some(w) = placement_warning(&placed, allowed.len()) {
        rt::warn!("supervisor: warning: {w}");
    }
    Ok(())
}

/// The loops on the control CPU judge each other within 75 ms: on several CPUs they must share one,
/// or a stall of one CPU (a hypervisor steal) trips a heartbeat or hang timeout.
fn placement_warning(placed: &PerLoop<Option<usize>>, cpus: usize) -> Option<String> {
    let control: Vec<(Loop, Option<usize>)> = (placed.iter())
        .filter(|(l, _)| robot_config::processes::on_control_cpu(*l))
        .map(|(l, c)| (l, *c))
        .collect();
    let together = control
        .iter()
        .all(|(_, c)| c.is_some() && *c == control[0].1);
    (cpus >= 2 && !together).then(|| {
        let named: Vec<String> = (control.iter())
            .map(|(l, c)| format!("{} {}", l.name(), c.map_or("unpinned".into(), |c| format!("CPU {c}"))))
            .collect();
        format!(
            "the loops that judge each other within 75 ms are not pinned to one CPU ({}): a stall of \
             one CPU may trip their heartbeat and hang timeouts (realtime.auto_placement pins them \
             together)",
            named.join(", ")
        )
    })
}

/// A run checked before anything starts: nothing started, no thread made yet.
struct Checked {
    cfg: Config,
    duration_s: f64,
    report: supervisor::output::dir::ReportDir,
    report_dir: PathBuf,
    prefix: RunPrefix,
    bins: supervisor::launch::launcher::Binaries,
    no_rt: bool,
    record: bool,
    system_shm: bool,
    scene_hz: u32,
    /// `--live`: its address, rate and client limit, and the live view's executable (checked).
    live: Option<(std::net::SocketAddr, u32, usize, PathBuf)>,
}

/// The run's config: loaded, its faults and `--zenoh` applied, validated, its loops placed, and the
/// Zenoh file it names held to the config's rule. A CPU shield left up by a run that died is
/// restored first: until then this process may be confined off the control CPU, and the placement
/// would see one CPU.
fn run_config(a: &RunArgs) -> Result<Config, ExitCode> {
    use robot_config::trust::Expect;
    if let Some(said) = rt::shield::restore_stale() {
        rt::say!("supervisor: {said}");
    }
    let mut cfg = a.params.load(a.duration)?;
    cfg.realtime.shield &= !a.no_shield;
    for f in &a.inject {
        parse_fault(f, &mut cfg).map_err(usage_error)?;
    }
    if let Some(endpoint) = &a.zenoh {
        cfg.fleet.enabled = true;
        if !endpoint.is_empty() {
            robot_config::check_endpoint(endpoint)
                .map_err(|why| usage_error(format!("--zenoh: {why}")))?;
            cfg.fleet.listen = vec![endpoint.clone()];
        }
    }
    if let Some(file) = &a.zenoh_config {
        cfg.fleet.enabled = true;
        cfg.fleet.zenoh_config = Some(
            std::path::absolute(file)
                .map_err(|e| usage_error(format!("--zenoh-config {}: {e}", file.display())))?,
        );
    }
    cfg.validate_run(a.duration).map_err(usage_error)?;
    place_loops(&mut cfg).map_err(usage_error)?;
    // The bridge reads the user's Zenoh file as root next to the robot: held to the config's rule.
    if let Some(z) = cfg.fleet.zenoh_config.clone().filter(|_| cfg.fleet.enabled) {
        let foreign = a.params.allow_foreign;
        let z = rt::cli::trusted_or_refused("fleet.zenoh_config", &z, Expect::File, foreign)?;
        if !std::fs::symlink_metadata(&z).is_ok_and(|m| m.is_file()) {
            let shown = z.display();
            return Err(usage_error(format!(
                "fleet.zenoh_config: {shown} is not a file"
            )));
        }
        cfg.fleet.zenoh_config = Some(z);
    }
    // Who may reach the bridge, judged before anything starts (the bridge judges it again).
    if cfg.fleet.enabled {
        let text = match &cfg.fleet.zenoh_config {
            Some(z) => Some(
                robot_config::untrusted::read_text(z, robot_config::untrusted::CONFIG_LIMIT)
                    .map_err(|e| usage_error(format!("fleet.zenoh_config {}: {e}", z.display())))?,
            ),
            None => None,
        };
        robot_config::fleet_security::transport(&cfg.fleet, text.as_deref())
            .map_err(usage_error)?;
    }
    Ok(cfg)
}

/// Everything of a run that can be checked, checked before any process starts (the error: exit 2),
/// while the supervisor has one thread: the config and its faults, the loops' CPUs, the prefix, the
/// binaries (who could have written them), the report directory, the descriptors a run needs; and
/// the values that strain a check, said.
fn check_run(a: RunArgs) -> Result<Checked, ExitCode> {
    use robot_config::trust::Expect;
    use rt::cli::trusted_or_refused;
    use supervisor::launch::launcher::{Binaries, binary_dir, check_binaries};
    let cfg = run_config(&a)?;
    let prefix = RunPrefix::new(
        &a.prefix
            .unwrap_or_else(|| format!("rs{}", std::process::id())),
    )
    .map_err(|e| usage_error(format!("--prefix: {e}")))?;
    let foreign = a.params.allow_foreign;
    let dir = binary_dir(a.bin_dir.as_deref()).map_err(usage_error)?;
    let dir = trusted_or_refused("--bin-dir", &dir, Expect::Dir, foreign)?;
    check_binaries(&dir, &cfg).map_err(usage_error)?;
    let bins = Binaries::find(dir, &cfg, |p| {
        trusted_or_refused("--bin-dir", p, Expect::File, foreign)
    })?;
    let live_exe = match a.live {
        Some(_) => Some(live_binary(&bins.dir, foreign)?),
        None => None,
    };
    let report = supervisor::output::dir::ReportDir::open(&a.report_dir)
        .map_err(|e| usage_error(format!("--report-dir: {e}")))?;
    let live_clients = a.live.map_or(0, |_| a.live_clients);
    let needed = supervisor::launch::RUN_DESCRIPTORS
        + a.live
            .map_or(0, |_| supervisor::launch::live_descriptors(live_clients));
    supervisor::launch::reserve_descriptors(needed).map_err(usage_error)?;
    let warnings = five_bar::stability::stability_warnings(&cfg)
        .into_iter()
        .chain(cfg.strain_warnings(a.duration));
    for w in warnings {
        rt::warn!("supervisor: warning: {w}");
    }
    let scene_hz =
        (a.scene_hz).unwrap_or(supervisor::record::scene::default_hz(cfg.timing.period_us));
    Ok(Checked {
        cfg,
        duration_s: a.duration,
        report,
        report_dir: a.report_dir,
        prefix,
        bins,
        no_rt: a.no_rt,
        record: !a.no_record,
        system_shm: a.system_shm,
        scene_hz,
        live: (a.live.zip(live_exe)).map(|(at, exe)| (at, a.live_rate, live_clients, exe)),
    })
}

/// The run's options once its shared memory is placed (`shm`), the live view started (a port in
/// use: exit 2).
fn run_options(c: Checked, shm: SharedMemory) -> Result<(RunOptions, PathBuf), ExitCode> {
    rt::debug!(
        "supervisor: debug: prefix {}, binaries from {}, report to {}, shared memory in {}",
        c.prefix,
        c.bins.dir.display(),
        c.report_dir.display(),
        match shm {
            SharedMemory::Private => "a private tmpfs",
            SharedMemory::PrivateUser => "a private tmpfs in a user namespace of the run's own",
            SharedMemory::System => "the system's /dev/shm",
        }
    );
    let live = match &c.live {
        Some((at, rate, clients, exe)) => Some(start_live(*at, (*rate, *clients, exe), &c, shm)?),
        None => None,
    };
    let opts = RunOptions {
        live: std::cell::Cell::new(live),
        metadata: supervisor::report::metadata::RunMetadata::now(shm.is_private()),
        record: c.record,
        scene_hz: c.scene_hz,
        cfg: c.cfg,
        duration_s: c.duration_s,
        report: c.report,
        prefix: c.prefix,
        no_rt: c.no_rt,
        bins: c.bins,
    };
    Ok((opts, c.report_dir))
}

/// The live view's binary in `dir`, checked as the children's are: there, or a refusal that says how
/// to build it.
fn live_binary(dir: &std::path::Path, foreign: bool) -> Result<PathBuf, ExitCode> {
    let exe = dir.join(supervisor::record::live::BINARY);
    if !exe.is_file() {
        return Err(usage_error(format!(
            "--live needs {}, which is not there: build it with `cargo build --release`",
            exe.display()
        )));
    }
    rt::cli::trusted_or_refused(
        "--bin-dir",
        &exe,
        robot_config::trust::Expect::File,
        foreign,
    )
}

/// The live view on `at`, before any process starts (a port in use: exit 2).
fn start_live(
    at: std::net::SocketAddr,
    (rate_hz, max_clients, exe): (u32, usize, &std::path::Path),
    c: &Checked,
    shm: SharedMemory,
) -> Result<supervisor::record::Live, ExitCode> {
    let period_hz = 1_000_000 / c.cfg.timing.period_us.max(1);
    let housekeeping = supervisor::run::housekeeping(&c.cfg, c.no_rt);
    let schemas = supervisor::record::schemas().map_err(usage_error)?;
    let opts = supervisor::record::live::LiveOptions {
        address: at,
        rate_hz,
        period_hz,
        max_clients,
        exe: exe.to_path_buf(),
        prefix: c.prefix.clone(),
    };
    let metadata = supervisor::report::metadata::RunMetadata::now(shm.is_private())
        .live_info(&c.prefix, c.cfg.preset);
    let live = supervisor::record::Live::start(opts, &schemas, metadata, housekeeping)
        .map_err(usage_error)?;
    // What --live asked for (with port 0, the only way to learn the port): said even with -q.
    rt::say_always!(
        "supervisor: live view on ws://{} (Foxglove: Open connection, Foxglove WebSocket); {} states and commands a second",
        live.address(),
        rate_hz.min(period_hz)
    );
    Ok(live)
}

/// `supervisor run`: the run, its report table, its exit code.
fn run_command(a: RunArgs) -> ExitCode {
    // Everything that can be checked first, while the supervisor has one thread (nothing started:
    // a refusal is exit 2). Then the stack's shared memory (its namespace is the whole stack's,
    // and must be entered with one thread). Then, before anything else the run does, every
    // catchable signal that would end the supervisor asks for the ordered stop instead: ctrlc
    // takes INT, TERM and HUP (it starts a thread), signal-hook the others.
    let checked = match check_run(a) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let shm = supervisor::launch::isolate::place_shared_memory(checked.system_shm);
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)) {
        rt::error!("error: cannot install the Ctrl-C handler: {e}");
        return ExitCode::from(1);
    }
    for sig in [rt::sys::SIGQUIT, rt::sys::SIGUSR1, rt::sys::SIGUSR2] {
        if let Err(e) = signal_hook::flag::register(sig, interrupted.clone()) {
            rt::error!("error: cannot install the handler of signal {sig}: {e}");
            return ExitCode::from(1);
        }
    }
    let (opts, report_dir) = match run_options(checked, shm) {
        Ok(o) => o,
        Err(code) => return code,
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
            rt::error!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn main() -> ExitCode {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    match cli.command {
        Command::Compare { args } => forward("compare", &args),
        Command::PrintConfig { preset, bare } => {
            let cfg = Config::preset(preset);
            if bare {
                rt::out!("{}", cfg.to_toml());
            } else {
                rt::out!("{}", cfg.to_commented_toml());
            }
            ExitCode::SUCCESS
        }
        Command::Run(a) => run_command(*a),
        Command::Top { args } => forward("top", &args),
        Command::Shield(a) => shield_command(a),
    }
}

/// `supervisor shield`: its status, a restore, or the keeper of a run's shield.
fn shield_command(a: ShieldArgs) -> ExitCode {
    use rt::shield::RestoreRefused;
    let refused = |e: RestoreRefused| match e {
        RestoreRefused::Held(_) => {
            rt::say!("supervisor: {e}");
            ExitCode::from(1)
        }
        e => {
            rt::error!("error: {e}");
            ExitCode::from(2)
        }
    };
    if let (Some(pid), Some(start)) = (a.keep, a.start) {
        // Outside the run's group already; a terminal's signals are the run's business.
        rt::sys::ignore_group_signals();
        return match rt::shield::keeper::keep(pid, start) {
            Ok(Some(said)) => {
                rt::say!("supervisor: shield keeper: {said}");
                ExitCode::SUCCESS
            }
            Ok(None) => ExitCode::SUCCESS,
            Err(e) => refused(e),
        };
    }
    if a.status {
        return match rt::shield::status() {
            Ok(st) => {
                rt::out!("{}", st.text());
                ExitCode::from(u8::from(st.stale()))
            }
            Err(e) => refused(e),
        };
    }
    if !a.restore {
        return usage_error("supervisor shield: --status or --restore");
    }
    match rt::shield::restore_if_stale(None) {
        Ok(Some(said)) => {
            rt::out!("{said}");
            ExitCode::SUCCESS
        }
        Ok(None) => {
            rt::out!("no CPU shield is up: nothing to restore");
            ExitCode::SUCCESS
        }
        Err(e) => refused(e),
    }
}

/// Runs `stack-tools TOOL ARGS...`, the binary next to this one, in this process's place: the
/// tools are not linked into the real-time supervisor. It must be trusted as the children are.
fn forward(tool: &str, args: &[std::ffi::OsString]) -> ExitCode {
    use std::os::unix::process::CommandExt as _;
    let bin = match supervisor::launch::launcher::binary_dir(None) {
        Ok(d) => d.join("stack-tools"),
        Err(e) => return usage_error(e),
    };
    if !bin.is_file() {
        return usage_error(format!(
            "{} is missing: `cargo build --release` builds it",
            bin.display()
        ));
    }
    if let Err(e) = robot_config::trust::trusted_path(&bin, robot_config::trust::Expect::File) {
        return usage_error(e);
    }
    let e = std::process::Command::new(&bin).arg(tool).args(args).exec();
    usage_error(format!("running {}: {e}", bin.display()))
}
