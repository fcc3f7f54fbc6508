//! The Seetzen-style heuristic (Seetzen et al. 2004), generalised to a
//! stack of `N` attenuating layers.
//!
//! Exactly: with `tau = L*/B` the target transmittance product (clipped to
//! the display range, docs/model.md "Target"),
//!
//! 1. every rear layer `k >= 1` gets the blurred `N`-th root of the target,
//!    `t_k = clamp_k(G_k * tau^(1/N))`, where `G_k` is a Gaussian whose
//!    standard deviation is the layer's largest parallax over the cone,
//!    `sigma_k = max_theta |s_k(theta)|` pixels (docs/model.md "Views"): the
//!    blur makes the rear layer look nearly the same from every view, as a
//!    backlight's PSF does in a dual-modulation LCD; with zero gap there is
//!    no blur;
//! 2. the front layer gets the compensating ratio, averaged over the cone
//!    in the log domain and clamped: `a_0 = clamp_0(A* - (1/V) sum_k F_k
//!    a_k)` (the same per-pixel rule as the tomographic front layer, which
//!    for a single head-on view is Seetzen's `target / backlight`).

use super::Bounds;
use crate::display::Display;
use crate::model::Geometry;
use crate::projector::NormalOperator;

/// Name of the method, as written into reports.
pub const METHOD: &str = "Seetzen-style heuristic: rear layers the Gaussian-blurred N-th root of the target (sigma = the layer's largest parallax), front layer the compensating ratio averaged over the cone";

/// Gaussian blur (separable, clamp-to-edge) with standard deviation
/// `sigma_px`; identity for `sigma_px < 0.05`.
pub fn gaussian_blur(img: &[f64], w: usize, h: usize, sigma_px: f64) -> Vec<f64> {
    if sigma_px < 0.05 {
        return img.to_vec();
    }
    let r = (3.0 * sigma_px).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|v| v / s).collect();
    let along_x = convolve_axis(img, w, h, &k, true);
    convolve_axis(&along_x, w, h, &k, false)
}

/// Convolve rows (`along_x`) or columns with the odd kernel `k`, clamping
/// at the edges.
fn convolve_axis(img: &[f64], w: usize, h: usize, k: &[f64], along_x: bool) -> Vec<f64> {
    use rayon::prelude::*;
    let r = (k.len() / 2) as isize;
    let mut out = vec![0.0; w * h];
    // Rows in parallel: each output sums its taps in the same order.
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            *o = (-r..=r)
                .map(|d| {
                    let q = if along_x {
                        y * w + (x as isize + d).clamp(0, w as isize - 1) as usize
                    } else {
                        (y as isize + d).clamp(0, h as isize - 1) as usize * w + x
                    };
                    k[(d + r) as usize] * img[q]
                })
                .sum();
        }
    });
    out
}

/// The heuristic layers (absorbance, front first) for target absorbance
/// `target` of a `width x height` image.
pub fn solve(
    display: &Display,
    target: &[f64],
    width: usize,
    height: usize,
    bounds: &[Bounds],
) -> Vec<Vec<f64>> {
    let n = display.num_layers();
    let geometry = Geometry::new(display, width, height);
    use rayon::prelude::*;
    let root: Vec<f64> = target.par_iter().map(|a| (-a / n as f64).exp()).collect();
    let mut rear = Vec::with_capacity(n.saturating_sub(1));
    for (k, b) in bounds.iter().enumerate().skip(1) {
        let sigma = geometry.shifts_px[k]
            .iter()
            .fold(0.0f64, |m, s| m.max(s.abs()));
        let blurred = gaussian_blur(&root, width, height, sigma);
        rear.push(
            blurred
                .par_iter()
                .map(|t| b.clamp(-t.max(1e-300).ln()))
                .collect::<Vec<f64>>(),
        );
    }
    let front = if n > 1 {
        let op = NormalOperator::new(geometry);
        super::front::front_channel(target, &op.rear_view_mean(&rear), bounds[0])
    } else {
        target.iter().map(|&a| bounds[0].clamp(a)).collect()
    };
    let mut layers = vec![front];
    layers.extend(rear);
    layers
}
