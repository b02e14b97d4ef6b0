//! stack-plot: the percentile plots of the stack's reports, on HdrHistogram's nines axis, from their
//! `.hgrm` files (drawn by `latency-plot`). `supervisor run` runs `stack-plot run` after every child
//! has ended, and `supervisor compare --plot` runs `stack-plot compare`, so the supervisor's real-time
//! binary links no plotting.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use latency_plot::{Curve, Panel, parse_hgrm, render_png};
use report_format::Metric;
use report_format::ReportDir;

/// The percentile plots of the stack's reports (from their .hgrm files).
#[derive(Parser)]
#[command(name = "stack-plot", version = rt::VERSION, about)]
struct Cli {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Draw DIR/latency.png: every metric of one report directory, latencies in one panel, periods and
    /// host stalls in another (written through the report directory's safe writes).
    Run {
        /// A report directory (its .hgrm files are read; latency.png is written there).
        dir: PathBuf,
        /// The plot's title.
        #[arg(long, default_value = "latency percentiles")]
        title: String,
    },
    /// Draw two report directories A and B overlaid, one panel per metric, into FILE (created or
    /// replaced; a symlink there is refused).
    Compare {
        /// The report directory of the reference run.
        a: PathBuf,
        /// The report directory of the run compared with it.
        b: PathBuf,
        /// The PNG written (created or replaced; a symlink there is refused).
        file: PathBuf,
    },
}

/// The curve of one metric from a report directory's `.hgrm`, or, where there is none (a run whose
/// supervisor was killed writes no `.hgrm`), from its `.hlog` interval log; None when it has no
/// samples or neither file.
fn hgrm_curve(dir: &Path, m: Metric, label: &str) -> Option<Curve> {
    use robot_config::untrusted::{REPORT_LIMIT, read_text};
    let hgrm = dir.join(format!("{}.hgrm", m.name()));
    let text = match read_text(&hgrm, REPORT_LIMIT) {
        Ok(text) => text,
        Err(_) => hlog_distribution(&dir.join(format!("{}.hlog", m.name())))?,
    };
    parse_hgrm(label, &text).ok()
}

/// The `.hgrm` text of the interval log at `path`: its intervals summed.
fn hlog_distribution(path: &Path) -> Option<String> {
    let bytes =
        robot_config::untrusted::read_bytes(path, robot_config::untrusted::REPORT_LIMIT).ok()?;
    match report_format::hlog::read(&bytes) {
        Ok(h) => Some(report_format::percentile_distribution(&h)),
        Err(report_format::hlog::HlogError::Empty) => None,
        Err(e) => {
            rt::warn!("stack-plot: warning: {}: {e}", path.display());
            None
        }
    }
}

/// `latency.png` of a report directory.
fn run_png(dir: &Path, title: &str) -> Result<Vec<u8>> {
    let panel = |name: &str, periods: bool| Panel {
        title: name.to_string(),
        curves: Metric::ALL
            .iter()
            .filter(|m| m.is_period_or_stall() == periods)
            .filter_map(|m| hgrm_curve(dir, *m, m.name()))
            .collect(),
    };
    let panels = [
        panel("latencies", false),
        panel("periods and host stalls", true),
    ];
    if panels.iter().all(|p| p.curves.is_empty()) {
        anyhow::bail!(
            "{}: no report there (no .hgrm or .hlog file with samples)",
            dir.display()
        );
    }
    Ok(render_png(title, &panels, 2)?)
}

/// The overlaid plot of two report directories: one panel per metric, A and B in it.
fn compare_png(a: &Path, b: &Path) -> Result<Vec<u8>> {
    let panels: Vec<Panel> = Metric::ALL
        .iter()
        .map(|m| Panel {
            title: m.name().to_string(),
            curves: [(a, "A"), (b, "B")]
                .into_iter()
                .filter_map(|(d, l)| hgrm_curve(d, *m, &format!("{l}: {}", d.display())))
                .collect(),
        })
        .collect();
    Ok(render_png("A against B", &panels, 3)?)
}

/// Writes a plot to `path` (a path the user named): created or truncated, never through a symlink.
fn write_file(path: &Path, png: &[u8]) -> Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o644)
        .custom_flags(rt::sys::O_NOFOLLOW | rt::sys::O_NONBLOCK)
        .open(path)
        .and_then(|mut f| {
            if !f.metadata()?.is_file() {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "not a regular file (a FIFO or a device is refused)",
                ));
            }
            f.write_all(png)
        })
        .with_context(|| format!("writing {}", path.display()))
}

fn main() -> ExitCode {
    let cli = rt::docs::parse::<Cli>();
    cli.verbosity.apply();
    let done = match cli.command {
        Command::Run { dir, title } => run_png(&dir, &title).and_then(|png| {
            let d = ReportDir::open(&dir)?;
            Ok(d.write("latency.png", &png)?)
        }),
        Command::Compare { a, b, file } => {
            compare_png(&a, &b).and_then(|png| write_file(&file, &png))
        }
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            rt::error!("stack-plot: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
