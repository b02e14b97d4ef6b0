//! `simulate`: the lockstep run, its CSV, summary and figures.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use robot_config::Config;

use crate::lockstep::{Lockstep, Record};
use crate::summary::Summary;

/// Runs the lockstep simulation and writes `timeseries.csv`, `summary.json` and the figures into `out`.
pub fn simulate(cfg: &Config, duration: f64, out: &Path, plots: bool) -> Result<Summary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let start = Instant::now();
    let records = Lockstep::run(cfg, duration);
    let wall = start.elapsed().as_secs_f64();
    let mut summary = Summary::of(cfg, &records);
    summary.real_time_factor = Some(duration / wall.max(1e-9));
    write_csv(&out.join("timeseries.csv"), &records)?;
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )
    .context("writing summary.json")?;
    if plots {
        crate::plots::write_figures(out, cfg, &records)?;
    }
    Ok(summary)
}

fn write_csv(path: &Path, records: &[Record]) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    for r in records {
        w.serialize(r)?;
    }
    w.flush()?;
    Ok(())
}
