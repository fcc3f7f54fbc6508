//! Tiled solving for images whose solver state exceeds the memory budget.
//!
//! The image is cut into square cores, each solved with a halo around it
//! (clamped to the image):
//!
//! 1. Every tile is solved on its own, with the model's clamp-to-edge at
//!    the halo's outer edge, and the rear layers of neighbouring tiles are
//!    cross-faded over a band of `2 * blend_px` centred on each core
//!    boundary, with linear weights that sum to one (a partition of unity:
//!    the product of one 1-D partition per axis).
//! 2. Schwarz passes (default one): each tile in turn re-solves the whole
//!    image's objective over its region with everything around it held at
//!    the current values, through a held ring of `2 * max shift + 2`
//!    pixels, so that every view of every free pixel is modelled exactly
//!    (block coordinate descent on `J`: each solve can only lower it). An
//!    artificial border reaches far into a tile through pixels where the
//!    front layer is clamped and cannot compensate the rear layers, so
//!    step 1 alone leaves seams of a few 1e-3 nepers; the pass removes
//!    them (`docs/tiles.md`).
//! 3. The front layer is recomputed over the whole image as its exact
//!    per-pixel optimum given the assembled rear layers
//!    (`clamp(A* - mean over views of the rear layers)`), and the
//!    certificate (`J`, optimality, gap) is measured on the result, both in
//!    strips of rows ([`super::strips`]).
//!
//! The Schwarz passes use FISTA whatever `--method` says (they need held
//! pixels). Tiles run one after another (each solve is parallel inside),
//! in a fixed order, so the result does not depend on the thread count.
//! Only the solver's state for one tile (or one strip) is held at a time,
//! besides the image-sized target and layers; the assembled layers are
//! stored as `f32` (4 bytes a pixel, not 8: what lets a 16384x16384 print
//! fit half of a 24 GiB machine), 6e-8 relative, far below what any output
//! or the certificate resolves. Each tile solves in `f64` from them.

use super::{Bounds, IterationState, SolveInfo, SolverParams};
use crate::display::Display;
use crate::error::{Error, Result};
use crate::model::Geometry;
use crate::projector::{NormalOperator, Sample};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Name of the tiled method, as written into reports.
pub const METHOD: &str = "FISTA with adaptive restart per overlapping tile (front layer eliminated in closed form, exact separable normal operator), rear layers cross-faded, front re-solved per pixel over the whole image";

/// Halo around each core (pixels), default. An artificial border's
/// influence decays over about 30 px per decade, from where the front
/// layer is clamped and cannot compensate a change of the rear layers: on
/// a 2-layer test target (paper-hdr-3, tolerance 1e-8) a border 108, 140
/// and 150 px away changed the rear layer at clamped front pixels by
/// 1.3e-3, 1.2e-4 and 4.7e-5. With a 16 px blend, 160 px keeps every core
/// pixel 144 px from its tile's border.
pub const DEFAULT_HALO_PX: usize = 160;
/// Schwarz passes, default.
pub const DEFAULT_PASSES: usize = 1;
/// Half-width of the cross-fade band (pixels), default.
pub const DEFAULT_BLEND_PX: usize = 16;

/// How an image is cut into tiles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TilePlan {
    /// Side of a square core (pixels); edge tiles may be smaller.
    pub core_px: usize,
    /// Extra pixels solved on every side of a core.
    pub halo_px: usize,
    /// Half-width of the cross-fade band on each core boundary.
    pub blend_px: usize,
    /// Schwarz passes after the independent, cross-faded first pass.
    pub passes: usize,
}

/// One tile: its core and the solved region, `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tile {
    pub core: [usize; 4],
    pub region: [usize; 4],
}

/// What a tiled solve reports (in `SolveInfo::tiles`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiledInfo {
    pub plan: TilePlan,
    pub count: usize,
    /// The largest solved region, pixels.
    pub largest_region_px: usize,
    /// Iterations of the slowest tile, and over all tiles.
    pub max_tile_iterations: usize,
    pub total_iterations: usize,
    /// Whether every tile reached the tolerance.
    pub all_tiles_converged: bool,
    /// The largest tile's own optimality measure.
    pub max_tile_optimality: f64,
}

impl TilePlan {
    /// A plan with core `core_px` and the default halo and blend.
    pub fn new(core_px: usize) -> Result<Self> {
        let p = Self {
            core_px,
            halo_px: DEFAULT_HALO_PX,
            blend_px: DEFAULT_BLEND_PX,
            passes: DEFAULT_PASSES,
        };
        p.validate()?;
        Ok(p)
    }

    pub fn validate(&self) -> Result<()> {
        if self.blend_px == 0 || self.halo_px < self.blend_px {
            return Err(Error::param(format!(
                "tile halo ({} px) must be at least the blend width ({} px), which must be >= 1",
                self.halo_px, self.blend_px
            )));
        }
        if self.core_px < 4 * self.blend_px {
            return Err(Error::param(format!(
                "tile size must be >= {} px (4 x the blend width), got {}",
                4 * self.blend_px,
                self.core_px
            )));
        }
        Ok(())
    }

    /// The largest plan whose tile region (core + 2 halos) holds at most
    /// `region_px` pixels, or `None` when not even the smallest core fits.
    pub fn for_region_pixels(region_px: u64) -> Option<Self> {
        let side = (region_px as f64).sqrt().floor() as usize;
        let core = side.checked_sub(2 * DEFAULT_HALO_PX)?;
        Self::new(core).ok()
    }

    /// The tiles of a `w x h` image, row by row.
    pub fn tiles(&self, w: usize, h: usize) -> Vec<Tile> {
        let starts = |n: usize| -> Vec<(usize, usize)> {
            let count = n.div_ceil(self.core_px).max(1);
            // Equal cores (within one pixel) rather than a thin last one.
            (0..count)
                .map(|i| (i * n / count, (i + 1) * n / count))
                .collect()
        };
        let mut out = Vec::new();
        for &(y0, y1) in &starts(h) {
            for &(x0, x1) in &starts(w) {
                out.push(Tile {
                    core: [x0, x1, y0, y1],
                    region: [
                        x0.saturating_sub(self.halo_px),
                        (x1 + self.halo_px).min(w),
                        y0.saturating_sub(self.halo_px),
                        (y1 + self.halo_px).min(h),
                    ],
                });
            }
        }
        out
    }
}

/// The 1-D cross-fade weight of pixel `x` for the core `[c0, c1)` of an
/// axis of length `n`: 1 inside, linear over `[c0 - b, c0 + b)` and
/// `[c1 - b, c1 + b)` where a neighbour lies, 0 beyond.
pub fn blend_weight(x: usize, c0: usize, c1: usize, n: usize, b: usize) -> f64 {
    let xc = x as f64 + 0.5;
    let b2 = 2.0 * b as f64;
    let left = if c0 == 0 {
        1.0
    } else {
        ((xc - (c0 as f64 - b as f64)) / b2).clamp(0.0, 1.0)
    };
    let right = if c1 >= n {
        1.0
    } else {
        (((c1 + b) as f64 - xc) / b2).clamp(0.0, 1.0)
    };
    left * right
}

/// Cut rows `[y0, y1)` x columns `[x0, x1)` out of a `w`-wide image, as
/// `f64`.
pub(crate) fn crop<T: Sample>(img: &[T], w: usize, r: [usize; 4]) -> Vec<f64> {
    let [x0, x1, y0, y1] = r;
    (y0..y1)
        .flat_map(|y| img[y * w + x0..y * w + x1].iter().map(|&v| v.into()))
        .collect()
}

/// A tiled solve's result.
#[derive(Debug, Clone)]
pub struct TiledSolution {
    /// Layer absorbances, front first, stored as `f32` (module docs).
    pub layers: Vec<Vec<f32>>,
    /// The rear layers' mean view through each front pixel
    /// ([`NormalOperator::rear_view_mean`]), for the front's colour.
    pub rear_mean: Vec<f32>,
    pub info: SolveInfo,
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub tiles: TiledInfo,
}

/// Solve the tomographic problem of a stacked display tile by tile.
/// `op` is the whole image's normal operator (banded, small); `target`
/// the whole target absorbance. `tile_done(done, total)` reports progress
/// over all tile solves of all passes.
pub fn solve(
    display: &Display,
    op: &NormalOperator,
    target: &[f64],
    params: &SolverParams,
    plan: &TilePlan,
    tile_done: &mut dyn FnMut(usize, usize),
    callback: &mut dyn FnMut(&IterationState),
) -> Result<TiledSolution> {
    plan.validate()?;
    if display.led.is_some() {
        return Err(Error::param(
            "tiled solving covers stacked displays; an LED backlight couples the whole image (raise --max-memory)",
        ));
    }
    let start = std::time::Instant::now();
    let (w, h) = (op.geometry.width, op.geometry.height);
    let bounds = Bounds::of_display(display);
    let nl = bounds.len();
    let tiles = plan.tiles(w, h);
    let mut rear = vec![vec![0f32; w * h]; nl - 1];
    let mut info = TiledInfo {
        plan: *plan,
        count: tiles.len(),
        largest_region_px: 0,
        max_tile_iterations: 0,
        total_iterations: 0,
        all_tiles_converged: true,
        max_tile_optimality: 0.0,
    };
    let total = tiles.len() * (1 + plan.passes);
    let mut done = 0;
    tile_done(0, total);
    let record = |ti: &SolveInfo, px: usize, info: &mut TiledInfo, last: bool| {
        info.largest_region_px = info.largest_region_px.max(px);
        info.max_tile_iterations = info.max_tile_iterations.max(ti.iterations);
        info.total_iterations += ti.iterations;
        if last {
            info.all_tiles_converged &= ti.converged;
            info.max_tile_optimality = info.max_tile_optimality.max(ti.optimality);
        }
    };
    // Pass 0: independent tiles, cross-faded.
    let b = plan.blend_px;
    for t in &tiles {
        let [rx0, rx1, ry0, ry1] = t.region;
        let [cx0, cx1, cy0, cy1] = t.core;
        let (tw, th) = (rx1 - rx0, ry1 - ry0);
        let sub = crop(target, w, t.region);
        let top = NormalOperator::new(Geometry::new(display, tw, th));
        let (layers, ti) = super::solve(&top, &sub, &bounds, params, None, callback)?;
        record(&ti, tw * th, &mut info, plan.passes == 0);
        let wx: Vec<f64> = (rx0..rx1)
            .map(|x| blend_weight(x, cx0, cx1, w, b))
            .collect();
        for (k, r) in rear.iter_mut().enumerate() {
            let src = &layers[k + 1];
            r.par_chunks_mut(w)
                .enumerate()
                .skip(ry0)
                .take(th)
                .for_each(|(y, row)| {
                    let wy = blend_weight(y, cy0, cy1, h, b);
                    if wy == 0.0 {
                        return;
                    }
                    let s = &src[(y - ry0) * tw..][..tw];
                    for (j, (o, &v)) in row[rx0..rx1].iter_mut().zip(s).enumerate() {
                        *o = (*o as f64 + wy * wx[j] * v) as f32;
                    }
                });
        }
        done += 1;
        tile_done(done, total);
    }
    // Rounding can put a blended value a hair outside a bound.
    for (r, bk) in rear.iter_mut().zip(&bounds[1..]) {
        r.par_iter_mut().for_each(|v| *v = bk.store_f32(*v as f64));
    }
    // Schwarz passes: each tile re-solves the whole image's objective over
    // its region with everything around it held, through a ring of held
    // pixels wide enough that every view of every free pixel is modelled
    // exactly (2 max shifts + 2). Each solve can only lower J.
    let ring = 2 * op.geometry.max_shift_px().ceil() as usize + 2;
    // Held pixels are a FISTA feature; the passes start near the optimum.
    let pass_params = SolverParams {
        method: super::Method::Fista,
        ..*params
    };
    for pass in 0..plan.passes {
        for t in &tiles {
            let [rx0, rx1, ry0, ry1] = t.region;
            let (tw, th) = (rx1 - rx0, ry1 - ry0);
            let sub = crop(target, w, t.region);
            let init: Vec<Vec<f64>> = rear.iter().map(|r| crop(r, w, t.region)).collect();
            let held_px: Vec<bool> = (0..tw * th)
                .map(|p| {
                    let (x, y) = (p % tw, p / tw);
                    (rx0 > 0 && x < ring)
                        || (rx1 < w && x + ring >= tw)
                        || (ry0 > 0 && y < ring)
                        || (ry1 < h && y + ring >= th)
                })
                .collect();
            let held = vec![held_px; nl - 1];
            let top = NormalOperator::new(Geometry::new(display, tw, th));
            let (layers, ti) = super::tomographic::solve_with_fixed(
                &top,
                &sub,
                &bounds,
                &pass_params,
                Some(init),
                Some(&held),
                callback,
            )?;
            record(&ti, tw * th, &mut info, pass + 1 == plan.passes);
            for (k, r) in rear.iter_mut().enumerate() {
                let src = &layers[k + 1];
                for y in ry0..ry1 {
                    for (o, &v) in r[y * w + rx0..y * w + rx1]
                        .iter_mut()
                        .zip(&src[(y - ry0) * tw..][..tw])
                    {
                        *o = bounds[k + 1].store_f32(v);
                    }
                }
            }
            done += 1;
            tile_done(done, total);
        }
    }
    // The front, the rear mean and the certificate in strips of rows, so
    // that no f64 image is held: strips as large as the largest tile.
    let rear_refs: Vec<&[f32]> = rear.iter().map(|r| r.as_slice()).collect();
    let strip_rows = (info.largest_region_px / w).max(1);
    let strips = super::strips::front_and_certificate(
        display, w, h, target, &rear_refs, &bounds, strip_rows,
    );
    let (objective, optimality, gap) = (strips.objective, strips.optimality, strips.gap);
    let mut layers = Vec::with_capacity(nl);
    layers.push(strips.front);
    layers.extend(rear);
    let measured =
        SolveInfo::measured(params, info.max_tile_iterations, objective, optimality, gap);
    let solve_info = SolveInfo {
        converged: info.all_tiles_converged,
        stop_rule: measured.stop_rule.filter(|_| info.all_tiles_converged),
        time_s: start.elapsed().as_secs_f64(),
        tiles: Some(info.clone()),
        ..measured
    };
    Ok(TiledSolution {
        layers,
        rear_mean: strips.rear_mean,
        info: solve_info,
        tiles: info,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_a_partition_of_unity() {
        let plan = TilePlan::new(100).unwrap();
        let (w, h) = (333, 250);
        let tiles = plan.tiles(w, h);
        assert_eq!(tiles.len(), 4 * 3);
        for y in (0..h).step_by(7) {
            for x in 0..w {
                let s: f64 = tiles
                    .iter()
                    .map(|t| {
                        let wx = blend_weight(x, t.core[0], t.core[1], w, plan.blend_px);
                        let wy = blend_weight(y, t.core[2], t.core[3], h, plan.blend_px);
                        let inside = x >= t.region[0]
                            && x < t.region[1]
                            && y >= t.region[2]
                            && y < t.region[3];
                        assert!(inside || wx * wy == 0.0, "weight outside the region");
                        wx * wy
                    })
                    .sum();
                assert!((s - 1.0).abs() < 1e-12, "({x},{y}): {s}");
            }
        }
        // Cores cover the image exactly once.
        let covered: usize = tiles
            .iter()
            .map(|t| (t.core[1] - t.core[0]) * (t.core[3] - t.core[2]))
            .sum();
        assert_eq!(covered, w * h);
    }

    #[test]
    fn plan_limits() {
        assert!(TilePlan::new(10).is_err());
        assert!(TilePlan::for_region_pixels(300 * 300).is_none());
        let p = TilePlan::for_region_pixels(1000 * 1000).unwrap();
        assert_eq!(p.halo_px, DEFAULT_HALO_PX);
        assert_eq!(p.core_px, 1000 - 2 * DEFAULT_HALO_PX);
        let one = TilePlan::new(512).unwrap().tiles(300, 200);
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].region, [0, 300, 0, 200]);
    }
}
