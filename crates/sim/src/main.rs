//! `simulate`: run the three cores in one process, in lockstep, and write timeseries.csv, summary.json
//! and the paper's Figures 3-8 as PNG.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rt::cli::ConfigArgs;

/// Run the plant driver, the controller and the estimator of the real-time stack in one process, in
/// lockstep (deterministic, faster than real time), and write timeseries.csv, summary.json and the
/// paper's Figures 3-8 as PNG. Exit codes: 0 done; 2 invalid usage or config; 1 an error writing.
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(flatten)]
    params: ConfigArgs,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 40.0)]
    duration: f64,
    /// Output directory.
    #[arg(long, default_value = "out/simulate")]
    out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    no_plots: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let cfg = match cli.params.load(cli.duration) {
        Ok(c) => c,
        Err(code) => return code,
    };
    for w in plant_proc::checks::stability_warnings(&cfg) {
        rt::say!("simulate: warning: {w}");
    }
    match sim::simulate::simulate(&cfg, cli.duration, &cli.out, !cli.no_plots) {
        Ok(s) => {
            print!("{}", s.table());
            rt::outln!("wrote {}", cli.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            rt::say!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
