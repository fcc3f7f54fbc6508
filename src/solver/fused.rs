//! The fused FISTA step: one sweep over the image per iteration.
//!
//! [`super::problem::Evaluator`] applies the normal operator block by
//! block, each block a pass over whole images, then forms the gradient and
//! the objective in more passes, and the FISTA update reads and writes the
//! iterates several times more: about 600 bytes of memory traffic per
//! pixel and iteration for 3 layers, which made the solver memory bound
//! (about 14 GB/s at 43 ns per pixel on this project's 2-core machine).
//!
//! Here the image is cut into bands of [`BAND_ROWS`] rows. Each band walks
//! its rear rows in order; before each, it forms the eliminated front
//! layer's rows that the rear blocks read next and the rows of the
//! momentum point `y` that those read, into rings that hold only the rows
//! still to be read (rows near the band's edges are formed again by the
//! neighbouring band: the same operations, so the same bits). Then the
//! rear row's `H a`, gradient, objective term and projected-gradient step
//! are formed while its rows are in cache, whatever the frame's width. Every output value is computed by the same
//! operations as in the [`super::problem::Evaluator`] (both go through
//! [`crate::banded::Separable::mul_add_row`]), so the iterates are the
//! same; only the objective's and the restart test's sums are taken in
//! another (fixed) order: in eight lanes per row, then rows and bands in
//! order, so that nothing depends on the thread count.
//!
//! Keeping the rows in cache halves an iteration's cost against the
//! evaluator with separate update passes (`docs/solver.md`, "Cost of one
//! iteration").
//!
//! The FISTA momentum, `y = clamp(x + beta (x - x_prev))`, is formed in
//! the sweep too: each band computes the rows of `y` it reads (its halo's
//! rows again in the neighbouring bands, the same operations, so the same
//! bits) instead of a separate pass that read two iterates and wrote `y`
//! (13 % of an iteration at 1920x1080); the iterates are the same.
//!
//! The step is in a metric ([`super::metric`]): each rear pixel's own
//! row sum of the rear Hessian (a clamp), or for two rear layers each
//! pixel's own 2x2 block of it, scaled to majorise (an exact two-variable
//! box problem per pixel). With blocks, a rear row's step needs both rear
//! layers' gradients at its pixels, so the sweep forms every rear layer's
//! row of `H a` first and then steps the pixels' pairs together.
//!
//! The solver multiplies these steps by a gain
//! ([`super::params::SolverParams::step_gain`], default 1.3, inside
//! the momentum recurrence's stable range), with a stall rule that falls
//! back to the metric's own step.

use super::metric::{block_step, BlockRow, BlockSource, FrontAware, Metric, StepMetric};
use super::problem::Problem;
use super::Bounds;
use crate::banded::Real;
use crate::projector::NormalOperator;
use rayon::prelude::*;
use std::sync::Mutex;

/// Rows per band. A band streams its rows of `y` and of the front's
/// residual through rings of the rows that the row being formed reads
/// (`2 y_halo + 1` and `2 halo + 1` rows, whatever the band's height), so
/// the height sets only how many rows a band forms twice: the front rows
/// within twice the largest half-bandwidth of the `H_k0` blocks along y
/// of its edges (6 rows for `paper-hdr-3`, whose deepest layer shifts by
/// up to 2.5 px) and the `y` rows those read. Bands of 64 rows redo about
/// a tenth of the front's two blocks out of eight, and a 1920x1080 frame
/// makes 17 of them to share between threads.
pub const BAND_ROWS: usize = 64;

/// What one fused step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// `J` at the evaluated point.
    pub objective: f64,
    /// `max |y - x_new| / (gain step_p)` over the free pixels: the
    /// gradient mapping norm of the step, the gradient rule's measure.
    pub measure: f64,
    /// `max |y - clamp(y - grad)|` over the free pixels: the report's
    /// optimality measure (the unit-step projected gradient) of the
    /// evaluated point. The eliminated front layer adds nothing.
    pub optimality: f64,
    /// `sum (y - x_new) / (gain step_p) . (x_new - x_old)` (the gradient
    /// mapping against the momentum): positive when the momentum points
    /// uphill (adaptive restart).
    pub uphill: f64,
    /// The duality gap at the evaluated point over the free pixels
    /// ([`Bounds::gap_term`] of the per-pixel gradient, over the pixel
    /// count): an upper bound on `J - J*`. The eliminated front layer adds
    /// nothing: it is optimal per pixel, so its terms are zero.
    pub gap: f64,
}

/// The sums a step takes over its pixels, row by row and band by band, in
/// a fixed order: [`StepOutcome`]'s figures before their scaling.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct StepSums {
    /// The quadratic part of `J`, summed.
    quad: f64,
    /// The largest step measure (before the gain is divided out).
    measure: f64,
    /// The restart test's sum (before the gain is divided out).
    uphill: f64,
    /// The duality gap's terms, summed.
    gap: f64,
    /// The largest unit-step projected gradient.
    optimality: f64,
}

impl StepSums {
    /// Take `r`'s sums into these: sums add, maxima compare.
    #[inline(always)]
    fn merge(&mut self, r: StepSums) {
        self.quad += r.quad;
        self.measure = self.measure.max(r.measure);
        self.uphill += r.uphill;
        self.gap += r.gap;
        self.optimality = self.optimality.max(r.optimality);
    }
}

/// The fused evaluation and projected-gradient step of the FISTA loop.
pub struct FusedStep<'a> {
    op: &'a NormalOperator,
    target: &'a [f64],
    /// Per plane, `b` beyond `P^T A*` ([`Problem::extra`]).
    extra: &'a [Option<Vec<f64>>],
    /// One row of zeros: `extra` of the planes without a term.
    zeros: Vec<f64>,
    bounds: &'a [Bounds],
    /// `V sum A*^2`.
    c: f64,
    /// Per plane: the temporal term's extra diagonal of `H`
    /// ([`Problem::diagonal`]).
    diagonal: &'a [f64],
    /// The eliminated front layer at the last evaluated point.
    pub front: Vec<f64>,
    /// The step's metric.
    pub(crate) metric: Metric,
    /// With the front-aware metric: per front pixel, the sweeps in a row
    /// that found it free, as the next sweep reads them and as the
    /// running one writes them ([`Self::observe_front`] swaps them).
    front_counts: Vec<u16>,
    next_counts: Vec<u16>,
    /// Multiplies every step (1: the metric's; see
    /// [`super::params::SolverParams::step_gain`]).
    pub(crate) step_gain: f64,
    /// Rows per band ([`BAND_ROWS`]; tests vary it).
    pub(crate) band_rows: usize,
    /// One set of scratch rows per thread of the pool and precision,
    /// reused by every band and sweep: fresh ones per band cost a
    /// zero-filled front (about 8 bytes per pixel of extra stores) and the
    /// y rows' allocations.
    scratch: Pools,
}

/// Per-band scratch rows (the sweep's own), in the products' precision `T`.
#[derive(Default)]
pub struct Scratch<T> {
    tmp: Vec<T>,
    /// Per rear layer, one row of `H a` (the front pass uses the first).
    acc: Vec<Vec<T>>,
    /// A ring of the front's residual rows `a_0 - A*`: those within the
    /// rear rows' reach of the rear row being formed.
    front: Vec<T>,
    /// Per rear layer, a ring of rows of the extrapolated point `y`: those
    /// the front rows and the rear row being formed read.
    y: Vec<Vec<T>>,
    /// The front-aware metric's ring of front rows (beside `front`):
    /// whether each front pixel counts clamped.
    clamped: Vec<bool>,
    /// Its row for the rear row being formed: the rear pixels seen
    /// through a clamped front pixel (and a scratch row).
    near: Vec<bool>,
    near_tmp: Vec<bool>,
}

/// Each thread's scratch rows, one set per precision.
pub struct Pools {
    double: Vec<Mutex<Scratch<f64>>>,
    single: Vec<Mutex<Scratch<f32>>>,
}

impl Pools {
    fn new() -> Self {
        let n = rayon::current_num_threads();
        Self {
            double: (0..n).map(|_| Default::default()).collect(),
            single: (0..n).map(|_| Default::default()).collect(),
        }
    }
}

/// The precisions a sweep's products run in: [`Real`] with its pool of
/// scratch rows.
pub trait SweepReal: Real {
    #[doc(hidden)]
    fn pool(pools: &Pools) -> &[Mutex<Scratch<Self>>];
}

impl SweepReal for f64 {
    fn pool(pools: &Pools) -> &[Mutex<Scratch<Self>>] {
        &pools.double
    }
}

impl SweepReal for f32 {
    fn pool(pools: &Pools) -> &[Mutex<Scratch<Self>>] {
        &pools.single
    }
}

impl<'a> FusedStep<'a> {
    pub(crate) fn new(problem: &'a Problem<'a>, metric: StepMetric) -> Self {
        let metric = Metric::new(problem.op, &problem.diagonal, metric);
        let counts = match metric {
            Metric::FrontAware(_) => vec![0; problem.target.len()],
            _ => Vec::new(),
        };
        Self {
            op: problem.op,
            target: problem.target,
            extra: &problem.extra,
            zeros: vec![0.0; problem.op.geometry.width],
            bounds: problem.bounds,
            c: problem.c,
            diagonal: &problem.diagonal,
            front: vec![0.0; problem.target.len()],
            metric,
            next_counts: counts.clone(),
            front_counts: counts,
            step_gain: 1.0,
            band_rows: BAND_ROWS,
            scratch: Pools::new(),
        }
    }

    /// At the extrapolated point `y = clamp(x + beta (x - x_prev))` (each
    /// rear layer clamped to its bounds; `beta = 0` evaluates at `x`,
    /// which is in the box): eliminate the front layer, evaluate `J` and
    /// the gradient, and write `x_new`, the projected step from `y` in the
    /// [`Metric`] (`clamp(y - step_p * grad)` in the diagonal one). Held
    /// pixels keep their value in `x` and add nothing to the gap or the
    /// step's measures; the solver holds them with `x_prev == x`, so that
    /// `y` is `x` there too. `x` is also the previous iterate of the
    /// restart test. `y` is formed band by band where it is read (the
    /// FISTA momentum fused into the sweep, no image of it). The outcome's
    /// `optimality` is left at 0 (see [`Self::certificate`]).
    ///
    /// `T` is the precision of the normal operator's products (the rows of
    /// `y`, the front's residual and `H a`); the iterates and every sum
    /// are `f64` either way, and the step is taken in `f64` from `y` as
    /// the products read it (in `f32`, `y` rounded). In `f32` the gradient
    /// carries a rounding error of about `1e-7` of the products' terms, so its `J`
    /// and gap are estimates, not a proof: the solver proves its stop with
    /// `f64` sweeps.
    pub fn step<T: SweepReal>(
        &mut self,
        x: &[Vec<f64>],
        x_prev: &[Vec<f64>],
        beta: f64,
        x_new: &mut [Vec<f64>],
        held: Option<&[Vec<bool>]>,
    ) -> StepOutcome {
        self.sweep::<T, false>(x, x_prev, beta, x_new, held)
    }

    /// After a FISTA iteration's step: the front-aware metric's counts of
    /// free sweeps that it formed become the ones the next step reads.
    /// Once per iteration (a step taken twice at one point, as the
    /// precision's calibration does, forms the same counts twice).
    pub(crate) fn observe_front(&mut self) {
        std::mem::swap(&mut self.front_counts, &mut self.next_counts);
    }

    /// [`Self::step`] at `x` itself (`beta = 0`; its step written into
    /// `scratch`), with the report's optimality measure too: the
    /// certificate of `x`.
    pub fn certificate(
        &mut self,
        x: &[Vec<f64>],
        scratch: &mut [Vec<f64>],
        held: Option<&[Vec<bool>]>,
    ) -> StepOutcome {
        self.sweep::<f64, true>(x, x, 0.0, scratch, held)
    }

    fn sweep<T: SweepReal, const CERT: bool>(
        &mut self,
        x: &[Vec<f64>],
        x_prev: &[Vec<f64>],
        beta: f64,
        x_new: &mut [Vec<f64>],
        held: Option<&[Vec<bool>]>,
    ) -> StepOutcome {
        let op = self.op;
        let g = &op.geometry;
        let (w, h) = (g.width, g.height);
        let nl = g.num_layers();
        let nv = g.num_views() as f64;
        let free = nl - 1;
        let (target, extra, bounds) = (self.target, self.extra, self.bounds);
        let zeros = &self.zeros;
        let metric = &self.metric;
        let scratch = T::pool(&self.scratch);
        let diagonal = self.diagonal;
        let step_gain = self.step_gain;
        let band_rows = self.band_rows;
        let band_px = band_rows * w;
        let bands = h.div_ceil(band_rows);
        // The front-aware metric's counts: read from the last iteration's,
        // written by the band that owns each row.
        let front_aware = match metric {
            Metric::FrontAware(m) => Some(m),
            _ => None,
        };
        let counts = &self.front_counts;
        let count_bands: Vec<Option<&mut [u16]>> = if front_aware.is_some() {
            self.next_counts.chunks_mut(band_px).map(Some).collect()
        } else {
            (0..bands).map(|_| None).collect()
        };
        // Front rows that rear row p reads: within the union of H_k0's
        // source rows.
        let halo = (1..nl).map(|k| op.h[k][0].y.half()).max().unwrap_or(0);
        // Rows of y that the band reads: the front rows' sources (H_0l)
        // and the rear rows' (H_kl).
        let front_y_half = (1..nl).map(|l| op.h[0][l].y.half()).max().unwrap_or(0);
        let rear_y_half = (1..nl)
            .flat_map(|k| (1..nl).map(move |l| op.h[k][l].y.half()))
            .max()
            .unwrap_or(0);
        let y_halo = (halo + front_y_half).max(rear_y_half);

        // Each band's slices of the outputs.
        let mut new_bands: Vec<Vec<&mut [f64]>> =
            (0..bands).map(|_| Vec::with_capacity(free)).collect();
        for xk in x_new.iter_mut() {
            for (band, chunk) in new_bands.iter_mut().zip(xk.chunks_mut(band_px)) {
                band.push(chunk);
            }
        }
        let per_band: Vec<StepSums> = new_bands
            .into_par_iter()
            .zip(self.front.par_chunks_mut(band_px))
            .zip(count_bands)
            .enumerate()
            .map(|(band, ((mut new_rows, front_out), mut counts_out))| {
                // This thread's scratch rows, kept from band to band and
                // from sweep to sweep (every value is written before it
                // is read, so what they held does not matter).
                let mut own = None;
                let mut guard = rayon::current_thread_index()
                    .and_then(|i| scratch.get(i))
                    .and_then(|m| m.try_lock().ok());
                let s: &mut Scratch<T> = match guard.as_deref_mut() {
                    Some(s) => s,
                    None => own.insert(Scratch::default()),
                };
                s.tmp.resize(w, T::ZERO);
                s.acc.resize(free, Vec::new());
                s.acc.iter_mut().for_each(|a| a.resize(w, T::ZERO));
                s.y.resize(free, Vec::new());
                let j0 = band * band_rows;
                let j1 = (j0 + band_rows).min(h);
                let (f0, f1) = (j0.saturating_sub(halo), (j1 + halo).min(h));
                let (y0, y1) = (j0.saturating_sub(y_halo), (j1 + y_halo).min(h));
                // The rows of y and of the front's residual stream
                // through rings: rear row p reads front rows within
                // `halo` of it and y rows within `y_halo`, so rings of
                // 2 halo + 1 and 2 y_halo + 1 rows hold all it needs,
                // in cache whatever the band's height. Each row is
                // formed once per band by the same operations as in
                // every band that forms it.
                let (ry, rf) = ((2 * y_halo + 1).min(y1 - y0), (2 * halo + 1).min(f1 - f0));
                let Scratch {
                    tmp,
                    acc,
                    front: front_ring,
                    y: y_ring,
                    clamped: clamped_ring,
                    near,
                    near_tmp,
                } = s;
                y_ring.iter_mut().for_each(|r| r.resize(ry * w, T::ZERO));
                front_ring.resize(rf * w, T::ZERO);
                if front_aware.is_some() {
                    clamped_ring.resize(rf * w, false);
                    near.resize(w, false);
                    near_tmp.resize(w, false);
                }
                let (mut y_next, mut f_next) = (y0, f0);
                let mut sums = StepSums::default();
                // y = clamp(x + beta (x - x_prev)) on rows up to `end`.
                let fill_y = |y_ring: &mut Vec<Vec<T>>, y_next: &mut usize, end: usize| {
                    for q in *y_next..end {
                        for (l, yr) in y_ring.iter_mut().enumerate() {
                            let rows = q * w..(q + 1) * w;
                            let (xl, pl) = (&x[l][rows.clone()], &x_prev[l][rows]);
                            momentum_row(xl, pl, beta, bounds[l + 1], &mut yr[(q % ry) * w..][..w]);
                        }
                    }
                    *y_next = (*y_next).max(end);
                };
                for p in j0..j1 {
                    // The front rows through p + halo, each with the y
                    // rows it reads.
                    while f_next < (p + halo + 1).min(f1) {
                        let pf = f_next;
                        fill_y(y_ring, &mut y_next, (pf + front_y_half + 1).min(y1));
                        let y_row = |l: usize, q: usize| &y_ring[l][(q % ry) * w..][..w];
                        let acc = &mut acc[0];
                        op.h[0][1].mul_row(pf, |q| y_row(0, q), tmp, acc);
                        for l in 1..free {
                            op.h[0][l + 1].mul_add_row(pf, |q| y_row(l, q), tmp, acc);
                        }
                        // The rear rows read the front's residual
                        // a_0 - A* ([`Problem`]: H_k0 (a_0 - A*) = (H a)_k's
                        // front part less H_k0 A* = b_k).
                        let res = &mut front_ring[(pf % rf) * w..][..w];
                        let t = &target[pf * w..][..w];
                        let own = (j0..j1).contains(&pf);
                        if own {
                            let fr = &mut front_out[(pf - j0) * w..][..w];
                            for ((f, &r), &tv) in fr.iter_mut().zip(acc.iter()).zip(t) {
                                *f = bounds[0].clamp(tv - r.f64() / nv);
                            }
                            // J's front term, with the rear planes' A* . r.
                            sums.quad += front_quad(fr, acc, t, nv);
                            for ((e, &f), &tv) in res.iter_mut().zip(fr.iter()).zip(t) {
                                *e = T::of(f - tv);
                            }
                        } else if front_aware.is_some() {
                            // A halo row: its residual and which of its
                            // front pixels count clamped, from one front
                            // value each (no count is written here).
                            let cl = &mut clamped_ring[(pf % rf) * w..][..w];
                            let old = &counts[pf * w..][..w];
                            for ((((e, c), &st), &r), &tv) in res
                                .iter_mut()
                                .zip(cl.iter_mut())
                                .zip(old)
                                .zip(acc.iter())
                                .zip(t)
                            {
                                let a = bounds[0].clamp(tv - r.f64() / nv);
                                *e = T::of(a - tv);
                                *c = FrontAware::counts_clamped(st, a, bounds[0]).1;
                            }
                        } else {
                            for ((e, &r), &tv) in res.iter_mut().zip(acc.iter()).zip(t) {
                                *e = T::of(bounds[0].clamp(tv - r.f64() / nv) - tv);
                            }
                        }
                        if own && front_aware.is_some() {
                            // An owned row: which front pixels count
                            // clamped, and their counts for the next sweep.
                            let cl = &mut clamped_ring[(pf % rf) * w..][..w];
                            let old = &counts[pf * w..][..w];
                            let fr = &front_out[(pf - j0) * w..][..w];
                            let out = counts_out
                                .as_deref_mut()
                                .map(|c| &mut c[(pf - j0) * w..][..w])
                                .expect("the front-aware metric's counts");
                            for (((c, o), &st), &a) in
                                cl.iter_mut().zip(out.iter_mut()).zip(old).zip(fr)
                            {
                                (*o, *c) = FrontAware::counts_clamped(st, a, bounds[0]);
                            }
                        }
                        f_next += 1;
                    }
                    // The rear rows: H a, gradient, J's terms, the step.
                    fill_y(y_ring, &mut y_next, (p + rear_y_half + 1).min(y1));
                    let y_row = |l: usize, q: usize| &y_ring[l][(q % ry) * w..][..w];
                    let front_row = |q: usize| &front_ring[(q % rf) * w..][..w];
                    let row = p * w..(p + 1) * w;
                    // The rear row's step starts from the ring's row
                    // of y, in T: the point whose products these are.
                    let y_own = |l: usize| y_row(l, p);
                    if let Some(m) = front_aware {
                        // The rear pixels seen through a front pixel that
                        // counts clamped: its rows within reach, then
                        // along x.
                        let (rx, ryf) = m.reach;
                        near_tmp.fill(false);
                        for q in p.saturating_sub(ryf)..(p + ryf + 1).min(h) {
                            let cl = &clamped_ring[(q % rf) * w..][..w];
                            for (n, &c) in near_tmp.iter_mut().zip(cl) {
                                *n |= c;
                            }
                        }
                        near.copy_from_slice(near_tmp);
                        for d in 1..=rx.min(w) {
                            for (n, &c) in near[d..].iter_mut().zip(&near_tmp[..w - d]) {
                                *n |= c;
                            }
                            for (n, &c) in near[..w - d].iter_mut().zip(&near_tmp[d..]) {
                                *n |= c;
                            }
                        }
                    }
                    for k in 1..nl {
                        let acc = &mut acc[k - 1];
                        op.h[k][0].mul_row(p, front_row, tmp, acc);
                        for l in 0..free {
                            op.h[k][l + 1].mul_add_row(p, |q| y_row(l, q), tmp, acc);
                        }
                        let d = diagonal[k];
                        if d != 0.0 {
                            let d = T::of(d);
                            for (a, &yv) in acc.iter_mut().zip(y_row(k - 1, p)) {
                                *a = *a + d * yv;
                            }
                        }
                        // b_k beyond H_k0 A* (a temporal term's), if any.
                        let ek = extra[k].as_deref().map_or(&zeros[..], |e| &e[row.clone()]);
                        let (yk, xo) = (y_own(k - 1), &x[k - 1][row.clone()]);
                        let xn = &mut new_rows[k - 1][(p - j0) * w..][..w];
                        let hk = held.map(|hd| &hd[k - 1][row.clone()]);
                        let r = if let Some(m) = front_aware {
                            let (clamped, free) = m.row(p);
                            let st = SelectedRow {
                                near,
                                clamped,
                                free,
                            };
                            rear_step::<T, _, CERT>(
                                acc, ek, yk, xo, xn, hk, bounds[k], st, nv, step_gain,
                            )
                        } else if let Some(st) = metric.diagonal_row(k - 1, p) {
                            rear_step::<T, _, CERT>(
                                acc, ek, yk, xo, xn, hk, bounds[k], st, nv, step_gain,
                            )
                        } else {
                            continue;
                        };
                        sums.merge(r);
                    }
                    if let Metric::Blocks(blocks) = metric {
                        // Both rear layers' rows at once: each pixel's pair.
                        let ek =
                            |k: usize| extra[k].as_deref().map_or(&zeros[..], |e| &e[row.clone()]);
                        let (n0, n1) = new_rows.split_at_mut(1);
                        let r = rear_step_blocks::<T, CERT>(
                            BlockRowStep {
                                rows: RunRows {
                                    ha: [&acc[0], &acc[1]],
                                    b: [ek(1), ek(2)],
                                    y: [y_own(0), y_own(1)],
                                    x_old: [&x[0][row.clone()], &x[1][row.clone()]],
                                    held: held.map(|hd| [&hd[0][row.clone()], &hd[1][row.clone()]]),
                                },
                                bounds: [bounds[1], bounds[2]],
                                blocks: blocks.row(p),
                                extra: extra[1].is_some() || extra[2].is_some(),
                            },
                            [
                                &mut n0[0][(p - j0) * w..][..w],
                                &mut n1[0][(p - j0) * w..][..w],
                            ],
                            nv,
                            step_gain,
                        );
                        sums.merge(r);
                    }
                }
                sums
            })
            .collect();
        let np = target.len() as f64;
        let mut sums = StepSums::default();
        for r in per_band {
            sums.merge(r);
        }
        StepOutcome {
            objective: ((sums.quad + self.c) / (nv * np)).max(0.0),
            // The row kernel measures in the metric's step: the gain's
            // share divided out once here.
            measure: sums.measure / step_gain,
            optimality: sums.optimality,
            uphill: sums.uphill / step_gain,
            gap: sums.gap / np,
        }
    }
}

/// Outputs per step of the per-pixel loops: fixed lanes of partial sums,
/// so the sums vectorise and their order does not depend on anything but
/// the row length.
const LANES: usize = 8;

/// One row of the momentum point, `y = clamp(x + beta (x - x_prev))`,
/// formed in `f64` and rounded to `T` (the ring's rows).
#[inline(always)]
fn momentum_row<T: Real>(x: &[f64], x_prev: &[f64], beta: f64, bound: Bounds, out: &mut [T]) {
    for ((o, &xv), &pv) in out.iter_mut().zip(x).zip(x_prev) {
        *o = T::of(bound.clamp(xv + beta * (xv - pv)));
    }
}

/// Lanes `i..i + LANES` of `v` as `f64`s (exact).
#[inline(always)]
fn group_f64<T: Real>(v: &[T], i: usize) -> [f64; LANES] {
    let g: &[T; LANES] = v[i..i + LANES].try_into().unwrap();
    g.map(T::f64)
}

/// The front row's share of `J` ([`super::problem::front_term`] of each
/// pixel's front value, rear sum `acc` and target), in [`LANES`] partial
/// sums (pixel `i` into lane `i % LANES`, the tail into lanes `0..`),
/// added in order. Whole groups come from fixed-size arrays, so that the
/// loop needs no bounds checks and vectorises.
#[inline(always)]
fn front_quad<T: Real>(f: &[f64], acc: &[T], t: &[f64], nv: f64) -> f64 {
    use super::problem::front_term;
    let n = f.len();
    let (acc, t) = (&acc[..n], &t[..n]);
    let mut lanes = [0.0; LANES];
    let full = n / LANES * LANES;
    for ((fg, rg), tg) in f[..full]
        .chunks_exact(LANES)
        .zip(acc[..full].chunks_exact(LANES))
        .zip(t[..full].chunks_exact(LANES))
    {
        let (fg, rg, tg): (&[f64; LANES], &[T; LANES], &[f64; LANES]) = (
            fg.try_into().unwrap(),
            rg.try_into().unwrap(),
            tg.try_into().unwrap(),
        );
        for j in 0..LANES {
            lanes[j] += front_term(fg[j], rg[j].f64(), tg[j], nv);
        }
    }
    for (j, i) in (full..n).enumerate() {
        lanes[j] += front_term(f[i], acc[i].f64(), t[i], nv);
    }
    lanes.iter().sum()
}

/// One row of a rear layer, `ha` holding `(Ha)_k - H_k0 A*` and `b` the
/// rest of `b_k` (a temporal term's, else zeros; [`Problem`]): `J`'s term
/// `y (ha - 2 b)` (the front pass adds `A* . r`), the step
/// `x_new = clamp(y - gain step_p 2/V (ha - b))` (held pixels: `x_old`), and
/// the row's `max |y - x_new| / step_p` and
/// `sum (y - x_new) / step_p (x_new - x_old)` (the caller divides both by
/// the gain), gap terms and `max |y - clamp(y - grad)|` (free pixels).
/// `metric` is the row's steps and their inverses
/// ([`super::metric::Diagonal::row`]).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rear_step<T: Real, M: MetricRow, const CERT: bool>(
    ha: &[T],
    b: &[f64],
    y: &[T],
    x_old: &[f64],
    x_new: &mut [f64],
    held: Option<&[bool]>,
    bound: Bounds,
    metric: M,
    nv: f64,
    gain: f64,
) -> StepSums {
    match held {
        None => rear_step_lanes::<T, M, false, CERT>(
            ha,
            b,
            y,
            x_old,
            x_new,
            &[],
            bound,
            metric,
            nv,
            gain,
        ),
        Some(hd) => {
            rear_step_lanes::<T, M, true, CERT>(ha, b, y, x_old, x_new, hd, bound, metric, nv, gain)
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rear_step_lanes<T: Real, M: MetricRow, const HELD: bool, const CERT: bool>(
    ha: &[T],
    b: &[f64],
    y: &[T],
    x_old: &[f64],
    x_new: &mut [f64],
    held: &[bool],
    bound: Bounds,
    metric: M,
    nv: f64,
    gain: f64,
) -> StepSums {
    let n = ha.len();
    // One length for every row, so that the indexing below needs no checks.
    let (b, y, x_old, x_new) = (&b[..n], &y[..n], &x_old[..n], &mut x_new[..n]);
    let metric = metric.prefix(n);
    let held = if HELD { &held[..n] } else { held };
    let k = LaneConstants {
        g: 2.0 / nv,
        gain,
        bound,
    };
    let mut acc = Lanes::default();
    // Whole groups of lanes from fixed-size arrays (so that the lanes are
    // vector registers), then the tail in lanes 0..: the same operations
    // on every pixel either way.
    let full = n / LANES * LANES;
    let group = |v: &[f64], i: usize| -> [f64; LANES] { v[i..i + LANES].try_into().unwrap() };
    for i in (0..full).step_by(LANES) {
        let (h, bv, yv) = (group_f64(ha, i), group(b, i), group_f64(y, i));
        let xo = group(x_old, i);
        let (st, cv) = metric.group(i);
        let mut nx = [0.0; LANES];
        for j in 0..LANES {
            let hold = HELD && held[i + j];
            nx[j] = acc.add::<CERT>(j, &k, hold, h[j], bv[j], yv[j], xo[j], st[j], cv[j]);
        }
        x_new[i..i + LANES].copy_from_slice(&nx);
    }
    for (j, p) in (full..n).enumerate() {
        let hold = HELD && held[p];
        let (st, cv) = metric.at(p);
        x_new[p] = acc.add::<CERT>(j, &k, hold, ha[p].f64(), b[p], y[p].f64(), x_old[p], st, cv);
    }
    acc.totals()
}

/// A row of a diagonal metric: each pixel's step and curvature bound.
trait MetricRow: Copy {
    /// The row's first `n` pixels (so that the lanes need no checks).
    fn prefix(self, n: usize) -> Self;
    fn at(&self, i: usize) -> (f64, f64);
    fn group(&self, i: usize) -> ([f64; LANES], [f64; LANES]);
}

/// A fixed row of steps and curvature bounds ([`Metric::diagonal_row`]).
impl MetricRow for (&[f64], &[f64]) {
    #[inline(always)]
    fn prefix(self, n: usize) -> Self {
        (&self.0[..n], &self.1[..n])
    }
    #[inline(always)]
    fn at(&self, i: usize) -> (f64, f64) {
        (self.0[i], self.1[i])
    }
    #[inline(always)]
    fn group(&self, i: usize) -> ([f64; LANES], [f64; LANES]) {
        let g = |v: &[f64]| -> [f64; LANES] { v[i..i + LANES].try_into().unwrap() };
        (g(self.0), g(self.1))
    }
}

/// The front-aware metric's row ([`super::metric::FrontAware::row`]): per
/// pixel the clamped row's values where `near`, else the free row's.
#[derive(Clone, Copy)]
struct SelectedRow<'a> {
    near: &'a [bool],
    clamped: (&'a [f64], &'a [f64]),
    free: (&'a [f64], &'a [f64]),
}

impl MetricRow for SelectedRow<'_> {
    #[inline(always)]
    fn prefix(self, n: usize) -> Self {
        Self {
            near: &self.near[..n],
            clamped: self.clamped.prefix(n),
            free: self.free.prefix(n),
        }
    }
    #[inline(always)]
    fn at(&self, i: usize) -> (f64, f64) {
        if self.near[i] {
            self.clamped.at(i)
        } else {
            self.free.at(i)
        }
    }
    #[inline(always)]
    fn group(&self, i: usize) -> ([f64; LANES], [f64; LANES]) {
        let ((cs, cc), (fs, fc)) = (self.clamped.group(i), self.free.group(i));
        let near: &[bool; LANES] = self.near[i..i + LANES].try_into().unwrap();
        let (mut s, mut c) = ([0.0; LANES], [0.0; LANES]);
        for j in 0..LANES {
            (s[j], c[j]) = if near[j] {
                (cs[j], cc[j])
            } else {
                (fs[j], fc[j])
            };
        }
        (s, c)
    }
}

/// One row of both rear layers for [`rear_step_blocks`]: the rows' values
/// ([`RunRows`]), the bounds and the row's pixel blocks.
struct BlockRowStep<'r, T> {
    rows: RunRows<'r, T>,
    bounds: [Bounds; 2],
    blocks: &'r BlockRow,
    /// Whether either `b` row holds anything (a temporal term); else both
    /// are zeros and the step leaves them out (the same values: `h - 0`
    /// is `h`).
    extra: bool,
}

/// [`rear_step`] for two rear layers in the block metric: each pixel's
/// pair steps together ([`block_step`]; a held pixel's interval is its
/// value). The row's terms are as [`rear_step`]'s, with the gradient
/// mapping `B (y - x_new)` (times the gain) in place of `c_p (y - x_new)`:
/// `max |B (y - x_new)|` over the free pixels and
/// `sum B (y - x_new) . (x_new - x_old)`, the caller dividing both by the
/// gain. The row goes in three runs: the pixels before the row's uniform
/// blocks, the uniform ones (one block for all, no coefficient loads), and
/// those after ([`BlockRow`]); each run's sums go into the lanes from lane
/// 0, in run order.
#[inline(always)]
fn rear_step_blocks<T: Real, const CERT: bool>(
    r: BlockRowStep<T>,
    x_new: [&mut [f64]; 2],
    nv: f64,
    gain: f64,
) -> StepSums {
    let n = r.rows.ha[0].len();
    let (lo, hi) = r.blocks.interior;
    let (lo, hi) = (lo.min(n), hi.min(n).max(lo.min(n)));
    let mut acc = Lanes::default();
    let [x0, x1] = x_new;
    let k = PairConstants {
        g: 2.0 / nv,
        gain,
        bounds: r.bounds,
    };
    let view = r.blocks.view();
    for (run, (a, b)) in [(0, lo), (lo, hi), (hi, n)].into_iter().enumerate() {
        if a == b {
            continue;
        }
        let part = r.rows.range(a, b);
        let out = [&mut x0[a..b], &mut x1[a..b]];
        if run == 1 {
            block_run::<T, CERT, _>(&part, r.blocks.uniform, out, &k, &mut acc, r.extra);
        } else {
            block_run::<T, CERT, _>(&part, view.range(a, b), out, &k, &mut acc, r.extra);
        }
    }
    acc.totals()
}

/// Both rear layers' values along a run of pixels: per layer its
/// `(Ha)_k - H_k0 A*`, the rest of `b_k`, `y`, the previous iterate and the
/// held pixels.
struct RunRows<'r, T> {
    ha: [&'r [T]; 2],
    b: [&'r [f64]; 2],
    y: [&'r [T]; 2],
    x_old: [&'r [f64]; 2],
    held: Option<[&'r [bool]; 2]>,
}

impl<'r, T> RunRows<'r, T> {
    /// The pixels `a..b`.
    fn range(&self, a: usize, b: usize) -> Self {
        let cut = |v: [&'r [f64]; 2]| [&v[0][a..b], &v[1][a..b]];
        RunRows {
            ha: [&self.ha[0][a..b], &self.ha[1][a..b]],
            b: cut(self.b),
            y: [&self.y[0][a..b], &self.y[1][a..b]],
            x_old: cut(self.x_old),
            held: self.held.map(|[h0, h1]| [&h0[a..b], &h1[a..b]]),
        }
    }
}

/// Pixels per chunk of [`block_run`] (a multiple of [`LANES`]): the
/// chunk's ten rows of values stay in the first-level cache between the
/// steps and the sums.
const BLOCK_CHUNK: usize = 256;

/// The steps and the sums of one run of pixels whose blocks come from
/// `blocks`, chunk by chunk ([`BLOCK_CHUNK`]; the chunks start on lane
/// boundaries, so pixel `i` of the run goes into lane `i % LANES`
/// whatever the chunking), each chunk by the [`block_chunk`] for the
/// run's held pixels and `b` terms.
#[inline(always)]
fn block_run<T: Real, const CERT: bool, S: BlockSource>(
    r: &RunRows<T>,
    blocks: S,
    x_new: [&mut [f64]; 2],
    k: &PairConstants,
    acc: &mut Lanes,
    extra: bool,
) {
    let n = r.ha[0].len();
    let [x0, x1] = x_new;
    let mut a = 0;
    while a < n {
        let b = (a + BLOCK_CHUNK).min(n);
        let (part, src) = (&r.range(a, b), blocks.range(a, b));
        let out = [&mut x0[a..b], &mut x1[a..b]];
        match (r.held.is_some(), extra) {
            (false, false) => block_chunk::<T, false, false, CERT, S>(part, src, out, k, acc),
            (false, true) => block_chunk::<T, false, true, CERT, S>(part, src, out, k, acc),
            (true, false) => block_chunk::<T, true, false, CERT, S>(part, src, out, k, acc),
            (true, true) => block_chunk::<T, true, true, CERT, S>(part, src, out, k, acc),
        }
        a = b;
    }
}

/// One chunk of [`block_run`].
#[inline(always)]
fn block_chunk<T: Real, const HELD: bool, const EXTRA: bool, const CERT: bool, S: BlockSource>(
    r: &RunRows<T>,
    blocks: S,
    x_new: [&mut [f64]; 2],
    k: &PairConstants,
    acc: &mut Lanes,
) {
    let n = r.ha[0].len();
    // One length for every row, so that the indexing below needs no checks.
    let ha = [&r.ha[0][..n], &r.ha[1][..n]];
    let b = [&r.b[0][..n], &r.b[1][..n]];
    let y = [&r.y[0][..n], &r.y[1][..n]];
    let x_old = [&r.x_old[0][..n], &r.x_old[1][..n]];
    let blocks = blocks.range(0, n);
    let [x0, x1] = x_new;
    let (x0, x1) = (&mut x0[..n], &mut x1[..n]);
    let no_hold: &[bool] = &[];
    let held = match r.held {
        Some([a, b]) if HELD => [&a[..n], &b[..n]],
        _ => [no_hold, no_hold],
    };
    let g = k.g;
    let hold = |i: usize| {
        if HELD {
            [held[0][i], held[1][i]]
        } else {
            [false; 2]
        }
    };
    // The steps, pixel by pixel: a straight-line body (the box problem's
    // candidates selected, not branched to), which the loop vectoriser
    // takes as it is.
    for i in 0..n {
        let hd = hold(i);
        let yv = [y[0][i].f64(), y[1][i].f64()];
        let xo = [x_old[0][i], x_old[1][i]];
        let bv = if EXTRA { [b[0][i], b[1][i]] } else { [0.0; 2] };
        let gr = [g * (ha[0][i].f64() - bv[0]), g * (ha[1][i].f64() - bv[1])];
        let lo = [
            if hd[0] { xo[0] } else { k.bounds[0].lo },
            if hd[1] { xo[1] } else { k.bounds[1].lo },
        ];
        let hi = [
            if hd[0] { xo[0] } else { k.bounds[0].hi },
            if hd[1] { xo[1] } else { k.bounds[1].hi },
        ];
        let nx = block_step(gr, yv, &blocks.at(i), lo, hi, k.gain);
        x0[i] = nx[0];
        x1[i] = nx[1];
    }
    // The run's terms from the steps taken, in lanes.
    let (x0, x1) = (&*x0, &*x1);
    let full = n / LANES * LANES;
    let group = |v: &[f64], i: usize| -> [f64; LANES] { v[i..i + LANES].try_into().unwrap() };
    for i in (0..full).step_by(LANES) {
        let zero = [0.0; LANES];
        let (h0, h1) = (group_f64(ha[0], i), group_f64(ha[1], i));
        let (b0, b1) = if EXTRA {
            (group(b[0], i), group(b[1], i))
        } else {
            (zero, zero)
        };
        let (y0, y1) = (group_f64(y[0], i), group_f64(y[1], i));
        let (n0, n1) = (group(x0, i), group(x1, i));
        let (o0, o1) = (group(x_old[0], i), group(x_old[1], i));
        for j in 0..LANES {
            let m = blocks.at(i + j);
            acc.add_pair::<CERT>(
                j,
                k,
                hold(i + j),
                [h0[j], h1[j]],
                [b0[j], b1[j]],
                [y0[j], y1[j]],
                [n0[j], n1[j]],
                [o0[j], o1[j]],
                [m.m11, m.m12, m.m22],
            );
        }
    }
    for (j, p) in (full..n).enumerate() {
        let m = blocks.at(p);
        acc.add_pair::<CERT>(
            j,
            k,
            hold(p),
            [ha[0][p].f64(), ha[1][p].f64()],
            if EXTRA { [b[0][p], b[1][p]] } else { [0.0; 2] },
            [y[0][p].f64(), y[1][p].f64()],
            [x0[p], x1[p]],
            [x_old[0][p], x_old[1][p]],
            [m.m11, m.m12, m.m22],
        );
    }
}

/// What every pixel pair of a row of [`rear_step_blocks`] shares.
struct PairConstants {
    /// `2 / V`: the per-pixel gradient's factor.
    g: f64,
    gain: f64,
    bounds: [Bounds; 2],
}

/// Per-lane partial sums of [`rear_step_lanes`].
#[derive(Default)]
struct Lanes {
    quad: [f64; LANES],
    meas: [f64; LANES],
    up: [f64; LANES],
    gap: [f64; LANES],
    opt: [f64; LANES],
}

/// What every pixel of a row of [`rear_step_lanes`] shares.
struct LaneConstants {
    /// `2 / V`: the per-pixel gradient's factor.
    g: f64,
    gain: f64,
    bound: Bounds,
}

impl Lanes {
    /// The lanes' sums, lane by lane in order.
    #[inline(always)]
    fn totals(&self) -> StepSums {
        StepSums {
            quad: self.quad.iter().sum(),
            measure: self.meas.iter().copied().fold(0.0, f64::max),
            uphill: self.up.iter().sum(),
            gap: self.gap.iter().sum(),
            optimality: self.opt.iter().copied().fold(0.0, f64::max),
        }
    }

    /// One pixel of [`rear_step_lanes`] in lane `j`: its terms added to
    /// the lane's sums, and its new value returned. Branch free: the gap
    /// term is `g+ (y - lo) + g- (y - hi)` ([`Bounds::gap_term`] for
    /// finite bounds, the same value), held pixels select rather than skip,
    /// and the maxima compare (no operand is NaN).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn add<const CERT: bool>(
        &mut self,
        j: usize,
        k: &LaneConstants,
        hold: bool,
        h: f64,
        bv: f64,
        yv: f64,
        x_old: f64,
        step: f64,
        curv: f64,
    ) -> f64 {
        let max = |a: f64, b: f64| if b > a { b } else { a };
        let bound = k.bound;
        self.quad[j] += yv * (h - 2.0 * bv);
        let gr = k.g * (h - bv);
        let free = bound.clamp(yv - k.gain * step * gr);
        let nx = if hold { x_old } else { free };
        let term = max(gr, 0.0) * (yv - bound.lo) + gr.min(0.0) * (yv - bound.hi);
        self.gap[j] += if hold { 0.0 } else { term };
        if CERT {
            let o = if hold {
                0.0
            } else {
                (yv - bound.clamp(yv - gr)).abs()
            };
            self.opt[j] = max(self.opt[j], o);
        }
        let d = if hold { 0.0 } else { yv - nx };
        self.meas[j] = max(self.meas[j], d.abs() * curv);
        self.up[j] += d * curv * (nx - x_old);
        nx
    }

    /// One pixel pair of [`block_run`] in lane `j` (rear
    /// layers 1 and 2 at one pixel, with the new values `nx` of the step
    /// taken and the pixel block's `m11, m12, m22`): their terms added to
    /// the lane's sums in layer order. Branch free, as [`Self::add`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn add_pair<const CERT: bool>(
        &mut self,
        j: usize,
        k: &PairConstants,
        hold: [bool; 2],
        h: [f64; 2],
        bv: [f64; 2],
        yv: [f64; 2],
        nx: [f64; 2],
        x_old: [f64; 2],
        [m11, m12, m22]: [f64; 3],
    ) {
        let max = |a: f64, b: f64| if b > a { b } else { a };
        let d = [
            if hold[0] { 0.0 } else { yv[0] - nx[0] },
            if hold[1] { 0.0 } else { yv[1] - nx[1] },
        ];
        let bd = [m11 * d[0] + m12 * d[1], m12 * d[0] + m22 * d[1]];
        for m in 0..2 {
            let bound = k.bounds[m];
            self.quad[j] += yv[m] * (h[m] - 2.0 * bv[m]);
            let gr = k.g * (h[m] - bv[m]);
            let term = max(gr, 0.0) * (yv[m] - bound.lo) + gr.min(0.0) * (yv[m] - bound.hi);
            self.gap[j] += if hold[m] { 0.0 } else { term };
            if CERT {
                let o = if hold[m] {
                    0.0
                } else {
                    (yv[m] - bound.clamp(yv[m] - gr)).abs()
                };
                self.opt[j] = max(self.opt[j], o);
            }
            let a = if hold[m] { 0.0 } else { bd[m].abs() };
            self.meas[j] = max(self.meas[j], a);
            self.up[j] += bd[m] * (nx[m] - x_old[m]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::{DisplayFile, DisplayOverrides};
    use crate::model::Geometry;
    use crate::solver::metric::FREE_SWEEPS;
    use crate::solver::problem::Evaluator;

    /// `paper-hdr-3` with `layers` layers (and a gap override).
    fn paper(layers: usize, gap_mm: Option<f64>) -> crate::display::Display {
        DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&DisplayOverrides {
                layers: Some(layers),
                gap_mm,
                ..Default::default()
            })
            .unwrap()
    }

    /// The fused step against the block-by-block evaluator at the
    /// extrapolated point `y = clamp(x + beta (x - x_prev))` formed here
    /// image-wide: the same front, the same steps bit for bit (held pixels
    /// kept), `J` and the restart sum to rounding; over several bands, a
    /// partial last band and an image shorter than the halo, with the
    /// extrapolation clamped on some pixels.
    #[test]
    fn fused_step_equals_the_evaluator() {
        // The last case is two layers close enough for the front-aware
        // metric (a 0.05 mm spacer).
        for (layers, w, h, gap_mm) in [
            (3, 37, 150, 1.5),
            (2, 20, 64, 1.5),
            (4, 9, 7, 1.5),
            (2, 24, 70, 0.05),
        ] {
            let d = paper(layers, Some(gap_mm));
            let op = NormalOperator::new(Geometry::new(&d, w, h));
            let bounds = Bounds::of_display(&d);
            let np = w * h;
            let wave = |p: usize, f: f64| ((p as f64) * f).sin();
            let target: Vec<f64> = (0..np).map(|p| 1.5 + 1.4 * wave(p, 0.37)).collect();
            // Every other rear layer with a temporal term.
            let previous: Vec<Option<Vec<f64>>> = (1..layers)
                .map(|k| {
                    (k % 2 == 1).then(|| {
                        (0..np)
                            .map(|p| 0.5 + 0.3 * wave(p, 0.9 + k as f64))
                            .collect()
                    })
                })
                .collect();
            for prior in [
                None,
                Some(crate::solver::problem::Prior {
                    weight: 0.7,
                    previous,
                }),
            ] {
                let problem = Problem::with_prior(&op, &target, &bounds, prior.as_ref());
                let rear = |s: f64| -> Vec<Vec<f64>> {
                    (1..layers)
                        .map(|k| {
                            (0..np)
                                .map(|p| bounds[k].clamp(0.6 + 0.7 * wave(p, s + k as f64)))
                                .collect()
                        })
                        .collect()
                };
                let (x_old, x_prev) = (rear(0.11), rear(0.53));
                let beta = 0.8;
                let y: Vec<Vec<f64>> = (0..layers - 1)
                    .map(|k| {
                        (0..np)
                            .map(|p| {
                                let (xv, pv) = (x_old[k][p], x_prev[k][p]);
                                bounds[k + 1].clamp(xv + beta * (xv - pv))
                            })
                            .collect()
                    })
                    .collect();
                assert!(
                    (0..layers - 1).any(|k| (0..np).any(|p| {
                        let (xv, pv) = (x_old[k][p], x_prev[k][p]);
                        y[k][p] != xv + beta * (xv - pv)
                    })),
                    "some extrapolations are clamped"
                );
                let held: Vec<Vec<bool>> = (1..layers)
                    .map(|k| (0..np).map(|p| (p * 7 + k) % 5 == 0).collect())
                    .collect();
                let mut ev = Evaluator::new(&problem);
                let j = ev.eval(&y);
                if let Some(prior) = &prior {
                    // The folded term is J plus W/P sum (y - a')^2, and its
                    // gradient 2 W (y - a') on top of J's.
                    let plain = Problem::new(&op, &target, &bounds);
                    let mut ev0 = Evaluator::new(&plain);
                    let j0 = ev0.eval(&y);
                    let planes: Vec<&[f64]> = y.iter().map(|v| v.as_slice()).collect();
                    let t = prior.value(&planes);
                    assert!(t > 0.0 && (j - j0 - t).abs() <= 1e-12 * j, "{j} {j0} {t}");
                    for (k, prev) in prior.previous.iter().enumerate() {
                        for p in 0..np {
                            let extra = prev.as_ref().map_or(0.0, |a| 2.0 * 0.7 * (y[k][p] - a[p]));
                            let (g, g0) = (ev.grad[k + 1][p], ev0.grad[k + 1][p]);
                            assert!(
                                (g - g0 - extra).abs() <= 1e-12 * (1.0 + g.abs()),
                                "{g} {g0} {extra}"
                            );
                        }
                    }
                }
                let hd = Some(held.as_slice());
                for (hold, gain, kind) in [
                    (None, 1.0, StepMetric::RowSums),
                    (hd, 1.0, StepMetric::RowSums),
                    (hd, 1.3, StepMetric::RowSums),
                    (None, 1.0, StepMetric::Blocks),
                    (hd, 1.3, StepMetric::Blocks),
                ] {
                    let mut fused = FusedStep::new(&problem, kind);
                    fused.step_gain = gain;
                    let mut x_new = vec![vec![f64::NAN; np]; layers - 1];
                    assert_eq!(
                        matches!(fused.metric, Metric::FrontAware(_)),
                        kind == StepMetric::Blocks && gap_mm < 1.0 && prior.is_none(),
                        "the front-aware metric on close layers without a strong temporal term"
                    );
                    if let Metric::FrontAware(_) = fused.metric {
                        // Sweeps at the same point until the free front
                        // pixels count free.
                        for _ in 0..FREE_SWEEPS {
                            fused.step::<f64>(&x_old, &x_prev, beta, &mut x_new, hold);
                            fused.observe_front();
                        }
                    }
                    let out = fused.step::<f64>(&x_old, &x_prev, beta, &mut x_new, hold);
                    assert_eq!(fused.front, ev.front, "{layers} layers {w}x{h}");
                    let (mut measure, mut uphill, mut gap) = (0.0f64, 0.0, 0.0);
                    let mut optimality = 0.0f64;
                    let is_held = |k: usize, p: usize| hold.is_some_and(|hd| hd[k][p]);
                    // The step the metric takes from y with the evaluator's
                    // gradient, and its gradient mapping (times the gain).
                    let mut want = vec![vec![0.0; np]; layers - 1];
                    let mut mapping = vec![vec![0.0; np]; layers - 1];
                    match &fused.metric {
                        Metric::FrontAware(m) => {
                            // Near: seen through a front pixel at a bound.
                            let (rx, ry) = m.reach;
                            let at_bound = |q: usize| {
                                let a = ev.front[q];
                                a <= bounds[0].lo || a >= bounds[0].hi
                            };
                            let mut near_count = 0;
                            for p in 0..np {
                                let (i, j) = (p % w, p / w);
                                let near = (j.saturating_sub(ry)..(j + ry + 1).min(h)).any(|jj| {
                                    (i.saturating_sub(rx)..(i + rx + 1).min(w))
                                        .any(|ii| at_bound(jj * w + ii))
                                });
                                near_count += usize::from(near);
                                let ((cs, cc), (fs, fc)) = m.row(j);
                                let (step, c) = if near { (cs[i], cc[i]) } else { (fs[i], fc[i]) };
                                assert!(near || c < cc[i] / 4.0, "free pixels step further");
                                want[0][p] = if is_held(0, p) {
                                    x_old[0][p]
                                } else {
                                    bounds[1].clamp(y[0][p] - gain * step * ev.grad[1][p])
                                };
                                let d = if is_held(0, p) {
                                    0.0
                                } else {
                                    y[0][p] - want[0][p]
                                };
                                mapping[0][p] = d * c;
                            }
                            assert!(
                                near_count > 0 && near_count < np,
                                "both kinds of pixel: {near_count} of {np} near a clamped front"
                            );
                        }
                        Metric::Diagonal(m) => {
                            assert!(kind == StepMetric::RowSums || layers != 3);
                            for k in 0..layers - 1 {
                                for p in 0..np {
                                    let (steps, curv) = m.row(k, p / w);
                                    let (step, c) = (steps[p % w], curv[p % w]);
                                    want[k][p] = if is_held(k, p) {
                                        x_old[k][p]
                                    } else {
                                        bounds[k + 1]
                                            .clamp(y[k][p] - gain * step * ev.grad[k + 1][p])
                                    };
                                    let d = if is_held(k, p) {
                                        0.0
                                    } else {
                                        y[k][p] - want[k][p]
                                    };
                                    mapping[k][p] = d * c;
                                }
                            }
                        }
                        Metric::Blocks(m) => {
                            assert!(kind == StepMetric::Blocks && layers == 3);
                            for p in 0..np {
                                let b = m.row(p / w).pixel(p % w);
                                let yv = [y[0][p], y[1][p]];
                                let (mut lo, mut hi) =
                                    ([bounds[1].lo, bounds[2].lo], [bounds[1].hi, bounds[2].hi]);
                                for k in 0..2 {
                                    if is_held(k, p) {
                                        (lo[k], hi[k]) = (x_old[k][p], x_old[k][p]);
                                    }
                                }
                                let z = block_step(
                                    [ev.grad[1][p], ev.grad[2][p]],
                                    yv,
                                    &b,
                                    lo,
                                    hi,
                                    gain,
                                );
                                let d: [f64; 2] = std::array::from_fn(|k| {
                                    if is_held(k, p) {
                                        0.0
                                    } else {
                                        yv[k] - z[k]
                                    }
                                });
                                for k in 0..2 {
                                    want[k][p] = z[k];
                                }
                                mapping[0][p] = b.m11 * d[0] + b.m12 * d[1];
                                mapping[1][p] = b.m12 * d[0] + b.m22 * d[1];
                            }
                        }
                    }
                    let mut moved = 0;
                    for k in 0..layers - 1 {
                        for p in 0..np {
                            assert_eq!(
                                x_new[k][p].to_bits(),
                                want[k][p].to_bits(),
                                "layer {k} pixel {p}"
                            );
                            uphill += mapping[k][p] * (want[k][p] - x_old[k][p]);
                            if !is_held(k, p) {
                                moved += usize::from(want[k][p] != y[k][p]);
                                measure = measure.max(mapping[k][p].abs());
                                gap += bounds[k + 1].gap_term(y[k][p], ev.grad[k + 1][p]);
                                let g = ev.grad[k + 1][p];
                                optimality = optimality
                                    .max((y[k][p] - bounds[k + 1].clamp(y[k][p] - g)).abs());
                            } else {
                                assert_eq!(want[k][p], x_old[k][p], "held");
                            }
                        }
                    }
                    assert!(moved > np / 2, "the step moves the free pixels: {moved}");
                    assert!(
                        (out.objective - j).abs() <= 1e-12 * j,
                        "{} vs {j}",
                        out.objective
                    );
                    // The gradient mapping of the step taken: the gain divided out.
                    let (measure, uphill) = (measure / gain, uphill / gain);
                    assert_eq!(out.measure, measure);
                    // The certificate is the same sweep at y, with the
                    // unit-step optimality measure added.
                    assert_eq!(out.optimality, 0.0);
                    let mut scratch = vec![vec![f64::NAN; np]; layers - 1];
                    let cert = FusedStep::new(&problem, kind).certificate(&y, &mut scratch, hold);
                    assert_eq!(cert.optimality, optimality);
                    assert!(optimality > 0.0);
                    assert_eq!((cert.objective, cert.gap), (out.objective, out.gap));
                    assert!((out.uphill - uphill).abs() <= 1e-9 * uphill.abs().max(1e-3));
                    let gap = gap / np as f64;
                    assert!(
                        gap > 0.0 && (out.gap - gap).abs() <= 1e-12 * gap,
                        "{} vs {gap}",
                        out.gap
                    );
                    // In single precision: the same step to the products'
                    // rounding (measured here: front 3.3e-7, step 1.5e-7, J
                    // 1.1e-7 and gap 8e-8 relative; bounds about ten times
                    // that), held pixels exactly where they were.
                    let mut x32 = vec![vec![f64::NAN; np]; layers - 1];
                    let single = fused.step::<f32>(&x_old, &x_prev, beta, &mut x32, hold);
                    let worst = |a: &[f64], b: &[f64]| {
                        a.iter()
                            .zip(b)
                            .map(|(u, v)| (u - v).abs())
                            .fold(0.0, f64::max)
                    };
                    let front_err = worst(&fused.front, &ev.front);
                    // The front-aware metric's pattern may differ where the
                    // rounding moves a front pixel onto or off a bound:
                    // those pixels' rear neighbours step in the other
                    // metric, so they are left out.
                    if let Metric::FrontAware(m) = &fused.metric {
                        let (rx, ry) = m.reach;
                        let at = |f: &[f64], q: usize| f[q] <= bounds[0].lo || f[q] >= bounds[0].hi;
                        for p in 0..np {
                            let (i, j) = (p % w, p / w);
                            let flips = (j.saturating_sub(ry)..(j + ry + 1).min(h)).any(|jj| {
                                (i.saturating_sub(rx)..(i + rx + 1).min(w)).any(|ii| {
                                    at(&fused.front, jj * w + ii) != at(&ev.front, jj * w + ii)
                                })
                            });
                            // The step amplifies the gradient's rounding
                            // by its length: measured in the clamped step.
                            let ((_, cc), (_, fc)) = m.row(j);
                            let ratio = cc[i] / fc[i];
                            if flips || (x32[0][p] - x_new[0][p]).abs() <= 2e-6 * ratio {
                                x32[0][p] = x_new[0][p];
                            }
                        }
                    }
                    let step_err = (0..layers - 1)
                        .map(|k| worst(&x32[k], &x_new[k]))
                        .fold(0.0, f64::max);
                    assert!(front_err > 0.0 && front_err < 3e-6, "front {front_err}");
                    assert!(step_err < 2e-6, "step {step_err}");
                    for k in 0..layers - 1 {
                        for p in (0..np).filter(|&p| is_held(k, p)) {
                            assert_eq!(x32[k][p], x_old[k][p], "held");
                        }
                    }
                    assert!(
                        (single.objective / j - 1.0).abs() < 1e-6,
                        "{} vs {j}",
                        single.objective
                    );
                    assert!(
                        (single.gap / out.gap - 1.0).abs() < 1e-5,
                        "{} vs {}",
                        single.gap,
                        out.gap
                    );
                    assert!((single.measure / out.measure - 1.0).abs() < 1e-5);
                }
            }
        }
    }

    /// The band height changes no iterate: every value is the same with
    /// bands of 16, 23, 64 and all 150 rows (one band; the rings then
    /// wrap many times), and the sums taken band by band agree to
    /// rounding.
    #[test]
    fn the_band_height_changes_no_iterate() {
        for (layers, kind) in [
            (3, StepMetric::Blocks),
            (3, StepMetric::RowSums),
            (2, StepMetric::RowSums),
        ] {
            let d = paper(layers, None);
            let (w, h) = (41, 150);
            let op = NormalOperator::new(Geometry::new(&d, w, h));
            let bounds = Bounds::of_display(&d);
            let np = w * h;
            let wave = |p: usize, f: f64| ((p as f64) * f).sin();
            let target: Vec<f64> = (0..np).map(|p| 1.5 + 1.4 * wave(p, 0.37)).collect();
            let problem = Problem::new(&op, &target, &bounds);
            let rear = |s: f64| -> Vec<Vec<f64>> {
                (1..layers)
                    .map(|k| {
                        (0..np)
                            .map(|p| bounds[k].clamp(0.6 + 0.7 * wave(p, s + k as f64)))
                            .collect()
                    })
                    .collect()
            };
            let (x_old, x_prev) = (rear(0.11), rear(0.53));
            let run = |rows: usize, single: bool| {
                let mut fused = FusedStep::new(&problem, kind);
                fused.step_gain = 1.3;
                fused.band_rows = rows;
                let mut x_new = vec![vec![f64::NAN; np]; layers - 1];
                let out = if single {
                    fused.step::<f32>(&x_old, &x_prev, 0.8, &mut x_new, None)
                } else {
                    fused.step::<f64>(&x_old, &x_prev, 0.8, &mut x_new, None)
                };
                (out, x_new, fused.front)
            };
            for single in [false, true] {
                let (out, x_new, front) = run(64, single);
                assert!(out.gap > 0.0 && out.objective > 0.0);
                for rows in [16, 23, h] {
                    let (o, x, f) = run(rows, single);
                    assert!(
                        x == x_new && f == front,
                        "{layers} layers, {rows} rows a band, f32: {single}"
                    );
                    for (a, b) in [
                        (o.objective, out.objective),
                        (o.gap, out.gap),
                        (o.uphill, out.uphill),
                    ] {
                        assert!(
                            (a - b).abs() <= 1e-12 * b.abs().max(1e-12),
                            "{a} vs {b} at {rows} rows"
                        );
                    }
                    assert_eq!(o.measure, out.measure);
                }
            }
        }
    }

    /// The metric's curvature bounds are the row sums of the rear block
    /// (against `H 1` computed image by image), and they bound the
    /// spectrum: the scaled block `D^(1/2) 2/V H_rr D^(1/2)` has its
    /// largest eigenvalue (by power iteration) at `1 / 1.01`, with the
    /// clamp-to-edge borders of every layer in the image. Its interior
    /// steps are larger than the scalar step from the spectral bound.
    #[test]
    fn metric_is_the_rear_row_sums_and_bounds_the_spectrum() {
        for layers in [2, 3, 5] {
            let d = paper(layers, None);
            let (w, h) = (40, 31);
            let op = NormalOperator::new(Geometry::new(&d, w, h));
            let np = w * h;
            let nv = op.geometry.num_views() as f64;
            let metric = super::super::metric::Diagonal::new(&op, &vec![0.0; layers]);
            let ones = vec![1.0; np];
            let mut scale = Vec::new();
            for k in 1..layers {
                let mut sum = vec![0.0; np];
                for l in 1..layers {
                    op.h[k][l].mul_add(&ones, &mut sum);
                }
                for p in 0..np {
                    let (step, curv) = metric.row(k - 1, p / w);
                    let want = 1.01 * 2.0 / nv * sum[p];
                    assert!((curv[p % w] / want - 1.0).abs() < 1e-12, "{layers} layers");
                    assert_eq!(step[p % w], 1.0 / curv[p % w]);
                }
                scale.push(
                    (0..np)
                        .map(|p| metric.row(k - 1, p / w).0[p % w].sqrt())
                        .collect::<Vec<f64>>(),
                );
            }
            // Power iteration on D^(1/2) 2/V H_rr D^(1/2).
            let mut v: Vec<Vec<f64>> = (1..layers)
                .map(|k| {
                    (0..np)
                        .map(|p| 1.0 + ((p * 31 + k * 7) % 17) as f64 / 17.0)
                        .collect()
                })
                .collect();
            let mut lambda = 0.0;
            for _ in 0..2000 {
                let norm = v.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
                v.iter_mut().flatten().for_each(|x| *x /= norm);
                let scaled: Vec<Vec<f64>> = v
                    .iter()
                    .zip(&scale)
                    .map(|(a, s)| a.iter().zip(s).map(|(x, s)| x * s).collect())
                    .collect();
                let mut out = vec![vec![0.0; np]; layers - 1];
                for k in 1..layers {
                    for l in 1..layers {
                        op.h[k][l].mul_add(&scaled[l - 1], &mut out[k - 1]);
                    }
                }
                for (o, s) in out.iter_mut().zip(&scale) {
                    for (x, s) in o.iter_mut().zip(s) {
                        *x *= s * 2.0 / nv;
                    }
                }
                lambda = v
                    .iter()
                    .flatten()
                    .zip(out.iter().flatten())
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
                v = out;
            }
            assert!(
                lambda <= 1.0 / 1.01 * (1.0 + 1e-9),
                "{layers} layers: {lambda}"
            );
            assert!(lambda >= 0.99 / 1.01, "{layers} layers: {lambda}");
            let scalar = 1.0 / (2.0 / nv * op.rear_lipschitz_bound() * 1.01);
            let interior = metric.row(0, h / 2).0[w / 2];
            assert!((interior * 1.01 * 2.0 * (layers - 1) as f64 - 1.0).abs() < 1e-12);
            if layers > 2 {
                assert!(
                    interior > 1.1 * scalar,
                    "{layers} layers: {interior} vs {scalar}"
                );
            }
        }
    }
}
