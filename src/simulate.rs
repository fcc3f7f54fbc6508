//! The simulator: what each view of the cone shows (docs/model.md, "Views" and
//! "Transmittance and absorbance"), and the error figures of docs/model.md,
//! "Objective": RMS log error (nepers), maximum error (log10 units) and
//! PSNR of log10 luminance with peak `log10(prod_k c_k)`.

use crate::display::Display;
use crate::model::Geometry;
use crate::projector::{Projector, RowSampler, Sample};
use rayon::prelude::*;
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
/// against target absorbance `target`, over every view of `geometry`.
///
/// Row by row ([`RowSampler`]): for each image row and view row, each
/// plane's source rows are combined once and then sampled for every view
/// column, and each row's squared and largest errors per view are kept, so
/// no view image is ever held. Rows are summed in order, so the figures do
/// not depend on the thread count. [`cone_metrics_reference`] is the plain
/// definition it is tested against.
pub fn cone_metrics<T: Sample>(
    geometry: &Geometry,
    layers: &[&[T]],
    target: &[f64],
    display: &Display,
) -> ConeMetrics {
    let sampler = RowSampler::new(geometry.clone());
    let (w, h) = (geometry.width, geometry.height);
    let n = geometry.views_per_axis();
    // Per row: (squared error, largest |error|) of every view, v = vy n + vx.
    let rows: Vec<Vec<(f64, f64)>> = (0..h)
        .into_par_iter()
        .map_init(
            || (vec![vec![0.0; w]; layers.len()], vec![0.0; w]),
            |(comb, sim), j| {
                let t = &target[j * w..][..w];
                let mut out = vec![(0.0, 0.0); n * n];
                sampler.each_view_row(layers, j, comb, sim, |v, row| {
                    out[v] = row_errors(row, t);
                });
                out
            },
        )
        .collect();
    let mut sq = vec![0.0; n * n];
    let mut mx = vec![0.0f64; n * n];
    for row in &rows {
        for (v, &(s, m)) in row.iter().enumerate() {
            sq[v] += s;
            mx[v] = mx[v].max(m);
        }
    }
    assemble(geometry, display, target.len(), &sq, &mx)
}
/// Squared error sum and largest |error| of one row.
fn row_errors(sim: &[f64], target: &[f64]) -> (f64, f64) {
    sim.iter()
        .zip(target)
        .fold((0.0, 0.0f64), |(sq, mx), (s, t)| {
            let e = s - t;
            (sq + e * e, mx.max(e.abs()))
        })
}

/// The figures from each view's squared-error sum and largest |error|.
fn assemble(
    geometry: &Geometry,
    display: &Display,
    num_pixels: usize,
    sq: &[f64],
    mx: &[f64],
) -> ConeMetrics {
    let n = geometry.views_per_axis();
    let peak = display.dynamic_range().log10();
    let per_view = (0..n * n)
        .map(|v| {
            let (vx, vy) = (v % n, v / n);
            let mse = sq[v] / num_pixels as f64;
            ViewMetrics {
                view: (vx, vy),
                angle_deg: (geometry.angles_deg[vx], geometry.angles_deg[vy]),
                rms_log_error: mse.sqrt(),
                max_abs_error_log10: mx[v] / std::f64::consts::LN_10,
                psnr_log10_db: psnr_db(mse, peak),
            }
        })
        .collect();
    let mse = sq.iter().sum::<f64>() / (num_pixels * n * n) as f64;
    let max_abs = mx.iter().copied().fold(0.0, f64::max);
    ConeMetrics {
        mse_log: mse,
        rms_log_error: mse.sqrt(),
        max_abs_error_log10: max_abs / std::f64::consts::LN_10,
        psnr_log10_db: psnr_db(mse, peak),
        psnr_peak_log10: peak,
        per_view,
    }
}

/// [`cone_metrics`] by its definition: every view rendered whole with
/// [`Projector::forward_view`], then compared with the target. The slow
/// reference of the tests.
#[cfg_attr(not(feature = "internals"), allow(dead_code))]
pub fn cone_metrics_reference(
    geometry: &Geometry,
    layers: &[&[f64]],
    target: &[f64],
    display: &Display,
) -> ConeMetrics {
    let projector = Projector::new(geometry.clone());
    let n = geometry.views_per_axis();
    let mut sq = vec![0.0; n * n];
    let mut mx = vec![0.0; n * n];
    for v in 0..n * n {
        let sim = projector.forward_view(layers, v % n, v / n);
        (sq[v], mx[v]) = row_errors(&sim, target);
    }
    assemble(geometry, display, target.len(), &sq, &mx)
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
/// divided by `scale` so that it is in the input's units. `front_t` holds
/// the front layer's three channel transmittances `exp(-front_c)`,
/// interleaved RGB (the layer's output, so that each pixel needs one
/// exponential, not three), `rear` the neutral rear layers' absorbances.
/// Returns the R, G and B planes. Row by row and parallel
/// ([`RowSampler`]); tests check it against [`Projector::forward_view`].
pub fn render_view_rgb<T: Sample>(
    display: &Display,
    width: usize,
    height: usize,
    front_t: &[f32],
    rear: &[&[T]],
    theta_deg: (f64, f64),
    scale: f64,
) -> [Vec<f32>; 3] {
    assert_eq!(front_t.len(), 3 * width * height);
    // A two-angle geometry: view (0, 1) looks along (theta_x, theta_y).
    let g = Geometry::from_angles(display, width, height, vec![theta_deg.0, theta_deg.1]);
    let sampler = RowSampler::new(g);
    let gain = display.backlight_cd_m2 / scale;
    let mut out = [
        vec![0f32; width * height],
        vec![0f32; width * height],
        vec![0f32; width * height],
    ];
    let [r_out, g_out, b_out] = &mut out;
    r_out
        .par_chunks_mut(width)
        .zip(g_out.par_chunks_mut(width))
        .zip(b_out.par_chunks_mut(width))
        .enumerate()
        .for_each_init(
            || (vec![0.0; width], vec![0.0; width]),
            |(comb, sum), (j, ((r, g), bl))| {
                sum.iter_mut().for_each(|v| *v = 0.0);
                for (k, a) in rear.iter().enumerate() {
                    // Plane k + 1 of the geometry (plane 0 is the front).
                    sampler.combine_rows(k + 1, 1, j, a, comb);
                    sampler.add_row(k + 1, 0, comb, sum);
                }
                sum.iter_mut().for_each(|v| *v = gain * (-*v).exp());
                let f = &front_t[3 * j * width..][..3 * width];
                for (c, dst) in [r, g, bl].into_iter().enumerate() {
                    for ((o, fv), &rs) in dst
                        .iter_mut()
                        .zip(f.iter().skip(c).step_by(3))
                        .zip(sum.iter())
                    {
                        *o = (*fv as f64 * rs) as f32;
                    }
                }
            },
        );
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
