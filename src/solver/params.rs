//! The solver's shared vocabulary: its parameters ([`SolverParams`], the
//! [`Method`] and [`Precision`] choices), its stopping rules ([`GapRule`],
//! [`StopRule`]) and what it reports ([`SolveInfo`]). Every solver module
//! and every job reads these; this module depends on nothing in the crate
//! but the error type.

use crate::error::{Error, Result};
use crate::solver::metric::StepMetric;
use serde::{Deserialize, Serialize};

/// Solver parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolverParams {
    /// The gradient rule: stop when the projected-gradient infinity norm
    /// (per-pixel gradient, nepers) falls below this. `None` (the
    /// default): [`DEFAULT_TOLERANCE`] where the rule applies, which is for
    /// LED backlights (their only rule) and for stacked displays only when
    /// the gap rule is off ([`SolverParams::stacked_gradient_rule`]).
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// The gap rule, for stacked displays: stop as soon as the duality gap
    /// proves `J` within this fraction of the optimum
    /// ([`gap_certifies`]: `gap <= gap_tolerance (J - gap)`, so
    /// `(J - J*) / J* <= gap_tolerance`). 0 turns the rule off. Default
    /// 1e-3, 0.1 %; the true excess is far smaller (`docs/performance.md`,
    /// the certificate table).
    #[serde(default = "default_gap_tolerance")]
    pub gap_tolerance: f64,
    /// The gap rule's absolute floor (nepers): it is also met once the
    /// gap proves every view within this RMS log error of the optimum's
    /// views (`sqrt(gap) <= rms_tolerance_np`, [`GapRule`]), whatever the
    /// relative excess. It stops solves on displays that reproduce the
    /// target almost exactly, where a relative proof asks for a gap far
    /// below anything visible. Default [`DEFAULT_RMS_TOLERANCE_NP`]; 0
    /// turns the floor off. Part of the gap rule: off with it.
    #[serde(default = "default_rms_tolerance_np")]
    pub rms_tolerance_np: f64,
    /// Iteration limit. Default 20000.
    pub max_iterations: usize,
    /// Fail with [`Error::NotConverged`] instead of returning the last
    /// iterate when the limit is reached. Default false (the report then
    /// carries the measured optimality).
    pub require_convergence: bool,
    /// The first-order method for stacked displays.
    #[serde(default)]
    pub method: Method,
    /// FISTA's step as a multiple of the metric's (which alone
    /// gives FISTA's `O(1/k^2)` bound). Default [`DEFAULT_STEP_GAIN`]:
    /// below 4/3, where the momentum recurrence
    /// `x+ = (1 - s l) (x + beta (x - x-))` is stable for every
    /// curvature `l <= 1` of the metric and every `beta` in `[0, 1]`
    /// (`1 - s l > -1 / (1 + 2 beta)`). Outside that proof the stop is
    /// still the duality gap, and a stall (no lower `J` in
    /// [`STALL_ITERATIONS`]) drops the gain to 1. `(0, 2)`.
    #[serde(default = "default_step_gain")]
    pub step_gain: f64,
    /// Start FISTA from a coarse solve ([`super::coarse`]): the same
    /// display at twice the pixel pitch, solved to ten times the gap
    /// tolerance, its rear layers interpolated onto the full grid. Only
    /// for frames of at least [`super::coarse::MIN_SIDE`] pixels a side
    /// and no starting layers given. Default true; the stop is unchanged.
    #[serde(default = "default_coarse_start")]
    pub coarse_start: bool,
    /// FISTA's metric ([`super::metric`]). Default
    /// [`StepMetric::Blocks`]: the pixels' 2x2 rear blocks for three
    /// layers, the front-aware diagonal for two close layers, the row sums
    /// otherwise.
    #[serde(default)]
    pub metric: StepMetric,
    /// The precision of FISTA's sweeps ([`Precision`]). Default
    /// [`Precision::Mixed`]; the stop is proven in `f64` either way.
    #[serde(default)]
    pub precision: Precision,
    /// A wall-time limit on the solve (seconds), checked between FISTA's
    /// iterations (L-BFGS and the LED solves do not read it): the solve stops at the first iteration past it and
    /// reports the certificate it reached (`converged` only if a stop rule
    /// was met). `None` (the default): no limit. The result then depends
    /// on the machine's speed; the stream job's `--frame-budget`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f64>,
    /// The heuristic's frames measure `J` alone, without the certificate
    /// (its gradient, optimality and duality gap): the stream job, whose
    /// records give the heuristic's `J` and no gap. Default false.
    #[serde(skip)]
    pub heuristic_objective_only: bool,
}

/// The arithmetic of FISTA's normal-operator products
/// ([`super::fused::FusedStep::step`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// `f32` products (twice the lanes per vector register) until their
    /// gap estimate meets the stop rule, then `f64` sweeps until the
    /// `f64` gap proves it. The iterates, steps and sums are `f64`
    /// throughout.
    #[default]
    Mixed,
    /// `f64` products in every sweep.
    Double,
}

fn default_coarse_start() -> bool {
    true
}

/// The default [`SolverParams::step_gain`]: it takes 13-16 % fewer
/// iterations than the metric's own step on 2 to 5 layers, where 1.6
/// stalls a 2-layer solve above the optimum (`docs/solver.md`).
pub const DEFAULT_STEP_GAIN: f64 = 1.3;

/// Iterations without a lower `J` after which FISTA drops its step gain
/// to 1 ([`SolverParams::step_gain`]).
pub const STALL_ITERATIONS: usize = 50;

fn default_step_gain() -> f64 {
    DEFAULT_STEP_GAIN
}

/// The method [`solve`] uses on the rear layers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// FISTA with adaptive restart, in the diagonal or block-diagonal
    /// metric that [`SolverParams::metric`] names (by default each pixel's
    /// 2x2 rear block for three layers, the rear row sums otherwise).
    #[default]
    Fista,
    /// Projected L-BFGS (memory 10) with an Armijo line search.
    Lbfgs,
}

fn default_gap_tolerance() -> f64 {
    1e-3
}

/// The default [`SolverParams::rms_tolerance_np`]: 1e-3 nepers, a 0.1 %
/// luminance error in the RMS over every view and pixel, a tenth of the
/// 1 % Weber fraction that a viewer can just see at photopic levels
/// (docs/solver.md, "Stopping rules").
pub const DEFAULT_RMS_TOLERANCE_NP: f64 = 1e-3;

fn default_rms_tolerance_np() -> f64 {
    DEFAULT_RMS_TOLERANCE_NP
}

/// The gradient rule's tolerance where none is given (nepers).
pub const DEFAULT_TOLERANCE: f64 = 1e-5;

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            tolerance: None,
            gap_tolerance: default_gap_tolerance(),
            rms_tolerance_np: DEFAULT_RMS_TOLERANCE_NP,
            max_iterations: 20000,
            require_convergence: false,
            method: Method::default(),
            step_gain: DEFAULT_STEP_GAIN,
            coarse_start: true,
            metric: StepMetric::default(),
            precision: Precision::default(),
            time_limit_s: None,
            heuristic_objective_only: false,
        }
    }
}

impl SolverParams {
    /// The gradient rule's tolerance, given or default.
    pub fn gradient_tolerance(&self) -> f64 {
        self.tolerance.unwrap_or(DEFAULT_TOLERANCE)
    }

    /// The gradient rule of a stacked display: when a tolerance is given,
    /// or when the gap rule is off; else `None` (the gap rule alone).
    pub fn stacked_gradient_rule(&self) -> Option<f64> {
        (self.tolerance.is_some() || self.gap_tolerance == 0.0).then(|| self.gradient_tolerance())
    }

    /// The gap rule these parameters set.
    pub fn gap_rule(&self) -> GapRule {
        GapRule {
            relative: self.gap_tolerance,
            rms_np: self.rms_tolerance_np,
        }
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        if let Some(t) = self.tolerance {
            if !(t.is_finite() && t > 0.0) {
                return Err(Error::param(format!(
                    "solver tolerance must be > 0, got {t}"
                )));
            }
        }
        if !(self.gap_tolerance.is_finite() && self.gap_tolerance >= 0.0) {
            return Err(Error::param(format!(
                "solver gap tolerance must be >= 0 (0: off), got {}",
                self.gap_tolerance
            )));
        }
        if !(self.rms_tolerance_np.is_finite() && self.rms_tolerance_np >= 0.0) {
            return Err(Error::param(format!(
                "solver RMS tolerance must be >= 0 nepers (0: off), got {}",
                self.rms_tolerance_np
            )));
        }
        if let Some(t) = self.time_limit_s {
            if !(t.is_finite() && t > 0.0) {
                return Err(Error::param(format!(
                    "solver time limit must be > 0 s, got {t}"
                )));
            }
        }
        if self.max_iterations == 0 {
            return Err(Error::param("solver iterations must be >= 1, got 0"));
        }
        if !(self.step_gain > 0.0 && self.step_gain < 2.0) {
            return Err(Error::param(format!(
                "solver step gain must lie in (0, 2), got {}",
                self.step_gain
            )));
        }
        Ok(())
    }
}

/// What the solver reports on success.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveInfo {
    pub iterations: usize,
    /// `J` at the returned layers (nepers^2), from the normal equations.
    pub objective: f64,
    /// Infinity norm of the projected per-pixel gradient (nepers) at the
    /// returned layers: zero exactly at the optimum.
    pub optimality: f64,
    /// Whether a stopping rule was met: the gap rule, or the gradient rule
    /// `optimality <= tolerance`.
    pub converged: bool,
    /// The gradient rule's tolerance, where it applied.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Duality gap at the returned layers over every layer
    /// ([`super::Bounds::gap_term`]): a certificate `J - J* <= gap`
    /// (nepers^2). `None` for LED backlights, whose levels' problem is not
    /// a box-constrained convex one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap: Option<f64>,
    /// `gap / (J - gap)`, a certified bound on `(J - J*) / J*`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_gap: Option<f64>,
    #[serde(default)]
    pub gap_tolerance: f64,
    /// The gap rule's absolute floor that applied (nepers; 0: none).
    #[serde(default)]
    pub rms_tolerance_np: f64,
    /// `sqrt(gap)`: a certified bound on the RMS over every view and pixel
    /// of the log difference between the views shown and the optimum's
    /// (nepers), and so on `sqrt(J) - sqrt(J*)` ([`GapRule`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_excess_np: Option<f64>,
    /// The rule that stopped the solve; `None` when none was met (the
    /// iteration limit, or a heuristic, which has no stopping rule).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_rule: Option<StopRule>,
    pub restarts: usize,
    pub time_s: f64,
    /// LED backlights: the LED levels' stationarity measure
    /// ([`super::led`]); `converged` then needs it below `tolerance` too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_optimality: Option<f64>,
    /// Tiled solves ([`super::tiled`]): the plan and the tiles' outcome;
    /// `iterations` is then the slowest tile's, `converged` whether every
    /// tile converged, and `objective` and `optimality` are measured on
    /// the assembled layers over the whole image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tiles: Option<super::tiled::TiledInfo>,
    /// The coarse solve FISTA started from, where it did
    /// ([`SolverParams::coarse_start`]); `iterations` and `time_s` above
    /// count the full-size solve and the coarse one together in time only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarse: Option<super::coarse::CoarseInfo>,
    /// A sequence's temporal term ([`super::problem::Prior`]), where the
    /// solve had one: its value at the returned layers (nepers^2), which
    /// `objective` includes, as does the certificate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_term: Option<f64>,
    /// FISTA solves: how many of `iterations` swept with `f32` products
    /// ([`Precision::Mixed`]); the rest, and the final certificate, were
    /// `f64`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub single_precision_iterations: Option<usize>,
    /// A sequence frame's start: the motion it followed from the previous
    /// frame and, for warm starts, the objective there against the cold
    /// start's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartReport>,
}

/// Which start a continuing frame's solve took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartFrom {
    /// The previous frame's solution, carried along the motion.
    Warm,
    /// The cold start (the coarse solve; the heuristic on LED displays),
    /// lower in the objective.
    Cold,
    /// The warm start where the motion carried the previous frame's
    /// planes, the cold start where it did not.
    Blend,
    /// The previous frame's solution where it was, not carried along the
    /// motion, lower in the objective (LED displays).
    Unshifted,
}

/// How a continuing frame started ([`SolveInfo::start`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartReport {
    pub from: StartFrom,
    /// `J + T` at the warm start (nepers^2; absent where the solve was not
    /// warm-started).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_objective_np2: Option<f64>,
    /// The duality gap at the warm start (nepers^2), where it was
    /// measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_gap_np2: Option<f64>,
    /// `J + T` at the cold start, where it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_objective_np2: Option<f64>,
    /// `J + T` at the blend of the two, where it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blend_objective_np2: Option<f64>,
    /// `J + T` at the previous frame's solution not carried along the
    /// motion, where it was measured (LED displays).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unshifted_objective_np2: Option<f64>,
    /// The solve of the pixels the motion brought in, with the carried
    /// ones held, that the blend started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill: Option<FillReport>,
    /// Choosing the start: the cold start's coarse solve, the objectives
    /// and the fill, seconds (the motion's own time is its own).
    #[serde(default)]
    pub time_s: f64,
    /// The motion the warm start, the temporal term and the low-pass
    /// followed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionSummary>,
}

impl StartReport {
    /// A warm start at objective `warm_np2` (NaN: not measured).
    pub fn warm(warm_np2: f64) -> Self {
        Self {
            from: StartFrom::Warm,
            warm_objective_np2: warm_np2.is_finite().then_some(warm_np2),
            warm_gap_np2: None,
            cold_objective_np2: None,
            blend_objective_np2: None,
            unshifted_objective_np2: None,
            fill: None,
            time_s: 0.0,
            motion: None,
        }
    }
}

/// The solve of a blended start's fresh pixels ([`StartReport::fill`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FillReport {
    /// Its windows' share of the frame's pixels: an iteration there costs
    /// about this fraction of one over the frame.
    pub region_fraction: f64,
    /// The most iterations a window took.
    pub iterations: usize,
    pub time_s: f64,
}

/// The motion between two frames, in brief ([`crate::motion::Flow`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionSummary {
    /// The global translation, px (x right, y down).
    pub global_px: [f64; 2],
    /// The fraction of blocks with a vector of their own.
    pub local_fraction: f64,
    /// The largest vector, px.
    pub max_px: f64,
    /// The estimate and the warps, seconds.
    pub time_s: f64,
}

impl MotionSummary {
    pub fn of(flow: &crate::motion::Flow, time_s: f64) -> Self {
        Self {
            global_px: flow.global_px,
            local_fraction: flow.local_fraction(),
            max_px: flow
                .blocks
                .iter()
                .map(|u| u[0].hypot(u[1]))
                .fold(0.0, f64::max),
            time_s,
        }
    }
}

impl SolveInfo {
    /// The report of a solve with `params` that stopped after
    /// `iterations` at `objective` with gradient measure `optimality` and
    /// certificate `gap` (nepers^2, where the method has one): which rule
    /// the point meets, the relative and RMS forms of the gap, and the
    /// parameters' tolerances. The optional parts (tiles, coarse start,
    /// temporal term, LED and precision figures) are `None`, and
    /// `restarts` and `time_s` zero, for the caller to fill.
    pub fn measured(
        params: &SolverParams,
        iterations: usize,
        objective: f64,
        optimality: f64,
        gap: Option<f64>,
    ) -> Self {
        let gradient = params.stacked_gradient_rule();
        let stop_rule = gap
            .and_then(|g| params.gap_rule().met(objective, g))
            .or_else(|| {
                gradient
                    .filter(|&t| optimality <= t)
                    .map(|_| StopRule::Gradient)
            });
        SolveInfo {
            iterations,
            objective,
            optimality,
            converged: stop_rule.is_some(),
            tolerance: gradient,
            gap,
            relative_gap: gap.map(|g| relative_gap(objective, g)),
            gap_tolerance: params.gap_tolerance,
            rms_tolerance_np: if params.gap_tolerance > 0.0 {
                params.rms_tolerance_np
            } else {
                0.0
            },
            rms_excess_np: gap.map(|g| g.max(0.0).sqrt()),
            stop_rule,
            restarts: 0,
            time_s: 0.0,
            led_optimality: None,
            tiles: None,
            coarse: None,
            temporal_term: None,
            single_precision_iterations: None,
            start: None,
        }
    }
}

/// The smallest optimum the relative gap rule scales with (nepers^2, an
/// RMS error of 1e-5 nepers, far below anything visible): below it the
/// rule is absolute, so that targets the display reproduces exactly
/// (`J* = 0`, where `J - gap` may never turn positive) stop too.
pub const GAP_FLOOR: f64 = 1e-10;

/// The gap rule of stacked displays (docs/solver.md, "Stopping rules").
/// Met when either of its thresholds is:
/// - relative: `gap <= relative * max(J - gap, GAP_FLOOR)`, which proves
///   `(J - J*) / J* <= relative` when `J* >= GAP_FLOOR`;
/// - RMS: `gap <= rms_np^2`. For the least-squares objective over a box,
///   `J(x) - J* >= |P (x - x*)|^2 / N` at every feasible `x` (the
///   optimum's first-order condition), where `P x` are the views' log
///   luminances over all `N` rays; so `sqrt(gap)` bounds the RMS log
///   difference between the views shown and the optimum's, and with it
///   `sqrt(J) - sqrt(J*)`.
///
/// The whole rule is off when `relative` is 0 (the gradient rule then
/// stops), and the RMS floor alone is off when `rms_np` is 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapRule {
    pub relative: f64,
    pub rms_np: f64,
}

impl GapRule {
    /// Which threshold `gap` meets at objective `objective`, the relative
    /// one first; `None` when neither is.
    pub fn met(&self, objective: f64, gap: f64) -> Option<StopRule> {
        if self.relative <= 0.0 {
            None
        } else if gap <= self.relative * (objective - gap).max(GAP_FLOOR) {
            Some(StopRule::RelativeGap)
        } else if gap <= self.rms_np * self.rms_np {
            Some(StopRule::RmsExcess)
        } else {
            None
        }
    }

    /// Whether `gap` meets the rule at `objective`.
    pub fn certifies(&self, objective: f64, gap: f64) -> bool {
        self.met(objective, gap).is_some()
    }

    /// The largest gap that meets the rule at objective `objective`
    /// (nepers^2; 0 when the rule is off): the relative threshold solved
    /// for the gap, or the RMS floor's, whichever is larger. What a
    /// progress report measures the gap against.
    pub fn threshold(&self, objective: f64) -> f64 {
        if self.relative <= 0.0 {
            return 0.0;
        }
        let r = self.relative;
        let relative = (r * objective / (1.0 + r)).max(r * GAP_FLOOR);
        relative.max(self.rms_np * self.rms_np)
    }

    /// The same rule with its gap thresholds scaled by `factor` (the
    /// relative tolerance by `factor`, the RMS floor by its square root).
    pub fn loosened(&self, factor: f64) -> GapRule {
        GapRule {
            relative: self.relative * factor,
            rms_np: self.rms_np * factor.sqrt(),
        }
    }
}

/// Which stopping rule a solve met.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopRule {
    /// The gap proved `J` within the relative tolerance of the optimum.
    RelativeGap,
    /// The gap proved the views within the RMS tolerance of the optimum's.
    RmsExcess,
    /// The projected gradient fell below the gradient tolerance.
    Gradient,
}

impl StopRule {
    /// The rule's name, as `report.json` gives it.
    pub fn name(self) -> &'static str {
        match self {
            StopRule::RelativeGap => "relative-gap",
            StopRule::RmsExcess => "rms-excess",
            StopRule::Gradient => "gradient",
        }
    }
}

/// `gap / (J - gap)`: with `J* >= J - gap`, a certified bound on the
/// relative excess `(J - J*) / J*` (infinite when `J - gap <= 0` and
/// `gap > 0`, zero when the gap is).
pub fn relative_gap(objective: f64, gap: f64) -> f64 {
    if gap <= 0.0 {
        0.0
    } else if objective - gap <= 0.0 {
        f64::INFINITY
    } else {
        gap / (objective - gap)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The relative rule alone: `gap <= tol * max(J - gap, GAP_FLOOR)`.
    fn gap_certifies(objective: f64, gap: f64, tol: f64) -> bool {
        GapRule {
            relative: tol,
            rms_np: 0.0,
        }
        .certifies(objective, gap)
    }

    #[test]
    fn the_gap_rule_is_relative_with_an_absolute_floor() {
        assert!(gap_certifies(1.0, 9.9e-4, 1e-3));
        assert!(
            !gap_certifies(1.0, 1e-3, 1e-3),
            "gap / (J - gap) = 1.001e-3"
        );
        assert!(!gap_certifies(1.0, 2e-3, 1e-3));
        assert!(!gap_certifies(1.0, 0.0, 0.0), "0 turns the rule off");
        // Below the floor the rule is absolute: J* = 0 stops.
        assert!(gap_certifies(1e-14, 1e-14, 1e-3));
        assert!(!gap_certifies(1e-9, 1e-9, 1e-3));
        assert_eq!(relative_gap(1.0, 0.5), 1.0);
        assert_eq!(relative_gap(1.0, 1.0), f64::INFINITY);
    }

    /// The RMS floor: met at `gap <= rms^2` whatever `J`, reported as its
    /// own rule; the relative rule wins where both are met; the floor
    /// goes with the rule; the threshold is the larger of the two.
    #[test]
    fn the_rms_floor_stops_near_exact_reproductions_and_names_itself() {
        let rule = GapRule {
            relative: 1e-3,
            rms_np: 1e-3,
        };
        // J = 1e-5 (0.3 % RMS): the relative rule wants gap <= 1e-8.
        assert_eq!(rule.met(1e-5, 5e-7), Some(StopRule::RmsExcess));
        assert_eq!(rule.met(1e-5, 1.01e-6), None);
        assert_eq!(rule.met(1e-5, 9e-9), Some(StopRule::RelativeGap));
        // J = 1e-2: the relative threshold (about 1e-5) is above the floor.
        assert_eq!(rule.met(1e-2, 5e-6), Some(StopRule::RelativeGap));
        assert_eq!(rule.met(1e-2, 2e-5), None);
        let off = GapRule {
            relative: 0.0,
            rms_np: 1e-3,
        };
        assert_eq!(
            off.met(1e-5, 0.0),
            None,
            "the floor is part of the gap rule"
        );
        assert_eq!(off.threshold(1.0), 0.0);
        let no_floor = GapRule {
            relative: 1e-3,
            rms_np: 0.0,
        };
        assert_eq!(no_floor.met(1e-5, 5e-7), None);
        // The threshold is where `met` turns.
        for j in [1e-12, 1e-8, 1e-5, 1e-3, 0.1, 3.0] {
            for r in [rule, no_floor] {
                let t = r.threshold(j);
                assert!(r.certifies(j, t * (1.0 - 1e-9)), "{r:?} J {j}");
                assert!(!r.certifies(j, t * (1.0 + 1e-6)), "{r:?} J {j}");
            }
        }
        let loose = rule.loosened(4.0);
        assert_eq!((loose.relative, loose.rms_np), (4e-3, 2e-3));
    }

    /// The report names the rule and gives the gap's RMS form.
    #[test]
    fn a_solve_report_names_the_rule_that_stopped_it() {
        let p = SolverParams::default();
        let i = SolveInfo::measured(&p, 10, 1e-5, 1.0, Some(4e-7));
        assert_eq!(i.stop_rule, Some(StopRule::RmsExcess));
        assert!(i.converged);
        assert!((i.rms_excess_np.unwrap() - 6.324555320336759e-4).abs() < 1e-15);
        let i = SolveInfo::measured(&p, 10, 1e-1, 1.0, Some(4e-5));
        assert_eq!(i.stop_rule, Some(StopRule::RelativeGap));
        let i = SolveInfo::measured(&p, 10, 1e-1, 1.0, Some(4e-3));
        assert_eq!(i.stop_rule, None);
        assert!(!i.converged);
        let grad = SolverParams {
            tolerance: Some(1e-5),
            gap_tolerance: 0.0,
            ..p
        };
        let i = SolveInfo::measured(&grad, 10, 1e-5, 1e-6, Some(4e-7));
        assert_eq!(i.stop_rule, Some(StopRule::Gradient));
        assert_eq!(i.rms_tolerance_np, 0.0);
    }
}
