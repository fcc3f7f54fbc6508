//! Both modes for displays with an LED backlight ([`crate::backlight`]).
//!
//! The backlight is one more plane of the model, behind the layers, whose
//! absorbance `a_B = -ln(L_B / B)` is not free but follows from the LED
//! levels `u`: `L_B = L_led K u`. The objective is MODEL.md's `J` over all
//! planes.
//!
//! **Tomographic.** `J` is not convex in `u`, but it is smooth. The LEDs
//! are solved for in log levels `v = ln u` (the backlight's absorbance is
//! a log-sum-exp of them, and a relative change of a dim LED matters as
//! much as one of a bright LED), over the convex set `V = {ln min_level
//! <= v_i <= 0, sum exp(v_i) <= budget}`. With the front layer eliminated
//! per pixel (as in the stacked solver), projected L-BFGS finds them:
//! quasi-Newton directions (memory 10) on the LEDs not held at a bound, a
//! backtracking Armijo search along the projection onto `V`, and a
//! projected-gradient step when the direction does not descend. (Spectral
//! projected gradient, tried first, needed over 10x the iterations: the
//! objective is flat wherever the LCD can compensate the backlight.)
//! Rear LCD layers, where the stack has more than one, alternate with the
//! LEDs: FISTA on the layers with the backlight held, then L-BFGS on the LEDs
//! with the layers held, until both blocks are stationary. Gradients with
//! respect to `u` are exact: `dJ/du_i = -sum_p G_B(p) L_led psf_i(p) /
//! L_B(p)`, `G_B` the per-pixel gradient on the backlight plane.
//!
//! The LED block's optimality measure is `||v - P_V(v - grad_v f)||_inf`
//! with `f = J * pixels / LEDs` (the objective per LED's share of the
//! image), in nepers of LED level; it is zero exactly at a stationary
//! point.
//!
//! **Heuristic** (Seetzen et al. 2004, with the iterative refinement that
//! published SIM2/Brightside drivers use; Trentacoste et al. 2007):
//! 1. the desired backlight is the `(N+1)`-th root of the relative target
//!    (`N` layers; the square root for one LCD);
//! 2. each LED starts at the mean of it over its cell (pixels within half a
//!    pitch of it; the nearest pixel for LEDs beyond the image), clamped;
//! 3. ten refinement passes multiply every LED by the ratio of desired to
//!    simulated backlight averaged over its cell, clamped each time;
//! 4. over a power cap, every level is scaled by one factor (global
//!    dimming, floors kept) until the cap holds;
//! 5. rear LCD layers get the stacked heuristic on what the backlight
//!    leaves, `A* - a_B`; the front layer the compensating ratio averaged
//!    over the cone ([`crate::chroma::front_channel`]).

use super::tomographic::{solve_partial, Evaluator, SolveInfo, SolverParams};
use super::{Bounds, IterationState};
use crate::backlight::LedField;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::projector::NormalOperator;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::Instant;

/// Name of the tomographic LED method, as written into reports.
pub const METHOD: &str = "LED log-levels by projected L-BFGS (exact gradient, front layer eliminated in closed form), alternating with FISTA on rear layers";

/// Name of the heuristic LED method, as written into reports.
pub const HEURISTIC_METHOD: &str = "Seetzen-style LED heuristic: (N+1)-th root of the target at the LED cells, 10 multiplicative refinement passes, global dimming to the power cap, LCD compensation averaged over the cone";

/// The backlight part of a solution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LedSolution {
    /// Level of every LED, fraction of full output, in grid order.
    pub levels: Vec<f64>,
    /// Backlight luminance at every pixel centre, cd/m^2.
    #[serde(skip)]
    pub field_cd_m2: Vec<f64>,
    /// `a_B = -ln(L_B / B)` at every pixel centre.
    #[serde(skip)]
    pub absorbance: Vec<f64>,
    /// Electrical power, W.
    pub power_w: f64,
}

impl LedSolution {
    /// The solution for levels `u`.
    pub fn of_levels(field: &LedField, b_cd_m2: f64, levels: Vec<f64>) -> Self {
        let field_cd_m2 = field.synthesize(&levels);
        let absorbance = field_cd_m2
            .par_iter()
            .map(|l| -(l / b_cd_m2).ln())
            .collect();
        Self {
            power_w: field.power_w(&levels),
            levels,
            field_cd_m2,
            absorbance,
        }
    }
}

/// The reduced objective as a function of the LED levels (front layer
/// eliminated, rear LCD layers held).
struct LedObjective<'a> {
    field: &'a LedField,
    b_cd_m2: f64,
    ev: Evaluator<'a>,
    /// Rear LCD layers, then the backlight plane (overwritten per call).
    rear: Vec<Vec<f64>>,
    scale: f64,
}

impl<'a> LedObjective<'a> {
    /// `(f, grad f, J)` with `f = J * pixels / LEDs`.
    fn eval(&mut self, u: &[f64]) -> (f64, Vec<f64>, f64) {
        let l = self.field.synthesize(u);
        let last = self.rear.len() - 1;
        self.rear[last]
            .par_iter_mut()
            .zip(l.par_iter())
            .for_each(|(a, lv)| *a = -(lv / self.b_cd_m2).ln());
        let j = self.ev.eval(&self.rear);
        let gb = &self.ev.grad[last + 1];
        // The per-pixel gradient is that of J * pixels.
        let w: Vec<f64> = gb
            .par_iter()
            .zip(l.par_iter())
            .map(|(g, lv)| -g / lv)
            .collect();
        let mut g = self.field.adjoint(&w);
        g.iter_mut()
            .for_each(|v| *v /= self.field.num_leds() as f64);
        (j * self.scale, g, j)
    }
}

/// The LED levels' feasible set in log levels `v = ln u`:
/// `ln(min_level) <= v_i <= 0`, `sum exp(v_i) <= budget` (a convex set:
/// the sum of exponentials is convex).
struct LogLevels {
    lo: f64,
    budget: f64,
}

impl LogLevels {
    fn of(field: &LedField) -> Self {
        Self {
            lo: field.led.spec.min_level.ln(),
            budget: field.level_budget(),
        }
    }

    /// Euclidean projection onto the set. With the cap active the KKT
    /// conditions give `w_i = clamp(root of w + mu e^w = v_i)` for one
    /// `mu >= 0`, found by bisection.
    fn project(&self, v: &mut [f64]) {
        let lo = self.lo;
        v.iter_mut().for_each(|x| *x = x.clamp(lo, 0.0));
        if v.iter().map(|x| x.exp()).sum::<f64>() <= self.budget {
            return;
        }
        let orig = v.to_vec();
        let solve = |x: f64, mu: f64| -> f64 {
            // f(w) = w + mu e^w - x is convex and increasing: Newton from
            // w = x (where f >= 0) decreases monotonically to the root.
            let mut w = x;
            for _ in 0..60 {
                let e = mu * w.exp();
                let step = (w + e - x) / (1.0 + e);
                w -= step;
                if step.abs() < 1e-14 {
                    break;
                }
            }
            w.clamp(lo, 0.0)
        };
        let total = |mu: f64| orig.iter().map(|&x| solve(x, mu).exp()).sum::<f64>();
        let (mut a, mut b) = (0.0, 1.0);
        while total(b) > self.budget && b < 1e12 {
            b *= 4.0;
        }
        for _ in 0..100 {
            let m = 0.5 * (a + b);
            if total(m) > self.budget {
                a = m;
            } else {
                b = m;
            }
        }
        for (w, &x) in v.iter_mut().zip(&orig) {
            *w = solve(x, b);
        }
    }

    /// Stationarity measure `||v - P(v - g)||_inf` (nepers of LED level).
    fn measure(&self, v: &[f64], g: &[f64]) -> f64 {
        let mut p: Vec<f64> = v.iter().zip(g).map(|(a, b)| a - b).collect();
        self.project(&mut p);
        p.iter()
            .zip(v)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
}

struct BlockOutcome {
    iterations: usize,
    measure_at_start: f64,
    measure: f64,
}

/// Projected L-BFGS on the log LED levels, from `u` (updated in place):
/// L-BFGS directions (memory 10) on the LEDs not held at a bound, a
/// projected backtracking (Armijo) line search, and a projected-gradient
/// step whenever the quasi-Newton direction does not descend. `obj.eval`
/// takes levels; its gradient is turned into one in log levels.
fn lbfgs(
    obj: &mut LedObjective,
    u: &mut [f64],
    tol: f64,
    max_iter: usize,
    done_before: usize,
    callback: &mut dyn FnMut(&IterationState),
) -> BlockOutcome {
    const MEMORY: usize = 10;
    let set = LogLevels::of(obj.field);
    let mut v: Vec<f64> = u.iter().map(|x| x.ln()).collect();
    set.project(&mut v);
    let eval = |obj: &mut LedObjective, v: &[f64]| {
        let uu: Vec<f64> = v.iter().map(|x| x.exp()).collect();
        let (f, mut g, j) = obj.eval(&uu);
        g.iter_mut().zip(&uu).for_each(|(gv, uv)| *gv *= uv);
        (f, g, j)
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let (mut f, mut g, _) = eval(obj, &v);
    let mut measure = set.measure(&v, &g);
    let measure_at_start = measure;
    let mut hist: VecDeque<(Vec<f64>, Vec<f64>, f64)> = VecDeque::new();
    let mut it = 0;
    while measure > tol && it < max_iter {
        it += 1;
        // LEDs held at a bound by the gradient take no part in the step.
        let held: Vec<bool> = v
            .iter()
            .zip(&g)
            .map(|(&x, &gv)| (x <= set.lo + 1e-12 && gv > 0.0) || (x >= -1e-12 && gv < 0.0))
            .collect();
        let mut q: Vec<f64> = g
            .iter()
            .zip(&held)
            .map(|(&gv, &h)| if h { 0.0 } else { gv })
            .collect();
        let mut alphas = Vec::with_capacity(hist.len());
        for (sk, yk, rho) in hist.iter().rev() {
            let a = rho * dot(sk, &q);
            q.iter_mut().zip(yk).for_each(|(qv, yv)| *qv -= a * yv);
            alphas.push(a);
        }
        let gamma = hist.back().map_or(1.0 / measure.max(1e-12), |(sk, yk, _)| {
            dot(sk, yk) / dot(yk, yk)
        });
        q.iter_mut().for_each(|x| *x *= gamma);
        for ((sk, yk, rho), a) in hist.iter().zip(alphas.iter().rev()) {
            let b = rho * dot(yk, &q);
            q.iter_mut()
                .zip(sk)
                .for_each(|(qv, sv)| *qv += (a - b) * sv);
        }
        let mut d: Vec<f64> = q
            .iter()
            .zip(&held)
            .map(|(&x, &h)| if h { 0.0 } else { -x })
            .collect();
        if dot(&g, &d).is_nan() || dot(&g, &d) >= 0.0 {
            hist.clear();
            d = g.iter().map(|x| -x / measure.max(1e-12)).collect();
        }
        let mut alpha = 1.0;
        let (v_new, f_new, g_new, j_new) = loop {
            let mut t: Vec<f64> = v.iter().zip(&d).map(|(a, b)| a + alpha * b).collect();
            set.project(&mut t);
            let step: Vec<f64> = t.iter().zip(&v).map(|(a, b)| a - b).collect();
            let (ft, gt, jt) = eval(obj, &t);
            if ft <= f + 1e-4 * dot(&g, &step) || alpha < 1e-12 {
                break (t, ft, gt, jt);
            }
            alpha *= 0.5;
        };
        let s: Vec<f64> = v_new.iter().zip(&v).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = g_new.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() && sy > 0.0 {
            hist.push_back((s, y, 1.0 / sy));
            if hist.len() > MEMORY {
                hist.pop_front();
            }
        }
        let stalled = f_new >= f && alpha < 1e-12;
        v = v_new;
        f = f_new;
        g = g_new;
        measure = set.measure(&v, &g);
        callback(&IterationState {
            iteration: done_before + it,
            max_iterations: max_iter,
            objective: j_new,
            optimality: measure,
        });
        if stalled {
            break;
        }
    }
    for (uv, x) in u.iter_mut().zip(&v) {
        *uv = x.exp();
    }
    BlockOutcome {
        iterations: it,
        measure_at_start,
        measure,
    }
}

/// Bounds of every plane: the layers', then an unused one for the
/// backlight plane.
fn plane_bounds(bounds: &[Bounds]) -> Vec<Bounds> {
    let mut b = bounds.to_vec();
    b.push(Bounds {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    });
    b
}

/// The tomographic optimum for an LED display: layer absorbances (front
/// first), the LED solution, and the solver's report. `op` is the normal
/// operator of all planes (`Geometry::new` of the display).
pub fn solve_tomographic(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    params: &SolverParams,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, LedSolution, SolveInfo)> {
    params.validate()?;
    field.check_feasible()?;
    let start = Instant::now();
    let bounds = super::Bounds::of_display(display);
    let nlcd = bounds.len();
    let pb = plane_bounds(&bounds);
    let np = target.len();
    let nv = op.geometry.num_views() as f64;
    let b = op.adjoint_of_constant(target);
    let c = target.iter().map(|t| t * t).sum::<f64>() * nv;
    let b_cd_m2 = display.backlight_cd_m2;

    // Start from the heuristic.
    let (h_layers, h_led) = solve_heuristic(display, field, op, target)?;
    let mut u = h_led.levels;
    let mut rear_lcd: Vec<Vec<f64>> = h_layers[1..].to_vec();
    let mut iterations = 0;
    let mut rounds = 0;
    let mut last_measure;
    loop {
        rounds += 1;
        let mut lcd_opt_at_start = 0.0;
        if nlcd > 1 {
            let a_b = LedSolution::of_levels(field, b_cd_m2, u.clone()).absorbance;
            let mut init = rear_lcd.clone();
            init.push(a_b);
            let (layers, info) = solve_partial(
                op,
                target,
                &pb,
                1,
                params,
                Some(init),
                &mut |s: &IterationState| {
                    callback(&IterationState {
                        iteration: iterations + s.iteration,
                        ..*s
                    })
                },
            )?;
            iterations += info.iterations;
            lcd_opt_at_start = if info.iterations <= 1 {
                info.optimality
            } else {
                f64::INFINITY
            };
            rear_lcd = layers[1..nlcd].to_vec();
        }
        let mut rear = rear_lcd.clone();
        rear.push(vec![0.0; np]);
        let mut obj = LedObjective {
            field,
            b_cd_m2,
            ev: Evaluator::new(op, target, &b, &pb, c),
            rear,
            scale: np as f64 / field.num_leds() as f64,
        };
        let out = lbfgs(
            &mut obj,
            &mut u[..],
            params.tolerance,
            params.max_iterations.saturating_sub(iterations).max(1),
            iterations,
            callback,
        );
        iterations += out.iterations;
        last_measure = out.measure;
        let settled = nlcd == 1
            || (lcd_opt_at_start <= params.tolerance && out.measure_at_start <= params.tolerance);
        if settled || iterations >= params.max_iterations || rounds >= 200 {
            break;
        }
    }

    // Final point: objective, layer optimality over every layer, LED measure.
    let led = LedSolution::of_levels(field, b_cd_m2, u);
    let mut rear = rear_lcd.clone();
    rear.push(led.absorbance.clone());
    let mut ev = Evaluator::new(op, target, &b, &pb, c);
    let objective = ev.eval(&rear);
    let front = ev.front.clone();
    let mut optimality = 0.0f64;
    for k in 0..nlcd {
        let a = if k == 0 { &front } else { &rear_lcd[k - 1] };
        let bk = bounds[k];
        optimality = optimality.max(
            a.par_iter()
                .zip(ev.grad[k].par_iter())
                .map(|(&v, &gr)| (v - bk.clamp(v - gr)).abs())
                .reduce(|| 0.0, f64::max),
        );
    }
    let gb = &ev.grad[nlcd];
    let w: Vec<f64> = gb
        .iter()
        .zip(&led.field_cd_m2)
        .map(|(g, lv)| -g / lv)
        .collect();
    let mut gv = field.adjoint(&w);
    let nleds = field.num_leds() as f64;
    gv.iter_mut()
        .zip(&led.levels)
        .for_each(|(g, u)| *g *= u / nleds);
    let log_levels: Vec<f64> = led.levels.iter().map(|u| u.ln()).collect();
    let led_opt = LogLevels::of(field).measure(&log_levels, &gv);
    let _ = last_measure;
    let converged = optimality <= params.tolerance && led_opt <= params.tolerance;
    if params.require_convergence && !converged {
        return Err(Error::NotConverged {
            iterations,
            optimality: optimality.max(led_opt),
            tolerance: params.tolerance,
        });
    }
    let mut layers = vec![front];
    layers.extend(rear_lcd);
    let info = SolveInfo {
        iterations,
        objective,
        optimality,
        converged,
        tolerance: params.tolerance,
        restarts: rounds,
        time_s: start.elapsed().as_secs_f64(),
        led_optimality: Some(led_opt),
    };
    Ok((layers, led, info))
}

/// Pixels of each LED's cell (within half a pitch), or the nearest pixel
/// for an LED whose cell misses the image.
fn cells(field: &LedField) -> Vec<Vec<usize>> {
    let (w, h, p) = (field.width, field.height, field.pitch_mm);
    let r = field.led.spec.pitch_mm / 2.0;
    field
        .sites
        .par_iter()
        .map(|s| {
            let x0 = ((s.x_mm - r) / p - 0.5).ceil().max(0.0) as usize;
            let x1 = (((s.x_mm + r) / p - 0.5).floor() + 1.0).clamp(0.0, w as f64) as usize;
            let y0 = ((s.y_mm - r) / p - 0.5).ceil().max(0.0) as usize;
            let y1 = (((s.y_mm + r) / p - 0.5).floor() + 1.0).clamp(0.0, h as f64) as usize;
            let mut px = Vec::new();
            for y in y0.min(h)..y1 {
                for x in x0.min(w)..x1 {
                    let dx = (x as f64 + 0.5) * p - s.x_mm;
                    let dy = (y as f64 + 0.5) * p - s.y_mm;
                    if dx * dx + dy * dy <= r * r {
                        px.push(y * w + x);
                    }
                }
            }
            if px.is_empty() {
                let x = ((s.x_mm / p - 0.5).round().max(0.0) as usize).min(w - 1);
                let y = ((s.y_mm / p - 0.5).round().max(0.0) as usize).min(h - 1);
                px.push(y * w + x);
            }
            px
        })
        .collect()
}

/// Multiply every level by one factor `s` (floors kept) so that
/// `sum max(s u_i, floor) = budget`, when the levels exceed it.
fn global_dim(field: &LedField, u: &mut [f64]) {
    let budget = field.level_budget();
    let floor = field.led.spec.min_level;
    if u.iter().sum::<f64>() <= budget {
        return;
    }
    let total = |s: f64| u.iter().map(|v| (s * v).max(floor)).sum::<f64>();
    let (mut a, mut b) = (0.0, 1.0);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if total(m) > budget {
            b = m;
        } else {
            a = m;
        }
    }
    u.iter_mut().for_each(|v| *v = (a * *v).max(floor));
}

/// The Seetzen-style heuristic for an LED display: layer absorbances
/// (front first) and the LED solution.
pub fn solve_heuristic(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
) -> Result<(Vec<Vec<f64>>, LedSolution)> {
    field.check_feasible()?;
    let bounds = super::Bounds::of_display(display);
    let nlcd = bounds.len();
    let b_cd_m2 = display.backlight_cd_m2;
    let floor = field.led.spec.min_level;
    // Relative target in [black, 1]: L* / (B prod t_max).
    let lmax: f64 = bounds.iter().map(|b| b.lo).sum();
    let root = 1.0 / (nlcd + 1) as f64;
    let desired: Vec<f64> = target
        .par_iter()
        .map(|a| (-(a - lmax)).exp().min(1.0).powf(root))
        .collect();
    let cells = cells(field);
    let cell_mean = |img: &[f64]| -> Vec<f64> {
        cells
            .par_iter()
            .map(|c| c.iter().map(|&p| img[p]).sum::<f64>() / c.len() as f64)
            .collect()
    };
    let want = cell_mean(&desired);
    let mut u: Vec<f64> = want.iter().map(|v| v.clamp(floor, 1.0)).collect();
    for _ in 0..10 {
        let rel: Vec<f64> = field.synthesize(&u).iter().map(|l| l / b_cd_m2).collect();
        let got = cell_mean(&rel);
        for ((uv, w), g) in u.iter_mut().zip(&want).zip(&got) {
            *uv = (*uv * w / g).clamp(floor, 1.0);
        }
    }
    global_dim(field, &mut u);
    let led = LedSolution::of_levels(field, b_cd_m2, u);

    // Rear LCD layers: the stacked heuristic on what the backlight leaves.
    let (w, h) = (field.width, field.height);
    let mut rear: Vec<Vec<f64>> = Vec::with_capacity(nlcd);
    if nlcd > 1 {
        let residual: Vec<f64> = target
            .iter()
            .zip(&led.absorbance)
            .map(|(t, a)| t - a)
            .collect();
        let n = nlcd as f64;
        let rooted: Vec<f64> = residual.iter().map(|a| (-a / n).exp()).collect();
        for (k, bk) in bounds.iter().enumerate().skip(1) {
            let sigma = op.geometry.shifts_px[k]
                .iter()
                .fold(0.0f64, |m, s| m.max(s.abs()));
            let blurred = super::heuristic::gaussian_blur(&rooted, w, h, sigma);
            rear.push(
                blurred
                    .iter()
                    .map(|t| bk.clamp(-t.max(1e-300).ln()))
                    .collect(),
            );
        }
    }
    rear.push(led.absorbance.clone());
    let front = crate::chroma::front_channel(target, &op.rear_view_mean(&rear), bounds[0]);
    rear.pop();
    let mut layers = vec![front];
    layers.extend(rear);
    Ok((layers, led))
}
