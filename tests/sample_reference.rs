//! The bundled 1024x512 sample, default preset, downsampled to sizes
//! scipy can handle: the report's objective matches the independent
//! reference optimum (tests/reference/solver_reference.py) to 1e-4.

mod common;

use assert_cmd::Command;
use std::path::Path;

fn run(downsample: &str, extra: &[&str], methods: &str) {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let prob = d.path().join("problem.json");
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .arg("decompose")
        .arg(common::root().join("samples/studio.exr"))
        .arg("-o")
        .arg(&out)
        .args(["-q", "--downsample", downsample, "--dump-problem"])
        .arg(&prob)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let ours = report["objective"].as_f64().unwrap();
    assert!(report["solver"]["converged"].as_bool().unwrap());
    let res = d.path().join("ref.json");
    common::python(
        "solver_reference.py",
        &[
            &prob,
            Path::new("--methods"),
            Path::new(methods),
            Path::new("--out"),
            &res,
        ],
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&res).unwrap()).unwrap();
    for m in methods.split(',') {
        let j = r[format!("{m}_objective")].as_f64().unwrap();
        let rel = (ours - j) / j;
        eprintln!(
            "studio /{downsample} {extra:?}: ours {ours:.9e} {m} {j:.9e} rel {rel:.2e} ({:.1} s)",
            r[format!("{m}_time_s")]
        );
        assert!(rel.abs() <= 1e-4, "{m}: {ours} vs {j}");
    }
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn default_preset_matches_trf_at_32x16() {
    run("32", &[], "trf,lbfgsb");
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn default_preset_matches_lbfgsb_at_64x32() {
    run("16", &[], "lbfgsb");
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn median_peak_matches_trf_and_lbfgsb_at_32x16() {
    // A peak at the median leaves half the image inside the range: a
    // harder problem with many free pixels.
    run("32", &["--peak-percentile", "50"], "trf,lbfgsb");
}
