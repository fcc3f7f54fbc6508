//! The metric of FISTA's projected step.
//!
//! FISTA steps `x+ = argmin over the box of (z - v)^T B (z - v)` with
//! `v = y - gain B^-1 g` (the prox of the box in the metric `B`). Its
//! convergence bound holds where `B` majorises the reduced problem's
//! Hessian in per-pixel units; the reduced Hessian is no larger than the
//! rear block `2/V H_rr` (eliminating the front subtracts a positive
//! semi-definite term), so a `B >= 2/V H_rr` serves every front clamp
//! pattern. Three metrics:
//!
//! - [`Diagonal`]: each rear pixel's own row sum of the rear block. It
//!   majorises by the Schur test, and the prox is a clamp. Any number of
//!   rear layers.
//! - [`FrontAware`]: for one rear layer close behind the front, each
//!   rear pixel's bound on the reduced Hessian of the front's clamp
//!   pattern at the evaluated point: where every front pixel that sees
//!   it is free, the parallax's curvature alone (the row sum's twentieth
//!   on `dual-lcd`).
//! - [`Blocks`]: for two rear layers, each pixel's own 2x2 block of
//!   `2/V H_rr` (the pair of its two rear layers), scaled by the largest
//!   eigenvalue of the block-scaled rear Hessian so that it majorises. The
//!   two rear layers at a pixel are strongly coupled (the parallax of one
//!   is what the other compensates), which the diagonal metric cannot
//!   see; the prox is an exact two-variable box problem per pixel
//!   ([`box_prox2`]). It takes about a quarter fewer iterations
//!   (`docs/solver.md`, "The block metric").
//!
//! `H_rr` does not depend on the target, only on the display's stencils
//! and the frame size, so both metrics are formed once per solve (the
//! block metric's scale once per process and proxy frame), and rows
//! with equal y factors share one row of values (all the interior rows
//! do): a metric costs a few rows, not an image.

use super::Bounds;
use crate::banded::Separable;
use crate::model::Geometry;
use crate::projector::NormalOperator;
use serde::{Deserialize, Serialize};

/// The metric FISTA steps in ([`super::params::SolverParams::metric`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepMetric {
    /// The pixels' own 2x2 blocks of the rear Hessian, scaled to majorise
    /// it, for stacks of three layers (two rear); for two layers the
    /// front-aware diagonal ([`FrontAware`]) where the parallax is small
    /// enough for it to pay; the row sums otherwise.
    #[default]
    Blocks,
    /// Each rear pixel's own row sum of the rear Hessian.
    RowSums,
}

/// The metric of one solve.
#[derive(Debug, Clone)]
pub(crate) enum Metric {
    Diagonal(Diagonal),
    Blocks(Blocks),
    FrontAware(FrontAware),
}

impl Metric {
    /// The metric `kind` of the rear block of `op` with `diagonal[k]` added
    /// to plane `k`'s diagonal (a temporal term's `V W`,
    /// [`super::problem::Problem::diagonal`]).
    pub(crate) fn new(op: &NormalOperator, diagonal: &[f64], kind: StepMetric) -> Self {
        match (kind, op.geometry.num_layers()) {
            (StepMetric::Blocks, 3) => Self::Blocks(Blocks::new(op, diagonal)),
            (StepMetric::Blocks, 2) => match FrontAware::new(op, diagonal) {
                Some(m) => Self::FrontAware(m),
                None => Self::Diagonal(Diagonal::new(op, diagonal)),
            },
            _ => Self::Diagonal(Diagonal::new(op, diagonal)),
        }
    }

    /// Rear layer `k`'s steps and curvature bounds along image row `j`,
    /// for the metrics that are fixed rows (`None`: the block metric, and
    /// the front-aware one, which the sweep forms row by row).
    #[inline]
    pub(crate) fn diagonal_row(&self, k: usize, j: usize) -> Option<(&[f64], &[f64])> {
        match self {
            Self::Diagonal(m) => Some(m.row(k, j)),
            Self::FrontAware(_) | Self::Blocks(_) => None,
        }
    }
}

/// The diagonal metric: for rear layer `k` (`0` is the first rear layer)
/// and pixel `p`, the curvature bound
/// `c_p = 1.01 * 2/V * sum_{l>=1} (H_kl 1)_p` and the step `1 / c_p`.
///
/// The rear block has no negative entries, so by the Schur test
/// (`D^(1/2) A D^(1/2)` has the positive eigenvector `D^(-1/2) 1` with
/// eigenvalue 1) the scaled Hessian's spectrum lies in `[0, 1]`, and the
/// projection onto the box stays a clamp. Away from the borders every
/// block row sums to `V`, so the step is `1 / (2 (L - 1))` there. A scalar
/// step would come from a bound on the largest eigenvalue, which the
/// clamp-to-edge borders of the deepest layers raise (3 layers: 122
/// against an interior row sum of 98), so every interior pixel would step
/// shorter than it can (`docs/solver.md`). The blocks are separable, so
/// `(H_kl 1)_(i, j) = (Mx_kl 1)_i (My_kl 1)_j`.
#[derive(Debug, Clone)]
pub(crate) struct Diagonal {
    /// Per rear layer: its distinct rows of `(step, curvature)`.
    rows: Vec<Vec<(Vec<f64>, Vec<f64>)>>,
    /// Per rear layer and image row: the index into `rows`.
    row_of: Vec<Vec<usize>>,
}

impl Diagonal {
    /// The metric of a rear block with `diagonal[k]` added to plane `k`'s
    /// diagonal: its row sums grow by it, and the Schur test holds as
    /// before.
    pub(crate) fn new(op: &NormalOperator, diagonal: &[f64]) -> Self {
        let g = &op.geometry;
        let (w, h) = (g.width, g.height);
        let nl = g.num_layers();
        let scale = 1.01 * 2.0 / g.num_views() as f64;
        let mut rows = Vec::new();
        let mut row_of = Vec::new();
        for (k, &extra) in diagonal.iter().enumerate().take(nl).skip(1) {
            let rx: Vec<Vec<f64>> = (1..nl).map(|l| op.h[k][l].x.row_sums()).collect();
            let ry: Vec<Vec<f64>> = (1..nl).map(|l| op.h[k][l].y.row_sums()).collect();
            let mut layer_rows: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
            let mut keys: Vec<Vec<u64>> = Vec::new();
            let mut of = Vec::with_capacity(h);
            for j in 0..h {
                let key: Vec<u64> = ry.iter().map(|r| r[j].to_bits()).collect();
                let idx = match keys.iter().position(|k| *k == key) {
                    Some(i) => i,
                    None => {
                        let curv: Vec<f64> = (0..w)
                            .map(|i| {
                                scale
                                    * (rx.iter().zip(&ry).map(|(x, y)| x[i] * y[j]).sum::<f64>()
                                        + extra)
                            })
                            .collect();
                        // A pixel no view samples has no gradient: it stays.
                        let step = curv
                            .iter()
                            .map(|&c| if c > 0.0 { 1.0 / c } else { 0.0 })
                            .collect();
                        layer_rows.push((step, curv));
                        keys.push(key);
                        layer_rows.len() - 1
                    }
                };
                of.push(idx);
            }
            rows.push(layer_rows);
            row_of.push(of);
        }
        Self { rows, row_of }
    }

    /// Rear layer `k`'s steps and curvature bounds along image row `j`.
    #[inline]
    pub(crate) fn row(&self, k: usize, j: usize) -> (&[f64], &[f64]) {
        let (s, c) = &self.rows[k][self.row_of[k][j]];
        (s, c)
    }
}

/// Sweeps in a row that must find a front pixel inside its bounds before
/// [`FrontAware`] counts it free.
pub const FREE_SWEEPS: u8 = 5;

/// How much further, at least, a rear pixel behind free front pixels must
/// step in [`FrontAware`] than in the row sums for the solve to use it.
pub const FREE_STEP_RATIO: f64 = 4.0;

/// The most times [`FrontAware`] doubles a front pixel's wait
/// (`5 * 2^5 = 160` sweeps).
pub const MAX_STRIKES: u16 = 5;

/// The front-aware diagonal metric of a stack's single rear layer.
///
/// On a pattern of free front pixels `Pi` (1 where the eliminated front
/// is inside its bounds) the reduced Hessian is
/// `2/V [sum_v S_v^T (I - Pi) S_v + sum_v (S_v - S)^T Pi (S_v - S)]`,
/// `S` the views' mean shift. The first term has no negative entries, so
/// its row sums `H_10 (1 - Pi)` majorise it (the Schur test), and they are
/// at most `H_10 1` (the row sums of [`Diagonal`]) where any front pixel
/// a rear pixel is seen through is clamped, else 0. The second is below
/// `Q = sum_v (S_v - S)^T (S_v - S) = H_11 - H_10 H_01 / V`, which its
/// absolute row sums majorise (Gershgorin). So
/// `c_p = 1.01 * 2/V * ((H_10 1)_p [any clamped] + sum_q |Q_pq| + d)`
/// majorises the reduced Hessian on that pattern. Behind free front
/// pixels it is the parallax alone: on `dual-lcd` (0.2 px at the cone's
/// edge) `sum_q |Q_pq|` is 2.2-2.8 against the row sum's `V = 49`, so
/// such a rear pixel steps about 20 times further than in the row sums,
/// which bound every pattern.
///
/// The pattern is the front's at the point the sweep evaluates, with
/// hysteresis ([`FrontAware::counts_clamped`]): a front pixel found at a
/// bound counts clamped in that same sweep, and free only after
/// [`FREE_SWEEPS`] sweeps in a row found it free, so that the pixels the
/// steps move across a bound keep the clamped curvature. The metric
/// majorises the Hessian of the pattern at the evaluated point, not of
/// every pattern a step reaches; FISTA's restarts and stall rule hold the
/// rest, and the stop's certificate does not depend on the metric.
#[derive(Debug, Clone)]
pub(crate) struct FrontAware {
    /// Per distinct row: the steps and curvature bounds behind clamped
    /// front pixels and behind free ones.
    clamped: Vec<(Vec<f64>, Vec<f64>)>,
    free: Vec<(Vec<f64>, Vec<f64>)>,
    /// Each image row's index into both.
    row_of: Vec<usize>,
    /// The reach of `H_10` (the front pixels a rear pixel is seen
    /// through) along x and y.
    pub(crate) reach: (usize, usize),
}

impl FrontAware {
    /// The metric of `op`'s single rear layer with `diagonal[1]` added to
    /// its diagonal, where it pays: where `sum_q |Q_pq| + d` is at most
    /// [`FREE_STEP_RATIO`]`^-1` of the row sums plus `d` everywhere (else
    /// `None`: with a wide parallax `Q` is as large as the row sums, and
    /// a strong temporal term's `d` outweighs both, so the row-sum metric
    /// steps about as far).
    pub(crate) fn new(op: &NormalOperator, diagonal: &[f64]) -> Option<Self> {
        let g = &op.geometry;
        assert_eq!(
            g.num_layers(),
            2,
            "the front-aware metric is for one rear layer"
        );
        let (w, h) = (g.width, g.height);
        let nv = g.num_views() as f64;
        let (h10, h11, h01) = (&op.h[1][0], &op.h[1][1], &op.h[0][1]);
        let (q_rows, q_row_of) = q_row_sums(h11, h10, h01, nv, w, h);
        let (sx, sy) = (h10.x.row_sums(), h10.y.row_sums());
        let max = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, f64::max);
        let min = |v: &mut dyn Iterator<Item = f64>| v.fold(f64::INFINITY, f64::min);
        let q_max = max(&mut q_rows.iter().flatten().copied());
        let row_sum_min = min(&mut sx.iter().copied()) * min(&mut sy.iter().copied());
        log::debug!(
            "front-aware metric at {w}x{h}: sum |Q| up to {q_max:.4} against row sums from {row_sum_min:.4}"
        );
        let d = diagonal[1];
        if (q_max + d) * FREE_STEP_RATIO > row_sum_min + d {
            return None;
        }
        let scale = 1.01 * 2.0 / nv;
        let steps = |curv: Vec<f64>| -> (Vec<f64>, Vec<f64>) {
            // A pixel no view samples has no gradient: it stays.
            let step = curv
                .iter()
                .map(|&c| if c > 0.0 { 1.0 / c } else { 0.0 })
                .collect();
            (step, curv)
        };
        let (mut clamped, mut free, mut row_of) = (Vec::new(), Vec::new(), Vec::with_capacity(h));
        let mut keys: Vec<(usize, u64)> = Vec::new();
        for (j, &qj) in q_row_of.iter().enumerate() {
            let key = (qj, sy[j].to_bits());
            let idx = match keys.iter().position(|k| *k == key) {
                Some(i) => i,
                None => {
                    let q = &q_rows[qj];
                    clamped.push(steps(
                        (0..w).map(|i| scale * (sx[i] * sy[j] + q[i] + d)).collect(),
                    ));
                    free.push(steps((0..w).map(|i| scale * (q[i] + d)).collect()));
                    keys.push(key);
                    keys.len() - 1
                }
            };
            row_of.push(idx);
        }
        Some(Self {
            clamped,
            free,
            row_of,
            reach: (h10.x.half(), h10.y.half()),
        })
    }

    /// A front pixel's state after a sweep found its value `a`, from its
    /// state before (low byte: the sweeps in a row that found it free;
    /// high byte: how often a pixel counted free was then found at a
    /// bound), and whether it counts clamped. It counts free after
    /// `FREE_SWEEPS * 2^strikes` free sweeps in a row (strikes up to
    /// [`MAX_STRIKES`]), so a pixel that the long steps keep carrying
    /// across its bound waits longer each time and in the end keeps the
    /// clamped curvature: without that, such pixels cycle (clamped, free,
    /// stepped across, clamped) and the momentum restarts every few
    /// iterations.
    #[inline]
    pub(crate) fn counts_clamped(state: u16, a: f64, bound: Bounds) -> (u16, bool) {
        let (count, strikes) = (state & 0xff, state >> 8);
        let need = |strikes: u16| u16::from(FREE_SWEEPS) << strikes;
        let (count, strikes) = if a > bound.lo && a < bound.hi {
            ((count + 1).min(0xff), strikes)
        } else if count >= need(strikes) {
            (0, (strikes + 1).min(MAX_STRIKES))
        } else {
            (0, strikes)
        };
        ((strikes << 8) | count, count < need(strikes))
    }

    /// Image row `j`'s steps and curvature bounds behind clamped and
    /// behind free front pixels.
    #[inline]
    #[allow(clippy::type_complexity)]
    pub(crate) fn row(&self, j: usize) -> ((&[f64], &[f64]), (&[f64], &[f64])) {
        let r = self.row_of[j];
        let ((cs, cc), (fs, fc)) = (&self.clamped[r], &self.free[r]);
        ((cs, cc), (fs, fc))
    }
}

/// `sum_q |Q_pq|` for `Q = H_11 - H_10 H_01 / V`, each factor separable:
/// `Q_pq = H11x_ii' H11y_jj' - Nx_ii' Ny_jj' / V` with `N = H_10 H_01`
/// along each axis. Rows with equal y factors share one row of values.
fn q_row_sums(
    h11: &Separable,
    h10: &Separable,
    h01: &Separable,
    nv: f64,
    w: usize,
    h: usize,
) -> (Vec<Vec<f64>>, Vec<usize>) {
    // N = H_10 H_01 along one axis, as dense bands: n[i][d + half].
    let product = |a: &crate::banded::Banded, b: &crate::banded::Banded, n: usize| {
        let half = a.half() + b.half();
        (0..n)
            .map(|i| {
                (0..=2 * half)
                    .map(|d| {
                        let Some(c) = (i + d).checked_sub(half).filter(|&c| c < n) else {
                            return 0.0;
                        };
                        let m0 = i.saturating_sub(a.half());
                        let m1 = (i + a.half() + 1).min(n);
                        (m0..m1).map(|m| a.get(i, m) * b.get(m, c)).sum()
                    })
                    .collect::<Vec<f64>>()
            })
            .collect::<Vec<_>>()
    };
    let nx = product(&h10.x, &h01.x, w);
    let ny = product(&h10.y, &h01.y, h);
    let half_x = h10.x.half() + h01.x.half();
    let half_y = h10.y.half() + h01.y.half();
    let reach_x = half_x.max(h11.x.half());
    let reach_y = half_y.max(h11.y.half());
    let band = |n: &[Vec<f64>], half: usize, i: usize, c: usize| -> f64 {
        (c + half)
            .checked_sub(i)
            .and_then(|d| n[i].get(d))
            .copied()
            .unwrap_or(0.0)
    };
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut keys: Vec<Vec<u64>> = Vec::new();
    let mut row_of = Vec::with_capacity(h);
    for j in 0..h {
        let js = j.saturating_sub(reach_y)..(j + reach_y + 1).min(h);
        let ys: Vec<(f64, f64)> = js
            .clone()
            .map(|c| (h11.y.get(j, c), band(&ny, half_y, j, c)))
            .collect();
        let key: Vec<u64> = ys
            .iter()
            .flat_map(|&(a, b)| [a.to_bits(), b.to_bits()])
            .chain([js.start.abs_diff(j) as u64])
            .collect();
        let idx = match keys.iter().position(|k| *k == key) {
            Some(i) => i,
            None => {
                let row = (0..w)
                    .map(|i| {
                        let is = i.saturating_sub(reach_x)..(i + reach_x + 1).min(w);
                        is.map(|c| {
                            let (ax, bx) = (h11.x.get(i, c), band(&nx, half_x, i, c));
                            ys.iter()
                                .map(|&(ay, by)| (ax * ay - bx * by / nv).abs())
                                .sum::<f64>()
                        })
                        .sum()
                    })
                    .collect();
                rows.push(row);
                keys.push(key);
                rows.len() - 1
            }
        };
        row_of.push(idx);
    }
    (rows, row_of)
}

/// The side of the proxy frame on which [`Blocks`] measures its scale
/// (sixteen times the largest shift where that is more).
pub const PROXY_SIDE: usize = 96;

/// Lanczos steps of the scale's eigenvalue estimate.
const LANCZOS_STEPS: usize = 40;

/// The block metric's margin over the measured largest eigenvalue (as the
/// diagonal metric's 1.01 over its bound).
pub const BLOCK_MARGIN: f64 = 1.02;

/// One pixel's block of the metric: `B = [[m11, m12], [m12, m22]]` in
/// per-pixel gradient units, its inverse `[[i11, i12], [i12, i22]]`, and the
/// conditional-minimiser slopes `r1 = m12 / m22`, `r2 = m12 / m11`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PixelBlock {
    pub m11: f64,
    pub m12: f64,
    pub m22: f64,
    pub i11: f64,
    pub i12: f64,
    pub i22: f64,
    pub r1: f64,
    pub r2: f64,
}

impl PixelBlock {
    /// The block of the symmetric `[[a, b], [b, c]]`. A block that is not
    /// positive definite (a pixel that no view samples) drops its coupling
    /// and steps each of its layers by its own diagonal, not at all where
    /// that is zero.
    fn of(a: f64, b: f64, c: f64) -> Self {
        let det = a * c - b * b;
        if a > 0.0 && c > 0.0 && det > 1e-12 * a * c {
            Self {
                m11: a,
                m12: b,
                m22: c,
                i11: c / det,
                i12: -b / det,
                i22: a / det,
                r1: b / c,
                r2: b / a,
            }
        } else {
            let inv = |v: f64| if v > 0.0 { 1.0 / v } else { 0.0 };
            Self {
                m11: a.max(0.0),
                m12: 0.0,
                m22: c.max(0.0),
                i11: inv(a),
                i12: 0.0,
                i22: inv(c),
                r1: 0.0,
                r2: 0.0,
            }
        }
    }
}

/// The block metric of two rear layers: per pixel the 2x2 block
/// `M_p = 2/V [[H_11, H_12], [H_12, H_22]]_(p, p)` (plus a temporal term's
/// diagonal), times `s = BLOCK_MARGIN * lambda_max(M^(-1/2) 2/V H_rr
/// M^(-1/2))`, so that `B = s M >= 2/V H_rr`.
///
/// The diagonal entries of a separable block are products of its axes'
/// diagonals, `H_kl[(i, j), (i, j)] = Mx_kl[i, i] My_kl[j, j]`. The scale is
/// measured by Lanczos on a proxy frame of the same display (the same
/// shifts in pixels) at most [`proxy_side`] pixels a side: the spectrum's
/// top comes from the interior stencil's symbol and from the borders'
/// clamp-to-edge rows, both of which the proxy holds, so it costs the same
/// whatever the frame size (tested against the whole frame).
#[derive(Debug, Clone)]
pub(crate) struct Blocks {
    /// Distinct rows of pixel blocks.
    rows: Vec<BlockRow>,
    /// Per image row: the index into `rows`.
    row_of: Vec<usize>,
    /// `s / BLOCK_MARGIN`: the measured largest eigenvalue.
    #[cfg_attr(not(test), allow(dead_code))]
    pub(crate) lambda: f64,
}

/// The unscaled own blocks `(a, b, c)` of rows `0..h` of a two-rear-layer
/// operator: distinct rows and the row index of each image row.
#[allow(clippy::type_complexity)]
fn own_blocks(op: &NormalOperator, diagonal: &[f64]) -> (Vec<Vec<(f64, f64, f64)>>, Vec<usize>) {
    let g = &op.geometry;
    let (w, h) = (g.width, g.height);
    let axis = |k: usize, l: usize| -> (Vec<f64>, Vec<f64>) {
        let s = &op.h[k][l];
        (
            (0..w).map(|i| s.x.get(i, i)).collect(),
            (0..h).map(|j| s.y.get(j, j)).collect(),
        )
    };
    let (x11, y11) = axis(1, 1);
    let (x12, y12) = axis(1, 2);
    let (x22, y22) = axis(2, 2);
    let (d1, d2) = (diagonal[1], diagonal[2]);
    let mut rows: Vec<Vec<(f64, f64, f64)>> = Vec::new();
    let mut keys: Vec<[u64; 3]> = Vec::new();
    let mut row_of = Vec::with_capacity(h);
    for j in 0..h {
        let key = [y11[j].to_bits(), y12[j].to_bits(), y22[j].to_bits()];
        let idx = match keys.iter().position(|k| *k == key) {
            Some(i) => i,
            None => {
                rows.push(
                    (0..w)
                        .map(|i| (x11[i] * y11[j] + d1, x12[i] * y12[j], x22[i] * y22[j] + d2))
                        .collect(),
                );
                keys.push(key);
                rows.len() - 1
            }
        };
        row_of.push(idx);
    }
    (rows, row_of)
}

impl Blocks {
    pub(crate) fn new(op: &NormalOperator, diagonal: &[f64]) -> Self {
        let g = &op.geometry;
        assert_eq!(g.num_layers(), 3, "the block metric is for two rear layers");
        let lambda = proxy_lambda_max(&proxy_geometry(g), diagonal);
        log::debug!(
            "block metric at {}x{}: scale {lambda:.4} x {BLOCK_MARGIN} of the own blocks",
            g.width,
            g.height
        );
        let s = BLOCK_MARGIN * lambda * 2.0 / g.num_views() as f64;
        let (own, row_of) = own_blocks(op, diagonal);
        let rows = own
            .iter()
            .map(|r| {
                BlockRow::of(
                    r.iter()
                        .map(|&(a, b, c)| PixelBlock::of(s * a, s * b, s * c))
                        .collect(),
                )
            })
            .collect();
        Self {
            rows,
            row_of,
            lambda,
        }
    }

    /// The pixel blocks along image row `j`.
    #[inline]
    pub(crate) fn row(&self, j: usize) -> &BlockRow {
        &self.rows[self.row_of[j]]
    }
}

/// One row of pixel blocks, one array per coefficient (so that the step's
/// lanes load them as vectors), and the range of pixels where every block
/// is the row's middle one: away from the left and right borders the x
/// stencils are shift invariant, so a row's blocks differ only within a
/// few pixels of its ends, and the step reads the arrays only there (at
/// 3840 pixels a row of arrays is 240 KiB, which with the sweep's rows
/// would not stay in a core's cache).
#[derive(Debug, Clone)]
pub(crate) struct BlockRow {
    pub m11: Vec<f64>,
    pub m12: Vec<f64>,
    pub m22: Vec<f64>,
    pub i11: Vec<f64>,
    pub i12: Vec<f64>,
    pub i22: Vec<f64>,
    pub r1: Vec<f64>,
    pub r2: Vec<f64>,
    /// Pixels `interior.0..interior.1` all have the block `uniform`.
    pub interior: (usize, usize),
    pub uniform: PixelBlock,
}

impl BlockRow {
    fn of(blocks: Vec<PixelBlock>) -> Self {
        let get = |f: fn(&PixelBlock) -> f64| blocks.iter().map(f).collect();
        let n = blocks.len();
        let mid = n / 2;
        let (mut lo, mut hi) = (mid, mid.min(n));
        let uniform = blocks
            .get(mid)
            .copied()
            .unwrap_or(PixelBlock::of(0.0, 0.0, 0.0));
        let same = |b: &PixelBlock| {
            [b.m11, b.m12, b.m22, b.i11, b.i12, b.i22, b.r1, b.r2].map(f64::to_bits)
                == [
                    uniform.m11,
                    uniform.m12,
                    uniform.m22,
                    uniform.i11,
                    uniform.i12,
                    uniform.i22,
                    uniform.r1,
                    uniform.r2,
                ]
                .map(f64::to_bits)
        };
        if n > 0 {
            hi = mid + 1;
            while lo > 0 && same(&blocks[lo - 1]) {
                lo -= 1;
            }
            while hi < n && same(&blocks[hi]) {
                hi += 1;
            }
        }
        Self {
            m11: get(|b| b.m11),
            m12: get(|b| b.m12),
            m22: get(|b| b.m22),
            i11: get(|b| b.i11),
            i12: get(|b| b.i12),
            i22: get(|b| b.i22),
            r1: get(|b| b.r1),
            r2: get(|b| b.r2),
            interior: (lo, hi),
            uniform,
        }
    }

    /// Pixel `i`'s block.
    #[cfg_attr(not(test), allow(dead_code))]
    #[inline(always)]
    pub(crate) fn pixel(&self, i: usize) -> PixelBlock {
        self.view().at(i)
    }

    /// The row as slices.
    pub(crate) fn view(&self) -> BlockSlice<'_> {
        BlockSlice {
            c: [
                &self.m11, &self.m12, &self.m22, &self.i11, &self.i12, &self.i22, &self.r1,
                &self.r2,
            ],
        }
    }
}

/// Pixel blocks as one slice per coefficient (`m11, m12, m22, i11, i12,
/// i22, r1, r2`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockSlice<'a> {
    c: [&'a [f64]; 8],
}

/// Where a run of pixels takes its blocks from: one block for all of them
/// ([`PixelBlock`] itself) or one each ([`BlockSlice`]).
pub(crate) trait BlockSource: Copy {
    /// Pixel `i`'s block.
    fn at(&self, i: usize) -> PixelBlock;
    /// The pixels `a..b`.
    fn range(self, a: usize, b: usize) -> Self;
}

impl BlockSource for PixelBlock {
    #[inline(always)]
    fn at(&self, _: usize) -> PixelBlock {
        *self
    }
    #[inline(always)]
    fn range(self, _: usize, _: usize) -> Self {
        self
    }
}

impl BlockSource for BlockSlice<'_> {
    #[inline(always)]
    fn at(&self, i: usize) -> PixelBlock {
        let c = &self.c;
        PixelBlock {
            m11: c[0][i],
            m12: c[1][i],
            m22: c[2][i],
            i11: c[3][i],
            i12: c[4][i],
            i22: c[5][i],
            r1: c[6][i],
            r2: c[7][i],
        }
    }
    #[inline(always)]
    fn range(self, a: usize, b: usize) -> Self {
        Self {
            c: self.c.map(|s| &s[a..b]),
        }
    }
}

/// The geometry of the proxy frame: the same shifts, at most
/// [`proxy_side`] pixels a side.
fn proxy_geometry(g: &Geometry) -> Geometry {
    let side = proxy_side(g);
    Geometry {
        width: g.width.min(side),
        height: g.height.min(side),
        ..g.clone()
    }
}

/// The proxy frame's side: [`PROXY_SIDE`], or for deep stacks sixteen
/// times the largest shift in pixels, so that the proxy's interior is
/// always many stencils wide.
pub(crate) fn proxy_side(g: &Geometry) -> usize {
    let shift = g
        .shifts_px
        .iter()
        .flatten()
        .fold(0.0f64, |m, s| m.max(s.abs()));
    PROXY_SIDE.max((16.0 * shift).ceil() as usize)
}

/// [`block_scaled_lambda_max`] of a proxy frame, computed once per process
/// for each proxy geometry and diagonal (a sequence's frames and a sweep's
/// values solve the same display again and again): the same value, so
/// the same bits, whichever solve computes it first.
fn proxy_lambda_max(g: &Geometry, diagonal: &[f64]) -> f64 {
    use std::sync::{Mutex, OnceLock};
    type Key = (usize, usize, Vec<u64>);
    static CACHE: OnceLock<Mutex<Vec<(Key, f64)>>> = OnceLock::new();
    let key: Key = (
        g.width,
        g.height,
        g.shifts_px
            .iter()
            .flatten()
            .chain(diagonal)
            .map(|v| v.to_bits())
            .collect(),
    );
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    if let Some(&(_, l)) = cache.lock().unwrap().iter().find(|(k, _)| *k == key) {
        return l;
    }
    let l = block_scaled_lambda_max(g, diagonal);
    let mut c = cache.lock().unwrap();
    if c.len() >= 64 {
        c.remove(0);
    }
    c.push((key, l));
    l
}

/// `lambda_max(M^(-1/2) (H_rr + D) M^(-1/2))` on the frame `g` with its own
/// pixel blocks `M` (the `2/V` cancels), by Lanczos with full
/// reorthogonalisation from a fixed start: deterministic, and within
/// rounding of the top eigenvalue once the Krylov space holds it (the
/// extreme Ritz values converge first).
pub(crate) fn block_scaled_lambda_max(g: &Geometry, diagonal: &[f64]) -> f64 {
    let op = NormalOperator::new(g.clone());
    let np = g.num_pixels();
    let (own, row_of) = own_blocks(&op, diagonal);
    let w = g.width;
    // Per pixel, M^(-1/2) = t (M + s I)^(-1) with s = sqrt(det M),
    // t = sqrt(tr M + 2 s) (the square root of a 2x2 SPD matrix is
    // (M + s I) / t).
    let inv_sqrt: Vec<[f64; 3]> = (0..np)
        .map(|p| {
            let (a, b, c) = own[row_of[p / w]][p % w];
            let det = a * c - b * b;
            if !(a > 0.0 && c > 0.0 && det > 1e-12 * a * c) {
                let r = |v: f64| if v > 0.0 { v.sqrt().recip() } else { 0.0 };
                return [r(a), 0.0, r(c)];
            }
            let s = det.sqrt();
            let t = (a + c + 2.0 * s).sqrt();
            let (a1, c1) = (a + s, c + s);
            let d1 = a1 * c1 - b * b;
            [t * c1 / d1, -t * b / d1, t * a1 / d1]
        })
        .collect();
    let scale = |v: &[f64]| -> Vec<f64> {
        let mut out = vec![0.0; 2 * np];
        for (p, m) in inv_sqrt.iter().enumerate() {
            let (v1, v2) = (v[p], v[np + p]);
            out[p] = m[0] * v1 + m[1] * v2;
            out[np + p] = m[1] * v1 + m[2] * v2;
        }
        out
    };
    let apply = |v: &[f64]| -> Vec<f64> {
        let u = scale(v);
        let mut hu = vec![0.0; 2 * np];
        for k in 0..2 {
            let dst = &mut hu[k * np..(k + 1) * np];
            for l in 0..2 {
                op.h[k + 1][l + 1].mul_add(&u[l * np..(l + 1) * np], dst);
            }
            for (o, &x) in dst.iter_mut().zip(&u[k * np..(k + 1) * np]) {
                *o += diagonal[k + 1] * x;
            }
        }
        scale(&hu)
    };
    lanczos_lambda_max(2 * np, apply)
}

/// The largest eigenvalue of the symmetric operator `apply` on vectors of
/// length `n`: the top Ritz value of [`LANCZOS_STEPS`] (at most `n`)
/// Lanczos steps with full reorthogonalisation, from a fixed start.
fn lanczos_lambda_max(n: usize, apply: impl Fn(&[f64]) -> Vec<f64>) -> f64 {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let m = LANCZOS_STEPS.min(n);
    let mut q: Vec<f64> = (0..n)
        .map(|i| 1.0 + 0.37 * ((i * 7919) % 13) as f64)
        .collect();
    let norm = dot(&q, &q).sqrt();
    q.iter_mut().for_each(|x| *x /= norm);
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(m);
    let (mut alpha, mut beta) = (Vec::with_capacity(m), Vec::with_capacity(m));
    for _ in 0..m {
        let mut r = apply(&q);
        let a = dot(&q, &r);
        basis.push(q);
        // Full reorthogonalisation against the basis (the top Ritz value
        // needs no more: lost orthogonality would only repeat it).
        for b in &basis {
            let c = dot(b, &r);
            r.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
        }
        alpha.push(a);
        let b = dot(&r, &r).sqrt();
        if b <= 1e-12 * a.abs().max(1e-300) {
            break;
        }
        beta.push(b);
        q = r.into_iter().map(|x| x / b).collect();
    }
    let k = alpha.len();
    let t = nalgebra::DMatrix::from_fn(k, k, |i, j| {
        if i == j {
            alpha[i]
        } else if i + 1 == j || j + 1 == i {
            beta[i.min(j)]
        } else {
            0.0
        }
    });
    t.symmetric_eigenvalues().max()
}

/// The exact minimiser over the box `[lo, hi]` (per coordinate; `lo = hi`
/// holds a coordinate) of `(z - v)^T B (z - v)` for the pixel block `B`.
///
/// Where `v` lies outside the box, the minimiser lies on the edge of a
/// bound that `v` violates: at a minimiser on no such edge, every active
/// bound is one that `v` satisfies, so a short step towards `v` stays in
/// the box and lowers the (strictly convex) quadratic. Each coordinate
/// violates at most one of its bounds, `c_i = clamp(v_i)`, and on the edge
/// `z_1 = c_1` the minimiser is the conditional one,
/// `z_2 = clamp(v_2 - (m12 / m22) (c_1 - v_1))` (likewise for `z_2 = c_2`).
/// So the answer is the better of those two candidates: where a
/// coordinate violates nothing its candidate is still a point of the box
/// (and inside the box both are `v`). Ties go to the first. Branch free,
/// so that the step's loop vectorises.
#[inline(always)]
pub(crate) fn box_prox2(v: [f64; 2], b: &PixelBlock, lo: [f64; 2], hi: [f64; 2]) -> [f64; 2] {
    let [v1, v2] = v;
    let clamp = |x: f64, lo: f64, hi: f64| {
        let t = if x < lo { lo } else { x };
        if t > hi {
            hi
        } else {
            t
        }
    };
    let q = |z1: f64, z2: f64| {
        let (d1, d2) = (z1 - v1, z2 - v2);
        b.m11 * d1 * d1 + 2.0 * b.m12 * d1 * d2 + b.m22 * d2 * d2
    };
    let (c1, c2) = (clamp(v1, lo[0], hi[0]), clamp(v2, lo[1], hi[1]));
    let a2 = clamp(v2 - b.r1 * (c1 - v1), lo[1], hi[1]);
    let b1 = clamp(v1 - b.r2 * (c2 - v2), lo[0], hi[0]);
    if q(b1, c2) < q(c1, a2) {
        [b1, c2]
    } else {
        [c1, a2]
    }
}

/// One pixel's step in the block metric: `v = y - gain B^-1 g`, then
/// [`box_prox2`] of `v` over `[lo, hi]`.
#[inline(always)]
pub(crate) fn block_step(
    g: [f64; 2],
    y: [f64; 2],
    b: &PixelBlock,
    lo: [f64; 2],
    hi: [f64; 2],
    gain: f64,
) -> [f64; 2] {
    let v = [
        y[0] - gain * (b.i11 * g[0] + b.i12 * g[1]),
        y[1] - gain * (b.i12 * g[0] + b.i22 * g[1]),
    ];
    box_prox2(v, b, lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::{DisplayFile, DisplayOverrides};

    fn block(a: f64, b: f64, c: f64) -> PixelBlock {
        PixelBlock::of(a, b, c)
    }

    /// [`box_prox2`] against the KKT conditions of the box problem and
    /// against a fine grid search, on blocks from weakly to strongly
    /// coupled (either sign), points inside, beside and diagonal to the
    /// box, and held (degenerate) intervals.
    #[test]
    fn box_prox_is_the_exact_minimiser() {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut on_boundary = 0;
        for case in 0..4000 {
            let (a, c) = (0.2 + 3.0 * rnd(), 0.2 + 3.0 * rnd());
            let rho = 0.98 * (2.0 * rnd() - 1.0);
            let b = block(a, rho * (a * c).sqrt(), c);
            let lo = [-1.0 + rnd(), 0.5 * rnd()];
            let mut hi = [lo[0] + 0.1 + 2.0 * rnd(), lo[1] + 0.1 + 2.0 * rnd()];
            let v = [-3.0 + 6.0 * rnd(), -3.0 + 6.0 * rnd()];
            let mut lo = lo;
            if case % 7 == 0 {
                // Coordinate 0 held at a point of its interval.
                lo[0] = lo[0] + 0.3 * (hi[0] - lo[0]);
                hi[0] = lo[0];
            }
            let z = box_prox2(v, &b, lo, hi);
            for i in 0..2 {
                assert!(z[i] >= lo[i] && z[i] <= hi[i], "case {case}: {z:?} outside");
            }
            // Gradient of the quadratic at z, over 2.
            let gz = [
                b.m11 * (z[0] - v[0]) + b.m12 * (z[1] - v[1]),
                b.m12 * (z[0] - v[0]) + b.m22 * (z[1] - v[1]),
            ];
            for i in 0..2 {
                let tol = 1e-12 * (1.0 + gz[i].abs());
                if lo[i] == hi[i] {
                    continue;
                }
                if z[i] > lo[i] && z[i] < hi[i] {
                    assert!(
                        gz[i].abs() <= 1e-10,
                        "case {case}: free coordinate {i} gradient {}",
                        gz[i]
                    );
                } else if z[i] == lo[i] {
                    assert!(gz[i] >= -tol, "case {case}: at lo, gradient {}", gz[i]);
                    on_boundary += 1;
                } else {
                    assert!(gz[i] <= tol, "case {case}: at hi, gradient {}", gz[i]);
                    on_boundary += 1;
                }
            }
            // No grid point of the box does better.
            let q = |z1: f64, z2: f64| {
                let (d1, d2) = (z1 - v[0], z2 - v[1]);
                b.m11 * d1 * d1 + 2.0 * b.m12 * d1 * d2 + b.m22 * d2 * d2
            };
            let qz = q(z[0], z[1]);
            if case % 40 == 0 {
                let n = 200;
                for s in 0..=n {
                    for t in 0..=n {
                        let z1 = lo[0] + (hi[0] - lo[0]) * s as f64 / n as f64;
                        let z2 = lo[1] + (hi[1] - lo[1]) * t as f64 / n as f64;
                        assert!(q(z1, z2) >= qz - 1e-12, "case {case}: grid beats the prox");
                    }
                }
            }
        }
        assert!(
            on_boundary > 2000,
            "the cases reach the bounds: {on_boundary}"
        );
        // Inside: the point itself.
        let b = block(1.0, 0.5, 1.0);
        assert_eq!(
            box_prox2([0.2, 0.3], &b, [0.0, 0.0], [1.0, 1.0]),
            [0.2, 0.3]
        );
    }

    /// With one coordinate held, the step is the other coordinate's own
    /// step in its diagonal entry (`y - gain g / m`, clamped): what FISTA
    /// restricted to the free pixels takes.
    #[test]
    fn a_held_coordinate_leaves_the_other_its_own_step() {
        let b = block(2.0, 0.9, 1.5);
        let (y, g, gain) = ([0.4, 0.7], [0.3, -0.8], 1.3);
        let z = block_step(g, y, &b, [0.4, 0.0], [0.4, 5.0], gain);
        assert_eq!(z[0], 0.4);
        let want = y[1] - gain * g[1] / b.m22;
        assert!((z[1] - want).abs() <= 1e-14, "{} vs {want}", z[1]);
        let z = block_step(g, y, &b, [0.4, 0.0], [0.4, 0.8], gain);
        assert_eq!(z, [0.4, 0.8], "clamped to its interval");
    }

    /// The block metric majorises the rear Hessian on the whole frame: the
    /// largest eigenvalue of `B^(-1/2) 2/V H_rr B^(-1/2)` measured on
    /// frames larger than the proxy (and with a temporal term's diagonal)
    /// is at most 1, and the proxy's scale is within a few per cent of the
    /// frame's own (the metric is tight). The Lanczos estimate itself is
    /// checked against power iteration on a small frame.
    /// The front-aware metric against the exact reduced Hessian of a
    /// rear layer, `2/V (H_11 - H_10 Pi H_01 / V)`, formed column by column
    /// on a small frame, for clamp patterns from none to all: `diag(c) -
    /// H_red` is positive semi-definite (`c` from the pattern, as the sweep
    /// selects it), and the free pixels' bound is not slack by more than
    /// the Gershgorin bound's own factor.
    #[test]
    fn front_aware_metric_majorises_the_reduced_hessian() {
        let d = DisplayFile::preset("dual-lcd")
            .unwrap()
            .resolve(&DisplayOverrides::default())
            .unwrap();
        let (w, h) = (14, 11);
        let np = w * h;
        let g = Geometry::new(&d, w, h);
        let nv = g.num_views() as f64;
        let op = NormalOperator::new(g);
        let m = FrontAware::new(&op, &[0.0, 0.0]).expect("dual-lcd's parallax is small");
        let unit =
            |p: usize| -> Vec<f64> { (0..np).map(|q| f64::from(u8::from(q == p))).collect() };
        let (rx, ry) = m.reach;
        for (pattern, seed) in [("none", 0usize), ("some", 23), ("half", 2), ("all", 1)] {
            // Front pixel q is free where this holds.
            let free = |q: usize| match seed {
                0 => true,
                1 => false,
                2 => q % w < w / 2,
                s => !(q * 7 + q / w).is_multiple_of(s),
            };
            let mut hred = nalgebra::DMatrix::<f64>::zeros(np, np);
            for p in 0..np {
                let col11 = op.h[1][1].apply(&unit(p));
                let mut front = op.h[0][1].apply(&unit(p));
                for (q, f) in front.iter_mut().enumerate() {
                    if !free(q) {
                        *f = 0.0;
                    }
                }
                let col10 = op.h[1][0].apply(&front);
                for q in 0..np {
                    hred[(q, p)] = 2.0 / nv * (col11[q] - col10[q] / nv);
                }
            }
            let mut near_count = 0;
            let c: Vec<f64> = (0..np)
                .map(|p| {
                    let (i, j) = (p % w, p / w);
                    let near = (j.saturating_sub(ry)..(j + ry + 1).min(h)).any(|jj| {
                        (i.saturating_sub(rx)..(i + rx + 1).min(w)).any(|ii| !free(jj * w + ii))
                    });
                    near_count += usize::from(near);
                    let ((_, cc), (_, fc)) = m.row(j);
                    if near {
                        cc[i]
                    } else {
                        fc[i]
                    }
                })
                .collect();
            let diff =
                nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(c.clone())) - &hred;
            let lowest = diff.symmetric_eigen().eigenvalues.min();
            let scale = hred.diagonal().max();
            assert!(
                lowest >= -1e-12 * scale,
                "{pattern}: lowest eigenvalue {lowest:e}"
            );
            if pattern == "none" {
                assert_eq!(near_count, 0);
                // Behind a free front the bound is within a few times the
                // reduced Hessian's own diagonal, and far below the row sums.
                for p in 0..np {
                    let ((_, cc), _) = m.row(p / w);
                    assert!(
                        c[p] <= 6.0 * hred[(p, p)],
                        "pixel {p}: {} against {}",
                        c[p],
                        hred[(p, p)]
                    );
                    assert!(c[p] * FREE_STEP_RATIO <= cc[p % w]);
                }
            }
            if pattern == "half" || pattern == "some" {
                assert!(near_count > 0 && near_count < np, "{pattern}: {near_count}");
            }
        }
    }

    #[test]
    fn block_scale_from_the_proxy_majorises_the_frame() {
        // The default stack, a wider gap, a temporal term, and a deep
        // stack (a 20 mm gap: shifts of up to 16 px, a proxy of 253 px).
        let frames = [(240, 150), (97, 300)];
        for (gap_mm, diag, frames) in [
            (None, 0.0, &frames[..]),
            (Some(1.5), 0.0, &frames[..]),
            (None, 3.0, &frames[..]),
            (Some(20.0), 0.0, &[(400, 300)][..]),
        ] {
            let d = DisplayFile::preset("paper-hdr-3")
                .unwrap()
                .resolve(&DisplayOverrides {
                    gap_mm,
                    ..Default::default()
                })
                .unwrap();
            let diagonal = [0.0, diag, 0.0];
            for &(w, h) in frames {
                let g = Geometry::new(&d, w, h);
                eprintln!("gap {gap_mm:?}: proxy side {}", proxy_side(&g));
                if gap_mm == Some(20.0) {
                    assert!(proxy_side(&g) > 2 * PROXY_SIDE && proxy_side(&g) < w.min(h));
                }
                let nv = g.num_views() as f64;
                let op = NormalOperator::new(g.clone());
                let m = Blocks::new(&op, &diagonal);
                let frame = block_scaled_lambda_max(&g, &diagonal);
                assert!(
                    frame <= m.lambda * BLOCK_MARGIN,
                    "{w}x{h} gap {gap_mm:?}: frame {frame} proxy {}",
                    m.lambda
                );
                assert!(
                    frame >= 0.97 * m.lambda,
                    "{w}x{h}: frame {frame} proxy {}",
                    m.lambda
                );
                // B against the blocks: B = s M with M the own blocks.
                let (own, row_of) = own_blocks(&op, &diagonal);
                let s = BLOCK_MARGIN * m.lambda * 2.0 / nv;
                for j in [0, 1, h / 2, h - 1] {
                    for i in [0, 2, w / 2, w - 1] {
                        let (a, b, c) = own[row_of[j]][i];
                        let p = m.row(j).pixel(i);
                        assert_eq!((p.m11, p.m12, p.m22), (s * a, s * b, s * c));
                        let det = p.m11 * p.m22 - p.m12 * p.m12;
                        assert!((p.i11 * det / p.m22 - 1.0).abs() < 1e-12);
                        assert!(p.m12 > 0.0, "the rear layers are coupled");
                    }
                }
                // The uniform run: every block in it is the run's, the
                // blocks just outside it differ, and it spans all but the
                // borders.
                for j in 0..h {
                    let row = m.row(j);
                    let (lo, hi) = row.interior;
                    for i in 0..w {
                        if (lo..hi).contains(&i) {
                            assert_eq!(row.pixel(i), row.uniform, "row {j} pixel {i}");
                        }
                    }
                    assert!(lo == 0 || row.pixel(lo - 1) != row.uniform);
                    assert!(hi == w || row.pixel(hi) != row.uniform);
                    // The x stencils reach the largest shift (rounded up) and
                    // one more pixel of bilinear support on each side.
                    let reach = g
                        .shifts_px
                        .iter()
                        .flatten()
                        .fold(0.0f64, |m, s| m.max(s.abs()));
                    let border = 2 * reach.ceil() as usize + 1;
                    assert!(
                        lo <= border && hi + border >= w,
                        "row {j}: {lo}..{hi} of {w}, border {border}"
                    );
                }
            }
        }
        // Lanczos against power iteration (60x40, no temporal term).
        let d = DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let g = Geometry::new(&d, 60, 40);
        let lz = block_scaled_lambda_max(&g, &[0.0; 3]);
        let op = NormalOperator::new(g.clone());
        let m = Blocks::new(&op, &[0.0; 3]);
        let np = g.num_pixels();
        let nv = g.num_views() as f64;
        // Power iteration on B^-1 2/V H_rr (similar to the symmetric form).
        let mut v: Vec<f64> = (0..2 * np)
            .map(|i| 1.0 + ((i * 31) % 17) as f64 / 17.0)
            .collect();
        let mut lambda = 0.0;
        for _ in 0..3000 {
            let mut hv = vec![0.0; 2 * np];
            for k in 0..2 {
                for l in 0..2 {
                    op.h[k + 1][l + 1]
                        .mul_add(&v[l * np..(l + 1) * np], &mut hv[k * np..(k + 1) * np]);
                }
            }
            // B-inner-product Rayleigh quotient: v.Hv / v.Bv.
            let (mut num, mut den) = (0.0, 0.0);
            let mut next = vec![0.0; 2 * np];
            for p in 0..np {
                let b = m.row(p / g.width).pixel(p % g.width);
                let (v1, v2) = (v[p], v[np + p]);
                let (h1, h2) = (2.0 / nv * hv[p], 2.0 / nv * hv[np + p]);
                num += v1 * h1 + v2 * h2;
                den += v1 * (b.m11 * v1 + b.m12 * v2) + v2 * (b.m12 * v1 + b.m22 * v2);
                next[p] = b.i11 * h1 + b.i12 * h2;
                next[np + p] = b.i12 * h1 + b.i22 * h2;
            }
            lambda = num / den;
            let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
            v = next.into_iter().map(|x| x / norm).collect();
        }
        let scaled = lz / (m.lambda * BLOCK_MARGIN);
        assert!(
            (lambda - scaled).abs() <= 1e-3 * scaled,
            "power {lambda} Lanczos {scaled}"
        );
        assert!(lambda <= 1.0 / BLOCK_MARGIN * (1.0 + 1e-9));
    }
}
