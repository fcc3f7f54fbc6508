//! The account of the solver's proving iterations in `docs/solver.md`
//! (benches/slow_modes.py, "What sets the iteration count"), on the
//! bundled interior sample at 64x32 with the default 3-layer preset: the
//! error left early is the rear combination `e1 = -(d2/d1) e2`, and in the
//! free-front Hessian's interior symbol that combination's eigenvalue grows
//! 16x per octave (fourth order) where the other grows 4x.

mod common;

use assert_cmd::Command;
use std::path::Path;

/// The bundled interior sample at 64x32 with the default 3-layer preset
/// (`--downsample 16 --peak-percentile 99`), dumped for the Python scripts.
fn interior_dump_64x32(dir: &Path) -> std::path::PathBuf {
    let prob = dir.join("problem.json");
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .arg("decompose")
        .arg(common::root().join("samples/interior.exr"))
        .arg("-o")
        .arg(dir.join("out"))
        .args(["-q", "--downsample", "16", "--peak-percentile", "99"])
        .arg("--dump-problem")
        .arg(&prob)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    prob
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn early_error_is_the_parallax_cancelling_rear_combination() {
    let d = tempfile::tempdir().unwrap();
    let prob = interior_dump_64x32(d.path());
    let text = common::python_at(
        "benches/slow_modes.py",
        &[
            &prob,
            Path::new("--iterations"),
            Path::new("20"),
            Path::new("--long"),
            Path::new("1500"),
        ],
    );
    eprintln!("{text}");
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let f = |k: &str| r[k].as_f64().unwrap();
    let depth_ratio = f("depth_ratio_d2_d1");
    assert!((depth_ratio - 2.0).abs() < 1e-9, "{depth_ratio}");
    // Early on the gap is far above the true excess.
    assert!(
        f("excess") > 0.0 && f("gap_bound") > 10.0 * f("excess"),
        "{text}"
    );
    // The error is the combination that cancels first-order parallax.
    assert!(f("corr_e1_e2") < -0.98, "{text}");
    let ratio = f("norm_ratio_e1_e2") / depth_ratio;
    assert!((ratio - 1.0).abs() < 0.1, "{text}");
    // Its curvature: 16x per octave at the lowest frequencies, against 4x
    // for the other eigenvalue.
    let sym = r["symbol_along_x"].as_array().unwrap();
    let eig = |i: usize, k: usize| sym[i]["eigenvalues"][k].as_f64().unwrap();
    let (weak, strong) = (eig(1, 0) / eig(0, 0), eig(1, 1) / eig(0, 1));
    assert!(
        (weak / 16.0 - 1.0).abs() < 0.1,
        "weak eigenvalue per octave {weak}"
    );
    assert!(
        (strong / 4.0 - 1.0).abs() < 0.1,
        "strong eigenvalue per octave {strong}"
    );
    let v = sym[0]["weak_ratio_e1_e2"].as_f64().unwrap();
    assert!(
        (v / -depth_ratio - 1.0).abs() < 0.01,
        "weak eigenvector ratio {v}"
    );
}

/// `benches/two_grid.py` and `benches/two_grid_inexact.py` (`docs/solver.md`,
/// "Galerkin coarse corrections"), on the same 64x32 dump: smoothing steps of
/// the solver's FISTA alternated with an exact, truncated Galerkin coarse
/// correction (bilinear, factor 2) prove 0.1 % with fewer fine-level
/// evaluations than FISTA alone, every evaluation counted.
#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn a_galerkin_two_grid_cycle_proves_with_fewer_fine_evaluations_than_fista() {
    let d = tempfile::tempdir().unwrap();
    let prob = interior_dump_64x32(d.path());
    let lines = |text: &str| -> Vec<serde_json::Value> {
        text.lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    };
    let args = |a: &[&str]| -> Vec<std::path::PathBuf> {
        std::iter::once(prob.clone())
            .chain(a.iter().map(std::path::PathBuf::from))
            .collect()
    };
    let run = |script: &str, a: &[&str]| {
        let a = args(a);
        let refs: Vec<&Path> = a.iter().map(|p| p.as_path()).collect();
        lines(&common::python_at(script, &refs))
    };
    let plain = run(
        "benches/two_grid.py",
        &[
            "cycle",
            "--long",
            "1500",
            "--kinds",
            "linear",
            "--factors",
            "2",
            "--nus",
            "5",
            "--smoothers",
            "fista",
        ],
    );
    let fista = plain
        .iter()
        .find(|r| r["method"] == "fista")
        .and_then(|r| r["iterations_to_proof"].as_f64())
        .expect("FISTA's iterations to the proof");
    let cycles = run(
        "benches/two_grid_inexact.py",
        &[
            "run",
            "--kinds",
            "linear",
            "--nus",
            "5",
            "--solvers",
            "",
            "--exact",
        ],
    );
    let exact = cycles
        .iter()
        .find(|r| r["solver"] == "exact")
        .expect("the exact two-grid run");
    assert!(exact["cycles"].as_f64().is_some(), "not proved: {exact}");
    let cost = exact["cost"].as_f64().unwrap();
    assert!(fista > 20.0, "FISTA proves at {fista}");
    assert!(cost < 0.75 * fista, "two-grid {cost} against FISTA {fista}");
}

/// `benches/aggregated_bound.py` (`docs/solver.md`, "Bounds away from the
/// iterate"): every bound it combines from the iterates' linearisations
/// stays below `J*`, and the bundle of the last 20, which holds the
/// current point's own linearisation, proves no later than the gap.
#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn combined_linearisations_bound_the_optimum_and_prove_no_later_than_the_gap() {
    let d = tempfile::tempdir().unwrap();
    let prob = interior_dump_64x32(d.path());
    let args = [
        "--long",
        "1500",
        "--bundle-every",
        "1",
        "--max-iterations",
        "300",
    ];
    let mut all: Vec<&Path> = vec![&prob];
    all.extend(args.iter().map(Path::new));
    let text = common::python_at("benches/aggregated_bound.py", &all);
    eprintln!("{text}");
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let largest = r["largest bound over J*"].as_object().unwrap();
    assert!(largest.len() >= 5, "{text}");
    for (name, v) in largest {
        let v = v.as_f64().unwrap();
        assert!(v > 0.5 && v <= 1.0 + 1e-9, "{name}: {v}");
    }
    let proved = |k: &str| r["proved at"][k].as_u64();
    let (gap, bundle) = (proved("gap").unwrap(), proved("bundle").unwrap());
    assert!(bundle <= gap, "{text}");
    let truth = r["true excess below tol after"].as_u64().unwrap();
    assert!(truth < gap, "{text}");
}

/// `benches/galerkin_cost.py` (`docs/solver.md`, "Galerkin coarse
/// corrections"): the level-1 matrix it forms without the reduced Hessian
/// is the one `two_grid_inexact.py` forms through it; a level-1 row couples
/// a node with dozens of others, so that assembling the level costs more
/// multiply-adds per fine pixel than three of the solver's sweeps; and a
/// cycle is re-priced from the level's own printed figures.
#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn a_galerkin_level_costs_several_sweeps_to_assemble() {
    let d = tempfile::tempdir().unwrap();
    let prob = interior_dump_64x32(d.path());
    let log = d.path().join("cycles.log");
    std::fs::write(
        &log,
        r#"{"size": "64x32", "spec": "vc-bsgs:1:4:1:restart", "cycles": 3, "fine_evals": 10, "corr": 2, "coarse_mv_per_level": [0, 5, 5, 0], "cost_asm": 0}"#,
    )
    .unwrap();
    let args = [
        prob.as_path(),
        Path::new("--iterate"),
        Path::new("20"),
        Path::new("--repeat"),
        Path::new("3"),
        Path::new("--check"),
        Path::new("--cycles"),
        log.as_path(),
    ];
    let text = common::python_at("benches/galerkin_cost.py", &args);
    eprintln!("{text}");
    let lines: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert_eq!(lines.len(), 2, "{text}");
    let (cost, cycle) = (&lines[0], &lines[1]);
    let diff = cost["level1_routes_max_rel_diff"].as_f64().unwrap();
    assert!(diff < 1e-9, "{diff}");
    let sweep = cost["sweep_madds_per_px"].as_f64().unwrap();
    let levels = cost["levels"].as_array().unwrap();
    let f = |l: usize, k: &str| levels[l][k].as_f64().unwrap();
    assert!(f(0, "nnz_per_row") > 50.0, "{text}");
    assert!(f(0, "assembly_madds_per_px") > 3.0 * sweep, "{text}");
    for l in 1..levels.len() {
        assert!(f(l, "unknowns") < f(l - 1, "unknowns"), "{text}");
    }
    let assembly: f64 = (0..levels.len())
        .map(|l| f(l, "assembly_madds_per_px"))
        .sum();
    let want = 10.0
        + (5.0 * f(0, "product_madds_per_px")
            + 5.0 * f(1, "product_madds_per_px")
            + 2.0 * assembly)
            / sweep;
    let got = cycle["cost_in_sweeps_by_madds"].as_f64().unwrap();
    assert!((got - want).abs() < 0.1, "{got} against {want}");
}
