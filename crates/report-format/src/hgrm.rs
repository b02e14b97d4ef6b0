//! The `.hgrm` text of a histogram: HdrHistogram's percentile distribution.

use std::fmt::Write as _;

use hdrhistogram::Histogram;

/// Nanoseconds per microsecond: the `.hgrm` files are in us.
const NS_PER_US: f64 = 1000.0;

/// The first line of every `.hgrm`: its unit, in HdrHistogram's comment style (readers of the format
/// skip `#` lines), since the `.hlog` interval logs beside it are in nanoseconds.
pub const UNIT_LINE: &str =
    "#[Unit    = us (microseconds); the .hlog interval logs of the same run are in ns]";

/// The percentile distribution of `h` (ns) in us, as HdrHistogram's `outputPercentileDistribution`
/// prints it (5 percentile ticks per half distance), after the [`UNIT_LINE`].
pub fn percentile_distribution<T: hdrhistogram::Counter>(h: &Histogram<T>) -> String {
    let mut s = format!(
        "{UNIT_LINE}\n{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    if h.is_empty() {
        s += "#[Mean    =          NaN, StdDeviation   =          NaN]\n";
        s += "#[Max     =          NaN, Total count    =            0]\n";
    } else {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / NS_PER_US;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    s,
                    "{value:12.3} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(s, "{value:12.3} {q:2.12} {total:10}");
            }
        }
        let _ = writeln!(
            s,
            "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]",
            h.mean() / NS_PER_US,
            h.stdev() / NS_PER_US
        );
        let _ = writeln!(
            s,
            "#[Max     = {:12.3}, Total count    = {:12}]",
            h.max() as f64 / NS_PER_US,
            h.len()
        );
    }
    // HdrHistogram's sub-bucket count for the histogram's significant figures.
    let sub_buckets = (2 * 10u64.pow(h.sigfig() as u32)).next_power_of_two();
    let _ = writeln!(
        s,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_buckets
    );
    s
}
