//! Whole-image quantities of stored layers, computed in strips of rows so
//! that no `f64` image is held: what tiled (memory-bound) solves use for
//! their front layer and their certificate.
//!
//! A strip's rows are evaluated on a region that adds a ring of rows above
//! and below (clamped to the image), with the region's own normal
//! operator. The model clamps samples to the edge of whatever it is given,
//! so the region's border changes only rows near it: the rear view mean at
//! a front pixel reads rear rows within `s = ceil(max shift) + 1` of it,
//! `H_kl` and `sum_v S_kv^T` couple rows within `2 s` of each other. A ring
//! of `2 s + 2` rows therefore leaves every core row exact (the front over
//! the ring is exact where the core's rows read it). Strips span the whole
//! width, so columns are exact. Tests check the result against
//! [`super::problem::evaluate`] over the whole image.

use super::Bounds;
use crate::display::Display;
use crate::model::Geometry;
use crate::projector::{NormalOperator, Sample};

/// The front layer, the rear mean and the certificate of a strip-wise
/// evaluation.
#[derive(Debug, Clone)]
pub struct StripResult {
    /// The front's exact per-pixel optimum given the rear layers,
    /// `clamp(A* - mean over views of the rear)`, stored as `f32`
    /// ([`Bounds::store_f32`]).
    pub front: Vec<f32>,
    /// The rear layers' mean view through each front pixel, rounded.
    pub rear_mean: Vec<f32>,
    /// `J`, the optimality measure and the duality gap, as
    /// [`super::problem::evaluate`] gives them for the front (in
    /// `f64`, before rounding) and the stored rear layers.
    pub objective: f64,
    pub optimality: f64,
    pub gap: Option<f64>,
}

/// Rows of ring around each strip for `geometry` (module docs).
pub fn ring_rows(geometry: &Geometry) -> usize {
    2 * (geometry.max_shift_px().ceil() as usize + 1) + 2
}

/// The front layer given the stored `rear` layers of a `w x h` display
/// with target absorbance `target`, the rear mean, and `J`, the optimality
/// measure and the gap of the result, strip by strip (`strip_rows` core
/// rows each, in order: the sums do not depend on the thread count).
pub fn front_and_certificate<T: Sample>(
    display: &Display,
    w: usize,
    h: usize,
    target: &[f64],
    rear: &[&[T]],
    bounds: &[Bounds],
    strip_rows: usize,
) -> StripResult {
    assert_eq!(target.len(), w * h);
    assert_eq!(rear.len() + 1, bounds.len());
    let ring = ring_rows(&Geometry::new(display, w, h));
    let nl = bounds.len();
    let mut front = vec![0f32; w * h];
    let mut rear_mean = vec![0f32; w * h];
    let mut sums = super::problem::EvaluationSums::default();
    let mut nv = 1.0;
    let strip_rows = strip_rows.max(1);
    let mut y0 = 0;
    while y0 < h {
        let y1 = (y0 + strip_rows).min(h);
        let (r0, r1) = (y0.saturating_sub(ring), (y1 + ring).min(h));
        let op = NormalOperator::new(Geometry::new(display, w, r1 - r0));
        nv = op.geometry.num_views() as f64;
        let t = &target[r0 * w..r1 * w];
        let mut layers: Vec<Vec<f64>> = Vec::with_capacity(nl);
        let rear64: Vec<Vec<f64>> = rear
            .iter()
            .map(|r| r[r0 * w..r1 * w].iter().map(|&v| v.into()).collect())
            .collect();
        let m = op.rear_view_mean(&rear64);
        layers.push(
            t.iter()
                .zip(&m)
                .map(|(&tv, &mv)| bounds[0].clamp(tv - mv))
                .collect(),
        );
        layers.extend(rear64);
        let core = (y0 - r0) * w..(y1 - r0) * w;
        for (o, &v) in front[y0 * w..y1 * w]
            .iter_mut()
            .zip(&layers[0][core.clone()])
        {
            *o = bounds[0].store_f32(v);
        }
        for (o, &v) in rear_mean[y0 * w..y1 * w].iter_mut().zip(&m[core.clone()]) {
            *o = v as f32;
        }
        drop(m);
        sums.add_target(&t[core.clone()], nv);
        for k in 0..nl {
            let mut ha = crate::banded::zeroed(t.len());
            for (l, a) in layers.iter().enumerate() {
                op.h[k][l].mul_add(a, &mut ha);
            }
            let b = op.fsum_t[k].apply(t);
            sums.add_layer(
                &layers[k][core.clone()],
                &ha[core.clone()],
                &b[core.clone()],
                bounds[k],
                nv,
            );
        }
        y0 = y1;
    }
    let (objective, optimality, gap) = sums.finish(nv, (w * h) as f64);
    StripResult {
        front,
        rear_mean,
        objective,
        optimality,
        gap,
    }
}
