//! The front layer in closed form. The front layer is unshifted in every
//! view, so with the rear layers fixed its optimum is per pixel: the
//! target's absorbance less the rear layers' mean view through the pixel,
//! clamped to the front's bounds (docs/model.md, "Colour"). The solvers
//! eliminate it this way, and the chroma stage applies it per channel.

use super::Bounds;

/// Front-layer absorbance for one channel's target absorbance `target_c`,
/// given the rear layers' mean view `rear_mean` (see
/// [`crate::projector::NormalOperator::rear_view_mean`]).
pub fn front_channel(target_c: &[f64], rear_mean: &[f64], front: Bounds) -> Vec<f64> {
    target_c
        .iter()
        .zip(rear_mean)
        .map(|(&t, &m)| front.clamp(t - m))
        .collect()
}
