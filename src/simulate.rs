//! The simulator: what each view of the cone shows (MODEL.md, "Views" and
//! "Transmittance and absorbance"), and the error figures of MODEL.md,
//! "Objective": RMS log error (nepers), maximum error (log10 units) and
//! PSNR of log10 luminance with peak `log10(prod_k c_k)`.

use crate::display::Display;
use crate::model::Geometry;
use crate::projector::Projector;
use serde::{Deserialize, Serialize};

/// Error figures of one view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewMetrics {
    /// Grid index `(ix, iy)`.
    pub view: (usize, usize),
    pub angle_deg: (f64, f64),
    /// RMS of the natural-log luminance error (nepers).
    pub rms_log_error: f64,
    /// Largest |log10 luminance error|.
    pub max_abs_error_log10: f64,
    /// PSNR of log10 luminance, dB (null when the error is exactly 0).
    pub psnr_log10_db: f64,
}

/// Error figures over the whole cone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConeMetrics {
    /// Mean square log error over all views and pixels: the objective `J`.
    pub mse_log: f64,
    pub rms_log_error: f64,
    pub max_abs_error_log10: f64,
    pub psnr_log10_db: f64,
    /// `log10(prod_k c_k)`, the PSNR peak.
    pub psnr_peak_log10: f64,
    pub per_view: Vec<ViewMetrics>,
}

fn psnr_db(mse_ln: f64, peak_log10: f64) -> f64 {
    let mse10 = mse_ln / std::f64::consts::LN_10.powi(2);
    10.0 * (peak_log10 * peak_log10 / mse10).log10()
}

/// Error figures of luminance layers `layers` (absorbance, front first)
/// against target absorbance `target`, over every view of `projector`.
pub fn cone_metrics(
    projector: &Projector,
    layers: &[&[f64]],
    target: &[f64],
    display: &Display,
) -> ConeMetrics {
    let g = &projector.geometry;
    let n = g.views_per_axis();
    let refs = layers;
    let peak = display.dynamic_range().log10();
    let mut per_view = Vec::with_capacity(n * n);
    let mut sum_sq = 0.0;
    let mut max_abs: f64 = 0.0;
    for v in 0..n * n {
        let (vx, vy) = (v % n, v / n);
        let sim = projector.forward_view(refs, vx, vy);
        let mut sq = 0.0;
        let mut mx: f64 = 0.0;
        for (s, t) in sim.iter().zip(target) {
            let e = s - t;
            sq += e * e;
            mx = mx.max(e.abs());
        }
        let mse = sq / target.len() as f64;
        sum_sq += sq;
        max_abs = max_abs.max(mx);
        per_view.push(ViewMetrics {
            view: (vx, vy),
            angle_deg: (g.angles_deg[vx], g.angles_deg[vy]),
            rms_log_error: mse.sqrt(),
            max_abs_error_log10: mx / std::f64::consts::LN_10,
            psnr_log10_db: psnr_db(mse, peak),
        });
    }
    let mse = sum_sq / (target.len() * n * n) as f64;
    ConeMetrics {
        mse_log: mse,
        rms_log_error: mse.sqrt(),
        max_abs_error_log10: max_abs / std::f64::consts::LN_10,
        psnr_log10_db: psnr_db(mse, peak),
        psnr_peak_log10: peak,
        per_view,
    }
}

/// The views written as images: the four corners of the grid and its
/// centre, as `(name, theta_x_deg, theta_y_deg)`. For even `n` the centre
/// direction (0, 0) is not on the grid and is named `view-centre`.
pub fn written_views(display: &Display) -> Vec<(String, f64, f64)> {
    let n = display.views_per_axis;
    let a = crate::model::view_angles_deg(n, display.fov_deg);
    let last = n - 1;
    let mut out = Vec::new();
    let mut push = |ix: usize, iy: usize| {
        let name = format!("view-{ix}-{iy}");
        if !out.iter().any(|(m, _, _)| *m == name) {
            out.push((name, a[ix], a[iy]));
        }
    };
    push(0, 0);
    push(last, 0);
    push(0, last);
    push(last, last);
    if n % 2 == 1 {
        push(n / 2, n / 2);
    } else {
        out.push(("view-centre".into(), 0.0, 0.0));
    }
    out
}

/// Render one view in RGB: `B exp(-(front_c + sum_k rear_k(sample)))`,
/// divided by `scale` so that it is in the input's units. `front_rgb` holds
/// the front layer's three channel absorbances, `rear` the neutral rear
/// layers. Returns interleaved RGB.
pub fn render_view_rgb(
    display: &Display,
    width: usize,
    height: usize,
    front_rgb: &[Vec<f64>],
    rear: &[Vec<f64>],
    theta_deg: (f64, f64),
    scale: f64,
) -> Vec<f32> {
    let g = Geometry::from_angles(display, width, height, vec![theta_deg.0, theta_deg.1]);
    let proj = Projector::new(g);
    let zero = vec![0.0; width * height];
    let mut refs: Vec<&[f64]> = vec![&zero];
    refs.extend(rear.iter().map(|r| r.as_slice()));
    let rear_sum = proj.forward_view(&refs, 0, 1);
    let b = display.backlight_cd_m2;
    let mut out = vec![0f32; 3 * width * height];
    for (p, rs) in rear_sum.iter().enumerate() {
        for c in 0..3 {
            out[3 * p + c] = (b * (-(front_rgb[c][p] + rs)).exp() / scale) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_of_the_full_range_error_is_zero_db() {
        // An error of the whole range in log10 gives PSNR 0 dB.
        let peak = 3.0;
        let e_ln = peak * std::f64::consts::LN_10;
        assert!(psnr_db(e_ln * e_ln, peak).abs() < 1e-12);
        // Ten times smaller error: +20 dB.
        assert!((psnr_db(e_ln * e_ln / 100.0, peak) - 20.0).abs() < 1e-9);
    }
}
