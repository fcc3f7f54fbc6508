//! Solvers for the tomographic objective (docs/model.md, "Objective").
//!
//! `J(a) = mean_{v,p} (sum_k a_k(sample_k) - A*)^2` subject to box bounds.
//! [`tomographic::solve`] is the fast path (accelerated projected gradient
//! on the exact separable normal operator, with the front layer eliminated
//! in closed form). The slow references live in the tests.

pub mod front;
pub mod coarse;
pub mod fused;
pub mod heuristic;
mod lbfgs;
pub mod led;
pub mod problem;
pub mod strips;
pub mod tiled;
pub mod tomographic;

pub use tomographic::{solve, Method, SolveInfo, SolverParams};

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

/// The smallest optimum the gap rule scales with (nepers^2, an RMS error
/// of 1e-5 nepers, far below anything visible): below it the rule is
/// absolute, so that targets the display reproduces exactly (`J* = 0`,
/// where `J - gap` may never turn positive) stop too.
pub const GAP_FLOOR: f64 = 1e-10;

/// The gap rule: `gap <= gap_tolerance * max(J - gap, GAP_FLOOR)`, which
/// proves `(J - J*) / J* <= gap_tolerance` when `J* >= GAP_FLOOR` (and
/// `J - J* <= gap_tolerance GAP_FLOOR` otherwise). Off when
/// `gap_tolerance` is 0.
pub fn gap_certifies(objective: f64, gap: f64, gap_tolerance: f64) -> bool {
    gap_tolerance > 0.0 && gap <= gap_tolerance * (objective - gap).max(GAP_FLOOR)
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
}

/// A luminance decomposition in either mode, for stacked or LED displays.
#[derive(Debug, Clone)]
pub struct Decomposition {
    /// Layer absorbances, front first.
    pub layers: Vec<Vec<f64>>,
    /// The LED backlight's levels and field, for LED displays.
    pub led: Option<led::LedSolution>,
    pub info: SolveInfo,
    /// The method, as written into reports.
    pub method: &'static str,
}

impl Decomposition {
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
pub fn decompose_luminance(
    display: &crate::display::Display,
    op: &crate::projector::NormalOperator,
    target: &[f64],
    mode: Mode,
    params: &SolverParams,
    callback: &mut dyn FnMut(&IterationState),
) -> crate::error::Result<Decomposition> {
    let start = std::time::Instant::now();
    let (w, h) = (op.geometry.width, op.geometry.height);
    let bounds = Bounds::of_display(display);
    match &display.led {
        None => {
            let (layers, info, method) = match mode {
                Mode::Tomographic => {
                    let (l, i) = solve(op, target, &bounds, params, None, callback)?;
                    (l, i, METHOD)
                }
                Mode::Heuristic => {
                    let layers = heuristic::solve(display, target, w, h, &bounds);
                    let info = heuristic_info(op, target, &bounds, &layers, params, start);
                    (layers, info, heuristic::METHOD)
                }
            };
            Ok(Decomposition {
                layers,
                led: None,
                info,
                method,
            })
        }
        Some(spec) => {
            let field = crate::backlight::LedField::new(spec, w, h, display.pitch_mm)?;
            match mode {
                Mode::Tomographic => {
                    let (layers, led, info) =
                        led::solve_tomographic(display, &field, op, target, params, callback)?;
                    Ok(Decomposition {
                        layers,
                        led: Some(led),
                        info,
                        method: led::METHOD,
                    })
                }
                Mode::Heuristic => {
                    let (layers, led) = led::solve_heuristic(display, &field, op, target)?;
                    let mut all = layers.clone();
                    all.push(led.absorbance.clone());
                    let mut pb = bounds.clone();
                    pb.push(Bounds {
                        lo: f64::NEG_INFINITY,
                        hi: f64::INFINITY,
                    });
                    let info = heuristic_info(op, target, &pb, &all, params, start);
                    Ok(Decomposition {
                        layers,
                        led: Some(led),
                        info,
                        method: led::HEURISTIC_METHOD,
                    })
                }
            }
        }
    }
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
        iterations: 0,
        objective,
        optimality,
        converged: false,
        tolerance: params.stacked_gradient_rule(),
        gap,
        relative_gap: gap.map(|g| relative_gap(objective, g)),
        gap_tolerance: params.gap_tolerance,
        restarts: 0,
        time_s: start.elapsed().as_secs_f64(),
        led_optimality: None,
        tiles: None,
        coarse: None,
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
        assert!(gap_certifies(1.0, 9.9e-4, 1e-3));
        assert!(
            !gap_certifies(1.0, 1e-3, 1e-3),
            "relative to J - gap, not J"
        );
        assert!(!gap_certifies(1.0, 2e-3, 1e-3));
        assert!(!gap_certifies(1.0, 0.0, 0.0), "0 turns the rule off");
        // J* = 0: J - gap never turns positive, the floor decides.
        assert!(gap_certifies(1e-14, 1e-14, 1e-3));
        assert!(!gap_certifies(1e-9, 1e-9, 1e-3));
        assert_eq!(relative_gap(1.0, 0.5), 1.0);
        assert_eq!(relative_gap(1.0, 1.0), f64::INFINITY);
        assert_eq!(relative_gap(1.0, 0.0), 0.0);
    }
}
