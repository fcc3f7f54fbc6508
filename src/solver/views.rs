//! A target that differs from view to view: the light-field mode's
//! (docs/model.md, "Light fields").
//!
//! The 2D mode's target is one image seen in every view, so its linear term
//! `b = P^T A*` is `H_k0 A*` and never stored ([`super::problem::Problem`]).
//! With one target image `A*_v` per view, everything else about the problem
//! stays: the normal operator `H` is the display's, and the front layer is
//! still unshifted (the light field is re-referenced to it), so its
//! closed-form elimination holds with the mean over views `Ā` in place of
//! `A*`. What changes is held in [`ViewTerm`]: per rear plane,
//! `e_k = sum_v S_kv^T A*_v - H_k0 Ā` (what `b_k` holds beyond the mean
//! target's share), and `c = sum_v |A*_v|^2`. The rest of the solver (the
//! fused sweep, the metric, the certificate) reads `e_k` as it reads a
//! temporal term's share of `b`.

use crate::model::Interp1;
use crate::projector::NormalOperator;
use rayon::prelude::*;

/// One target absorbance image per view, on the front layer's rays.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewTargets {
    pub width: usize,
    pub height: usize,
    /// Views per axis `n`.
    pub views_per_axis: usize,
    /// `views[iy * n + ix]`: `A*_v`, nepers, one value per front pixel.
    pub views: Vec<Vec<f32>>,
    /// `Ā = (1/V) sum_v A*_v`, the front layer's target.
    pub mean: Vec<f64>,
}

/// What per-view targets add to the problem beyond their mean's share
/// ([`ViewTargets::term`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ViewTerm {
    /// Per rear plane (plane `k + 1` at index `k`):
    /// `sum_v S_kv^T A*_v - H_k0 Ā`.
    pub extra: Vec<Vec<f64>>,
    /// `sum_v sum_p A*_v(p)^2`.
    pub c: f64,
}

impl ViewTargets {
    /// The targets `views` (`n * n` images of `width x height`), with their
    /// mean.
    pub fn new(width: usize, height: usize, views_per_axis: usize, views: Vec<Vec<f32>>) -> Self {
        assert_eq!(views.len(), views_per_axis * views_per_axis, "view count");
        let np = width * height;
        assert!(views.iter().all(|v| v.len() == np), "view size");
        let nv = views.len() as f64;
        // Per pixel, the views summed in order: independent of threads.
        let mut mean = vec![0.0; np];
        mean.par_chunks_mut(4096).enumerate().for_each(|(c, out)| {
            let p0 = c * 4096;
            for v in &views {
                for (o, &a) in out.iter_mut().zip(&v[p0..]) {
                    *o += a as f64;
                }
            }
            out.iter_mut().for_each(|o| *o /= nv);
        });
        Self {
            width,
            height,
            views_per_axis,
            views,
            mean,
        }
    }

    /// The same targets at twice the pitch: every view's 2x2 block means
    /// (the coarse start's problem, [`super::coarse`]).
    pub fn downsample(&self) -> Self {
        let views = self
            .views
            .par_iter()
            .map(|v| {
                let wide: Vec<f64> = v.iter().map(|&a| a as f64).collect();
                crate::resample::box_mean(&wide, self.width, self.height, 1, 2)
                    .into_iter()
                    .map(|a| a as f32)
                    .collect()
            })
            .collect();
        Self::new(
            self.width.div_ceil(2),
            self.height.div_ceil(2),
            self.views_per_axis,
            views,
        )
    }

    /// `sum_v S_kv^T A*_v` for plane `k` of `op`'s geometry: each view's
    /// bilinear adjoint, a scatter along the rows, then one along the
    /// columns (the transpose of the separable sampling `X ⊗ Y`), summed
    /// over the views in order.
    pub fn back_project(&self, op: &NormalOperator, k: usize) -> Vec<f64> {
        let g = &op.geometry;
        let (w, h) = (g.width, g.height);
        assert_eq!((w, h), (self.width, self.height), "view size");
        let n = self.views_per_axis;
        assert_eq!(g.views_per_axis(), n, "views per axis");
        let xs: Vec<Interp1> = g.shifts_px[k].iter().map(|&s| Interp1::new(w, s)).collect();
        let ys: Vec<Interp1> = g.shifts_px[k].iter().map(|&s| Interp1::new(h, s)).collect();
        // Views in parallel, in fixed groups whose sums are added in order.
        let group = n.max(1);
        let partial: Vec<Vec<f64>> = self
            .views
            .par_chunks(group)
            .enumerate()
            .map(|(c, chunk)| {
                let mut acc = vec![0.0; w * h];
                let mut rows = vec![0.0; w * h];
                for (i, a) in chunk.iter().enumerate() {
                    let v = c * group + i;
                    let (ix, iy) = (v % n, v / n);
                    rows.iter_mut().for_each(|r| *r = 0.0);
                    for (j, row) in rows.chunks_mut(w).enumerate() {
                        let src = &a[j * w..][..w];
                        for (&(x0, x1, w0, w1), &s) in xs[ix].taps.iter().zip(src) {
                            row[x0] += w0 * s as f64;
                            row[x1] += w1 * s as f64;
                        }
                    }
                    for (j, &(y0, y1, w0, w1)) in ys[iy].taps.iter().enumerate() {
                        let src = &rows[j * w..][..w];
                        for (o, &s) in acc[y0 * w..][..w].iter_mut().zip(src) {
                            *o += w0 * s;
                        }
                        for (o, &s) in acc[y1 * w..][..w].iter_mut().zip(src) {
                            *o += w1 * s;
                        }
                    }
                }
                acc
            })
            .collect();
        let mut out = vec![0.0; w * h];
        for p in partial {
            out.par_iter_mut().zip(p).for_each(|(o, v)| *o += v);
        }
        out
    }

    /// The problem's term on `op` (whose geometry must be this light
    /// field's, front first).
    pub fn term(&self, op: &NormalOperator) -> ViewTerm {
        let nl = op.geometry.num_layers();
        let extra = (1..nl)
            .map(|k| {
                let mut b = self.back_project(op, k);
                // e_k = b_k - H_k0 Ā.
                let mut hm = crate::banded::zeroed(b.len());
                op.h[k][0].mul_add(&self.mean, &mut hm);
                b.par_iter_mut().zip(&hm).for_each(|(e, m)| *e -= m);
                b
            })
            .collect();
        let c = self
            .views
            .par_iter()
            .map(|v| v.iter().map(|&a| (a as f64) * (a as f64)).sum::<f64>())
            .collect::<Vec<f64>>()
            .iter()
            .sum();
        ViewTerm { extra, c }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::{DisplayFile, DisplayOverrides};
    use crate::model::Geometry;
    use crate::projector::Projector;

    fn geometry(w: usize, h: usize) -> Geometry {
        let d = DisplayFile::preset("paper-lf-3")
            .unwrap()
            .resolve(&DisplayOverrides {
                views_per_axis: Some(3),
                ..Default::default()
            })
            .unwrap();
        Geometry::new(&d, w, h)
    }

    fn wave(p: usize, f: f64) -> f64 {
        (p as f64 * f).sin() + 0.3 * (p as f64 * f * 2.7).cos()
    }

    /// `back_project` is the projector's adjoint applied view by view.
    #[test]
    fn back_projection_is_the_projectors_adjoint() {
        let (w, h) = (13, 9);
        let g = geometry(w, h);
        let n = g.views_per_axis();
        let views: Vec<Vec<f32>> = (0..n * n)
            .map(|v| {
                (0..w * h)
                    .map(|p| (2.0 + wave(p + 7 * v, 0.37)) as f32)
                    .collect()
            })
            .collect();
        let vt = ViewTargets::new(w, h, n, views.clone());
        let op = NormalOperator::new(g.clone());
        let wide: Vec<Vec<f64>> = views
            .iter()
            .map(|v| v.iter().map(|&a| a as f64).collect())
            .collect();
        let reference = Projector::new(g).adjoint(&wide);
        for (k, r) in reference.iter().enumerate() {
            let b = vt.back_project(&op, k);
            for (x, y) in b.iter().zip(r) {
                assert!((x - y).abs() <= 1e-12 * (1.0 + y.abs()), "{x} {y}");
            }
        }
    }

    /// The same image in every view gives no term beyond the mean's, and
    /// `c = V sum A*^2`.
    #[test]
    fn one_image_in_every_view_is_the_2d_problem() {
        let (w, h) = (11, 8);
        let g = geometry(w, h);
        let n = g.views_per_axis();
        let img: Vec<f32> = (0..w * h).map(|p| (1.0 + wave(p, 0.21)) as f32).collect();
        let vt = ViewTargets::new(w, h, n, vec![img.clone(); n * n]);
        let op = NormalOperator::new(g);
        let term = vt.term(&op);
        for e in &term.extra {
            assert!(e.iter().all(|v| v.abs() < 1e-11), "{:?}", e);
        }
        let c: f64 = img.iter().map(|&a| (a as f64).powi(2)).sum::<f64>() * (n * n) as f64;
        assert!((term.c - c).abs() < 1e-9 * c);
    }
}
