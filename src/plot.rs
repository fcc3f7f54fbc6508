//! Line plots (plotters), for MTF curves and design sweeps, as SVG and
//! PNG, with labelled axes, units, a legend and a title naming the
//! display. Text in PNGs is drawn with the
//! DejaVu Sans font embedded by the `dejavu` crate, so no system font is
//! needed.

use crate::error::{Error, Result};
use plotters::coord::ranged1d::ValueFormatter;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// PNG plot size, pixels.
pub const PNG_SIZE: (u32, u32) = (1200, 800);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in; registration cannot fail for it.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// One line of a plot.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// A line plot's frame.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    /// `None`: fitted to the data.
    pub y_range: Option<(f64, f64)>,
    /// A logarithmic y axis: only points with `y > 0` are drawn.
    pub y_log: bool,
}

/// A tick label for `v` on an axis from `lo` to `hi`: every tick of the
/// axis in one notation and precision, with enough digits to tell ticks a
/// tenth of the span apart, in scientific notation where the values are
/// small or large (a flicker axis of 1e-4 nepers must not read 0.0 at
/// every tick).
pub fn tick_label(v: f64, lo: f64, hi: f64) -> String {
    let span = (hi - lo).abs();
    let mag = lo.abs().max(hi.abs());
    let step = (span / 10.0).max(f64::MIN_POSITIVE);
    if v == 0.0 {
        return "0".into();
    }
    if !(1e-2..1e5).contains(&mag) {
        let digits = ((mag / step).log10().ceil() + 1.0).clamp(1.0, 6.0) as usize;
        return format!("{v:.prec$e}", prec = digits - 1);
    }
    let decimals = (-step.log10()).ceil().max(0.0) as usize;
    format!("{v:.decimals$}", decimals = decimals.min(6))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    series: &[Series],
    frame: &Frame,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    // Points that are not finite (an exact reproduction's infinite PSNR)
    // cannot be drawn; they stay in the tables.
    let finite =
        |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite() && (!frame.y_log || p.1 > 0.0);
    let all = || series.iter().flat_map(|c| c.points.iter().filter(finite));
    let xmin = all().map(|p| p.0).fold(f64::INFINITY, f64::min).min(0.0);
    let xmax = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let xmax = xmin + (xmax - xmin).max(1e-6) * 1.02;
    let (xmin, xmax) = if xmin.is_finite() && xmax.is_finite() {
        (xmin, xmax)
    } else {
        (0.0, 1.0)
    };
    let (ylo, yhi) = frame.y_range.unwrap_or_else(|| {
        let lo = all().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = all().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        if !(lo.is_finite() && hi.is_finite()) {
            return if frame.y_log { (1e-6, 1.0) } else { (0.0, 1.0) };
        }
        if frame.y_log {
            // A fifth of a decade either side, at least a decade in all.
            let (lo, hi) = (lo / 10f64.powf(0.2), hi * 10f64.powf(0.2));
            return if hi / lo < 10.0 {
                let mid = (lo * hi).sqrt();
                (mid / 10f64.sqrt(), mid * 10f64.sqrt())
            } else {
                (lo, hi)
            };
        }
        let pad = 0.05 * (hi - lo).max(1e-6);
        (lo - pad, hi + pad)
    });
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(frame.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(70);
    if frame.y_log {
        let chart = builder
            .build_cartesian_2d(xmin..xmax, (ylo..yhi).log_scale())
            .map_err(|e| e.to_string())?;
        let y_label = |v: &f64| log_tick_label(*v);
        draw_lines(chart, series, frame, &y_label, &finite)?;
    } else {
        let chart = builder
            .build_cartesian_2d(xmin..xmax, ylo..yhi)
            .map_err(|e| e.to_string())?;
        let y_label = |v: &f64| tick_label(*v, ylo, yhi);
        draw_lines(chart, series, frame, &y_label, &finite)?;
    }
    root.present().map_err(|e| e.to_string())
}

/// The mesh, lines, points and legend of [`draw`] on `chart`, with linear
/// or logarithmic y.
fn draw_lines<'a, DB: DrawingBackend + 'a, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    series: &[Series],
    frame: &Frame,
    y_label: &dyn Fn(&f64) -> String,
    finite: &dyn Fn(&&(f64, f64)) -> bool,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(frame.x_desc)
        .y_desc(frame.y_desc)
        .y_label_formatter(y_label)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, c) in series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                c.points.iter().filter(finite).copied(),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(
                c.points
                    .iter()
                    .filter(finite)
                    .map(|&p| Circle::new(p, 3, colour.filled())),
            )
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Write `series` as an SVG and a PNG line plot, each through a temporary
/// name renamed when complete.
pub fn line_plots(svg: &Path, png: &Path, series: &[Series], frame: &Frame) -> Result<()> {
    register_font();
    let fail = |p: &Path, e: String| Error::Output {
        path: p.to_path_buf(),
        reason: format!("cannot draw plot: {e}"),
    };
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (900, 600)).into_drawing_area();
        draw(root, series, frame).map_err(|e| fail(svg, e))?;
    }
    crate::io::write::atomic_write(svg, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes()).map_err(|e| Error::io(svg, e))
    })?;
    let (w, h) = PNG_SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, PNG_SIZE).into_drawing_area();
        draw(root, series, frame).map_err(|e| fail(png, e))?;
    }
    crate::io::write::atomic_write(png, |f| {
        let mut enc = png::Encoder::new(f, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| fail(png, e.to_string()))?;
        wr.write_image_data(&buf)
            .map_err(|e| fail(png, e.to_string()))?;
        wr.finish().map_err(|e| fail(png, e.to_string()))
    })
}

/// PNG size of a [`panel_plots`] figure, pixels.
pub const PANEL_PNG_SIZE: (u32, u32) = (1800, 1000);

/// The x axis that the panels of a [`panel_plots`] figure share.
#[derive(Debug, Clone)]
pub struct SharedX<'a> {
    pub desc: &'a str,
    /// Logarithmic axis (every x must be > 0).
    pub log: bool,
    /// A second scale along the top of each panel: its description and
    /// the factor from the primary unit (e.g. cycles/degree per cycle/mm).
    pub secondary: Option<(&'a str, f64)>,
}

/// One panel: its y axis and its curves. Series `i` of every panel is the
/// same quantity in another unit and is drawn in the same style; the
/// legend shows the first panel's labels.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    pub title: &'a str,
    pub y_desc: &'a str,
    /// `None`: fitted to the data.
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
}

/// Colours told apart with colour-vision deficiencies (Okabe and Ito).
const OKABE_ITO: [(u8, u8, u8); 8] = [
    (0, 114, 178),
    (213, 94, 0),
    (0, 158, 115),
    (204, 121, 167),
    (86, 180, 233),
    (230, 159, 0),
    (0, 0, 0),
    (240, 228, 66),
];

/// Style of series `i`: colour, dash pattern (`None`: solid), marker kind,
/// stroke width. Earlier series are drawn first and wider, so that a later
/// curve lying on an earlier one leaves it visible at both sides and
/// through its dashes.
fn series_style(i: usize) -> (RGBColor, Option<(u32, u32)>, usize, u32) {
    let (r, g, b) = OKABE_ITO[i % OKABE_ITO.len()];
    let dash = [None, Some((12, 6)), Some((3, 4)), Some((18, 5))][(i / 2) % 4];
    let width = [5, 4, 3, 2][i.min(3)];
    (RGBColor(r, g, b), dash, i % 4, width)
}

fn marker<DB: DrawingBackend, X: Ranged<ValueType = f64>, Y: Ranged<ValueType = f64>>(
    area: &DrawingArea<DB, Cartesian2d<X, Y>>,
    kind: usize,
    at: (f64, f64),
    colour: RGBColor,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let s = colour.stroke_width(2);
    match kind {
        0 => area.draw(&Circle::new(at, 5, colour.filled())),
        1 => area.draw(&TriangleMarker::new(at, 7, s)),
        2 => area.draw(&Cross::new(at, 6, s)),
        _ => area.draw(&Circle::new(at, 5, s)),
    }
    .map_err(|e| e.to_string())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    x: &SharedX,
    (xmin, xmax): (f64, f64),
    panel: &Panel,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite() && (!x.log || p.0 > 0.0);
    let (ylo, yhi) = panel.y_range.unwrap_or_else(|| {
        let ys = || {
            panel
                .series
                .iter()
                .flat_map(|c| c.points.iter().filter(finite))
        };
        let lo = ys().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = ys().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        if !(lo.is_finite() && hi.is_finite()) {
            return (0.0, 1.0);
        }
        let pad = 0.05 * (hi - lo).max(1e-6);
        (lo - pad, hi + pad)
    });
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(panel.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(56)
        .y_label_area_size(76)
        .top_x_label_area_size(if x.secondary.is_some() { 56 } else { 0 });
    let s = x.secondary.map(|(_, f)| f).unwrap_or(1.0);
    // One body for both axis kinds: plotters' log and linear ranges are
    // different types.
    macro_rules! body {
        ($xr:expr, $sxr:expr) => {{
            let mut chart = builder
                .build_cartesian_2d($xr, ylo..yhi)
                .map_err(|e| e.to_string())?
                .set_secondary_coord($sxr, ylo..yhi);
            // At most 8 labelled ticks a log axis: plotters' own choice over
            // less than two decades overprints its labels.
            let x_labels = if x.log { 8 } else { 10 };
            let x_label = |v: &f64| log_tick_label(*v);
            chart
                .configure_mesh()
                .x_desc(x.desc)
                .x_labels(x_labels)
                .x_label_formatter(&x_label)
                .y_desc(panel.y_desc)
                .label_style(("sans-serif", 18))
                .axis_desc_style(("sans-serif", 20))
                .draw()
                .map_err(|e| e.to_string())?;
            if let Some((desc, _)) = x.secondary {
                chart
                    .configure_secondary_axes()
                    .x_desc(desc)
                    .y_labels(0)
                    .label_style(("sans-serif", 18))
                    .axis_desc_style(("sans-serif", 20))
                    .draw()
                    .map_err(|e| e.to_string())?;
            }
            for (i, c) in panel.series.iter().enumerate() {
                let (colour, dash, kind, width) = series_style(i);
                let pts: Vec<(f64, f64)> = c.points.iter().filter(finite).copied().collect();
                let style = colour.stroke_width(width);
                match dash {
                    None => chart
                        .draw_series(LineSeries::new(pts.iter().copied(), style))
                        .map(|_| ()),
                    Some((on, off)) => chart
                        .draw_series(DashedLineSeries::new(pts.iter().copied(), on, off, style))
                        .map(|_| ()),
                }
                .map_err(|e| e.to_string())?;
                // Markers on every third point, offset per series so that
                // coinciding curves do not hide each other's markers; on
                // every point of a short series (a single point has no
                // line to show it).
                let (skip, step) = if pts.len() <= SHORT_SERIES {
                    (0, 1)
                } else {
                    (i % 3, 3)
                };
                for p in pts.iter().skip(skip).step_by(step) {
                    marker(chart.plotting_area(), kind, *p, colour)?;
                }
            }
        }};
    }
    if x.log {
        body!((xmin..xmax).log_scale(), (xmin * s..xmax * s).log_scale());
    } else {
        body!(xmin..xmax, xmin * s..xmax * s);
    }
    Ok(())
}

fn draw_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x: &SharedX,
    panels: &[Panel],
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let labels: Vec<&str> = panels
        .first()
        .map(|p| p.series.iter().map(|s| s.label.as_str()).collect())
        .unwrap_or_default();
    // The legend has its own strip below the panels, so it covers no curve.
    let (w, h) = root.dim_in_pixel();
    let columns = 3usize;
    let rows = labels.len().div_ceil(columns).max(1) as u32;
    let legend_h = 16 + 30 * rows;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|e| e.to_string())?;
    let (body, legend) = root.split_vertically(h.saturating_sub(legend_h + 40));
    let xs = || {
        panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|c| c.points.iter()))
            .map(|p| p.0)
            .filter(|v| v.is_finite() && (!x.log || *v > 0.0))
    };
    let mut xmin = xs().fold(f64::INFINITY, f64::min);
    let mut xmax = xs().fold(f64::NEG_INFINITY, f64::max);
    if !(xmin.is_finite() && xmax.is_finite()) {
        (xmin, xmax) = (1.0, 2.0);
    }
    if x.log {
        (xmin, xmax) = (xmin / 1.05, xmax * 1.05);
    } else {
        let pad = 0.02 * (xmax - xmin).max(1e-6);
        (xmin, xmax) = (xmin.min(0.0), xmax + pad);
    }
    let areas = body.split_evenly((1, panels.len().max(1)));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, x, (xmin, xmax), p)?;
    }
    let col_w = (w as i32 - 40) / columns as i32;
    for (i, label) in labels.iter().enumerate() {
        let (colour, dash, kind, width) = series_style(i);
        let (cx, cy) = (
            20 + col_w * (i % columns) as i32,
            12 + 30 * (i / columns) as i32,
        );
        let style = colour.stroke_width(width);
        let seg = vec![(cx, cy + 10), (cx + 56, cy + 10)];
        match dash {
            None => legend.draw(&PathElement::new(seg, style)),
            Some((on, off)) => legend.draw(&DashedPathElement::new(seg, on, off, style)),
        }
        .map_err(|e| e.to_string())?;
        let at = (cx + 28, cy + 10);
        let s = colour.stroke_width(2);
        match kind {
            0 => legend.draw(&Circle::new(at, 5, colour.filled())),
            1 => legend.draw(&TriangleMarker::new(at, 7, s)),
            2 => legend.draw(&Cross::new(at, 6, s)),
            _ => legend.draw(&Circle::new(at, 5, s)),
        }
        .map_err(|e| e.to_string())?;
        legend
            .draw(&Text::new(
                label.to_string(),
                (cx + 66, cy),
                ("sans-serif", 18).into_font().color(&BLACK),
            ))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// A tick label of three significant digits, trailing zeros dropped.
fn log_tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (2.0 - v.abs().log10().floor()).clamp(0.0, 12.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Series of at most this many points carry a marker on every point.
const SHORT_SERIES: usize = 24;

/// `panels` side by side, sharing the x axis `x`, with one legend strip
/// below them, as SVG text (1500 x 820).
pub fn panel_svg(title: &str, x: &SharedX, panels: &[Panel]) -> Result<String> {
    register_font();
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (1500, 820)).into_drawing_area();
        draw_panels(root, title, x, panels).map_err(|e| Error::Output {
            path: "plot.svg".into(),
            reason: format!("cannot draw plot: {e}"),
        })?;
    }
    Ok(text)
}

/// Write `panels` side by side, sharing the x axis `x`, with one legend
/// strip below them, as an SVG and a PNG ([`PANEL_PNG_SIZE`]), each
/// through a temporary name renamed when complete.
pub fn panel_plots(
    svg: &Path,
    png: &Path,
    title: &str,
    x: &SharedX,
    panels: &[Panel],
) -> Result<()> {
    register_font();
    let fail = |p: &Path, e: String| Error::Output {
        path: p.to_path_buf(),
        reason: format!("cannot draw plot: {e}"),
    };
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (1500, 820)).into_drawing_area();
        draw_panels(root, title, x, panels).map_err(|e| fail(svg, e))?;
    }
    crate::io::write::atomic_write(svg, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes()).map_err(|e| Error::io(svg, e))
    })?;
    let (w, h) = PANEL_PNG_SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, PANEL_PNG_SIZE).into_drawing_area();
        draw_panels(root, title, x, panels).map_err(|e| fail(png, e))?;
    }
    crate::io::write::atomic_write(png, |f| {
        let mut enc = png::Encoder::new(f, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| fail(png, e.to_string()))?;
        wr.write_image_data(&buf)
            .map_err(|e| fail(png, e.to_string()))?;
        wr.finish().map_err(|e| fail(png, e.to_string()))
    })
}

#[cfg(test)]
mod tick_tests {
    use super::tick_label;

    /// Ticks a tenth of the span apart read differently, at any scale.
    #[test]
    fn ticks_a_tenth_of_the_span_apart_differ() {
        for (lo, span) in [
            (0.0, 4e-4),
            (1e-5, 2e-5),
            (0.0, 1.0),
            (10.0, 3.0),
            (0.0, 2e6),
            (0.08, 0.02),
        ] {
            let labels: Vec<String> = (0..=10)
                .map(|i| tick_label(lo + span * i as f64 / 10.0, lo, lo + span))
                .collect();
            for w in labels.windows(2) {
                assert_ne!(w[0], w[1], "{lo} + {span}: {labels:?}");
            }
        }
        assert_eq!(tick_label(0.0, 0.0, 1e-4), "0");
        assert_eq!(tick_label(0.5, 0.0, 1.0), "0.5");
        // One precision over the axis.
        assert_eq!(tick_label(2e-5, 1e-5, 9e-5), "2.00e-5");
        assert_eq!(tick_label(8e-5, 1e-5, 9e-5), "8.00e-5");
        // Log axes: three significant digits.
        assert_eq!(super::log_tick_label(0.1), "0.1");
        assert_eq!(super::log_tick_label(0.0345), "0.0345");
        assert_eq!(super::log_tick_label(2.0), "2");
        assert_eq!(super::log_tick_label(1234.0), "1234");
    }
}
