//! A coarse start for the tomographic solve (nested iteration).
//!
//! The iterations are spent on smooth rear-layer error (`docs/solver.md`,
//! "What sets the iteration count"), which a coarser grid resolves at a
//! quarter of the cost per iteration. So FISTA starts from the optimum of
//! the same display at twice the pixel pitch: the target absorbance
//! averaged over 2x2 blocks, every shift halved in pixels (`s = z tan
//! theta' / p`), solved to ten times the gap tolerance, and its rear layers
//! interpolated bilinearly onto the full grid and clamped to their bounds.
//! Only the start changes: the full-size solve stops on its own
//! certificate.
//!
//! The coarse solve gets a coarse start of its own when the grid below it
//! would still be at least [`NESTED_MIN_SIDE`] pixels on its short side
//! (3840x2160 frames: 1920x1080, then 960x540). It is then solved to
//! [`NESTED_TOLERANCE_FACTOR`] times its parent's tolerance rather than
//! [`TOLERANCE_FACTOR`] times: a coarse-started solve's proof lags its
//! true excess less than a cold one's, so its bound has to be tighter to
//! give as good a start. On smaller frames the third grid measured worse
//! (`docs/solver.md`, "Coarse start").

use super::params::SolverParams;
use super::tomographic::{solve, solve_views};
use super::views::ViewTargets;
use super::Bounds;
use crate::model::Geometry;
use crate::projector::NormalOperator;
use serde::{Deserialize, Serialize};

/// The smallest frame side (pixels) that gets a coarse start.
pub const MIN_SIDE: usize = 128;

/// A cold coarse solve's gap tolerance over its parent's.
pub const TOLERANCE_FACTOR: f64 = 10.0;

/// A coarse solve that has a coarse start of its own: its gap tolerance
/// over its parent's.
pub const NESTED_TOLERANCE_FACTOR: f64 = 2.0;

/// The coarse solve gets a coarse start of its own when the grid below it
/// is at least this many pixels on its short side.
pub const NESTED_MIN_SIDE: usize = 512;

/// What the coarse solve did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoarseInfo {
    pub width: usize,
    pub height: usize,
    pub iterations: usize,
    pub objective: f64,
    pub relative_gap: Option<f64>,
    pub time_s: f64,
    /// The coarse solve's own coarse start, where it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Box<CoarseInfo>>,
}

impl CoarseInfo {
    /// The coarse solves' iterations in full-size ones: each grid's
    /// iterations times its share of the full grid's pixels.
    pub fn full_size_equivalent(&self, full_pixels: usize) -> f64 {
        let share = (self.width * self.height) as f64 / full_pixels as f64;
        self.iterations as f64 * share
            + self
                .start
                .as_ref()
                .map_or(0.0, |s| s.full_size_equivalent(full_pixels))
    }
}

/// The geometry of the same display at twice the pitch: half the size
/// (rounded up) and every shift halved.
pub fn coarse_geometry(g: &Geometry) -> Geometry {
    Geometry {
        width: g.width.div_ceil(2),
        height: g.height.div_ceil(2),
        shifts_px: g
            .shifts_px
            .iter()
            .map(|s| s.iter().map(|v| v / 2.0).collect())
            .collect(),
        angles_deg: g.angles_deg.clone(),
    }
}

/// The mean of `img` (`w x h`) over 2x2 blocks (the last row and column
/// of an odd size average what they hold).
pub fn downsample(img: &[f64], w: usize, h: usize) -> Vec<f64> {
    crate::resample::box_mean(img, w, h, 1, 2)
}

/// Bilinear interpolation of the coarse image `c` (`wc x hc`) onto the
/// `w x h` grid whose 2x2 blocks it covers: the centre of fine pixel `i`
/// lies at coarse coordinate `i / 2 - 1/4` (pixel centres at integers),
/// clamped to the coarse grid at the edges.
pub fn upsample(c: &[f64], wc: usize, hc: usize, w: usize, h: usize) -> Vec<f64> {
    let taps = |n: usize, nc: usize| -> Vec<(usize, usize, f64)> {
        (0..n)
            .map(|i| {
                let x = (i as f64 / 2.0 - 0.25).clamp(0.0, (nc - 1) as f64);
                let x0 = x.floor() as usize;
                (x0, (x0 + 1).min(nc - 1), x - x0 as f64)
            })
            .collect()
    };
    let (tx, ty) = (taps(w, wc), taps(h, hc));
    let mut out = Vec::with_capacity(w * h);
    for &(y0, y1, fy) in &ty {
        let (r0, r1) = (&c[y0 * wc..][..wc], &c[y1 * wc..][..wc]);
        for &(x0, x1, fx) in &tx {
            let top = (1.0 - fx) * r0[x0] + fx * r0[x1];
            let bottom = (1.0 - fx) * r1[x0] + fx * r1[x1];
            out.push((1.0 - fy) * top + fy * bottom);
        }
    }
    out
}

/// The coarse start for `target` on geometry `g` under `bounds`: rear
/// layers on the full grid, inside their bounds, with the coarse solve's
/// account; `None` for frames under [`MIN_SIDE`] or one layer.
///
/// With per-view targets `views` (`target` their mean), the coarse problem
/// has every view's 2x2 block means as its targets.
pub fn start(
    g: &Geometry,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    views: Option<&ViewTargets>,
) -> Option<(Vec<Vec<f64>>, CoarseInfo)> {
    start_nested_from(g, target, bounds, params, views, NESTED_MIN_SIDE)
}

/// [`start`] with the coarse solve started from `rear` (rear layers on
/// the full grid, block-averaged onto the coarse one) instead of from
/// its own coarse start or FISTA's: a sequence frame's carried layers.
/// The coarse problem is convex and solved to the same certified
/// tolerance, so the start changes the coarse solve's iterations, not
/// how near its optimum it ends.
pub fn start_from(
    g: &Geometry,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    rear: &[Vec<f64>],
) -> Option<(Vec<Vec<f64>>, CoarseInfo)> {
    let (w, h) = (g.width, g.height);
    if w.min(h) < MIN_SIDE || g.num_layers() < 2 || rear.len() + 1 != g.num_layers() {
        return None;
    }
    let cg = coarse_geometry(g);
    let (wc, hc) = (cg.width, cg.height);
    let coarse_target = downsample(target, w, h);
    let factor = if nests(g, NESTED_MIN_SIDE) {
        NESTED_TOLERANCE_FACTOR
    } else {
        TOLERANCE_FACTOR
    };
    let loose = params.gap_rule().loosened(factor);
    let coarse_params = SolverParams {
        gap_tolerance: loose.relative,
        rms_tolerance_np: loose.rms_np,
        require_convergence: false,
        coarse_start: false,
        ..*params
    };
    let init: Vec<Vec<f64>> = rear.iter().map(|r| downsample(r, w, h)).collect();
    let op = NormalOperator::new(cg);
    let (layers, info) = solve(
        &op,
        &coarse_target,
        bounds,
        &coarse_params,
        Some(init),
        &mut |_| {},
    )
    .ok()?;
    Some(lift(&layers, bounds, &info, (wc, hc), (w, h), None))
}

/// A coarse solve's rear layers interpolated onto the full grid and
/// clamped to their bounds, with the solve's record (`start`: the start
/// of the coarse solve's own coarse solve, if it had one).
fn lift(
    layers: &[Vec<f64>],
    bounds: &[Bounds],
    info: &super::SolveInfo,
    (wc, hc): (usize, usize),
    (w, h): (usize, usize),
    start: Option<Box<CoarseInfo>>,
) -> (Vec<Vec<f64>>, CoarseInfo) {
    let rear = layers[1..]
        .iter()
        .zip(&bounds[1..])
        .map(|(l, b)| {
            let mut r = upsample(l, wc, hc, w, h);
            r.iter_mut().for_each(|v| *v = b.clamp(*v));
            r
        })
        .collect();
    let info = CoarseInfo {
        width: wc,
        height: hc,
        iterations: info.iterations,
        objective: info.objective,
        relative_gap: info.relative_gap,
        time_s: info.time_s,
        start,
    };
    (rear, info)
}

/// Whether the coarse solve for a frame of geometry `g` gets a coarse
/// start of its own: the grid below the coarse one is at least
/// `nested_min_side` pixels on its short side.
pub fn nests(g: &Geometry, nested_min_side: usize) -> bool {
    let below = coarse_geometry(&coarse_geometry(g));
    below.width.min(below.height) >= nested_min_side
}

/// [`start`] with the side from which a coarse solve is itself
/// coarse-started.
fn start_nested_from(
    g: &Geometry,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    views: Option<&ViewTargets>,
    nested_min_side: usize,
) -> Option<(Vec<Vec<f64>>, CoarseInfo)> {
    let (w, h) = (g.width, g.height);
    if w.min(h) < MIN_SIDE || g.num_layers() < 2 {
        return None;
    }
    let cg = coarse_geometry(g);
    let (wc, hc) = (cg.width, cg.height);
    let coarse_views = views.map(ViewTargets::downsample);
    let coarse_target = match &coarse_views {
        Some(v) => v.mean.clone(),
        None => downsample(target, w, h),
    };
    let nested = nests(g, nested_min_side);
    let factor = if nested {
        NESTED_TOLERANCE_FACTOR
    } else {
        TOLERANCE_FACTOR
    };
    let loose = params.gap_rule().loosened(factor);
    let coarse_params = SolverParams {
        gap_tolerance: loose.relative,
        rms_tolerance_np: loose.rms_np,
        require_convergence: false,
        coarse_start: false,
        ..*params
    };
    let inner = if nested {
        start_nested_from(
            &cg,
            &coarse_target,
            bounds,
            &coarse_params,
            coarse_views.as_ref(),
            nested_min_side,
        )
    } else {
        None
    };
    let (init, inner) = match inner {
        Some((r, i)) => (Some(r), Some(Box::new(i))),
        None => (None, None),
    };
    let op = NormalOperator::new(cg);
    let (layers, info) = match &coarse_views {
        Some(v) => solve_views(&op, v, bounds, &coarse_params, init, &mut |_| {}),
        None => solve(
            &op,
            &coarse_target,
            bounds,
            &coarse_params,
            init,
            &mut |_| {},
        ),
    }
    .ok()?;
    log::debug!(
        "coarse start at {wc}x{hc}: {} iterations, J {:.6e}, {:.2} s",
        info.iterations,
        info.objective,
        info.time_s
    );
    Some(lift(&layers, bounds, &info, (wc, hc), (w, h), inner))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::{DisplayFile, DisplayOverrides};

    /// The coarse geometry is the display's own at twice the pitch.
    #[test]
    fn coarse_geometry_is_the_display_at_twice_the_pitch() {
        let d = DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&DisplayOverrides {
                spacer_index: Some(1.49),
                ..Default::default()
            })
            .unwrap();
        let mut d2 = d.clone();
        d2.pitch_mm *= 2.0;
        let c = coarse_geometry(&Geometry::new(&d, 301, 200));
        let want = Geometry::new(&d2, 151, 100);
        assert_eq!((c.width, c.height), (want.width, want.height));
        for (a, b) in c
            .shifts_px
            .iter()
            .flatten()
            .zip(want.shifts_px.iter().flatten())
        {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    /// An affine image sampled at the coarse pixel centres upsamples to
    /// the same affine function at the fine centres (away from the clamped
    /// edge); the block mean of an affine image is its value at the block
    /// centre, so down- then up-sampling returns it.
    #[test]
    fn resampling_is_exact_on_affine_images() {
        let (w, h) = (37, 20);
        let (wc, hc) = (19, 10);
        // Coarse pixel I covers fine pixels 2I, 2I+1: its centre is fine
        // coordinate 2I + 0.5.
        let f = |x: f64, y: f64| 0.3 + 0.7 * x - 0.2 * y;
        let coarse: Vec<f64> = (0..hc)
            .flat_map(|j| (0..wc).map(move |i| f(2.0 * i as f64 + 0.5, 2.0 * j as f64 + 0.5)))
            .collect();
        let fine = upsample(&coarse, wc, hc, w, h);
        for j in 1..h - 1 {
            for i in 1..w - 2 {
                let want = f(i as f64, j as f64);
                assert!((fine[j * w + i] - want).abs() < 1e-12, "({i}, {j})");
            }
        }
        let img: Vec<f64> = (0..h)
            .flat_map(|j| (0..w).map(move |i| f(i as f64, j as f64)))
            .collect();
        let down = downsample(&img, w, h);
        for jc in 0..hc {
            for ic in 0..wc - 1 {
                assert!((down[jc * wc + ic] - coarse[jc * wc + ic]).abs() < 1e-12);
            }
        }
        // The odd last column averages its single pixel column.
        assert!((down[wc - 1] - (f(36.0, 0.0) + f(36.0, 1.0)) / 2.0).abs() < 1e-12);
    }

    /// The third grid is for frames whose second coarse grid is still at
    /// least [`NESTED_MIN_SIDE`] a side: 3840x2160 (either way round),
    /// not 1920x1080 or the bundled 1024x512 captures.
    #[test]
    fn only_frames_of_4k_class_nest_their_coarse_solve() {
        let d = paper_hdr_3();
        let at = |w, h| nests(&Geometry::new(&d, w, h), NESTED_MIN_SIDE);
        assert!(at(3840, 2160) && at(2160, 3840) && at(2048, 2048));
        assert!(!at(1920, 1080) && !at(1024, 512) && !at(2040, 4000));
    }

    /// With the third grid (here from 64 px, so that a 320x260 frame
    /// nests): the coarse solve starts from its own coarse solve, is
    /// proven to [`NESTED_TOLERANCE_FACTOR`] times the full tolerance, the
    /// innermost to [`TOLERANCE_FACTOR`] times that, and the full-size
    /// solve from the start reaches the cold solve's certified optimum.
    #[test]
    fn a_nested_coarse_start_reaches_the_same_certified_optimum() {
        let (w, h) = (320, 260);
        let (op, bounds, target) = test_problem(w, h);
        // The relative rule alone, whose tolerances the levels nest (this
        // frame's J, about 5e-4, is below where the RMS floor meets first).
        let params = SolverParams {
            require_convergence: true,
            rms_tolerance_np: 0.0,
            ..Default::default()
        };
        let (rear, info) =
            start_nested_from(&op.geometry, &target, &bounds, &params, None, 64).unwrap();
        let inner = info.start.as_deref().expect("a nested start");
        assert_eq!((info.width, info.height), (160, 130));
        assert_eq!((inner.width, inner.height), (80, 65));
        assert!(inner.start.is_none());
        let tol = params.gap_tolerance * NESTED_TOLERANCE_FACTOR;
        assert!(info.relative_gap.unwrap() <= tol, "{info:?}");
        assert!(
            inner.relative_gap.unwrap() <= tol * TOLERANCE_FACTOR,
            "{inner:?}"
        );
        assert!(inner.relative_gap.unwrap() > tol, "{inner:?}");
        let eq = info.full_size_equivalent(w * h);
        let want = (info.iterations as f64 + inner.iterations as f64 / 4.0) / 4.0;
        assert!((eq - want).abs() < 1e-12, "{eq} vs {want}");
        let solve_from = |init| {
            let p = SolverParams {
                coarse_start: false,
                ..params
            };
            solve(&op, &target, &bounds, &p, init, &mut |_| {})
                .unwrap()
                .1
        };
        let (cold, warm) = (solve_from(None), solve_from(Some(rear)));
        for i in [&cold, &warm] {
            assert!(i.converged && i.relative_gap.unwrap() <= 1e-3);
        }
        let rel = (warm.objective - cold.objective).abs() / cold.objective;
        assert!(rel <= 1e-3, "{} vs {}", warm.objective, cold.objective);
    }

    /// The default 3-layer preset as it resolves without overrides.
    fn paper_hdr_3() -> crate::display::Display {
        DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap()
    }

    /// The default preset's operator and bounds at `w x h`, with
    /// [`test_target`].
    fn test_problem(w: usize, h: usize) -> (NormalOperator, Vec<Bounds>, Vec<f64>) {
        let d = paper_hdr_3();
        let bounds = Bounds::of_display(&d);
        let target = test_target(&bounds, w, h);
        (NormalOperator::new(Geometry::new(&d, w, h)), bounds, target)
    }

    /// A smooth test target inside the stack's range, with a pixel-scale
    /// texture.
    fn test_target(bounds: &[Bounds], w: usize, h: usize) -> Vec<f64> {
        let (lo, hi) = (
            bounds.iter().map(|b| b.lo).sum::<f64>(),
            bounds.iter().map(|b| b.hi).sum::<f64>(),
        );
        (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f64 / w as f64, (p / w) as f64 / h as f64);
                let v = 0.5 + 0.5 * (9.0 * x).sin() * (7.0 * y).cos();
                (lo + (hi - lo) * v + 0.3 * ((p * 7919) % 13) as f64 / 13.0).clamp(lo, hi)
            })
            .collect()
    }

    /// A coarse-started solve reaches the cold solve's certified optimum:
    /// both proven within the gap tolerance, so their objectives agree to
    /// within it, and the start lies inside the bounds.
    #[test]
    fn a_coarse_start_reaches_the_same_certified_optimum() {
        let (w, h) = (160, 130);
        let (op, bounds, target) = test_problem(w, h);
        let (rear, info) = start(
            &op.geometry,
            &target,
            &bounds,
            &SolverParams::default(),
            None,
        )
        .unwrap();
        assert!(info.start.is_none());
        assert_eq!((info.width, info.height), (80, 65));
        for (r, b) in rear.iter().zip(&bounds[1..]) {
            assert!(r.iter().all(|&v| v >= b.lo && v <= b.hi));
        }
        let solve_with = |coarse_start| {
            let params = SolverParams {
                coarse_start,
                require_convergence: true,
                ..Default::default()
            };
            solve(&op, &target, &bounds, &params, None, &mut |_| {})
                .unwrap()
                .1
        };
        let (cold, warm) = (solve_with(false), solve_with(true));
        assert!(cold.coarse.is_none());
        assert_eq!(warm.coarse.as_ref().unwrap().iterations, info.iterations);
        for i in [&cold, &warm] {
            assert!(i.converged && i.relative_gap.unwrap() <= 1e-3);
        }
        let rel = (warm.objective - cold.objective).abs() / cold.objective;
        assert!(rel <= 1e-3, "{} vs {}", warm.objective, cold.objective);
    }
    /// A coarse solve started from a frame's layers (here the full-size
    /// optimum of a target one pixel to the left, as a pan carries it)
    /// meets the coarse tolerance a cold coarse solve meets, in fewer
    /// iterations, and the two certified coarse objectives agree to
    /// within it.
    #[test]
    fn a_coarse_solve_from_carried_layers_meets_the_cold_tolerance_sooner() {
        let (w, h) = (160, 130);
        let (op, bounds, target) = test_problem(w, h);
        let params = SolverParams::default();
        let shifted: Vec<f64> = (0..w * h)
            .map(|p| target[(p / w) * w + (p % w).saturating_sub(1)])
            .collect();
        let (previous, _) = solve(&op, &shifted, &bounds, &params, None, &mut |_| {}).unwrap();
        let (_, cold) = start(&op.geometry, &target, &bounds, &params, None).unwrap();
        let (rear, carried) =
            start_from(&op.geometry, &target, &bounds, &params, &previous[1..]).unwrap();
        assert!(carried.start.is_none());
        for (r, b) in rear.iter().zip(&bounds[1..]) {
            assert!(r.iter().all(|&v| v >= b.lo && v <= b.hi));
        }
        let tol = params.gap_tolerance * TOLERANCE_FACTOR;
        for i in [&cold, &carried] {
            assert!(i.relative_gap.unwrap() <= tol, "{i:?}");
        }
        assert!(
            carried.iterations < cold.iterations,
            "{} against {} cold",
            carried.iterations,
            cold.iterations
        );
        let rel = (carried.objective - cold.objective).abs() / cold.objective;
        assert!(rel <= tol, "{} vs {}", carried.objective, cold.objective);
    }
}
