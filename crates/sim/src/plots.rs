//! PNG figures of a lockstep run that reproduce the paper's Figures 3 to 8 (pure-Rust rendering with an
//! embedded font: no system font library needed).
//!
//! Every sample counts: each series is drawn as its min/max envelope per pixel column, so a one-period
//! spike is never lost. Each panel has two plots: the start-up (the first 2 s) with its own y range,
//! and the rest of the run with a y range chosen for the steady state (a start-up transient does not
//! flatten a 0.1 mm steady state). Bounds and limits are lines; legends sit outside the data.

use std::path::Path;

use crate::error::{SimError, io};

type Result<T> = std::result::Result<T, SimError>;

/// A drawing error of plotters.
fn drawing(e: impl std::fmt::Display) -> SimError {
    SimError::Plot(latency_plot::PlotError::Draw(e.to_string()))
}
use latency_plot::ensure_font;
use plotters::coord::Shift;
use plotters::prelude::*;
use robot_config::Config;

use crate::lockstep::Record;

/// A row of data on the time axis: a lockstep record, or a replay's row (`stack-tools replay --out`).
pub trait Timed {
    /// Simulated time, s.
    fn t(&self) -> f64;
}

impl Timed for Record {
    fn t(&self) -> f64 {
        self.t
    }
}

/// A series: its legend, its value, whether it is a bound or a limit (drawn thin and dark), and
/// whether the y range must hold it.
pub struct Series<'a, R = Record> {
    name: String,
    value: Box<dyn Fn(&R) -> f64 + 'a>,
    bound: bool,
    scales: bool,
}

fn s<'a>(name: &str, f: impl Fn(&Record) -> f64 + 'a) -> Series<'a> {
    series(name, f)
}

/// A data series named `name`, of rows of any kind.
pub fn series<'a, R>(name: &str, f: impl Fn(&R) -> f64 + 'a) -> Series<'a, R> {
    Series {
        name: name.to_string(),
        value: Box::new(f),
        bound: false,
        scales: true,
    }
}

/// A constant bound or true value; its legend gives its value. The y range is chosen for the data:
/// a bound far from it is left out of the plot (not of the legend).
fn line<'a, R>(name: &str, v: f64) -> Series<'a, R> {
    Series {
        name: format!("{name} = {v:.3}"),
        value: Box::new(move |_| v),
        bound: true,
        scales: false,
    }
}

/// A constant limit the y range always holds (the point of the figure is how close the data come).
fn limit<'a, R>(name: &str, v: f64) -> Series<'a, R> {
    Series {
        scales: true,
        ..line(name, v)
    }
}

/// A panel: its y label and its series.
pub type Panel<'a, R = Record> = (&'a str, Vec<Series<'a, R>>);

/// Where the start-up plot ends and the steady-state plot begins, s.
const STARTUP_S: f64 = 2.0;
const WIDTH: u32 = 1200;

fn color(i: usize, bound: bool) -> RGBAColor {
    if bound {
        RGBAColor(60, 60, 60, 0.9)
    } else {
        Palette99::pick(i).to_rgba()
    }
}

/// The min/max envelope of `f` over `records` in `columns` columns of time from `t0` to `t1`: a
/// polyline through each column's min and max, so every sample is inside what is drawn.
fn envelope<R: Timed>(
    records: &[R],
    f: &dyn Fn(&R) -> f64,
    (t0, t1): (f64, f64),
    columns: usize,
) -> Vec<(f64, f64)> {
    let mut cols: Vec<Option<(f64, f64)>> = vec![None; columns];
    let width = (t1 - t0).max(1e-12);
    for r in records.iter().filter(|r| r.t() >= t0 && r.t() <= t1) {
        let v = f(r);
        if !v.is_finite() {
            continue;
        }
        let c = (((r.t() - t0) / width) * columns as f64) as usize;
        let c = c.min(columns - 1);
        cols[c] = Some(match cols[c] {
            None => (v, v),
            Some((lo, hi)) => (lo.min(v), hi.max(v)),
        });
    }
    let mut pts = Vec::with_capacity(2 * columns);
    for (c, mm) in cols.iter().enumerate() {
        if let Some((lo, hi)) = mm {
            let t = t0 + (c as f64 + 0.5) / columns as f64 * width;
            pts.push((t, *lo));
            pts.push((t, *hi));
        }
    }
    pts
}

/// The y range of the series that scale it over t in [t0, t1], padded.
fn y_range<R: Timed>(records: &[R], series: &[Series<R>], (t0, t1): (f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for sr in series.iter().filter(|s| s.scales) {
        for r in records.iter().filter(|r| r.t() >= t0 && r.t() <= t1) {
            let v = (sr.value)(r);
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9 * (1.0 + hi.abs()));
    (lo - pad, hi + pad)
}

/// One plot of a panel: every series over [t0, t1].
fn plot<R: Timed>(
    area: &DrawingArea<BitMapBackend, Shift>,
    records: &[R],
    (ylabel, series): (&str, &[Series<R>]),
    span: (f64, f64),
    caption: &str,
) -> Result<()> {
    let (lo, hi) = y_range(records, series, span);
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .caption(caption, ("sans-serif", 15))
        .x_label_area_size(36)
        .y_label_area_size(72)
        .build_cartesian_2d(span.0..span.1, lo..hi)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .x_labels(if span.1 - span.0 <= STARTUP_S { 5 } else { 10 })
        .x_desc("t (s)")
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(drawing)?;
    let columns = (area.dim_in_pixel().0 as usize).max(10);
    // The data first, the bounds and true values on top (thin and dark, never hidden under data).
    let order = series
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.bound)
        .chain(series.iter().enumerate().filter(|(_, s)| s.bound));
    for (i, sr) in order {
        let c = color(i, sr.bound);
        // A bound beyond the data's range is not drawn there (its value is in the legend).
        if sr.bound
            && records
                .first()
                .is_some_and(|r| !(lo..=hi).contains(&(sr.value)(r)))
        {
            continue;
        }
        let pts: Vec<(f64, f64)> = envelope(records, &sr.value, span, columns)
            .into_iter()
            // Outside the steady-state range: drawn at its edge, as a clipped line would be.
            .map(|(t, v)| (t, v.clamp(lo, hi)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(1)))
            .map_err(drawing)?;
    }
    Ok(())
}

/// The legend of a panel, in its own strip beside the plots.
fn legend<R>(area: &DrawingArea<BitMapBackend, Shift>, series: &[Series<R>]) -> Result<()> {
    for (i, sr) in series.iter().enumerate() {
        let y = 30 + 22 * i as i32;
        let c = color(i, sr.bound);
        area.draw(&PathElement::new(
            vec![(8, y), (30, y)],
            c.stroke_width(if sr.bound { 1 } else { 3 }),
        ))
        .map_err(drawing)?;
        area.draw(&Text::new(
            sr.name.clone(),
            (36, y - 8),
            ("sans-serif", 13).into_font(),
        ))
        .map_err(drawing)?;
    }
    Ok(())
}

/// One figure: stacked panels, each a start-up plot (its first 2 s), a steady-state plot and a
/// legend, over `span` of simulated time.
pub fn figure<R: Timed>(
    path: &Path,
    title: &str,
    panels: Vec<Panel<R>>,
    records: &[R],
    span: (f64, f64),
) -> Result<()> {
    ensure_font();
    let (w, h) = (WIDTH, 340 * panels.len() as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    draw_figure(&mut buf, (w, h), title, panels, records, span)?;
    let png = latency_plot::encode_png(&buf, w, h).map_err(SimError::Plot)?;
    std::fs::write(path, png).map_err(io("writing", path))
}

/// The figure's panels drawn into the RGB buffer `buf` of `size`.
fn draw_figure<R: Timed>(
    buf: &mut [u8],
    size: (u32, u32),
    title: &str,
    panels: Vec<Panel<R>>,
    records: &[R],
    (t0, t_end): (f64, f64),
) -> Result<()> {
    let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(drawing)?;
    let areas = root.split_evenly((panels.len(), 1));
    let startup_end = (t0 + STARTUP_S).min(t_end);
    for (area, (ylabel, series)) in areas.iter().zip(panels) {
        let w = WIDTH as i32;
        let (left, rest) = area.split_horizontally(w * 22 / 100);
        let (mid, right) = rest.split_horizontally(w * 56 / 100);
        plot(
            &left,
            records,
            (ylabel, &series),
            (t0, startup_end),
            "start-up",
        )
        .map_err(drawing)?;
        plot(
            &mid,
            records,
            (ylabel, &series),
            (startup_end, t_end.max(startup_end + 1e-3)),
            "steady state (every sample: min/max per pixel column)",
        )
        .map_err(drawing)?;
        legend(&right, &series).map_err(drawing)?;
    }
    root.present().map_err(drawing)?;
    Ok(())
}

/// A figure: its file, its title, its panels.
type Figure = (&'static str, String, Vec<Panel<'static>>);

/// Figures 3 to 6: the estimates, the desired impedance, the control force, the adaptive gains.
fn estimation_and_control_figures(cfg: &Config) -> Vec<Figure> {
    let mut v = vec![estimation_figure(cfg)];
    v.extend(control_figures(cfg));
    v
}

/// Fig. 3: the estimates against the true environment, and the other estimator run open loop.
fn estimation_figure(cfg: &Config) -> Figure {
    let preset = cfg.preset.to_string();
    let (k, d) = (cfg.environment.stiffness, cfg.environment.damping);
    // The estimator method not in the loop, run on the same samples.
    let other = match cfg.estimator.method {
        robot_config::EstimatorMethod::Gradient => "RLS",
        robot_config::EstimatorMethod::Rls => "gradient",
    };
    let truth = |name: &str, v: [f64; 2]| -> Vec<Series<'static>> {
        if v[0] == v[1] {
            vec![line(&format!("{name} (true, x and y)"), v[0])]
        } else {
            vec![
                line(&format!("{name} x (true)"), v[0]),
                line(&format!("{name} y (true)"), v[1]),
            ]
        }
    };
    let with = |mut a: Vec<Series<'static>>, b: Vec<Series<'static>>| {
        a.extend(b);
        a
    };
    (
        "fig3_estimation.png",
        format!("Fig. 3 - environment stiffness and damping estimates (preset {preset})"),
        vec![
            (
                "stiffness (N/m)",
                with(
                    truth("k_e", k),
                    vec![
                        s("k_hat_e x", |r| r.k_hat_x),
                        s("k_hat_e y", |r| r.k_hat_y),
                        s(&format!("{other} x (open loop)"), |r| r.k_hat_alt_x),
                        s(&format!("{other} y (open loop)"), |r| r.k_hat_alt_y),
                    ],
                ),
            ),
            (
                "damping (N s/m)",
                with(
                    truth("d_e", d),
                    vec![
                        s("d_hat_e x", |r| r.d_hat_x),
                        s("d_hat_e y", |r| r.d_hat_y),
                        s(&format!("{other} x (open loop)"), |r| r.d_hat_alt_x),
                        s(&format!("{other} y (open loop)"), |r| r.d_hat_alt_y),
                    ],
                ),
            ),
        ],
    )
}

/// Figures 4-6: the impedance the selector chose, the control force, the adaptive gains.
fn control_figures(cfg: &Config) -> Vec<Figure> {
    let preset = cfg.preset.to_string();
    let w_d = cfg.controller.w_d;
    vec![
        (
            "fig4_desired_impedance.png",
            format!("Fig. 4 - desired robot stiffness and damping (preset {preset})"),
            vec![
                (
                    "k_d (N/m)",
                    vec![s("k_d x", |r| r.k_d_x), s("k_d y", |r| r.k_d_y)],
                ),
                (
                    "d_d (N s/m)",
                    vec![s("d_d x", |r| r.d_d_x), s("d_d y", |r| r.d_d_y)],
                ),
            ],
        ),
        (
            "fig5_control.png",
            format!("Fig. 5 - control force u of (30) (preset {preset})"),
            vec![("u (N)", vec![s("u x", |r| r.u_x), s("u y", |r| r.u_y)])],
        ),
        (
            "fig6_adaptive_gain.png",
            format!("Fig. 6 - adaptive gains W of (35)-(36) (preset {preset})"),
            vec![(
                "W (m/s^2)",
                vec![
                    s("w_11", |r| r.w_x),
                    s("w_22", |r| r.w_y),
                    limit("w_d (bound)", w_d),
                ],
            )],
        ),
    ]
}

/// Figures 7 and 8 and the TDE error: tracking, impedance and force errors, with their bounds.
fn tracking_figures(cfg: &Config) -> Vec<Figure> {
    let preset = cfg.preset.to_string();
    let bound_mm = [0, 1].map(|i| cfg.controller.mu / cfg.controller.k[i] * 1e3);
    let eps_limit = cfg.safety.tde_error_limit;
    vec![
        (
            "fig7_admittance_tracking.png",
            format!(
                "Fig. 7 - admittance tracking error e_r and impedance error e_im (preset {preset})"
            ),
            vec![
                (
                    "e_r (mm)",
                    vec![
                        s("e_r x", |r| r.e_r_x * 1e3),
                        s("e_r y", |r| r.e_r_y * 1e3),
                        line("+mu/k (Theorem 2)", bound_mm[0]),
                        line("-mu/k", -bound_mm[0]),
                    ],
                ),
                (
                    "e_im (N)",
                    vec![s("e_im x", |r| r.e_im_x), s("e_im y", |r| r.e_im_y)],
                ),
            ],
        ),
        (
            "fig7b_tde_error.png",
            format!("TDE error eps of (33) (preset {preset})"),
            vec![(
                "eps (m/s^2)",
                vec![
                    s("eps x", |r| r.tde_error_x),
                    s("eps y", |r| r.tde_error_y),
                    limit("trigger limit (10 ms mean)", eps_limit),
                    limit("-limit", -eps_limit),
                ],
            )],
        ),
        (
            "fig8_desired_tracking_force.png",
            format!(
                "Fig. 8 - desired trajectory error e_d and force error f_e - f_d (preset {preset})"
            ),
            vec![
                (
                    "e_d (mm)",
                    vec![s("e_d x", |r| r.e_d_x * 1e3), s("e_d y", |r| r.e_d_y * 1e3)],
                ),
                (
                    "f_e - f_d (N)",
                    vec![s("x", |r| r.f_e_x - r.f_d_x), s("y", |r| r.f_e_y - r.f_d_y)],
                ),
            ],
        ),
    ]
}

/// Writes the figures (fig3..fig8, and the TDE error of Fig. 7 on its own) into `dir`.
pub fn write_figures(dir: &Path, cfg: &Config, r: &[Record]) -> Result<Vec<String>> {
    let t_end = r.len() as f64 * cfg.timing.period_s();
    let mut figs = estimation_and_control_figures(cfg);
    figs.extend(tracking_figures(cfg));
    let mut names = Vec::new();
    for (file, title, panels) in figs {
        figure(&dir.join(file), &title, panels, r, (0.0, t_end)).map_err(drawing)?;
        names.push(file.to_string());
    }
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_a_one_sample_spike() {
        let mut rs: Vec<Record> = (0..40_000)
            .map(|k| Record {
                t: k as f64 * 1e-3,
                ..Default::default()
            })
            .collect();
        rs[12_345].u_x = 7.0;
        let pts = envelope(&rs, &|r: &Record| r.u_x, (0.0, 40.0), 500);
        assert!(pts.iter().any(|p| p.1 == 7.0));
        assert!(pts.len() <= 1000);
    }
}
