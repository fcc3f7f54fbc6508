//! The projector against an explicit matrix built here from docs/model.md, the
//! dot-product identity, and the normal operator against `P^T P`.

use l3d_hdr::display::{DisplayFile, DisplayOverrides};
use l3d_hdr::model::Geometry;
use l3d_hdr::projector::{NormalOperator, Projector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn display(layers: usize, gap: f64, views: usize) -> l3d_hdr::display::Display {
    let file = DisplayFile::preset("paper-hdr-3").unwrap();
    file.resolve(&DisplayOverrides {
        layers: Some(layers),
        gap_mm: Some(gap),
        views_per_axis: Some(views),
        fov_deg: Some(20.0),
        ..Default::default()
    })
    .unwrap()
}

/// Dense `P` (rows: view-major then pixel; columns: layer-major then
/// pixel), written directly from docs/model.md: ray through front pixel (i, j)
/// crosses layer k at (i - s_k(theta_x), j - s_k(theta_y)), bilinear with
/// clamp-to-edge.
fn explicit_matrix(d: &l3d_hdr::display::Display, w: usize, h: usize) -> Vec<Vec<f64>> {
    let n = d.views_per_axis;
    let angles: Vec<f64> = (0..n)
        .map(|i| {
            if n == 1 {
                0.0
            } else {
                -d.fov_deg / 2.0 + d.fov_deg * i as f64 / (n - 1) as f64
            }
        })
        .collect();
    let shift = |z: f64, t: f64| {
        let inside = (t.to_radians().sin() / d.spacer_index).asin();
        z * inside.tan() / d.pitch_mm
    };
    let np = w * h;
    let nl = d.layers.len();
    let mut m = vec![vec![0.0; nl * np]; n * n * np];
    for vy in 0..n {
        for vx in 0..n {
            let v = vy * n + vx;
            for j in 0..h {
                for i in 0..w {
                    let row = &mut m[v * np + j * w + i];
                    for (k, l) in d.layers.iter().enumerate() {
                        let x = i as f64 - shift(l.depth_mm, angles[vx]);
                        let y = j as f64 - shift(l.depth_mm, angles[vy]);
                        let (x0, y0) = (x.floor(), y.floor());
                        let (fx, fy) = (x - x0, y - y0);
                        for (dy, wy) in [(0.0, 1.0 - fy), (1.0, fy)] {
                            for (dx, wx) in [(0.0, 1.0 - fx), (1.0, fx)] {
                                let xi = (x0 + dx).clamp(0.0, (w - 1) as f64) as usize;
                                let yi = (y0 + dy).clamp(0.0, (h - 1) as f64) as usize;
                                row[k * np + yi * w + xi] += wx * wy;
                            }
                        }
                    }
                }
            }
        }
    }
    m
}

fn random(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect()
}

#[test]
fn matrix_free_projector_equals_explicit_matrix() {
    for (layers, gap, views, w, h) in [(2, 0.5, 3, 7, 5), (3, 0.31, 4, 6, 6), (3, 1.1, 7, 9, 4)] {
        let d = display(layers, gap, views);
        let m = explicit_matrix(&d, w, h);
        let p = Projector::new(Geometry::new(&d, w, h));
        let np = w * h;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let a: Vec<Vec<f64>> = (0..layers).map(|_| random(&mut rng, np)).collect();
        let refs: Vec<&[f64]> = a.iter().map(|x| x.as_slice()).collect();
        let fast = p.forward(&refs);
        let flat: Vec<f64> = a.concat();
        for (v, view) in fast.iter().enumerate() {
            for (q, val) in view.iter().enumerate() {
                let want: f64 = m[v * np + q].iter().zip(&flat).map(|(x, y)| x * y).sum();
                assert!(
                    (val - want).abs() < 1e-12,
                    "view {v} pixel {q}: {val} vs {want}"
                );
            }
        }
    }
}

#[test]
fn adjoint_satisfies_the_dot_product_identity() {
    let d = display(3, 0.8, 7);
    let (w, h) = (23, 17);
    let p = Projector::new(Geometry::new(&d, w, h));
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x: Vec<Vec<f64>> = (0..3).map(|_| random(&mut rng, w * h)).collect();
    let y: Vec<Vec<f64>> = (0..49).map(|_| random(&mut rng, w * h)).collect();
    let refs: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let px = p.forward(&refs);
    let pty = p.adjoint(&y);
    let lhs: f64 = px
        .iter()
        .zip(&y)
        .map(|(a, b)| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>())
        .sum();
    let rhs: f64 = x
        .iter()
        .zip(&pty)
        .map(|(a, b)| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>())
        .sum();
    assert!(
        (lhs - rhs).abs() <= 1e-10 * lhs.abs().max(1.0),
        "{lhs} vs {rhs}"
    );
}

#[test]
fn normal_operator_equals_adjoint_of_forward() {
    let d = display(3, 0.9, 5);
    let (w, h) = (19, 13);
    let g = Geometry::new(&d, w, h);
    let p = Projector::new(g.clone());
    let op = NormalOperator::new(g);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x: Vec<Vec<f64>> = (0..3).map(|_| random(&mut rng, w * h)).collect();
    let refs: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let slow = p.adjoint(&p.forward(&refs));
    let fast = op.normal(&refs);
    for (s, f) in slow.iter().zip(&fast) {
        for (a, b) in s.iter().zip(f) {
            assert!((a - b).abs() < 1e-10, "{a} vs {b}");
        }
    }
    // P^T applied to one image in every view.
    let t = random(&mut rng, w * h);
    let slow = p.adjoint(&vec![t.clone(); 25]);
    let fast = op.adjoint_of_constant(&t);
    for (s, f) in slow.iter().zip(&fast) {
        for (a, b) in s.iter().zip(f) {
            assert!((a - b).abs() < 1e-10);
        }
    }
}

#[test]
fn parallel_projection_is_deterministic() {
    let d = display(3, 1.3, 7);
    let (w, h) = (64, 48);
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let x: Vec<Vec<f64>> = (0..3).map(|_| random(&mut rng, w * h)).collect();
    let refs: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| op.normal(&refs));
    let b = two.install(|| op.normal(&refs));
    assert_eq!(a, b);
}

/// The fast row sampler (metrics and written views) against the plain
/// projector, including shifts wider than the image (every tap clamped)
/// and the unshifted single view.
#[test]
fn row_sampler_equals_the_projector() {
    use l3d_hdr::projector::RowSampler;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (layers, gap, views, w, h) in [
        (2, 0.5, 3, 17, 5),
        (3, 0.31, 4, 6, 9),
        (3, 5.0, 7, 6, 4),
        (2, 1.0, 1, 5, 5),
        (4, 2.0, 5, 33, 21),
    ] {
        let d = display(layers, gap, views);
        let g = Geometry::new(&d, w, h);
        let p = Projector::new(g.clone());
        let s = RowSampler::new(g);
        let planes: Vec<Vec<f64>> = (0..layers).map(|_| random(&mut rng, w * h)).collect();
        let refs: Vec<&[f64]> = planes.iter().map(|v| v.as_slice()).collect();
        let (mut scratch, mut row) = (vec![0.0; w], vec![0.0; w]);
        for vy in 0..views {
            for vx in 0..views {
                let want = p.forward_view(&refs, vx, vy);
                for j in 0..h {
                    s.view_row(&refs, vx, vy, j, &mut scratch, &mut row);
                    for i in 0..w {
                        let e = (row[i] - want[j * w + i]).abs();
                        assert!(
                            e < 1e-12,
                            "{layers} layers, view ({vx},{vy}), pixel ({i},{j}): {e}"
                        );
                    }
                }
            }
        }
    }
}

/// The row-wise cone metrics against the whole-view definition.
#[test]
fn cone_metrics_match_the_reference() {
    use l3d_hdr::simulate::{cone_metrics, cone_metrics_reference};
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for (layers, gap, views, w, h) in [(3, 0.8, 7, 40, 23), (2, 3.0, 4, 9, 31)] {
        let d = display(layers, gap, views);
        let g = Geometry::new(&d, w, h);
        let planes: Vec<Vec<f64>> = (0..layers).map(|_| random(&mut rng, w * h)).collect();
        let refs: Vec<&[f64]> = planes.iter().map(|v| v.as_slice()).collect();
        let target = random(&mut rng, w * h);
        let fast = cone_metrics(&g, &refs, &target, &d);
        let slow = cone_metrics_reference(&g, &refs, &target, &d);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
        assert!(
            close(fast.mse_log, slow.mse_log),
            "{} vs {}",
            fast.mse_log,
            slow.mse_log
        );
        assert!(close(fast.max_abs_error_log10, slow.max_abs_error_log10));
        assert_eq!(fast.per_view.len(), views * views);
        for (a, b) in fast.per_view.iter().zip(&slow.per_view) {
            assert_eq!(a.view, b.view);
            assert!(close(a.rms_log_error, b.rms_log_error));
            assert!(close(a.max_abs_error_log10, b.max_abs_error_log10));
            assert!(close(a.psnr_log10_db, b.psnr_log10_db));
        }
        // The figures are of this target: another target changes them.
        let other: Vec<f64> = target.iter().map(|t| t + 0.1).collect();
        assert!(!close(
            cone_metrics(&g, &refs, &other, &d).mse_log,
            fast.mse_log
        ));
    }
}

/// A rendered RGB view is `B exp(-(front_c + rear sum)) / scale`, the rear
/// sum from the plain projector at the view's angles.
#[test]
fn rendered_view_matches_the_projector() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (w, h) = (23, 14);
    let d = display(3, 1.3, 7);
    // Absorbances in [0.1, 1.1].
    let mut planes = |n: usize| -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| {
                random(&mut rng, w * h)
                    .iter()
                    .map(|v| 0.6 + 0.5 * v)
                    .collect()
            })
            .collect()
    };
    let front = planes(3);
    let rear = planes(2);
    // Interleaved RGB, as the pipeline holds it.
    let front_t: Vec<f32> = (0..w * h)
        .flat_map(|p| front.iter().map(move |c| (-c[p]).exp() as f32))
        .collect();
    let scale = 3.7;
    for theta in [(4.3, -2.1), (0.0, 0.0), (-10.0, 10.0)] {
        let rear_refs: Vec<&[f64]> = rear.iter().map(|r| r.as_slice()).collect();
        let rgb = l3d_hdr::simulate::render_view_rgb(&d, w, h, &front_t, &rear_refs, theta, scale);
        // The f32 planes of tiled jobs give the same views to their rounding.
        let rear32: Vec<Vec<f32>> = rear
            .iter()
            .map(|r| r.iter().map(|&v| v as f32).collect())
            .collect();
        let rear32_refs: Vec<&[f32]> = rear32.iter().map(|r| r.as_slice()).collect();
        let rgb32 =
            l3d_hdr::simulate::render_view_rgb(&d, w, h, &front_t, &rear32_refs, theta, scale);
        for (a, b) in rgb.iter().flatten().zip(rgb32.iter().flatten()) {
            assert!((a / b - 1.0).abs() < 1e-6, "{a} vs {b}");
        }
        let g = Geometry::from_angles(&d, w, h, vec![theta.0, theta.1]);
        let zero = vec![0.0; w * h];
        let refs: Vec<&[f64]> = [zero.as_slice(), &rear[0], &rear[1]].to_vec();
        let rs = Projector::new(g).forward_view(&refs, 0, 1);
        for c in 0..3 {
            for p in 0..w * h {
                let want = d.backlight_cd_m2 * (-(front[c][p] + rs[p])).exp() / scale;
                let got = rgb[c][p] as f64;
                assert!(
                    (got / want - 1.0).abs() < 1e-6,
                    "{theta:?} c{c} p{p}: {got} vs {want}"
                );
            }
        }
    }
}
