//! Solver-at-scale benchmark: prints the table of
//! size, layers, views, wall time, solve time, iterations, objective,
//! optimality and peak RSS for end-to-end `decompose` runs on synthetic HDR
//! images, and optionally the side-by-side run against scipy.
//!
//!     cargo bench --bench scale                 # the scaling table
//!     cargo bench --bench scale -- --scipy      # also trf / L-BFGS-B side by side
//!     cargo bench --bench scale -- --4k         # include 3840x2160
//!     cargo bench --bench scale -- --tiles      # tiled solves: seams, memory
//!     cargo bench --bench scale -- --huge [N] [MAXIT]  # an N x N print (16384)
//!                                               # under the default budget
//!     cargo bench --bench scale -- --roofline   # the machine's bandwidth and
//!                                               # FMA rate against the sweep's
//!     cargo bench --bench scale -- --stream [N] [PRESET MODE]
//!                                               # decompose-stream at 1920x1080:
//!                                               # frames/s, time per step
//!     cargo bench --bench scale -- --make-pan DIR [N] [PX]
//!                                               # the stream's pan as N EXR frames
//!                                               # of 1920x1080, DIR/pan.%04d.exr,
//!                                               # for decompose-sequence
//!
//! Each case runs in a child process (this binary with `--case`), so that
//! its peak RSS (`VmHWM`) is its own. Under `cargo test` (no `--bench`
//! argument) it runs one small case as a smoke test.

use l3d_hdr::display::DisplayOverrides;
use l3d_hdr::pipeline;
use l3d_hdr::{DecomposeConfig, DisplaySource};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[path = "../tests/common/bench_frame.rs"]
mod bench_frame;
use bench_frame::synthetic_pixel;

/// A synthetic HDR frame ([`synthetic_pixel`]).
fn synthetic_exr(path: &Path, w: usize, h: usize) {
    bench_frame::write_exr(path, w, h, exr::prelude::Encoding::FAST_LOSSLESS);
}

/// The same frame as [`synthetic_exr`], streamed to a half-float,
/// ZIP-compressed EXR pixel by pixel (no image-sized buffer: for inputs
/// larger than the job that reads them may hold twice).
fn synthetic_exr_streamed(path: &Path, w: usize, h: usize) {
    use exr::prelude::*;
    let (wf, hf) = (w as f32, h as f32);
    let pixel = move |pos: Vec2<usize>| {
        let [r, g, b] = synthetic_pixel(pos.0 as f32 / wf, pos.1 as f32 / hf);
        (f16::from_f32(r), f16::from_f32(g), f16::from_f32(b))
    };
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        SpecificChannels::rgb(pixel),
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

/// One child-process case, parsed from the arguments after `--case`:
/// `W H LAYERS VIEWS RULE PRESET METHOD [BUDGET_MIB|0] [MAX_ITERATIONS]
/// [INPUT]` (INPUT: an existing EXR of that size instead of a synthetic
/// one),
/// where `RULE` is `default` (the solver's defaults), `gap:F` (the gap rule
/// alone, tolerance F), `gap:F:T` (gap tolerance F and gradient tolerance
/// T, the first met stops) or a number (the gradient rule alone).
struct Case {
    w: usize,
    h: usize,
    layers: usize,
    views: usize,
    tol: Option<f64>,
    gap_tol: f64,
    preset: String,
    method: l3d_hdr::solver::Method,
    /// Start from a coarse solve (the default; `fista-cold` turns it off,
    /// so that a run's iterations are all full-size ones).
    coarse_start: bool,
    /// FISTA's metric (the default; a method with `-rowsums`, such
    /// as `fista-cold-rowsums`, steps in the row sums).
    metric: l3d_hdr::solver::metric::StepMetric,
    /// FISTA's sweeps (the default, mixed; a method with `-f64`, such as
    /// `fista-cold-f64`, runs every sweep in `f64`).
    precision: l3d_hdr::Precision,
    max_memory_mib: Option<u64>,
    max_iterations: Option<usize>,
    input: Option<PathBuf>,
}

impl Case {
    fn parse(a: &[String]) -> Self {
        let num = |i: usize| -> f64 { a[i].parse().expect("case number") };
        let d = l3d_hdr::solver::SolverParams::default();
        let (tol, gap_tol) = match a[4].as_str() {
            "default" => (d.tolerance, d.gap_tolerance),
            r => match r.strip_prefix("gap:") {
                Some(g) => match g.split_once(':') {
                    Some((g, t)) => (Some(t.parse().expect("tolerance")), g.parse().expect("gap")),
                    None => (d.tolerance, g.parse().expect("gap tolerance")),
                },
                None => (Some(num(4)), 0.0),
            },
        };
        Self {
            w: num(0) as usize,
            h: num(1) as usize,
            layers: num(2) as usize,
            views: num(3) as usize,
            tol,
            gap_tol,
            preset: a[5].clone(),
            method: match a[6].as_str() {
                "lbfgs" => l3d_hdr::solver::Method::Lbfgs,
                _ => l3d_hdr::solver::Method::Fista,
            },
            coarse_start: !a[6].starts_with("fista-cold"),
            metric: if a[6].contains("-rowsums") {
                l3d_hdr::solver::metric::StepMetric::RowSums
            } else {
                l3d_hdr::solver::metric::StepMetric::Blocks
            },
            precision: if a[6].contains("-f64") {
                l3d_hdr::Precision::Double
            } else {
                l3d_hdr::Precision::Mixed
            },
            max_memory_mib: a.get(7).and_then(|m| m.parse().ok()).filter(|&m| m > 0),
            max_iterations: a.get(8).and_then(|m| m.parse().ok()),
            input: a.get(9).map(PathBuf::from),
        }
    }
}

/// The bundled captures the bench runs beside its synthetic frames
/// (1024x512 each), relative to the repository.
const SAMPLES: [&str; 2] = ["samples/interior.exr", "samples/studio.exr"];

/// The iteration limit of a bench case.
const DEFAULT_MAX_ITERATIONS: usize = 20_000;

/// A bundled sample's path from the repository root.
fn sample_path(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(rel)
        .to_string_lossy()
        .into_owned()
}

/// Run one case in this process and print one result line.
fn run_case(c: &Case) {
    let Case {
        w,
        h,
        layers,
        views,
        tol,
        gap_tol,
        ref preset,
        method,
        coarse_start,
        metric,
        precision,
        max_memory_mib,
        max_iterations,
        ref input,
    } = *c;
    let preset = preset.as_str();
    let dir = tempfile::tempdir().unwrap();
    let input = match input {
        Some(p) => p.clone(),
        None => {
            let p = dir.path().join("in.exr");
            synthetic_exr(&p, w, h);
            p
        }
    };
    let mut cfg = DecomposeConfig::default();
    cfg.input = input;
    cfg.output_dir = dir.path().join("out");
    cfg.display = DisplaySource::Preset(preset.into());
    cfg.overrides = DisplayOverrides {
        layers: Some(layers),
        views_per_axis: Some(views),
        ..Default::default()
    };
    // The synthetic frame at the 99th percentile; a real capture at the
    // tool's default exposure.
    if c.input.is_none() {
        cfg.peak = l3d_hdr::target::PeakRule::Percentile { percentile: 99.0 };
    }
    cfg.solver = l3d_hdr::solver::SolverParams {
        tolerance: tol,
        gap_tolerance: gap_tol,
        method,
        coarse_start,
        metric,
        precision,
        max_iterations: max_iterations.unwrap_or(DEFAULT_MAX_ITERATIONS),
        ..Default::default()
    };
    cfg.max_memory_mib = max_memory_mib.unwrap_or_else(l3d_hdr::default_max_memory_mib);
    let t = Instant::now();
    // The time between consecutive iterations' reports: one sweep each.
    let mut last: Option<Instant> = None;
    let mut iteration_s = Vec::new();
    let out = pipeline::decompose(&cfg, &mut |p| {
        if let pipeline::Progress::Solver(_) = p {
            let now = Instant::now();
            if let Some(l) = last {
                iteration_s.push((now - l).as_secs_f64());
            }
            last = Some(now);
        }
    })
    .unwrap();
    let wall = t.elapsed().as_secs_f64();
    iteration_s.sort_by(f64::total_cmp);
    let (fastest_s, median_s) = match iteration_s.len() {
        0 => (f64::NAN, f64::NAN),
        n => (iteration_s[0], iteration_s[n / 2]),
    };
    let r = &out.report;
    eprintln!("stages (s): {:?}", r.timings_s);
    // For LED displays the optimality is the larger of the layers' and
    // the LEDs' measures.
    let opt = r.optimality.max(r.solver.led_optimality.unwrap_or(0.0));
    println!(
        "RESULT {w} {h} {layers} {views} {wall:.3} {:.3} {} {:.9e} {:.3e} {:.1} {} {} {} {fastest_s:.6e} {median_s:.6e} {} {} {:.1}",
        r.timings_s["solve"],
        r.solver.iterations,
        r.objective,
        opt,
        peak_rss_mib(),
        r.solver
            .relative_gap
            .map_or("-".to_string(), |g| format!("{g:.2e}")),
        r.solver.tiles.as_ref().map_or(1, |t| t.count),
        cfg.max_memory_mib,
        r.solver.coarse.as_ref().map_or(0, |c| c.iterations),
        r.solver.single_precision_iterations.unwrap_or(0),
        // Every coarse grid's iterations in full-size ones.
        r.solver
            .coarse
            .as_ref()
            .map_or(0.0, |c| c.full_size_equivalent(w * h)),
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

/// Best of `reps` timings of `f`, seconds.
fn best_of(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The machine's limits, measured on every core rayon uses, beside what
/// one iteration of the fused sweep asks of them (3 layers, 7x7 views,
/// `paper-hdr-3`, 1024x512: about 160 multiply-adds and 66 bytes of
/// memory traffic per pixel; `docs/performance.md`, "Cost of one solver
/// iteration").
///
/// - Bandwidth: STREAM's triad `a = b + s c` and a read-only sum over
///   arrays of 32 Mi `f64` (256 MiB each, far past the caches), best of 5;
///   the triad counts 24 bytes per element, as STREAM does (the write
///   allocate makes it 32 in traffic).
/// - FMA rate: 32 independent `f64` multiply-add chains per thread, in
///   registers (eight four-lane vectors), two flops each.
/// - The sweep: the median and the fastest of the single iterations of
///   runs of 201 iterations (no stop, no coarse start), in child
///   processes, on the synthetic frame and on the bundled samples.
fn roofline(exe: &Path) {
    use rayon::prelude::*;
    let n = 32 << 20;
    let threads = rayon::current_num_threads();
    let mut a = vec![0.0f64; n];
    let b: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let c: Vec<f64> = (0..n).map(|i| (n - i) as f64).collect();
    let chunk = n / (8 * threads);
    let triad = best_of(5, || {
        a.par_chunks_mut(chunk)
            .zip(b.par_chunks(chunk))
            .zip(c.par_chunks(chunk))
            .for_each(|((a, b), c)| {
                for ((a, &b), &c) in a.iter_mut().zip(b).zip(c) {
                    *a = b + 3.0 * c;
                }
            })
    });
    let mut total = 0.0;
    let read = best_of(5, || {
        total = b
            .par_chunks(chunk)
            .map(|b| {
                let mut s = [0.0f64; 8];
                for v in b.chunks_exact(8) {
                    for j in 0..8 {
                        s[j] += v[j];
                    }
                }
                s.iter().sum::<f64>()
            })
            .sum::<f64>();
    });
    assert!(total > 0.0 && a[1] == b[1] + 3.0 * c[1]);
    let triad_gb_s = 24.0 * n as f64 / triad / 1e9;
    let read_gb_s = 8.0 * n as f64 / read / 1e9;
    const CHAINS: usize = 32;
    let reps = 50_000_000usize;
    let fma = best_of(3, || {
        let acc: f64 = (0..threads)
            .into_par_iter()
            .map(|t| {
                use wide::f64x4;
                let mut acc = [f64x4::splat(1.0 + t as f64 * 1e-9); CHAINS / 4];
                let m = f64x4::splat(std::hint::black_box(0.999_999_9));
                let k = f64x4::splat(std::hint::black_box(1e-7));
                for _ in 0..reps / CHAINS {
                    for v in acc.iter_mut() {
                        *v = v.mul_add(m, k);
                    }
                }
                acc.iter().map(|v| v.reduce_add()).sum::<f64>()
            })
            .sum();
        std::hint::black_box(acc);
    });
    let gflop_s = 2.0 * (reps / CHAINS * CHAINS * threads) as f64 / fma / 1e9;
    let (w, h) = (1024usize, 512usize);
    // One iteration's time: the median and the fastest of the intervals
    // between consecutive iterations' reports in a run of 201 iterations,
    // in nanoseconds per pixel (the lower of three runs each). Timing
    // single iterations leaves out a run's fixed costs, and the median of
    // 200 is stable where the difference of two runs' totals varied by
    // 1.4x on a loaded machine.
    let ns_per_px = |input: Option<&str>| -> (f64, f64) {
        let mut a: Vec<String> = [
            w.to_string(),
            h.to_string(),
            "3".into(),
            "7".into(),
            "gap:0".into(),
            "paper-hdr-3".into(),
            // No coarse start: its iterations would be timed too.
            "fista-cold".into(),
            "0".into(),
            "201".into(),
        ]
        .to_vec();
        a.extend(input.map(sample_path));
        let per_px = 1e9 / (w * h) as f64;
        (0..3)
            .map(|_| {
                let r = child(exe, &a).expect("sweep case");
                let s = |i: usize| r[i].parse::<f64>().unwrap() * per_px;
                (s(14), s(13))
            })
            .fold((f64::INFINITY, f64::INFINITY), |(m, f), (m2, f2)| {
                (m.min(m2), f.min(f2))
            })
    };
    let (ns_px, fastest_px) = ns_per_px(None);
    let (bytes_px, flops_px) = (66.0, 320.0);
    let sweep_gb_s = bytes_px / ns_px;
    let sweep_gflop_s = flops_px / ns_px;
    println!("| quantity | measured | the sweep (3 layers, 1024x512) | share |");
    println!("|---|---|---|---|");
    println!(
        "| memory bandwidth, triad ({threads} threads) | {triad_gb_s:.1} GB/s | {sweep_gb_s:.1} GB/s ({bytes_px} B/px at {ns_px:.2} ns/px) | {:.0} % |",
        100.0 * sweep_gb_s / triad_gb_s
    );
    println!(
        "| memory bandwidth, read only | {read_gb_s:.1} GB/s | | {:.0} % |",
        100.0 * sweep_gb_s / read_gb_s
    );
    println!(
        "| f64 multiply-add rate ({threads} threads) | {gflop_s:.1} GFLOP/s | {sweep_gflop_s:.1} GFLOP/s ({flops_px} flop/px) | {:.0} % |",
        100.0 * sweep_gflop_s / gflop_s
    );
    println!();
    println!(
        "| input (1024x512, 3 layers, default exposure) | ns per pixel per iteration, median | fastest |"
    );
    println!("|---|---|---|");
    println!("| synthetic frame | {ns_px:.2} | {fastest_px:.2} |");
    for sample in SAMPLES {
        let (median, fastest) = ns_per_px(Some(sample));
        println!("| `{sample}` | {median:.2} | {fastest:.2} |");
    }
}

/// The binary's allocator (`src/main.rs`), so that the bench measures
/// what `l3d-hdr` runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--case") {
        run_case(&Case::parse(&args[i + 1..]));
        return;
    }
    if args.iter().any(|a| a == "--certify") {
        certify(&PathBuf::from(&args[0]));
        return;
    }
    if args.iter().any(|a| a == "--tiles") {
        tiles(&PathBuf::from(&args[0]));
        return;
    }
    if args.iter().any(|a| a == "--roofline") {
        roofline(&PathBuf::from(&args[0]));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--stream") {
        let frames = args
            .get(i + 1)
            .and_then(|v| v.parse::<usize>().ok())
            .unwrap_or(6);
        let only = match (args.get(i + 2), args.get(i + 3)) {
            (Some(p), Some(m)) => Some((p.clone(), m.clone())),
            _ => None,
        };
        stream(1920, 1080, frames, only);
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--make-input") {
        let n = |k: usize| args[i + k].parse::<usize>().expect("size");
        synthetic_exr_streamed(Path::new(&args[i + 1]), n(2), n(3));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--make-pan") {
        let num = |k: usize, d: usize| {
            args.get(i + k)
                .and_then(|v| v.parse::<usize>().ok())
                .unwrap_or(d)
        };
        make_pan(Path::new(&args[i + 1]), 1920, 1080, num(2, 4), num(3, 2));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--huge") {
        let num = |k: usize, d: usize| {
            args.get(i + k)
                .and_then(|v| v.parse::<usize>().ok())
                .unwrap_or(d)
        };
        huge(&PathBuf::from(&args[0]), num(1, 16384), num(2, 20));
        return;
    }
    let exe = PathBuf::from(&args[0]);
    let bench = args.iter().any(|a| a == "--bench");
    // (width, height, layers, views, preset, method, input: None for the
    // synthetic frame, else a bundled sample of that size).
    type BenchCase<'s> = (
        usize,
        usize,
        usize,
        usize,
        &'s str,
        &'s str,
        Option<&'s str>,
    );
    let mut cases: Vec<BenchCase> = Vec::new();
    let p3 = "paper-hdr-3";
    if !bench {
        cases.push((64, 48, 3, 7, p3, "fista", None));
        cases.push((64, 48, 1, 7, "led-lcd", "fista", None));
    } else {
        for (w, h) in [(512, 512), (1024, 1024), (1920, 1080)] {
            cases.push((w, h, 3, 7, p3, "fista", None));
        }
        if args.iter().any(|a| a == "--4k") {
            cases.push((3840, 2160, 3, 7, p3, "fista", None));
        }
        for layers in [1, 2, 4, 5] {
            cases.push((512, 512, layers, 7, p3, "fista", None));
        }
        for views in [3, 11, 15] {
            cases.push((512, 512, 3, views, p3, "fista", None));
        }
        cases.push((512, 512, 3, 7, p3, "lbfgs", None));
        cases.push((512, 512, 2, 7, p3, "lbfgs", None));
        cases.push((512, 512, 1, 7, "led-lcd", "fista", None));
        cases.push((1024, 1024, 1, 7, "led-lcd", "fista", None));
        cases.push((512, 512, 2, 7, "led-lcd", "fista", None));
        // The bundled captures, at the tool's default exposure.
        for sample in SAMPLES {
            cases.push((1024, 512, 3, 7, p3, "fista", Some(sample)));
            cases.push((1024, 512, 2, 7, p3, "fista", Some(sample)));
            cases.push((1024, 512, 1, 7, "led-lcd", "fista", Some(sample)));
        }
    }
    println!("| input | display | method | size | layers | views | wall (s) | solve (s) | iterations | coarse, in full-size iterations | objective | optimality | certified within | peak RSS (MiB) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (w, h, l, v, preset, method, input) in cases {
        let mut a = vec![
            w.to_string(),
            h.to_string(),
            l.to_string(),
            v.to_string(),
            "default".to_string(),
            preset.to_string(),
            method.to_string(),
        ];
        if let Some(p) = input {
            a.extend(["0".to_string(), DEFAULT_MAX_ITERATIONS.to_string()]);
            a.push(sample_path(p));
        }
        // LED displays solve the LEDs by L-BFGS whatever the method.
        let method = if preset == "led-lcd" {
            "lbfgs (LEDs)"
        } else {
            method
        };
        let name = input.map_or("synthetic".to_string(), |p| format!("`{p}`"));
        match child(&exe, &a) {
            Some(r) => println!(
                "| {name} | {preset} | {method} | {}x{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[17], r[7], r[8], r[10], r[9]
            ),
            None => {
                eprintln!("case {w}x{h} {l} layers {v} views failed");
                std::process::exit(1);
            }
        }
    }
    if !bench {
        stream(64, 48, 2, Some(("paper-hdr-3".into(), "heuristic".into())));
        println!("bench smoke: ok (run `cargo bench --bench scale` for the table)");
    }
    if args.iter().any(|a| a == "--scipy") {
        scipy_side_by_side();
    }
}

/// The certificate on large problems: solve with gap tolerances 1e-2,
/// 1e-3 (the default) and 1e-4, and with the gradient tolerance 1e-5
/// alone; then run 10x as many iterations as the longest of them took (no
/// tolerance, so the limit stops it), and report each objective's
/// certified bound beside its relative excess over that longest run.
fn certify(exe: &Path) {
    println!("| size | layers | rule | iterations | solve (s) | objective | optimality | certified within | excess over 10x longer |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (w, l) in [(512usize, 3usize), (1024, 2)] {
        let run = |rule: &str, it: Option<usize>| {
            let mut a: Vec<String> = [
                &w.to_string(),
                &w.to_string(),
                &l.to_string(),
                "7",
                rule,
                "paper-hdr-3",
                "fista",
                "0",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            if let Some(it) = it {
                a.push(it.to_string());
            }
            child(exe, &a).expect("certify case")
        };
        let rows: Vec<(String, Vec<String>)> = ["gap:1e-2", "gap:1e-3", "gap:1e-4", "1e-5"]
            .iter()
            .map(|t| (t.to_string(), run(t, None)))
            .collect();
        let it = rows
            .iter()
            .map(|r| r.1[6].parse::<usize>().unwrap())
            .max()
            .unwrap();
        let long = run("1e-300", Some(10 * it));
        let j_ref: f64 = long[7].parse().unwrap();
        for (rule, r) in rows
            .iter()
            .chain(std::iter::once(&("10x longest".to_string(), long.clone())))
        {
            let j: f64 = r[7].parse().unwrap();
            println!(
                "| {w}x{w} | {l} | {rule} | {} | {} | {} | {} | {} | {:.2e} |",
                r[6],
                r[5],
                r[7],
                r[8],
                r[10],
                (j - j_ref) / j_ref
            );
        }
    }
}

/// Tiled solves. (1) Seams: a 2048x2048 synthetic target on paper-hdr-3
/// with 2 layers, solved whole and in 3x3 tiles (cores of about 683 px),
/// both to tolerance 1e-7; the largest difference of any view's log
/// luminance over all 49 views. (2) Memory: end-to-end decompose of a
/// 2048x2048 frame (3 layers) untiled, and under a budget that forces tiles.
fn tiles(exe: &Path) {
    use l3d_hdr::display::DisplayFile;
    use l3d_hdr::model::Geometry;
    use l3d_hdr::projector::{NormalOperator, Projector};
    use l3d_hdr::solver::{self, tiled, Bounds, SolverParams};
    let n = 2048;
    let d = DisplayFile::preset("paper-hdr-3")
        .unwrap()
        .resolve(&DisplayOverrides {
            layers: Some(2),
            ..Default::default()
        })
        .unwrap();
    let b = Bounds::of_display(&d);
    let lo: f64 = b.iter().map(|x| x.lo).sum();
    let hi: f64 = b.iter().map(|x| x.hi).sum();
    let t: Vec<f64> = (0..n * n)
        .map(|p| {
            let (x, y) = ((p % n) as f64 / n as f64, (p / n) as f64 / n as f64);
            let base = 0.5 + 0.55 * (9.0 * x).sin() * (7.0 * y).cos();
            let tex = 0.05 * (97.0 * x).sin() * (61.0 * y).sin();
            let spot = if ((x * 12.0).fract() - 0.5).abs() < 0.03
                && ((y * 6.0).fract() - 0.5).abs() < 0.05
            {
                0.6
            } else {
                0.0
            };
            (lo - 0.2 + (base + tex + spot).clamp(0.0, 1.2) * (hi - lo + 0.2)).clamp(lo, hi)
        })
        .collect();
    let op = NormalOperator::new(Geometry::new(&d, n, n));
    // Layers, not only objectives, are compared: a tight gradient rule.
    let p = SolverParams {
        tolerance: Some(1e-7),
        gap_tolerance: 0.0,
        max_iterations: 100_000,
        ..Default::default()
    };
    let s = Instant::now();
    let (full, fi) = solver::solve(&op, &t, &b, &p, None, &mut |_| {}).unwrap();
    let t_full = s.elapsed().as_secs_f64();
    let plan = tiled::TilePlan::new(683).unwrap();
    let s = Instant::now();
    let tiled::TiledSolution {
        layers: tl32,
        info: tinfo,
        tiles: ti,
        ..
    } = tiled::solve(&d, &op, &t, &p, &plan, &mut |_, _| {}, &mut |_| {}).unwrap();
    let tl: Vec<Vec<f64>> = tl32
        .iter()
        .map(|l| l.iter().map(|&v| v as f64).collect())
        .collect();
    let t_tiled = s.elapsed().as_secs_f64();
    let proj = Projector::new(Geometry::new(&d, n, n));
    let fr: Vec<&[f64]> = full.iter().map(|l| l.as_slice()).collect();
    let tr: Vec<&[f64]> = tl.iter().map(|l| l.as_slice()).collect();
    let nv = d.views_per_axis;
    let mut worst = 0.0f64;
    for v in 0..nv * nv {
        let a = proj.forward_view(&fr, v % nv, v / nv);
        let c = proj.forward_view(&tr, v % nv, v / nv);
        worst = a
            .iter()
            .zip(&c)
            .map(|(x, y)| (x - y).abs())
            .fold(worst, f64::max);
    }
    println!("\n| solve | tiles | wall (s) | iterations | objective | optimality |");
    println!("|---|---|---|---|---|---|");
    println!(
        "| 2048x2048, 2 layers, untiled | 1 | {t_full:.1} | {} | {:.9e} | {:.2e} |",
        fi.iterations, fi.objective, fi.optimality
    );
    println!(
        "| 2048x2048, 2 layers, tiled (core {}, halo {}, {} Schwarz pass) | {} | {t_tiled:.1} | {} slowest, {} in all | {:.9e} | {:.2e} |",
        plan.core_px, plan.halo_px, plan.passes, ti.count, ti.max_tile_iterations, ti.total_iterations, tinfo.objective, tinfo.optimality
    );
    println!(
        "\nlargest |log luminance difference|, all {} views: {worst:.3e} nepers; objective {:+.2e} relative",
        nv * nv,
        (tinfo.objective - fi.objective) / fi.objective
    );
    drop((full, tl, t, op, proj));
    // Memory: end to end, untiled and under a budget.
    println!("\n| run | budget (MiB) | wall (s) | solve (s) | iterations | objective | optimality | peak RSS (MiB) |");
    println!("|---|---|---|---|---|---|---|---|");
    for budget in [None, Some(640u64)] {
        let mut a: Vec<String> = ["2048", "2048", "3", "7", "default", "paper-hdr-3", "fista"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        if let Some(m) = budget {
            a.push(m.to_string());
        }
        match child(exe, &a) {
            Some(r) => println!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                if budget.is_some() { "tiled" } else { "untiled" },
                budget.map_or("default".to_string(), |m| m.to_string()),
                r[4],
                r[5],
                r[6],
                r[7],
                r[8],
                r[9]
            ),
            None => eprintln!("2048x2048 case failed"),
        }
    }
}

/// A huge print end to end under the default memory budget (half the RAM):
/// an `n x n` synthetic frame, 3 layers, `paper-hdr-3`, at most `max_it`
/// iterations per tile (a converged 16384^2 solve takes hours on two cores;
/// this measures memory, the tiling and the output path).
fn huge(exe: &Path, n: usize, max_it: usize) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("huge.exr");
    let t = Instant::now();
    let made = Command::new(exe)
        .arg("--make-input")
        .arg(&input)
        .arg(n.to_string())
        .arg(n.to_string())
        .status()
        .expect("input generation");
    assert!(made.success(), "input generation failed");
    let mib = std::fs::metadata(&input)
        .map(|m| m.len() >> 20)
        .unwrap_or(0);
    eprintln!(
        "{n}x{n} input: {mib} MiB, written in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let a: Vec<String> = [
        n.to_string(),
        n.to_string(),
        "3".into(),
        "7".into(),
        "default".into(),
        "paper-hdr-3".into(),
        "fista".into(),
        "0".into(),
        max_it.to_string(),
        input.display().to_string(),
    ]
    .to_vec();
    println!("\n| size | budget (MiB) | tiles | wall (s) | solve (s) | iterations (slowest tile) | objective | certified within | peak RSS (MiB) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    match child(exe, &a) {
        Some(r) => println!(
            "| {n}x{n} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r[12], r[11], r[4], r[5], r[6], r[7], r[10], r[9]
        ),
        None => eprintln!("{n}x{n} case failed"),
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

/// The synthetic frame at `(x + px t, y)` for frame `t`: the stream's pan
/// ([`stream`]) of `px` pixels a frame, `frames` float EXR files of `w x
/// h`, `dir/pan.0001.exr` on.
fn make_pan(dir: &Path, w: usize, h: usize, frames: usize, px: usize) {
    use exr::prelude::*;
    std::fs::create_dir_all(dir).expect("the folder");
    for t in 0..frames {
        let mut c = [Vec::new(), Vec::new(), Vec::new()];
        for p in 0..w * h {
            let x = ((p % w) as f32 + (px * t) as f32) / w as f32;
            let rgb = synthetic_pixel(x, (p / w) as f32 / h as f32);
            for (c, v) in c.iter_mut().zip(rgb) {
                c.push(v);
            }
        }
        let [r, g, b] = c;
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
        let path = dir.join(format!("pan.{:04}.exr", t + 1));
        Image::from_layer(layer)
            .write()
            .to_file(&path)
            .expect("written");
        println!("{}", path.display());
    }
}

/// `decompose-stream` at `w x h`: `frames` synthetic frames (the pattern
/// of [`synthetic_pixel`] panning two pixels a frame) as gbrpf32le in
/// memory, drive frames to a sink, for `paper-hdr-3`, `dual-lcd` and
/// `led-lcd` in both modes (or the one `only` names). Prints frames per
/// second end to end and each step's mean milliseconds per frame.
fn stream(w: usize, h: usize, frames: usize, only: Option<(String, String)>) {
    use l3d_hdr::sequence::MotionModel;
    use l3d_hdr::solver::Mode;
    use l3d_hdr::stream::{self, PixFmt, StreamConfig, StreamIo};
    let fmt = PixFmt::Gbrpf32le;
    let mut input = Vec::with_capacity(frames * w * h * fmt.bytes_per_pixel());
    let mut rgb = vec![0f32; 3 * w * h];
    for f in 0..frames {
        for (p, px) in rgb.chunks_exact_mut(3).enumerate() {
            let x = ((p % w) as f32 + 2.0 * f as f32) / w as f32;
            px.copy_from_slice(&synthetic_pixel(x, (p / w) as f32 / h as f32));
        }
        let mut b = vec![0u8; w * h * fmt.bytes_per_pixel()];
        fmt.encode(&rgb, &mut b);
        input.extend_from_slice(&b);
    }
    println!("| display | mode | motion | size | frames | frames/s | first frame (ms, iterations) | later frames (ms/frame) | read | colour | solve | drive | write | iterations/frame |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for preset in ["paper-hdr-3", "dual-lcd", "led-lcd"] {
        for (mode, name, motion) in [
            (Mode::Heuristic, "heuristic", MotionModel::Flow),
            (Mode::Tomographic, "tomographic", MotionModel::Flow),
            (Mode::Tomographic, "tomographic", MotionModel::None),
        ] {
            if only.as_ref().is_some_and(|(p, m)| p != preset || m != name) {
                continue;
            }
            let mut job = DecomposeConfig::default();
            job.display = DisplaySource::Preset(preset.into());
            job.mode = mode;
            let mut cfg = StreamConfig::new(w, h, fmt, job);
            cfg.motion = motion;
            cfg.job.colour.input_colourspace = Some("Linear Rec.709 (sRGB)".into());
            let layers = cfg
                .job
                .display
                .resolve(&cfg.job.overrides)
                .expect("preset")
                .layers
                .len();
            let io = StreamIo {
                input: Box::new(std::io::Cursor::new(&input)),
                layers: (0..layers)
                    .map(|_| Box::new(std::io::sink()) as Box<dyn std::io::Write>)
                    .collect(),
                leds: Some(Box::new(std::io::sink())),
                report: None,
            };
            let mut records = Vec::new();
            let s = stream::run(&cfg, io, &mut |r| records.push(r.clone())).expect("stream");
            // The first frame starts cold and sets the exposure; the
            // later ones continue.
            let later = &records[1.min(records.len() - 1)..];
            let mean = |f: fn(&stream::FrameTimes) -> f64| {
                later.iter().map(|r| f(&r.times)).sum::<f64>() / later.len() as f64
            };
            let ms = |v: f64| format!("{:.1}", 1e3 * v);
            println!(
                "| {preset} | {name} | {} | {w}x{h} | {} | {:.2} | {}, {} | {} | {} | {} | {} | {} | {} | {:.1} |",
                motion.name(),
                s.frames,
                s.frames_per_s,
                ms(records[0].times.total_s),
                records[0].iterations,
                ms(mean(|t| t.total_s)),
                ms(mean(|t| t.read_s)),
                ms(mean(|t| t.colour_s)),
                ms(mean(|t| t.solve_s)),
                ms(mean(|t| t.drive_s)),
                ms(mean(|t| t.write_s)),
                later.iter().map(|r| r.iterations as f64).sum::<f64>() / later.len() as f64
            );
            // Where a continuing frame's solve time goes before its
            // iterations: the motion, and choosing the start (the cold
            // start's coarse solve, the objectives and the fill).
            let starts: Vec<_> = later.iter().filter_map(|r| r.start.as_ref()).collect();
            if !starts.is_empty() {
                let n = starts.len() as f64;
                println!(
                    "|   | start: motion {} ms, choosing the start {} ms, fill {:.1} frame-iterations a frame |",
                    ms(starts.iter().map(|s| s.motion.as_ref().map_or(0.0, |m| m.time_s)).sum::<f64>() / n),
                    ms(starts.iter().map(|s| s.time_s).sum::<f64>() / n),
                    starts
                        .iter()
                        .map(|s| s.fill.as_ref().map_or(0.0, |f| f.iterations as f64 * f.region_fraction))
                        .sum::<f64>()
                        / n
                );
            }
        }
    }
}
