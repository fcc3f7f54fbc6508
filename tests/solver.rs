//! The fast solver against a slow projected-gradient reference written
//! here, against scipy (trf and L-BFGS-B) through
//! tests/reference/solver_reference.py, bound feasibility, and the chroma
//! step's per-channel optimality.

mod common;

use l3d_hdr::display::{Display, DisplayFile, DisplayOverrides};
use l3d_hdr::model::Geometry;
use l3d_hdr::pipeline::ProblemDump;
use l3d_hdr::projector::{NormalOperator, Projector};
use l3d_hdr::solver::{self, Bounds, SolverParams};
use proptest::prelude::*;

fn display(preset: &str, ov: DisplayOverrides) -> Display {
    DisplayFile::preset(preset).unwrap().resolve(&ov).unwrap()
}

fn bounds(d: &Display) -> Vec<Bounds> {
    Bounds::of_display(d)
}

/// The summed absorbance range `[sum lo, sum hi]` of a stack.
fn range(b: &[Bounds]) -> (f64, f64) {
    (b.iter().map(|x| x.lo).sum(), b.iter().map(|x| x.hi).sum())
}

/// A smooth target with sharp features, spanning beyond the display range.
fn test_target(w: usize, h: usize, lo: f64, hi: f64, seed: u64) -> Vec<f64> {
    let s = seed as f64;
    (0..w * h)
        .map(|p| {
            let (x, y) = ((p % w) as f64 / w as f64, (p / w) as f64 / h as f64);
            let smooth = 0.5 + 0.45 * (6.0 * x + s).sin() * (4.0 * y + 0.5 * s).cos();
            let edge = if (x - 0.5).abs() < 0.1 && (y - 0.4).abs() < 0.2 {
                0.6
            } else {
                0.0
            };
            let v = (smooth + edge).min(1.15);
            lo - 0.1 + v * (hi - lo + 0.2)
        })
        .collect()
}

fn objective_slow(p: &Projector, layers: &[Vec<f64>], target: &[f64]) -> f64 {
    let refs: Vec<&[f64]> = layers.iter().map(|l| l.as_slice()).collect();
    let views = p.forward(&refs);
    let n = (views.len() * target.len()) as f64;
    views
        .iter()
        .map(|v| {
            v.iter()
                .zip(target)
                .map(|(a, t)| (a - t) * (a - t))
                .sum::<f64>()
        })
        .sum::<f64>()
        / n
}

/// Plain projected gradient on all layers through the matrix-free
/// projector: slow, obviously correct.
fn reference_solve(p: &Projector, target: &[f64], b: &[Bounds], iters: usize) -> Vec<Vec<f64>> {
    let nl = b.len();
    let a: Vec<Vec<f64>> = (0..nl)
        .map(|k| target.iter().map(|&t| b[k].clamp(t / nl as f64)).collect())
        .collect();
    reference_solve_held(p, target, b, iters, a, &vec![vec![false; target.len()]; nl])
}

/// The same, from `a`, with the pixels `held[k][p]` left as they are.
fn reference_solve_held(
    p: &Projector,
    target: &[f64],
    b: &[Bounds],
    iters: usize,
    mut a: Vec<Vec<f64>>,
    held: &[Vec<bool>],
) -> Vec<Vec<f64>> {
    let nl = b.len();
    let nv = p.geometry.num_views();
    // Lipschitz constant of the per-pixel gradient: 2 ||P||^2 / V <= 2 * nl.
    let step = 1.0 / (2.0 * nl as f64);
    for _ in 0..iters {
        let refs: Vec<&[f64]> = a.iter().map(|l| l.as_slice()).collect();
        let resid: Vec<Vec<f64>> = p
            .forward(&refs)
            .into_iter()
            .map(|v| v.iter().zip(target).map(|(x, t)| x - t).collect())
            .collect();
        let g = p.adjoint(&resid);
        for k in 0..nl {
            for ((x, gr), &hd) in a[k].iter_mut().zip(&g[k]).zip(&held[k]) {
                if !hd {
                    *x = b[k].clamp(*x - step * 2.0 / nv as f64 * gr);
                }
            }
        }
    }
    a
}

/// A 3-layer, 3x3-view, 1 mm stack small enough for the slow reference.
struct SmallCone {
    g: Geometry,
    b: Vec<Bounds>,
    t: Vec<f64>,
    op: NormalOperator,
}

fn small_cone(w: usize, h: usize, seed: u64) -> SmallCone {
    let d = display(
        "paper-hdr-3",
        DisplayOverrides {
            views_per_axis: Some(3),
            gap_mm: Some(1.0),
            ..Default::default()
        },
    );
    let g = Geometry::new(&d, w, h);
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let t = test_target(w, h, lo, hi, seed);
    let op = NormalOperator::new(g.clone());
    SmallCone { g, b, t, op }
}

/// A target the display reproduces exactly (`J* = 0`) stops on the gap
/// rule's absolute floor, not at the iteration limit.
#[test]
fn exactly_reproducible_target_stops_on_the_gap_floor() {
    let (w, h) = (24, 16);
    let SmallCone { b, op, .. } = small_cone(w, h, 2);
    let mid: f64 = b.iter().map(|x| 0.5 * (x.lo + x.hi)).sum();
    let t = vec![mid; w * h];
    let (_, info) =
        solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
    assert!(info.converged, "{info:?}");
    assert!(info.iterations < 1000, "{info:?}");
    assert!(info.objective < 1e-12, "{info:?}");
}

/// Held rear pixels (what a tile's Schwarz pass uses) stay put, and the
/// rest reach the slow reference's constrained optimum.
#[test]
fn held_pixels_stay_and_the_rest_is_optimal() {
    let (w, h) = (12, 9);
    let SmallCone { g, b, t, op } = small_cone(w, h, 3);
    // Rear layers held in a ring two pixels wide, at values no optimum
    // would choose.
    let held_px: Vec<bool> = (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            x < 2 || y < 2 || x >= w - 2 || y >= h - 2
        })
        .collect();
    let init: Vec<Vec<f64>> = (1..b.len())
        .map(|k| {
            (0..w * h)
                .map(|p| b[k].lo + (b[k].hi - b[k].lo) * ((p * 7 + k) % 5) as f64 / 4.0)
                .collect()
        })
        .collect();
    let held = vec![held_px.clone(); b.len() - 1];
    let params = SolverParams {
        tolerance: Some(1e-9),
        gap_tolerance: 0.0,
        max_iterations: 200_000,
        ..Default::default()
    };
    let (layers, info) = solver::tomographic::solve_with_fixed(
        &op,
        &t,
        &b,
        &params,
        Some(init.clone()),
        Some(&held),
        &mut |_| {},
    )
    .unwrap();
    assert!(info.converged, "{info:?}");
    for k in 1..b.len() {
        for p in 0..w * h {
            if held_px[p] {
                assert_eq!(layers[k][p], init[k - 1][p]);
            }
        }
    }
    // The slow reference from the same start, front free everywhere.
    let proj = Projector::new(g);
    let mut start = vec![t.iter().map(|&v| b[0].clamp(v / 3.0)).collect::<Vec<f64>>()];
    start.extend(init);
    let mut held_all = vec![vec![false; w * h]];
    held_all.extend(held);
    let slow = reference_solve_held(&proj, &t, &b, 60000, start, &held_all);
    let (jf, js) = (
        objective_slow(&proj, &layers, &t),
        objective_slow(&proj, &slow, &t),
    );
    assert!((jf - js).abs() <= 1e-6 * js, "held: fast {jf} slow {js}");
    // Holding pixels away from their optimum costs.
    let (_, free) =
        solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
    assert!(free.objective < jf * 0.99, "{} vs {jf}", free.objective);
    // Held pixels need FISTA and a start.
    let lb = SolverParams {
        method: solver::Method::Lbfgs,
        ..Default::default()
    };
    assert!(solver::tomographic::solve_with_fixed(
        &op,
        &t,
        &b,
        &lb,
        Some(layers[1..].to_vec()),
        Some(&vec![held_px.clone(); 2]),
        &mut |_| {}
    )
    .is_err());
}

#[test]
fn fast_solver_matches_slow_reference() {
    let (w, h) = (10, 8);
    let SmallCone { g, b, t, op } = small_cone(w, h, 1);
    let p = Projector::new(g);
    let slow = reference_solve(&p, &t, &b, 30000);
    let j_slow = objective_slow(&p, &slow, &t);
    // The default solve stops on its certificate: J - gap is a lower bound
    // on the optimum, and the bound proves J within the gap tolerance.
    let defaults = SolverParams::default();
    let (layers, info) = solver::solve(&op, &t, &b, &defaults, None, &mut |_| {}).unwrap();
    assert!(info.converged, "{info:?}");
    let gap = info.gap.unwrap();
    let j = objective_slow(&p, &layers, &t);
    assert!(
        j - gap <= j_slow * (1.0 + 1e-12),
        "J {j} gap {gap} slow {j_slow}"
    );
    assert!(
        info.relative_gap.unwrap() <= defaults.gap_tolerance,
        "{info:?}"
    );
    assert!(
        j <= j_slow * (1.0 + defaults.gap_tolerance),
        "J {j} slow {j_slow}"
    );
    // A tight solve (gradient rule alone) reaches the slow reference.
    let tight = SolverParams {
        tolerance: Some(1e-9),
        gap_tolerance: 0.0,
        ..Default::default()
    };
    let (layers, info) = solver::solve(&op, &t, &b, &tight, None, &mut |_| {}).unwrap();
    assert!(info.converged, "{info:?}");
    let j_fast = objective_slow(&p, &layers, &t);
    assert!(
        (j_fast - info.objective).abs() <= 1e-10 * j_fast.max(1e-12),
        "{j_fast} vs reported {}",
        info.objective
    );
    assert!(
        j_fast <= j_slow * (1.0 + 1e-6),
        "fast {j_fast} slow {j_slow}"
    );
    assert!(
        (j_fast - j_slow).abs() <= 1e-4 * j_slow,
        "fast {j_fast} slow {j_slow}"
    );
}

fn dump(d: &Display, w: usize, h: usize, target: Vec<f64>, objective: f64, path: &std::path::Path) {
    let p = ProblemDump::new(d, w, h, target, objective);
    std::fs::write(path, serde_json::to_string(&p).unwrap()).unwrap();
}

/// Solve here, solve with scipy, compare objectives to 1e-4 relative.
fn check_against_scipy(d: Display, w: usize, h: usize, methods: &str, seed: u64) {
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let t = test_target(w, h, lo, hi, seed);
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    let (_, info) =
        solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
    assert!(info.converged, "{info:?}");
    // The alternative method reaches the same optimum.
    let lbfgs = SolverParams {
        method: solver::Method::Lbfgs,
        ..Default::default()
    };
    let (_, info_lbfgs) = solver::solve(&op, &t, &b, &lbfgs, None, &mut |_| {}).unwrap();
    assert!(info_lbfgs.converged, "{info_lbfgs:?}");
    let dir = tempfile::tempdir().unwrap();
    let prob = dir.path().join("problem.json");
    let res = dir.path().join("result.json");
    dump(&d, w, h, t, info.objective, &prob);
    common::python(
        "solver_reference.py",
        &[
            &prob,
            std::path::Path::new("--methods"),
            std::path::Path::new(methods),
            std::path::Path::new("--out"),
            &res,
        ],
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&res).unwrap()).unwrap();
    for m in methods.split(',') {
        let j_ref = r[format!("{m}_objective")].as_f64().unwrap();
        let rel = (info.objective - j_ref) / j_ref;
        eprintln!(
            "{}x{} {} layers {}x{} views: ours {:.9e} {m} {:.9e} rel {rel:.2e}",
            w,
            h,
            d.layers.len(),
            d.views_per_axis,
            d.views_per_axis,
            info.objective,
            j_ref
        );
        assert!(
            rel.abs() <= 1e-4,
            "{m}: ours {} vs reference {j_ref} (rel {rel:.3e})",
            info.objective
        );
        // The certificate: J - gap bounds the optimum from below, and
        // scipy's optimum is no lower than the true one.
        let gap = info.gap.unwrap();
        assert!(
            info.objective - gap <= j_ref * (1.0 + 1e-9),
            "{m}: ours {} minus gap {gap} above reference {j_ref}",
            info.objective
        );
        let rel_l = (info_lbfgs.objective - j_ref) / j_ref;
        assert!(
            rel_l.abs() <= 1e-4,
            "{m}: L-BFGS {} vs reference {j_ref} (rel {rel_l:.3e})",
            info_lbfgs.objective
        );
    }
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn matches_scipy_trf_two_layers_3x3_views() {
    let d = display(
        "paper-hdr-2",
        DisplayOverrides {
            views_per_axis: Some(3),
            ..Default::default()
        },
    );
    check_against_scipy(d, 24, 16, "trf,lbfgsb", 2);
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn matches_scipy_trf_three_layers_7x7_views() {
    let d = display("paper-hdr-3", DisplayOverrides::default());
    check_against_scipy(d, 24, 16, "trf,lbfgsb", 3);
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn matches_scipy_lbfgsb_three_layers_7x7_views_48x32() {
    let d = display("paper-hdr-3", DisplayOverrides::default());
    check_against_scipy(d, 48, 32, "lbfgsb", 4);
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn matches_scipy_dual_lcd() {
    let d = display(
        "dual-lcd",
        DisplayOverrides {
            views_per_axis: Some(7),
            ..Default::default()
        },
    );
    check_against_scipy(d, 32, 24, "trf,lbfgsb", 5);
}

#[test]
fn front_chroma_is_the_per_channel_optimum() {
    let d = display(
        "paper-hdr-3",
        DisplayOverrides {
            views_per_axis: Some(5),
            ..Default::default()
        },
    );
    let (w, h) = (16, 12);
    let g = Geometry::new(&d, w, h);
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let op = NormalOperator::new(g.clone());
    let t = test_target(w, h, lo, hi, 6);
    let (layers, _) =
        solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
    // A "red" channel target: the luminance target plus a colour offset.
    let tc: Vec<f64> = t
        .iter()
        .enumerate()
        .map(|(p, v)| v + 0.3 * ((p % 7) as f64 / 7.0 - 0.5))
        .collect();
    let front =
        l3d_hdr::chroma::front_layers(&op, std::slice::from_ref(&tc), &layers[1..], b[0]).remove(0);
    let p = Projector::new(g);
    let obj = |f: &Vec<f64>| {
        let mut l = vec![f.clone()];
        l.extend(layers[1..].iter().cloned());
        objective_slow(&p, &l, &tc)
    };
    let j = obj(&front);
    assert!(front.iter().all(|&v| v >= b[0].lo && v <= b[0].hi));
    // The objective is separable per front pixel: no single-pixel move
    // inside the bounds lowers it.
    for q in 0..w * h {
        for delta in [-1e-3, 1e-3] {
            let mut f = front.clone();
            f[q] = b[0].clamp(f[q] + delta);
            assert!(obj(&f) >= j - 1e-15, "pixel {q} delta {delta}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn bounds_are_never_violated(
        layers in 1usize..4,
        views in 1usize..6,
        gap in 0.0f64..4.0,
        contrast in 1.5f64..50.0,
        w in 3usize..12,
        h in 3usize..10,
        seed in 0u64..1000,
        spread in 0.5f64..3.0,
    ) {
        let d = display("paper-hdr-3", DisplayOverrides {
            layers: Some(layers), views_per_axis: Some(views), gap_mm: Some(gap),
            contrast: Some(contrast), ..Default::default()
        });
        let b = bounds(&d);
        let (lo, hi) = range(&b);
        let t: Vec<f64> = test_target(w, h, lo, hi, seed).iter().map(|v| lo + (v - lo) * spread).collect();
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let params = SolverParams { max_iterations: 300, ..Default::default() };
        let (sol, info) = solver::solve(&op, &t, &b, &params, None, &mut |_| {}).unwrap();
        prop_assert_eq!(sol.len(), layers);
        for (k, l) in sol.iter().enumerate() {
            for &v in l {
                prop_assert!(v >= b[k].lo && v <= b[k].hi, "layer {} value {} outside [{}, {}]", k, v, b[k].lo, b[k].hi);
            }
        }
        prop_assert!(info.objective.is_finite() && info.objective >= 0.0);
    }
}

#[test]
fn heuristic_never_beats_the_optimum_and_is_exact_at_zero_gap() {
    for (preset, seed) in [
        ("paper-hdr-2", 11u64),
        ("paper-hdr-3", 12),
        ("dual-lcd", 13),
    ] {
        let d = display(
            preset,
            DisplayOverrides {
                views_per_axis: Some(5),
                ..Default::default()
            },
        );
        let (w, h) = (32, 24);
        let b = bounds(&d);
        let (lo, hi) = range(&b);
        let t = test_target(w, h, lo, hi, seed);
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let (_, info) =
            solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
        let heur = solver::heuristic::solve(&d, &t, w, h, &b);
        let (j_heur, _, _) = solver::problem::evaluate(&op, &t, &b, &heur);
        assert!(
            j_heur >= info.objective * (1.0 - 1e-9),
            "{preset}: heuristic {j_heur} < optimum {}",
            info.objective
        );
        // Zero gap: every target inside the range is reproduced exactly.
        let d0 = display(
            preset,
            DisplayOverrides {
                views_per_axis: Some(5),
                gap_mm: Some(0.0),
                ..Default::default()
            },
        );
        let inside: Vec<f64> = t.iter().map(|v| v.clamp(lo, hi)).collect();
        let op0 = NormalOperator::new(Geometry::new(&d0, w, h));
        let heur0 = solver::heuristic::solve(&d0, &inside, w, h, &b);
        let (j0, _, _) = solver::problem::evaluate(&op0, &inside, &b, &heur0);
        let (_, info0) = solver::solve(
            &op0,
            &inside,
            &b,
            &SolverParams::default(),
            None,
            &mut |_| {},
        )
        .unwrap();
        assert!(
            j0 < 1e-12 && info0.objective < 1e-12,
            "{preset}: {j0} {}",
            info0.objective
        );
    }
}

#[test]
fn solves_are_identical_with_one_and_two_threads() {
    let pools: Vec<rayon::ThreadPool> = [1, 2, 3]
        .iter()
        .map(|&n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        })
        .collect();
    // Stacked, both methods.
    let d = display("paper-hdr-3", DisplayOverrides::default());
    let (w, h) = (40, 28);
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let t = test_target(w, h, lo, hi, 11);
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    for method in [solver::Method::Fista, solver::Method::Lbfgs] {
        let p = SolverParams {
            method,
            ..Default::default()
        };
        let runs: Vec<_> = pools
            .iter()
            .map(|pool| pool.install(|| solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap()))
            .collect();
        for r in &runs[1..] {
            assert_eq!(
                r.0, runs[0].0,
                "{method:?}: layers differ between thread counts"
            );
            assert_eq!(r.1.iterations, runs[0].1.iterations);
        }
    }
    // Tiled (3x2 tiles and the Schwarz pass).
    let (tw, th) = (150, 100);
    let tt = test_target(tw, th, lo, hi, 13);
    let top = NormalOperator::new(Geometry::new(&d, tw, th));
    let plan = solver::tiled::TilePlan::new(64).unwrap();
    let runs: Vec<_> = pools
        .iter()
        .map(|pool| {
            pool.install(|| {
                let s = solver::tiled::solve(
                    &d,
                    &top,
                    &tt,
                    &SolverParams::default(),
                    &plan,
                    &mut |_, _| {},
                    &mut |_| {},
                )
                .unwrap();
                (s.layers, s.info, s.tiles)
            })
        })
        .collect();
    assert_eq!(runs[0].2.count, 6);
    for r in &runs[1..] {
        assert_eq!(r.0, runs[0].0, "tiled: layers differ between thread counts");
    }
    // An LED display: LED levels and layers.
    let d = DisplayFile::preset("led-lcd")
        .unwrap()
        .resolve(&DisplayOverrides {
            pitch_mm: Some(1.0),
            ..Default::default()
        })
        .unwrap();
    let t: Vec<f64> = test_target(w, h, 0.0, (1e6f64).ln(), 12);
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    let runs: Vec<_> = pools
        .iter()
        .map(|pool| {
            pool.install(|| {
                solver::decompose_luminance(
                    &d,
                    &op,
                    &t,
                    solver::Mode::Tomographic,
                    &SolverParams::default(),
                    None,
                    &mut |_| {},
                )
                .unwrap()
            })
        })
        .collect();
    for r in &runs[1..] {
        assert_eq!(r.layers, runs[0].layers);
        assert_eq!(r.led, runs[0].led);
    }
}

/// Tiled solving: cross-faded tiles with the default halo reproduce the untiled
/// optimum's views to 1e-3 in log luminance, and the same measure sees
/// the seams of a tiling whose halo is too small.
#[test]
fn tiled_solve_matches_the_untiled_optimum() {
    use l3d_hdr::solver::tiled::{self, TilePlan};
    let d = display(
        "paper-hdr-3",
        DisplayOverrides {
            layers: Some(2),
            ..Default::default()
        },
    );
    let (w, h) = (512, 384);
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let t: Vec<f64> = test_target(w, h, lo, hi, 5)
        .into_iter()
        .map(|v| v.clamp(lo, hi))
        .collect();
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    // Views, not only objectives, are compared: a tight gradient rule.
    let p = SolverParams {
        tolerance: Some(1e-7),
        gap_tolerance: 0.0,
        ..Default::default()
    };
    let (full, info) = solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap();
    assert!(info.converged);
    let proj = Projector::new(Geometry::new(&d, w, h));
    let views = |l: &[Vec<f64>]| {
        let r: Vec<&[f64]> = l.iter().map(|x| x.as_slice()).collect();
        proj.forward(&r)
    };
    let vf = views(&full);
    let max_view_diff = |l: &[Vec<f64>]| {
        views(l)
            .iter()
            .zip(&vf)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0f64, f64::max)
    };
    let plan = TilePlan::new(160).unwrap();
    assert_eq!(plan.halo_px, tiled::DEFAULT_HALO_PX);
    let mut ticks = vec![];
    let tiled::TiledSolution {
        layers: tl32,
        rear_mean,
        info: tinfo,
        tiles: ti,
    } = tiled::solve(
        &d,
        &op,
        &t,
        &p,
        &plan,
        &mut |done, total| ticks.push((done, total)),
        &mut |_| {},
    )
    .unwrap();
    let widen = |l: &[Vec<f32>]| -> Vec<Vec<f64>> {
        l.iter()
            .map(|p| p.iter().map(|&v| v as f64).collect())
            .collect()
    };
    let tl = widen(&tl32);
    assert_eq!(ti.count, 4 * 3);
    assert_eq!(ticks.first(), Some(&(0, 24)));
    assert_eq!(ticks.last(), Some(&(24, 24)));
    eprintln!("tiled: {ti:?}");
    assert!(ti.all_tiles_converged && tinfo.converged);
    for (k, l) in tl.iter().enumerate() {
        assert!(l.iter().all(|&v| v >= b[k].lo && v <= b[k].hi));
    }
    let diff = max_view_diff(&tl);
    assert!(diff <= 1e-3, "tiled views differ by {diff:.3e}");
    let rel = (tinfo.objective - info.objective) / info.objective;
    // Not below the optimum by more than the untiled solve's own
    // tolerance allows, and not measurably above it.
    assert!((-1e-6..1e-6).contains(&rel), "objective {rel:.3e} relative");
    // The front is the exact per-pixel optimum given the stored rear
    // layers, stored as f32 (within one f32 step, Bounds::store_f32), and
    // the rear mean theirs, rounded (half a step).
    let mean = op.rear_view_mean(&tl[1..]);
    for p in 0..w * h {
        let front = b[0].clamp(t[p] - mean[p]);
        assert_eq!(tl32[0][p], b[0].store_f32(front));
        assert!((rear_mean[p] as f64 - mean[p]).abs() <= mean[p].abs() * f32::EPSILON as f64 / 2.0);
    }
    // The strip-wise certificate equals the whole-image evaluation of the
    // same layers (the front in f64).
    let mut exact = tl.clone();
    exact[0] = (0..w * h).map(|p| b[0].clamp(t[p] - mean[p])).collect();
    let (j, opt, gap) = solver::problem::evaluate(&op, &t, &b, &exact);
    // J = (sum a (Ha - 2b) + V sum A*^2) / (V N) cancels terms about 1e4
    // times J at this optimum, so the strips' summation order moves it by
    // about 1e-11 relative.
    assert!(
        (tinfo.objective / j - 1.0).abs() < 1e-9,
        "{} vs {j}",
        tinfo.objective
    );
    assert!((tinfo.optimality - opt).abs() <= 1e-12 * opt.max(1e-12));
    let (tg, g) = (tinfo.gap.unwrap(), gap.unwrap());
    assert!(
        (tg - g).abs() <= 1e-10 * g.abs().max(1e-15),
        "gap {tg} vs {g}"
    );
    // Without the Schwarz pass, and with a halo of 4 px, the seams show,
    // and the measure sees them.
    let thin = TilePlan {
        halo_px: 4,
        blend_px: 4,
        passes: 0,
        ..plan
    };
    let tl4 = tiled::solve(&d, &op, &t, &p, &thin, &mut |_, _| {}, &mut |_| {}).unwrap();
    let diff4 = max_view_diff(&widen(&tl4.layers));
    eprintln!("thin halo: max view difference {diff4:.3e}");
    assert!(diff4 > 1e-2, "thin halo: {diff4:.3e}");
}

/// The strip-wise front and certificate of stored (f32) layers equal the
/// whole-image definitions for any strip height, rings included (3 layers,
/// strips thinner and thicker than the ring, one strip for the whole).
#[test]
fn strip_certificate_matches_the_whole_image() {
    use l3d_hdr::solver::strips;
    let d = display("paper-hdr-3", DisplayOverrides::default());
    let (w, h) = (61, 97);
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    let t = test_target(w, h, lo, hi, 21);
    // Rear layers anywhere in their bounds, some at them, stored as f32.
    let rear32: Vec<Vec<f32>> = (1..b.len())
        .map(|k| {
            test_target(w, h, b[k].lo - 0.3, b[k].hi + 0.3, 30 + k as u64)
                .iter()
                .map(|&v| b[k].clamp(v) as f32)
                .collect()
        })
        .collect();
    let rear: Vec<Vec<f64>> = rear32
        .iter()
        .map(|r| r.iter().map(|&v| v as f64).collect())
        .collect();
    let op = NormalOperator::new(Geometry::new(&d, w, h));
    let mean = op.rear_view_mean(&rear);
    let mut layers = vec![(0..w * h)
        .map(|p| b[0].clamp(t[p] - mean[p]))
        .collect::<Vec<f64>>()];
    layers.extend(rear.iter().cloned());
    let (j, opt, gap) = solver::problem::evaluate(&op, &t, &b, &layers);
    let gap = gap.unwrap();
    assert!(gap > 0.0 && opt > 0.0, "a point away from the optimum");
    let refs: Vec<&[f32]> = rear32.iter().map(|r| r.as_slice()).collect();
    let ring = strips::ring_rows(&op.geometry);
    for rows in [1, 5, ring, 2 * ring + 3, h] {
        let s = strips::front_and_certificate(&d, w, h, &t, &refs, &b, rows);
        assert!(
            (s.objective / j - 1.0).abs() < 1e-12,
            "{rows} rows: J {} vs {j}",
            s.objective
        );
        assert!(
            (s.optimality - opt).abs() <= 1e-12 * opt,
            "{rows} rows: optimality"
        );
        let sg = s.gap.unwrap();
        assert!(
            (sg / gap - 1.0).abs() < 1e-10,
            "{rows} rows: gap {sg} vs {gap}"
        );
        for p in 0..w * h {
            assert_eq!(
                s.front[p],
                b[0].store_f32(layers[0][p]),
                "{rows} rows: front at {p}"
            );
            assert_eq!(s.rear_mean[p], mean[p] as f32, "{rows} rows: mean at {p}");
        }
    }
}

/// The solver's reported certificate is that of the layers it returns: J
/// and the optimality measure equal the block-by-block evaluation of those
/// layers (FISTA measures its final point in one more fused sweep; L-BFGS
/// with the evaluator), and its gap is no larger than theirs (it may be
/// the smaller bound carried from the last evaluated point), early in the
/// run and at the default stop, with pixels held and without.
#[test]
fn reported_certificate_is_that_of_the_returned_layers() {
    let SmallCone { b, t, op, .. } = small_cone(61, 47, 4);
    let np = t.len();
    for (method, limit) in [
        (solver::Method::Fista, 3),
        (solver::Method::Fista, 20_000),
        (solver::Method::Lbfgs, 4),
    ] {
        let params = SolverParams {
            method,
            max_iterations: limit,
            ..Default::default()
        };
        let (layers, info) =
            solver::tomographic::solve(&op, &t, &b, &params, None, &mut |_| {}).unwrap();
        let (j, opt, gap) = solver::problem::evaluate(&op, &t, &b, &layers);
        let gap = gap.unwrap();
        let what = format!("{method:?}, at most {limit} iterations");
        assert!(info.iterations <= limit, "{what}");
        // J's formula cancels terms far larger than J, so two summation
        // orders differ in the last digits.
        assert!(
            (info.objective / j - 1.0).abs() < 1e-10,
            "{what}: {} vs {j}",
            info.objective
        );
        // The evaluator also measures the front, whose gradient is zero
        // to rounding where it is free.
        assert!(
            (info.optimality - opt).abs() <= 1e-12,
            "{what}: {} vs {opt}",
            info.optimality
        );
        let reported = info.gap.unwrap();
        assert!(
            reported >= 0.0 && reported <= gap * (1.0 + 1e-9) + 1e-18,
            "{what}: {reported} vs {gap}"
        );
        if limit == 3 {
            // Far from the optimum the gap is large: the comparison has
            // something to compare.
            assert!(gap > 1e-3 * j, "{what}: gap {gap} J {j}");
        }
    }
    // Held pixels (a tile's surroundings) are left out of both measures.
    let start: Vec<Vec<f64>> = (1..b.len())
        .map(|k| t.iter().map(|&v| b[k].clamp(v / 3.0)).collect())
        .collect();
    let held: Vec<Vec<bool>> = (1..b.len())
        .map(|k| (0..np).map(|p| (p + k) % 4 == 0).collect())
        .collect();
    let params = SolverParams {
        max_iterations: 5,
        ..Default::default()
    };
    let (layers, info) = solver::tomographic::solve_with_fixed(
        &op,
        &t,
        &b,
        &params,
        Some(start),
        Some(&held),
        &mut |_| {},
    )
    .unwrap();
    let (j, _, _) = solver::problem::evaluate(&op, &t, &b, &layers);
    assert!((info.objective / j - 1.0).abs() < 1e-10);
    // The free pixels' measure, by hand from the evaluator's gradient.
    let nv = op.geometry.num_views() as f64;
    let mut opt = 0.0f64;
    for k in 1..b.len() {
        let mut ha = vec![0.0; np];
        for (l, a) in layers.iter().enumerate() {
            op.h[k][l].mul_add(a, &mut ha);
        }
        let bk = op.fsum_t[k].apply(&t);
        for p in (0..np).filter(|&p| !held[k - 1][p]) {
            let g = 2.0 / nv * (ha[p] - bk[p]);
            let a = layers[k][p];
            opt = opt.max((a - b[k].clamp(a - g)).abs());
        }
    }
    assert!(
        opt > 0.0 && (info.optimality - opt).abs() <= 1e-12,
        "{} vs {opt}",
        info.optimality
    );
}

/// A step gain beyond the momentum's stable range (1.95 > 4/3) makes
/// FISTA oscillate on a two-layer stack, whose metric is tight where the
/// front layer clamps: without the stall rule this solve ends after 5000
/// iterations 29 % above the optimum. The rule drops the gain to 1 and the
/// solve ends certified at the default gain's optimum.
#[test]
fn an_unstable_step_gain_recovers_through_the_stall_rule() {
    let d = display(
        "paper-hdr-3",
        DisplayOverrides {
            layers: Some(2),
            ..Default::default()
        },
    );
    let (w, h) = (512, 512);
    let g = Geometry::new(&d, w, h);
    let b = bounds(&d);
    // The benchmark's synthetic frame (benches/scale.rs), its luminance
    // at the 99th-percentile peak: dark regions clamp the front layer.
    let y: Vec<f64> = (0..w * h)
        .map(|p| {
            let (x, yy) = ((p % w) as f64 / w as f64, (p / w) as f64 / h as f64);
            let base = 0.02 + 0.4 * (0.5 + 0.5 * (9.0 * x).sin() * (7.0 * yy).cos()).powi(2);
            let tex = 0.05 * ((97.0 * x).sin() * (61.0 * yy).sin());
            let spot =
                ((x * 12.0).fract() - 0.5).abs() < 0.03 && ((yy * 6.0).fract() - 0.5).abs() < 0.05;
            (base + tex).max(0.001) + if spot { 20.0 } else { 0.0 }
        })
        .collect();
    let t = l3d_hdr::target::build(
        &y,
        w,
        h,
        &d,
        l3d_hdr::target::PeakRule::Percentile { percentile: 99.0 },
    )
    .unwrap()
    .absorbance;
    let op = NormalOperator::new(g);
    let run = |gain: f64| {
        // From the cold start, where the unstable gain stalls (a coarse
        // start lands close enough that it may never stall).
        let params = SolverParams {
            step_gain: gain,
            max_iterations: 5000,
            coarse_start: false,
            ..Default::default()
        };
        solver::solve(&op, &t, &b, &params, None, &mut |_| {})
            .unwrap()
            .1
    };
    let good = run(solver::params::DEFAULT_STEP_GAIN);
    let wild = run(1.95);
    assert!(good.converged && wild.converged, "{good:?} {wild:?}");
    assert!(wild.iterations > good.iterations, "{wild:?}");
    let tol = SolverParams::default().gap_tolerance;
    assert!((wild.objective - good.objective).abs() <= 2.0 * tol * good.objective);
}

/// For three layers the default metric, each pixel's 2x2 block of the
/// rear Hessian scaled to majorise it, proves the 0.1 % in fewer
/// iterations than the row sums, and both certificates bracket the same
/// optimum: each `J - gap` is a lower bound below the other's `J`.
#[test]
fn the_block_metric_proves_sooner_than_the_row_sums() {
    use l3d_hdr::solver::metric::StepMetric;
    let d = display("paper-hdr-3", DisplayOverrides::default());
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    for (w, h, seed) in [(96, 64, 5), (64, 80, 9)] {
        let t = test_target(w, h, lo, hi, seed);
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let run = |metric| {
            let p = SolverParams {
                coarse_start: false,
                metric,
                ..Default::default()
            };
            solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap().1
        };
        let (blocks, rows) = (run(StepMetric::Blocks), run(StepMetric::RowSums));
        assert!(blocks.converged && rows.converged, "{blocks:?} {rows:?}");
        let (gb, gr) = (blocks.gap.unwrap(), rows.gap.unwrap());
        assert!(
            blocks.objective - gb <= rows.objective,
            "{blocks:?} {rows:?}"
        );
        assert!(
            rows.objective - gr <= blocks.objective,
            "{blocks:?} {rows:?}"
        );
        eprintln!(
            "{w}x{h}: blocks {} row sums {}",
            blocks.iterations, rows.iterations
        );
        assert!(
            blocks.iterations * 100 <= rows.iterations * 85,
            "{w}x{h}: blocks {} row sums {}",
            blocks.iterations,
            rows.iterations
        );
    }
}

/// For two layers close together (`dual-lcd`: 0.2 px of parallax at the
/// cone's edge) the default metric steps rear pixels behind a free front
/// by the parallax's curvature alone, about 20 times further than the row
/// sums: it proves the stop in at most a third of the row sums'
/// iterations, and both certificates bracket the same optimum.
#[test]
fn the_front_aware_metric_proves_two_close_layers_sooner() {
    use l3d_hdr::solver::metric::StepMetric;
    let d = display("dual-lcd", DisplayOverrides::default());
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    for (w, h, seed) in [(96, 64, 5), (128, 96, 9)] {
        let t = test_target(w, h, lo, hi, seed);
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let run = |metric| {
            let p = SolverParams {
                coarse_start: false,
                metric,
                ..Default::default()
            };
            solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap().1
        };
        let (front, rows) = (run(StepMetric::Blocks), run(StepMetric::RowSums));
        assert!(front.converged && rows.converged, "{front:?} {rows:?}");
        let (gf, gr) = (front.gap.unwrap(), rows.gap.unwrap());
        assert!(front.objective - gf <= rows.objective, "{front:?} {rows:?}");
        assert!(rows.objective - gr <= front.objective, "{front:?} {rows:?}");
        eprintln!(
            "{w}x{h}: front-aware {} row sums {}",
            front.iterations, rows.iterations
        );
        assert!(
            front.iterations * 3 <= rows.iterations,
            "{w}x{h}: front-aware {} row sums {}",
            front.iterations,
            rows.iterations
        );
    }
}

/// Mixed precision (the default) sweeps in `f32` until its estimates
/// meet the stop, then proves it in `f64`: the same optimum as `f64`
/// sweeps throughout (each certificate's lower bound below the other's
/// `J`), a certificate that is the returned layers' own in `f64` (the
/// block-by-block evaluator's), and most iterations in `f32`.
#[test]
fn mixed_precision_proves_the_optimum_that_f64_sweeps_prove() {
    let d = display("paper-hdr-3", DisplayOverrides::default());
    let b = bounds(&d);
    let (lo, hi) = range(&b);
    for (w, h, seed, coarse_start) in [(96, 64, 5, false), (160, 128, 7, true)] {
        let t = test_target(w, h, lo, hi, seed);
        let op = NormalOperator::new(Geometry::new(&d, w, h));
        let run = |precision| {
            let p = SolverParams {
                coarse_start,
                precision,
                ..Default::default()
            };
            solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap()
        };
        let (mixed_layers, mixed) = run(solver::Precision::Mixed);
        let (_, double) = run(solver::Precision::Double);
        let what = format!("{w}x{h}: mixed {mixed:?} double {double:?}");
        assert!(mixed.converged && double.converged, "{what}");
        let tol = SolverParams::default().gap_tolerance;
        assert!(mixed.relative_gap.unwrap() <= tol, "{what}");
        let (gm, gd) = (mixed.gap.unwrap(), double.gap.unwrap());
        assert!(mixed.objective - gm <= double.objective, "{what}");
        assert!(double.objective - gd <= mixed.objective, "{what}");
        // The proof is f64's: the evaluator's J and gap at the layers.
        let (j, _, gap) = solver::problem::evaluate(&op, &t, &b, &mixed_layers);
        assert!((mixed.objective / j - 1.0).abs() < 1e-10, "{what}");
        assert!(gm <= gap.unwrap() * (1.0 + 1e-9) + 1e-18, "{what}");
        assert!(
            SolverParams::default()
                .gap_rule()
                .certifies(j, gap.unwrap().min(gm)),
            "{what}"
        );
        let single = mixed.single_precision_iterations.unwrap();
        eprintln!(
            "{w}x{h}: mixed {} ({single} in f32), f64 {}",
            mixed.iterations, double.iterations
        );
        assert_eq!(double.single_precision_iterations, Some(0), "{what}");
        assert!(
            single * 10 >= mixed.iterations * 8 && single < mixed.iterations,
            "{what}"
        );
        // f32's rounding costs the proof a few iterations at most.
        assert!(
            mixed.iterations <= double.iterations + double.iterations / 10 + 3,
            "{what}"
        );
    }
}
