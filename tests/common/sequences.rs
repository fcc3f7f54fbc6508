//! Small test sequences generated from the bundled samples: a pan, a
//! moving highlight over a still frame, and a fade to black. Used by the
//! sequence tests and by `examples/make_sequences.rs` (which writes them
//! for a user to try).
#![allow(dead_code)]

use l3d_hdr::io::write::{write_exr, ExrCompression, ExrPrecision};
use l3d_hdr::io::{read_image, ReadOptions};
use std::path::{Path, PathBuf};

/// The kinds of generated sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The frame window moves one pixel to the right per frame.
    Pan,
    /// A still frame with a small highlight (20x the frame's peak) moving
    /// along a diagonal, half a pixel per frame across and a third down.
    Highlight,
    /// A still frame fading to a tenth of its luminance, linearly.
    Fade,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Pan => "pan",
            Kind::Highlight => "highlight",
            Kind::Fade => "fade",
        }
    }
}

/// Frame size of the generated sequences (at the default 8x downsampling
/// of the 1024x512 samples; `640 / d x 384 / d` at `d`).
pub const WIDTH: usize = 80;
pub const HEIGHT: usize = 48;

/// Write `frames` frames of `kind`, made from the bundled `sample` (a file
/// in `samples/`) downsampled 8x, as `dir/{kind}.%04d.exr` from frame 1
/// (half floats, PIZ). Returns the pattern.
pub fn write(root: &Path, sample: &str, kind: Kind, frames: usize, dir: &Path) -> PathBuf {
    write_at(root, sample, kind, frames, dir, 8)
}

/// [`write`] with the sample downsampled `downsample` times (2, 4 or 8),
/// in frames of `640 / downsample x 384 / downsample`.
pub fn write_at(
    root: &Path,
    sample: &str,
    kind: Kind,
    frames: usize,
    dir: &Path,
    downsample: usize,
) -> PathBuf {
    let (width, height) = (640 / downsample, 384 / downsample);
    std::fs::create_dir_all(dir).unwrap();
    let img = sample_image(root, sample, downsample);
    let (sw, sh) = (img.width, img.height);
    assert!(
        sw >= width + frames.min(sw - width) && sh >= height,
        "sample too small"
    );
    let y0 = (sh - height) / 2;
    let crop = |x0: usize| -> Vec<f32> {
        let mut out = Vec::with_capacity(3 * width * height);
        for j in 0..height {
            let row = &img.rgb[3 * ((y0 + j) * sw + x0)..][..3 * width];
            out.extend(row.iter().map(|v| v.max(0.0)));
        }
        out
    };
    let still = crop((sw - width) / 2);
    let peak = still.iter().copied().fold(0.0f32, f32::max);
    for t in 0..frames {
        let mut rgb = match kind {
            Kind::Pan => crop(t.min(sw - width)),
            Kind::Highlight | Kind::Fade => still.clone(),
        };
        match kind {
            Kind::Pan => {}
            Kind::Highlight => {
                let (cx, cy) = (10.0 + 0.5 * t as f32, 8.0 + t as f32 / 3.0);
                for j in 0..height {
                    for i in 0..width {
                        let d2 = (i as f32 - cx).powi(2) + (j as f32 - cy).powi(2);
                        let g = 20.0 * peak * (-d2 / (2.0 * 1.5 * 1.5)).exp();
                        for c in 0..3 {
                            rgb[3 * (j * width + i) + c] += g;
                        }
                    }
                }
            }
            Kind::Fade => {
                let f = 1.0 - 0.9 * t as f32 / (frames.max(2) - 1) as f32;
                rgb.iter_mut().for_each(|v| *v *= f);
            }
        }
        save(dir, kind.name(), t, width, height, &rgb);
    }
    dir.join(format!("{}.%04d.exr", kind.name()))
}

/// Frame `t` (numbered from 1) of the sequence `name` in `dir`: half
/// floats, PIZ.
fn save(dir: &Path, name: &str, t: usize, width: usize, height: usize, rgb: &[f32]) {
    let planar = |c: usize| rgb.iter().skip(c).step_by(3).copied().collect::<Vec<f32>>();
    write_exr(
        &dir.join(format!("{name}.{:04}.exr", t + 1)),
        width,
        height,
        vec![("R", planar(0)), ("G", planar(1)), ("B", planar(2))],
        ExrPrecision::Half,
        ExrCompression::Piz,
        None,
    )
    .unwrap();
}

/// The `width x height` window of `img` from `(x0, y0)`, RGB, negatives
/// set to 0.
fn crop(
    img: &l3d_hdr::io::InputImage,
    (x0, y0): (usize, usize),
    (width, height): (usize, usize),
) -> Vec<f32> {
    let mut out = Vec::with_capacity(3 * width * height);
    for j in 0..height {
        let row = &img.rgb[3 * ((y0 + j) * img.width + x0)..][..3 * width];
        out.extend(row.iter().map(|v| v.max(0.0)));
    }
    out
}

/// The bundled `sample` downsampled `downsample` times.
fn sample_image(root: &Path, sample: &str, downsample: usize) -> l3d_hdr::io::InputImage {
    read_image(&root.join("samples").join(sample), &ReadOptions::default())
        .unwrap()
        .into_downsampled(downsample)
}

/// A pan of `speed_px` pixels a frame to the right across the bundled
/// `sample` downsampled `downsample` times, in frames of `width x height`
/// from the sample's left edge: `dir/pan-{speed_px}px.%04d.exr`.
pub fn write_pan(
    root: &Path,
    sample: &str,
    speed_px: usize,
    frames: usize,
    (width, height): (usize, usize),
    dir: &Path,
    downsample: usize,
) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let img = sample_image(root, sample, downsample);
    let (sw, sh) = (img.width, img.height);
    assert!(
        width + speed_px * (frames - 1) <= sw && height <= sh,
        "sample too small"
    );
    let y0 = (sh - height) / 2;
    let name = format!("pan-{speed_px}px");
    for t in 0..frames {
        let rgb = crop(&img, (t * speed_px, y0), (width, height));
        save(dir, &name, t, width, height, &rgb);
    }
    dir.join(format!("{name}.%04d.exr"))
}

/// A bright blob (a Gaussian of `sigma_px`, 20x the frame's peak, within
/// half floats' range) moving `speed_px` pixels a frame to the right
/// across the middle of a still crop of the bundled `sample`:
/// `dir/blob.%04d.exr`.
#[allow(clippy::too_many_arguments)]
pub fn write_blob(
    root: &Path,
    sample: &str,
    speed_px: f32,
    sigma_px: f32,
    frames: usize,
    (width, height): (usize, usize),
    dir: &Path,
    downsample: usize,
) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let img = sample_image(root, sample, downsample);
    let (sw, sh) = (img.width, img.height);
    assert!(width <= sw && height <= sh, "sample too small");
    let still = crop(&img, ((sw - width) / 2, (sh - height) / 2), (width, height));
    let peak = still.iter().copied().fold(0.0f32, f32::max);
    for t in 0..frames {
        let mut rgb = still.clone();
        let (cx, cy) = (2.0 * sigma_px + speed_px * t as f32, height as f32 / 2.0);
        for j in 0..height {
            for i in 0..width {
                let d2 = (i as f32 - cx).powi(2) + (j as f32 - cy).powi(2);
                let g = 20.0 * peak * (-d2 / (2.0 * sigma_px * sigma_px)).exp();
                for c in 0..3 {
                    rgb[3 * (j * width + i) + c] += g;
                }
            }
        }
        rgb.iter_mut().for_each(|v| *v = v.min(65000.0));
        save(dir, "blob", t, width, height, &rgb);
    }
    dir.join("blob.%04d.exr")
}
