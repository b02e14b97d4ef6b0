//! `replay --out DIR`: what a what-if or a resim computed beside what was recorded, tick by tick, as
//! a CSV and a figure on the time axis. DIR is created and must not exist (nothing is replaced, no
//! link is followed); inside it the files are created new.

use std::path::{Path, PathBuf};

use controller_proc::ControllerOutput;
use sim::plots::{Panel, Series, Timed, figure, series};

use super::ReplayError;
use super::controller::CommandRow;
use super::resim::ResimRow;

/// The fresh directory `dir`.
fn create_dir(dir: &Path) -> Result<(), ReplayError> {
    std::fs::create_dir(dir).map_err(|e| ReplayError::Write {
        path: format!(
            "{} (--out must name a directory that does not exist)",
            dir.display()
        ),
        source: e,
    })
}

/// `rows` as CSV into `dir/name`: the header, then one line a row (its seq, then its values).
fn write_csv<R>(
    dir: &Path,
    name: &str,
    header: &[&str],
    rows: &[R],
    line: impl Fn(&R) -> (u64, Vec<f64>),
) -> Result<PathBuf, ReplayError> {
    let path = dir.join(name);
    let io = |e: std::io::Error| ReplayError::Write {
        path: path.display().to_string(),
        source: e,
    };
    let file = super::export::create_new(&path).map_err(io)?;
    let mut w = csv::Writer::from_writer(std::io::BufWriter::new(file));
    let csv = |e: csv::Error| io(std::io::Error::other(e));
    w.write_record(header).map_err(csv)?;
    for r in rows {
        let (seq, values) = line(r);
        let values = values.iter().map(|v| format!("{v:?}"));
        w.write_record(std::iter::once(seq.to_string()).chain(values))
            .map_err(csv)?;
    }
    w.flush().map_err(io)?;
    Ok(path)
}

/// The figure of `rows` into `dir/name`.
fn write_png<R: Timed>(
    dir: &Path,
    name: &str,
    title: &str,
    panels: Vec<Panel<R>>,
    rows: &[R],
) -> Result<PathBuf, ReplayError> {
    let path = dir.join(name);
    let span = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => (a.t(), b.t().max(a.t() + 1e-3)),
        _ => (0.0, 1.0),
    };
    figure(&path, title, panels, rows, span).map_err(|e| ReplayError::Write {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    })?;
    Ok(path)
}

/// The series of one field of a command, recorded and replayed, on each axis.
fn both(name: &str, f: fn(&ControllerOutput) -> [f64; 2]) -> Vec<Series<'static, CommandRow>> {
    let mut v = Vec::new();
    for (i, axis) in ["x", "y"].into_iter().enumerate() {
        v.push(series(
            &format!("{name} {axis} recorded"),
            move |r: &CommandRow| f(&r.recorded)[i],
        ));
        v.push(series(
            &format!("{name} {axis} replayed"),
            move |r: &CommandRow| r.replayed.map_or(f64::NAN, |o| f(&o)[i]),
        ));
    }
    v
}

/// A what-if's commands: the recorded and the replayed force u, TDE error and adaptive gain.
pub fn write_what_if(dir: &Path, rows: &[CommandRow]) -> Result<Vec<PathBuf>, ReplayError> {
    create_dir(dir)?;
    let header = [
        "seq",
        "t_s",
        "u_x_recorded",
        "u_y_recorded",
        "u_x_replayed",
        "u_y_replayed",
        "tde_error_x_recorded",
        "tde_error_y_recorded",
        "tde_error_x_replayed",
        "tde_error_y_replayed",
        "adaptive_gain_x_recorded",
        "adaptive_gain_y_recorded",
        "adaptive_gain_x_replayed",
        "adaptive_gain_y_replayed",
    ];
    let nan = [f64::NAN; 2];
    let csv = write_csv(dir, "commands.csv", &header, rows, |r| {
        let p = r.replayed;
        let [u, e, w] = [
            p.map_or(nan, |o| o.u),
            p.map_or(nan, |o| o.tde_error),
            p.map_or(nan, |o| o.adaptive_gain),
        ];
        let o = &r.recorded;
        let values = vec![
            r.t,
            o.u[0],
            o.u[1],
            u[0],
            u[1],
            o.tde_error[0],
            o.tde_error[1],
            e[0],
            e[1],
            o.adaptive_gain[0],
            o.adaptive_gain[1],
            w[0],
            w[1],
        ];
        (r.seq, values)
    })?;
    let panels: Vec<Panel<CommandRow>> = vec![
        ("u (N)", both("u", |o| o.u)),
        ("TDE error (N)", both("TDE error", |o| o.tde_error)),
    ];
    let title = "what-if: recorded and replayed commands";
    let png = write_png(dir, "commands.png", title, panels, rows)?;
    Ok(vec![csv, png])
}

/// A resim's ticks: the recorded and the resimulated position and command.
pub fn write_resim(dir: &Path, rows: &[ResimRow]) -> Result<Vec<PathBuf>, ReplayError> {
    create_dir(dir)?;
    let header = [
        "seq",
        "t_s",
        "x_recorded",
        "y_recorded",
        "x_resim",
        "y_resim",
        "u_x_recorded",
        "u_y_recorded",
        "u_x_resim",
        "u_y_resim",
    ];
    let csv = write_csv(dir, "resim.csv", &header, rows, |r| {
        let values = vec![
            r.t,
            r.recorded_x[0],
            r.recorded_x[1],
            r.resim_x[0],
            r.resim_x[1],
            r.recorded_u[0],
            r.recorded_u[1],
            r.resim_u[0],
            r.resim_u[1],
        ];
        (r.seq, values)
    })?;
    let panels: Vec<Panel<ResimRow>> = vec![
        (
            "|x - x_recorded| (um)",
            vec![series("deviation", |r: &ResimRow| {
                (r.resim_x[0] - r.recorded_x[0]).hypot(r.resim_x[1] - r.recorded_x[1]) * 1e6
            })],
        ),
        (
            "u (N)",
            vec![
                series("u x recorded", |r: &ResimRow| r.recorded_u[0]),
                series("u x resim", |r: &ResimRow| r.resim_u[0]),
                series("u y recorded", |r: &ResimRow| r.recorded_u[1]),
                series("u y resim", |r: &ResimRow| r.resim_u[1]),
            ],
        ),
    ];
    let title = "resim: the recorded run and the lockstep from it";
    let png = write_png(dir, "resim.png", title, panels, rows)?;
    Ok(vec![csv, png])
}
