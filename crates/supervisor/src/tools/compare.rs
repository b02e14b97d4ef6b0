//! `supervisor compare A B`: two reports side by side, the ratio B / A per metric and percentile, and
//! thresholds that fail a CI job (`--fail-if plant_wake_latency:p99>1.2`).

use std::collections::BTreeMap;
use std::path::Path;

use crate::monitor::metrics::Percentiles;
use crate::report::{ReportError, RunReport};

/// The percentiles a comparison shows, by the name `--fail-if` uses.
pub const PERCENTILES: [&str; 7] = ["min", "p50", "p90", "p99", "p99.9", "p99.99", "max"];

fn value(p: &Percentiles, name: &str) -> Option<u64> {
    Some(match name {
        "min" => p.min_ns,
        "p50" => p.p50_ns,
        "p90" => p.p90_ns,
        "p99" => p.p99_ns,
        "p99.9" => p.p99_9_ns,
        "p99.99" => p.p99_99_ns,
        "max" => p.max_ns,
        _ => return None,
    })
}

/// One threshold: fail when B / A of `metric` at `percentile` is above `ratio`.
#[derive(Clone, Debug, PartialEq)]
pub struct Threshold {
    pub metric: String,
    pub percentile: String,
    pub ratio: f64,
}

impl std::str::FromStr for Threshold {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "--fail-if '{s}': expected METRIC:PERCENTILE>RATIO, e.g. plant_wake_latency:p99>1.2"
            )
        };
        let (left, ratio) = s.split_once('>').ok_or_else(bad)?;
        let (metric, percentile) = left.split_once(':').ok_or_else(bad)?;
        let ratio: f64 = ratio.trim().parse().map_err(|_| bad())?;
        if !(ratio.is_finite() && ratio > 0.0) {
            return Err(format!(
                "--fail-if '{s}': the ratio must be a positive number"
            ));
        }
        if !PERCENTILES.contains(&percentile) {
            return Err(format!(
                "--fail-if '{s}': unknown percentile '{percentile}' (one of {})",
                PERCENTILES.join(", ")
            ));
        }
        Ok(Threshold {
            metric: metric.to_string(),
            percentile: percentile.to_string(),
            ratio,
        })
    }
}

/// Reads a report directory's report.json.
pub fn read_report(dir: &Path) -> Result<RunReport, ReportError> {
    let p = dir.join("report.json");
    let text = robot_config::untrusted::read_text(&p, robot_config::untrusted::REPORT_LIMIT)
        .map_err(ReportError::io("reading", p.display().to_string()))?;
    serde_json::from_str(&text).map_err(|e| ReportError::NotAReport {
        path: p.display().to_string(),
        cause: e.to_string(),
    })
}

/// B / A per metric and percentile (None when A is 0).
pub type Ratios = BTreeMap<String, BTreeMap<&'static str, (u64, u64, Option<f64>)>>;

pub fn ratios(a: &RunReport, b: &RunReport) -> Ratios {
    let mut out = Ratios::new();
    for (m, pa) in &a.metrics {
        let Some(pb) = b.metrics.get(m) else { continue };
        let row = out.entry(m.clone()).or_default();
        for name in PERCENTILES {
            let (va, vb) = (value(pa, name).unwrap_or(0), value(pb, name).unwrap_or(0));
            row.insert(name, (va, vb, (va > 0).then(|| vb as f64 / va as f64)));
        }
    }
    out
}

/// The table of a comparison, values in us.
pub fn table(r: &Ratios) -> String {
    let mut s = format!(
        "{:<24} {:>8} {:>12} {:>12} {:>8}\n",
        "metric", "pct", "A (us)", "B (us)", "B / A"
    );
    for (m, row) in r {
        for name in PERCENTILES {
            let (a, b, ratio) = row[name];
            s += &format!(
                "{:<24} {:>8} {:>12.1} {:>12.1} {:>8}\n",
                m,
                name,
                a as f64 / 1e3,
                b as f64 / 1e3,
                ratio.map_or("-".to_string(), |x| format!("{x:.3}"))
            );
        }
    }
    s
}

/// The thresholds crossed, each as a sentence; an error for a metric neither report has.
pub fn crossed(r: &Ratios, thresholds: &[Threshold]) -> Result<Vec<String>, ReportError> {
    let mut out = Vec::new();
    for t in thresholds {
        let Some(row) = r.get(&t.metric) else {
            return Err(ReportError::Threshold(format!(
                "--fail-if: no metric '{}' in both reports (they have: {})",
                t.metric,
                r.keys().cloned().collect::<Vec<_>>().join(", ")
            )));
        };
        let (_, _, ratio) = row[t.percentile.as_str()];
        if let Some(x) = ratio.filter(|x| *x > t.ratio) {
            out.push(format!(
                "{} {}: B / A = {x:.3} is above {}",
                t.metric, t.percentile, t.ratio
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pct(p50: u64, p99: u64) -> Percentiles {
        Percentiles {
            count: 10,
            min_ns: 1,
            p50_ns: p50,
            p90_ns: p50,
            p99_ns: p99,
            p99_9_ns: p99,
            p99_99_ns: p99,
            max_ns: p99,
        }
    }

    #[test]
    fn ratios_are_those_of_the_json_figures_and_thresholds_fail_when_crossed() {
        let report = |p50, p99| {
            let mut r: RunReport =
                serde_json::from_str(include_str!("../../tests/report_fixture.json")).unwrap();
            r.metrics.insert("plant_wake_latency".into(), pct(p50, p99));
            r
        };
        let (a, b) = (report(20_000, 100_000), report(30_000, 110_000));
        let r = ratios(&a, &b);
        assert_eq!(r["plant_wake_latency"]["p50"], (20_000, 30_000, Some(1.5)));
        assert!((r["plant_wake_latency"]["p99"].2.unwrap() - 1.1).abs() < 1e-12);
        let t = |s: &str| s.parse::<Threshold>().unwrap();
        assert!(
            crossed(&r, &[t("plant_wake_latency:p99>1.2")])
                .unwrap()
                .is_empty()
        );
        assert_eq!(
            crossed(&r, &[t("plant_wake_latency:p50>1.2")])
                .unwrap()
                .len(),
            1
        );
        assert!(crossed(&r, &[t("nope:p50>1.2")]).is_err());
        assert!("plant_wake_latency:p42>1".parse::<Threshold>().is_err());
        assert!("plant_wake_latency:p50>-1".parse::<Threshold>().is_err());
    }
}
