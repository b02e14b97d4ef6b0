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
    /// Every robot and run on Zenoh, `fleet report`, `fleet top` and `fleet certs`: the fleet's
    /// own binary, `stack-fleet`, beside this one, run with the rest of the line (`stack-tools
    /// fleet --help` is its help). It is the one tool that links Zenoh, so it is built apart:
    /// `cargo build --release --workspace` (or `-p stack-fleet`). Exit 2 when it was not built.
    #[command(disable_help_flag = true)]
    Fleet {
        /// The fleet command's arguments (`stack-fleet --help`).
        #[arg(
            trailing_var_arg = true,
            allow_hyphen_values = true,
            value_name = "ARGS"
        )]
        args: Vec<std::ffi::OsString>,
    },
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
        Command::Fleet { args } => fleet_main(&args),
    }
}

/// `stack-tools fleet ARGS`: `stack-fleet ARGS`, the binary beside this one, in this process's place
/// (its exit code is the command's). Its own verbosity comes through RUST_LOG, which
/// [`rt::verbosity::Verbosity::apply`] set.
fn fleet_main(args: &[std::ffi::OsString]) -> ExitCode {
    use std::os::unix::process::CommandExt as _;
    let exe = match std::env::current_exe() {
        Ok(e) => e.with_file_name("stack-fleet"),
        Err(e) => return usage_error(stack_tools::ToolError::OwnExecutable(e)),
    };
    if !exe.is_file() {
        return usage_error(format_args!(
            "{}: the fleet's commands are the stack-fleet binary, which links Zenoh and is not \
             built by `cargo build --release`: build it with `cargo build --release -p \
             stack-fleet` (or `--workspace`)",
            exe.display()
        ));
    }
    let e = std::process::Command::new(&exe).args(args).exec();
    usage_error(stack_tools::ToolError::Run {
        bin: exe.display().to_string(),
        source: e,
    })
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
    let size = print.map_or(Some((120, 40)), top::parse_size);
    let Some((w, h)) = size else {
        return usage_error(top::SIZE_USAGE);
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
