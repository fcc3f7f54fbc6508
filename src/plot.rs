//! Line plots (plotters), for MTF curves and design sweeps, as SVG and
//! PNG, with labelled axes, units, a legend and a title naming the
//! display. Text in PNGs is drawn with the
//! DejaVu Sans font embedded by the `dejavu` crate, so no system font is
//! needed.

use crate::error::{Error, Result};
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
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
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
            return (0.0, 1.0);
        }
        let pad = 0.05 * (hi - lo).max(1e-6);
        (lo - pad, hi + pad)
    });
    let mut chart = ChartBuilder::on(&root)
        .caption(frame.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(xmin..xmax, ylo..yhi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(frame.x_desc)
        .y_desc(frame.y_desc)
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
    root.present().map_err(|e| e.to_string())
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
