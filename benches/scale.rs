//! Solver-at-scale benchmark (issue "Solver at scale"): prints the table of
//! size, layers, views, wall time, solve time, iterations, objective,
//! optimality and peak RSS for end-to-end `decompose` runs on synthetic HDR
//! images, and optionally the side-by-side run against scipy.
//!
//!     cargo bench --bench scale                 # the scaling table
//!     cargo bench --bench scale -- --scipy      # also trf / L-BFGS-B side by side
//!     cargo bench --bench scale -- --4k         # include 3840x2160
//!
//! Each case runs in a child process (this binary with `--case`), so that
//! its peak RSS (`VmHWM`) is its own. Under `cargo test` (no `--bench`
//! argument) it runs one small case as a smoke test.

use l3d_hdr::display::DisplayOverrides;
use l3d_hdr::pipeline::{self, DecomposeConfig, DisplaySource};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// A synthetic HDR frame: smooth gradients, texture, and small bright
/// sources (the statistics that make real captures hard).
fn synthetic_exr(path: &Path, w: usize, h: usize) {
    use exr::prelude::*;
    let mut r = Vec::with_capacity(w * h);
    let mut g = Vec::with_capacity(w * h);
    let mut b = Vec::with_capacity(w * h);
    for p in 0..w * h {
        let (x, y) = ((p % w) as f32 / w as f32, (p / w) as f32 / h as f32);
        let base = 0.02 + 0.4 * (0.5 + 0.5 * (9.0 * x).sin() * (7.0 * y).cos()).powi(2);
        let tex = 0.05 * ((97.0 * x).sin() * (61.0 * y).sin());
        let spot =
            if ((x * 12.0).fract() - 0.5).abs() < 0.03 && ((y * 6.0).fract() - 0.5).abs() < 0.05 {
                20.0
            } else {
                0.0
            };
        let v = (base + tex).max(0.001) + spot;
        r.push(v * (0.9 + 0.2 * x));
        g.push(v);
        b.push(v * (1.1 - 0.2 * y));
    }
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(smallvec::smallvec![
            AnyChannel::new("R", FlatSamples::F32(r)),
            AnyChannel::new("G", FlatSamples::F32(g)),
            AnyChannel::new("B", FlatSamples::F32(b)),
        ]),
    );
    Image::from_layer(layer).write().to_file(path).unwrap();
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .unwrap_or(f64::NAN)
        / 1024.0
}

/// Run one case in this process and print one result line.
fn run_case(
    w: usize,
    h: usize,
    layers: usize,
    views: usize,
    tol: f64,
    preset: &str,
    method: l3d_hdr::solver::Method,
) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.exr");
    synthetic_exr(&input, w, h);
    let cfg = DecomposeConfig {
        input,
        output_dir: dir.path().join("out"),
        display: DisplaySource::Preset(preset.into()),
        overrides: DisplayOverrides {
            layers: Some(layers),
            views_per_axis: Some(views),
            ..Default::default()
        },
        peak: l3d_hdr::target::PeakRule::Percentile { percentile: 99.0 },
        solver: l3d_hdr::solver::SolverParams {
            tolerance: tol,
            method,
            ..Default::default()
        },
        ..Default::default()
    };
    let t = Instant::now();
    let out = pipeline::decompose(&cfg, &mut |_| {}).unwrap();
    let wall = t.elapsed().as_secs_f64();
    let r = &out.report;
    // For LED displays the optimality is the larger of the layers' and
    // the LEDs' measures.
    let opt = r.optimality.max(r.solver.led_optimality.unwrap_or(0.0));
    println!(
        "RESULT {w} {h} {layers} {views} {wall:.3} {:.3} {} {:.9e} {:.3e} {:.1}",
        r.timings_s["solve"],
        r.solver.iterations,
        r.objective,
        opt,
        peak_rss_mib()
    );
}

fn child(exe: &Path, args: &[String]) -> Option<Vec<String>> {
    let o = Command::new(exe).arg("--case").args(args).output().ok()?;
    let s = String::from_utf8_lossy(&o.stdout);
    s.lines().find_map(|l| {
        l.strip_prefix("RESULT ")
            .map(|r| r.split_whitespace().map(String::from).collect())
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--case") {
        let v: Vec<f64> = args[i + 1..i + 6]
            .iter()
            .map(|a| a.parse().unwrap())
            .collect();
        let method = match args[i + 7].as_str() {
            "lbfgs" => l3d_hdr::solver::Method::Lbfgs,
            _ => l3d_hdr::solver::Method::Fista,
        };
        run_case(
            v[0] as usize,
            v[1] as usize,
            v[2] as usize,
            v[3] as usize,
            v[4],
            &args[i + 6],
            method,
        );
        return;
    }
    let exe = PathBuf::from(&args[0]);
    let bench = args.iter().any(|a| a == "--bench");
    let mut cases: Vec<(usize, usize, usize, usize, &str, &str)> = Vec::new();
    let p3 = "paper-hdr-3";
    if !bench {
        cases.push((64, 48, 3, 7, p3, "fista"));
        cases.push((64, 48, 1, 7, "led-lcd", "fista"));
    } else {
        for (w, h) in [(512, 512), (1024, 1024), (1920, 1080)] {
            cases.push((w, h, 3, 7, p3, "fista"));
        }
        if args.iter().any(|a| a == "--4k") {
            cases.push((3840, 2160, 3, 7, p3, "fista"));
        }
        for layers in [1, 2, 4, 5] {
            cases.push((512, 512, layers, 7, p3, "fista"));
        }
        for views in [3, 11, 15] {
            cases.push((512, 512, 3, views, p3, "fista"));
        }
        cases.push((512, 512, 3, 7, p3, "lbfgs"));
        cases.push((512, 512, 2, 7, p3, "lbfgs"));
        cases.push((512, 512, 1, 7, "led-lcd", "fista"));
        cases.push((1024, 1024, 1, 7, "led-lcd", "fista"));
        cases.push((512, 512, 2, 7, "led-lcd", "fista"));
    }
    let tol = 1e-5;
    println!("| display | method | size | layers | views | wall (s) | solve (s) | iterations | objective | optimality | peak RSS (MiB) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (w, h, l, v, preset, method) in cases {
        let a = vec![
            w.to_string(),
            h.to_string(),
            l.to_string(),
            v.to_string(),
            tol.to_string(),
            preset.to_string(),
            method.to_string(),
        ];
        // LED displays solve the LEDs by L-BFGS whatever the method.
        let method = if preset == "led-lcd" {
            "lbfgs (LEDs)"
        } else {
            method
        };
        match child(&exe, &a) {
            Some(r) => println!(
                "| {preset} | {method} | {}x{} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9]
            ),
            None => {
                eprintln!("case {w}x{h} {l} layers {v} views failed");
                std::process::exit(1);
            }
        }
    }
    if !bench {
        println!("bench smoke: ok (run `cargo bench --bench scale` for the table)");
    }
    if args.iter().any(|a| a == "--scipy") {
        scipy_side_by_side();
    }
}

/// The comparison problems: 2 layers 6 mm apart, 0.149 mm pixels,
/// 3.3:1 each, 7x7 views over 10 degrees; trf at 64x64, L-BFGS-B at 256x256.
fn scipy_side_by_side() {
    use l3d_hdr::display::DisplayFile;
    use l3d_hdr::model::Geometry;
    use l3d_hdr::projector::NormalOperator;
    use l3d_hdr::solver::{self, Bounds, SolverParams};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    println!("\n| problem | method | wall (s) | objective | speed-up |");
    println!("|---|---|---|---|---|");
    for (n, method) in [(64usize, "trf"), (256usize, "lbfgsb")] {
        let d = DisplayFile::preset("paper-hdr-2")
            .unwrap()
            .resolve(&DisplayOverrides {
                gap_mm: Some(6.0),
                spacer_index: Some(1.0),
                ..Default::default()
            })
            .unwrap();
        let b: Vec<Bounds> = d
            .layers
            .iter()
            .map(|l| {
                let (lo, hi) = l.absorbance_bounds();
                Bounds { lo, hi }
            })
            .collect();
        let (lo, hi) = (b[0].lo + b[1].lo, b[0].hi + b[1].hi);
        let t: Vec<f64> = (0..n * n)
            .map(|p| {
                let (x, y) = ((p % n) as f64 / n as f64, (p / n) as f64 / n as f64);
                lo + (hi - lo)
                    * (0.5
                        + 0.45 * (8.0 * x).sin() * (5.0 * y).cos()
                        + if (x - 0.5).abs() < 0.08 { 0.3 } else { 0.0 })
                    .clamp(0.0, 1.0)
            })
            .collect();
        let start = Instant::now();
        let op = NormalOperator::new(Geometry::new(&d, n, n));
        let (_, info) =
            solver::solve(&op, &t, &b, &SolverParams::default(), None, &mut |_| {}).unwrap();
        let ours = start.elapsed().as_secs_f64();
        let dir = tempfile::tempdir().unwrap();
        let prob = dir.path().join("p.json");
        let dump = l3d_hdr::pipeline::ProblemDump::new(&d, n, n, t, info.objective);
        std::fs::write(&prob, serde_json::to_string(&dump).unwrap()).unwrap();
        let res = dir.path().join("r.json");
        let st = Command::new("python3")
            .arg(root.join("tests/reference/solver_reference.py"))
            .arg(&prob)
            .args(["--methods", method, "--out"])
            .arg(&res)
            .output()
            .unwrap();
        if !st.status.success() {
            eprintln!("scipy failed: {}", String::from_utf8_lossy(&st.stderr));
            continue;
        }
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&res).unwrap()).unwrap();
        let ts = r[format!("{method}_time_s")].as_f64().unwrap();
        let js = r[format!("{method}_objective")].as_f64().unwrap();
        println!(
            "| {n}x{n}, 2 layers | l3d-hdr | {ours:.3} | {:.9e} | |",
            info.objective
        );
        println!(
            "| {n}x{n}, 2 layers | scipy {method} | {ts:.3} | {js:.9e} | {:.0}x |",
            ts / ours
        );
    }
}
