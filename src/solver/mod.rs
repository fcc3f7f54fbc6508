//! Solvers for the tomographic objective (docs/model.md, "Objective").
//!
//! `J(a) = mean_{v,p} (sum_k a_k(sample_k) - A*)^2` subject to box bounds.
//! [`tomographic::solve`] is the fast path (accelerated projected gradient
//! on the exact separable normal operator, with the front layer eliminated
//! in closed form). The slow references live in the tests.

pub mod coarse;
pub mod front;
pub mod fused;
pub mod heuristic;
mod lbfgs;
pub mod led;
pub mod metric;
pub mod problem;
pub mod strips;
pub mod tiled;
pub mod tomographic;
pub mod views;

pub mod params;
pub use params::{
    relative_gap, FillReport, GapRule, Method, MotionSummary, Precision, SolveInfo, SolverParams,
    StartFrom, StartReport, StopRule,
};
pub use tomographic::solve;

/// Name of the fast method, as written into reports.
pub const METHOD: &str = "FISTA with adaptive restart on the rear layers, front layer eliminated in closed form, exact separable normal operator";

use serde::{Deserialize, Serialize};

/// Which decomposition to compute.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The optimum of the tomographic objective (docs/model.md).
    #[default]
    Tomographic,
    /// The Seetzen-style heuristic ([`heuristic`]).
    Heuristic,
}

/// The box bounds of a layer's absorbance live with the display they come
/// from.
pub use crate::display::Bounds;

/// One iteration's state, passed to the progress callback.
#[derive(Debug, Clone, Copy)]
pub struct IterationState {
    pub iteration: usize,
    pub max_iterations: usize,
    /// Objective at the current point (nepers^2).
    pub objective: f64,
    /// Gradient-mapping norm, the stopping measure (nepers).
    pub optimality: f64,
    /// Duality gap at the current point, an upper bound on
    /// `objective - optimum` (nepers^2), where the method computes one.
    pub gap: Option<f64>,
    /// The gap at which the gap rule is met at this objective
    /// ([`GapRule::threshold`], nepers^2), where the solve has the rule:
    /// progress towards the certificate is `gap` against it.
    pub stop_gap: Option<f64>,
}

/// What a frame of a sequence takes from the previous frame's solution:
/// a warm start, the temporal term and the heuristic's low-pass
/// (docs/model.md, "Sequences").
#[derive(Debug, Clone, PartialEq)]
pub struct Continuation {
    /// The previous frame's rear LCD layers (absorbance, plane 1 first).
    pub rear: Vec<Vec<f64>>,
    /// The previous frame's LED levels, for LED displays.
    pub led_levels: Option<Vec<f64>>,
    /// Start the tomographic solve from them (else from its cold start).
    pub warm_start: bool,
    /// `W` of the temporal term (0: none), per nepers^2 of change.
    pub temporal_weight: f64,
    /// The heuristic's first-order low-pass: a plane (or LED level) becomes
    /// `previous + alpha (raw - previous)`; `alpha` in `(0, 1]`, 1 is none.
    pub low_pass: f64,
    /// The previous frame's target and how to follow the motion from it:
    /// the rear layers and LED levels are carried along the motion to this
    /// frame ([`crate::motion`]) before the warm start, the temporal term
    /// and the low-pass use them. `None`: they are used where they are.
    pub motion: Option<MotionFrom>,
}

/// What a continuing frame follows the motion from ([`Continuation`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MotionFrom {
    /// The previous frame's target absorbance.
    pub previous_target: Vec<f64>,
    pub model: crate::motion::MotionModel,
}

impl Continuation {
    /// The sizes agree with the problem: `rear_layers` planes of `np`
    /// pixels, and `leds` levels where the display has LEDs.
    pub fn check(&self, rear_layers: usize, np: usize, leds: Option<usize>) -> Result<()> {
        let planes_ok = self.rear.len() == rear_layers && self.rear.iter().all(|p| p.len() == np);
        let leds_ok = match (leds, &self.led_levels) {
            (None, None) => true,
            (Some(n), Some(l)) => l.len() == n && l.iter().all(|u| *u > 0.0 && u.is_finite()),
            _ => false,
        };
        if !planes_ok || !leds_ok {
            return Err(Error::param(
                "the previous frame's solution does not match this frame's display and size",
            ));
        }
        if !(self.temporal_weight.is_finite() && self.temporal_weight >= 0.0) {
            return Err(Error::param(format!(
                "temporal weight must be finite and >= 0, got {}",
                self.temporal_weight
            )));
        }
        if !(self.low_pass > 0.0 && self.low_pass <= 1.0) {
            return Err(Error::param(format!(
                "the heuristic's low-pass factor must lie in (0, 1], got {}",
                self.low_pass
            )));
        }
        Ok(())
    }

    /// The temporal term on the rear LCD layers (and, with `backlight`, a
    /// plane after them left out), or `None` when `W` is 0.
    pub fn prior(&self, backlight: bool) -> Option<problem::Prior> {
        (self.temporal_weight > 0.0).then(|| {
            let mut previous: Vec<Option<Vec<f64>>> = self.rear.iter().cloned().map(Some).collect();
            if backlight {
                previous.push(None);
            }
            problem::Prior {
                weight: self.temporal_weight,
                previous,
            }
        })
    }

    /// This continuation with its planes and LED levels carried along the
    /// motion from the previous frame's target to `target` (`width x
    /// height`), and the motion; itself and `None` without [`Self::motion`].
    fn follow(
        &self,
        display: &crate::display::Display,
        target: &[f64],
        width: usize,
        height: usize,
    ) -> Result<(Continuation, Option<(crate::motion::Flow, f64)>)> {
        let Some(m) = &self.motion else {
            return Ok((self.clone(), None));
        };
        if m.previous_target.len() != target.len() {
            return Err(Error::param(
                "the previous frame's target does not match this frame's size",
            ));
        }
        let t = std::time::Instant::now();
        let flow = crate::motion::estimate(&m.previous_target, target, width, height, m.model);
        let rear = self.rear.iter().map(|p| flow.warp(p)).collect();
        let led_levels = match (&display.led, &self.led_levels) {
            (Some(led), Some(levels)) => {
                let sites = led.positions_mm(width, height, display.pitch_mm);
                if sites.len() != levels.len() {
                    return Err(Error::param(
                        "the previous frame's LED levels do not match this frame's display and size",
                    ));
                }
                Some(flow.warp_levels(&sites, display.pitch_mm, levels))
            }
            (_, l) => l.clone(),
        };
        let followed = Continuation {
            rear,
            led_levels,
            motion: None,
            ..self.clone()
        };
        Ok((followed, Some((flow, t.elapsed().as_secs_f64()))))
    }

    /// `previous + alpha (raw - previous)`, in place on `raw`.
    fn low_pass(&self, raw: &mut [f64], previous: &[f64]) {
        let a = self.low_pass;
        raw.iter_mut()
            .zip(previous)
            .for_each(|(r, &p)| *r = p + a * (*r - p));
    }
}

use crate::error::{Error, Result};

/// A luminance decomposition in either mode, for stacked or LED displays.
#[derive(Debug, Clone)]
pub struct LuminanceDecomposition {
    /// Layer absorbances, front first.
    pub layers: Vec<Vec<f64>>,
    /// The LED backlight's levels and field, for LED displays.
    pub led: Option<led::LedSolution>,
    pub info: SolveInfo,
    /// The method, as written into reports.
    pub method: &'static str,
    /// The motion the continuation followed from the previous frame, where
    /// it followed one.
    pub flow: Option<crate::motion::Flow>,
    /// The view mean of the planes behind the front at the solution
    /// ([`NormalOperator::rear_view_mean`] of `planes()[1..]`), where the
    /// solve formed it for the front (the heuristics);
    /// [`LuminanceDecomposition::rear_view_mean`] gives it either way.
    ///
    /// [`NormalOperator::rear_view_mean`]: crate::projector::NormalOperator::rear_view_mean
    pub rear_mean: Option<Vec<f64>>,
}

impl LuminanceDecomposition {
    /// The view mean of the planes behind the front (what the front's
    /// colour compensates): the one the solve formed, else formed now.
    pub fn rear_view_mean(
        &self,
        op: &crate::projector::NormalOperator,
    ) -> std::borrow::Cow<'_, [f64]> {
        match &self.rear_mean {
            Some(m) => std::borrow::Cow::Borrowed(m),
            None => std::borrow::Cow::Owned(op.rear_view_mean(&self.planes()[1..])),
        }
    }

    /// Every plane of the model: the layers, then the backlight plane.
    pub fn planes(&self) -> Vec<&[f64]> {
        let mut p: Vec<&[f64]> = self.layers.iter().map(|l| l.as_slice()).collect();
        if let Some(l) = &self.led {
            p.push(&l.absorbance);
        }
        p
    }

    /// The planes behind the front layer (what the front compensates).
    pub fn rear_planes(&self) -> Vec<Vec<f64>> {
        self.planes()[1..].iter().map(|p| p.to_vec()).collect()
    }
}

/// Decompose target absorbance `target` (`width x height`) on `display` in
/// `mode`. `op` is the normal operator of all the display's planes
/// (`NormalOperator::new(Geometry::new(display, width, height))`).
/// `continuation`: a sequence frame's link to the previous frame's
/// solution (warm start and temporal term, or the heuristic's low-pass).
pub fn decompose_luminance(
    display: &crate::display::Display,
    op: &crate::projector::NormalOperator,
    target: &[f64],
    mode: Mode,
    params: &SolverParams,
    continuation: Option<&Continuation>,
    callback: &mut dyn FnMut(&IterationState),
) -> crate::error::Result<LuminanceDecomposition> {
    let start = std::time::Instant::now();
    let (w, h) = (op.geometry.width, op.geometry.height);
    let bounds = Bounds::of_display(display);
    let leds = match &display.led {
        Some(spec) => Some(crate::backlight::LedField::new(
            spec,
            w,
            h,
            display.pitch_mm,
        )?),
        None => None,
    };
    if let Some(c) = continuation {
        c.check(
            bounds.len() - 1,
            target.len(),
            leds.as_ref().map(|f| f.num_leds()),
        )?;
    }
    let (followed, flow) = match continuation {
        Some(c) => {
            let (c, f) = c.follow(display, target, w, h)?;
            (Some(c), f)
        }
        None => (None, None),
    };
    // The previous frame's solution where it was, beside the one carried
    // along a motion that moved something: the LED solve's other start.
    let unshifted = continuation.filter(|_| flow.as_ref().is_some_and(|(f, _)| !f.is_zero()));
    let continuation = followed.as_ref();
    let motion = flow
        .as_ref()
        .map(|(f, time_s)| MotionSummary::of(f, *time_s));
    let flow = flow.map(|(f, _)| f);
    let mut out = decompose_followed(
        display,
        leds.as_ref(),
        op,
        target,
        mode,
        params,
        continuation,
        unshifted,
        flow.as_ref(),
        callback,
        start,
    )?;
    if let Some(m) = motion {
        out.info
            .start
            .get_or_insert_with(|| StartReport::warm(f64::NAN))
            .motion = Some(m);
    }
    out.flow = flow;
    Ok(out)
}

/// [`decompose_luminance`] once the continuation follows the motion.
#[allow(clippy::too_many_arguments)]
fn decompose_followed(
    display: &crate::display::Display,
    leds: Option<&crate::backlight::LedField>,
    op: &crate::projector::NormalOperator,
    target: &[f64],
    mode: Mode,
    params: &SolverParams,
    continuation: Option<&Continuation>,
    unshifted: Option<&Continuation>,
    flow: Option<&crate::motion::Flow>,
    callback: &mut dyn FnMut(&IterationState),
    start: std::time::Instant,
) -> crate::error::Result<LuminanceDecomposition> {
    let bounds = Bounds::of_display(display);
    match leds {
        None => {
            let (layers, info, method, rear_mean) = match mode {
                Mode::Tomographic => {
                    let prior = continuation.and_then(|c| c.prior(false));
                    let (init, report, coarse) = match continuation.filter(|c| c.warm_start) {
                        Some(c) => {
                            let t = std::time::Instant::now();
                            let (init, mut report, coarse) = choose_start(
                                display,
                                op,
                                target,
                                &bounds,
                                params,
                                prior.as_ref(),
                                c,
                                flow,
                            );
                            report.time_s = t.elapsed().as_secs_f64();
                            (Some(init), Some(report), coarse)
                        }
                        None => (None, None, None),
                    };
                    let (l, mut i) = tomographic::solve_with_prior(
                        op,
                        target,
                        &bounds,
                        params,
                        init,
                        prior.as_ref(),
                        callback,
                    )?;
                    if coarse.is_some() {
                        i.coarse = coarse;
                    }
                    i.start = report;
                    (l, i, METHOD, None)
                }
                Mode::Heuristic => {
                    let mut rear = heuristic::rear_layers(&op.geometry, target, &bounds);
                    if let Some(c) = continuation.filter(|c| c.low_pass < 1.0) {
                        for (layer, prev) in rear.iter_mut().zip(&c.rear) {
                            c.low_pass(layer, prev);
                        }
                    }
                    let (front, mean) = if rear.is_empty() {
                        let front = target.iter().map(|&a| bounds[0].clamp(a)).collect();
                        (front, vec![0.0; target.len()])
                    } else {
                        let mean = op.rear_view_mean(&rear);
                        (front::front_channel(target, &mean, bounds[0]), mean)
                    };
                    let mut layers = vec![front];
                    layers.extend(rear);
                    let info = if params.heuristic_objective_only {
                        let planes: Vec<&[f64]> = layers.iter().map(|l| l.as_slice()).collect();
                        let objective = problem::objective_given_mean(op, target, &planes, &mean);
                        heuristic_objective_info(objective, params, start)
                    } else {
                        heuristic_info(op, target, &bounds, &layers, params, start)
                    };
                    (layers, info, heuristic::METHOD, Some(mean))
                }
            };
            Ok(LuminanceDecomposition {
                layers,
                led: None,
                info,
                method,
                flow: None,
                rear_mean,
            })
        }
        Some(field) => match mode {
            Mode::Tomographic => {
                let (layers, led, info) = led::solve_tomographic(
                    display,
                    field,
                    op,
                    target,
                    params,
                    continuation,
                    unshifted,
                    callback,
                )?;
                Ok(LuminanceDecomposition {
                    layers,
                    led: Some(led),
                    info,
                    method: led::METHOD,
                    flow: None,
                    rear_mean: None,
                })
            }
            Mode::Heuristic => {
                let mut led = led::heuristic_levels(display, field, target)?;
                if let Some(c) = continuation.filter(|c| c.low_pass < 1.0) {
                    let mut levels = led.levels.clone();
                    c.low_pass(&mut levels, c.led_levels.as_deref().unwrap_or(&[]));
                    led = led::LedSolution::of_levels(field, display.backlight_cd_m2, levels);
                }
                let (layers, mean) =
                    led::heuristic_layers_and_mean(display, field, op, target, &led);
                let info = if params.heuristic_objective_only {
                    let mut planes: Vec<&[f64]> = layers.iter().map(|l| l.as_slice()).collect();
                    planes.push(&led.absorbance);
                    let objective = problem::objective_given_mean(op, target, &planes, &mean);
                    heuristic_objective_info(objective, params, start)
                } else {
                    let mut all = layers.clone();
                    all.push(led.absorbance.clone());
                    let mut pb = bounds.clone();
                    pb.push(Bounds {
                        lo: f64::NEG_INFINITY,
                        hi: f64::INFINITY,
                    });
                    heuristic_info(op, target, &pb, &all, params, start)
                };
                Ok(LuminanceDecomposition {
                    layers,
                    led: Some(led),
                    info,
                    method: led::HEURISTIC_METHOD,
                    flow: None,
                    rear_mean: Some(mean),
                })
            }
        },
    }
}

/// Where a warm stacked solve starts: the lowest in the objective (`J +
/// T`) of the continuation's rear layers, the cold start's coarse solve,
/// and, with the motion `flow` the continuation followed, the two blended:
/// the carried layers where the previous frame showed the pixel and its
/// neighbourhood within the views' reach, the coarse solve elsewhere (the
/// content a pan brings in). A start the motion did not carry well so
/// costs no more than a cold one. Returns the start, the account and the
/// coarse solve's, where that was measured.
#[allow(clippy::too_many_arguments)]
fn choose_start(
    display: &crate::display::Display,
    op: &crate::projector::NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    prior: Option<&problem::Prior>,
    c: &Continuation,
    flow: Option<&crate::motion::Flow>,
) -> (Vec<Vec<f64>>, StartReport, Option<coarse::CoarseInfo>) {
    let objective =
        |rear: &[Vec<f64>]| tomographic::start_objective(op, target, bounds, prior, rear).0;
    let (warm_np2, warm_gap) = tomographic::start_objective(op, target, bounds, prior, &c.rear);
    let mut report = StartReport::warm(warm_np2);
    report.warm_gap_np2 = Some(warm_gap);
    // A warm start certified within a few times the stop rule's gap is
    // within that of the optimum, which no cold start can beat by more.
    let certified = warm_gap <= WARM_ENOUGH * params.gap_rule().threshold(warm_np2);
    if certified || !(params.coarse_start && params.method == Method::Fista) {
        return (c.rear.clone(), report, None);
    }
    // The coarse solve from the carried layers: the same certified coarse
    // tolerance as a cold one, in fewer iterations.
    let Some((cold, info)) = coarse::start_from(&op.geometry, target, bounds, params, &c.rear)
    else {
        return (c.rear.clone(), report, None);
    };
    let cold_np2 = objective(&cold);
    report.cold_objective_np2 = Some(cold_np2);
    let blend = flow.filter(|f| !f.is_zero()).map(|f| {
        let g = &op.geometry;
        let reach = (2.0 * g.max_shift_px() + 1.0).ceil() as usize;
        let fresh = f.fresh(reach);
        let rear: Vec<Vec<f64>> = c
            .rear
            .iter()
            .zip(&cold)
            .map(|(w, k)| {
                w.iter()
                    .zip(k)
                    .zip(&fresh)
                    .map(|((&w, &k), &f)| if f { k } else { w })
                    .collect()
            })
            .collect();
        let mut rear = rear;
        // Each part of the fresh pixels on its own window: a pan's two
        // edges are two thin strips, not the frame between them.
        for part in crate::motion::parts(&fresh, g.width, 2 * reach + 2) {
            if let Some(r) = fill_fresh(
                display, g.width, g.height, target, bounds, params, &part, &mut rear,
            ) {
                let f = report.fill.get_or_insert(FillReport {
                    region_fraction: 0.0,
                    iterations: 0,
                    time_s: 0.0,
                });
                f.region_fraction += r.region_fraction;
                f.iterations = f.iterations.max(r.iterations);
                f.time_s += r.time_s;
            }
        }
        let j = objective(&rear);
        (rear, j)
    });
    report.blend_objective_np2 = blend.as_ref().map(|(_, j)| *j);
    let blend_np2 = report.blend_objective_np2.unwrap_or(f64::INFINITY);
    if cold_np2 < warm_np2.min(blend_np2) {
        report.from = StartFrom::Cold;
        (cold, report, Some(info))
    } else if blend_np2 < warm_np2 {
        report.from = StartFrom::Blend;
        (blend.expect("measured").0, report, Some(info))
    } else {
        (c.rear.clone(), report, None)
    }
}

/// Solve the rear layers over the `fresh` pixels of `rear` (`width x
/// height`) with every other pixel held, on the smallest window that holds
/// them and a ring of held pixels around them wide enough for every view
/// of every free pixel: the content a pan brings in, fitted to the layers
/// carried along it before the whole frame's solve. Leaves `rear` alone
/// and returns `None` when nothing is fresh or the window is more than
/// half the frame (where the cold start is the better place to begin).
/// A warm start whose certificate is within this many times the stop
/// rule's gap is taken without measuring the cold start: it is proven
/// within that many times the stop's tolerance of the optimum, so a cold
/// start could be at most that much nearer, and measuring one (a coarse
/// solve) costs more than such a frame's whole solve (on `dual-lcd` at
/// 1920x1080, 0.95 s against 2 iterations).
const WARM_ENOUGH: f64 = 10.0;

/// The most iterations of the fresh pixels' solve ([`fill_fresh`]): it
/// fits them roughly to what the motion carried, and the frame's solve
/// does the rest. On pans of the bundled sample (640x384, `paper-hdr-3`)
/// 30 iterations took the warm frames from 19-37 % of the cold iterations
/// to 18-33 %, counting the fill's at its windows' share of the frame; a
/// solve of the fresh pixels to the frame's own gap rule took 70-90
/// iterations there and saved less than it cost.
const FILL_ITERATIONS: usize = 30;

#[allow(clippy::too_many_arguments)]
fn fill_fresh(
    display: &crate::display::Display,
    width: usize,
    height: usize,
    target: &[f64],
    bounds: &[Bounds],
    params: &SolverParams,
    fresh: &[bool],
    rear: &mut [Vec<f64>],
) -> Option<FillReport> {
    let t = std::time::Instant::now();
    let (mut x0, mut x1, mut y0, mut y1) = (width, 0, height, 0);
    for (p, _) in fresh.iter().enumerate().filter(|(_, &f)| f) {
        let (x, y) = (p % width, p / width);
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x + 1), y0.min(y), y1.max(y + 1));
    }
    if x1 <= x0 {
        return None;
    }
    let g = crate::model::Geometry::new(display, width, height);
    let ring = 2 * g.max_shift_px().ceil() as usize + 2;
    let region = [
        x0.saturating_sub(ring),
        (x1 + ring).min(width),
        y0.saturating_sub(ring),
        (y1 + ring).min(height),
    ];
    let [rx0, rx1, ry0, ry1] = region;
    let (tw, th) = (rx1 - rx0, ry1 - ry0);
    if 2 * tw * th > width * height || tw.min(th) < 2 {
        return None;
    }
    let sub = tiled::crop(target, width, region);
    let init: Vec<Vec<f64>> = rear.iter().map(|r| tiled::crop(r, width, region)).collect();
    let held_px: Vec<bool> = (0..tw * th)
        .map(|p| !fresh[(ry0 + p / tw) * width + rx0 + p % tw])
        .collect();
    let held = vec![held_px; rear.len()];
    let op = crate::projector::NormalOperator::new(crate::model::Geometry::new(display, tw, th));
    let fill_params = SolverParams {
        method: Method::Fista,
        require_convergence: false,
        max_iterations: params.max_iterations.min(FILL_ITERATIONS),
        ..*params
    };
    let (layers, info) = tomographic::solve_with_fixed(
        &op,
        &sub,
        bounds,
        &fill_params,
        Some(init),
        Some(&held),
        &mut |_| {},
    )
    .ok()?;
    for (r, solved) in rear.iter_mut().zip(&layers[1..]) {
        for (p, &v) in solved.iter().enumerate() {
            let q = (ry0 + p / tw) * width + rx0 + p % tw;
            if fresh[q] {
                r[q] = v;
            }
        }
    }
    Some(FillReport {
        region_fraction: (tw * th) as f64 / (width * height) as f64,
        iterations: info.iterations,
        time_s: t.elapsed().as_secs_f64(),
    })
}

/// A heuristic's report: its objective and optimality measure (how far it
/// is from the optimum), never "converged".
fn heuristic_info(
    op: &crate::projector::NormalOperator,
    target: &[f64],
    bounds: &[Bounds],
    planes: &[Vec<f64>],
    params: &SolverParams,
    start: std::time::Instant,
) -> SolveInfo {
    let (objective, optimality, gap) = problem::evaluate(op, target, bounds, planes);
    SolveInfo {
        converged: false,
        stop_rule: None,
        time_s: start.elapsed().as_secs_f64(),
        ..SolveInfo::measured(params, 0, objective, optimality, gap)
    }
}

/// The heuristic's account when only its `J` was measured
/// ([`SolverParams::heuristic_objective_only`]): no optimality (`NaN`) and
/// no gap.
fn heuristic_objective_info(
    objective: f64,
    params: &SolverParams,
    start: std::time::Instant,
) -> SolveInfo {
    SolveInfo {
        converged: false,
        stop_rule: None,
        time_s: start.elapsed().as_secs_f64(),
        ..SolveInfo::measured(params, 0, objective, f64::NAN, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gap term is the largest first-order decrease over the box, and
    /// the gap rule is relative above the floor, absolute below it.
    #[test]
    fn gap_terms_and_rule() {
        let b = Bounds { lo: -1.0, hi: 2.0 };
        // Uphill gradient: the best move is down to lo.
        assert_eq!(b.gap_term(0.5, 3.0), 1.5 * 3.0);
        assert_eq!(b.gap_term(0.5, -2.0), 1.5 * 2.0);
        assert_eq!(b.gap_term(-1.0, 3.0), 0.0);
        assert_eq!(b.gap_term(2.0, -3.0), 0.0);
        assert_eq!(b.gap_term(0.3, 0.0), 0.0);
        let open = Bounds {
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
        };
        assert_eq!(open.gap_term(0.0, 1.0), f64::INFINITY);
    }

    fn stacked(
        w: usize,
        h: usize,
    ) -> (
        crate::display::Display,
        crate::projector::NormalOperator,
        Vec<f64>,
    ) {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let op = crate::projector::NormalOperator::new(crate::model::Geometry::new(&d, w, h));
        let target: Vec<f64> = (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f64, (p / w) as f64);
                1.8 + 1.5 * (0.31 * x).sin() * (0.23 * y).cos()
            })
            .collect();
        (d, op, target)
    }

    /// `J` from the rear layers' view mean is the evaluator's `J` (the
    /// reference, which sums `a^T H a` over every pair of planes), on the
    /// heuristic's layers and on layers off its structure; and the stream's
    /// objective-only heuristic reports that `J` and no gap.
    #[test]
    fn objective_from_the_rear_mean_is_the_evaluators() {
        let (w, h) = (48, 32);
        let (d, op, target) = stacked(w, h);
        let bounds = Bounds::of_display(&d);
        let heuristic = heuristic::solve(&d, &target, w, h, &bounds);
        let rough: Vec<Vec<f64>> = (0..3)
            .map(|k| {
                (0..w * h)
                    .map(|p| 0.2 + 0.8 * (((p * (5 + 3 * k)) % 17) as f64 / 16.0))
                    .collect()
            })
            .collect();
        for layers in [&heuristic, &rough] {
            let want = problem::evaluate(&op, &target, &bounds, layers).0;
            let planes: Vec<&[f64]> = layers.iter().map(|l| l.as_slice()).collect();
            let got = problem::objective_given_mean(
                &op,
                &target,
                &planes,
                &op.rear_view_mean(&layers[1..]),
            );
            assert!((got - want).abs() <= 1e-12 * want, "{got} against {want}");
        }
        let params = SolverParams {
            heuristic_objective_only: true,
            ..Default::default()
        };
        let run = |d: &crate::display::Display,
                   op: &crate::projector::NormalOperator,
                   params: &SolverParams| {
            let s = decompose_luminance(d, op, &target, Mode::Heuristic, params, None, &mut |_| {})
                .unwrap();
            // The rear mean the solve kept is the one its planes give.
            assert_eq!(
                s.rear_mean.as_deref(),
                Some(op.rear_view_mean(&s.planes()[1..]).as_slice())
            );
            s
        };
        let (fast, full) = (run(&d, &op, &params), run(&d, &op, &Default::default()));
        assert_eq!(fast.layers, full.layers);
        assert_eq!(fast.layers, heuristic);
        assert!((fast.info.objective - full.info.objective).abs() <= 1e-12 * full.info.objective);
        assert!(fast.info.gap.is_none() && full.info.gap.is_some());
        // An LED display: the backlight is a plane behind the front too.
        let d = crate::display::DisplayFile::preset("led-lcd")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let op = crate::projector::NormalOperator::new(crate::model::Geometry::new(&d, w, h));
        let (fast, full) = (run(&d, &op, &params), run(&d, &op, &Default::default()));
        assert_eq!(fast.layers, full.layers);
        assert!(
            (fast.info.objective - full.info.objective).abs() <= 1e-12 * full.info.objective,
            "{} against {}",
            fast.info.objective,
            full.info.objective
        );
    }

    /// With a temporal term, FISTA and L-BFGS (two methods, each stopped
    /// by its own certificate) reach the same objective `J + T`; the
    /// optimum lies between the plain optimum and the previous frame (its
    /// `J` is higher, its `T` lower than at the plain optimum); and a very
    /// large `W` holds the rear layers at the previous frame's.
    #[test]
    fn temporal_term_optimum() {
        let (d, op, target) = stacked(30, 20);
        let bounds = Bounds::of_display(&d);
        let np = target.len();
        let params = SolverParams {
            gap_tolerance: 1e-6,
            coarse_start: false,
            ..Default::default()
        };
        let (plain, plain_info) = solve(&op, &target, &bounds, &params, None, &mut |_| {}).unwrap();
        let previous: Vec<Vec<f64>> = (1..3)
            .map(|k| {
                (0..np)
                    .map(|p| bounds[k].clamp(0.4 + 0.2 * ((p % 7) as f64)))
                    .collect()
            })
            .collect();
        let value = |w: f64, layers: &[Vec<f64>]| {
            let planes: Vec<&[f64]> = layers[1..].iter().map(|v| v.as_slice()).collect();
            problem::Prior {
                weight: w,
                previous: previous.iter().cloned().map(Some).collect(),
            }
            .value(&planes)
        };
        for w in [0.05, 1.0] {
            let prior = problem::Prior {
                weight: w,
                previous: previous.iter().cloned().map(Some).collect(),
            };
            let mut objectives = Vec::new();
            for method in [Method::Fista, Method::Lbfgs] {
                let p = SolverParams { method, ..params };
                let (layers, info) = tomographic::solve_with_prior(
                    &op,
                    &target,
                    &bounds,
                    &p,
                    None,
                    Some(&prior),
                    &mut |_| {},
                )
                .unwrap();
                assert!(info.converged, "{method:?} W {w}: {info:?}");
                let t = info.temporal_term.unwrap();
                assert!((t - value(w, &layers)).abs() <= 1e-12 * t.max(1e-300));
                let (j, _, _) = problem::evaluate(&op, &target, &bounds, &layers);
                assert!((j + t - info.objective).abs() <= 1e-9 * info.objective);
                assert!(
                    j >= plain_info.objective * (1.0 - 1e-6),
                    "J {j} below the plain optimum"
                );
                assert!(t <= value(w, &plain) * (1.0 + 1e-6));
                objectives.push(info.objective);
            }
            let rel = (objectives[0] - objectives[1]).abs() / objectives[0];
            assert!(
                rel <= 2e-6,
                "FISTA {} vs L-BFGS {}",
                objectives[0],
                objectives[1]
            );
        }
        let prior = problem::Prior {
            weight: 1e6,
            previous: previous.iter().cloned().map(Some).collect(),
        };
        let (layers, _) = tomographic::solve_with_prior(
            &op,
            &target,
            &bounds,
            &params,
            None,
            Some(&prior),
            &mut |_| {},
        )
        .unwrap();
        for (a, b) in layers[1..].iter().zip(&previous) {
            let worst = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-4, "held at the previous frame: {worst}");
        }
    }

    /// The heuristic's low-pass moves each rear layer a fraction `alpha`
    /// of the way from the previous frame's to its own, and the front
    /// compensates the result; the warm start changes where the optimum's
    /// solve begins, not where it ends.
    #[test]
    fn continuation_low_pass_and_warm_start() {
        let (d, op, target) = stacked(24, 16);
        let bounds = Bounds::of_display(&d);
        let np = target.len();
        let params = SolverParams {
            coarse_start: false,
            ..Default::default()
        };
        let raw = decompose_luminance(
            &d,
            &op,
            &target,
            Mode::Heuristic,
            &params,
            None,
            &mut |_| {},
        )
        .unwrap();
        let previous: Vec<Vec<f64>> = (1..3).map(|k| vec![bounds[k].clamp(0.5); np]).collect();
        let c = Continuation {
            rear: previous.clone(),
            led_levels: None,
            warm_start: true,
            temporal_weight: 0.0,
            low_pass: 0.25,
            motion: None,
        };
        let lp = decompose_luminance(
            &d,
            &op,
            &target,
            Mode::Heuristic,
            &params,
            Some(&c),
            &mut |_| {},
        )
        .unwrap();
        for (k, prev) in previous.iter().enumerate() {
            for (p, &pv) in prev.iter().enumerate() {
                let want = pv + 0.25 * (raw.layers[k + 1][p] - pv);
                assert_eq!(lp.layers[k + 1][p], want);
            }
        }
        let front = front::front_channel(&target, &op.rear_view_mean(&lp.layers[1..]), bounds[0]);
        assert_eq!(lp.layers[0], front);
        let cold = decompose_luminance(
            &d,
            &op,
            &target,
            Mode::Tomographic,
            &params,
            None,
            &mut |_| {},
        )
        .unwrap();
        let warm_from_optimum = Continuation {
            rear: cold.layers[1..].to_vec(),
            ..c.clone()
        };
        let warm = decompose_luminance(
            &d,
            &op,
            &target,
            Mode::Tomographic,
            &params,
            Some(&warm_from_optimum),
            &mut |_| {},
        )
        .unwrap();
        assert!(warm.info.converged && cold.info.converged);
        assert!(
            warm.info.iterations < cold.info.iterations / 4,
            "{} vs {}",
            warm.info.iterations,
            cold.info.iterations
        );
        assert!((warm.info.objective - cold.info.objective).abs() <= 1e-3 * cold.info.objective);
        let bad = Continuation {
            rear: vec![vec![0.0; np - 1]; 2],
            ..c
        };
        let e = decompose_luminance(
            &d,
            &op,
            &target,
            Mode::Tomographic,
            &params,
            Some(&bad),
            &mut |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("previous frame"), "{e}");
    }
}
