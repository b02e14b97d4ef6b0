//! `stack-tools`: the tools beside a run, apart from the real-time supervisor (`supervisor compare`
//! and `supervisor top` run this binary).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rt::cli::usage_error;

mod replay_cli;

/// The robot stack's tools beside a run: two reports side by side with gates for CI (`compare`), the
/// terminal dashboard of a live run or a recording (`top`), a recording re-run through the cores
/// (`replay`), and a cut recording made whole (`recover`). Exit codes: 0 done; 1 a gate was crossed, a replay diverged or a resim departed;
/// 2 invalid usage, or a report, a stream or a recording that cannot be read; 3 gates asked of runs
/// that are not comparable.
#[derive(Parser)]
#[command(name = "stack-tools", version = rt::VERSION, about, long_about)]
struct Cli {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Two reports side by side: every metric's percentiles, its sample counts and the ratio B / A.
    /// Exit code 1 when a `--fail-if` gate is crossed (for CI regression checks), 3 when gates were
    /// asked of runs that are not comparable, 2 when a report cannot be read.
    Compare {
        /// The report directory of the reference run.
        a: PathBuf,
        /// The report directory of the run compared with it.
        b: PathBuf,
        /// Exit 1 when a gate is crossed (quote it: `>` is the shell's): B / A of METRIC at
        /// PERCENTILE (min, p50, p90, p99, p99.9, p99.99, max) above RATIO
        /// ('plant_wake_latency:p99>1.2'); B's value above a limit with its unit, ns, us, ms or s
        /// ('plant_wake_latency:p99>200us'); or B's COUNT above N ('missed_commands>0'; any field
        /// of the report's counts, or stalls, restarts, forced_stops, safe_stops). Repeatable. Runs
        /// that are not comparable (another outcome, preset or period, or durations more than
        /// 10 % apart) are not judged: exit 3, unless --allow-different. Each gate prints its
        /// line, passed or crossed. A real-time run against a --no-rt one, or another kernel or CPU
        /// model, is a caution, not a refusal.
        #[arg(long = "fail-if", value_name = "GATE")]
        fail_if: Vec<stack_tools::compare::Threshold>,
        /// Compare runs that differ (outcome, preset, period, duration) under --fail-if: the
        /// differences are still printed.
        #[arg(long)]
        allow_different: bool,
        /// Print the comparison as JSON on stdout (both runs, differences, every ratio, the gates
        /// crossed, the exit code) instead of the table.
        #[arg(long)]
        json: bool,
        /// Also draw both runs' percentile distributions, one panel per metric, into this PNG file
        /// (created or replaced; a symlink there is refused).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// A terminal dashboard of a running stack, attached to its live view (`run --live`): each
    /// loop's rate, the latency percentiles of the newest second, missed commands, overruns and
    /// stalls, the adaptive gains and TDE errors against their limits, the estimates, the newest
    /// events, the run's state. `q` quits. Or of a recording, `--from run.mcap`. A client, never
    /// on a loop's path. Exit 2 when the stream cannot be read.
    Top {
        /// The live view's address (as `run --live` printed it).
        #[arg(default_value = "127.0.0.1:8765", conflicts_with = "from")]
        addr: String,
        /// Show a recording's end instead of a live stack.
        #[arg(long, value_name = "RUN_MCAP")]
        from: Option<PathBuf>,
        /// Print one screen as text (COLUMNSxLINES, default 120x40) instead of taking the terminal:
        /// the recording's end, or the live stack after `--for` seconds. Without a terminal on
        /// stdout this is what `top` does.
        #[arg(long, value_name = "SIZE", num_args = 0..=1, default_missing_value = "120x40")]
        print: Option<String>,
        /// With `--print` on a live stack: how long to watch first, s.
        #[arg(long = "for", value_name = "SECONDS", default_value_t = 3.0)]
        for_s: f64,
    },
    Replay(replay_cli::ReplayArgs),
    /// Make a cut recording whole: DIR/run.mcap of a run whose supervisor was killed (or whose
    /// disk filled) is rewritten with MCAP's summary and index, every complete record kept, so
    /// that indexed readers (Foxglove, Python's `make_reader`) open it; the file as it was is kept
    /// as DIR/run.mcap.cut. A recording that is already whole is left as it is. Exit 2 when the
    /// recording cannot be read or rewritten.
    Recover {
        /// The report directory of the run (its run.mcap).
        dir: PathBuf,
    },
    /// Every robot and run on Zenoh (each stack's bridge: `supervisor run --zenoh`), as a table
    /// refreshed 4 times a second: robot, run, preset, state, the age of the newest status, the
    /// rate, missed commands, the worst wake-up, the last safe stop and its reason, the gaps in the
    /// status. `q` quits. Without a terminal on stdout, or with --print, one table as text after
    /// --for seconds. Exit 2 when Zenoh cannot be reached.
    Fleet {
        #[command(subcommand)]
        fetch: Option<FleetFetch>,
        #[command(flatten)]
        on: FleetConnect,
        /// Print the table once as text, COLUMNS wide (default 160), after --for seconds.
        #[arg(long, value_name = "COLUMNS", num_args = 0..=1, default_missing_value = "160")]
        print: Option<u16>,
        /// Print the table once as JSON after --for seconds (with each row's status delays).
        #[arg(long, conflicts_with = "print")]
        json: bool,
        /// With --print or --json: how long to watch first, s.
        #[arg(long = "for", value_name = "SECONDS", default_value_t = 2.0)]
        for_s: f64,
    },
}

/// Where the fleet is reached (on `fleet` and each of its commands, anywhere on the line).
#[derive(clap::Args)]
struct FleetConnect {
    /// A stack's bridge or a Zenoh router to connect to (default: the --zenoh-config file's
    /// `connect` endpoints, else `tcp/127.0.0.1:7447`, or `tls/...` with a secure file).
    /// Repeatable.
    #[arg(long = "connect", value_name = "ENDPOINT", global = true)]
    connect: Vec<String>,
    /// A Zenoh config file (JSON5, the format the bridge takes): TLS with this viewer's
    /// certificate and its access rules (`stack-tools fleet certs` writes one; docs/ZENOH.md).
    /// Without one the view is not authenticated, and marks every robot so.
    #[arg(long = "zenoh-config", value_name = "FILE", global = true)]
    zenoh_config: Option<PathBuf>,
    /// Exit 2 when no Zenoh node is reached within this long, s.
    #[arg(long, value_name = "SECONDS", default_value_t = 3.0, global = true)]
    reach: f64,
}

impl FleetConnect {
    fn reach(&self) -> stack_tools::fleet::Reach {
        stack_tools::fleet::Reach {
            connect: self.connect.clone(),
            zenoh_config: self.zenoh_config.clone(),
            within_s: self.reach,
        }
    }
}

#[derive(clap::Subcommand)]
enum FleetFetch {
    /// A run's report.json from its bridge, byte for byte on stdout (the bridge answers from the
    /// report's writing until `fleet.linger_s` later). Exit 2 when no bridge answers.
    Report {
        robot: String,
        run: String,
        /// How long to wait for the answer, s.
        #[arg(long, value_name = "SECONDS", default_value_t = 5.0)]
        timeout: f64,
    },
    /// One run's dashboard (`top`'s), fed over Zenoh, printed once as text (COLUMNSxLINES) after
    /// --for seconds (in the table, Enter on a run opens it live).
    Top {
        robot: String,
        run: String,
        #[arg(long, value_name = "SIZE", default_value = "120x40")]
        print: String,
        #[arg(long = "for", value_name = "SECONDS", default_value_t = 3.0)]
        for_s: f64,
    },
    /// Writes a fleet's certificates and Zenoh configs into DIR: a CA, then per robot and viewer
    /// its certificate (common name: its name), its key (0600) and its Zenoh config (mutual TLS,
    /// and access rules by which a robot publishes and answers only under its own keys and a
    /// viewer only subscribes and queries). Files are never overwritten. Exit 2 on any error.
    Certs(stack_tools::fleet::certs::Request),
}

fn main() -> ExitCode {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    match cli.command {
        Command::Compare {
            a,
            b,
            fail_if,
            allow_different,
            json,
            plot,
        } => compare(
            (&a, &b),
            &fail_if,
            CompareOutput {
                allow_different,
                json,
                plot: plot.as_deref(),
            },
        ),
        Command::Top {
            addr,
            from,
            print,
            for_s,
        } => top_command(&addr, from.as_deref(), print.as_deref(), for_s),
        Command::Replay(a) => replay_cli::run(&a),
        Command::Recover { dir } => match stack_tools::recover::recover(&dir) {
            Ok(done) => {
                println!("stack-tools recover: {}: {done}", dir.display());
                ExitCode::SUCCESS
            }
            Err(e) => usage_error(e),
        },
        Command::Fleet {
            fetch,
            on,
            print,
            json,
            for_s,
        } => fleet_main(fetch, &on, print, json, for_s),
    }
}

/// `stack-tools fleet` and its commands.
fn fleet_main(
    fetch: Option<FleetFetch>,
    on: &FleetConnect,
    print: Option<u16>,
    json: bool,
    for_s: f64,
) -> ExitCode {
    match fetch {
        Some(_) if print.is_some() || json => usage_error(
            "--print and --json before a fleet command are the table's (`fleet top` takes its own \
             --print after `top`)",
        ),
        Some(FleetFetch::Report {
            robot,
            run,
            timeout,
        }) => fleet_report(&robot, &run, &on.reach(), timeout),
        Some(FleetFetch::Top {
            robot,
            run,
            print,
            for_s,
        }) => fleet_top(&robot, &run, &on.reach(), &print, for_s),
        Some(FleetFetch::Certs(req)) => fleet_certs(req),
        None => fleet_command(&on.reach(), print, json, for_s),
    }
}

/// `stack-tools fleet certs`: the set, and what was written.
fn fleet_certs(req: stack_tools::fleet::certs::Request) -> ExitCode {
    match stack_tools::fleet::certs::write(&req) {
        Ok(files) => {
            for f in files {
                rt::out!("{}\n", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `stack-tools fleet`: the table (a terminal), or once as text or JSON.
fn fleet_command(
    reach: &stack_tools::fleet::Reach,
    print: Option<u16>,
    json: bool,
    for_s: f64,
) -> ExitCode {
    use stack_tools::fleet;
    use std::io::IsTerminal as _;
    let session = match fleet::session(reach) {
        Ok(s) => s,
        Err(e) => return usage_error(e),
    };
    if print.is_none() && !json && std::io::stdout().is_terminal() {
        return match fleet::attach(&session) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => usage_error(e),
        };
    }
    match fleet::watch(&session, for_s, |_| false) {
        Ok(f) if json => {
            rt::out!(
                "{}\n",
                serde_json::to_string_pretty(&fleet::to_json(&f)).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Ok(f) => {
            rt::out!(
                "{}",
                fleet::view::render_text(&f, print.unwrap_or(160).clamp(80, 1000))
            );
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `stack-tools fleet top ROBOT RUN`: its dashboard over Zenoh, once as text.
fn fleet_top(
    robot: &str,
    run: &str,
    reach: &stack_tools::fleet::Reach,
    size: &str,
    for_s: f64,
) -> ExitCode {
    let Ok((w, h)) = parse_size(size) else {
        return usage_error("--print: a size is COLUMNSxLINES, 20x10 to 1000x1000 (e.g. 120x40)");
    };
    if !ipc_types::fleet::is_key_safe(robot) || !ipc_types::fleet::is_key_safe(run) {
        return usage_error("ROBOT and RUN are names of A-Z, a-z, 0-9, '_' and '-'");
    }
    let d = stack_tools::fleet::session(reach)
        .and_then(|v| stack_tools::fleet::dashboard::snapshot(&v.session, robot, run, for_s));
    match d {
        Ok(d) => {
            rt::out!("{}", stack_tools::top::render_text(&d, w, h));
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `stack-tools fleet report ROBOT RUN`: the bytes of its report.json on stdout.
fn fleet_report(
    robot: &str,
    run: &str,
    reach: &stack_tools::fleet::Reach,
    timeout: f64,
) -> ExitCode {
    use ipc_types::fleet::{Query, query_key};
    use std::io::Write as _;
    if !ipc_types::fleet::is_key_safe(robot) || !ipc_types::fleet::is_key_safe(run) {
        return usage_error("ROBOT and RUN are names of A-Z, a-z, 0-9, '_' and '-'");
    }
    let bytes = stack_tools::fleet::session(reach).and_then(|v| {
        stack_tools::fleet::fetch(
            &v.session,
            &query_key(robot, run, Query::Report),
            timeout.clamp(0.1, 600.0),
        )
    });
    match bytes {
        Ok(b) => {
            let mut out = std::io::stdout().lock();
            match out.write_all(&b).and_then(|_| out.flush()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => usage_error(format!("stdout: {e}")),
            }
        }
        Err(e) => usage_error(e),
    }
}

/// How `compare` reports.
struct CompareOutput<'a> {
    allow_different: bool,
    json: bool,
    plot: Option<&'a Path>,
}

/// `supervisor compare`: the table (or JSON), the differences and cautions, each gate's line; exit 1
/// when a gate is crossed, 3 when gates were asked of runs that are not comparable (unless allowed),
/// 2 for bad usage or input.
fn compare(
    (a, b): (&Path, &Path),
    fail_if: &[stack_tools::compare::Threshold],
    out: CompareOutput,
) -> ExitCode {
    use stack_tools::compare::{
        Findings, cautions, differences, gates, ratios, read_report, table,
    };
    let (ra, rb) = match (read_report(a), read_report(b)) {
        (Ok(x), Ok(y)) => (x, y),
        (Err(e), _) | (_, Err(e)) => return usage_error(e),
    };
    let r = ratios(&ra, &rb);
    let f = match gates(&r, &rb, fail_if) {
        Ok(gates) => Findings {
            differences: differences(&ra, &rb),
            cautions: cautions(&ra, &rb),
            gates,
        },
        Err(e) => return usage_error(e),
    };
    let refused = !fail_if.is_empty() && !f.differences.is_empty() && !out.allow_different;
    let code = match (refused, f.gates.iter().any(|g| g.crossed)) {
        (true, _) => 3,
        (false, crossed) => u8::from(crossed),
    };
    if out.json {
        let v = stack_tools::compare::to_json((a, b), (&ra, &rb), &r, &f, code);
        rt::out!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        use rt::text::field;
        rt::out!(
            "A: {} ({}, {})\nB: {} ({}, {})\n{}",
            field(&a.display().to_string()),
            field(&ra.run_id),
            field(&ra.outcome),
            field(&b.display().to_string()),
            field(&rb.run_id),
            field(&rb.outcome),
            table(&r, &ra, &rb)
        );
    }
    for (name, x) in [("A", &ra), ("B", &rb)] {
        if x.metrics.1 > 0 {
            rt::warn!(
                "compare: warning: {name} has {} metrics this version does not define: not compared",
                x.metrics.1
            );
        }
    }
    if let Some(p) = out.plot {
        if let Err(e) = draw_compare_plot(a, b, p) {
            return usage_error(e);
        }
        rt::say!("compare: plot written to {}", p.display());
    }
    say_findings(&f, refused);
    ExitCode::from(code)
}

/// The differences, the cautions and each gate, on stderr.
fn say_findings(f: &stack_tools::compare::Findings, refused: bool) {
    for d in &f.differences {
        rt::warn!("compare: warning: the runs differ: {d}");
    }
    for c in &f.cautions {
        rt::say!("compare: caution: {c}");
    }
    if refused {
        rt::say!(
            "compare: the runs are not comparable, so the gates are not judged (exit 3; \
             --allow-different compares them anyway)"
        );
        return;
    }
    for g in &f.gates {
        let verdict = if g.crossed { "crossed" } else { "passed" };
        rt::say!("compare: gate {verdict}: {}", g.line());
    }
}

/// Both runs' distributions into `file`, drawn by `stack-plot` next to this binary.
fn draw_compare_plot(a: &Path, b: &Path, file: &Path) -> Result<(), stack_tools::ToolError> {
    use stack_tools::ToolError;
    let exe = std::env::current_exe().map_err(ToolError::OwnExecutable)?;
    let bin = exe.with_file_name("stack-plot");
    let status = std::process::Command::new(&bin)
        .arg("compare")
        .args([a, b, file])
        .status()
        .map_err(|source| ToolError::Run {
            bin: bin.display().to_string(),
            source,
        })?;
    status.success().then_some(()).ok_or(ToolError::Ended {
        bin: bin.display().to_string(),
        status,
    })
}

/// `stack-tools top`.
fn top_command(addr: &str, from: Option<&Path>, print: Option<&str>, for_s: f64) -> ExitCode {
    use stack_tools::top;
    use std::io::IsTerminal as _;
    let size = print.map_or(Ok((120, 40)), parse_size);
    let Ok((w, h)) = size else {
        return usage_error("--print: a size is COLUMNSxLINES, 20x10 to 1000x1000 (e.g. 120x40)");
    };
    let shown = match from {
        Some(path) => {
            robot_config::untrusted::read_bytes(path, robot_config::untrusted::RECORDING_LIMIT)
                .map_err(|source| stack_tools::ToolError::Read {
                    path: path.display().to_string(),
                    source,
                })
                .and_then(|b| top::replay(&b, &path.display().to_string()))
        }
        None if print.is_none() && std::io::stdout().is_terminal() => {
            return match top::attach(addr) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => usage_error(e),
            };
        }
        None => top::snapshot(
            addr,
            std::time::Duration::from_secs_f64(for_s.clamp(0.0, 3600.0)),
        ),
    };
    match shown {
        Ok(d) => {
            rt::out!("{}", top::render_text(&d, w, h));
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `COLUMNSxLINES`, each within 20..=1000 / 10..=1000.
fn parse_size(s: &str) -> Result<(u16, u16), ()> {
    let (w, h) = s.split_once('x').ok_or(())?;
    let (w, h): (u16, u16) = (w.parse().map_err(|_| ())?, h.parse().map_err(|_| ())?);
    ((20..=1000).contains(&w) && (10..=1000).contains(&h))
        .then_some((w, h))
        .ok_or(())
}
