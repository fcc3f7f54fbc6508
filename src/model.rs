//! The forward model's geometry (docs/model.md, "Geometry" and "Views"): view
//! directions, per-layer shifts and the 1-D interpolation that bilinear
//! sampling factors into.
//!
//! Bilinear interpolation with clamp-to-edge is separable: sampling layer `k`
//! for view `(ix, iy)` is `X_k(ix) ⊗ Y_k(iy)`, a 1-D interpolation along the
//! columns times one along the rows. Everything fast in the solver follows
//! from this factorisation, so it lives here, once.

use crate::display::Display;
use serde::{Deserialize, Serialize};

/// The view angles along one axis, degrees: `n` values evenly spaced over
/// `[-fov/2, +fov/2]`, both ends included; `n = 1` gives the single angle 0.
pub fn view_angles_deg(n: usize, fov_deg: f64) -> Vec<f64> {
    if n <= 1 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| -fov_deg / 2.0 + fov_deg * i as f64 / (n - 1) as f64)
        .collect()
}

/// Shift `s = z tan(theta') / p` in pixels of a layer at depth `z_mm` for a
/// view at `theta_deg` in air, refracted into a spacer of index `n_s`.
pub fn shift_px(z_mm: f64, theta_deg: f64, spacer_index: f64, pitch_mm: f64) -> f64 {
    let sin_inside = theta_deg.to_radians().sin() / spacer_index;
    let theta_inside = sin_inside.asin();
    z_mm * theta_inside.tan() / pitch_mm
}

/// Image size plus every shift the model needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    pub width: usize,
    pub height: usize,
    /// `shifts_px[k][i]`: shift of layer `k` for the `i`-th angle of an
    /// axis (the same values serve x and y, the grid being square).
    pub shifts_px: Vec<Vec<f64>>,
    /// View angles along one axis, degrees.
    pub angles_deg: Vec<f64>,
}

impl Geometry {
    /// Geometry of `display` for a `width x height` target.
    pub fn new(display: &Display, width: usize, height: usize) -> Self {
        let angles_deg = view_angles_deg(display.views_per_axis, display.fov_deg);
        Self::from_angles(display, width, height, angles_deg)
    }

    /// Geometry for explicit per-axis angles (used to render single views).
    pub fn from_angles(
        display: &Display,
        width: usize,
        height: usize,
        angles_deg: Vec<f64>,
    ) -> Self {
        let mut shifts_px: Vec<Vec<f64>> = display
            .layers
            .iter()
            .map(|l| {
                angles_deg
                    .iter()
                    .map(|&t| shift_px(l.depth_mm, t, display.spacer_index, display.pitch_mm))
                    .collect()
            })
            .collect();
        // An LED backlight's emitting plane is one more plane, behind the
        // rearmost layer across a cavity of its own refractive index.
        if let Some(led) = &display.led {
            let z_last = display.layers.last().map_or(0.0, |l| l.depth_mm);
            shifts_px.push(
                angles_deg
                    .iter()
                    .map(|&t| {
                        shift_px(z_last, t, display.spacer_index, display.pitch_mm)
                            + shift_px(
                                led.spec.distance_mm,
                                t,
                                led.spec.cavity_index,
                                display.pitch_mm,
                            )
                    })
                    .collect(),
            );
        }
        Self {
            width,
            height,
            shifts_px,
            angles_deg,
        }
    }

    /// Number of planes: the layers, plus an LED backlight's emitting plane
    /// (the last) where the display has one.
    pub fn num_layers(&self) -> usize {
        self.shifts_px.len()
    }

    /// Views per axis.
    pub fn views_per_axis(&self) -> usize {
        self.angles_deg.len()
    }

    /// Total number of views `n^2`.
    pub fn num_views(&self) -> usize {
        self.views_per_axis() * self.views_per_axis()
    }

    /// Pixels per layer.
    pub fn num_pixels(&self) -> usize {
        self.width * self.height
    }

    /// Largest |shift| of any layer in any view, pixels.
    pub fn max_shift_px(&self) -> f64 {
        self.shifts_px
            .iter()
            .flatten()
            .fold(0.0f64, |m, s| m.max(s.abs()))
    }
}

/// Two-tap 1-D linear interpolation at `x = i - s` with clamp-to-edge, for
/// every output index `i` of an axis of length `n`: the factor of bilinear
/// sampling along one axis.
#[derive(Debug, Clone)]
pub struct Interp1 {
    /// `(index0, index1, weight0, weight1)` per output index.
    pub taps: Vec<(usize, usize, f64, f64)>,
}

impl Interp1 {
    /// Interpolation for a shift of `shift_px` on an axis of `n` pixels.
    pub fn new(n: usize, shift_px: f64) -> Self {
        let last = n as isize - 1;
        // floor(i - s) = i + floor(-s) for integer i, and the fraction is
        // the same for every i: computed once, so that every interior tap
        // has exactly the same weights (the operators' constant stencils
        // rely on it).
        let base = (-shift_px).floor();
        let f = -shift_px - base;
        let taps = (0..n)
            .map(|i| {
                let i0 = i as isize + base as isize;
                let c0 = i0.clamp(0, last) as usize;
                let c1 = (i0 + 1).clamp(0, last) as usize;
                (c0, c1, 1.0 - f, f)
            })
            .collect();
        Self { taps }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_span_the_cone() {
        assert_eq!(view_angles_deg(1, 10.0), vec![0.0]);
        let a = view_angles_deg(7, 10.0);
        assert_eq!(a.len(), 7);
        assert!((a[0] + 5.0).abs() < 1e-12 && (a[6] - 5.0).abs() < 1e-12);
        assert!(a[3].abs() < 1e-12);
    }

    #[test]
    fn shift_follows_snell() {
        // In air the shift is z tan(theta) / p.
        let s = shift_px(2.0, 5.0, 1.0, 0.1);
        assert!((s - 2.0 * 5f64.to_radians().tan() / 0.1).abs() < 1e-12);
        // Acrylic bends the ray towards the normal: smaller shift.
        assert!(shift_px(2.0, 5.0, 1.49, 0.1) < s);
        assert_eq!(shift_px(0.0, 5.0, 1.49, 0.1), 0.0);
    }

    #[test]
    fn interpolation_clamps_to_the_edge() {
        let it = Interp1::new(4, 1.25);
        // Output 0 samples x = -1.25: entirely the edge pixel 0.
        let (a, b, wa, wb) = it.taps[0];
        assert_eq!((a, b), (0, 0));
        assert!((wa + wb - 1.0).abs() < 1e-12);
        // Output 3 samples x = 1.75: pixels 1 and 2.
        let (a, b, wa, wb) = it.taps[3];
        assert_eq!((a, b), (1, 2));
        assert!((wa - 0.25).abs() < 1e-12 && (wb - 0.75).abs() < 1e-12);
    }
}
