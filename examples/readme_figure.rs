//! The README's picture: `samples/studio.exr` decomposed for the default
//! display through the library's in-memory entry point, drawn as one PNG.
//! Top row: the input over its whole range (log-mapped), the target as
//! the display can show it (clipped to its range) and the centre view of
//! the decomposition; bottom row: the three layers' transmittances, front
//! (in colour) first.
//!
//! usage: cargo run --release --example readme_figure -- [OUT.png]
//! (default docs/figure.png; scripts/readme-figure runs it)

use exr::prelude::*;
use l3d_hdr::colour::srgb_encode_8bit as srgb8;
use l3d_hdr::{decompose_image, DisplayFile, LinearImage, Options};

/// Panel size, pixels.
const PW: usize = 512;
const PH: usize = 256;
const GAP: usize = 8;

/// Box-downsample an interleaved image of `c` channels to the panel size
/// and paste it at `(x0, y0)`, each sample through `f`.
#[allow(clippy::too_many_arguments)]
fn paste(
    canvas: &mut image::RgbImage,
    src: &[f32],
    c: usize,
    w: usize,
    h: usize,
    x0: usize,
    y0: usize,
    f: &dyn Fn(f64) -> u8,
) {
    let (fx, fy) = (w / PW, h / PH);
    for py in 0..PH {
        for px in 0..PW {
            let mut acc = [0.0f64; 3];
            for dy in 0..fy {
                for dx in 0..fx {
                    let p = (py * fy + dy) * w + px * fx + dx;
                    for (k, a) in acc.iter_mut().enumerate() {
                        *a += src[c * p + if c == 1 { 0 } else { k }] as f64;
                    }
                }
            }
            let n = (fx * fy) as f64;
            let rgb = image::Rgb([f(acc[0] / n), f(acc[1] / n), f(acc[2] / n)]);
            canvas.put_pixel((x0 + px) as u32, (y0 + py) as u32, rgb);
        }
    }
}

fn main() -> std::result::Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "docs/figure.png".into());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // The sample is linear Rec.709 with a data window at the origin: read
    // its RGB directly.
    let image = read_first_rgba_layer_from_file(
        root.join("samples/studio.exr"),
        |res, _| (res.width(), vec![0f32; 3 * res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<f32>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let p = 3 * (pos.y() * *w + pos.x());
            px[p..p + 3].copy_from_slice(&[r, g, b]);
        },
    )?;
    let size = image.layer_data.size;
    let (w, h) = (size.width(), size.height());
    let rgb = image.layer_data.channel_data.pixels.1;
    let input = LinearImage::new(w, h, rgb)?;
    let display = DisplayFile::preset("paper-hdr-3")?.resolve(&Default::default())?;
    let d = decompose_image(&input, &display, &Options::default())?;
    println!(
        "{}x{} on {}: {} iterations, objective {:.3e}, RMS {:.3} nepers over the cone",
        w, h, display.name, d.solver.iterations, d.solver.objective, d.metrics.rms_log_error
    );

    let (cw, ch) = (3 * PW + 2 * GAP, 2 * PH + GAP);
    let mut canvas = image::RgbImage::from_pixel(cw as u32, ch as u32, image::Rgb([255; 3]));
    // Display-referred: luminance over the display's peak, clipped to its
    // black level, as the stack shows it.
    let (peak, black) = (display.peak_cd_m2(), display.black_cd_m2());
    let shown = move |v: f64| srgb8((v * d.scale).clamp(black, peak) / peak);
    // The input over its whole range, log-mapped from its 0.1th to its
    // 99.9th luminance percentile.
    let mut y: Vec<f64> = input
        .rgb
        .chunks_exact(3)
        .map(|p| (0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]).max(1e-12) as f64)
        .collect();
    y.sort_by(f64::total_cmp);
    let (lo, hi) = (y[y.len() / 1000].ln(), y[y.len() - 1 - y.len() / 1000].ln());
    let logmap = move |v: f64| srgb8(((v.max(1e-12).ln() - lo) / (hi - lo)).powf(2.2));
    paste(&mut canvas, &input.rgb, 3, w, h, 0, 0, &logmap);
    paste(&mut canvas, &input.rgb, 3, w, h, PW + GAP, 0, &shown);
    let [r, g, b] = d.render_view(&display, (0.0, 0.0));
    let view: Vec<f32> = (0..w * h).flat_map(|p| [r[p], g[p], b[p]]).collect();
    paste(&mut canvas, &view, 3, w, h, 2 * (PW + GAP), 0, &shown);
    let trans = |v: f64| srgb8(v);
    paste(&mut canvas, &d.front_rgb, 3, w, h, 0, PH + GAP, &trans);
    for (k, layer) in d.layers.iter().enumerate().skip(1) {
        paste(
            &mut canvas,
            layer,
            1,
            w,
            h,
            k * (PW + GAP),
            PH + GAP,
            &trans,
        );
    }
    canvas.save(&out)?;
    println!("wrote {out}");
    Ok(())
}
