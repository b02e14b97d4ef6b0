//! PNG figures of a lockstep run that reproduce the paper's Figures 3 to 8 (pure-Rust rendering with an
//! embedded font: no system font library needed).

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::lockstep::Record;

type Series<'a> = (&'a str, Box<dyn Fn(&Record) -> f64 + 'a>);
/// A panel: its y label and its series.
type Panel<'a> = (&'a str, Vec<Series<'a>>);

fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Ubuntu Light, embedded; registered under the family name plotters asks for by default.
        let _ = register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

/// One figure: stacked panels, each with its own series.
fn figure(
    path: &Path,
    title: &str,
    panels: Vec<(&str, Vec<Series>)>,
    records: &[Record],
) -> Result<()> {
    ensure_font();
    let step = (records.len() / 2000).max(1);
    let pts: Vec<&Record> = records.iter().step_by(step).collect();
    let root = BitMapBackend::new(path, (1000, 360 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let areas = root.split_evenly((panels.len(), 1));
    let t_end = pts.last().map(|r| r.t).unwrap_or(1.0).max(1e-3);
    for (area, (ylabel, series)) in areas.iter().zip(panels) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for (_, f) in &series {
            for r in &pts {
                let v = f(r);
                if v.is_finite() {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        if !lo.is_finite() {
            lo = -1.0;
            hi = 1.0;
        }
        let pad = ((hi - lo) * 0.08).max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(ylabel)
            .label_style(("sans-serif", 15))
            .draw()?;
        for (i, (name, f)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|r| (r.t, f(r))).filter(|p| p.1.is_finite()),
                    color.stroke_width(2),
                ))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

macro_rules! s {
    ($name:expr, $f:expr) => {
        ($name, Box::new($f) as Box<dyn Fn(&Record) -> f64>)
    };
}

/// Writes fig3..fig8 PNGs into `dir`, each titled with the preset.
pub fn write_figures(
    dir: &Path,
    preset: &str,
    truth: ([f64; 2], [f64; 2]),
    r: &[Record],
) -> Result<Vec<String>> {
    let (k, d) = truth;
    let figs: Vec<(&str, String, Vec<Panel>)> = vec![
        (
            "fig3_estimation.png",
            format!("Fig. 3 - environment stiffness and damping estimates (preset {preset})"),
            vec![
                (
                    "stiffness (N/m)",
                    vec![
                        s!("k_e x (true)", move |_: &Record| k[0]),
                        s!("k_e y (true)", move |_: &Record| k[1]),
                        s!("k_hat_e x", |r: &Record| r.k_hat_x),
                        s!("k_hat_e y", |r: &Record| r.k_hat_y),
                    ],
                ),
                (
                    "damping (N s/m)",
                    vec![
                        s!("d_e x (true)", move |_: &Record| d[0]),
                        s!("d_e y (true)", move |_: &Record| d[1]),
                        s!("d_hat_e x", |r: &Record| r.d_hat_x),
                        s!("d_hat_e y", |r: &Record| r.d_hat_y),
                    ],
                ),
            ],
        ),
        (
            "fig4_desired_impedance.png",
            format!("Fig. 4 - desired robot stiffness and damping (preset {preset})"),
            vec![
                (
                    "k_d (N/m)",
                    vec![
                        s!("k_d x", |r: &Record| r.k_d_x),
                        s!("k_d y", |r: &Record| r.k_d_y),
                    ],
                ),
                (
                    "d_d (N s/m)",
                    vec![
                        s!("d_d x", |r: &Record| r.d_d_x),
                        s!("d_d y", |r: &Record| r.d_d_y),
                    ],
                ),
            ],
        ),
        (
            "fig5_control.png",
            format!("Fig. 5 - control force u of (30) (preset {preset})"),
            vec![(
                "u (N)",
                vec![s!("u x", |r: &Record| r.u_x), s!("u y", |r: &Record| r.u_y)],
            )],
        ),
        (
            "fig6_adaptive_gain.png",
            format!("Fig. 6 - adaptive gains W of (35)-(36) (preset {preset})"),
            vec![(
                "W (m/s^2)",
                vec![
                    s!("w_11", |r: &Record| r.w_x),
                    s!("w_22", |r: &Record| r.w_y),
                ],
            )],
        ),
        (
            "fig7_admittance_tracking.png",
            format!("Fig. 7 - admittance trajectory tracking error e_r (preset {preset})"),
            vec![
                (
                    "e_r (mm)",
                    vec![
                        s!("e_r x", |r: &Record| r.e_r_x * 1e3),
                        s!("e_r y", |r: &Record| r.e_r_y * 1e3),
                    ],
                ),
                (
                    "TDE error (m/s^2)",
                    vec![
                        s!("eps x", |r: &Record| r.tde_error_x),
                        s!("eps y", |r: &Record| r.tde_error_y),
                    ],
                ),
            ],
        ),
        (
            "fig8_desired_tracking_force.png",
            format!(
                "Fig. 8 - desired trajectory error e_d and force error f_e - f_d (preset {preset})"
            ),
            vec![
                (
                    "e_d (mm)",
                    vec![
                        s!("e_d x", |r: &Record| r.e_d_x * 1e3),
                        s!("e_d y", |r: &Record| r.e_d_y * 1e3),
                    ],
                ),
                (
                    "f_e - f_d (N)",
                    vec![
                        s!("x", |r: &Record| r.f_e_x - r.f_d_x),
                        s!("y", |r: &Record| r.f_e_y - r.f_d_y),
                    ],
                ),
            ],
        ),
    ];
    let mut names = Vec::new();
    for (file, title, panels) in figs {
        figure(&dir.join(file), &title, panels, r)?;
        names.push(file.to_string());
    }
    Ok(names)
}
