//! The percentile plots of a run (`latency.png` in its report) and of a comparison of two runs
//! (`supervisor compare --plot`), drawn by `latency-plot` on HdrHistogram's nines axis.

use std::path::Path;

use anyhow::{Context, Result};
use latency_plot::{Curve, Panel, curve_of, parse_hgrm, render_png};

use crate::metrics::{HistogramSet, Metric};

/// The metrics that are latencies (one panel), and the periods and stalls (another).
const LATENCIES: [Metric; 7] = [
    Metric::PlantWakeLatency,
    Metric::PlantCompute,
    Metric::ControllerReaction,
    Metric::ControllerCompute,
    Metric::SenseToCommand,
    Metric::CommandSlack,
    Metric::EstimatorWakeLatency,
];
const PERIODS: [Metric; 3] = [
    Metric::PlantPeriod,
    Metric::EstimatorPeriod,
    Metric::HostStall,
];

fn panel(title: &str, total: &HistogramSet, metrics: &[Metric]) -> Panel {
    Panel {
        title: title.to_string(),
        curves: metrics
            .iter()
            .filter_map(|m| curve_of(m.name(), total.get(*m)))
            .collect(),
    }
}

/// `latency.png`: every metric of the run's whole-run histograms.
pub fn latency_png(total: &HistogramSet, title: &str) -> Result<Vec<u8>> {
    render_png(
        title,
        &[
            panel("latencies", total, &LATENCIES),
            panel("periods and host stalls", total, &PERIODS),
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
    for m in LATENCIES.iter().chain(&PERIODS) {
        let curves = [(a, "A"), (b, "B")]
            .into_iter()
            .map(|(d, l)| hgrm_curve(d, *m, &format!("{l}: {}", d.display())))
            .collect::<Result<Vec<_>>>()?;
        panels.push(Panel {
            title: m.name().to_string(),
            curves: curves.into_iter().flatten().collect(),
        });
    }
    render_png("A against B", &panels, 3)
}
