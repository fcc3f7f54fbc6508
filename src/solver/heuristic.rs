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
/// at the edges. Each output sums its taps (`k[0] img[q_0]`, then
/// `k[1] img[q_1]`, ...) in kernel order, whatever the loop order: rows run in parallel
/// and each tap is added across a whole row (a shifted slice away from
/// the edges), so that the sums vectorise across pixels.
fn convolve_axis(img: &[f64], w: usize, h: usize, k: &[f64], along_x: bool) -> Vec<f64> {
    use rayon::prelude::*;
    let r = (k.len() / 2) as isize;
    let mut out = vec![0.0; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (t, &kt) in k.iter().enumerate() {
            let d = t as isize - r;
            if along_x {
                let src = &img[y * w..(y + 1) * w];
                // Columns whose tap `x + d` lies inside the row.
                let lo = (-d).clamp(0, w as isize) as usize;
                let hi = (w as isize - d).clamp(lo as isize, w as isize) as usize;
                for x in (0..lo).chain(hi..w) {
                    let q = (x as isize + d).clamp(0, w as isize - 1) as usize;
                    row[x] += kt * src[q];
                }
                if lo < hi {
                    let shifted = &src[(lo as isize + d) as usize..(hi as isize + d) as usize];
                    for (o, &v) in row[lo..hi].iter_mut().zip(shifted) {
                        *o += kt * v;
                    }
                }
            } else {
                let q = (y as isize + d).clamp(0, h as isize - 1) as usize;
                for (o, &v) in row.iter_mut().zip(&img[q * w..(q + 1) * w]) {
                    *o += kt * v;
                }
            }
        }
    });
    out
}

/// The heuristic layers (absorbance, front first) for target absorbance
/// `target` of a `width x height` image.
#[cfg_attr(not(feature = "internals"), allow(dead_code))]
pub fn solve(
    display: &Display,
    target: &[f64],
    width: usize,
    height: usize,
    bounds: &[Bounds],
) -> Vec<Vec<f64>> {
    let geometry = Geometry::new(display, width, height);
    let rear = rear_layers(&geometry, target, bounds);
    let front = if rear.is_empty() {
        target.iter().map(|&a| bounds[0].clamp(a)).collect()
    } else {
        let op = NormalOperator::new(geometry);
        super::front::front_channel(target, &op.rear_view_mean(&rear), bounds[0])
    };
    let mut layers = vec![front];
    layers.extend(rear);
    layers
}

/// Step 1 alone: the rear layers' absorbances (layers `1..` of
/// [`solve`]), for a caller that forms the front itself from the rear
/// layers it keeps (the sequence's low-pass).
pub fn rear_layers(geometry: &Geometry, target: &[f64], bounds: &[Bounds]) -> Vec<Vec<f64>> {
    use rayon::prelude::*;
    let (width, height) = (geometry.width, geometry.height);
    let n = bounds.len();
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
    rear
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The row-at-a-time convolution equals the per-pixel definition
    /// (taps summed in kernel order, clamp-to-edge) bit for bit, on a
    /// kernel wider than the image too.
    #[test]
    fn convolution_equals_the_definition() {
        let (w, h) = (23, 9);
        let img: Vec<f64> = (0..w * h)
            .map(|p| 0.1 + ((p * 37) % 17) as f64 / 7.0)
            .collect();
        for r in [1usize, 4, 30] {
            let k: Vec<f64> = (0..2 * r + 1).map(|i| 1.0 / (1.0 + i as f64)).collect();
            for along_x in [true, false] {
                let got = convolve_axis(&img, w, h, &k, along_x);
                for y in 0..h {
                    for x in 0..w {
                        let want: f64 = (-(r as isize)..=r as isize)
                            .map(|d| {
                                let q = if along_x {
                                    y * w + (x as isize + d).clamp(0, w as isize - 1) as usize
                                } else {
                                    (y as isize + d).clamp(0, h as isize - 1) as usize * w + x
                                };
                                k[(d + r as isize) as usize] * img[q]
                            })
                            .sum();
                        assert_eq!(got[y * w + x].to_bits(), want.to_bits(), "{x} {y} r {r}");
                    }
                }
            }
        }
    }
}
