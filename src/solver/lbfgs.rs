//! Projected L-BFGS for smooth objectives over simple convex sets (boxes,
//! a box with one extra convex constraint): the engine of the LED solver.

use super::IterationState;
use rayon::prelude::*;
use std::collections::VecDeque;

/// What [`lbfgs`] needs of a problem.
pub(crate) trait Problem {
    /// `(f, grad f, J)`: the minimised value, its gradient, and the
    /// objective reported to the callback.
    fn eval(&mut self, x: &[f64]) -> (f64, Vec<f64>, f64);
    /// Euclidean projection onto the feasible set.
    fn project(&self, x: &mut [f64]);
    /// Stationarity measure, zero exactly at a stationary point, and the
    /// duality gap (`J - J* <= gap`) where the problem has one.
    fn measure(&self, x: &[f64], g: &[f64]) -> (f64, Option<f64>);
    /// Variables held at a bound by the gradient (left out of the step).
    fn held(&self, x: &[f64], g: &[f64]) -> Vec<bool>;
    /// The gap rule ([`super::GapRule`]); by default none.
    fn gap_rule(&self) -> super::GapRule {
        super::GapRule {
            relative: 0.0,
            rms_np: 0.0,
        }
    }
    /// An estimate of the Hessian's diagonal at the last evaluated point,
    /// where the problem has one: the initial inverse Hessian becomes
    /// `gamma D^-1` instead of `gamma I`. Asked for once an iteration, at
    /// its point, so a problem may form it here rather than in every
    /// evaluation of the line search.
    fn diagonal(&mut self) -> Option<&[f64]> {
        None
    }
    /// The longest fraction of direction `d` that the problem's own model
    /// trusts, in `(0, 1]`: the line search's first trial step. By default
    /// the whole quasi-Newton step.
    fn step_limit(&self, _d: &[f64]) -> f64 {
        1.0
    }
}

pub(crate) struct Outcome {
    pub(crate) iterations: usize,
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.par_chunks(4096)
        .zip(b.par_chunks(4096))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>())
        .collect::<Vec<f64>>()
        .iter()
        .sum()
}

/// Projected L-BFGS on `x` (updated in place): L-BFGS directions (memory
/// 10) on the variables not held at a bound, a projected backtracking
/// (Armijo) line search from the problem's [`Problem::step_limit`], each
/// trial at the minimum of the quadratic through the last (kept within
/// 0.1-0.5 of it, Nocedal and Wright's safeguarded interpolation), and a
/// projected-gradient step whenever the quasi-Newton direction does not
/// descend. Stops when the problem's
/// stationarity measure is at most `tol` or the problem's gap proves its
/// objective within [`Problem::gap_rule`] of the optimum.
/// The next trial step of a backtracking line search whose trial `alpha`
/// gave `ft` against `f` at the start, `slope` being `g . step` at that
/// trial: the minimiser `-slope alpha / (2 (ft - f - slope))` of the
/// quadratic in the step length through `f`, that slope and `ft`, kept
/// within `[0.1, 0.5] alpha` (half the step where the quadratic has no
/// minimum, such as a `ft` that is not finite).
fn backtrack(alpha: f64, f: f64, slope: f64, ft: f64) -> f64 {
    let curvature = ft - f - slope;
    let q = -slope * alpha / (2.0 * curvature);
    if q.is_finite() && curvature > 0.0 {
        q.clamp(0.1 * alpha, 0.5 * alpha)
    } else {
        0.5 * alpha
    }
}

pub(crate) fn lbfgs(
    obj: &mut dyn Problem,
    x: &mut Vec<f64>,
    tol: f64,
    max_iter: usize,
    callback: &mut dyn FnMut(&IterationState),
) -> Outcome {
    const MEMORY: usize = 10;
    obj.project(x);
    let (mut f, mut g, j0) = obj.eval(x);
    let rule = obj.gap_rule();
    let certified = |gap: Option<f64>, j: f64| gap.is_some_and(|gp| rule.certifies(j, gp));
    let (mut m, gap0) = obj.measure(x, &g);
    let mut hist: VecDeque<(Vec<f64>, Vec<f64>, f64)> = VecDeque::new();
    let mut it = 0;
    let mut done = certified(gap0, j0);
    // After a step that did not lower f: the next direction is the
    // projected gradient (memory cleared); when that does not lower f
    // either, the point is stationary to rounding.
    let mut gradient_step = false;
    // The problem's diagonal scales the directions until the method stalls
    // with it; then the plain scaling takes over from that point.
    let mut use_diagonal = true;
    while m > tol && !done && it < max_iter {
        it += 1;
        let held = obj.held(x, &g);
        let mut q: Vec<f64> = g
            .iter()
            .zip(&held)
            .map(|(&gv, &h)| if h { 0.0 } else { gv })
            .collect();
        let mut alphas = Vec::with_capacity(hist.len());
        for (sk, yk, rho) in hist.iter().rev() {
            let a = rho * dot(sk, &q);
            q.par_iter_mut()
                .zip(yk.par_iter())
                .for_each(|(qv, yv)| *qv -= a * yv);
            alphas.push(a);
        }
        match use_diagonal.then(|| obj.diagonal()).flatten() {
            Some(d) => {
                // D^-1, floored at 1e-9 of the largest curvature, scaled so
                // that the last pair's curvature s.y / y.D^-1 y is met.
                let top = d.iter().fold(0.0f64, |a, &v| a.max(v));
                let inv: Vec<f64> = d
                    .iter()
                    .map(|&v| 1.0 / v.max(1e-9 * top).max(1e-300))
                    .collect();
                let gamma = hist.back().map_or(1.0, |(sk, yk, _)| {
                    let yhy: f64 = yk.iter().zip(&inv).map(|(y, i)| y * y * i).sum();
                    dot(sk, yk) / yhy
                });
                q.iter_mut().zip(&inv).for_each(|(v, i)| *v *= gamma * i);
            }
            None => {
                let gamma = hist
                    .back()
                    .map_or(1.0 / m.max(1e-12), |(sk, yk, _)| dot(sk, yk) / dot(yk, yk));
                q.par_iter_mut().for_each(|v| *v *= gamma);
            }
        }
        for ((sk, yk, rho), a) in hist.iter().zip(alphas.iter().rev()) {
            let b = rho * dot(yk, &q);
            q.par_iter_mut()
                .zip(sk.par_iter())
                .for_each(|(qv, sv)| *qv += (a - b) * sv);
        }
        let mut d: Vec<f64> = q
            .iter()
            .zip(&held)
            .map(|(&v, &h)| if h { 0.0 } else { -v })
            .collect();
        let gd = dot(&g, &d);
        if gradient_step || gd.is_nan() || gd >= 0.0 {
            hist.clear();
            d = g.iter().map(|v| -v / m.max(1e-12)).collect();
        }
        let mut alpha = obj.step_limit(&d).clamp(1e-12, 1.0);
        let (x_new, f_new, g_new, j_new) = loop {
            let mut t: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + alpha * b).collect();
            obj.project(&mut t);
            let step: Vec<f64> = t.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
            let (ft, gt, jt) = obj.eval(&t);
            // A step the projection cancels is no step.
            let moved = step.iter().any(|&v| v != 0.0);
            let slope = dot(&g, &step);
            if (moved && ft <= f + 1e-4 * slope) || alpha < 1e-12 {
                break (t, ft, gt, jt);
            }
            alpha = backtrack(alpha, f, slope, ft);
        };
        let s: Vec<f64> = x_new.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = g_new.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() && sy > 0.0 {
            hist.push_back((s, y, 1.0 / sy));
            if hist.len() > MEMORY {
                hist.pop_front();
            }
        }
        let lowered = f_new < f;
        if !lowered {
            // Keep the point; stop when even the projected gradient failed
            // (after one more try without the problem's diagonal).
            if gradient_step {
                if use_diagonal && obj.diagonal().is_some() {
                    use_diagonal = false;
                    hist.clear();
                    gradient_step = false;
                    continue;
                }
                break;
            }
            gradient_step = true;
            continue;
        }
        gradient_step = false;
        *x = x_new;
        f = f_new;
        g = g_new;
        let gap;
        (m, gap) = obj.measure(x, &g);
        done = certified(gap, j_new);
        callback(&IterationState {
            iteration: it,
            max_iterations: max_iter,
            objective: j_new,
            optimality: m,
            gap,
            stop_gap: (rule.relative > 0.0).then(|| rule.threshold(j_new)),
        });
    }
    Outcome { iterations: it }
}
