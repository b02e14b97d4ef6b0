//! The `.hlog` interval logs read back (HdrHistogram's format, through the hdrhistogram crate): the
//! whole run's histogram of a metric, the sum of its intervals. A run whose supervisor was killed has
//! them (they are written interval by interval) but no `.hgrm`, which is written at the end.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

/// An interval log that does not read.
#[derive(Debug, thiserror::Error)]
pub enum HlogError {
    #[error("line {line}: {why}")]
    Bad { line: usize, why: String },
    #[error("no interval in it")]
    Empty,
}

/// The sum of every interval of the interval log `bytes` (values in ns). A last line cut in the
/// middle of its write (a killed writer) is left out; any other line that does not read is an error.
pub fn read(bytes: &[u8]) -> Result<Histogram<u64>, HlogError> {
    use base64::Engine as _;
    // Only whole lines: the writer's last one may be cut.
    let whole = match bytes.iter().rposition(|b| *b == b'\n') {
        Some(end) => &bytes[..=end],
        None => &[][..],
    };
    let mut total: Option<Histogram<u64>> = None;
    let mut de = Deserializer::new();
    for (i, entry) in IntervalLogIterator::new(whole).enumerate() {
        let bad = |why: String| HlogError::Bad { line: i + 1, why };
        let LogEntry::Interval(h) = entry.map_err(|e| bad(format!("{e:?}")))? else {
            continue;
        };
        let data = base64::engine::general_purpose::STANDARD
            .decode(h.encoded_histogram())
            .map_err(|e| bad(e.to_string()))?;
        let part: Histogram<u64> = de
            .deserialize(&mut std::io::Cursor::new(&data))
            .map_err(|e| bad(format!("{e:?}")))?;
        match &mut total {
            Some(t) => t.add(&part).map_err(|e| bad(format!("{e:?}")))?,
            None => total = Some(part),
        }
    }
    total.ok_or(HlogError::Empty)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::V2DeflateSerializer;
    use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;

    fn log_of(parts: &[&[u64]]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut ser = V2DeflateSerializer::new();
        let mut w = IntervalLogWriterBuilder::new()
            .begin_log_with(&mut out, &mut ser)
            .unwrap();
        for (k, values) in parts.iter().enumerate() {
            let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
            values.iter().for_each(|v| h.record(*v).unwrap());
            let start = std::time::Duration::from_secs(k as u64);
            let len = std::time::Duration::from_secs(1);
            w.write_histogram(&h, start, len, None).unwrap();
        }
        drop(w);
        out
    }

    #[test]
    fn every_interval_is_summed_and_a_cut_last_line_left_out() {
        let log = log_of(&[&[1000, 2000], &[3000], &[50_000]]);
        let h = read(&log).unwrap();
        assert_eq!(h.len(), 4);
        assert_eq!(h.max(), h.highest_equivalent(50_000));
        // Cut in the middle of the last interval's line: the first two remain.
        let cut = &log[..log.len() - 10];
        assert_eq!(read(cut).unwrap().len(), 3);
        assert!(matches!(read(b"#[StartTime: 0]\n"), Err(HlogError::Empty)));
        assert!(read(b"0.0,1.0,1.0,not base64!\n").is_err());
    }
}
