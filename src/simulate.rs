//! The simulator: what each view of the cone shows (docs/model.md, "Views" and
//! "Transmittance and absorbance"), and the error figures of docs/model.md,
//! "Objective": RMS log error (nepers), maximum error (log10 units) and
//! PSNR of log10 luminance with peak `log10(prod_k c_k)`.

use crate::display::Display;
use crate::metrics::{target_classes, ErrorSources, SourceAcc, OUTLIER_FACTOR};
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
    /// The share of `J` and of the largest error carried by the pixels
    /// whose target sits at the display's black or peak, and by the
    /// target's isolated outliers ([`crate::metrics::ErrorSources`]).
    #[serde(default)]
    pub error_sources: ErrorSources,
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
    let classes = target_classes(target, w, h, display, OUTLIER_FACTOR);
    // Per row: (squared error, largest |error|) of every view, v = vy n + vx,
    // and the row's error by target class.
    let rows: Vec<(Vec<(f64, f64)>, SourceAcc)> = (0..h)
        .into_par_iter()
        .map_init(
            || (vec![vec![0.0; w]; layers.len()], vec![0.0; w]),
            |(comb, sim), j| {
                let t = &target[j * w..][..w];
                let cls = &classes[j * w..][..w];
                let mut out = vec![(0.0, 0.0); n * n];
                let mut src = SourceAcc::default();
                sampler.each_view_row(layers, j, comb, sim, |v, row| {
                    out[v] = row_errors(row, t);
                    for ((s, t), &c) in row.iter().zip(t).zip(cls) {
                        src.add(s - t, c);
                    }
                });
                (out, src)
            },
        )
        .collect();
    let mut sq = vec![0.0; n * n];
    let mut mx = vec![0.0f64; n * n];
    let mut src = SourceAcc::default();
    for (row, s) in &rows {
        for (v, &(s, m)) in row.iter().enumerate() {
            sq[v] += s;
            mx[v] = mx[v].max(m);
        }
        src.merge(s);
    }
    let mut m = assemble(geometry, display, target.len(), &sq, &mx);
    m.error_sources = src.sources(&classes, w, OUTLIER_FACTOR);
    m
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
        error_sources: ErrorSources::default(),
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
    let classes = target_classes(
        target,
        geometry.width,
        geometry.height,
        display,
        OUTLIER_FACTOR,
    );
    let mut sq = vec![0.0; n * n];
    let mut mx = vec![0.0; n * n];
    let mut src = SourceAcc::default();
    for v in 0..n * n {
        let sim = projector.forward_view(layers, v % n, v / n);
        (sq[v], mx[v]) = row_errors(&sim, target);
        for ((s, t), &c) in sim.iter().zip(target).zip(&classes) {
            src.add(s - t, c);
        }
    }
    let mut m = assemble(geometry, display, target.len(), &sq, &mx);
    m.error_sources = src.sources(&classes, geometry.width, OUTLIER_FACTOR);
    m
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

/// The rear planes' absorbance along the view `theta_deg`:
/// `sum_(k>=1) a_k(sample_k)` per pixel, `rear` holding planes 1.. (the
/// front plane is unshifted in every view, so a view's absorbance is the
/// front's plus this). Row by row and parallel, as [`render_view_rgb`].
pub fn view_rear_absorbance<T: Sample>(
    display: &Display,
    width: usize,
    height: usize,
    rear: &[&[T]],
    theta_deg: (f64, f64),
) -> Vec<f64> {
    let g = Geometry::from_angles(display, width, height, vec![theta_deg.0, theta_deg.1]);
    let sampler = RowSampler::new(g);
    let mut out = vec![0.0; width * height];
    out.par_chunks_mut(width).enumerate().for_each_init(
        || vec![0.0; width],
        |comb, (j, sum)| {
            for (k, a) in rear.iter().enumerate() {
                sampler.combine_rows(k + 1, 1, j, a, comb);
                sampler.add_row(k + 1, 0, comb, sum);
            }
        },
    );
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

    /// The share of `J` and the largest error of the pixels whose target
    /// sits at black or at peak, and of an isolated hole, by their
    /// definition: every view rendered, every pixel's squared error summed
    /// by hand.
    #[test]
    fn error_sources_are_the_shares_of_their_pixels() {
        // 10^6:1, so that a hole 1000x darker fits the range.
        let d = crate::display::DisplayFile::preset("dual-lcd")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let (w, h) = (29, 17);
        let g = Geometry::new(&d, w, h);
        let b = d.backlight_cd_m2;
        let (a_black, a_peak) = (-(d.black_cd_m2() / b).ln(), -(d.peak_cd_m2() / b).ln());
        // A smooth target, clipped at black on the left and at peak on the
        // right, with one hole (1000x darker than its neighbours) inside.
        let mut target: Vec<f64> = (0..w * h)
            .map(|p| {
                let x = (p % w) as f64 / w as f64;
                (a_peak + (a_black - a_peak) * (1.2 - 1.4 * x)).clamp(a_peak, a_black)
            })
            .collect();
        let hole = 8 * w + 20;
        target[hole] = (target[hole] + 1000f64.ln()).min(a_black);
        assert!(target[hole] < a_black);
        let planes: Vec<Vec<f64>> = (0..d.num_planes())
            .map(|k| {
                (0..w * h)
                    .map(|i| 0.4 + 0.3 * ((i * (k + 2)) as f64 * 0.37).sin())
                    .collect()
            })
            .collect();
        let refs: Vec<&[f64]> = planes.iter().map(|v| v.as_slice()).collect();
        let m = cone_metrics(&g, &refs, &target, &d);
        let s = &m.error_sources;

        let p = Projector::new(g.clone());
        let n = g.views_per_axis();
        let mut per_pixel = vec![0.0; w * h];
        let mut max_px = vec![0.0f64; w * h];
        for v in 0..n * n {
            for (i, sim) in p.forward_view(&refs, v % n, v / n).iter().enumerate() {
                let e = sim - target[i];
                per_pixel[i] += e * e;
                max_px[i] = max_px[i].max(e.abs() / std::f64::consts::LN_10);
            }
        }
        let total: f64 = per_pixel.iter().sum();
        let share = |f: &dyn Fn(usize) -> bool| {
            let idx: Vec<usize> = (0..w * h).filter(|&i| f(i)).collect();
            let j = idx.iter().map(|&i| per_pixel[i]).sum::<f64>() / total;
            let mx = idx.iter().map(|&i| max_px[i]).fold(0.0, f64::max);
            (idx.len(), j, mx)
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
        let (nb, jb, mb) = share(&|i| target[i] == a_black);
        let (np, jp, mp) = share(&|i| target[i] == a_peak);
        let (no, jo, mo) = share(&|i| i == hole);
        let (_, _, me) = share(&|i| i != hole && target[i] != a_black && target[i] != a_peak);
        assert!(nb > 20 && np > 20, "{nb} {np}");
        assert_eq!((s.at_black.pixels, s.at_peak.pixels), (nb, np));
        assert_eq!(s.outliers.class.pixels, no);
        assert_eq!(s.outliers.first_xy, vec![[20, 8]]);
        assert!(
            close(s.at_black.j_share, jb),
            "{} vs {jb}",
            s.at_black.j_share
        );
        assert!(close(s.at_peak.j_share, jp));
        assert!(close(s.outliers.class.j_share, jo));
        assert!(close(s.at_black.max_abs_error_log10, mb));
        assert!(close(s.at_peak.max_abs_error_log10, mp));
        assert!(close(s.outliers.class.max_abs_error_log10, mo));
        assert!(close(s.elsewhere_max_abs_error_log10, me));
        assert!(close(s.at_black.pixel_fraction, nb as f64 / (w * h) as f64));
        // The reference reaches the same figures.
        let r = cone_metrics_reference(&g, &refs, &target, &d).error_sources;
        assert_eq!(r.outliers.first_xy, s.outliers.first_xy);
        assert!(close(r.at_black.j_share, s.at_black.j_share));
    }

    /// The front plane plus the rear planes' view absorbance is the
    /// projector's view.
    #[test]
    fn rear_absorbance_plus_the_front_is_the_view() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let (w, h) = (23, 14);
        let planes: Vec<Vec<f64>> = (0..3)
            .map(|k| {
                (0..w * h)
                    .map(|i| 0.5 + 0.4 * ((i * (k + 3)) as f64 * 0.29).sin())
                    .collect()
            })
            .collect();
        let refs: Vec<&[f64]> = planes.iter().map(|v| v.as_slice()).collect();
        for theta in [(0.0, 0.0), (4.3, -2.1), (-5.0, 5.0)] {
            let rear = view_rear_absorbance(&d, w, h, &refs[1..], theta);
            let g = Geometry::from_angles(&d, w, h, vec![theta.0, theta.1]);
            let want = Projector::new(g).forward_view(&refs, 0, 1);
            for i in 0..w * h {
                assert!(
                    (planes[0][i] + rear[i] - want[i]).abs() < 1e-12,
                    "{theta:?} {i}"
                );
            }
        }
    }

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
