//! The projector `P`: layer absorbances -> per-view summed absorbance
//! (docs/model.md, "Transmittance and absorbance"), with its adjoint, and the
//! exact separable normal operator that the fast solver uses.
//!
//! `Projector` is the plain, matrix-free definition: for every view and
//! front pixel, bilinear samples of every layer. `NormalOperator` holds the
//! same model in the form `P^T P = [H_kl]`, `H_kl = sum_v S_kv^T S_lv =
//! (sum_ix X_k^T X_l) ⊗ (sum_iy Y_k^T Y_l)`, which is exact (borders
//! included) because the view grid is Cartesian and clamping is per axis.
//! Tests check the two against each other and against an explicit matrix.

use crate::banded::{Banded, Separable};
use crate::model::{Geometry, Interp1};
use rayon::prelude::*;

/// A stored plane's sample type: the solver's `f64`, or the `f32` that
/// memory-bound jobs keep their assembled layers in (`docs/tiles.md`).
/// Every reader widens to `f64`, so an `f64` plane gives the same bits as
/// before.
pub trait Sample: Copy + Into<f64> + Send + Sync + 'static {}
impl Sample for f64 {}
impl Sample for f32 {}

/// Matrix-free forward projector and adjoint.
#[derive(Debug, Clone)]
pub struct Projector {
    pub geometry: Geometry,
    /// `ix[k][a]`: interpolation along x for layer `k`, view column `a`.
    ix: Vec<Vec<Interp1>>,
    /// `iy[k][a]`: interpolation along y for layer `k`, view row `a`.
    iy: Vec<Vec<Interp1>>,
}

impl Projector {
    pub fn new(geometry: Geometry) -> Self {
        let ix = geometry
            .shifts_px
            .iter()
            .map(|s| s.iter().map(|&s| Interp1::new(geometry.width, s)).collect())
            .collect();
        let iy = geometry
            .shifts_px
            .iter()
            .map(|s| {
                s.iter()
                    .map(|&s| Interp1::new(geometry.height, s))
                    .collect()
            })
            .collect();
        Self { geometry, ix, iy }
    }

    /// Summed absorbance `sum_k a_k(sample_k)` seen in view `(vx, vy)`.
    pub fn forward_view(&self, layers: &[&[f64]], vx: usize, vy: usize) -> Vec<f64> {
        let (w, h) = (self.geometry.width, self.geometry.height);
        let mut out = vec![0.0; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            for (k, a) in layers.iter().enumerate() {
                let (y0, y1, wy0, wy1) = self.iy[k][vy].taps[j];
                let r0 = &a[y0 * w..][..w];
                let r1 = &a[y1 * w..][..w];
                for (i, o) in row.iter_mut().enumerate() {
                    let (x0, x1, wx0, wx1) = self.ix[k][vx].taps[i];
                    *o += wy0 * (wx0 * r0[x0] + wx1 * r0[x1]) + wy1 * (wx0 * r1[x0] + wx1 * r1[x1]);
                }
            }
        });
        out
    }

    /// All views, ordered `v = vy * n + vx`.
    pub fn forward(&self, layers: &[&[f64]]) -> Vec<Vec<f64>> {
        let n = self.geometry.views_per_axis();
        (0..n * n)
            .map(|v| self.forward_view(layers, v % n, v / n))
            .collect()
    }

    /// The adjoint: `P^T y`, one image per layer, from one image per view.
    pub fn adjoint(&self, views: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let (w, h) = (self.geometry.width, self.geometry.height);
        let n = self.geometry.views_per_axis();
        (0..self.geometry.num_layers())
            .into_par_iter()
            .map(|k| {
                let mut acc = vec![0.0; w * h];
                for (v, y) in views.iter().enumerate() {
                    let (vx, vy) = (v % n, v / n);
                    for j in 0..h {
                        let (y0, y1, wy0, wy1) = self.iy[k][vy].taps[j];
                        for i in 0..w {
                            let (x0, x1, wx0, wx1) = self.ix[k][vx].taps[i];
                            let val = y[j * w + i];
                            acc[y0 * w + x0] += wy0 * wx0 * val;
                            acc[y0 * w + x1] += wy0 * wx1 * val;
                            acc[y1 * w + x0] += wy1 * wx0 * val;
                            acc[y1 * w + x1] += wy1 * wx1 * val;
                        }
                    }
                }
                acc
            })
            .collect()
    }
}

/// Sum over views of an axis of `A_a^T B_a` (or of `B_a` when `a` is
/// `None`), as a banded matrix: `M[p][q] = sum_a sum_i A_a[i][p] B_a[i][q]`.
fn axis_sum(n: usize, a: Option<&[Interp1]>, b: &[Interp1]) -> Banded {
    let mut trip = Vec::new();
    for (idx, bi) in b.iter().enumerate() {
        for i in 0..n {
            let (q0, q1, wq0, wq1) = bi.taps[i];
            match a {
                Some(a) => {
                    let (p0, p1, wp0, wp1) = a[idx].taps[i];
                    for (p, wp) in [(p0, wp0), (p1, wp1)] {
                        for (q, wq) in [(q0, wq0), (q1, wq1)] {
                            if wp * wq != 0.0 {
                                trip.push((p, q, wp * wq));
                            }
                        }
                    }
                }
                None => {
                    for (q, wq) in [(q0, wq0), (q1, wq1)] {
                        if wq != 0.0 {
                            trip.push((i, q, wq));
                        }
                    }
                }
            }
        }
    }
    Banded::from_triplets(n, &trip)
}

/// The model in normal-equation form: `F_k = sum_v S_kv` and `H_kl`.
#[derive(Debug, Clone)]
pub struct NormalOperator {
    pub geometry: Geometry,
    /// `fsum[k] = sum_v S_kv` (maps layer `k` to the sum over views).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fsum: Vec<Separable>,
    /// `fsum_t[k] = fsum[k]^T` (maps one image to layer `k`).
    pub fsum_t: Vec<Separable>,
    /// `h[k][l] = sum_v S_kv^T S_lv`.
    pub h: Vec<Vec<Separable>>,
}

impl NormalOperator {
    pub fn new(geometry: Geometry) -> Self {
        let (w, ht) = (geometry.width, geometry.height);
        let interp = |len: usize| -> Vec<Vec<Interp1>> {
            geometry
                .shifts_px
                .iter()
                .map(|s| s.iter().map(|&s| Interp1::new(len, s)).collect())
                .collect()
        };
        let ix = interp(w);
        let iy = interp(ht);
        let nl = geometry.num_layers();
        let fsum: Vec<Separable> = (0..nl)
            .map(|k| Separable {
                x: axis_sum(w, None, &ix[k]),
                y: axis_sum(ht, None, &iy[k]),
            })
            .collect();
        let fsum_t = fsum.iter().map(Separable::transpose).collect();
        let h = (0..nl)
            .map(|k| {
                (0..nl)
                    .map(|l| Separable {
                        x: axis_sum(w, Some(&ix[k]), &ix[l]),
                        y: axis_sum(ht, Some(&iy[k]), &iy[l]),
                    })
                    .collect()
            })
            .collect();
        Self {
            geometry,
            fsum,
            fsum_t,
            h,
        }
    }

    /// `P^T P a`, one image per layer.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn normal(&self, layers: &[&[f64]]) -> Vec<Vec<f64>> {
        let np = self.geometry.num_pixels();
        (0..layers.len())
            .map(|k| {
                let mut out = crate::banded::zeroed(np);
                for (l, a) in layers.iter().enumerate() {
                    self.h[k][l].mul_add(a, &mut out);
                }
                out
            })
            .collect()
    }

    /// Mean over views of the rear layers as seen through each front pixel,
    /// `(1/V) sum_{l>=1} F_l a_l`: what the front layer's per-pixel optimum
    /// subtracts from the target (docs/model.md, "Colour").
    pub fn rear_view_mean<P: AsRef<[f64]>>(&self, rear: &[P]) -> Vec<f64> {
        let np = self.geometry.num_pixels();
        let nv = self.geometry.num_views() as f64;
        let mut out = crate::banded::zeroed(np);
        for (l, a) in rear.iter().enumerate() {
            self.h[0][l + 1].mul_add(a.as_ref(), &mut out);
        }
        out.iter_mut().for_each(|v| *v /= nv);
        out
    }

    /// `P^T y` for the same image `y` in every view: `sum_v S_kv^T y`
    /// (the solver forms `b = P^T A*` through `H_k0` instead; tests).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn adjoint_of_constant(&self, y: &[f64]) -> Vec<Vec<f64>> {
        self.fsum_t.iter().map(|f| f.apply(y)).collect()
    }

    /// Upper bound on the largest eigenvalue of the rear block of `P^T P`
    /// (layers `1..`): `||[P_1 .. P_m]||^2 <= sum_k ||P_k||^2`, and
    /// `||P_k||^2 = lambda_max(Mx_kk) lambda_max(My_kk)` exactly.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn rear_lipschitz_bound(&self) -> f64 {
        (1..self.geometry.num_layers())
            .map(|k| self.h[k][k].x.lambda_max_psd() * self.h[k][k].y.lambda_max_psd())
            .sum()
    }
}

/// One axis of one plane in one view, for [`RowSampler`]: the model's
/// clamped taps, and the interior range where they are the constant pair
/// `(i + offset, i + offset + 1)` with constant weights.
#[derive(Debug, Clone)]
struct AxisTaps {
    interp: Interp1,
    offset: isize,
    w0: f64,
    w1: f64,
    /// Output indices `lo..hi` use the constant pair.
    lo: usize,
    hi: usize,
}

impl AxisTaps {
    fn new(n: usize, shift_px: f64) -> Self {
        let interp = Interp1::new(n, shift_px);
        let x0 = (-shift_px).floor();
        let offset = x0 as isize;
        let w1 = -shift_px - x0;
        // Interior: 0 <= i + offset and i + offset + 1 <= n - 1.
        let lo = (-offset).clamp(0, n as isize) as usize;
        let hi = (n as isize - 1 - offset).clamp(lo as isize, n as isize) as usize;
        Self {
            interp,
            offset,
            w0: 1.0 - w1,
            w1,
            lo,
            hi,
        }
    }

    /// `dst[i] += w0 src[c0(i)] + w1 src[c1(i)]` for every `i`.
    fn add(&self, src: &[f64], dst: &mut [f64]) {
        let tap = |i: usize| {
            let (a, b, wa, wb) = self.interp.taps[i];
            wa * src[a] + wb * src[b]
        };
        for (i, o) in dst[..self.lo].iter_mut().enumerate() {
            *o += tap(i);
        }
        let start = (self.lo as isize + self.offset) as usize;
        let len = self.hi - self.lo;
        if len > 0 {
            let (s0, s1) = (&src[start..start + len], &src[start + 1..start + 1 + len]);
            for ((o, &a), &b) in dst[self.lo..self.hi].iter_mut().zip(s0).zip(s1) {
                *o += self.w0 * a + self.w1 * b;
            }
        }
        for (i, o) in dst.iter_mut().enumerate().skip(self.hi) {
            *o += tap(i);
        }
    }
}

/// Fast, row-at-a-time sampling of the same model as
/// [`Projector::forward_view`] (its bilinear, clamp-to-edge samples,
/// summed in another order: equal to it to rounding). It combines each
/// plane's two source rows once per view row, then interpolates along x
/// with the constant interior weights, so a row of every view costs a few
/// vectorisable passes and no image-sized buffer.
#[derive(Debug, Clone)]
pub struct RowSampler {
    pub geometry: Geometry,
    /// `x[k][a]`, `y[k][a]`: plane `k`, `a`-th angle of the axis.
    x: Vec<Vec<AxisTaps>>,
    y: Vec<Vec<Interp1>>,
}

impl RowSampler {
    pub fn new(geometry: Geometry) -> Self {
        let (w, h) = (geometry.width, geometry.height);
        let x = geometry
            .shifts_px
            .iter()
            .map(|s| s.iter().map(|&s| AxisTaps::new(w, s)).collect())
            .collect();
        let y = geometry
            .shifts_px
            .iter()
            .map(|s| s.iter().map(|&s| Interp1::new(h, s)).collect())
            .collect();
        Self { geometry, x, y }
    }

    /// Combine the two source rows of plane `plane` that row `j` of view
    /// row `vy` samples: `out = wy0 a[y0] + wy1 a[y1]`.
    pub fn combine_rows<T: Sample>(
        &self,
        plane: usize,
        vy: usize,
        j: usize,
        a: &[T],
        out: &mut [f64],
    ) {
        let w = self.geometry.width;
        let (y0, y1, wy0, wy1) = self.y[plane][vy].taps[j];
        let (r0, r1) = (&a[y0 * w..][..w], &a[y1 * w..][..w]);
        for ((o, &p), &q) in out.iter_mut().zip(r0).zip(r1) {
            *o = wy0 * p.into() + wy1 * q.into();
        }
    }

    /// `dst += ` plane `plane`'s samples along x for view column `vx`, from
    /// a row made by [`Self::combine_rows`].
    pub fn add_row(&self, plane: usize, vx: usize, combined: &[f64], dst: &mut [f64]) {
        self.x[plane][vx].add(combined, dst);
    }

    /// Row `j` of every view of `planes` (summed absorbance), in view
    /// order `v = vy n + vx`, each passed to `f(v, row)`: each plane's
    /// source rows are combined once per view row, then sampled for every
    /// view column. `comb` holds one row per plane, `row` one row.
    pub fn each_view_row<T: Sample>(
        &self,
        planes: &[&[T]],
        j: usize,
        comb: &mut [Vec<f64>],
        row: &mut [f64],
        mut f: impl FnMut(usize, &mut [f64]),
    ) {
        let n = self.geometry.views_per_axis();
        for vy in 0..n {
            for (k, a) in planes.iter().enumerate() {
                self.combine_rows(k, vy, j, a, &mut comb[k]);
            }
            for vx in 0..n {
                row.iter_mut().for_each(|v| *v = 0.0);
                for (k, c) in comb.iter().enumerate() {
                    self.add_row(k, vx, c, row);
                }
                f(vy * n + vx, row);
            }
        }
    }

    /// Row `j` of view `(vx, vy)` of `planes` (summed absorbance), into
    /// `dst`; `scratch` is one row.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn view_row<T: Sample>(
        &self,
        planes: &[&[T]],
        vx: usize,
        vy: usize,
        j: usize,
        scratch: &mut [f64],
        dst: &mut [f64],
    ) {
        dst.iter_mut().for_each(|v| *v = 0.0);
        for (k, a) in planes.iter().enumerate() {
            self.combine_rows(k, vy, j, a, scratch);
            self.add_row(k, vx, scratch, dst);
        }
    }
}
