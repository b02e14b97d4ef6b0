//! `supervisor compare A B`: two reports side by side, the ratio B / A per metric and percentile, what
//! makes the runs not comparable, and gates that fail a CI job: ratios
//! (`--fail-if 'plant_wake_latency:p99>1.2'`), absolute limits (`'plant_wake_latency:p99>200us'`) and
//! counts (`'missed_commands>0'`).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use report_format::{Counts, Metric, Percentiles};

use crate::ToolError;

/// What `compare` reads of a report.json: only what it compares and prints. A metric this version
/// does not define is counted, not kept, and a list only counted, so its memory follows what it
/// prints, never the input's size (a 47 MB report of 300 000 metrics took 3.4 GB when read whole).
#[derive(Debug, Deserialize)]
pub struct Compared {
    #[serde(default)]
    pub run_id: String,
    pub outcome: String,
    pub preset: String,
    pub armed_duration_s: f64,
    pub timing: ComparedTiming,
    /// The metrics this version defines ([`Metric::ALL`]), and how many others there were.
    #[serde(deserialize_with = "known_metrics")]
    pub metrics: (BTreeMap<String, Percentiles>, u64),
    pub counts: Counts,
    pub stalls: ComparedStalls,
    #[serde(deserialize_with = "seq_len")]
    pub estimator_restarts: u64,
    #[serde(default, deserialize_with = "seq_len")]
    pub forced_stop: u64,
    #[serde(default, deserialize_with = "present")]
    pub safe_stop: bool,
    #[serde(default)]
    pub realtime: ComparedRealtime,
    #[serde(default)]
    pub metadata: ComparedMetadata,
}

#[derive(Debug, Default, Deserialize)]
pub struct ComparedRealtime {
    /// Every loop got SCHED_FIFO and the memory was locked.
    #[serde(default)]
    pub real_time: bool,
}

#[derive(Debug, Default, Deserialize)]
pub struct ComparedMetadata {
    #[serde(default)]
    pub kernel_release: String,
    #[serde(default)]
    pub cpu_model: String,
}

#[derive(Debug, Deserialize)]
pub struct ComparedTiming {
    #[serde(default)]
    pub period_us: f64,
}

#[derive(Debug, Deserialize)]
pub struct ComparedStalls {
    pub count: u64,
}

/// The metrics map, keeping the known names only.
fn known_metrics<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<(BTreeMap<String, Percentiles>, u64), D::Error> {
    struct V;
    impl<'de> serde::de::Visitor<'de> for V {
        type Value = (BTreeMap<String, Percentiles>, u64);
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a map of metric names to percentiles")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut m: A,
        ) -> Result<Self::Value, A::Error> {
            let (mut known, mut others) = (BTreeMap::new(), 0u64);
            while let Some(name) = m.next_key::<std::borrow::Cow<'de, str>>()? {
                match Metric::ALL.iter().find(|k| k.name() == name) {
                    Some(k) => {
                        known.insert(k.name().to_string(), m.next_value::<Percentiles>()?);
                    }
                    None => {
                        m.next_value::<serde::de::IgnoredAny>()?;
                        others += 1;
                    }
                }
            }
            Ok((known, others))
        }
    }
    d.deserialize_map(V)
}

/// A list's length, its elements not kept.
fn seq_len<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    struct V;
    impl<'de> serde::de::Visitor<'de> for V {
        type Value = u64;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a list")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut s: A) -> Result<u64, A::Error> {
            let mut n = 0;
            while s.next_element::<serde::de::IgnoredAny>()?.is_some() {
                n += 1;
            }
            Ok(n)
        }
    }
    d.deserialize_seq(V)
}

/// Whether a value other than null is there, the value not kept.
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    let v: Option<serde::de::IgnoredAny> = Deserialize::deserialize(d)?;
    Ok(v.is_some())
}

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

/// One `--fail-if` gate, crossed when its left side is above its right side.
#[derive(Clone, Debug, PartialEq)]
pub enum Threshold {
    /// `METRIC:PERCENTILE>RATIO`: B / A above `ratio`.
    Ratio {
        metric: String,
        percentile: String,
        ratio: f64,
    },
    /// `METRIC:PERCENTILE>VALUE` with a unit (ns, us, ms, s): B's value above `limit_ns`.
    Absolute {
        metric: String,
        percentile: String,
        limit_ns: f64,
    },
    /// `COUNT>N`: B's count above `limit` (a field of the report's `counts`, or `stalls`,
    /// `restarts`, `forced_stops`, `safe_stops`).
    Count { count: String, limit: u64 },
}

/// The counts a gate can name besides those of the report's `counts`.
pub const EXTRA_COUNTS: [&str; 4] = ["stalls", "restarts", "forced_stops", "safe_stops"];

const USAGE: &str = "expected METRIC:PERCENTILE>RATIO (plant_wake_latency:p99>1.2), \
                     METRIC:PERCENTILE>VALUE with ns, us, ms or s (plant_wake_latency:p99>200us), \
                     or COUNT>N (missed_commands>0)";

/// A duration with its unit, ns.
fn duration_ns(s: &str) -> Option<f64> {
    let (num, scale) = [("ns", 1.0), ("us", 1e3), ("ms", 1e6), ("s", 1e9)]
        .iter()
        .find_map(|(u, k)| s.strip_suffix(u).map(|n| (n, *k)))?;
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v >= 0.0).then_some(v * scale)
}

/// A `--fail-if` gate that is not one, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--fail-if '{gate}': {why}")]
pub struct BadGate {
    pub gate: String,
    pub why: String,
}

impl std::str::FromStr for Threshold {
    type Err = BadGate;
    fn from_str(s: &str) -> Result<Self, BadGate> {
        let bad = |why: &str| BadGate {
            gate: s.to_string(),
            why: why.to_string(),
        };
        let (left, right) = s.split_once('>').ok_or_else(|| bad(USAGE))?;
        let (left, right) = (left.trim(), right.trim());
        let Some((metric, percentile)) = left.split_once(':').map(|(m, p)| (m.trim(), p.trim()))
        else {
            let limit = right
                .parse()
                .map_err(|_| bad("a count's limit is a whole number, e.g. missed_commands>0"))?;
            return Ok(Threshold::Count {
                count: left.to_string(),
                limit,
            });
        };
        if !PERCENTILES.contains(&percentile) {
            return Err(bad(&format!(
                "unknown percentile '{percentile}' (one of {})",
                PERCENTILES.join(", ")
            )));
        }
        let (metric, percentile) = (metric.to_string(), percentile.to_string());
        if right.ends_with(|c: char| c.is_ascii_alphabetic()) {
            let limit_ns = duration_ns(right).ok_or_else(|| {
                bad("an absolute limit is a number with ns, us, ms or s, e.g. 200us")
            })?;
            return Ok(Threshold::Absolute {
                metric,
                percentile,
                limit_ns,
            });
        }
        let ratio: f64 = right.parse().map_err(|_| bad(USAGE))?;
        if !(ratio.is_finite() && ratio > 0.0) {
            return Err(bad("the ratio must be a positive number"));
        }
        Ok(Threshold::Ratio {
            metric,
            percentile,
            ratio,
        })
    }
}

impl std::fmt::Display for Threshold {
    /// The gate as `--fail-if` takes it.
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Threshold::Ratio {
                metric,
                percentile,
                ratio,
            } => write!(f, "{metric}:{percentile}>{ratio}"),
            Threshold::Absolute {
                metric,
                percentile,
                limit_ns,
            } => write!(f, "{metric}:{percentile}>{}us", limit_ns / 1e3),
            Threshold::Count { count, limit } => write!(f, "{count}>{limit}"),
        }
    }
}

/// What makes two comparable runs measure different things, each as a sentence: one real-time and
/// the other not, another kernel, another CPU model. Said, never refused.
pub fn cautions(a: &Compared, b: &Compared) -> Vec<String> {
    let mut c = Vec::new();
    let rt = |x: &Compared| {
        if x.realtime.real_time {
            "real-time"
        } else {
            "NOT real-time"
        }
    };
    if a.realtime.real_time != b.realtime.real_time {
        c.push(format!(
            "A is {}, B is {}: their latencies measure different schedulers",
            rt(a),
            rt(b)
        ));
    }
    let (ma, mb) = (&a.metadata, &b.metadata);
    c.extend(differ("kernel", &ma.kernel_release, &mb.kernel_release));
    c.extend(differ("CPU model", &ma.cpu_model, &mb.cpu_model));
    c
}

/// `"NAME: A a, B b"` (each escaped) when the two strings differ.
fn differ(name: &str, a: &str, b: &str) -> Option<String> {
    use rt::text::field;
    (a != b).then(|| format!("{name}: A {}, B {}", field(a), field(b)))
}

/// The count `name` of a report (see [`Threshold::Count`]); None for an unknown name.
pub fn count_of(r: &Compared, name: &str) -> Option<u64> {
    match name {
        "stalls" => Some(r.stalls.count),
        "restarts" => Some(r.estimator_restarts),
        "forced_stops" => Some(r.forced_stop),
        "safe_stops" => Some(r.safe_stop as u64),
        _ => serde_json::to_value(r.counts).ok()?.get(name)?.as_u64(),
    }
}

/// What makes two runs not comparable, each as a sentence: another outcome, preset or period, or
/// armed durations more than 10 % apart.
pub fn differences(a: &Compared, b: &Compared) -> Vec<String> {
    let mut d = Vec::new();
    d.extend(differ("outcome", &a.outcome, &b.outcome));
    d.extend(differ("preset", &a.preset, &b.preset));
    if a.timing.period_us != b.timing.period_us {
        d.push(format!(
            "plant period: A {} us, B {} us",
            a.timing.period_us, b.timing.period_us
        ));
    }
    let (da, db) = (a.armed_duration_s, b.armed_duration_s);
    if (da - db).abs() > 0.1 * da.max(db) {
        d.push(format!(
            "armed duration: A {da:.3} s, B {db:.3} s (more than 10 % apart)"
        ));
    }
    d
}

/// Reads what `compare` needs of a report directory's report.json (see [`Compared`]), streaming it
/// from the file: never more than [`robot_config::untrusted::REPORT_LIMIT`] bytes of it.
pub fn read_report(dir: &Path) -> Result<Compared, ToolError> {
    use std::io::Read as _;
    let p = dir.join("report.json");
    let file = robot_config::untrusted::open_file(&p, robot_config::untrusted::REPORT_LIMIT)
        .map_err(|source| ToolError::Read {
            path: p.display().to_string(),
            source,
        })?;
    let reader = std::io::BufReader::new(file.take(robot_config::untrusted::REPORT_LIMIT));
    serde_json::from_reader(reader).map_err(|cause| ToolError::NotAReport {
        path: p.display().to_string(),
        cause,
    })
}

/// B / A per metric and percentile (None when A is 0).
pub type Ratios = BTreeMap<String, BTreeMap<&'static str, (u64, u64, Option<f64>)>>;

pub fn ratios(a: &Compared, b: &Compared) -> Ratios {
    let mut out = Ratios::new();
    for (m, pa) in &a.metrics.0 {
        let Some(pb) = b.metrics.0.get(m) else {
            continue;
        };
        let row = out.entry(m.clone()).or_default();
        for name in PERCENTILES {
            let (va, vb) = (value(pa, name).unwrap_or(0), value(pb, name).unwrap_or(0));
            row.insert(name, (va, vb, (va > 0).then(|| vb as f64 / va as f64)));
        }
    }
    out
}

/// The table of a comparison, values in us, with each metric's sample counts in A and B.
pub fn table(r: &Ratios, a: &Compared, b: &Compared) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1e3);
    let n = |x: &Compared, m: &str| x.metrics.0.get(m).map_or(0, |p| p.count).to_string();
    let rows = r.iter().flat_map(|(m, row)| {
        let (na, nb) = (n(a, m), n(b, m));
        PERCENTILES.into_iter().map(move |name| {
            let (va, vb, ratio) = row[name];
            let ratio = ratio.map_or("-".to_string(), |x| format!("{x:.3}"));
            let (na, nb) = (na.clone(), nb.clone());
            [
                m.to_string(),
                name.to_string(),
                na,
                nb,
                us(va),
                us(vb),
                ratio,
            ]
        })
    });
    rt::table::render(
        ["metric", "pct", "n A", "n B", "A (us)", "B (us)", "B / A"],
        rows,
    )
}

/// One gate judged: what it compared (a ratio, B's value in ns, or B's count) against its limit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Gate {
    /// The gate as given to `--fail-if`.
    pub gate: String,
    /// "ratio", "absolute" or "count".
    pub kind: &'static str,
    /// The metric and percentile, or the count, it reads.
    pub metric: Option<String>,
    pub percentile: Option<String>,
    pub count: Option<String>,
    /// B / A, B's value (ns) or B's count; None for a ratio whose A is 0 (never crossed).
    pub value: Option<f64>,
    pub limit: f64,
    pub crossed: bool,
}

impl Gate {
    /// The gate's line: what it read, and whether that is above its limit.
    pub fn line(&self) -> String {
        let above = if self.crossed {
            "is above"
        } else {
            "is not above"
        };
        let what = match (&self.metric, &self.percentile, &self.count) {
            (Some(m), Some(p), _) => format!("{m} {p}"),
            (_, _, Some(c)) => c.clone(),
            _ => String::new(),
        };
        match (self.kind, self.value) {
            ("ratio", Some(x)) => format!("{what}: B / A = {x:.3} {above} {}", self.limit),
            ("ratio", None) => format!("{what}: A is 0, no ratio (not crossed)"),
            ("absolute", Some(v)) => format!(
                "{what}: B = {:.1} us {above} {:.1} us",
                v / 1e3,
                self.limit / 1e3
            ),
            (_, v) => format!("{what}: B = {} {above} {}", v.unwrap_or(0.0), self.limit),
        }
    }
}

/// Every gate judged (`b`: the compared run, for absolute limits and counts); an error for a metric
/// not in both reports or an unknown count.
pub fn gates(r: &Ratios, b: &Compared, thresholds: &[Threshold]) -> Result<Vec<Gate>, ToolError> {
    let row = |metric: &str| {
        r.get(metric).ok_or_else(|| ToolError::NoMetric {
            metric: metric.to_string(),
            have: r.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    };
    let mut out = Vec::new();
    for t in thresholds {
        let gate = t.to_string();
        out.push(match t {
            Threshold::Ratio {
                metric,
                percentile,
                ratio,
            } => {
                let (_, _, x) = row(metric)?[percentile.as_str()];
                Gate {
                    gate,
                    kind: "ratio",
                    metric: Some(metric.clone()),
                    percentile: Some(percentile.clone()),
                    count: None,
                    value: x,
                    limit: *ratio,
                    crossed: x.is_some_and(|x| x > *ratio),
                }
            }
            Threshold::Absolute {
                metric,
                percentile,
                limit_ns,
            } => {
                let (_, vb, _) = row(metric)?[percentile.as_str()];
                Gate {
                    gate,
                    kind: "absolute",
                    metric: Some(metric.clone()),
                    percentile: Some(percentile.clone()),
                    count: None,
                    value: Some(vb as f64),
                    limit: *limit_ns,
                    crossed: vb as f64 > *limit_ns,
                }
            }
            Threshold::Count { count, limit } => {
                let n = count_of(b, count).ok_or_else(|| no_count(b, count))?;
                Gate {
                    gate,
                    kind: "count",
                    metric: None,
                    percentile: None,
                    count: Some(count.clone()),
                    value: Some(n as f64),
                    limit: *limit as f64,
                    crossed: n > *limit,
                }
            }
        });
    }
    Ok(out)
}

/// The error for a count `count` that `b` does not have, naming those it has.
fn no_count(b: &Compared, count: &str) -> ToolError {
    let counts = serde_json::to_value(b.counts).unwrap_or_default();
    let mut names: Vec<String> = (counts.as_object().into_iter().flatten())
        .map(|(k, _)| k.clone())
        .collect();
    names.extend(EXTRA_COUNTS.iter().map(|s| s.to_string()));
    ToolError::NoCount {
        count: count.to_string(),
        have: names.join(", "),
    }
}

/// What a comparison found besides the ratios: what makes the runs not comparable, what makes them
/// measure different things, and every gate judged.
pub struct Findings {
    pub differences: Vec<String>,
    pub cautions: Vec<String>,
    pub gates: Vec<Gate>,
}

/// The comparison as JSON (`--json`), for CI: both runs, what differs, the cautions, every ratio
/// (with each metric's sample counts), every gate judged, those crossed, and the exit code.
pub fn to_json(
    dirs: (&Path, &Path),
    (a, b): (&Compared, &Compared),
    r: &Ratios,
    f: &Findings,
    exit_code: u8,
) -> serde_json::Value {
    let run = |dir: &Path, x: &Compared| {
        serde_json::json!({
            "dir": dir.display().to_string(),
            "run_id": x.run_id,
            "outcome": x.outcome,
            "preset": x.preset,
            "period_us": x.timing.period_us,
            "armed_duration_s": x.armed_duration_s,
            "real_time": x.realtime.real_time,
            "kernel_release": x.metadata.kernel_release,
            "cpu_model": x.metadata.cpu_model,
        })
    };
    let metrics: serde_json::Map<String, serde_json::Value> = r
        .iter()
        .map(|(m, row)| {
            let mut row: serde_json::Map<String, serde_json::Value> = (row.iter())
                .map(|(p, (va, vb, x))| {
                    let v = serde_json::json!({"a_ns": va, "b_ns": vb, "ratio": x});
                    (p.to_string(), v)
                })
                .collect();
            let n = |x: &Compared| x.metrics.0.get(m).map_or(0, |p| p.count);
            row.insert("count".into(), serde_json::json!({"a": n(a), "b": n(b)}));
            (m.clone(), row.into())
        })
        .collect();
    serde_json::json!({
        "a": run(dirs.0, a),
        "b": run(dirs.1, b),
        "differences": f.differences,
        "cautions": f.cautions,
        "metrics": metrics,
        "gates": f.gates,
        "crossed": f.gates.iter().filter(|g| g.crossed).collect::<Vec<_>>(),
        "exit_code": exit_code,
    })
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
            let mut r: Compared =
                serde_json::from_str(include_str!("../tests/report_fixture.json")).unwrap();
            r.metrics
                .0
                .insert("plant_wake_latency".into(), pct(p50, p99));
            r
        };
        let (a, b) = (report(20_000, 100_000), report(30_000, 110_000));
        let r = ratios(&a, &b);
        assert_eq!(r["plant_wake_latency"]["p50"], (20_000, 30_000, Some(1.5)));
        assert!((r["plant_wake_latency"]["p99"].2.unwrap() - 1.1).abs() < 1e-12);
        let t = |s: &str| s.parse::<Threshold>().unwrap();
        let n = |s: &str| gates(&r, &b, &[t(s)]).unwrap()[0].crossed as usize;
        assert_eq!(n("plant_wake_latency:p99>1.2"), 0);
        assert_eq!(n("plant_wake_latency:p50>1.2"), 1);
        // Absolute: B's p99 is 110 us.
        assert_eq!(n("plant_wake_latency:p99>110us"), 0);
        assert_eq!(n("plant_wake_latency:p99>0.109ms"), 1);
        // Counts: the fixture's B.
        let missed = b.counts.missed_commands;
        assert_eq!(n(&format!("missed_commands>{missed}")), 0);
        if missed > 0 {
            assert_eq!(n(&format!("missed_commands>{}", missed - 1)), 1);
        }
        assert_eq!(n("restarts>0"), (b.estimator_restarts > 0) as usize);
        assert!(gates(&r, &b, &[t("nope:p50>1.2")]).is_err());
        assert!(gates(&r, &b, &[t("nope>1")]).is_err());
        // Spaces are the user's: the same gate.
        assert_eq!(
            t(" plant_wake_latency : p50 > 1.2 "),
            t("plant_wake_latency:p50>1.2")
        );
        assert_eq!(t("missed_commands > 0"), t("missed_commands>0"));
        // A gate prints as `--fail-if` takes it, and reads back the same.
        for g in [
            "plant_wake_latency:p99>1.2",
            "plant_wake_latency:p99>200us",
            "stalls>3",
        ] {
            assert_eq!(t(&t(g).to_string()), t(g), "{g}");
        }
        assert!(
            "plant_wake_latency:p99>200parsecs"
                .parse::<Threshold>()
                .is_err()
        );
        assert!("missed_commands>1.5".parse::<Threshold>().is_err());
        assert!("plant_wake_latency:p42>1".parse::<Threshold>().is_err());
        assert!("plant_wake_latency:p50>-1".parse::<Threshold>().is_err());
    }

    #[test]
    fn unknown_metrics_and_long_lists_are_counted_not_kept() {
        let fixture: serde_json::Value =
            serde_json::from_str(include_str!("../tests/report_fixture.json")).unwrap();
        let mut v = fixture.clone();
        let known = fixture["metrics"].as_object().unwrap().len();
        let m = v["metrics"].as_object_mut().unwrap();
        let p = m.values().next().unwrap().clone();
        for i in 0..1000 {
            m.insert(format!("bogus_{i}"), p.clone());
        }
        v["estimator_restarts"] = serde_json::json!([{}, {}, {}]);
        let c: Compared = serde_json::from_value(v).unwrap();
        assert_eq!(c.metrics.0.len(), known);
        assert_eq!(c.metrics.1, 1000);
        assert_eq!(c.estimator_restarts, 3);
    }
}
