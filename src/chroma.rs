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
/// [`front_layers`] (then `exp`) to rounding, without holding the channel
/// targets: what large jobs need.
///
/// In transmittance, `exp(-clamp(A*_c - m)) = clamp(tau_c e^m)` with `tau_c
/// = clip(scale v_c) / B` the channel's target transmittance and the clamp
/// to `[e^-hi, e^-lo]` (both maps are monotone): one `exp` a pixel, where
/// the absorbance form takes a logarithm and an exponential a channel.
pub fn front_transmittance_in_place<M: Sample>(
    rgb: &mut [f32],
    rear_mean: &[M],
    scale: f64,
    display: &Display,
    front: Bounds,
) {
    assert_eq!(rgb.len(), 3 * rear_mean.len());
    let (t_lo, t_hi) = ((-front.hi).exp(), (-front.lo).exp());
    rgb.par_chunks_mut(3)
        .zip(rear_mean.par_iter())
        .for_each(|(px, &m)| {
            let gain = Into::<f64>::into(m).exp();
            for v in px.iter_mut() {
                let tau = crate::target::transmittance_of_sample(*v as f64, scale, display);
                *v = (tau * gain).clamp(t_lo, t_hi) as f32;
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Geometry;

    /// The in-place transmittance form equals the definition, the channel
    /// targets' front absorbance ([`front_layers`]) then `exp`, to the
    /// `f32` rounding, on pixels inside the front's range and clamped at
    /// both of its ends (and on samples the target clips).
    #[test]
    fn in_place_transmittances_are_the_front_layers() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let (w, h) = (40, 24);
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let bounds = Bounds::of_display(&d);
        let rear: Vec<Vec<f64>> = (1..3)
            .map(|k| {
                (0..w * h)
                    .map(|p| {
                        let x = (p * (7 + k)) % 23;
                        bounds[k].lo + (bounds[k].hi - bounds[k].lo) * x as f64 / 22.0
                    })
                    .collect()
            })
            .collect();
        let scale = 40.0;
        let rgb: Vec<f32> = (0..3 * w * h)
            .map(|i| match i % 97 {
                0 => -1.0,
                1 => f32::NAN,
                2 => 1e6,
                j => 1e-4 * (1.13f32).powi(j as i32 % 90),
            })
            .collect();
        let targets: Vec<Vec<f64>> = (0..3)
            .map(|c| {
                let v: Vec<f64> = rgb.iter().skip(c).step_by(3).map(|&v| v as f64).collect();
                crate::target::absorbance_of(&v, scale, &d).0
            })
            .collect();
        let front = front_layers(&op, &targets, &rear, bounds[0]);
        let mut got = rgb.clone();
        front_transmittance_in_place(&mut got, &op.rear_view_mean(&rear), scale, &d, bounds[0]);
        let (mut low, mut high) = (0, 0);
        for (i, &g) in got.iter().enumerate() {
            let a = front[i % 3][i / 3];
            low += usize::from(a == bounds[0].lo);
            high += usize::from(a == bounds[0].hi);
            let want = (-a).exp() as f32;
            assert!(
                (g - want).abs() <= 2.0 * f32::EPSILON * want,
                "sample {i}: {g} against {want}"
            );
        }
        assert!(
            low > 0 && high > 0,
            "{low} at the front's lowest, {high} at its highest"
        );
    }
}
