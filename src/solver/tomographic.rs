//! The fast tomographic solver.
//!
//! The front layer is unshifted in every view, so for fixed rear layers its
//! optimum is per pixel: `a_0 = clamp(A* - (1/V) sum_{k>=1} F_k a_k)`
//! (docs/model.md, "Colour" uses the same fact). Eliminating it leaves a convex,
//! smooth problem in the rear layers (partial minimisation of a convex
//! quadratic over a box), whose gradient is `2/V (H a - b)` evaluated at
//! the eliminated front layer. We minimise it with FISTA (Beck and
//! Teboulle 2009) with gradient-based adaptive restart (O'Donoghue and
//! Candès 2015), in a metric that majorises the rear block of the Hessian
//! ([`super::metric`]): for three layers each pixel's own 2x2 block of it
//! (the pixel's two rear layers together), scaled by the block-scaled
//! block's largest eigenvalue; otherwise each rear pixel's own row sum,
//! which bounds the spectrum by the Schur test. Each FISTA
//! iteration is one fused sweep ([`super::fused`]), and so is the final
//! certificate; the block-by-block [`super::problem::Evaluator`] serves
//! L-BFGS and the fused sweep's test.
//!
//! Gradients are per pixel (the objective times the pixel count), so the
//! optimality measure, the infinity norm of the projected gradient, is in
//! nepers and independent of image size.
//!
//! The stop is a certificate: the reduced objective is convex and
//! differentiable (the eliminated front is unique per pixel), so at any
//! feasible rear layers `y` with gradient `g`,
//! `J(y) - J* <= max over the box of g . (y - x)`, the Frank-Wolfe duality
//! gap ([`super::Bounds::gap_term`]); at the returned point it is summed
//! over every layer, the front's terms being zero. FISTA stops when the
//! gap meets the gap rule ([`super::GapRule`]: a relative excess, or an
//! RMS floor on the views' distance from the optimum's). The gap is
//! loose on the weakly determined combinations of the rear layers that
//! cancel the views' first-order parallax; why, and what was measured
//! against it, is in docs/solver.md.

use super::params::{GapRule, Method, Precision, SolveInfo, SolverParams, STALL_ITERATIONS};
use super::problem::{Evaluator, Prior, Problem};
use super::views::ViewTargets;
use super::{Bounds, IterationState};
use crate::error::{Error, Result};
use crate::projector::NormalOperator;
use rayon::prelude::*;
use std::time::Instant;

/// When [`Precision::Mixed`] FISTA moves from `f32` to `f64` sweeps.
///
/// The `f32` products round each term (about `1e-7` of it), and the
/// reduced gradient is a small difference of large terms, so the `f32`
/// gap carries noise that `|g|` turns into a positive bias: on the
/// synthetic 1920x1080 frame about 4 % of the 0.1 % stop's threshold
/// (`docs/solver.md`). Once the `f32` gap is within [`Self::NEAR`] of the
/// threshold, one iteration runs both precisions at the same point and
/// measures the bias; from then on `f32` sweeps run while the gap less
/// that bias is above the threshold. The `f64` sweeps after the switch
/// prove the stop (or go on until they do).
#[derive(Debug, Default)]
struct MixedStop {
    /// The next iteration measures the bias.
    calibrating: bool,
    /// `f32` gap less `f64` gap at the same point (per pixel).
    bias: Option<f64>,
    /// The lowest `f32` gap and `J`, and the last iteration that lowered
    /// either.
    best: Option<(f64, f64, usize)>,
    /// The lowest `f32` gap alone and when it fell (or was last probed).
    gap_low: Option<(f64, usize)>,
    /// The next iteration also sweeps in `f64` at the same point, its
    /// step not taken: whether the `f32` gap is mostly rounding.
    probing: bool,
    /// The probe found it so: sweep in `f64` from here on.
    rounding_bound: bool,
}

impl MixedStop {
    /// Within this factor of the stop's threshold, the bias is measured.
    const NEAR: f64 = 1.3;

    /// A probed bias of this share of the `f32` gap or of the threshold
    /// hands over to `f64` sweeps (on the 1920x1080 bench frame the bias
    /// is about 4 % of the threshold).
    const ROUNDING: f64 = 0.5;

    /// Whether neither the `f32` gap nor the `f32` `J` has reached a new
    /// low in [`STALL_ITERATIONS`] (after recording this iteration's).
    /// Both, because each alone misleads: the gap rises for tens of
    /// iterations at a time on the way to the optimum (the 512x512 bench
    /// frame: from 2.07 to 2.99 times the threshold over iterations
    /// 190-220), and `J`'s rounding outgrows its fall near the optimum.
    fn stalled(&mut self, gap: f64, objective: f64, iteration: usize) -> bool {
        self.best = Some(match self.best {
            Some((g, j, at)) if gap >= g && objective >= j => (g, j, at),
            Some((g, j, _)) => (g.min(gap), j.min(objective), iteration),
            None => (gap, objective, iteration),
        });
        self.best
            .is_some_and(|(_, _, at)| iteration - at >= STALL_ITERATIONS)
    }

    /// Whether the `f32` gap has not reached a new low in
    /// [`STALL_ITERATIONS`] (nor been probed since): time to probe. A
    /// small `J` (a display that reproduces the target almost exactly)
    /// can put the `f32` gap's rounding above the stop's threshold, where
    /// the gap stops falling while `J` still creeps down, so that
    /// [`Self::stalled`] waits on `J`.
    fn gap_stalled(&mut self, gap: f64, iteration: usize) -> bool {
        let (low, at) = match self.gap_low {
            Some((low, at)) if gap >= low => (low, at),
            _ => (gap, iteration),
        };
        let stalled = iteration - at >= STALL_ITERATIONS;
        self.gap_low = Some((low, if stalled { iteration } else { at }));
        stalled
    }

    /// The probe's result: the `f64` gap at the `f32` sweep's point, and
    /// the stop's threshold there. The rounding holds the `f32` sweeps
    /// back where it is at least [`Self::ROUNDING`] of the `f32` gap or of
    /// the threshold: near the stop the `f32` gradient's error is then as
    /// large as the gradient the last iterations follow.
    fn probed(&mut self, single_gap: f64, double_gap: f64, threshold: f64) {
        self.probing = false;
        let bias = single_gap - double_gap;
        self.rounding_bound = bias >= Self::ROUNDING * single_gap.min(threshold);
    }

    /// Record the measured bias.
    fn calibrated(&mut self, bias: f64) {
        self.bias = Some(bias.max(0.0));
    }

    /// After an `f32` sweep with outcome `out` (`stop`: its estimates met
    /// the rule as they are): whether to sweep in `f64` from now on.
    /// May schedule the bias measurement for the next iteration.
    fn switch(&mut self, out: &super::fused::StepOutcome, rule: GapRule, stop: bool) -> bool {
        if rule.relative <= 0.0 {
            // The gradient rule alone: its measure is a maximum, which the
            // rounding moves by its own size only.
            return stop;
        }
        match self.bias {
            Some(bias) => stop || rule.certifies(out.objective, out.gap - bias),
            None if rule.certifies(out.objective, out.gap / Self::NEAR) => {
                self.calibrating = true;
                false
            }
            None => stop,
        }
    }
}

/// The stacked problem over the flattened rear layers, for L-BFGS.
struct Stacked<'a> {
    ev: Evaluator<'a>,
    bounds: Vec<Bounds>,
    np: usize,
    rule: GapRule,
    rear: Vec<Vec<f64>>,
}

impl<'a> super::lbfgs::Problem for Stacked<'a> {
    fn eval(&mut self, x: &[f64]) -> (f64, Vec<f64>, f64) {
        let np = self.np;
        for (k, r) in self.rear.iter_mut().enumerate() {
            r.copy_from_slice(&x[k * np..(k + 1) * np]);
        }
        let j = self.ev.eval(&self.rear);
        let mut g = Vec::with_capacity(x.len());
        for k in 0..self.rear.len() {
            g.extend_from_slice(&self.ev.grad[k + 1]);
        }
        (j * np as f64, g, j)
    }
    fn project(&self, x: &mut [f64]) {
        for (k, b) in self.bounds.iter().enumerate() {
            x[k * self.np..(k + 1) * self.np]
                .par_iter_mut()
                .for_each(|v| *v = b.clamp(*v));
        }
    }
    /// The projected-gradient norm and the duality gap over the rear
    /// layers (the eliminated front adds nothing), in one pass.
    fn measure(&self, x: &[f64], g: &[f64]) -> (f64, Option<f64>) {
        let np = self.np;
        let (m, gap) = (0..self.bounds.len())
            .map(|k| {
                let r = k * np..(k + 1) * np;
                measure_and_gap(&x[r.clone()], &g[r], self.bounds[k], |_| false)
            })
            .fold((0.0f64, 0.0), |(m, gap), (pm, pg)| (m.max(pm), gap + pg));
        (m, Some(gap / np as f64))
    }
    fn gap_rule(&self) -> GapRule {
        self.rule
    }
    fn held(&self, x: &[f64], g: &[f64]) -> Vec<bool> {
        x.par_iter()
            .zip(g.par_iter())
            .enumerate()
            .map(|(i, (&v, &gr))| {
                let b = self.bounds[i / self.np];
                (v <= b.lo + 1e-12 && gr > 0.0) || (v >= b.hi - 1e-12 && gr < 0.0)
            })
            .collect()
    }
}

/// Over one plane `a` with per-pixel gradient `g`, leaving out pixels
/// `skip(p)`: the projected-gradient infinity norm and the sum of the
/// duality gap's terms ([`Bounds::gap_term`]), in chunks summed in order
/// so that neither depends on the thread count.
fn measure_and_gap(
    a: &[f64],
    g: &[f64],
    b: Bounds,
    skip: impl Fn(usize) -> bool + Sync,
) -> (f64, f64) {
    const CHUNK: usize = 4096;
    let parts: Vec<(f64, f64)> = a
        .par_chunks(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .enumerate()
        .map(|(c, (ac, gc))| {
            let (mut m, mut gap) = (0.0f64, 0.0);
            for (i, (&v, &gr)) in ac.iter().zip(gc).enumerate() {
                if !skip(c * CHUNK + i) {
                    m = m.max((v - b.clamp(v - gr)).abs());
                    gap += b.gap_term(v, gr);
                }
            }
            (m, gap)
        })
        .collect();
    parts
        .into_iter()
        .fold((0.0f64, 0.0), |(m, gap), (pm, pg)| (m.max(pm), gap + pg))
}

/// Minimise `J` for target absorbance `target` (one value per pixel) under
/// `bounds` (one per layer). `init_rear` optionally gives starting rear
/// layers. Returns one absorbance image per layer, front first.
pub fn solve(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, SolveInfo)> {
    solve_with_fixed(op, target, bounds, params, init_rear, None, callback)
}

/// [`solve`] with a sequence's temporal term `prior` added to `J`
/// (docs/model.md, "Temporal term"): the returned objective and its
/// certificate are of the sum.
pub fn solve_with_prior(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    prior: Option<&Prior>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, SolveInfo)> {
    solve_inner(
        op, target, bounds, params, init_rear, None, prior, None, callback,
    )
}

/// [`solve`] for a target that differs from view to view (a light
/// field's, [`super::views`]): the returned objective is the mean squared
/// log error over every view's own target, and its certificate is of that
/// objective.
pub fn solve_views(
    op: &NormalOperator,
    views: &ViewTargets,
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, SolveInfo)> {
    solve_inner(
        op,
        &views.mean,
        bounds,
        params,
        init_rear,
        None,
        None,
        Some(views),
        callback,
    )
}

/// [`solve`] with some rear pixels held at their `init_rear` values
/// (`fixed[k][p]` for rear layer `k`): the minimum over the others, which
/// is what a tile of a larger image solves with its surroundings given
/// ([`super::tiled`]). FISTA only; held pixels are left out of the
/// optimality measure.
pub fn solve_with_fixed(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    fixed: Option<&[Vec<bool>]>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, SolveInfo)> {
    solve_inner(
        op, target, bounds, params, init_rear, fixed, None, None, callback,
    )
}

/// The reduced objective, with the temporal term `prior` where there is
/// one (`J + T`, nepers^2), and its duality gap (the certificate, as the
/// solve measures it: `J - J* <= gap`), at the rear layers `rear` clamped
/// into their bounds: where a solve started there starts.
pub fn start_objective(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    prior: Option<&Prior>,
    rear: &[Vec<f64>],
) -> (f64, f64) {
    let problem = Problem::with_terms(op, target, bounds, prior, None);
    let mut ev = Evaluator::new(&problem);
    let clamped: Vec<Vec<f64>> = rear
        .iter()
        .zip(&bounds[1..])
        .map(|(r, b)| r.iter().map(|&v| b.clamp(v)).collect())
        .collect();
    let objective = ev.eval(&clamped);
    let all = std::iter::once(&ev.front).chain(clamped.iter());
    let gap: f64 = all
        .enumerate()
        .map(|(k, a)| measure_and_gap(a, &ev.grad[k], bounds[k], |_| false).1)
        .sum();
    (objective, gap / target.len() as f64)
}

/// A solve's final point and its certificate, as each method ends it.
struct Finished {
    /// The rear layers.
    rear: Vec<Vec<f64>>,
    /// The eliminated front layer at `rear`.
    front: Vec<f64>,
    /// `J`, the optimality measure and the gap over the pixel count, at
    /// `rear`.
    objective: f64,
    optimality: f64,
    gap: f64,
    iterations: usize,
    restarts: usize,
    /// FISTA's `f32` sweeps.
    single_precision_iterations: Option<usize>,
    /// `(J, gap)` at FISTA's last evaluated point `y`, where its sweep was
    /// `f64`: a second certificate of the point one step past it.
    last_y: Option<(f64, f64)>,
    /// The optimality measure at that point (infinite where none).
    last_optimality: f64,
}

/// FISTA's state between iterations: the iterate, the previous iterate
/// and the buffer the next step is written into, the momentum, the step
/// gain (inside the fused sweep), the stall rule's record and the sweeps'
/// precision. [`solve_fista`] runs its steps in order.
struct Fista<'a> {
    fused: super::fused::FusedStep<'a>,
    x: Vec<Vec<f64>>,
    /// The previous iterate (the first step is at `x`: `beta = 0`).
    x_prev: Vec<Vec<f64>>,
    x_new: Vec<Vec<f64>>,
    /// The momentum sequence and the extrapolation it gives.
    t: f64,
    beta: f64,
    /// The lowest exact `J(y)` so far and when it fell (the stall rule).
    best_j: f64,
    best_at: usize,
    /// Single-precision products until their estimates meet the stop
    /// rule; from then on `f64`, whose `J`, gap and measure are the proof.
    single: bool,
    precision: MixedStop,
    rule: GapRule,
    iterations: usize,
    single_iterations: usize,
    restarts: usize,
    /// The probe's step, not taken ([`MixedStop::probing`]).
    probe: Vec<Vec<f64>>,
}

impl<'a> Fista<'a> {
    /// FISTA from the feasible rear layers `x`. The first sweep is `f64`,
    /// so that a start that is already optimal (a still frame's warm
    /// start, a target the display reproduces exactly) stops there:
    /// `f32`'s rounding would move it off the optimum, and its slow modes
    /// take long to return.
    fn new(problem: &'a Problem<'a>, params: &SolverParams, x: Vec<Vec<f64>>) -> Self {
        let mut fused = super::fused::FusedStep::new(problem, params.metric);
        fused.step_gain = params.step_gain;
        Self {
            fused,
            x_prev: x.clone(),
            x_new: x.clone(),
            x,
            t: 1.0,
            beta: 0.0,
            best_j: f64::INFINITY,
            best_at: 0,
            single: false,
            precision: MixedStop::default(),
            rule: params.gap_rule(),
            iterations: 0,
            single_iterations: 0,
            restarts: 0,
            probe: Vec::new(),
        }
    }

    /// One sweep at `y = clamp(x + beta (x - x_prev))`, formed inside it:
    /// `x_new = clamp(y - gain step_p grad(y))` with the metric's
    /// per-pixel steps; `measure = max |y - x_new| / (gain step_p)`.
    /// Returns its outcome and whether it was `f64` (exact).
    fn step(&mut self, fixed: Option<&[Vec<bool>]>) -> (super::fused::StepOutcome, bool) {
        let (x, x_prev, beta) = (&self.x, &self.x_prev, self.beta);
        let out = if !self.single {
            self.fused
                .step::<f64>(x, x_prev, beta, &mut self.x_new, fixed)
        } else if self.precision.calibrating {
            // Both precisions at the same point: the f32 gap's bias.
            // The f64 sweep's step is the one taken.
            let estimate = self
                .fused
                .step::<f32>(x, x_prev, beta, &mut self.x_new, fixed);
            let out = self
                .fused
                .step::<f64>(x, x_prev, beta, &mut self.x_new, fixed);
            self.precision.calibrated(estimate.gap - out.gap);
            out
        } else if self.precision.probing {
            // The f64 sweep first, so that the front (and the metric's
            // counts) are those of the f32 sweep, whose step is taken.
            if self.probe.is_empty() {
                self.probe = self.x.clone();
            }
            let exact = self
                .fused
                .step::<f64>(x, x_prev, beta, &mut self.probe, fixed);
            let out = self
                .fused
                .step::<f32>(x, x_prev, beta, &mut self.x_new, fixed);
            log::debug!(
                "FISTA: probe at iteration {}: f32 gap {:.3e}, f64 gap {:.3e}",
                self.iterations + 1,
                out.gap,
                exact.gap
            );
            let threshold = self.rule.threshold(exact.objective);
            self.precision.probed(out.gap, exact.gap, threshold);
            out
        } else {
            self.fused
                .step::<f32>(x, x_prev, beta, &mut self.x_new, fixed)
        };
        let exact = !self.single || self.precision.calibrating;
        self.precision.calibrating = false;
        self.fused.observe_front();
        self.iterations += 1;
        self.single_iterations += usize::from(!exact);
        (out, exact)
    }

    /// Sweep in `f64` from here on; the stall rule starts again.
    fn switch_to_f64(&mut self) {
        self.single = false;
        (self.best_j, self.best_at) = (f64::INFINITY, self.iterations);
    }

    /// After a step that did not stop (`stop`: its estimates met the
    /// rule as they are): the precision of the next one. After the first
    /// step, [`Precision::Mixed`] goes to `f32` unless the proof is near
    /// (`f32` pays for its calibration and its `f64` finish only when it
    /// is some way off: not for a warm start already near the stop); `f32`
    /// sweeps hand over to `f64` when their estimates say stop
    /// ([`MixedStop::switch`]) or stop falling ([`MixedStop::stalled`]).
    fn choose_precision(
        &mut self,
        out: &super::fused::StepOutcome,
        exact: bool,
        stop: bool,
        mode: Precision,
    ) {
        let iterations = self.iterations;
        if iterations == 1 && mode == Precision::Mixed {
            self.single = !self
                .rule
                .certifies(out.objective, out.gap / MixedStop::NEAR);
        }
        if self.single && self.precision.switch(out, self.rule, stop) {
            // The estimates say stop: prove it in f64 from here on,
            // along the same trajectory (the momentum is kept).
            log::debug!(
                "FISTA: f32 estimates meet the stop rule at iteration {iterations} (f32 gap bias {:.3e}); f64 sweeps from here",
                self.precision.bias.unwrap_or(0.0)
            );
            self.switch_to_f64();
        }
        // The stall rule reads exact J only: the f32 J's rounding (about
        // 1e-4 of J) is far above its fall per iteration near the optimum.
        // f32 sweeps whose gap stops falling hand over to f64 ones, where
        // the rule applies.
        if exact {
            if out.objective < self.best_j {
                (self.best_j, self.best_at) = (out.objective, iterations);
            }
        } else if self.precision.stalled(out.gap, out.objective, iterations) {
            log::debug!(
                "FISTA: no lower f32 gap or J in {STALL_ITERATIONS} iterations; f64 sweeps from iteration {iterations}"
            );
            self.switch_to_f64();
        } else if std::mem::take(&mut self.precision.rounding_bound) {
            log::debug!(
                "FISTA: the f32 gap is mostly rounding at iteration {iterations}; f64 sweeps from here"
            );
            self.switch_to_f64();
        } else if self.precision.gap_stalled(out.gap, iterations) {
            self.precision.probing = true;
        }
    }

    /// Adaptive restart: the momentum points uphill.
    fn restart_if_uphill(&mut self, out: &super::fused::StepOutcome) {
        if out.uphill > 0.0 {
            self.t = 1.0;
            self.restarts += 1;
        }
    }

    /// A stall under a step gain above 1: back to the metric's step, with
    /// the momentum restarted.
    fn drop_gain_on_stall(&mut self, exact: bool) {
        let iterations = self.iterations;
        if exact && self.fused.step_gain > 1.0 && iterations - self.best_at >= STALL_ITERATIONS {
            log::debug!(
                "FISTA: no lower J in {STALL_ITERATIONS} iterations at step gain {}; gain 1 from iteration {iterations}",
                self.fused.step_gain
            );
            self.fused.step_gain = 1.0;
            self.t = 1.0;
            self.restarts += 1;
            self.best_at = iterations;
        }
    }

    /// The momentum for the next step, and `x_prev <- x <- x_new` (the
    /// oldest buffer takes the next step).
    fn advance(&mut self) {
        let t_new = (1.0 + (1.0 + 4.0 * self.t * self.t).sqrt()) / 2.0;
        self.beta = (self.t - 1.0) / t_new;
        std::mem::swap(&mut self.x_prev, &mut self.x);
        std::mem::swap(&mut self.x, &mut self.x_new);
        self.t = t_new;
    }

    /// The point returned is `x_new`, one projected step past the last
    /// `y`: it is no worse than `y` (a projected step shorter than `2/L`
    /// in the metric: gain < 2). Its certificate comes from one more fused
    /// sweep there (its step, written into a spare buffer, is not taken):
    /// the same front, `J`, optimality measure and gap as the
    /// block-by-block evaluator's (tested), without its seven image-sized
    /// planes and passes. The eliminated front layer adds nothing to
    /// either measure: it is optimal per pixel.
    fn finish(
        self,
        fixed: Option<&[Vec<bool>]>,
        last_y: Option<(f64, f64)>,
        last_optimality: f64,
    ) -> Finished {
        let Self {
            mut fused,
            x_new: x,
            x_prev: mut scratch,
            iterations,
            single_iterations,
            restarts,
            ..
        } = self;
        let out = fused.certificate(&x, &mut scratch, fixed);
        Finished {
            rear: x,
            front: fused.front,
            objective: out.objective,
            optimality: out.optimality,
            gap: out.gap,
            iterations,
            restarts,
            single_precision_iterations: Some(single_iterations),
            last_y,
            last_optimality,
        }
    }
}

/// FISTA from the feasible rear layers `x`, one fused sweep per iteration
/// ([`super::fused`]), until a stopping rule is met in `f64`, the
/// iteration limit or the time limit.
fn solve_fista(
    problem: &Problem,
    params: &SolverParams,
    x: Vec<Vec<f64>>,
    fixed: Option<&[Vec<bool>]>,
    start: Instant,
    callback: &mut dyn FnMut(&IterationState),
) -> Finished {
    // The gradient rule, if any (0: only an exact optimum meets it).
    let grad_tol = params.stacked_gradient_rule().unwrap_or(0.0);
    let rule = params.gap_rule();
    let mut fista = Fista::new(problem, params, x);
    loop {
        let (out, exact) = fista.step(fixed);
        let last_optimality = if exact { out.measure } else { f64::INFINITY };
        let last_y = exact.then_some((out.objective, out.gap));
        callback(&IterationState {
            iteration: fista.iterations,
            max_iterations: params.max_iterations,
            objective: out.objective,
            optimality: out.measure,
            gap: Some(out.gap),
            stop_gap: (rule.relative > 0.0).then(|| rule.threshold(out.objective)),
        });
        let stop = out.measure <= grad_tol || rule.certifies(out.objective, out.gap);
        let out_of_time = params
            .time_limit_s
            .is_some_and(|limit| start.elapsed().as_secs_f64() >= limit);
        if fista.iterations >= params.max_iterations || (stop && exact) || out_of_time {
            return fista.finish(fixed, last_y, last_optimality);
        }
        fista.choose_precision(&out, exact, stop, params.precision);
        fista.restart_if_uphill(&out);
        fista.drop_gain_on_stall(exact);
        fista.advance();
    }
}

/// Projected L-BFGS from the feasible rear layers `x`, then the exact
/// objective and certificate over every layer from the evaluator it kept.
fn solve_lbfgs(
    problem: &Problem,
    params: &SolverParams,
    mut x: Vec<Vec<f64>>,
    fixed: Option<&[Vec<bool>]>,
    callback: &mut dyn FnMut(&IterationState),
) -> Finished {
    let held = |k: usize, p: usize| fixed.is_some_and(|f| f[k][p]);
    let bounds = problem.bounds;
    let np = problem.target.len();
    let free = x.len();
    let grad_tol = params.stacked_gradient_rule().unwrap_or(0.0);
    let mut flat: Vec<f64> = x.iter().flatten().copied().collect();
    let mut prob = Stacked {
        ev: Evaluator::new(problem),
        bounds: bounds[1..].to_vec(),
        np,
        rule: params.gap_rule(),
        rear: x.clone(),
    };
    let out = super::lbfgs::lbfgs(
        &mut prob,
        &mut flat,
        grad_tol,
        params.max_iterations,
        callback,
    );
    for (k, xk) in x.iter_mut().enumerate() {
        xk.copy_from_slice(&flat[k * np..(k + 1) * np]);
    }
    let mut ev = prob.ev;
    let objective = ev.eval(&x);
    let mut optimality = 0.0f64;
    let mut gap = 0.0;
    let all: Vec<&Vec<f64>> = std::iter::once(&ev.front)
        .chain(x.iter().take(free))
        .collect();
    for (k, a) in all.iter().enumerate() {
        let (m, gp) = measure_and_gap(a, &ev.grad[k], bounds[k], |p| k > 0 && held(k - 1, p));
        optimality = optimality.max(m);
        gap += gp;
    }
    Finished {
        rear: x,
        front: ev.front,
        objective,
        optimality,
        gap: gap / np as f64,
        iterations: out.iterations,
        restarts: 0,
        single_precision_iterations: None,
        last_y: None,
        last_optimality: f64::INFINITY,
    }
}

/// One layer: the front alone, clamped to the target (or to the views'
/// mean target, whose objective then counts every view's own).
fn solve_front_only(
    op: &NormalOperator,
    target: &[f64],
    bound: Bounds,
    term: Option<&super::views::ViewTerm>,
    params: &SolverParams,
    start: Instant,
) -> (Vec<Vec<f64>>, SolveInfo) {
    let np = target.len();
    let a0: Vec<f64> = target.iter().map(|&t| bound.clamp(t)).collect();
    let objective = match term {
        // (V |a0|^2 - 2 V a0 . Ā + sum_v |A*_v|^2) / (V P).
        Some(term) => {
            let nv = op.geometry.num_views() as f64;
            let quad: f64 = a0.iter().zip(target).map(|(a, t)| a * (a - 2.0 * t)).sum();
            ((nv * quad + term.c) / (nv * np as f64)).max(0.0)
        }
        None => {
            a0.iter()
                .zip(target)
                .map(|(a, t)| (a - t) * (a - t))
                .sum::<f64>()
                / np as f64
        }
    };
    let info = SolveInfo {
        time_s: start.elapsed().as_secs_f64(),
        ..SolveInfo::measured(params, 0, objective, 0.0, Some(0.0))
    };
    (vec![a0], info)
}

/// The solve's start: `init_rear`, else a coarse solve's (FISTA with
/// [`SolverParams::coarse_start`]), else the target shared equally; clamped
/// into the rear bounds. Returns the coarse solve's report too.
fn starting_rear(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    views: Option<&ViewTargets>,
) -> (Vec<Vec<f64>>, Option<super::coarse::CoarseInfo>) {
    let nl = op.geometry.num_layers();
    let mut coarse = None;
    let init_rear = match init_rear {
        Some(r) => Some(r),
        None if params.coarse_start && params.method == Method::Fista => {
            super::coarse::start(&op.geometry, target, bounds, params, views).map(|(r, info)| {
                coarse = Some(info);
                r
            })
        }
        None => None,
    };
    let mut x: Vec<Vec<f64>> = match init_rear {
        Some(r) => r,
        None => (1..nl)
            .map(|_| target.iter().map(|&t| t / nl as f64).collect())
            .collect(),
    };
    for (xk, bk) in x.iter_mut().zip(&bounds[1..]) {
        xk.par_iter_mut().for_each(|v| *v = bk.clamp(*v));
    }
    (x, coarse)
}

#[allow(clippy::too_many_arguments)]
fn solve_inner(
    op: &NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    init_rear: Option<Vec<Vec<f64>>>,
    fixed: Option<&[Vec<bool>]>,
    prior: Option<&Prior>,
    views: Option<&ViewTargets>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, SolveInfo)> {
    params.validate()?;
    if fixed.is_some() && (params.method != Method::Fista || init_rear.is_none()) {
        return Err(Error::param(
            "held pixels need FISTA and starting rear layers",
        ));
    }
    let start = Instant::now();
    let g = &op.geometry;
    let nl = g.num_layers();
    let np = g.num_pixels();
    assert_eq!(target.len(), np, "target size");
    assert_eq!(bounds.len(), nl, "one bound per layer");
    let term = views.map(|v| v.term(op));
    if nl == 1 {
        return Ok(solve_front_only(
            op,
            target,
            bounds[0],
            term.as_ref(),
            params,
            start,
        ));
    }
    let problem = Problem::with_terms(op, target, bounds, prior, term.as_ref());
    let (x, coarse) = starting_rear(op, target, bounds, params, init_rear, views);
    let end = match params.method {
        Method::Lbfgs => solve_lbfgs(&problem, params, x, fixed, callback),
        Method::Fista => solve_fista(&problem, params, x, fixed, start, callback),
    };
    let Finished {
        rear: x,
        front,
        objective,
        optimality,
        gap,
        iterations,
        restarts,
        single_precision_iterations,
        last_y,
        last_optimality,
    } = end;
    // After FISTA, J(x) - J* <= J(x) - J(y) + gap(y) too (x is one step
    // past y): the smaller of the two certificates.
    let gap = match last_y {
        Some((j_y, gap_y)) => gap.min(objective - j_y + gap_y),
        None => gap,
    }
    .max(0.0);
    let temporal_term = prior.map(|p| {
        let planes: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
        p.value(&planes)
    });
    let grad_tol = params.stacked_gradient_rule().unwrap_or(0.0);
    let mut info = SolveInfo::measured(params, iterations, objective, optimality, Some(gap));
    if info.stop_rule.is_none() && last_optimality <= grad_tol {
        info.stop_rule = Some(super::StopRule::Gradient);
        info.converged = true;
    }
    if params.require_convergence && !info.converged {
        return Err(Error::NotConverged {
            iterations,
            reason: match params.stacked_gradient_rule() {
                Some(t) => format!("optimality {optimality:.3e} > tolerance {t:.3e}"),
                None => format!(
                    "the duality gap proves J only within {:.3e} of the optimum (views within {:.3e} Np RMS), > gap tolerance {:.3e} (RMS tolerance {:.3e} Np)",
                    info.relative_gap.unwrap_or(f64::INFINITY),
                    info.rms_excess_np.unwrap_or(f64::INFINITY),
                    params.gap_tolerance,
                    params.rms_tolerance_np
                ),
            },
        });
    }
    let mut layers = Vec::with_capacity(nl);
    layers.push(front);
    layers.extend(x);
    let info = SolveInfo {
        restarts,
        time_s: start.elapsed().as_secs_f64(),
        coarse,
        temporal_term,
        single_precision_iterations,
        ..info
    };
    Ok((layers, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(objective: f64, gap: f64) -> super::super::fused::StepOutcome {
        super::super::fused::StepOutcome {
            objective,
            measure: 1.0,
            optimality: 0.0,
            uphill: 0.0,
            gap,
        }
    }

    /// The switch from `f32` to `f64` sweeps: the bias is measured once the
    /// gap is within `NEAR` of the threshold, and the switch comes when
    /// the gap less the bias meets it; a gap that stops falling switches
    /// too, and the gradient rule alone switches on its own test.
    #[test]
    fn mixed_precision_switches_when_the_debiased_gap_meets_the_rule() {
        let (j, tol) = (1.0, 1e-3);
        let threshold = |gap: f64| tol * (j - gap);
        let rule = |tol: f64| GapRule {
            relative: tol,
            rms_np: 0.0,
        };
        let mut m = MixedStop::default();
        assert!(!m.switch(&outcome(j, 2.0 * tol), rule(tol), false));
        assert!(!m.calibrating && m.bias.is_none());
        // Within 1.3 of the threshold: measure first.
        assert!(!m.switch(&outcome(j, 1.2 * tol), rule(tol), false));
        assert!(m.calibrating);
        m.calibrating = false;
        m.calibrated(0.05 * tol);
        let g = 1.06 * threshold(1.06 * tol);
        assert!(
            !m.switch(&outcome(j, g), rule(tol), false),
            "1.06 less 0.05 is above 1"
        );
        let g = 1.04 * threshold(1.04 * tol);
        assert!(
            m.switch(&outcome(j, g), rule(tol), false),
            "1.04 less 0.05 is below 1"
        );
        // A negative measured bias counts as none.
        let mut m = MixedStop::default();
        m.calibrated(-1.0);
        assert_eq!(m.bias, Some(0.0));
        assert!(!m.switch(&outcome(j, 1.01 * threshold(1.01 * tol)), rule(tol), false));
        assert!(m.switch(&outcome(j, 0.99 * threshold(0.99 * tol)), rule(tol), false));
        // The gradient rule alone.
        let mut m = MixedStop::default();
        assert!(!m.switch(&outcome(j, 0.0), rule(0.0), false));
        assert!(m.switch(&outcome(j, 0.5), rule(0.0), true));
        assert!(!m.calibrating);
        // A stalled f32 gap and J.
        let mut m = MixedStop::default();
        assert!(!m.stalled(1.0, 1.0, 1));
        for i in 2..=STALL_ITERATIONS {
            let up = 1.0 + 1e-3 * (i % 3) as f64;
            assert!(!m.stalled(up, up, i), "{i}");
        }
        assert!(m.stalled(1.0, 1.0, STALL_ITERATIONS + 1));
        // Either one falling is progress.
        for rising in [false, true] {
            let mut m = MixedStop::default();
            for i in 1..=3 * STALL_ITERATIONS {
                let (falling, up) = (1.0 / i as f64, 1.0 + i as f64);
                let (gap, j) = if rising { (up, falling) } else { (falling, up) };
                assert!(!m.stalled(gap, j, i), "{i}");
            }
        }
    }
}
