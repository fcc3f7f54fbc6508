//! Motion between consecutive frames of a sequence (docs/model.md,
//! "Sequences"), and the warp that carries the previous frame's planes
//! and LED levels along it.
//!
//! The estimate runs on the frames' targets (log luminance, so a fade is
//! an offset, which every cost below removes):
//! 1. a global translation by phase correlation on a frame downsampled to
//!    at most [`CORRELATION_SIDE_PX`] a side, refined to a fraction of a
//!    pixel by Lucas-Kanade (translation and offset);
//! 2. with [`MotionModel::Flow`], a coarse dense flow: each block of
//!    [`Flow::block_px`] searched around the global translation (and
//!    around rest) on a downsampled level, refined by Lucas-Kanade at full
//!    size, and kept only where it fits the block clearly better than the
//!    global translation does.
//!
//! The flow between block centres is bilinear, so a pan is one exact
//! vector and a moving object drags a smooth neighbourhood with it.

use crate::backlight::LedSite;
use rayon::prelude::*;
use rustfft::{num_complex::Complex, FftPlanner};
use serde::{Deserialize, Serialize};

/// How a sequence frame follows the motion from the previous frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionModel {
    /// No compensation: the previous frame's planes where they were.
    None,
    /// One translation for the whole frame.
    Translation,
    /// A translation refined per block (a coarse dense flow).
    #[default]
    Flow,
}

impl MotionModel {
    pub fn name(self) -> &'static str {
        match self {
            MotionModel::None => "none",
            MotionModel::Translation => "translation",
            MotionModel::Flow => "flow",
        }
    }
}

/// Phase correlation runs on the frame box-downsampled to at most this
/// many pixels on its long side.
pub const CORRELATION_SIDE_PX: usize = 256;

/// The global Lucas-Kanade refinement samples the full-size frame on a
/// grid of at most this many points along its long side.
const REFINE_SIDE_PX: usize = 512;

/// How far (px, full size) a block's own motion may differ from the
/// global translation.
pub const BLOCK_SEARCH_PX: usize = 24;

/// A block keeps its own vector only when its cost is below this fraction
/// of the global translation's cost on it.
const BLOCK_GAIN: f64 = 0.6;

/// A motion field between two frames: `current(x) ~ previous(x - u(x))`,
/// pixels, with `u` bilinear between the centres of square blocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Flow {
    pub width: usize,
    pub height: usize,
    /// The global translation, px (x right, y down).
    pub global_px: [f64; 2],
    /// Side of a block, px.
    pub block_px: usize,
    pub blocks_x: usize,
    pub blocks_y: usize,
    /// One vector per block, row by row, px.
    pub blocks: Vec<[f64; 2]>,
    /// One vector per pixel, where the blocks were refined: each pixel's
    /// best fit among the vectors of the blocks around it (so a moving
    /// object's edge is sharp, and a still background is carried exactly).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixels: Option<Vec<[f32; 2]>>,
}

impl Flow {
    /// The same translation `u_px` everywhere.
    pub fn translation(width: usize, height: usize, u_px: [f64; 2]) -> Self {
        Self {
            width,
            height,
            global_px: u_px,
            block_px: width.max(height).max(1),
            blocks_x: 1,
            blocks_y: 1,
            blocks: vec![u_px],
            pixels: None,
        }
    }

    /// No motion.
    pub fn zero(width: usize, height: usize) -> Self {
        Self::translation(width, height, [0.0, 0.0])
    }

    /// Whether every vector is exactly zero (a warp is then a copy).
    pub fn is_zero(&self) -> bool {
        self.blocks.iter().all(|u| u[0] == 0.0 && u[1] == 0.0)
            && self
                .pixels
                .as_ref()
                .is_none_or(|p| p.iter().all(|u| u[0] == 0.0 && u[1] == 0.0))
    }

    /// The fraction of blocks whose vector differs from the global one.
    pub fn local_fraction(&self) -> f64 {
        let n = self.blocks.iter().filter(|u| **u != self.global_px).count();
        n as f64 / self.blocks.len().max(1) as f64
    }

    /// `u` at `(x, y)` (pixel-centre coordinates): the nearest pixel's
    /// vector where there are per-pixel vectors, else bilinear between
    /// the block centres.
    pub fn at(&self, x: f64, y: f64) -> [f64; 2] {
        if let Some(p) = &self.pixels {
            let i = (x.round().max(0.0) as usize).min(self.width - 1);
            let j = (y.round().max(0.0) as usize).min(self.height - 1);
            let u = p[j * self.width + i];
            return [u[0] as f64, u[1] as f64];
        }
        self.block_at(x, y)
    }

    /// `u` bilinear between the block centres.
    fn block_at(&self, x: f64, y: f64) -> [f64; 2] {
        if self.blocks.len() == 1 {
            return self.blocks[0];
        }
        let b = self.block_px as f64;
        let coord = |v: f64, n: usize| -> (usize, usize, f64) {
            let f = ((v + 0.5) / b - 0.5).clamp(0.0, (n - 1) as f64);
            let i0 = f.floor() as usize;
            let i1 = (i0 + 1).min(n - 1);
            (i0, i1, f - i0 as f64)
        };
        let (x0, x1, tx) = coord(x, self.blocks_x);
        let (y0, y1, ty) = coord(y, self.blocks_y);
        let v = |i: usize, j: usize| self.blocks[j * self.blocks_x + i];
        let mut out = [0.0; 2];
        for (c, o) in out.iter_mut().enumerate() {
            let top = v(x0, y0)[c] * (1.0 - tx) + v(x1, y0)[c] * tx;
            let bottom = v(x0, y1)[c] * (1.0 - tx) + v(x1, y1)[c] * tx;
            *o = top * (1.0 - ty) + bottom * ty;
        }
        out
    }

    /// `plane` (the previous frame's, row by row) carried along the flow:
    /// `out(x) = plane(x - u(x))`, bilinear, with positions outside the
    /// frame clamped to its edge.
    pub fn warp(&self, plane: &[f64]) -> Vec<f64> {
        let (w, h) = (self.width, self.height);
        assert_eq!(plane.len(), w * h, "plane size");
        if self.is_zero() {
            return plane.to_vec();
        }
        let mut out = vec![0.0; w * h];
        let u = self.blocks[0];
        if self.blocks.len() == 1 && self.pixels.is_none() {
            // One translation: the same weights at every pixel.
            let (fx, fy) = (u[0].floor(), u[1].floor());
            let (tx, ty) = (u[0] - fx, u[1] - fy);
            let (dx, dy) = (fx as i64, fy as i64);
            let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
            out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
                // x - u = (i - dx - 1) + (1 - tx): between i - dx - 1 and i - dx.
                let (ya, yb) = (clamp(j as i64 - dy - 1, h), clamp(j as i64 - dy, h));
                let (ra, rb) = (&plane[ya * w..][..w], &plane[yb * w..][..w]);
                for (i, o) in row.iter_mut().enumerate() {
                    let (xa, xb) = (clamp(i as i64 - dx - 1, w), clamp(i as i64 - dx, w));
                    let top = ra[xa] * tx + ra[xb] * (1.0 - tx);
                    let bottom = rb[xa] * tx + rb[xb] * (1.0 - tx);
                    *o = top * ty + bottom * (1.0 - ty);
                }
            });
            return out;
        }
        out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            for (i, o) in row.iter_mut().enumerate() {
                let u = self.at(i as f64, j as f64);
                *o = bilinear(plane, w, h, i as f64 - u[0], j as f64 - u[1]);
            }
        });
        out
    }

    /// Whether each pixel's source `x - u(x)` lies inside the frame: where
    /// it does not, the previous frame did not show what the pixel shows.
    pub fn inside(&self) -> Vec<bool> {
        let (w, h) = (self.width, self.height);
        let mut out = vec![false; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            for (i, o) in row.iter_mut().enumerate() {
                let u = self.at(i as f64, j as f64);
                let (x, y) = (i as f64 - u[0], j as f64 - u[1]);
                *o = x >= -0.5 && y >= -0.5 && x <= w as f64 - 0.5 && y <= h as f64 - 0.5;
            }
        });
        out
    }

    /// The pixels that carrying the previous frame along the flow does not
    /// account for, and their neighbourhood within `reach_px`: those whose
    /// source lies outside the frame (what a pan brings in), and those now
    /// within `reach_px` of the frame's edge whose source was not (where
    /// the edge, whose views see clamped samples, arrived).
    pub fn fresh(&self, reach_px: usize) -> Vec<bool> {
        let (w, h) = (self.width, self.height);
        let r = reach_px as f64;
        let near_edge =
            |x: f64, y: f64| x < r || y < r || x > (w - 1) as f64 - r || y > (h - 1) as f64 - r;
        let inside = self.inside();
        let mut mark = vec![false; w * h];
        mark.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            for (i, m) in row.iter_mut().enumerate() {
                let u = self.at(i as f64, j as f64);
                let (x, y) = (i as f64, j as f64);
                *m = !inside[j * w + i] || (near_edge(x, y) && !near_edge(x - u[0], y - u[1]));
            }
        });
        dilate(&mark, w, h, reach_px)
    }

    /// The previous frame's LED levels carried along the flow: the level
    /// of the LED at `s` becomes the previous levels' interpolation (tent
    /// weights over the LED lattice, in `ln u`) at `s - u(s)`. `sites` are
    /// the LEDs' positions ([`crate::backlight::Led::positions_mm`]) on a
    /// frame of pixel pitch `pitch_mm`.
    pub fn warp_levels(&self, sites: &[LedSite], pitch_mm: f64, levels: &[f64]) -> Vec<f64> {
        assert_eq!(sites.len(), levels.len(), "one level per LED");
        if self.is_zero() || sites.len() < 2 {
            return levels.to_vec();
        }
        let lattice = Lattice::of(sites);
        sites
            .iter()
            .map(|s| {
                let u = self.at(s.x_mm / pitch_mm - 0.5, s.y_mm / pitch_mm - 0.5);
                let (x, y) = (s.x_mm - u[0] * pitch_mm, s.y_mm - u[1] * pitch_mm);
                lattice.interpolate_ln(sites, levels, x, y).exp()
            })
            .collect()
    }
}

/// `mask` dilated by a square of side `2 radius_px + 1` (Chebyshev
/// distance), separably: along x by prefix counts, then along y.
pub fn dilate(mask: &[bool], width: usize, height: usize, radius_px: usize) -> Vec<bool> {
    assert_eq!(mask.len(), width * height);
    let r = radius_px;
    let along_x: Vec<bool> = mask
        .par_chunks(width)
        .flat_map_iter(|row| {
            let mut prefix = vec![0usize; width + 1];
            for (i, &c) in row.iter().enumerate() {
                prefix[i + 1] = prefix[i] + c as usize;
            }
            (0..width).map(move |i| {
                let (a, b) = (i.saturating_sub(r), (i + r + 1).min(width));
                prefix[b] > prefix[a]
            })
        })
        .collect();
    (0..height)
        .into_par_iter()
        .flat_map_iter(|j| {
            let (a, b) = (j.saturating_sub(r), (j + r + 1).min(height));
            let d = &along_x;
            (0..width).map(move |i| (a..b).any(|q| d[q * width + i]))
        })
        .collect()
}

/// The 8-connected parts of `mask` (`width` wide) at the resolution of
/// cells of `cell_px`: one mask per part, each holding that part's pixels
/// of `mask`, in the order of their first cell.
pub fn parts(mask: &[bool], width: usize, cell_px: usize) -> Vec<Vec<bool>> {
    let height = mask.len() / width.max(1);
    let c = cell_px.max(1);
    let (cw, ch) = (width.div_ceil(c), height.div_ceil(c));
    let mut cell = vec![false; cw * ch];
    for (p, _) in mask.iter().enumerate().filter(|(_, &m)| m) {
        cell[(p / width / c) * cw + (p % width) / c] = true;
    }
    let mut label = vec![usize::MAX; cw * ch];
    let mut count = 0;
    for start in 0..cw * ch {
        if !cell[start] || label[start] != usize::MAX {
            continue;
        }
        let mut stack = vec![start];
        label[start] = count;
        while let Some(k) = stack.pop() {
            let (i, j) = ((k % cw) as i64, (k / cw) as i64);
            for (di, dj) in (-1..=1).flat_map(|a| (-1..=1).map(move |b| (a, b))) {
                let (ni, nj) = (i + di, j + dj);
                if ni < 0 || nj < 0 || ni >= cw as i64 || nj >= ch as i64 {
                    continue;
                }
                let n = nj as usize * cw + ni as usize;
                if cell[n] && label[n] == usize::MAX {
                    label[n] = count;
                    stack.push(n);
                }
            }
        }
        count += 1;
    }
    (0..count)
        .map(|l| {
            mask.iter()
                .enumerate()
                .map(|(p, &m)| m && label[(p / width / c) * cw + (p % width) / c] == l)
                .collect()
        })
        .collect()
}

/// Rows of LED sites, for interpolating over them.
struct Lattice {
    /// Per row: its y (mm) and the indices of its sites, left to right.
    rows: Vec<(f64, Vec<usize>)>,
    pitch_mm: f64,
    row_spacing_mm: f64,
}

impl Lattice {
    fn of(sites: &[LedSite]) -> Self {
        let mut rows: Vec<(f64, Vec<usize>)> = Vec::new();
        for (i, s) in sites.iter().enumerate() {
            match rows.last_mut() {
                Some((_, r)) if sites[r[0]].row == s.row => r.push(i),
                _ => rows.push((s.y_mm, vec![i])),
            }
        }
        let pitch_mm = rows
            .iter()
            .find(|(_, r)| r.len() > 1)
            .map_or(f64::INFINITY, |(_, r)| sites[r[1]].x_mm - sites[r[0]].x_mm);
        let row_spacing_mm = if rows.len() > 1 {
            rows[1].0 - rows[0].0
        } else {
            f64::INFINITY
        };
        Self {
            rows,
            pitch_mm,
            row_spacing_mm,
        }
    }

    /// The tent-weighted mean of `ln levels` around `(x, y)` mm; the
    /// nearest site's where no site lies within a lattice step.
    fn interpolate_ln(&self, sites: &[LedSite], levels: &[f64], x: f64, y: f64) -> f64 {
        let (mut sum, mut weight) = (0.0, 0.0);
        let (mut nearest, mut best) = (0, f64::INFINITY);
        for (ry, row) in &self.rows {
            let wy = 1.0 - (y - ry).abs() / self.row_spacing_mm;
            for &i in row {
                let s = &sites[i];
                let d2 = (s.x_mm - x).powi(2) + (s.y_mm - y).powi(2);
                if d2 < best {
                    (nearest, best) = (i, d2);
                }
                let wx = 1.0 - (s.x_mm - x).abs() / self.pitch_mm;
                if wy > 0.0 && wx > 0.0 {
                    sum += wx * wy * levels[i].ln();
                    weight += wx * wy;
                }
            }
        }
        if weight > 1e-9 {
            sum / weight
        } else {
            levels[nearest].ln()
        }
    }
}

/// `plane` at `(x, y)` (pixel-centre coordinates), bilinear, clamped.
fn bilinear(plane: &[f64], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (tx, ty) = (x - x0 as f64, y - y0 as f64);
    let top = plane[y0 * w + x0] * (1.0 - tx) + plane[y0 * w + x1] * tx;
    let bottom = plane[y1 * w + x0] * (1.0 - tx) + plane[y1 * w + x1] * tx;
    top * (1.0 - ty) + bottom * ty
}

/// An image on its own grid.
#[derive(Clone)]
struct Image {
    w: usize,
    h: usize,
    v: Vec<f64>,
}

impl Image {
    /// Box-average `f x f` blocks (the last ones partial).
    fn downsample(&self, f: usize) -> Image {
        if f <= 1 {
            return self.clone();
        }
        let (w, h) = (self.w.div_ceil(f), self.h.div_ceil(f));
        let mut v = vec![0.0; w * h];
        v.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            for (i, o) in row.iter_mut().enumerate() {
                let (mut s, mut n) = (0.0, 0.0);
                for y in j * f..((j + 1) * f).min(self.h) {
                    for x in i * f..((i + 1) * f).min(self.w) {
                        s += self.v[y * self.w + x];
                        n += 1.0;
                    }
                }
                *o = s / n;
            }
        });
        Image { w, h, v }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        bilinear(&self.v, self.w, self.h, x, y)
    }
}

/// The motion from `previous` to `current` (targets, `width x height`,
/// row by row) under `model`.
pub fn estimate(
    previous: &[f64],
    current: &[f64],
    width: usize,
    height: usize,
    model: MotionModel,
) -> Flow {
    assert_eq!(previous.len(), width * height);
    assert_eq!(current.len(), width * height);
    if model == MotionModel::None || width < 8 || height < 8 {
        return Flow::zero(width, height);
    }
    let prev = Image {
        w: width,
        h: height,
        v: previous.to_vec(),
    };
    let cur = Image {
        w: width,
        h: height,
        v: current.to_vec(),
    };
    let global = global_translation(&prev, &cur);
    let mut flow = Flow::translation(width, height, global);
    if model == MotionModel::Flow {
        refine_blocks(&prev, &cur, &mut flow);
    }
    flow
}

/// The global translation: phase correlation, then Lucas-Kanade, kept
/// only where it fits better than rest.
fn global_translation(prev: &Image, cur: &Image) -> [f64; 2] {
    let f = prev.w.max(prev.h).div_ceil(CORRELATION_SIDE_PX).max(1);
    let coarse = phase_correlation(&prev.downsample(f), &cur.downsample(f));
    let u0 = [coarse[0] * f as f64, coarse[1] * f as f64];
    // Full-size samples on a sparse grid: the precision of the full size
    // at the cost of at most REFINE_SIDE_PX a side.
    let r = prev.w.max(prev.h).div_ceil(REFINE_SIDE_PX).max(1);
    let window = (0, 0, prev.w, prev.h);
    let refined = lucas_kanade(prev, cur, window, u0, 8, r);
    // Keep the best of rest, the correlation peak, its refinement and the
    // whole pixel nearest that (a whole-pixel pan is then exact).
    let cost = |u: [f64; 2]| zssd(prev, cur, window, u, r);
    let mut best = ([0.0, 0.0], cost([0.0, 0.0]));
    for u in [u0, refined, [refined[0].round(), refined[1].round()]] {
        let k = cost(u);
        if k < best.1 {
            best = (u, k);
        }
    }
    best.0
}

/// The shift `d` (px) of the peak of the normalised cross-power spectrum:
/// `cur(x) ~ prev(x - d)`, to a fraction of a pixel by a parabola through
/// the peak's neighbours.
fn phase_correlation(prev: &Image, cur: &Image) -> [f64; 2] {
    let (w, h) = (prev.w, prev.h);
    let (n, m) = (w.next_power_of_two(), h.next_power_of_two());
    let spectrum = |img: &Image| -> Vec<Complex<f64>> {
        let mean = img.v.iter().sum::<f64>() / img.v.len() as f64;
        let mut buf = vec![Complex::new(0.0, 0.0); n * m];
        for j in 0..h {
            let wy = hann(j, h);
            for i in 0..w {
                buf[j * n + i] = Complex::new((img.v[j * w + i] - mean) * wy * hann(i, w), 0.0);
            }
        }
        fft2(&mut buf, n, m, false);
        buf
    };
    let (a, b) = (spectrum(prev), spectrum(cur));
    let mut r: Vec<Complex<f64>> = a
        .iter()
        .zip(&b)
        .map(|(a, b)| {
            let c = b * a.conj();
            let norm = c.norm();
            if norm > 1e-12 {
                c / norm
            } else {
                Complex::new(0.0, 0.0)
            }
        })
        .collect();
    fft2(&mut r, n, m, true);
    let (mut peak, mut at) = (f64::NEG_INFINITY, 0);
    for (k, v) in r.iter().enumerate() {
        if v.re > peak {
            (peak, at) = (v.re, k);
        }
    }
    let (pi, pj) = (at % n, at / n);
    let val = |i: usize, j: usize| r[(j % m) * n + (i % n)].re;
    let parabola = |l: f64, c: f64, r: f64| {
        let d = l - 2.0 * c + r;
        if d < 0.0 {
            (0.5 * (l - r) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = parabola(val(pi + n - 1, pj), val(pi, pj), val(pi + 1, pj));
    let dy = parabola(val(pi, pj + m - 1), val(pi, pj), val(pi, pj + 1));
    let wrap = |p: usize, len: usize| {
        if p > len / 2 {
            p as f64 - len as f64
        } else {
            p as f64
        }
    };
    [wrap(pi, n) + dx, wrap(pj, m) + dy]
}

fn hann(i: usize, n: usize) -> f64 {
    if n < 2 {
        return 1.0;
    }
    0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos()
}

/// The 2-D FFT of `buf` (`n` columns, `m` rows), in place; `inverse`
/// unnormalised.
fn fft2(buf: &mut [Complex<f64>], n: usize, m: usize, inverse: bool) {
    let mut planner = FftPlanner::new();
    let (row, col) = if inverse {
        (planner.plan_fft_inverse(n), planner.plan_fft_inverse(m))
    } else {
        (planner.plan_fft_forward(n), planner.plan_fft_forward(m))
    };
    buf.par_chunks_mut(n).for_each(|r| row.process(r));
    let mut t = vec![Complex::new(0.0, 0.0); n * m];
    for j in 0..m {
        for i in 0..n {
            t[i * m + j] = buf[j * n + i];
        }
    }
    t.par_chunks_mut(m).for_each(|c| col.process(c));
    for j in 0..m {
        for i in 0..n {
            buf[j * n + i] = t[i * m + j];
        }
    }
}

/// A window of an image: `(x0, y0, x1, y1)`, exclusive ends.
type Window = (usize, usize, usize, usize);

/// The mean squared residual, its mean removed, of `cur - prev(x - u)`
/// over the pixels of `win` whose source lies inside `prev` (infinite
/// when they are fewer than half the window).
fn zssd(prev: &Image, cur: &Image, win: Window, u: [f64; 2], stride: usize) -> f64 {
    let (x0, y0, x1, y1) = win;
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
    if u[0].fract() == 0.0 && u[1].fract() == 0.0 {
        // A whole-pixel shift: the samples themselves.
        let (dx, dy) = (u[0] as i64, u[1] as i64);
        for y in (y0..y1).step_by(stride) {
            let sy = y as i64 - dy;
            if sy < 0 || sy >= prev.h as i64 {
                continue;
            }
            for x in (x0..x1).step_by(stride) {
                let sx = x as i64 - dx;
                if sx < 0 || sx >= prev.w as i64 {
                    continue;
                }
                let e = cur.v[y * cur.w + x] - prev.v[sy as usize * prev.w + sx as usize];
                s += e;
                s2 += e * e;
                n += 1.0;
            }
        }
        if n < 0.5 * ((x1 - x0).div_ceil(stride) * (y1 - y0).div_ceil(stride)) as f64 {
            return f64::INFINITY;
        }
        return (s2 - s * s / n) / n;
    }
    for y in (y0..y1).step_by(stride) {
        for x in (x0..x1).step_by(stride) {
            let (sx, sy) = (x as f64 - u[0], y as f64 - u[1]);
            if sx < 0.0 || sy < 0.0 || sx > (prev.w - 1) as f64 || sy > (prev.h - 1) as f64 {
                continue;
            }
            let e = cur.v[y * cur.w + x] - prev.at(sx, sy);
            s += e;
            s2 += e * e;
            n += 1.0;
        }
    }
    // A shift that leaves less than half the window overlapping fits
    // too few pixels to say anything.
    if n < 0.5 * ((x1 - x0).div_ceil(stride) * (y1 - y0).div_ceil(stride)) as f64 {
        return f64::INFINITY;
    }
    (s2 - s * s / n) / n
}

/// Lucas-Kanade for a translation and an offset over `win`, from `u`:
/// `cur(x) ~ prev(x - u) + c`, Gauss-Newton with the current image's
/// gradient (fixed, so each step samples `prev` once a pixel), `iterations`
/// steps at most. Rows are summed in parallel for large windows, in row
/// order, so the result does not depend on the threads.
fn lucas_kanade(
    prev: &Image,
    cur: &Image,
    win: Window,
    u: [f64; 2],
    iterations: usize,
    stride: usize,
) -> [f64; 2] {
    let (x0, y0, x1, y1) = win;
    let w = cur.w;
    let px = |x: usize, y: usize| cur.v[y * w + x];
    let gradient = |x: usize, y: usize| -> [f64; 2] {
        let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let (yu, yd) = (y.saturating_sub(1), (y + 1).min(cur.h - 1));
        [
            (px(xr, y) - px(xl, y)) / (xr - xl).max(1) as f64,
            (px(x, yd) - px(x, yu)) / (yd - yu).max(1) as f64,
        ]
    };
    // One row's sums: the normal matrix of [-gx -gy 1] and its right side.
    let row_sums = |y: usize, u: [f64; 2]| -> [f64; 9] {
        let mut s = [0.0f64; 9];
        for x in (x0..x1).step_by(stride) {
            let (sx, sy) = (x as f64 - u[0], y as f64 - u[1]);
            if sx < 0.0 || sy < 0.0 || sx > (prev.w - 1) as f64 || sy > (prev.h - 1) as f64 {
                continue;
            }
            let g = gradient(x, y);
            // cur(x) ~ prev(x - u - du) + c ~ prev(x - u) - g . du + c
            let e = px(x, y) - prev.at(sx, sy);
            let (a, b) = (-g[0], -g[1]);
            s[0] += a * a;
            s[1] += a * b;
            s[2] += a;
            s[3] += b * b;
            s[4] += b;
            s[5] += 1.0;
            s[6] += a * e;
            s[7] += b * e;
            s[8] += e;
        }
        s
    };
    let large = (x1 - x0) * (y1 - y0) / (stride * stride) > 1 << 16;
    let mut u = u;
    for _ in 0..iterations {
        let rows: Vec<[f64; 9]> = if large {
            (y0..y1)
                .into_par_iter()
                .step_by(stride)
                .map(|y| row_sums(y, u))
                .collect()
        } else {
            (y0..y1).step_by(stride).map(|y| row_sums(y, u)).collect()
        };
        let mut s = [0.0f64; 9];
        for r in &rows {
            for (t, v) in s.iter_mut().zip(r) {
                *t += v;
            }
        }
        let m = nalgebra::Matrix3::new(s[0], s[1], s[2], s[1], s[3], s[4], s[2], s[4], s[5]);
        let rhs = nalgebra::Vector3::new(s[6], s[7], s[8]);
        // A flat window has no translation to find.
        if s[0] * s[3] - s[1] * s[1] < 1e-12 {
            break;
        }
        let Some(step) = m.lu().solve(&rhs) else {
            break;
        };
        if !step.iter().all(|v| v.is_finite()) {
            break;
        }
        let du = [step[0].clamp(-2.0, 2.0), step[1].clamp(-2.0, 2.0)];
        u = [u[0] + du[0], u[1] + du[1]];
        if du[0].abs() + du[1].abs() < 1e-3 {
            break;
        }
    }
    u
}

/// Each block's own vector, where it fits clearly better than the global
/// translation: an integer search around the global translation and
/// around rest on a level downsampled to blocks of 8 px, then
/// Lucas-Kanade at full size.
fn refine_blocks(prev: &Image, cur: &Image, flow: &mut Flow) {
    let (w, h) = (prev.w, prev.h);
    let block = (w.min(h) / 12).clamp(8, 32);
    let (bx, by) = (w.div_ceil(block), h.div_ceil(block));
    if bx * by < 4 {
        return;
    }
    let level = (block / 8).max(1);
    let (p, c) = (prev.downsample(level), cur.downsample(level));
    let lb = block / level;
    let reach = BLOCK_SEARCH_PX.div_ceil(level) as i64;
    let global = flow.global_px;
    let blocks: Vec<[f64; 2]> = (0..bx * by)
        .into_par_iter()
        .map(|k| {
            let (i, j) = (k % bx, k / bx);
            // The block with half a block around it.
            let m = block / 2;
            let full = (
                (i * block).saturating_sub(m),
                (j * block).saturating_sub(m),
                ((i + 1) * block + m).min(w),
                ((j + 1) * block + m).min(h),
            );
            let lm = lb / 2;
            let lwin = (
                (i * lb).saturating_sub(lm),
                (j * lb).saturating_sub(lm),
                ((i + 1) * lb + lm).min(p.w),
                ((j + 1) * lb + lm).min(p.h),
            );
            let base_cost = zssd(prev, cur, full, global, 1);
            // A block the global translation fits exactly keeps it.
            if base_cost.is_nan() || base_cost <= 1e-10 {
                return global;
            }
            // Integer candidates on the level, around the global vector
            // and around rest.
            let (mut best, mut best_cost) = ([0.0, 0.0], f64::INFINITY);
            let centres = [
                [
                    (global[0] / level as f64).round(),
                    (global[1] / level as f64).round(),
                ],
                [0.0, 0.0],
            ];
            let distinct = if centres[0] == centres[1] { 1 } else { 2 };
            for centre in &centres[..distinct] {
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let u = [centre[0] + dx as f64, centre[1] + dy as f64];
                        let k = zssd(&p, &c, lwin, u, 1);
                        if k < best_cost {
                            (best, best_cost) = (u, k);
                        }
                    }
                }
            }
            let start = [best[0] * level as f64, best[1] * level as f64];
            let refined = lucas_kanade(prev, cur, full, start, 5, 1);
            let cost = zssd(prev, cur, full, refined, 1);
            if cost < BLOCK_GAIN * base_cost {
                refined
            } else {
                global
            }
        })
        .collect();
    // A 3x3 median of each component: a lone block that matched
    // something else follows its neighbours.
    let median = |i: usize, j: usize, c: usize| -> f64 {
        let mut v: Vec<f64> = Vec::with_capacity(9);
        for q in j.saturating_sub(1)..(j + 2).min(by) {
            for p in i.saturating_sub(1)..(i + 2).min(bx) {
                v.push(blocks[q * bx + p][c]);
            }
        }
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    flow.blocks = (0..bx * by)
        .map(|k| {
            let (i, j) = (k % bx, k / bx);
            [median(i, j, 0), median(i, j, 1)]
        })
        .collect();
    flow.block_px = block;
    flow.blocks_x = bx;
    flow.blocks_y = by;
    // The global translation is what most blocks move by, where most
    // agree (a still background under a moving object is at rest, however
    // far the object pulls a least-squares fit over the whole frame).
    let mut xs: Vec<f64> = flow.blocks.iter().map(|u| u[0]).collect();
    let mut ys: Vec<f64> = flow.blocks.iter().map(|u| u[1]).collect();
    xs.sort_by(f64::total_cmp);
    ys.sort_by(f64::total_cmp);
    let median = [xs[xs.len() / 2], ys[ys.len() / 2]];
    let agree = flow
        .blocks
        .iter()
        .filter(|u| (u[0] - median[0]).abs() <= 0.25 && (u[1] - median[1]).abs() <= 0.25)
        .count();
    if 2 * agree > flow.blocks.len() {
        let old = flow.global_px;
        flow.global_px = median;
        flow.blocks
            .iter_mut()
            .filter(|u| **u == old)
            .for_each(|u| *u = median);
    }
    if flow.blocks.iter().all(|u| *u == flow.global_px) {
        // One translation after all.
        *flow = Flow::translation(w, h, flow.global_px);
        return;
    }
    flow.pixels = Some(pixel_vectors(prev, cur, flow));
}

/// Each pixel's vector: of the vectors of the four blocks whose centres
/// surround it and the global one, the one whose residual
/// `cur(x) - prev(x - u)`, squared and summed over the pixel's 5x5
/// neighbourhood, is least (the global one where they fit alike).
fn pixel_vectors(prev: &Image, cur: &Image, flow: &Flow) -> Vec<[f32; 2]> {
    let (w, h) = (prev.w, prev.h);
    let b = flow.block_px as f64;
    let candidates = |x: usize, y: usize| -> [[f64; 2]; 5] {
        let c = |v: f64, n: usize| -> (usize, usize) {
            let f = ((v + 0.5) / b - 0.5).clamp(0.0, (n - 1) as f64);
            let i0 = f.floor() as usize;
            (i0, (i0 + 1).min(n - 1))
        };
        let (x0, x1) = c(x as f64, flow.blocks_x);
        let (y0, y1) = c(y as f64, flow.blocks_y);
        let v = |i: usize, j: usize| flow.blocks[j * flow.blocks_x + i];
        [flow.global_px, v(x0, y0), v(x1, y0), v(x0, y1), v(x1, y1)]
    };
    // Squared residual per pixel for each candidate slot, then the 5x5
    // box sum of each by prefix sums.
    let r = 2usize;
    let residual: Vec<[f64; 5]> = (0..w * h)
        .into_par_iter()
        .map(|p| {
            let (x, y) = (p % w, p / w);
            let c = candidates(x, y);
            let mut out = [0.0; 5];
            for (o, u) in out.iter_mut().zip(c) {
                let e = cur.v[p] - prev.at(x as f64 - u[0], y as f64 - u[1]);
                *o = e * e;
            }
            out
        })
        .collect();
    let mut rows = vec![[0.0f64; 5]; w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for (i, o) in row.iter_mut().enumerate() {
            for x in i.saturating_sub(r)..(i + r + 1).min(w) {
                for k in 0..5 {
                    o[k] += residual[j * w + x][k];
                }
            }
        }
    });
    (0..w * h)
        .into_par_iter()
        .map(|p| {
            let (x, y) = (p % w, p / w);
            let mut score = [0.0f64; 5];
            for q in y.saturating_sub(r)..(y + r + 1).min(h) {
                for k in 0..5 {
                    score[k] += rows[q * w + x][k];
                }
            }
            let c = candidates(x, y);
            let best = (0..5).fold(0, |b, k| if score[k] < score[b] { k } else { b });
            [c[best][0] as f32, c[best][1] as f32]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth textured field with detail at several scales.
    fn scene(w: usize, h: usize, dx: f64, dy: f64) -> Vec<f64> {
        (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f64 + dx, (p / w) as f64 + dy);
                (x * 0.21).sin() + (y * 0.17).cos() + 0.5 * (x * 0.05 + y * 0.08).sin()
                    - 0.7 * (0.13 * x - 0.11 * y).cos()
            })
            .collect()
    }

    /// The global translation of a shifted scene, against brute force
    /// over integer shifts, and to a fraction of a pixel.
    #[test]
    fn translation_of_a_shifted_scene() {
        let (w, h) = (96, 64);
        for (sx, sy) in [
            (0.0, 0.0),
            (3.0, -2.0),
            (-7.0, 5.0),
            (2.4, 1.7),
            (-12.0, 0.0),
        ] {
            // cur(x) = prev(x - u): prev sampled at x + (-u).
            let prev = scene(w, h, 0.0, 0.0);
            let cur = scene(w, h, -sx, -sy);
            let flow = estimate(&prev, &cur, w, h, MotionModel::Translation);
            let u = flow.global_px;
            assert!(
                (u[0] - sx).abs() < 0.05 && (u[1] - sy).abs() < 0.05,
                "({sx}, {sy}): {u:?}"
            );
            // Slow reference: the integer shift of least squared error.
            let (p, c) = (
                Image {
                    w,
                    h,
                    v: prev.clone(),
                },
                Image {
                    w,
                    h,
                    v: cur.clone(),
                },
            );
            let mut best = ([0.0, 0.0], f64::INFINITY);
            for dy in -14..=14 {
                for dx in -14..=14 {
                    let u = [dx as f64, dy as f64];
                    let k = zssd(&p, &c, (0, 0, w, h), u, 1);
                    if k < best.1 {
                        best = (u, k);
                    }
                }
            }
            assert!(
                (best.0[0] - u[0]).abs() <= 0.5 && (best.0[1] - u[1]).abs() <= 0.5,
                "({sx}, {sy}): brute force {:?}, estimate {u:?}",
                best.0
            );
        }
    }

    /// A still frame gives no motion under every model.
    #[test]
    fn a_still_frame_does_not_move() {
        let (w, h) = (80, 48);
        let a = scene(w, h, 0.0, 0.0);
        for model in [
            MotionModel::None,
            MotionModel::Translation,
            MotionModel::Flow,
        ] {
            let f = estimate(&a, &a, w, h, model);
            assert!(f.is_zero(), "{model:?}: {:?}", f.blocks);
        }
    }

    /// A fade (an offset in log luminance) is not motion.
    #[test]
    fn a_fade_is_not_motion() {
        let (w, h) = (80, 48);
        let a = scene(w, h, 0.0, 0.0);
        let b: Vec<f64> = a.iter().map(|v| v + 0.3).collect();
        let f = estimate(&a, &b, w, h, MotionModel::Flow);
        assert!(
            f.blocks
                .iter()
                .all(|u| u[0].abs() < 0.05 && u[1].abs() < 0.05),
            "{:?}",
            f.blocks
        );
    }

    /// A blob moving over a still background: the global translation is
    /// rest, the blocks over the blob carry its motion, and the warp of the
    /// previous frame matches the current one far better than the previous
    /// frame itself does.
    #[test]
    fn a_moving_blob_is_followed() {
        let (w, h) = (192, 128);
        let background: Vec<f64> = scene(w, h, 0.0, 0.0).iter().map(|v| 0.25 * v).collect();
        let frame = |cx: f64, cy: f64| -> Vec<f64> {
            background
                .iter()
                .enumerate()
                .map(|(p, b)| {
                    let (x, y) = ((p % w) as f64, (p / w) as f64);
                    let d2 = (x - cx).powi(2) + (y - cy).powi(2);
                    b + 4.0 * (-d2 / (2.0 * 8.0 * 8.0)).exp()
                })
                .collect()
        };
        let (a, b) = (frame(70.0, 60.0), frame(90.0, 60.0));
        let flow = estimate(&a, &b, w, h, MotionModel::Flow);
        let u = flow.at(90.0, 60.0);
        assert!(
            (u[0] - 20.0).abs() < 3.0 && u[1].abs() < 3.0,
            "at the blob: {u:?}"
        );
        let far = flow.at(10.0, 10.0);
        assert!(
            far[0].abs() < 0.05 && far[1].abs() < 0.05,
            "away from it: {far:?}"
        );
        let err = |x: &[f64]| -> f64 { x.iter().zip(&b).map(|(p, q)| (p - q).powi(2)).sum() };
        let warped = flow.warp(&a);
        assert!(
            err(&warped) < 0.25 * err(&a),
            "{} against {}",
            err(&warped),
            err(&a)
        );
    }

    /// The warp of an integer translation is the shifted plane, exactly,
    /// away from the edges; `inside` marks where the source was in frame.
    #[test]
    fn warp_of_an_integer_translation() {
        let (w, h) = (20, 10);
        let plane: Vec<f64> = (0..w * h).map(|p| p as f64).collect();
        let f = Flow::translation(w, h, [3.0, -1.0]);
        let out = f.warp(&plane);
        let inside = f.inside();
        for j in 0..h {
            for i in 0..w {
                let (si, sj) = (i as i64 - 3, j as i64 + 1);
                let ok = si >= 0 && sj < h as i64;
                assert_eq!(inside[j * w + i], ok, "({i}, {j})");
                if ok {
                    assert_eq!(out[j * w + i], plane[sj as usize * w + si as usize]);
                }
            }
        }
    }

    /// A translation's warp (one set of weights for every pixel) against
    /// the per-pixel bilinear warp of the same field held per block, at
    /// fractional and negative shifts and at the edges.
    #[test]
    fn translation_warp_against_the_per_pixel_warp() {
        let (w, h) = (17, 11);
        let plane: Vec<f64> = (0..w * h).map(|p| ((p * 37) % 23) as f64 * 0.1).collect();
        for u in [[0.25, 0.5], [-1.75, 2.2], [3.0, -0.4], [-20.0, 0.7]] {
            let fast = Flow::translation(w, h, u).warp(&plane);
            let slow = Flow {
                blocks_x: 2,
                blocks_y: 2,
                block_px: 9,
                blocks: vec![u; 4],
                ..Flow::translation(w, h, u)
            }
            .warp(&plane);
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() < 1e-12, "{u:?}: {a} against {b}");
            }
        }
    }

    /// LED levels on a lattice follow a translation by whole LED pitches
    /// exactly, and stay put without motion.
    #[test]
    fn levels_follow_a_translation() {
        let (w, h, pitch) = (40, 20, 0.5);
        let lp = 2.0; // 4 pixels
        let mut sites = Vec::new();
        for r in 0..5 {
            for c in 0..10 {
                sites.push(LedSite {
                    x_mm: 1.0 + c as f64 * lp,
                    y_mm: 1.0 + r as f64 * lp,
                    row: r,
                });
            }
        }
        let levels: Vec<f64> = (0..50).map(|k| 0.1 + 0.01 * k as f64).collect();
        let same = Flow::zero(w, h).warp_levels(&sites, pitch, &levels);
        assert_eq!(same, levels);
        // Two LED pitches to the right (8 px).
        let moved = Flow::translation(w, h, [8.0, 0.0]).warp_levels(&sites, pitch, &levels);
        for r in 0..5 {
            for c in 2..10 {
                let (a, b) = (moved[r * 10 + c], levels[r * 10 + c - 2]);
                assert!((a - b).abs() < 1e-12 * b, "({r}, {c}) {a} {b}");
            }
        }
    }
}
