//! The percentile plots of a run (`latency.png` in its report) and of a comparison of two runs
//! (`supervisor compare --plot`), drawn by `latency-plot` on HdrHistogram's nines axis.

use std::path::Path;

use anyhow::{Context, Result};
use latency_plot::{Curve, Panel, curve_of, parse_hgrm, render_png};

use crate::metrics::{HistogramSet, Metric};

/// The panel of the metrics that are periods or stalls (`periods`), or of the latencies.
fn panel(title: &str, total: &HistogramSet, periods: bool) -> Panel {
    Panel {
        title: title.to_string(),
        curves: Metric::ALL
            .iter()
            .filter(|m| m.is_period_or_stall() == periods)
            .filter_map(|m| curve_of(m.name(), total.get(*m)))
            .collect(),
    }
}

/// `latency.png`: every metric of the run's whole-run histograms.
pub fn latency_png(total: &HistogramSet, title: &str) -> Result<Vec<u8>> {
    render_png(
        title,
        &[
            panel("latencies", total, false),
            panel("periods and host stalls", total, true),
        ],
        2,
    )
}

/// The curve of one metric from a report directory's `.hgrm`; None when it has no samples.
fn hgrm_curve(dir: &Path, m: Metric, label: &str) -> Result<Option<Curve>> {
    let p = dir.join(format!("{}.hgrm", m.name()));
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    Ok(parse_hgrm(label, &text).ok())
}

/// The overlaid plot of two report directories: one panel per metric, A and B in it.
pub fn compare_png(a: &Path, b: &Path) -> Result<Vec<u8>> {
    let mut panels = Vec::new();
    for m in Metric::ALL {
        let curves = [(a, "A"), (b, "B")]
            .into_iter()
            .map(|(d, l)| hgrm_curve(d, m, &format!("{l}: {}", d.display())))
            .collect::<Result<Vec<_>>>()?;
        panels.push(Panel {
            title: m.name().to_string(),
            curves: curves.into_iter().flatten().collect(),
        });
    }
    render_png("A against B", &panels, 3)
}
