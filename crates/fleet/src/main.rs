//! `stack-fleet` (`stack-tools fleet` runs it): the fleet's viewer over Zenoh and its certificates.
//! The one tool that links Zenoh, built apart from the main job (`cargo build --release -p
//! stack-fleet`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rt::cli::usage_error;

/// Every robot and run on Zenoh (each stack's bridge: `supervisor run --zenoh`), as a table
/// refreshed 4 times a second: robot, run, preset, state, the age of the newest status, the
/// rate, missed commands, the worst wake-up, the last safe stop and its reason, the gaps in the
/// status. `q` quits. Without a terminal on stdout, or with --print, one table as text after
/// --for seconds. Exit 2 when Zenoh cannot be reached.
#[derive(Parser)]
#[command(name = "stack-fleet", version = rt::VERSION, about, long_about)]
struct Cli {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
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
    fn reach(&self) -> stack_fleet::Reach {
        stack_fleet::Reach {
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
        /// The robot (`fleet.robot` of its stack), as the table shows it.
        robot: String,
        /// The run id, as the table shows it.
        run: String,
        /// How long to wait for the answer, s.
        #[arg(long, value_name = "SECONDS", default_value_t = 5.0)]
        timeout: f64,
    },
    /// One run's dashboard (`top`'s), fed over Zenoh, printed once as text (COLUMNSxLINES) after
    /// --for seconds (in the table, Enter on a run opens it live).
    Top {
        /// The robot (`fleet.robot` of its stack), as the table shows it.
        robot: String,
        /// The run id, as the table shows it.
        run: String,
        /// The screen's size, COLUMNSxLINES (20x10 to 1000x1000).
        #[arg(long, value_name = "SIZE", default_value = "120x40")]
        print: String,
        /// How long to watch the run first, s.
        #[arg(long = "for", value_name = "SECONDS", default_value_t = 3.0)]
        for_s: f64,
    },
    /// Writes a fleet's certificates and Zenoh configs into DIR: a CA, then per robot and viewer
    /// its certificate (common name: its name), its key (0600) and its Zenoh config (mutual TLS,
    /// and access rules by which a robot publishes and answers only under its own keys and a
    /// viewer only subscribes and queries). Files are never overwritten. Exit 2 on any error.
    Certs(stack_fleet::certs::Request),
}

fn main() -> ExitCode {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    fleet_main(cli.fetch, &cli.on, cli.print, cli.json, cli.for_s)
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
fn fleet_certs(req: stack_fleet::certs::Request) -> ExitCode {
    match stack_fleet::certs::write(&req) {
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
    reach: &stack_fleet::Reach,
    print: Option<u16>,
    json: bool,
    for_s: f64,
) -> ExitCode {
    use stack_fleet as fleet;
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
    reach: &stack_fleet::Reach,
    size: &str,
    for_s: f64,
) -> ExitCode {
    let Some((w, h)) = stack_tools::top::parse_size(size) else {
        return usage_error(stack_tools::top::SIZE_USAGE);
    };
    if !ipc_types::fleet::is_key_safe(robot) || !ipc_types::fleet::is_key_safe(run) {
        return usage_error("ROBOT and RUN are names of A-Z, a-z, 0-9, '_' and '-'");
    }
    let d = stack_fleet::session(reach)
        .and_then(|v| stack_fleet::dashboard::snapshot(&v.session, robot, run, for_s));
    match d {
        Ok(d) => {
            rt::out!("{}", stack_tools::top::render_text(&d, w, h));
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `stack-tools fleet report ROBOT RUN`: the bytes of its report.json on stdout.
fn fleet_report(robot: &str, run: &str, reach: &stack_fleet::Reach, timeout: f64) -> ExitCode {
    use ipc_types::fleet::{Query, query_key};
    use std::io::Write as _;
    if !ipc_types::fleet::is_key_safe(robot) || !ipc_types::fleet::is_key_safe(run) {
        return usage_error("ROBOT and RUN are names of A-Z, a-z, 0-9, '_' and '-'");
    }
    let bytes = stack_fleet::session(reach).and_then(|v| {
        stack_fleet::fetch(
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
