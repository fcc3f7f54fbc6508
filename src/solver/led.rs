//! Both modes for displays with an LED backlight ([`crate::backlight`]).
//!
//! The backlight is one more plane of the model, behind the layers, whose
//! absorbance `a_B = -ln(L_B / B)` is not free but follows from the LED
//! levels `u`: `L_B = L_led K u`. The objective is docs/model.md's `J` over all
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
//! projected gradient needs over 10x the iterations: the objective is
//! flat wherever the LCD can compensate the backlight.) Rear LCD layers,
//! where the stack has more than one, are solved jointly with the LEDs in
//! the same L-BFGS (alternating the two blocks crawls: the front and rear
//! layers keep compensating each other's moves). Gradients with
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
//!    over the cone ([`super::front::front_channel`]).

use super::lbfgs::lbfgs;
use super::params::{SolveInfo, SolverParams};
use super::problem::{Evaluator, Problem};
use super::{Bounds, IterationState};
use crate::backlight::LedField;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::projector::NormalOperator;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Name of the tomographic LED method, as written into reports.
pub const METHOD: &str = "projected L-BFGS jointly on the LED log-levels and rear layers (exact gradient, front layer eliminated in closed form)";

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

/// `sigma = sqrt(pixels / LEDs)`, the scale of the LED variables
/// `x = sigma ln u` ([`Joint`]).
fn level_scale(pixels: usize, leds: usize) -> f64 {
    (pixels as f64 / leds as f64).sqrt()
}

/// Pixels per task of the per-pixel passes.
const CHUNK: usize = 4096;

/// The largest change of an LED's log level (nepers) that a first trial
/// step of the LED solve's line search makes. L-BFGS's quadratic model
/// of `J` in the log levels holds over a small change only: the
/// backlight is linear in the levels, not in their logarithms, and the
/// front's clamps move with it. Early quasi-Newton steps asked for
/// changes that the line search then cut by 10-1000x, one evaluation a
/// halving. A cap of 2 nepers (a factor 7.4 in level) halved the
/// evaluations of a cold 1920x1080 `led-lcd` solve at the same
/// iterations; 0.3 nepers doubled the iterations, 4 took 3x the
/// backtracking (docs/performance.md, "LED frames: the line search").
const MAX_LEVEL_STEP_NP: f64 = 2.0;

/// `out = -ln(l / b)`, the backlight plane's absorbance, four lanes at a
/// time (`wide`'s logarithm, within a few ulp of `f64::ln`; a lane that is
/// not a positive normal number goes through `f64::ln`). Every lane is
/// computed alone, the tail padded, so a pixel's bits do not depend on
/// where the slice starts or ends.
fn neg_ln_ratio(l: &[f64], b: f64, out: &mut [f64]) {
    fn lanes(q: [f64; 4]) -> [f64; 4] {
        let mut r = wide::f64x4::from_array(q).ln().to_array();
        for (r, q) in r.iter_mut().zip(q) {
            if !(q.is_normal() && q > 0.0) {
                *r = q.ln();
            }
        }
        r
    }
    assert_eq!(l.len(), out.len());
    for (lv, ov) in l.chunks(4).zip(out.chunks_mut(4)) {
        let mut q = [1.0; 4];
        for (q, lv) in q.iter_mut().zip(lv) {
            *q = lv / b;
        }
        for (o, r) in ov.iter_mut().zip(lanes(q)) {
            *o = -r;
        }
    }
}

/// The reduced objective over all free variables, with the front layer
/// eliminated: `x = [rear layers (pixels each) | sigma * v]`, `v = ln u`
/// the log LED levels, scaled by `sigma = sqrt(pixels / LEDs)` so that
/// both blocks have curvature of the same order (an LED's level moves
/// its whole footprint). `f = J * pixels`.
struct Joint<'a> {
    field: &'a LedField,
    b_cd_m2: f64,
    ev: Evaluator<'a>,
    bounds: Vec<Bounds>,
    set: LogLevels,
    np: usize,
    sigma: f64,
    /// Rear layers then the backlight plane, filled per evaluation.
    rear: Vec<Vec<f64>>,
    /// The backlight's luminance at every pixel (cd/m^2) and the
    /// adjoint's per-pixel weights, per evaluation.
    field_cd_m2: Vec<f64>,
    weights: Vec<f64>,
    /// The LEDs' curvature estimate for L-BFGS's initial inverse Hessian
    /// (LED-only problems with a Gaussian PSF; see [`Curvature`]), and its
    /// value at the last evaluated point.
    curvature: Option<Curvature>,
    /// The curvature estimate at the last evaluated point, formed when
    /// L-BFGS asks for it (once an iteration, not in every trial of its
    /// line search), and the levels it is formed at.
    diagonal: Vec<f64>,
    diagonal_levels: Vec<f64>,
    diagonal_formed: bool,
    /// Augmented-Lagrangian term for the power cap, `(lambda, rho)`: while
    /// it is set, the cap is not part of the projection.
    penalty: Option<(f64, f64)>,
    /// A price on the levels, `lambda sum u` added to `f` (the power cap's
    /// Lagrangian at a fixed multiplier): while it is set, the cap is not
    /// part of the projection.
    price: Option<f64>,
    /// A sequence's temporal term on the log levels, `(W, v')`:
    /// `W / LEDs sum (v - v')^2` added to `J` (the rear layers' term is in
    /// the evaluator's problem).
    level_prior: Option<(f64, Vec<f64>)>,
}

impl<'a> Joint<'a> {
    /// The joint problem over `problem`'s rear planes (the backlight's
    /// last) and `field`'s LEDs, with fresh buffers; `sigma` follows from
    /// the sizes.
    fn new(
        field: &'a LedField,
        b_cd_m2: f64,
        problem: &'a Problem<'a>,
        bounds: Vec<Bounds>,
        curvature: Option<Curvature>,
        level_prior: Option<(f64, Vec<f64>)>,
    ) -> Self {
        let np = problem.target.len();
        let planes = bounds.len();
        Self {
            field,
            b_cd_m2,
            ev: Evaluator::new(problem),
            bounds,
            set: LogLevels::of(field),
            np,
            sigma: level_scale(np, field.num_leds()),
            rear: vec![vec![0.0; np]; planes],
            field_cd_m2: vec![0.0; np],
            weights: vec![0.0; np],
            curvature,
            diagonal: Vec::new(),
            diagonal_levels: Vec::new(),
            diagonal_formed: false,
            penalty: None,
            price: None,
            level_prior,
        }
    }

    pub(crate) fn nrear(&self) -> usize {
        self.bounds.len() - 1
    }

    fn levels(&self, x: &[f64]) -> Vec<f64> {
        x[self.nrear() * self.np..]
            .iter()
            .map(|z| (z / self.sigma).exp())
            .collect()
    }

    /// `(f, grad f, J)`.
    fn eval(&mut self, x: &[f64]) -> (f64, Vec<f64>, f64) {
        let (np, nr) = (self.np, self.nrear());
        for k in 0..nr {
            self.rear[k].copy_from_slice(&x[k * np..(k + 1) * np]);
        }
        let u = self.levels(x);
        self.field.synthesize_into(&u, &mut self.field_cd_m2);
        let b_cd_m2 = self.b_cd_m2;
        self.rear[nr]
            .par_chunks_mut(CHUNK)
            .zip(self.field_cd_m2.par_chunks(CHUNK))
            .for_each(|(a, l)| neg_ln_ratio(l, b_cd_m2, a));
        let j = self.ev.eval(&self.rear);
        let mut g = Vec::with_capacity(x.len());
        for k in 0..nr {
            g.extend_from_slice(&self.ev.grad[k + 1]);
        }
        // d J / d L_B = -g_B / L_B.
        self.weights
            .par_chunks_mut(CHUNK)
            .zip(self.ev.grad[nr + 1].par_chunks(CHUNK))
            .zip(self.field_cd_m2.par_chunks(CHUNK))
            .for_each(|((w, g), l)| {
                for ((w, g), lv) in w.iter_mut().zip(g).zip(l) {
                    *w = -g / lv;
                }
            });
        let gu = self.field.adjoint(&self.weights);
        if self.curvature.is_some() {
            self.diagonal_levels.clone_from(&u);
            self.diagonal_formed = false;
        }
        // d/dx_v = (1/sigma) u d/du.
        let mut j = j;
        let mut f = j * np as f64;
        let mut pen = 0.0;
        if let Some((lambda, rho)) = self.penalty {
            // (rho/2) max(0, c + lambda/rho)^2 - lambda^2/(2 rho), with
            // c = sum u - budget.
            let c = u.iter().sum::<f64>() - self.set.budget;
            let m = (c + lambda / rho).max(0.0);
            f += 0.5 * rho * m * m - lambda * lambda / (2.0 * rho);
            pen = rho * m;
        }
        if let Some(lambda) = self.price {
            f += lambda * u.iter().sum::<f64>();
            pen += lambda;
        }
        g.extend(
            gu.iter()
                .zip(&u)
                .map(|(gv, uv)| (gv + pen) * uv / self.sigma),
        );
        if let Some((weight, prev)) = &self.level_prior {
            let off = nr * np;
            let n = prev.len() as f64;
            let mut sq = 0.0;
            for (i, vp) in prev.iter().enumerate() {
                let d = x[off + i] / self.sigma - vp;
                sq += d * d;
                // d/dx_v = (1/sigma) d/dv.
                g[off + i] += 2.0 * weight * np as f64 / n * d / self.sigma;
            }
            j += weight * sq / n;
            f += weight * sq * np as f64 / n;
        }
        (f, g, j)
    }

    /// The temporal term's value at `x` (nepers^2), where there is one.
    fn temporal_term(&self, x: &[f64], prior: Option<&super::problem::Prior>) -> Option<f64> {
        let prior = prior?;
        let (np, nr) = (self.np, self.nrear());
        let planes: Vec<&[f64]> = (0..nr).map(|k| &x[k * np..(k + 1) * np]).collect();
        let mut t = prior.value(&planes);
        if let Some((weight, prev)) = &self.level_prior {
            let off = nr * np;
            let sq: f64 = prev
                .iter()
                .enumerate()
                .map(|(i, vp)| (x[off + i] / self.sigma - vp).powi(2))
                .sum();
            t += weight * sq / prev.len() as f64;
        }
        Some(t)
    }

    fn project(&self, x: &mut [f64]) {
        let np = self.np;
        for (k, bk) in self.bounds[1..].iter().enumerate() {
            x[k * np..(k + 1) * np]
                .par_iter_mut()
                .for_each(|v| *v = bk.clamp(*v));
        }
        let off = self.nrear() * np;
        let mut v: Vec<f64> = x[off..].iter().map(|z| z / self.sigma).collect();
        if self.penalty.is_some() || self.price.is_some() {
            self.set.box_only().project(&mut v);
        } else {
            self.set.project(&mut v);
        }
        for (z, vv) in x[off..].iter_mut().zip(v) {
            *z = vv * self.sigma;
        }
    }

    /// `(layer measure, LED measure)`: the projected per-pixel gradient of
    /// the rear layers (nepers) and the LEDs' `||v - P_V(v - grad_v (f /
    /// LEDs))||_inf`.
    fn measures(&self, x: &[f64], g: &[f64]) -> (f64, f64) {
        let (np, nr) = (self.np, self.nrear());
        let mut lcd = 0.0f64;
        for (k, bk) in self.bounds[1..].iter().enumerate() {
            let r = k * np..(k + 1) * np;
            lcd = lcd.max(
                x[r.clone()]
                    .par_iter()
                    .zip(g[r].par_iter())
                    .map(|(&v, &gr)| (v - bk.clamp(v - gr)).abs())
                    .reduce(|| 0.0, f64::max),
            );
        }
        let off = nr * np;
        let n = self.field.num_leds() as f64;
        let v: Vec<f64> = x[off..].iter().map(|z| z / self.sigma).collect();
        let gv: Vec<f64> = g[off..].iter().map(|gz| gz * self.sigma / n).collect();
        let set = if self.penalty.is_some() || self.price.is_some() {
            self.set.box_only()
        } else {
            self.set
        };
        (lcd, set.measure(&v, &gv))
    }

    /// Variables held at a box bound by the gradient.
    fn held(&self, x: &[f64], g: &[f64]) -> Vec<bool> {
        let (np, nr) = (self.np, self.nrear());
        let lo_v = self.set.lo * self.sigma;
        x.par_iter()
            .zip(g.par_iter())
            .enumerate()
            .map(|(i, (&xv, &gv))| {
                let (lo, hi) = if i < nr * np {
                    let b = self.bounds[1 + i / np];
                    (b.lo, b.hi)
                } else {
                    (lo_v, 0.0)
                };
                (xv <= lo + 1e-12 && gv > 0.0) || (xv >= hi - 1e-12 && gv < 0.0)
            })
            .collect()
    }
}

impl<'a> super::lbfgs::Problem for Joint<'a> {
    fn eval(&mut self, x: &[f64]) -> (f64, Vec<f64>, f64) {
        Joint::eval(self, x)
    }
    fn project(&self, x: &mut [f64]) {
        Joint::project(self, x)
    }
    fn measure(&self, x: &[f64], g: &[f64]) -> (f64, Option<f64>) {
        let (a, b) = self.measures(x, g);
        (a.max(b), None)
    }
    fn held(&self, x: &[f64], g: &[f64]) -> Vec<bool> {
        Joint::held(self, x, g)
    }
    fn diagonal(&mut self) -> Option<&[f64]> {
        let c = self.curvature.as_ref()?;
        if self.diagonal_levels.is_empty() {
            return None;
        }
        if !self.diagonal_formed {
            // The front and the backlight are still the last evaluation's.
            self.diagonal = c.levels(
                &self.ev.front,
                self.bounds[0],
                &self.field_cd_m2,
                &self.diagonal_levels,
                self.sigma,
            );
            if let Some((weight, prev)) = &self.level_prior {
                let extra =
                    2.0 * weight * self.np as f64 / prev.len() as f64 / (self.sigma * self.sigma);
                self.diagonal.iter_mut().for_each(|d| *d += extra);
            }
            self.diagonal_formed = true;
        }
        Some(self.diagonal.as_slice())
    }
    /// At most [`MAX_LEVEL_STEP_NP`] of change in any LED's log level.
    fn step_limit(&self, d: &[f64]) -> f64 {
        let off = self.nrear() * self.np;
        let largest_np = d[off..].iter().fold(0.0f64, |a, v| a.max(v.abs())) / self.sigma;
        if largest_np > MAX_LEVEL_STEP_NP {
            MAX_LEVEL_STEP_NP / largest_np
        } else {
            1.0
        }
    }
}

/// A Gauss-Newton estimate of `d^2 f / d x_i^2` for the LED variables
/// `x_i = sigma ln u_i` of a problem whose only plane behind the front is
/// the backlight's:
/// `(1/sigma^2) u_i^2 sum_p c_p (L_led psf_i(p) / L_B(p))^2`, with
/// `c_p = (2/V) (H_BB(p,p) - [front free at p] |H_0B(., p)|^2 / V)`, the
/// reduced Hessian's diagonal in the backlight's absorbance (the free front
/// absorbs its view mean). The sum over pixels is the adjoint of a field
/// whose PSF is the square of the Gaussian (sigma / sqrt 2).
struct Curvature {
    squared: LedField,
    /// Per pixel: `H_BB(p,p)` and `|H_0B(., p)|^2 / V`, times `2 / V`.
    hbb: Vec<f64>,
    h0b: Vec<f64>,
}

impl Curvature {
    fn new(field: &LedField, op: &NormalOperator) -> Option<Self> {
        let crate::backlight::PsfSpec::Gaussian { sigma_mm } = field.led.spec.psf else {
            return None;
        };
        let mut led = field.led.clone();
        led.spec.psf = crate::backlight::PsfSpec::Gaussian {
            sigma_mm: sigma_mm / std::f64::consts::SQRT_2,
        };
        let squared = LedField::new(&led, field.width, field.height, field.pitch_mm).ok()?;
        let (w, h) = (field.width, field.height);
        let nl = op.geometry.num_layers();
        let nv = op.geometry.num_views() as f64;
        let (bb, ob) = (&op.h[nl - 1][nl - 1], &op.h[0][nl - 1]);
        let diag = |m: &crate::banded::Banded, n: usize| -> Vec<f64> {
            (0..n).map(|i| m.get(i, i)).collect()
        };
        let colsq = |m: &crate::banded::Banded, n: usize| -> Vec<f64> {
            let half = m.half();
            (0..n)
                .map(|i| {
                    (i.saturating_sub(half)..(i + half + 1).min(n))
                        .map(|q| m.get(q, i).powi(2))
                        .sum()
                })
                .collect()
        };
        let (bx, by) = (diag(&bb.x, w), diag(&bb.y, h));
        let (ox, oy) = (colsq(&ob.x, w), colsq(&ob.y, h));
        let mut hbb = Vec::with_capacity(w * h);
        let mut h0b = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                hbb.push(2.0 / nv * bx[i] * by[j]);
                h0b.push(2.0 / nv * ox[i] * oy[j] / nv);
            }
        }
        Some(Self { squared, hbb, h0b })
    }

    /// The estimate at the evaluated point: its front, the backlight
    /// `l` (cd/m^2) and levels `u`.
    fn levels(&self, front: &[f64], b0: Bounds, l: &[f64], u: &[f64], sigma: f64) -> Vec<f64> {
        let w: Vec<f64> = front
            .par_iter()
            .zip(l.par_iter())
            .zip(self.hbb.par_iter().zip(self.h0b.par_iter()))
            .map(|((&f, &lv), (&hb, &ob))| {
                let free = f > b0.lo && f < b0.hi;
                let c = if free { (hb - ob).max(0.0) } else { hb };
                c / (lv * lv)
            })
            .collect();
        let l_led = self.squared.led.spec.led_peak_cd_m2;
        self.squared
            .adjoint(&w)
            .iter()
            .zip(u)
            .map(|(s, uv)| uv * uv * l_led * s / (sigma * sigma))
            .collect()
    }
}

/// The LED levels' feasible set in log levels `v = ln u`:
/// `ln(min_level) <= v_i <= 0`, `sum exp(v_i) <= budget` (a convex set:
/// the sum of exponentials is convex).
#[derive(Clone, Copy)]
struct LogLevels {
    lo: f64,
    budget: f64,
}

impl LogLevels {
    /// The same box without the power cap.
    fn box_only(&self) -> Self {
        Self {
            lo: self.lo,
            budget: f64::INFINITY,
        }
    }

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
        let orig = v.to_vec();
        v.iter_mut().for_each(|x| *x = x.clamp(lo, 0.0));
        if v.iter().map(|x| x.exp()).sum::<f64>() <= self.budget {
            return;
        }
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

/// Iterations a warm-started LED solve gets before it starts again from
/// the heuristic: the previous frame's levels can leave the projected
/// L-BFGS creeping just above the LED measure's tolerance, and a cold
/// start from the heuristic then costs less than creeping on. The limit
/// sits well above what a converging warm frame takes, so that only a
/// stalled one falls back (the figures: `docs/performance.md`,
/// "Sequences", and `research/notes.md`, "Sequences").
pub const WARM_START_ITERATIONS: usize = 400;

/// The tomographic optimum for an LED display: layer absorbances (front
/// first), the LED solution, and the solver's report. `op` is the normal
/// operator of all planes (`Geometry::new` of the display).
/// `continuation`: a sequence frame's warm start (the previous frame's
/// rear layers and levels, carried along the motion where it was
/// followed) and temporal term; `unshifted`: the previous frame's
/// solution where it was, where the motion moved it. A warm solve starts
/// from the lowest in `J + T` of the carried start, the unshifted one and
/// the heuristic ([`choose_start`]); one that starts from either of the
/// first two gets [`WARM_START_ITERATIONS`] to converge before it starts
/// again from the heuristic.
#[allow(clippy::too_many_arguments)]
pub fn solve_tomographic(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    params: &SolverParams,
    continuation: Option<&super::Continuation>,
    unshifted: Option<&super::Continuation>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<(Vec<Vec<f64>>, LedSolution, SolveInfo)> {
    let Some(c) = continuation.filter(|c| c.warm_start) else {
        return solve_from(
            display,
            field,
            op,
            target,
            params,
            continuation,
            None,
            None,
            callback,
        )
        .map(|s| s.parts());
    };
    let t = Instant::now();
    let (init, heuristic, mut report) = choose_start(display, field, op, target, c, unshifted)?;
    report.time_s = t.elapsed().as_secs_f64();
    if report.from == super::StartFrom::Cold {
        // The heuristic is the start: a cold solve, with nothing to fall
        // back to.
        let (layers, led, mut info) = solve_from(
            display,
            field,
            op,
            target,
            params,
            Some(c),
            None,
            Some(heuristic),
            callback,
        )?
        .parts();
        info.start = Some(report);
        return Ok((layers, led, info));
    }
    let warm_params = SolverParams {
        max_iterations: params.max_iterations.min(WARM_START_ITERATIONS),
        require_convergence: false,
        ..*params
    };
    let mut warm = solve_from(
        display,
        field,
        op,
        target,
        &warm_params,
        Some(c),
        None,
        Some(init),
        callback,
    )?
    .parts();
    if warm.2.converged || params.max_iterations <= WARM_START_ITERATIONS {
        warm.2.start = Some(report);
        return Ok(warm);
    }
    let used = warm.2.iterations;
    log::debug!(
        "LED solve: the warm start did not converge in {used} iterations; from the heuristic"
    );
    let rest = SolverParams {
        max_iterations: params.max_iterations - used,
        ..*params
    };
    let (layers, led, mut info) = solve_from(
        display,
        field,
        op,
        target,
        &rest,
        Some(c),
        None,
        Some(heuristic),
        &mut |s: &IterationState| {
            callback(&IterationState {
                iteration: used + s.iteration,
                max_iterations: params.max_iterations,
                ..*s
            })
        },
    )?
    .parts();
    info.iterations += used;
    info.time_s += warm.2.time_s;
    info.start = Some(report);
    Ok((layers, led, info))
}

/// Where a warm LED solve starts, as the solve's variables `[rear layers
/// | sigma ln u]` (projected): the lowest in `J + T` (the temporal term of
/// `c`) of `c`'s carried rear layers and levels, `unshifted`'s (the
/// previous frame's where they were, where the motion moved them) and the
/// heuristic's. On a pan the levels carried along the motion (a tent
/// interpolation of `ln u` over the LED lattice) can start worse than the
/// unshifted ones (docs/performance.md, "Streaming"). Returns the start,
/// the heuristic's point (the fallback's start) and the account.
fn choose_start(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    c: &super::Continuation,
    unshifted: Option<&super::Continuation>,
) -> Result<(Vec<f64>, Vec<f64>, super::StartReport)> {
    let bounds = super::Bounds::of_display(display);
    let pb = plane_bounds(&bounds);
    let np = target.len();
    let sigma = level_scale(np, field.num_leds());
    let prior = c.prior(true);
    let problem = Problem::with_prior(op, target, &pb, prior.as_ref());
    let mut obj = Joint::new(
        field,
        display.backlight_cd_m2,
        &problem,
        bounds.clone(),
        None,
        level_prior(c),
    );
    let point = |rear: &[Vec<f64>], levels: &[f64]| -> Vec<f64> {
        let mut x: Vec<f64> = rear.iter().flatten().copied().collect();
        x.extend(levels.iter().map(|u| u.ln() * sigma));
        x
    };
    let mut objective = |x: &mut Vec<f64>| -> f64 {
        obj.project(x);
        obj.eval(x).2
    };
    let carried_levels = c.led_levels.as_deref().ok_or_else(|| {
        Error::param("the previous frame's solution does not match this frame's display and size")
    })?;
    let mut carried = point(&c.rear, carried_levels);
    let carried_np2 = objective(&mut carried);
    let mut report = super::StartReport::warm(carried_np2);
    let (h_layers, h_led) = solve_heuristic(display, field, op, target)?;
    let mut heuristic = point(&h_layers[1..], &h_led.levels);
    let cold_np2 = objective(&mut heuristic);
    report.cold_objective_np2 = Some(cold_np2);
    let unshifted = match unshifted.and_then(|u| u.led_levels.as_deref().map(|l| (u, l))) {
        Some((u, levels)) => {
            let mut x = point(&u.rear, levels);
            let j = objective(&mut x);
            report.unshifted_objective_np2 = Some(j);
            Some((x, j))
        }
        None => None,
    };
    let unshifted_np2 = unshifted.as_ref().map_or(f64::INFINITY, |(_, j)| *j);
    let init = if cold_np2 < carried_np2.min(unshifted_np2) {
        report.from = super::StartFrom::Cold;
        heuristic.clone()
    } else if unshifted_np2 < carried_np2 {
        report.from = super::StartFrom::Unshifted;
        unshifted.expect("measured").0
    } else {
        carried
    };
    Ok((init, heuristic, report))
}

/// The temporal term on the log levels of a continuation, `(W, ln u')`,
/// where `W > 0`.
fn level_prior(c: &super::Continuation) -> Option<(f64, Vec<f64>)> {
    match &c.led_levels {
        Some(levels) if c.temporal_weight > 0.0 => {
            Some((c.temporal_weight, levels.iter().map(|u| u.ln()).collect()))
        }
        _ => None,
    }
}

/// Where a priced LED solve ([`solve_at_price`]) starts: rear LCD layers
/// (absorbance, plane 1 first) and LED levels, typically a neighbouring
/// price's solution, and the price on power.
#[derive(Debug, Clone, PartialEq)]
pub struct PriceStart {
    pub rear: Vec<Vec<f64>>,
    pub levels: Vec<f64>,
    /// nepers^2 of `J` per W.
    pub price_np2_per_w: f64,
}

/// A tomographic LED solution with the power cap's multiplier.
#[derive(Debug, Clone)]
pub struct PricedSolution {
    /// Layer absorbances, front first.
    pub layers: Vec<Vec<f64>>,
    pub led: LedSolution,
    pub info: SolveInfo,
    /// The power cap's multiplier, `-dJ/dP` at the solution (nepers^2 per
    /// W): the price of a priced solve, the augmented Lagrangian's last
    /// multiplier under a cap, 0 where no cap binds.
    pub multiplier_np2_per_w: f64,
}

impl PricedSolution {
    fn parts(self) -> (Vec<Vec<f64>>, LedSolution, SolveInfo) {
        (self.layers, self.led, self.info)
    }
}

/// The tomographic optimum at the price `start.price_np2_per_w` on
/// power: the minimum of `J + price P` over the LEDs' box (the power cap
/// out of the projection), started from `start`. A stationary point is
/// one of the problem under the cap `P` it draws, with the price as the
/// cap's multiplier: a point of the quality-power frontier. Without the
/// cap in the projection, its L-BFGS runs about as fast as an uncapped
/// solve, unlike the augmented Lagrangian of a given cap
/// (docs/performance.md, "Compare: the quality-power frontier").
pub fn solve_at_price(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    params: &SolverParams,
    start: &PriceStart,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<PricedSolution> {
    solve_from(
        display,
        field,
        op,
        target,
        params,
        None,
        Some(start),
        None,
        callback,
    )
}

#[allow(clippy::too_many_arguments)]
fn solve_from(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    params: &SolverParams,
    continuation: Option<&super::Continuation>,
    start_at: Option<&PriceStart>,
    init: Option<Vec<f64>>,
    callback: &mut dyn FnMut(&IterationState),
) -> Result<PricedSolution> {
    let priced = start_at.is_some();
    params.validate()?;
    field.check_feasible()?;
    let start = Instant::now();
    let bounds = super::Bounds::of_display(display);
    let nlcd = bounds.len();
    let pb = plane_bounds(&bounds);
    let np = target.len();
    let levels_prev = match continuation {
        Some(c) => {
            c.check(nlcd - 1, np, Some(field.num_leds()))?;
            c.led_levels.as_deref()
        }
        None => None,
    };
    let prior = continuation.and_then(|c| c.prior(true));
    let problem = Problem::with_prior(op, target, &pb, prior.as_ref());
    let sigma = level_scale(np, field.num_leds());

    if let Some(s) = start_at {
        let ok = s.rear.len() == nlcd - 1
            && s.rear.iter().all(|p| p.len() == np)
            && s.levels.len() == field.num_leds()
            && s.levels.iter().all(|u| *u > 0.0 && u.is_finite())
            && s.price_np2_per_w.is_finite()
            && s.price_np2_per_w >= 0.0;
        if !ok {
            return Err(Error::param(
                "the LED solve's start does not match the display and image size",
            ));
        }
    }
    // Start from the chosen point, the given point, the previous frame's
    // solution, or the heuristic.
    let mut x: Vec<f64> = match init {
        Some(x) => x,
        None => match (start_at, continuation, levels_prev) {
            (Some(s), _, _) => {
                let mut x: Vec<f64> = s.rear.iter().flatten().copied().collect();
                x.extend(s.levels.iter().map(|u| u.ln() * sigma));
                x
            }
            (None, Some(c), Some(levels)) if c.warm_start => {
                let mut x: Vec<f64> = c.rear.iter().flatten().copied().collect();
                x.extend(levels.iter().map(|u| u.ln() * sigma));
                x
            }
            _ => {
                let (h_layers, h_led) = solve_heuristic(display, field, op, target)?;
                let mut x: Vec<f64> = h_layers[1..].iter().flatten().copied().collect();
                x.extend(h_led.levels.iter().map(|u| u.ln() * sigma));
                x
            }
        },
    };
    let mut obj = Joint::new(
        field,
        display.backlight_cd_m2,
        &problem,
        bounds.clone(),
        (nlcd == 1).then(|| Curvature::new(field, op)).flatten(),
        continuation.and_then(level_prior),
    );
    // The price in f's units (J * pixels per unit of sum u).
    let per_w = np as f64 * field.led.spec.led_power_w;
    obj.price = start_at.map(|s| s.price_np2_per_w * per_w);
    obj.project(&mut x);
    let mut iterations = 0;
    let tol = params.gradient_tolerance();
    let mut run = |obj: &mut Joint, x: &mut Vec<f64>, iterations: &mut usize| {
        let done = *iterations;
        let out = lbfgs(
            obj,
            x,
            tol,
            params.max_iterations.saturating_sub(done).max(1),
            &mut |s: &IterationState| {
                callback(&IterationState {
                    iteration: done + s.iteration,
                    max_iterations: params.max_iterations,
                    ..*s
                })
            },
        );
        *iterations += out.iterations;
    };
    let budget = obj.set.budget;
    let nleds = field.num_leds() as f64;
    let mut lambda = obj.price.unwrap_or(0.0);
    if budget < nleds && !priced {
        // The power cap by an augmented Lagrangian (box-only inner solves,
        // multiplier updates), then the exact projection and a last solve
        // with the cap in the projection to certify the point.
        let mut rho = np as f64 / nleds;
        let mut last_violation = f64::INFINITY;
        for _ in 0..30 {
            obj.penalty = Some((lambda, rho));
            let before = iterations;
            run(&mut obj, &mut x, &mut iterations);
            let c = obj.levels(&x).iter().sum::<f64>() - budget;
            log::debug!(
                "LED power cap: pass at lambda {lambda:.4e}, rho {rho:.3e}: {} iterations, violation {c:.3e} of {budget:.4}",
                iterations - before
            );
            lambda = (lambda + rho * c).max(0.0);
            if c <= 1e-9 * budget || iterations >= params.max_iterations {
                break;
            }
            if c > 0.25 * last_violation {
                rho *= 10.0;
            }
            last_violation = c;
        }
        obj.penalty = None;
    }
    let before = iterations;
    run(&mut obj, &mut x, &mut iterations);
    log::debug!("LED solve: final pass {} iterations", iterations - before);
    let out = super::lbfgs::Outcome { iterations };

    // Final point: objective, optimality over every layer, LED measure.
    let (_, g, objective) = obj.eval(&x);
    let front = obj.ev.front.clone();
    let (rear_opt, led_opt) = obj.measures(&x, &g);
    let b0 = bounds[0];
    let front_opt = front
        .par_iter()
        .zip(obj.ev.grad[0].par_iter())
        .map(|(&v, &gr)| (v - b0.clamp(v - gr)).abs())
        .reduce(|| 0.0, f64::max);
    let optimality = rear_opt.max(front_opt);
    let temporal_term = obj.temporal_term(&x, prior.as_ref());
    let converged = optimality <= tol && led_opt <= tol;
    if params.require_convergence && !converged {
        return Err(Error::NotConverged {
            iterations: out.iterations,
            reason: format!(
                "optimality {:.3e} > tolerance {tol:.3e}",
                optimality.max(led_opt)
            ),
        });
    }
    let led = LedSolution::of_levels(field, display.backlight_cd_m2, obj.levels(&x));
    if budget >= nleds && !priced {
        lambda = 0.0;
    }
    let mut layers = vec![front];
    for k in 0..nlcd - 1 {
        layers.push(x[k * np..(k + 1) * np].to_vec());
    }
    // The LED levels' problem stops on the measure alone.
    let gradient_rule = SolverParams {
        tolerance: Some(tol),
        gap_tolerance: 0.0,
        ..*params
    };
    let info = SolveInfo {
        converged,
        stop_rule: converged.then_some(super::StopRule::Gradient),
        time_s: start.elapsed().as_secs_f64(),
        led_optimality: Some(led_opt),
        temporal_term,
        ..SolveInfo::measured(&gradient_rule, out.iterations, objective, optimality, None)
    };
    Ok(PricedSolution {
        layers,
        led,
        info,
        multiplier_np2_per_w: lambda / per_w,
    })
}

/// The pixel box `(x0, x1, y0, y1)` (ends exclusive, `x0`/`y0` not
/// clamped to the image) of the disc of radius `r` mm about LED site `s`,
/// for pixels of pitch `p` mm in a `w x h` image.
fn cell_box(
    s: &crate::backlight::LedSite,
    r: f64,
    p: f64,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize) {
    let x0 = ((s.x_mm - r) / p - 0.5).ceil().max(0.0) as usize;
    let x1 = (((s.x_mm + r) / p - 0.5).floor() + 1.0).clamp(0.0, w as f64) as usize;
    let y0 = ((s.y_mm - r) / p - 0.5).ceil().max(0.0) as usize;
    let y1 = (((s.y_mm + r) / p - 0.5).floor() + 1.0).clamp(0.0, h as f64) as usize;
    (x0, x1, y0, y1)
}

/// Pixels of each LED's cell (within half a pitch), as runs of one row
/// `(first pixel, past the last)`, or the nearest pixel for an LED whose
/// cell misses the image.
fn cells(field: &LedField) -> Vec<Vec<(usize, usize)>> {
    let (w, h, p) = (field.width, field.height, field.pitch_mm);
    let r = field.led.spec.pitch_mm / 2.0;
    field
        .sites
        .par_iter()
        .map(|s| {
            let (x0, x1, y0, y1) = cell_box(s, r, p, w, h);
            // An empty range where the cell misses the image's columns.
            let x0 = x0.min(x1);
            let inside = |x: usize, dy: f64| {
                let dx = (x as f64 + 0.5) * p - s.x_mm;
                dx * dx + dy * dy <= r * r
            };
            let mut runs = Vec::new();
            for y in y0.min(h)..y1 {
                let dy = (y as f64 + 0.5) * p - s.y_mm;
                // The row's chord from its half-width, then moved pixel by
                // pixel to the definition's own test.
                let half = (r * r - dy * dy).max(0.0).sqrt();
                let guess = |xm: f64| ((xm / p - 0.5).round().max(0.0) as usize).clamp(x0, x1);
                let (mut a, mut b) = (guess(s.x_mm - half), guess(s.x_mm + half));
                while a < x1 && !inside(a, dy) && a < b {
                    a += 1;
                }
                while a > x0 && inside(a - 1, dy) {
                    a -= 1;
                }
                b = b.max(a);
                while b < x1 && inside(b, dy) {
                    b += 1;
                }
                while b > a && !inside(b - 1, dy) {
                    b -= 1;
                }
                if b > a {
                    runs.push((y * w + a, y * w + b));
                }
            }
            if runs.is_empty() {
                let x = ((s.x_mm / p - 0.5).round().max(0.0) as usize).min(w - 1);
                let y = ((s.y_mm / p - 0.5).round().max(0.0) as usize).min(h - 1);
                runs.push((y * w + x, y * w + x + 1));
            }
            runs
        })
        .collect()
}

/// [`cells`] by its definition: every pixel of the cell's bounding box
/// tested, one index each.
#[cfg(test)]
fn cells_reference(field: &LedField) -> Vec<Vec<usize>> {
    let (w, h, p) = (field.width, field.height, field.pitch_mm);
    let r = field.led.spec.pitch_mm / 2.0;
    field
        .sites
        .par_iter()
        .map(|s| {
            let (x0, x1, y0, y1) = cell_box(s, r, p, w, h);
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
    let led = heuristic_levels(display, field, target)?;
    Ok((heuristic_layers(display, field, op, target, &led), led))
}

/// The heuristic's LED levels alone (the first part of
/// [`solve_heuristic`]), for a caller that forms the LCD layers itself
/// from levels it changes (the sequence's low-pass).
pub fn heuristic_levels(
    display: &Display,
    field: &LedField,
    target: &[f64],
) -> Result<LedSolution> {
    field.check_feasible()?;
    let bounds = super::Bounds::of_display(display);
    let nlcd = bounds.len();
    let b_cd_m2 = display.backlight_cd_m2;
    let floor = field.led.spec.min_level;
    // Relative target in [black, 1]: L* / (B prod t_max).
    let lmax: f64 = bounds.iter().map(|b| b.lo).sum();
    let root = 1.0 / (nlcd + 1) as f64;
    let cells = cells(field);
    let cell_mean = |img: &[f64]| -> Vec<f64> {
        cells
            .par_iter()
            .map(|c| {
                let (sum, n) = c.iter().fold((0.0, 0), |(sum, n), &(a, b)| {
                    (sum + img[a..b].iter().sum::<f64>(), n + b - a)
                });
                sum / n as f64
            })
            .collect()
    };
    // The desired relative backlight `min(1, e^(lmax - a))^root`, as one
    // exponential.
    let mut desired = vec![0.0; target.len()];
    desired
        .par_chunks_mut(CHUNK)
        .zip(target.par_chunks(CHUNK))
        .for_each(|(d, t)| {
            for (d, a) in d.iter_mut().zip(t) {
                *d = ((lmax - a).min(0.0) * root).exp();
            }
        });
    let want = cell_mean(&desired);
    let mut u: Vec<f64> = want.iter().map(|v| v.clamp(floor, 1.0)).collect();
    let mut l_cd_m2 = desired;
    for _ in 0..10 {
        field.synthesize_into(&u, &mut l_cd_m2);
        let got = cell_mean(&l_cd_m2);
        for ((uv, w), g) in u.iter_mut().zip(&want).zip(&got) {
            *uv = (*uv * w / (g / b_cd_m2)).clamp(floor, 1.0);
        }
    }
    global_dim(field, &mut u);
    Ok(LedSolution::of_levels(field, b_cd_m2, u))
}

/// The heuristic's LCD layers (absorbance, front first) for LED levels
/// `led`: the stacked heuristic on what the backlight leaves, and the
/// front compensating the rest.
pub fn heuristic_layers(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    led: &LedSolution,
) -> Vec<Vec<f64>> {
    heuristic_layers_and_mean(display, field, op, target, led).0
}

/// [`heuristic_layers`], and the view mean of the planes behind the front
/// (the rear LCD layers and the backlight) that the front compensates.
pub fn heuristic_layers_and_mean(
    display: &Display,
    field: &LedField,
    op: &NormalOperator,
    target: &[f64],
    led: &LedSolution,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let bounds = super::Bounds::of_display(display);
    let nlcd = bounds.len();
    // Rear LCD layers: the stacked heuristic on what the backlight leaves.
    let (w, h) = (field.width, field.height);
    let mut rear: Vec<Vec<f64>> = Vec::with_capacity(nlcd);
    if nlcd > 1 {
        let n = nlcd as f64;
        let rooted: Vec<f64> = target
            .par_iter()
            .zip(&led.absorbance)
            .map(|(t, a)| (-(t - a) / n).exp())
            .collect();
        for (k, bk) in bounds.iter().enumerate().skip(1) {
            let sigma = op.geometry.shifts_px[k]
                .iter()
                .fold(0.0f64, |m, s| m.max(s.abs()));
            let blurred = super::heuristic::gaussian_blur(&rooted, w, h, sigma);
            rear.push(
                blurred
                    .par_iter()
                    .map(|t| bk.clamp(-t.max(1e-300).ln()))
                    .collect(),
            );
        }
    }
    let mean = {
        let mut planes: Vec<&[f64]> = rear.iter().map(|l| l.as_slice()).collect();
        planes.push(&led.absorbance);
        op.rear_view_mean(&planes)
    };
    let front = super::front::front_channel(target, &mean, bounds[0]);
    let mut layers = vec![front];
    layers.extend(rear);
    (layers, mean)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::{DisplayFile, DisplayOverrides};
    use crate::model::Geometry;

    fn setup(cap: Option<f64>) -> (Display, LedField, NormalOperator, Vec<f64>) {
        let d = DisplayFile::preset("led-lcd")
            .unwrap()
            .resolve(&DisplayOverrides {
                pitch_mm: Some(1.0),
                power_cap_w: cap,
                ..Default::default()
            })
            .unwrap();
        let (w, h) = (40, 30);
        let field = LedField::new(d.led.as_ref().unwrap(), w, h, 1.0).unwrap();
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let (lo, hi) = (d.black_cd_m2(), d.peak_cd_m2());
        let target = (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f64, (p / w) as f64);
                let v = 0.5 + 0.5 * (x / 5.0).sin() * (y / 7.0).cos();
                -((lo * (hi / lo).powf(v)) / d.backlight_cd_m2).ln()
            })
            .collect();
        (d, field, op, target)
    }

    /// [`setup`] without a power cap, with the planes' bounds of the joint
    /// problem and the LED variables' scale.
    fn joint_setup() -> (
        Display,
        LedField,
        NormalOperator,
        Vec<f64>,
        Vec<Bounds>,
        f64,
    ) {
        let (d, field, op, target) = setup(None);
        let pb = plane_bounds(&Bounds::of_display(&d));
        let sigma = level_scale(target.len(), field.num_leds());
        (d, field, op, target, pb, sigma)
    }

    /// The four-lane logarithm against `f64::ln`: within 2 ulp over the
    /// backlight's range and beyond (1e-9 to 1e3 of the reference), the
    /// same bits wherever a slice is cut, and `f64::ln`'s answer for zero,
    /// subnormal, negative and non-finite ratios.
    #[test]
    fn four_lane_log_matches_f64_ln() {
        let b = 2612.0;
        let l: Vec<f64> = (0..20011)
            .map(|i| {
                b * 10f64.powf(-9.0 + 12.0 * i as f64 / 20010.0) * (1.0 + 1e-3 * (i % 7) as f64)
            })
            .collect();
        let mut out = vec![0.0; l.len()];
        neg_ln_ratio(&l, b, &mut out);
        let mut worst = 0.0f64;
        for (lv, o) in l.iter().zip(&out) {
            let want = -(lv / b).ln();
            let ulp =
                (f64::from_bits(want.abs().to_bits() + 1) - want.abs()).max(f64::MIN_POSITIVE);
            worst = worst.max((o - want).abs() / ulp);
        }
        assert!(worst <= 2.0, "{worst} ulp");
        // Cut anywhere: the same bits.
        for cut in [1, 2, 3, 5, 4097] {
            let mut parts = vec![0.0; l.len()];
            let (a, bb) = parts.split_at_mut(cut);
            neg_ln_ratio(&l[..cut], b, a);
            neg_ln_ratio(&l[cut..], b, bb);
            assert!(
                parts
                    .iter()
                    .zip(&out)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "cut {cut}"
            );
        }
        let odd = [0.0, 1e-320 * b, -1.0, f64::INFINITY, f64::NAN, b];
        let mut o = [0.0; 6];
        neg_ln_ratio(&odd, b, &mut o);
        for (v, o) in odd.iter().zip(o) {
            let want = -(v / b).ln();
            assert!(
                o.to_bits() == want.to_bits() || (o.is_nan() && want.is_nan()),
                "{v}: {o} vs {want}"
            );
        }
    }

    /// The LEDs' Gauss-Newton curvature against its definition: the
    /// second difference of `f` along each LED's linearised change of the
    /// backlight's absorbance, `d a_B = -(u_i L_led psf_i / L_B) dx_i /
    /// sigma` (the front re-eliminated at each point), at the heuristic's
    /// levels and at the optimum, for every LED whose curvature is at
    /// least a hundredth of the largest. The estimate keeps only each
    /// pixel's own entry of the reduced Hessian and takes the front's
    /// clamps per pixel; here it is 0.57-2.27 times the definition, and
    /// the test allows 0.4-2.5. A wrong power of `u`, of `L_led` or of
    /// `sigma` is off by orders of magnitude.
    /// The cells as row runs hold exactly the pixels the definition's
    /// test gives, in the same order, at two LED pitches.
    #[test]
    fn cells_as_runs_are_the_definitions_pixels() {
        let (d, field, _, _) = setup(None);
        for f in [field, {
            let mut led = d.led.clone().expect("an LED display");
            led.spec.pitch_mm *= 0.73;
            LedField::new(&led, 97, 61, d.pitch_mm).expect("a field")
        }] {
            let runs = cells(&f);
            let want = cells_reference(&f);
            assert_eq!(runs.len(), want.len());
            let mut pixels = 0;
            for (r, w) in runs.iter().zip(&want) {
                let got: Vec<usize> = r.iter().flat_map(|&(a, b)| a..b).collect();
                assert_eq!(&got, w);
                pixels += got.len();
            }
            assert!(
                pixels > f.num_leds(),
                "{pixels} pixels in {} cells",
                f.num_leds()
            );
        }
    }

    #[test]
    fn led_curvature_matches_its_definition() {
        let (d, field, op, target, pb, sigma) = joint_setup();
        let problem = Problem::new(&op, &target, &pb);
        let (np, n) = (target.len(), field.num_leds());
        let mut obj = Joint::new(
            &field,
            d.backlight_cd_m2,
            &problem,
            Bounds::of_display(&d),
            Curvature::new(&field, &op),
            None,
        );
        let (_, h_led) = solve_heuristic(&d, &field, &op, &target).unwrap();
        let params = SolverParams::default();
        let led = solve_from(
            &d,
            &field,
            &op,
            &target,
            &params,
            None,
            None,
            None,
            &mut |_| {},
        )
        .unwrap()
        .led;
        let mut ev = Evaluator::new(&problem);
        for u in [h_led.levels, led.levels] {
            let x: Vec<f64> = u.iter().map(|v| sigma * v.ln()).collect();
            obj.eval(&x);
            let diag = super::super::lbfgs::Problem::diagonal(&mut obj)
                .expect("a Gaussian PSF has a curvature")
                .to_vec();
            assert_eq!(diag.len(), n);
            let top = diag.iter().fold(0.0f64, |a, &v| a.max(v));
            let l = field.synthesize(&u);
            let a: Vec<f64> = l.iter().map(|lv| -(lv / d.backlight_cd_m2).ln()).collect();
            let f = |ev: &mut Evaluator, plane: Vec<f64>| ev.eval(&[plane]) * np as f64;
            let f0 = f(&mut ev, a.clone());
            let hstep = 1e-2;
            let mut checked = 0;
            for i in 0..n {
                let mut ui = vec![0.0; n];
                ui[i] = u[i];
                let dir: Vec<f64> = field
                    .synthesize(&ui)
                    .iter()
                    .zip(&l)
                    .map(|(li, lv)| -li / lv / sigma)
                    .collect();
                let moved = |s: f64| -> Vec<f64> {
                    a.iter().zip(&dir).map(|(av, dv)| av + s * dv).collect()
                };
                let want = (f(&mut ev, moved(hstep)) - 2.0 * f0 + f(&mut ev, moved(-hstep)))
                    / (hstep * hstep);
                if diag[i] >= 1e-2 * top {
                    let ratio = diag[i] / want;
                    assert!(
                        (0.4..=2.5).contains(&ratio),
                        "LED {i}: {} vs {want}",
                        diag[i]
                    );
                    checked += 1;
                }
            }
            assert!(checked >= 5, "{checked} of {n} LEDs checked");
        }
    }

    /// The curvature changes L-BFGS's path, not its answer: from the
    /// heuristic's levels, with and without it, asked for a measure of
    /// 1e-6, both reach the same `J` (to 1e-12) and backlight (to 0.1 %).
    /// With the curvature the solve ends at 1.3e-6, where `J` has no
    /// digits left to lower (it equals the plain solve's to 5e-15).
    #[test]
    fn led_curvature_leaves_the_optimum_unchanged() {
        let (d, field, op, target, pb, sigma) = joint_setup();
        let problem = Problem::new(&op, &target, &pb);
        let (_, h_led) = solve_heuristic(&d, &field, &op, &target).unwrap();
        let start: Vec<f64> = h_led.levels.iter().map(|u| sigma * u.ln()).collect();
        let mut results = Vec::new();
        for curvature in [None, Curvature::new(&field, &op)] {
            let with = curvature.is_some();
            let mut obj = Joint::new(
                &field,
                d.backlight_cd_m2,
                &problem,
                Bounds::of_display(&d),
                curvature,
                None,
            );
            let mut x = start.clone();
            let out = lbfgs(&mut obj, &mut x, 1e-6, 20_000, &mut |_| {});
            let (_, g, j) = obj.eval(&x);
            let (_, m) = obj.measures(&x, &g);
            assert!(
                m <= 1e-5,
                "curvature {with}: measure {m} after {}",
                out.iterations
            );
            results.push((j, field.synthesize(&obj.levels(&x))));
        }
        let ((j0, l0), (j1, l1)) = (&results[0], &results[1]);
        assert!((j0 - j1).abs() <= 1e-12 * j0, "{j0} vs {j1}");
        for (a, b) in l0.iter().zip(l1) {
            assert!((a / b).ln().abs() <= 1e-3, "backlight {a} vs {b} cd/m^2");
        }
    }

    /// The gradient of the joint objective against central differences,
    /// without and with a temporal term on the log levels (whose value is
    /// then in `J` too: `W / LEDs sum (v - v')^2` by its definition).
    #[test]
    fn led_gradient_matches_finite_differences() {
        let (d, field, op, target, pb, sigma) = joint_setup();
        let problem = Problem::new(&op, &target, &pb);
        let n = field.num_leds();
        let prev: Vec<f64> = (0..n).map(|i| -0.1 - 0.02 * (i % 7) as f64).collect();
        let x: Vec<f64> = (0..n)
            .map(|i| sigma * (0.05 + 0.9 * ((i * 37 % 11) as f64 / 10.0)).ln())
            .collect();
        let mut j_plain = None;
        for level_prior in [None, Some((0.3, prev.clone()))] {
            let mut obj = Joint::new(
                &field,
                d.backlight_cd_m2,
                &problem,
                Bounds::of_display(&d),
                None,
                level_prior.clone(),
            );
            let (_, g, j) = obj.eval(&x);
            match (&level_prior, j_plain) {
                (None, _) => j_plain = Some(j),
                (Some((w, p)), Some(j0)) => {
                    let t: f64 = x
                        .iter()
                        .zip(p)
                        .map(|(xv, pv)| (xv / sigma - pv).powi(2))
                        .sum::<f64>()
                        * w
                        / n as f64;
                    assert!(t > 0.0 && (j - j0 - t).abs() <= 1e-12 * j, "{j} {j0} {t}");
                }
                _ => unreachable!(),
            }
            for i in [0, n / 3, n - 1] {
                let hstep = 1e-2;
                let mut up = x.clone();
                up[i] += hstep;
                let mut dn = x.clone();
                dn[i] -= hstep;
                let fd = (obj.eval(&up).0 - obj.eval(&dn).0) / (2.0 * hstep);
                assert!(
                    (fd - g[i]).abs() <= 1e-5 * (g[i].abs() + 1e-3),
                    "LED {i}: analytic {} vs finite difference {fd}",
                    g[i]
                );
            }
        }
    }

    #[test]
    fn log_level_projection_is_the_euclidean_projection() {
        let (_, field, _, _) = setup(Some(2.0));
        let set = LogLevels::of(&field);
        let n = field.num_leds();
        assert!(set.budget < n as f64);
        for seed in 0..5u64 {
            let x: Vec<f64> = (0..n)
                .map(|i| (((i as u64 * 7919 + seed * 104729) % 1000) as f64 / 1000.0) * 3.0 - 2.5)
                .collect();
            let mut p = x.clone();
            set.project(&mut p);
            let sum: f64 = p.iter().map(|v| v.exp()).sum();
            assert!(sum <= set.budget * (1.0 + 1e-9), "{sum} > {}", set.budget);
            assert!(p.iter().all(|&v| v >= set.lo - 1e-12 && v <= 1e-12));
            // Variational inequality: (x - p).(z - p) <= 0 for feasible z.
            for k in 0..20 {
                let mut z: Vec<f64> = (0..n)
                    .map(|i| set.lo + (((i * 31 + k * 17) % 97) as f64 / 97.0) * -set.lo)
                    .collect();
                set.project(&mut z);
                let vi: f64 = x
                    .iter()
                    .zip(&p)
                    .zip(&z)
                    .map(|((a, b), c)| (a - b) * (c - b))
                    .sum();
                assert!(vi <= 1e-7, "seed {seed}, z {k}: {vi}");
            }
        }
    }
}
