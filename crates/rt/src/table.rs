//! The stack's plain-text tables, through `comfy-table`: no borders, the first column left-aligned
//! and the others right-aligned, two spaces between columns, no wrapping, no trailing spaces. One
//! look for the run's table, `compare` and the benches.

use comfy_table::{CellAlignment, ContentArrangement, Table};

/// A table with this `header` and `rows`, rendered (lines end in `\n`): the first column
/// left-aligned, the others right-aligned.
pub fn render<H, R, C>(header: H, rows: impl IntoIterator<Item = R>) -> String
where
    H: IntoIterator<Item: ToString>,
    R: IntoIterator<Item = C>,
    C: ToString,
{
    render_aligned(header, rows, &[0])
}

/// [`render`] with the columns `left` (indices) left-aligned and the others right-aligned.
pub fn render_aligned<H, R, C>(
    header: H,
    rows: impl IntoIterator<Item = R>,
    left: &[usize],
) -> String
where
    H: IntoIterator<Item: ToString>,
    R: IntoIterator<Item = C>,
    C: ToString,
{
    let mut t = Table::new();
    t.load_style(comfy_table::presets::NOTHING)
        .set_content_arrangement(ContentArrangement::Disabled)
        .set_header(
            header
                .into_iter()
                .map(|h| h.to_string())
                .collect::<Vec<_>>(),
        );
    for r in rows {
        t.add_row(r.into_iter().map(|c| c.to_string()).collect::<Vec<_>>());
    }
    for (i, c) in t.column_iter_mut().enumerate() {
        c.set_padding((0, 2))
            .set_cell_alignment(if left.contains(&i) {
                CellAlignment::Left
            } else {
                CellAlignment::Right
            });
    }
    let mut s = String::new();
    for line in t.lines() {
        s += line.trim_end();
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn columns_line_up_with_the_first_left_and_the_rest_right() {
        let s = super::render(
            ["metric (us)", "p50"],
            [["plant_wake_latency", "12.5"], ["x", "1234.5"]],
        );
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines.len(), 3, "{s}");
        assert!(lines[1].starts_with("plant_wake_latency  "), "{s}");
        assert!(lines[2].starts_with("x "), "{s}");
        // Right-aligned: every line ends at the same column.
        let ends: Vec<usize> = lines.iter().map(|l| l.len()).collect();
        assert!(ends.iter().all(|e| *e == ends[0]), "{s}");
        assert!(!s.contains(" \n"), "{s}");
    }
}
