//! `simulate`: run the three cores in one process, in lockstep, and write timeseries.csv, summary.json
//! and the paper's Figures 3-8 as PNG.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rt::cli::ConfigArgs;

/// Run the plant driver, the controller and the estimator of the real-time stack in one process, in
/// lockstep (deterministic, faster than real time), watched by the supervisor's own safety triggers,
/// and write timeseries.csv, summary.json and the paper's Figures 3-8 as PNG. The first trigger that
/// trips brakes the plant, as in the real stack, and ends the run once it is held (`--no-stop`: it is
/// only reported). Exit codes: 0 done, no trigger tripped; 3 a trigger tripped (summary.json
/// `would_trip` says which and when; also with --no-stop); 2 invalid usage or config; 1 an error
/// writing.
#[derive(Parser)]
#[command(
    name = "simulate",
    version = rt::VERSION,
    about,
    long_about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    #[command(flatten)]
    params: ConfigArgs,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 40.0, allow_negative_numbers = true)]
    duration: f64,
    /// Output directory.
    #[arg(long, default_value = "out/simulate")]
    out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    no_plots: bool,
    /// Run on after a trigger trips (it is reported, the plant is not braked): for studying a
    /// scenario that the real stack would stop.
    #[arg(long)]
    no_stop: bool,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Compute every lockstep figure that docs/RESULTS.md publishes (the presets, f_d, the stress
    /// scenarios, the sub-steps, the chaotic vertical `paper`: 35 runs of 40 s) and print the block,
    /// or put it into FILE between its marker lines. Exit 1 with `--check` when FILE's block differs.
    Results {
        /// Replace the block in this Markdown file (it must hold the two marker lines).
        #[arg(long, value_name = "FILE", conflicts_with = "check")]
        write: Option<PathBuf>,
        /// Compare the block in this file with the binary's, exit 1 when it differs.
        #[arg(long, value_name = "FILE")]
        check: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    if let Some(Command::Results { write, check }) = cli.command {
        return sim::results_cmd::run(write.as_deref(), check.as_deref());
    }
    let cfg = match cli.params.load(cli.duration) {
        Ok(c) => c,
        Err(code) => return code,
    };
    for w in five_bar::stability::stability_warnings(&cfg) {
        rt::warn!("simulate: warning: {w}");
    }
    let on_trip = if cli.no_stop {
        sim::lockstep::OnTrip::RunOn
    } else {
        sim::lockstep::OnTrip::Stop
    };
    match sim::simulate::simulate(&cfg, cli.duration, on_trip, &cli.out, !cli.no_plots) {
        Ok(s) => {
            print!("{}", s.table());
            rt::outln!("wrote {}", cli.out.display());
            if s.would_trip.is_some() {
                ExitCode::from(3)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            rt::error!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
