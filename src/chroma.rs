//! Chrominance onto the front layer (MODEL.md, "Colour").
//!
//! With the neutral rear layers fixed, the front layer is unshifted in
//! every view, so each channel's optimum is per pixel: the mean over views
//! of that channel's residual absorbance, clamped to the front bounds.

use crate::projector::NormalOperator;
use crate::solver::Bounds;

/// Front-layer absorbance for one channel's target absorbance `target_c`,
/// given the rear layers' mean view `rear_mean` (see
/// [`NormalOperator::rear_view_mean`]).
pub fn front_channel(target_c: &[f64], rear_mean: &[f64], front: Bounds) -> Vec<f64> {
    target_c
        .iter()
        .zip(rear_mean)
        .map(|(&t, &m)| front.clamp(t - m))
        .collect()
}

/// Front absorbance for every channel: `targets[c]` is channel `c`'s `A*`.
pub fn front_layers(
    op: &NormalOperator,
    targets: &[Vec<f64>],
    rear: &[Vec<f64>],
    front: Bounds,
) -> Vec<Vec<f64>> {
    let m = op.rear_view_mean(rear);
    targets
        .iter()
        .map(|t| front_channel(t, &m, front))
        .collect()
}
