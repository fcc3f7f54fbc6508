//! Chrominance onto the front layer (docs/model.md, "Colour").
//!
//! With the neutral rear layers fixed, the front layer is unshifted in
//! every view, so each channel's optimum is per pixel: the mean over views
//! of that channel's residual absorbance, clamped to the front bounds.

use crate::display::Bounds;
use crate::display::Display;
use crate::projector::{NormalOperator, Sample};
use rayon::prelude::*;

pub use crate::solver::front::front_channel;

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

/// The front layer's colour transmittances in place: `rgb`, the
/// working-space image (interleaved RGB), becomes `exp(-front_c)` for each
/// channel, `front_c = clamp(A*_c - rear_mean)` with `A*_c` the channel's
/// target absorbance at the luminance target's `scale`
/// ([`crate::target::absorbance_of`]). The same values as
/// [`front_layers`] (then `exp`), without holding the channel targets: what
/// large jobs need.
pub fn front_transmittance_in_place<M: Sample>(
    rgb: &mut [f32],
    rear_mean: &[M],
    scale: f64,
    display: &Display,
    front: Bounds,
) {
    assert_eq!(rgb.len(), 3 * rear_mean.len());
    rgb.par_chunks_mut(3)
        .zip(rear_mean.par_iter())
        .for_each(|(px, &m)| {
            for v in px.iter_mut() {
                let (a, _) = crate::target::absorbance_of_sample(*v as f64, scale, display);
                *v = (-front.clamp(a - m.into())).exp() as f32;
            }
        });
}
