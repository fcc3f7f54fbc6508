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
    let img = read_image(&root.join("samples").join(sample), &ReadOptions::default())
        .unwrap()
        .into_downsampled(downsample);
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
        let planar = |c: usize| rgb.iter().skip(c).step_by(3).copied().collect::<Vec<f32>>();
        write_exr(
            &dir.join(format!("{}.{:04}.exr", kind.name(), t + 1)),
            width,
            height,
            vec![("R", planar(0)), ("G", planar(1)), ("B", planar(2))],
            ExrPrecision::Half,
            ExrCompression::Piz,
            None,
        )
        .unwrap();
    }
    dir.join(format!("{}.%04d.exr", kind.name()))
}
