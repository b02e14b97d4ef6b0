use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use robot_config::{Config, Preset};

/// Supervisor of the real-time adaptive robust admittance control stack (TDE, duality-principle
/// impedance selection) for a simulated 2-DOF five-bar parallel robot.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the three cores in one process, in lockstep (deterministic, faster than real time), and
    /// write timeseries.csv, summary.json and the paper's Figures 3-8 as PNG.
    Simulate {
        /// Parameter preset: `default` (stable at 1 kHz) or `paper` (the paper's literal values).
        #[arg(long, default_value = "default")]
        preset: Preset,
        /// TOML file merged over the preset (see `print-config` for every field).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulated duration, s.
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        /// Output directory.
        #[arg(long, default_value = "out/simulate")]
        out: PathBuf,
        /// Skip the PNG figures.
        #[arg(long)]
        no_plots: bool,
    },
    /// Print the full configuration of a preset (every field, with its value) as TOML.
    PrintConfig {
        #[arg(long, default_value = "default")]
        preset: Preset,
    },
}

fn load(preset: Preset, file: Option<&std::path::Path>) -> Result<Config, ExitCode> {
    Config::load(preset, file).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::PrintConfig { preset } => {
            print!("{}", Config::preset(preset).to_toml());
            ExitCode::SUCCESS
        }
        Command::Simulate {
            preset,
            config,
            duration,
            out,
            no_plots,
        } => {
            let cfg = match load(preset, config.as_deref()) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if !(duration.is_finite() && duration > 0.0) {
                eprintln!("error: --duration must be a positive number of seconds");
                return ExitCode::from(2);
            }
            match supervisor::simulate::simulate(&cfg, duration, &out, !no_plots) {
                Ok(s) => {
                    print!("{}", s.table());
                    println!("wrote {}", out.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::from(1)
                }
            }
        }
    }
}
