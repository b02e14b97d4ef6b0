//! Recorded against replayed, bit for bit, field by field.

/// A message's recorded pair of values (one per axis), by name.
pub type Field<T> = (&'static str, fn(&T) -> [f64; 2]);

/// The same bits, or both NaN.
pub fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// The first of `fields` (name and axis, `adaptive_gain[1]`) where `recorded` and `replayed` differ,
/// with both values; the field named `skip` is not compared.
pub fn first_difference<T>(
    fields: &[Field<T>],
    recorded: &T,
    replayed: &T,
    skip: Option<&str>,
) -> Option<(String, f64, f64)> {
    for (name, get) in fields {
        if skip == Some(*name) {
            continue;
        }
        let (r, p) = (get(recorded), get(replayed));
        for i in 0..2 {
            if !same(r[i], p[i]) {
                return Some((format!("{name}[{i}]"), r[i], p[i]));
            }
        }
    }
    None
}
