//! `simulate`: the lockstep run, its CSV, summary and figures.

use std::path::Path;
use std::time::Instant;

use robot_config::Config;

/// What failed in writing the lockstep run's files.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{what} {path}: {cause}")]
    Io {
        what: &'static str,
        path: String,
        cause: String,
    },
    #[error(transparent)]
    Plot(#[from] latency_plot::PlotError),
}

type Result<T> = std::result::Result<T, SimError>;

/// The error of `what` on `path`.
pub(crate) fn io(
    what: &'static str,
    path: &Path,
) -> impl FnOnce(&dyn std::fmt::Display) -> SimError {
    let path = path.display().to_string();
    move |e| SimError::Io {
        what,
        path,
        cause: e.to_string(),
    }
}

use crate::lockstep::{Lockstep, OnTrip, Record};
use crate::summary::Summary;

/// Runs the lockstep simulation and writes `timeseries.csv`, `summary.json` and the figures into `out`.
pub fn simulate(
    cfg: &Config,
    duration: f64,
    on_trip: OnTrip,
    out: &Path,
    plots: bool,
) -> Result<Summary> {
    std::fs::create_dir_all(out).map_err(|e| io("creating", out)(&e))?;
    let start = Instant::now();
    let run = Lockstep::run(cfg, duration, on_trip);
    let wall = start.elapsed().as_secs_f64();
    let mut summary = Summary::of(cfg, &run);
    let simulated = run.records.len() as f64 * cfg.timing.period_s();
    summary.real_time_factor = Some(simulated / wall.max(1e-9));
    let records = &run.records;
    write_csv(&out.join("timeseries.csv"), records)?;
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| io("encoding", &json)(&e))?;
    std::fs::write(&json, text).map_err(|e| io("writing", &json)(&e))?;
    if plots {
        crate::plots::write_figures(out, cfg, records)?;
    }
    Ok(summary)
}

fn write_csv(path: &Path, records: &[Record]) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| io("writing", path)(e);
    let mut w = csv::Writer::from_path(path).map_err(|e| err(&e))?;
    for r in records {
        w.serialize(r).map_err(|e| err(&e))?;
    }
    w.flush().map_err(|e| err(&e))?;
    Ok(())
}
