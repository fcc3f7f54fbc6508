//! Solvers for the tomographic objective (MODEL.md, "Objective").
//!
//! `J(a) = mean_{v,p} (sum_k a_k(sample_k) - A*)^2` subject to box bounds.
//! [`tomographic::solve`] is the fast path (accelerated projected gradient
//! on the exact separable normal operator, with the front layer eliminated
//! in closed form). The slow references live in the tests.

pub mod heuristic;
pub mod tomographic;

pub use tomographic::{solve, SolveInfo, SolverParams};

/// Name of the fast method, as written into reports.
pub const METHOD: &str = "FISTA with adaptive restart on the rear layers, front layer eliminated in closed form, exact separable normal operator";

use serde::{Deserialize, Serialize};

/// Which decomposition to compute.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The optimum of the tomographic objective (MODEL.md).
    #[default]
    Tomographic,
    /// The Seetzen-style heuristic ([`heuristic`]).
    Heuristic,
}

/// Box bounds on one layer's absorbance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Lowest absorbance `-ln t_max`.
    pub lo: f64,
    /// Highest absorbance `-ln t_min`.
    pub hi: f64,
}

impl Bounds {
    /// The absorbance bounds of every layer of `display`, front first.
    pub fn of_display(display: &crate::display::Display) -> Vec<Bounds> {
        display
            .layers
            .iter()
            .map(|l| {
                let (lo, hi) = l.absorbance_bounds();
                Bounds { lo, hi }
            })
            .collect()
    }

    /// Clamp one absorbance.
    #[inline]
    pub fn clamp(&self, a: f64) -> f64 {
        a.max(self.lo).min(self.hi)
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
}
