//! Percentile-distribution plots of latency histograms, as HdrHistogram's plotter draws them: the
//! x axis is the percentile on a log "nines" scale (0 %, 90 %, 99 %, 99.9 %, ...: x = log10(1/(1-q))),
//! the y axis the latency in microseconds (log scale, so a 20 us median and a 40 ms stall fit in one
//! plot). Rendered in pure Rust with an embedded font (no system library) into PNG bytes, so the
//! caller writes them where and how it must (the supervisor through its report directory's fd).

mod hgrm;

pub use hgrm::parse_hgrm;

use hdrhistogram::{Counter, Histogram};
use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// One percentile curve: its legend and its points (x on the nines axis, value in us), x ascending.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One plot: its title and its curves.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub curves: Vec<Curve>,
}

/// The nines axis: log10(1/(1-q)); the 100th percentile (the maximum) sits at log10(count), where a
/// run of `count` samples ends.
pub fn nines(q: f64, count: u64) -> f64 {
    let end = (count.max(10) as f64).log10();
    if q >= 1.0 {
        end
    } else {
        (1.0 / (1.0 - q)).log10().min(end)
    }
}

/// The percentile curve of a histogram in nanoseconds (5 steps per halving of the distance to 100 %,
/// as `outputPercentileDistribution` prints it). None when the histogram is empty.
pub fn curve_of<T: Counter>(label: &str, h: &Histogram<T>) -> Option<Curve> {
    if h.is_empty() {
        return None;
    }
    let n = h.len();
    let points = h
        .iter_quantiles(5)
        .map(|v| {
            (
                nines(v.quantile_iterated_to(), n),
                h.highest_equivalent(v.value_iterated_to()) as f64 / 1e3,
            )
        })
        .collect();
    Some(Curve {
        label: label.to_string(),
        points,
    })
}

/// Registers the embedded font under the family name plotters asks for by default (once).
pub fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = register_font("sans-serif", FontStyle::Normal, ttf_noto_sans::REGULAR);
    });
}

/// The label of a point of the nines axis: 0 %, 90 %, 99 %, 99.9 %, ...
fn nines_label(x: &f64) -> String {
    let q = 100.0 * (1.0 - 10f64.powf(-x));
    let digits = (x.round() as i32 - 2).max(0) as usize;
    format!("{q:.digits$} %")
}

/// Colours that stay apart on white, in order.
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(60, 60, 60),
];

/// Plot size of one panel, px.
const PANEL_W: u32 = 760;
const PANEL_H: u32 = 520;

/// What failed in drawing a plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("not a percentile distribution: {0}")]
    Hgrm(String),
    #[error("drawing: {0}")]
    Draw(String),
    #[error("encoding the PNG: {0}")]
    Png(String),
}

/// Renders `panels` in a grid of `columns` under `title`; the PNG bytes. Empty panels are drawn with
/// a note, so every metric keeps its place.
pub fn render_png(title: &str, panels: &[Panel], columns: usize) -> Result<Vec<u8>, PlotError> {
    ensure_font();
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let (w, h) = (PANEL_W * columns as u32, PANEL_H * rows as u32 + 40);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let root = root
            .titled(title, ("sans-serif", 24))
            .map_err(|e| PlotError::Draw(e.to_string()))?;
        let areas = root.split_evenly((rows, columns));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel).map_err(|e| PlotError::Draw(e.to_string()))?;
        }
        root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
    }
    encode_png(&buf, w, h)
}

/// An RGB8 buffer of `w` x `h` pixels (what `BitMapBackend::with_buffer` drew) as PNG bytes,
/// through the `png` crate.
pub fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, PlotError> {
    let mut png = Vec::new();
    let mut enc = png::Encoder::new(&mut png, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut wr| wr.write_image_data(rgb))
        .map_err(|e| PlotError::Png(e.to_string()))?;
    Ok(png)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_panel(
    area: &Area,
    panel: &Panel,
) -> std::result::Result<
    (),
    DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>,
> {
    let values = panel
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite() && *v > 0.0);
    let (lo, hi) = values.fold((f64::INFINITY, 0f64), |(l, h), v| (l.min(v), h.max(v)));
    if !hi.is_finite() || hi <= 0.0 {
        area.draw(&Text::new(
            format!("{}: no samples", panel.title),
            (40, 40),
            ("sans-serif", 16).into_font(),
        ))?;
        return Ok(());
    }
    let x_end = panel
        .curves
        .iter()
        .filter_map(|c| c.points.last().map(|p| p.0))
        .fold(3.0f64, f64::max)
        .ceil();
    let y = (lo * 0.8).max(0.01)..(hi * 1.3).max(lo * 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0f64..x_end, y.log_scale())?;
    chart
        .configure_mesh()
        .x_labels(x_end as usize + 1)
        .x_desc("percentile")
        .y_desc("latency, us (log)")
        .x_label_formatter(&nines_label)
        .y_label_formatter(&|v| format!("{v}"))
        .draw()?;
    for (i, c) in panel.curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let pts = c
            .points
            .iter()
            .copied()
            .filter(|(x, v)| x.is_finite() && v.is_finite() && *v > 0.0);
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nines_axis_puts_each_nine_one_unit_further() {
        assert_eq!(nines(0.0, 1000), 0.0);
        assert!((nines(0.9, 1000) - 1.0).abs() < 1e-12);
        assert!((nines(0.99, 1000) - 2.0).abs() < 1e-9);
        // The maximum sits where a run of this many samples ends.
        assert!((nines(1.0, 1000) - 3.0).abs() < 1e-12);
        assert!((nines(0.9999, 1000) - 3.0).abs() < 1e-12);
        assert_eq!(nines_label(&0.0), "0 %");
        assert_eq!(nines_label(&2.0), "99 %");
        assert_eq!(nines_label(&4.0), "99.99 %");
    }

    #[test]
    fn a_curve_rises_from_the_minimum_to_the_maximum() {
        let mut h = Histogram::<u32>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
        for v in 1..=10_000u64 {
            h.record(v * 1000).unwrap();
        }
        let c = curve_of("x", &h).unwrap();
        assert!(
            c.points
                .windows(2)
                .all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1)
        );
        let last = c.points.last().unwrap();
        assert!((last.0 - 4.0).abs() < 1e-9, "{last:?}");
        assert!((last.1 - 10_000.0).abs() / 10_000.0 < 1e-3, "{last:?}");
        assert!(curve_of("e", &Histogram::<u32>::new(3).unwrap()).is_none());
    }

    #[test]
    fn a_plot_is_a_png_of_the_grid_size() {
        let mut h = Histogram::<u64>::new(3).unwrap();
        for v in [20_000u64, 30_000, 45_000, 120_000] {
            h.record(v).unwrap();
        }
        let panels = vec![
            Panel {
                title: "a".into(),
                curves: vec![curve_of("wake", &h).unwrap()],
            },
            Panel {
                title: "empty".into(),
                curves: vec![],
            },
            Panel {
                title: "c".into(),
                curves: vec![curve_of("wake", &h).unwrap()],
            },
        ];
        let png = render_png("t", &panels, 2).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian, at bytes 16..24.
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let hgt = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, hgt), (2 * PANEL_W, 2 * PANEL_H + 40));
    }
}
