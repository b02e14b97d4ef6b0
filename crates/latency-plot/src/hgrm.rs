//! Reading a `.hgrm` percentile distribution (HdrHistogram's `outputPercentileDistribution` text,
//! values in microseconds) back into a curve.

use crate::{Curve, PlotError, nines};

/// The curve of a `.hgrm` text, in us: every line of value, percentile and total count; headers and
/// `#` lines are skipped, but for the unit line (`#[Unit    = us ...`; without one, us). An error
/// when no line is one (an empty histogram prints none), or for a unit it does not know.
pub fn parse_hgrm(label: &str, text: &str) -> Result<Curve, PlotError> {
    let mut rows = Vec::new();
    let mut to_us = 1.0;
    for line in text.lines() {
        if let Some(unit) = line.strip_prefix("#[Unit") {
            to_us = unit_to_us(label, unit)?;
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 3 || line.trim_start().starts_with('#') {
            continue;
        }
        let (Ok(v), Ok(q), Ok(n)) = (
            f[0].parse::<f64>(),
            f[1].parse::<f64>(),
            f[2].parse::<u64>(),
        ) else {
            continue;
        };
        if !(v.is_finite() && (0.0..=1.0).contains(&q)) {
            return Err(PlotError::Hgrm(format!(
                "{label}: a row out of range: {line}"
            )));
        }
        rows.push((q, v * to_us, n));
    }
    let Some(total) = rows.iter().map(|r| r.2).max() else {
        return Err(PlotError::Hgrm(format!("{label}: no percentile rows")));
    };
    Ok(Curve {
        label: label.to_string(),
        points: rows.iter().map(|&(q, v, _)| (nines(q, total), v)).collect(),
    })
}

/// The factor to us of the unit a `#[Unit = <unit> ...` line names (after `#[Unit`).
fn unit_to_us(label: &str, rest: &str) -> Result<f64, PlotError> {
    let unit = rest
        .trim_start()
        .trim_start_matches('=')
        .split_whitespace()
        .next();
    match unit.map(|u| u.trim_end_matches([']', ';'])) {
        Some("ns") => Ok(1e-3),
        Some("us") => Ok(1.0),
        Some("ms") => Ok(1e3),
        Some("s") => Ok(1e6),
        other => Err(PlotError::Hgrm(format!(
            "{label}: the unit {:?} is not known (ns, us, ms or s)",
            other.unwrap_or("")
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rows_of_a_distribution_become_points_on_the_nines_axis() {
        let text = "       Value     Percentile TotalCount 1/(1-Percentile)\n\n\
              16.447 0.000000000000          1           1.00\n\
              49.471 0.500000000000        603           2.00\n\
             116.095 0.990000000000       1190         100.00\n\
             900.000 1.000000000000       1200\n\
            #[Mean    =       60.000, StdDeviation   =       10.000]\n\
            #[Max     =      900.000, Total count    =         1200]\n";
        let c = parse_hgrm("w", text).unwrap();
        assert_eq!(c.points.len(), 4);
        assert_eq!(c.points[0], (0.0, 16.447));
        assert!((c.points[2].0 - 2.0).abs() < 1e-9);
        assert!((c.points[3].0 - 1200f64.log10()).abs() < 1e-12);
        assert!(parse_hgrm("e", "# nothing\n").is_err());
        // The unit line scales the values to us.
        let ns = format!("#[Unit    = ns]\n{text}");
        let c_ns = parse_hgrm("w", &ns).unwrap();
        assert!((c_ns.points[0].1 * 1e3 - c.points[0].1).abs() < 1e-9);
        let us = format!("#[Unit    = us (microseconds); the .hlog ... are in ns]\n{text}");
        assert_eq!(parse_hgrm("w", &us).unwrap().points, c.points);
        assert!(parse_hgrm("w", &format!("#[Unit = furlongs]\n{text}")).is_err());
        assert!(parse_hgrm("bad", "1.0 1.5 3\n").is_err());
    }
}
