//! Temporal stability of a decomposed sequence (docs/model.md,
//! "Sequences"): how much the planes behind the front and the LED levels
//! change from one frame to the next where the target did not, and how
//! much of that a viewer sees anywhere in the cone (flicker).

use crate::display::Display;
use crate::model::Geometry;
use crate::motion::Flow;
use crate::projector::RowSampler;
use crate::report::{Change, Stability};
use rayon::prelude::*;

/// A target pixel counts as changed when its absorbance moved by more
/// than this (nepers: a 1 % luminance change).
pub const STATIC_THRESHOLD_NP: f64 = 0.01;

/// The static-region mask between two frames' targets: pixels farther
/// than `radius_px` (Chebyshev distance) from every pixel whose target
/// changed by more than [`STATIC_THRESHOLD_NP`]. The rear layers of an
/// optimum reach as far as their views shift, so a change near a pixel
/// may rightly move its rear layers; [`static_radius_px`] gives the
/// radius the reports use.
pub fn static_mask(
    previous: &[f64],
    current: &[f64],
    width: usize,
    height: usize,
    radius_px: usize,
) -> Vec<bool> {
    assert_eq!(previous.len(), width * height);
    assert_eq!(current.len(), width * height);
    let changed: Vec<bool> = previous
        .par_iter()
        .zip(current.par_iter())
        .map(|(a, b)| (a - b).abs() > STATIC_THRESHOLD_NP)
        .collect();
    crate::motion::dilate(&changed, width, height, radius_px)
        .into_iter()
        .map(|near| !near)
        .collect()
}

/// The radius around a target change within which rear layers may move:
/// twice the deepest plane's largest shift across the cone, plus one
/// pixel, rounded up.
pub fn static_radius_px(geometry: &Geometry) -> usize {
    (2.0 * geometry.max_shift_px() + 1.0).ceil() as usize
}

/// The stability of `current` against `previous`: each is every plane
/// (front first) and the LED levels where there are LEDs, with its target.
pub struct FrameSolution<'a> {
    pub target: &'a [f64],
    pub planes: Vec<&'a [f64]>,
    pub led_levels: Option<&'a [f64]>,
}

/// The stability figures of one frame against the previous one, and,
/// with the motion `flow` the frame followed, the same figures along it
/// ([`Stability::along_motion`]).
pub fn stability(
    display: &Display,
    width: usize,
    height: usize,
    previous: &FrameSolution,
    current: &FrameSolution,
    flow: Option<&Flow>,
) -> Stability {
    let mut plain = figures(display, width, height, previous, current, None);
    if let Some(f) = flow {
        let target = f.warp(previous.target);
        let planes: Vec<Vec<f64>> = previous.planes.iter().map(|p| f.warp(p)).collect();
        let levels = match (&display.led, previous.led_levels) {
            (Some(led), Some(l)) => Some(f.warp_levels(
                &led.positions_mm(width, height, display.pitch_mm),
                display.pitch_mm,
                l,
            )),
            _ => None,
        };
        let carried = FrameSolution {
            target: &target,
            planes: planes.iter().map(|p| p.as_slice()).collect(),
            led_levels: levels.as_deref(),
        };
        let inside = f.inside();
        plain.along_motion = Some(Box::new(figures(
            display,
            width,
            height,
            &carried,
            current,
            Some(&inside),
        )));
    }
    plain
}

/// [`stability`]'s figures of `current` against `previous`, over the
/// static region within `within` (every pixel: `None`).
fn figures(
    display: &Display,
    width: usize,
    height: usize,
    previous: &FrameSolution,
    current: &FrameSolution,
    within: Option<&[bool]>,
) -> Stability {
    let geometry = Geometry::new(display, width, height);
    let radius = static_radius_px(&geometry);
    let mut mask = static_mask(previous.target, current.target, width, height, radius);
    if let Some(within) = within {
        mask.iter_mut().zip(within).for_each(|(m, &w)| *m &= w);
    }
    let n_static = mask.iter().filter(|&&m| m).count();
    let planes = (1..current.planes.len())
        .map(|k| {
            let (a, b) = (previous.planes[k], current.planes[k]);
            Change::of(
                mask.iter()
                    .zip(a.iter().zip(b))
                    .filter(|(m, _)| **m)
                    .map(|(_, (x, y))| y - x)
                    .collect(),
            )
        })
        .collect();
    let led_levels = match (&display.led, previous.led_levels, current.led_levels) {
        (Some(led), Some(a), Some(b)) => {
            let sites = led.positions_mm(width, height, display.pitch_mm);
            let p = display.pitch_mm;
            let d: Vec<f64> = sites
                .iter()
                .zip(a.iter().zip(b))
                .filter(|(s, _)| {
                    let i = (s.x_mm / p - 0.5).round();
                    let j = (s.y_mm / p - 0.5).round();
                    i >= 0.0
                        && j >= 0.0
                        && (i as usize) < width
                        && (j as usize) < height
                        && mask[j as usize * width + i as usize]
                })
                .map(|(_, (x, y))| y.ln() - x.ln())
                .collect();
            Some(Change::of(d))
        }
        _ => None,
    };
    let flicker = flicker(&geometry, &mask, &previous.planes, &current.planes);
    Stability {
        static_fraction: n_static as f64 / (width * height) as f64,
        static_radius_px: radius,
        planes,
        led_levels,
        flicker,
        along_motion: None,
    }
}

/// The change of every view's summed absorbance over the static pixels.
fn flicker(geometry: &Geometry, mask: &[bool], previous: &[&[f64]], current: &[&[f64]]) -> Change {
    let sampler = RowSampler::new(geometry.clone());
    let (w, h) = (geometry.width, geometry.height);
    let nv = geometry.num_views();
    let rows: Vec<Vec<f64>> = (0..h)
        .into_par_iter()
        .map_init(
            || {
                (
                    vec![vec![0.0; w]; previous.len()],
                    vec![0.0; w],
                    vec![vec![0.0; w]; nv],
                )
            },
            |(comb, row, before), j| {
                let m = &mask[j * w..][..w];
                if !m.iter().any(|&v| v) {
                    return Vec::new();
                }
                sampler.each_view_row(previous, j, comb, row, |v, r| before[v].copy_from_slice(r));
                let mut d = Vec::new();
                sampler.each_view_row(current, j, comb, row, |v, r| {
                    for ((&now, &was), &s) in r.iter().zip(&before[v]).zip(m) {
                        if s {
                            d.push(now - was);
                        }
                    }
                });
                d
            },
        )
        .collect();
    Change::of(rows.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mask against its definition: every pixel farther than r from
    /// every changed pixel, by brute force.
    #[test]
    fn static_mask_is_the_dilated_complement() {
        let (w, h) = (23, 17);
        let mut a = vec![0.0; w * h];
        let b = a.clone();
        for &(i, j) in &[(3usize, 4usize), (20, 16), (11, 0)] {
            a[j * w + i] = 0.5;
        }
        a[5 * w + 5] = 0.009; // below the threshold
        for r in [0, 1, 3] {
            let m = static_mask(&a, &b, w, h, r);
            for j in 0..h {
                for i in 0..w {
                    let near = (0..h).any(|q| {
                        (0..w).any(|p| {
                            (a[q * w + p] - b[q * w + p]).abs() > STATIC_THRESHOLD_NP
                                && p.abs_diff(i) <= r
                                && q.abs_diff(j) <= r
                        })
                    });
                    assert_eq!(m[j * w + i], !near, "({i}, {j}) r {r}");
                }
            }
        }
    }

    #[test]
    fn change_figures() {
        let c = Change::of(vec![3.0, -4.0]);
        assert!((c.rms_np - (12.5f64).sqrt()).abs() < 1e-12);
        assert!((c.p99_np - (3.0 + 0.99)).abs() < 1e-12);
        assert_eq!(Change::of(vec![]).count, 0);
    }

    /// A frame identical to the previous one does not flicker; a rear
    /// layer that moves by d where the target is static flickers by d in
    /// every view (its samples are interpolations of a constant change).
    #[test]
    fn flicker_of_a_uniform_rear_change() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let (w, h) = (30, 20);
        let t = vec![1.0; w * h];
        let p0: Vec<Vec<f64>> = (0..3).map(|k| vec![0.3 + 0.1 * k as f64; w * h]).collect();
        let mut p1 = p0.clone();
        let prev = FrameSolution {
            target: &t,
            planes: p0.iter().map(|v| v.as_slice()).collect(),
            led_levels: None,
        };
        let same = stability(&d, w, h, &prev, &prev, None);
        assert_eq!(same.flicker.rms_np, 0.0);
        assert_eq!(same.static_fraction, 1.0);
        p1[2].iter_mut().for_each(|v| *v += 0.05);
        let cur = FrameSolution {
            target: &t,
            planes: p1.iter().map(|v| v.as_slice()).collect(),
            led_levels: None,
        };
        let s = stability(&d, w, h, &prev, &cur, None);
        assert!((s.flicker.rms_np - 0.05).abs() < 1e-12, "{:?}", s.flicker);
        assert!((s.planes[1].rms_np - 0.05).abs() < 1e-12);
        assert_eq!(s.planes[0].rms_np, 0.0);
        assert_eq!(s.flicker.count, w * h * 49);
    }
}
