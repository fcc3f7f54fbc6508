//! Plots (plotters): MTF curves as SVG and PNG, with labelled axes, units,
//! a legend and a title naming the display. Text in PNGs is drawn with the
//! DejaVu Sans font embedded by the `dejavu` crate, so no system font is
//! needed.

use crate::error::{Error, Result};
use crate::mtf::MtfCurve;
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

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    curves: &[MtfCurve],
    title: &str,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let xmax = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.cycles_per_mm))
        .fold(0.0f64, f64::max)
        * 1.02;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..xmax.max(1e-6), 0.0..1.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("spatial frequency (cycles/mm)")
        .y_desc("MTF (achieved / target contrast), cone mean")
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, c) in curves.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.cycles_per_mm, p.mtf_mean)),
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
                    .map(|p| Circle::new((p.cycles_per_mm, p.mtf_mean), 3, colour.filled())),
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

/// Write `curves` as an SVG and a PNG plot. Both go through temporary
/// names and are renamed when complete.
pub fn mtf_plots(svg: &Path, png: &Path, curves: &[MtfCurve], title: &str) -> Result<()> {
    register_font();
    let fail = |p: &Path, e: String| Error::Output {
        path: p.to_path_buf(),
        reason: format!("cannot draw plot: {e}"),
    };
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (900, 600)).into_drawing_area();
        draw(root, curves, title).map_err(|e| fail(svg, e))?;
    }
    crate::io::write::atomic_write(svg, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes()).map_err(|e| Error::io(svg, e))
    })?;
    let (w, h) = PNG_SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, PNG_SIZE).into_drawing_area();
        draw(root, curves, title).map_err(|e| fail(png, e))?;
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
