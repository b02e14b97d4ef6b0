//! `simulate`: the lockstep run, its CSV, summary and figures.

use std::path::Path;
use std::time::Instant;

use robot_config::Config;

use crate::error::{SimError, io};
use crate::lockstep::{Lockstep, OnTrip, Record};
use crate::summary::Summary;

type Result<T> = std::result::Result<T, SimError>;

/// How long a simulation runs before it shows its progress.
const SHOW_PROGRESS_AFTER: std::time::Duration = std::time::Duration::from_secs(2);

/// Runs the lockstep simulation and writes `timeseries.csv`, `summary.json` and the figures into `out`.
pub fn simulate(
    cfg: &Config,
    duration: f64,
    on_trip: OnTrip,
    out: &Path,
    plots: bool,
) -> Result<Summary> {
    std::fs::create_dir_all(out).map_err(io("creating", out))?;
    let start = Instant::now();
    // A bar only for a run that has already taken a few seconds (most take well under one).
    let mut bar = None;
    let run = Lockstep::run_watched(cfg, duration, on_trip, |done_s| {
        if bar.is_none() && start.elapsed() > SHOW_PROGRESS_AFTER {
            let total = duration.ceil() as u64;
            bar = Some(progress::Progress::counted(
                "simulate",
                total,
                "simulated s",
            ));
        }
        if let Some(b) = &bar {
            b.set(done_s);
        }
    });
    drop(bar);
    let wall = start.elapsed().as_secs_f64();
    let mut summary = Summary::of(cfg, &run);
    let simulated = run.records.len() as f64 * cfg.timing.period_s();
    summary.real_time_factor = Some(simulated / wall.max(1e-9));
    let records = &run.records;
    write_csv(&out.join("timeseries.csv"), records)?;
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|source| SimError::Json {
        path: json.display().to_string(),
        source,
    })?;
    std::fs::write(&json, text).map_err(io("writing", &json))?;
    if plots {
        crate::plots::write_figures(out, cfg, records)?;
    }
    Ok(summary)
}

fn write_csv(path: &Path, records: &[Record]) -> Result<()> {
    let err = |source| SimError::Csv {
        path: path.display().to_string(),
        source,
    };
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    for r in records {
        w.serialize(r).map_err(err)?;
    }
    w.flush().map_err(io("writing", path))?;
    Ok(())
}
