//! The histogram files HdrHistogram's own tools read: one interval log per metric (`<metric>.hlog`,
//! compressed V2 histograms, cookie 0x1c849314, untagged, with the header and legend the Java
//! HistogramLogReader and HistogramLogProcessor expect), and one percentile distribution per metric
//! (`<metric>.hgrm`, as `outputPercentileDistribution` prints it, in microseconds).

use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;

use crate::monitor::metrics::{HistogramSet, Metric};
use crate::output::ReportError;
use crate::output::dir::ReportDir;

/// The interval logs being written, one buffer per metric (filled by the report thread).
pub struct IntervalLogs {
    bufs: Vec<Vec<u8>>,
    serializer: V2DeflateSerializer,
    base_ns: u64,
    /// Each metric's `.hlog` under its final name, written and flushed interval by interval (so a
    /// running stack's log can be tailed, as jHiccup's are); None once a write failed (the report's
    /// write at the end still replaces it whole).
    live: Vec<Option<std::fs::File>>,
}

impl IntervalLogs {
    /// Logs that write each interval into `files` as it ends (one per metric, in `Metric::ALL`
    /// order; a missing one is only written at the end, by [`Self::write`]).
    pub fn new(base_ns: u64, files: Vec<Option<std::fs::File>>) -> Self {
        let mut serializer = V2DeflateSerializer::new();
        let now = std::time::SystemTime::now();
        let bufs = Metric::ALL
            .iter()
            .map(|m| {
                let mut b = Vec::new();
                let _ = IntervalLogWriterBuilder::new()
                    .add_comment(&format!(
                        "robot-stack {} (values in ns), 1 s intervals",
                        m.name()
                    ))
                    .with_start_time(now)
                    .with_base_time(now)
                    .begin_log_with(&mut b, &mut serializer);
                b.extend_from_slice(
                    b"\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n",
                );
                b
            })
            .collect();
        let mut logs = IntervalLogs {
            bufs,
            serializer,
            base_ns,
            live: files,
        };
        for i in 0..Metric::ALL.len() {
            logs.write_live(i, 0);
        }
        logs
    }

    /// Writes out what metric `i`'s log holds from byte `from` on, to its live file.
    fn write_live(&mut self, i: usize, from: usize) {
        use std::io::Write as _;
        if let Some(Some(f)) = self.live.get_mut(i)
            && f.write_all(&self.bufs[i][from..]).is_err()
        {
            self.live[i] = None;
        }
    }

    /// Appends one interval of every metric (untagged: one metric per file).
    pub fn append(&mut self, set: &HistogramSet) {
        let start = std::time::Duration::from_nanos(set.start_ns.saturating_sub(self.base_ns));
        let dur = std::time::Duration::from_nanos(set.end_ns.saturating_sub(set.start_ns));
        for (i, m) in Metric::ALL.iter().enumerate() {
            let from = self.bufs[i].len();
            if let Ok(mut w) = IntervalLogWriterBuilder::new()
                .begin_log_with(&mut self.bufs[i], &mut self.serializer)
            {
                let _ = w.write_histogram(set.get(*m), start, dur, None);
            }
            self.write_live(i, from);
        }
    }

    /// Writes `<metric>.hlog` files into `dir`; returns their names.
    pub fn write(&self, dir: &ReportDir) -> Result<Vec<String>, ReportError> {
        let mut names = Vec::new();
        for (i, m) in Metric::ALL.iter().enumerate() {
            let name = format!("{}.hlog", m.name());
            dir.write(&name, &self.bufs[i])?;
            names.push(name);
        }
        Ok(names)
    }
}

pub use report_format::percentile_distribution;

/// Writes `<metric>.hgrm` for every metric of `total` into `dir`; returns their names.
pub fn write_distributions(
    dir: &ReportDir,
    total: &HistogramSet,
) -> Result<Vec<String>, ReportError> {
    let mut names = Vec::new();
    for m in Metric::ALL {
        let name = format!("{}.hgrm", m.name());
        dir.write(&name, percentile_distribution(total.get(m)).as_bytes())?;
        names.push(name);
    }
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::Histogram;
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

    fn set_with(values: &[u64], start_ns: u64) -> HistogramSet {
        let mut s = HistogramSet::new();
        for v in values {
            s.record(Metric::PlantWakeLatency, *v);
        }
        s.start_ns = start_ns;
        s.end_ns = start_ns + 1_000_000_000;
        s
    }

    #[test]
    fn every_interval_decodes_with_the_deflate_deserializer_and_is_untagged() {
        let mut logs = IntervalLogs::new(0, Vec::new());
        logs.append(&set_with(&[20_000, 30_000, 50_000], 0));
        logs.append(&set_with(&[25_000], 1_000_000_000));
        let i = Metric::ALL
            .iter()
            .position(|m| *m == Metric::PlantWakeLatency)
            .unwrap();
        let text = String::from_utf8(logs.bufs[i].clone()).unwrap();
        assert!(
            text.contains("\"StartTimestamp\",\"Interval_Length\""),
            "{text}"
        );
        assert!(!text.contains("Tag="), "{text}");
        let mut counts = Vec::new();
        for e in IntervalLogIterator::new(text.as_bytes()) {
            if let Ok(LogEntry::Interval(h)) = e {
                assert!(h.tag().is_none());
                use base64::Engine as _;
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(h.encoded_histogram())
                    .unwrap();
                // The compressed V2 cookie.
                assert_eq!(&bytes[..4], &0x1c84_9314u32.to_be_bytes());
                let d: Histogram<u64> = Deserializer::new()
                    .deserialize(&mut std::io::Cursor::new(&bytes))
                    .unwrap();
                counts.push(d.len());
            }
        }
        assert_eq!(counts, vec![3, 1]);
    }

    #[test]
    fn the_percentile_distribution_reads_like_hdrhistograms_own() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for v in 1..=1000u64 {
            h.record(v * 1000).unwrap();
        }
        let s = percentile_distribution(&h);
        let (unit, table) = s.split_once('\n').unwrap();
        assert_eq!(unit, report_format::hgrm::UNIT_LINE);
        assert!(table.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)\n\n"));
        let last = s
            .lines()
            .rfind(|l| !l.starts_with('#') && !l.is_empty())
            .unwrap();
        let cols: Vec<&str> = last.split_whitespace().collect();
        assert_eq!(cols.len(), 3, "{last}");
        assert!(
            (cols[0].parse::<f64>().unwrap() - 1000.0).abs() < 1.0,
            "{last}"
        );
        assert_eq!(cols[1], "1.000000000000");
        assert_eq!(cols[2], "1000");
        assert!(s.contains("Total count    =         1000]"), "{s}");
        assert!(s.contains("SubBuckets     =         2048]"), "{s}");
    }
}
