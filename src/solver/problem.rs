//! One stacked problem and its evaluation (docs/model.md, "Objective"):
//! the operator, the target and the bounds, what follows from them once,
//! and the block-by-block evaluator of the reduced objective (front layer
//! eliminated in closed form), its gradient and certificate. The solvers
//! (FISTA's fused sweep, L-BFGS, the LED solve, the strips) all depend on
//! this module and on nothing of each other.

use super::views::ViewTerm;
use super::Bounds;
use crate::projector::NormalOperator;
use rayon::prelude::*;

/// Evaluates the reduced objective and the full per-pixel gradient.
pub(crate) struct Evaluator<'a> {
    op: &'a NormalOperator,
    target: &'a [f64],
    extra: &'a [Option<Vec<f64>>],
    bounds: &'a [Bounds],
    c: f64,
    diagonal: &'a [f64],
    /// Eliminated front layer at the last evaluated point.
    pub(crate) front: Vec<f64>,
    /// `front - A*` at the last evaluated point: the rows the rear planes'
    /// `H_k0` reads ([`Problem`]).
    residual: Vec<f64>,
    /// Per-pixel gradient `2/V (H a - b)` per layer at the last point.
    pub(crate) grad: Vec<Vec<f64>>,
}

/// The temporal term of a sequence's objective (docs/model.md, "Temporal
/// term"): `W / P sum_k sum_p (a_k(p) - a'_k(p))^2` over the planes `k`
/// behind the front that `previous` gives (`None`: a plane left out, such
/// as an LED backlight's, whose levels carry their own term), `a'` the
/// previous frame's absorbances.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    /// `W`, per nepers^2 of change per pixel; `> 0`.
    pub weight: f64,
    /// Per plane behind the front (plane `k + 1` at index `k`).
    pub previous: Vec<Option<Vec<f64>>>,
}

impl Prior {
    /// The term's value `W / P sum (a - a')^2` at `planes` (the planes
    /// behind the front, in order).
    pub fn value(&self, planes: &[&[f64]]) -> f64 {
        let mut s = 0.0;
        let mut np = 1;
        for (a, prev) in planes.iter().zip(&self.previous) {
            if let Some(prev) = prev {
                np = a.len();
                s += a
                    .par_chunks(4096)
                    .zip(prev.par_chunks(4096))
                    .map(|(a, p)| a.iter().zip(p).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
                    .collect::<Vec<f64>>()
                    .iter()
                    .sum::<f64>();
            }
        }
        self.weight * s / np as f64
    }

    /// The extra diagonal of plane `k + 1`'s block of `H` (`V W`), 0 where
    /// the plane has no term.
    pub(crate) fn diagonal(&self, k: usize, nv: f64) -> f64 {
        match self.previous.get(k) {
            Some(Some(_)) => nv * self.weight,
            _ => 0.0,
        }
    }
}

/// What every evaluation of one stacked problem shares: the operator, the
/// target and the bounds, and `c = V sum A*^2`.
///
/// The linear term `b = P^T A*` is not stored. The front layer is
/// unshifted (`S_0v = I`), so `b_0 = V A*` and `b_k = sum_v S_kv^T A* =
/// H_k0 A*`: a rear row's `(H a - b)_k` is `H_k0 (a_0 - A*) + sum_l H_kl
/// a_l`, one block on the front's residual, and `sum_k a_k . b_k =
/// A* . sum_k H_0k a_k` is formed in the front pass. That saves reading
/// `b` in every iteration.
///
/// A [`Prior`] is folded in as a quadratic of the same form: plane `k`'s
/// diagonal block of `H` gains `V W I` ([`Problem::diagonal`]), `b_k`
/// gains `V W a'_k` (held in [`Problem::extra`]) and `c` gains
/// `V W sum a'^2`, so that `(a.Ha - 2 a.b + c) / (V P)` is `J` plus the
/// term and the per-pixel gradient `2/V (Ha - b)` gains `2 W (a - a')`.
/// The front layer is not in the term, so its closed-form elimination is
/// unchanged.
pub(crate) struct Problem<'a> {
    pub(crate) op: &'a NormalOperator,
    pub(crate) target: &'a [f64],
    pub(crate) bounds: &'a [Bounds],
    /// Per plane (front 0): what `b` holds beyond `P^T A*`, a temporal
    /// term's `V W a'` (`None`: nothing).
    pub(crate) extra: Vec<Option<Vec<f64>>>,
    pub(crate) c: f64,
    /// Per plane (front 0): the extra diagonal `V W` of its block of `H`.
    pub(crate) diagonal: Vec<f64>,
}

impl<'a> Problem<'a> {
    #[cfg(test)]
    pub(crate) fn new(op: &'a NormalOperator, target: &'a [f64], bounds: &'a [Bounds]) -> Self {
        Self::with_prior(op, target, bounds, None)
    }

    /// The problem with the temporal term `prior`, if any.
    pub(crate) fn with_prior(
        op: &'a NormalOperator,
        target: &'a [f64],
        bounds: &'a [Bounds],
        prior: Option<&Prior>,
    ) -> Self {
        Self::with_terms(op, target, bounds, prior, None)
    }

    /// The problem with a temporal term and a light field's per-view
    /// targets ([`super::views`]), either optional. With `views`, `target`
    /// is their mean `Ā` and `views` holds the rest of `b` and `c`.
    pub(crate) fn with_terms(
        op: &'a NormalOperator,
        target: &'a [f64],
        bounds: &'a [Bounds],
        prior: Option<&Prior>,
        views: Option<&ViewTerm>,
    ) -> Self {
        let nv = op.geometry.num_views() as f64;
        let nl = op.geometry.num_layers();
        let mut extra = vec![None; nl];
        let mut c = match views {
            Some(v) => v.c,
            None => target.iter().map(|t| t * t).sum::<f64>() * nv,
        };
        if let Some(v) = views {
            assert_eq!(v.extra.len(), nl - 1, "one view term per rear plane");
            for (k, e) in v.extra.iter().enumerate() {
                assert_eq!(e.len(), target.len(), "view term size");
                extra[k + 1] = Some(e.clone());
            }
        }
        let mut diagonal = vec![0.0; nl];
        if let Some(prior) = prior {
            for (k, prev) in prior.previous.iter().enumerate() {
                let Some(prev) = prev else { continue };
                assert_eq!(prev.len(), target.len(), "prior plane size");
                let d = prior.diagonal(k, nv);
                diagonal[k + 1] = d;
                let e = extra[k + 1].get_or_insert_with(|| vec![0.0; prev.len()]);
                e.par_iter_mut().zip(prev).for_each(|(e, &pv)| *e += d * pv);
                c += d * prev.iter().map(|v| v * v).sum::<f64>();
            }
        }
        Self {
            op,
            target,
            bounds,
            extra,
            c,
            diagonal,
        }
    }
}

impl<'a> Evaluator<'a> {
    pub(crate) fn new(problem: &'a Problem<'a>) -> Self {
        let np = problem.target.len();
        let nl = problem.op.geometry.num_layers();
        Self {
            op: problem.op,
            target: problem.target,
            extra: &problem.extra,
            bounds: problem.bounds,
            c: problem.c,
            diagonal: &problem.diagonal,
            front: vec![0.0; np],
            residual: vec![0.0; np],
            grad: vec![vec![0.0; np]; nl],
        }
    }

    /// Objective at (optimal front | rear); fills `front` and `grad`.
    ///
    /// Two passes over the rows, each row finished while it is in cache:
    /// the first forms `r = sum_{l>=1} H_0l a_l`, the front
    /// `clamp_0(A* - r / V)`, plane 0's terms with the rear planes' `A* . r`
    /// ([`front_term`]) and the residual `a_0 - A*`; the second (which reads
    /// the residual rows around each row) forms `(H a)_k - H_k0 A*` for the
    /// planes behind and their terms. Each value is the
    /// same sequence of operations as the image-by-image products
    /// (`Separable::mul_add` is its rows), and `J`'s partial sums are
    /// per row, added in row order, so nothing depends on the threads.
    pub(crate) fn eval(&mut self, rear: &[Vec<f64>]) -> f64 {
        let op = self.op;
        let nv = op.geometry.num_views() as f64;
        let w = op.geometry.width;
        let np = self.target.len();
        let b0 = self.bounds[0];
        let (target, extra, c, diagonal) = (self.target, self.extra, self.c, self.diagonal);
        // J = (a.Ha - 2 a.b + c) / (V P); grad = 2/V (Ha - b), with
        // b = P^T A* + e ([`Problem`]): the front's terms and A* . r here,
        // the rear planes' `(Ha)_k - H_k0 A*` and `e_k` below.
        let (front, grad, residual) = (&mut self.front, &mut self.grad, &mut self.residual);
        let (grad0, grad_rear) = grad.split_at_mut(1);
        let mut quad_rows: Vec<f64> = front
            .par_chunks_mut(w)
            .zip(grad0[0].par_chunks_mut(w))
            .zip(residual.par_chunks_mut(w))
            .enumerate()
            .map_init(
                || (vec![0.0; w], vec![0.0; w]),
                |(tmp, r), (p, ((f, g), res))| {
                    // r = sum_{l>=1} F_l a_l = sum_{l>=1} H_0l a_l  (S_0v = I).
                    if rear.is_empty() {
                        r.fill(0.0);
                    }
                    for (l, a) in rear.iter().enumerate() {
                        let src = |q: usize| &a[q * w..][..w];
                        if l == 0 {
                            op.h[0][1].mul_row(p, src, tmp, r);
                        } else {
                            op.h[0][l + 1].mul_add_row(p, src, tmp, r);
                        }
                    }
                    let t = &target[p * w..][..w];
                    let mut quad = 0.0;
                    for ((((fv, &rv), &tv), gv), e) in
                        f.iter_mut().zip(r.iter()).zip(t).zip(g.iter_mut()).zip(res)
                    {
                        *fv = b0.clamp(tv - rv / nv);
                        quad += front_term(*fv, rv, tv, nv);
                        // (H a - b)_0 = V a_0 + r - V A*.
                        *gv = 2.0 / nv * (rv + nv * *fv - nv * tv);
                        *e = *fv - tv;
                    }
                    quad
                },
            )
            .collect();
        let residual: &[f64] = residual;
        for (k1, gk) in grad_rear.iter_mut().enumerate() {
            let k = k1 + 1;
            let d = diagonal[k];
            let a_k = &rear[k - 1];
            let e_k = extra[k].as_deref();
            let rows: Vec<f64> = gk
                .par_chunks_mut(w)
                .enumerate()
                .map_init(
                    || (vec![0.0; w], vec![0.0; w]),
                    |(tmp, ha), (p, g)| {
                        // (H a)_k - H_k0 A* = H_k0 (a_0 - A*) + sum_l H_kl a_l.
                        op.h[k][0].mul_row(p, |q| &residual[q * w..][..w], tmp, ha);
                        for (l, a) in rear.iter().enumerate() {
                            op.h[k][l + 1].mul_add_row(p, |q| &a[q * w..][..w], tmp, ha);
                        }
                        let a = &a_k[p * w..][..w];
                        if d != 0.0 {
                            for (o, &av) in ha.iter_mut().zip(a) {
                                *o += d * av;
                            }
                        }
                        let mut quad = 0.0;
                        let e_row = e_k.map(|e| &e[p * w..][..w]);
                        for (i, ((&av, &h), gv)) in a.iter().zip(ha.iter()).zip(g).enumerate() {
                            let e = e_row.map_or(0.0, |e| e[i]);
                            quad += av * (h - 2.0 * e);
                            *gv = 2.0 / nv * (h - e);
                        }
                        quad
                    },
                )
                .collect();
            for (q, r) in quad_rows.iter_mut().zip(rows) {
                *q += r;
            }
        }
        let quad: f64 = quad_rows.iter().sum();
        ((quad + c) / (nv * np as f64)).max(0.0)
    }
}

/// A front pixel's share of `a.Ha - 2 a.b`, with the rear planes' `A* . r`
/// (their `b` part, [`Problem`]): `f (r + V f - 2 V A*) - A* r` for front
/// value `f`, rear sum `r` and target `A*`. The fused sweep and the
/// evaluator both use it.
#[inline(always)]
pub(crate) fn front_term(f: f64, r: f64, t: f64, nv: f64) -> f64 {
    f * (r + nv * f - 2.0 * (nv * t)) - t * r
}

/// Objective `J`, optimality measure (infinity norm of the projected
/// per-pixel gradient) and duality gap (`J - J* <= gap`, over every plane
/// as given, the front included) of any layers, e.g. a heuristic's. Planes
/// with unbounded `bounds` (an LED backlight's, whose freedom is the
/// LEDs') count in `J` but not in the measure, and leave the gap `None`
/// where they are not stationary.
pub fn evaluate(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    layers: &[Vec<f64>],
) -> (f64, f64, Option<f64>) {
    let nv = op.geometry.num_views() as f64;
    let mut sums = EvaluationSums::default();
    sums.add_target(target, nv);
    // One layer at a time, so that only two extra images are held.
    for k in 0..layers.len() {
        let mut ha = crate::banded::zeroed(target.len());
        for (l, a) in layers.iter().enumerate() {
            op.h[k][l].mul_add(a, &mut ha);
        }
        let b = op.fsum_t[k].apply(target);
        sums.add_layer(&layers[k], &ha, &b, bounds[k], nv);
    }
    sums.finish(nv, target.len() as f64)
}

/// `J` alone at `planes` (front first), given the planes behind the
/// front's view mean `mean = (1/V) sum_v R_v` ([`NormalOperator::rear_view_mean`]),
/// `R_v = sum_{k>=1} S_kv a_k`. The front is unshifted in every view, so
///
/// `V P J = sum_v |a_0 - A* + R_v|^2
///        = V sum_p [(a_0 - A*)^2 + 2 (a_0 - A*) mean] + sum_{k,l>=1} a_k^T H_kl a_l`,
///
/// and the last sum takes `H_kl` for `k <= l` only (`H_lk = H_kl^T`):
/// `m (m + 1) / 2` products for `m` planes behind the front, against
/// [`evaluate`]'s `(m + 1)^2 + m + 1`, which also forms the gradient and
/// the certificate. The same `J` to rounding ([`evaluate`] is the
/// reference).
pub fn objective_given_mean(
    op: &NormalOperator,
    target: &[f64],
    planes: &[&[f64]],
    mean: &[f64],
) -> f64 {
    let nv = op.geometry.num_views() as f64;
    let np = target.len();
    let chunk = 1 << 14;
    let dot = |a: &[f64], b: &[f64]| -> f64 {
        a.par_chunks(chunk)
            .zip(b.par_chunks(chunk))
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>())
            .collect::<Vec<f64>>()
            .iter()
            .sum()
    };
    let front: f64 = planes[0]
        .par_chunks(chunk)
        .zip(target.par_chunks(chunk))
        .zip(mean.par_chunks(chunk))
        .map(|((a, t), m)| {
            a.iter()
                .zip(t)
                .zip(m)
                .map(|((a, t), m)| {
                    let r = a - t;
                    r * (r + 2.0 * m)
                })
                .sum::<f64>()
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum();
    let mut quad = 0.0;
    let mut product = crate::banded::zeroed(np);
    for k in 1..planes.len() {
        for l in k..planes.len() {
            product.par_iter_mut().for_each(|v| *v = 0.0);
            op.h[k][l].mul_add(planes[l], &mut product);
            let twice = if l == k { 1.0 } else { 2.0 };
            quad += twice * dot(planes[k], &product);
        }
    }
    ((nv * front + quad) / (nv * np as f64)).max(0.0)
}

/// [`evaluate`]'s sums over pixels, taken in order: what the whole-image
/// evaluation and the strip-wise one ([`super::strips`]) share.
#[derive(Debug, Default)]
pub(super) struct EvaluationSums {
    quad: f64,
    c: f64,
    opt: f64,
    gap: f64,
}

impl EvaluationSums {
    /// `V sum A*^2` over the pixels `target`.
    pub(super) fn add_target(&mut self, target: &[f64], nv: f64) {
        self.c += target.iter().map(|t| t * t).sum::<f64>() * nv;
    }

    /// Pixels of layer `k` with bounds `bk`: its values `a`, `(H a)_k` and
    /// `b_k = sum_v S_kv^T A*` there.
    pub(super) fn add_layer(&mut self, a: &[f64], ha: &[f64], b: &[f64], bk: Bounds, nv: f64) {
        let bounded = bk.lo.is_finite() || bk.hi.is_finite();
        for ((&a, &h), &bv) in a.iter().zip(ha).zip(b) {
            self.quad += a * (h - 2.0 * bv);
            let g = 2.0 / nv * (h - bv);
            if bounded {
                self.opt = self.opt.max((a - bk.clamp(a - g)).abs());
            }
            self.gap += bk.gap_term(a, g);
        }
    }

    /// `(J, optimality, gap)` of an image of `np` pixels.
    pub(super) fn finish(&self, nv: f64, np: f64) -> (f64, f64, Option<f64>) {
        let objective = ((self.quad + self.c) / (nv * np)).max(0.0);
        let gap = self.gap / np;
        (objective, self.opt, gap.is_finite().then_some(gap))
    }
}
