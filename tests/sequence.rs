//! Image sequences through the real binary: warm starts and the
//! iterations they save, flicker per frame, the temporal term, the
//! heuristic's low-pass, chunks (in order, at once, under GNU Parallel on
//! one machine and through its ssh path), and a killed run resumed.

mod common;

#[path = "common/sequences.rs"]
mod sequences;

use assert_cmd::Command;
use sequences::Kind;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn bin() -> Command {
    Command::cargo_bin("l3d-hdr").unwrap()
}

fn bin_path() -> PathBuf {
    assert_cmd::cargo::cargo_bin("l3d-hdr")
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Run the binary; panics with its stderr on failure. Returns stdout.
fn ok(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "l3d-hdr {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// A generated sequence of `frames` frames of `kind` made from the
/// bundled `studio.exr`, in `dir/in`; its pattern.
fn studio(kind: Kind, frames: usize, dir: &Path) -> PathBuf {
    sequences::write(&common::root(), "studio.exr", kind, frames, &dir.join("in"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every file under `dir` but the reports and the sequence summaries,
/// with its bytes: what a frame writes.
fn outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().to_string();
        if !name.starts_with("frame-") {
            continue;
        }
        for f in std::fs::read_dir(e.path()).unwrap() {
            let f = f.unwrap();
            let fname = f.file_name().to_string_lossy().to_string();
            if fname != "report.json" {
                out.insert(format!("{name}/{fname}"), std::fs::read(f.path()).unwrap());
            }
        }
    }
    out
}

/// A report without what depends on the clock or the output folder.
fn normalised(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| {
                    !matches!(
                        k.as_str(),
                        "timings_s" | "total_time_s" | "time_s" | "output_dir"
                    )
                })
                .map(|(k, v)| (k.clone(), normalised(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(normalised).collect()),
        v => v.clone(),
    }
}

/// Two sequence folders hold the same frames: the same bytes in every
/// file, and the same reports but for times and paths.
fn assert_same_frames(a: &Path, b: &Path) {
    let (oa, ob) = (outputs(a), outputs(b));
    assert!(!oa.is_empty());
    assert_eq!(
        oa.keys().collect::<Vec<_>>(),
        ob.keys().collect::<Vec<_>>(),
        "the same files"
    );
    for (k, v) in &oa {
        assert!(
            v == &ob[k],
            "{k} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
    for name in oa
        .keys()
        .filter_map(|k| k.split('/').next())
        .collect::<std::collections::BTreeSet<_>>()
    {
        let (ra, rb) = (
            json(&a.join(name).join("report.json")),
            json(&b.join(name).join("report.json")),
        );
        assert_eq!(normalised(&ra), normalised(&rb), "{name}/report.json");
    }
}

fn frames(report: &Value) -> &Vec<Value> {
    report["frames"].as_array().unwrap()
}

/// The 48-frame generated sequence (a highlight moving over the studio
/// sample) in both modes: every frame after the first continues from its
/// predecessor (a warm start for the optimum, the low-pass for the
/// heuristic), the warm starts save iterations against cold starts of the
/// same frames, every optimum is certified, and flicker is reported for
/// every frame with a predecessor, with its plots.
#[test]
fn forty_eight_frames_in_both_modes_warm_started() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 48, d.path());
    let out = d.path().join("cmp");
    let text = ok(&[
        "compare-sequence",
        s(&pat),
        "-o",
        s(&out),
        "--cold-baseline",
    ]);
    assert!(text.contains("warm starts saved"), "{text}");
    let both = json(&out.join("compare-sequence.json"));
    for mode in ["tomographic", "heuristic"] {
        let r = &both[mode];
        assert_eq!(r["summary"]["finished"], 48, "{mode}");
        assert_eq!(r["summary"]["frames"], 48);
        assert!(r["missing"].as_array().unwrap().is_empty());
        let fr = frames(r);
        assert_eq!(fr.len(), 48);
        for (i, f) in fr.iter().enumerate() {
            assert_eq!(f["frame"], i as u64 + 1);
            if i == 0 {
                assert!(f["start"]["continued_from"].is_null());
                assert!(f["flicker"].is_null());
                continue;
            }
            assert_eq!(
                f["start"]["continued_from"],
                i as u64,
                "{mode} frame {}",
                i + 1
            );
            assert_eq!(f["start"]["warm"], mode == "tomographic");
            let fl = &f["flicker"];
            assert!(fl["rms_np"].as_f64().unwrap() >= 0.0 && fl["count"].as_u64().unwrap() > 0);
            assert!(fl["p99_np"].as_f64().unwrap() >= 0.0);
            assert_eq!(f["plane_change"].as_array().unwrap().len(), 2);
            if mode == "tomographic" {
                assert!(f["converged"].as_bool().unwrap(), "frame {}", i + 1);
                assert!(f["relative_gap"].as_f64().unwrap() <= 1e-3);
                assert!(f["cold_iterations"].as_u64().is_some());
            }
        }
        assert!(out.join(mode).join("sequence.html").is_file());
    }
    let saved = &both["tomographic"]["summary"]["iterations_saved"];
    assert_eq!(saved["frames"], 47);
    let (warm, cold) = (
        saved["warm_iterations"].as_u64().unwrap(),
        saved["cold_iterations"].as_u64().unwrap(),
    );
    assert!(warm < cold / 2, "warm {warm} vs cold {cold} iterations");
    let fill = saved["fill_iterations"].as_f64().unwrap();
    assert_eq!(
        saved["saved"].as_i64().unwrap(),
        (cold as f64 - warm as f64 - fill).round() as i64
    );
    // The frames' own reports say the same.
    let r2 = json(&out.join("tomographic/frame-0002/report.json"));
    assert_eq!(r2["sequence"]["start"]["warm"], true);
    assert_eq!(r2["sequence"]["iterations"], r2["solver"]["iterations"]);
    for stem in ["objective", "flicker", "iterations"] {
        for ext in ["svg", "png"] {
            let p = out.join(format!("compare-sequence-{stem}.{ext}"));
            assert!(
                p.is_file() && std::fs::metadata(&p).unwrap().len() > 1000,
                "{}",
                p.display()
            );
        }
    }
    let html = std::fs::read_to_string(out.join("compare-sequence.html")).unwrap();
    assert!(html.contains("compare-sequence-flicker.svg") && html.contains("heuristic"));
    // One exposure for the whole sequence: the first frame's.
    let peaks: Vec<f64> = frames(&both["tomographic"])
        .iter()
        .map(|f| {
            json(
                &out.join("tomographic")
                    .join(f["dir"].as_str().unwrap())
                    .join("report.json"),
            )["sequence"]["reference_peak"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(peaks.iter().all(|p| *p == peaks[0]));
}

/// A pan of 6 px a frame: with the motion followed (the default), every
/// continuing frame finds the pan, starts from the previous layers carried
/// along it and takes well under the cold start's iterations; with it not
/// followed, each frame starts from the unshifted previous layers or the
/// cold start, whichever is lower in the objective, and none costs more
/// than cold. The flicker along the
/// motion sees most of the frame as static, the per-pixel flicker little.
#[test]
fn pans_are_followed_and_no_frame_costs_more_than_cold() {
    let d = tempfile::tempdir().unwrap();
    let pat = sequences::write_pan(
        &common::root(),
        "interior.exr",
        6,
        5,
        (160, 96),
        &d.path().join("in"),
        4,
    );
    let run = |motion: &str| -> Value {
        let out = d.path().join(motion);
        ok(&[
            "-q",
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&out),
            "--cold-baseline",
            "--motion",
            motion,
        ]);
        json(&out.join("sequence.json"))
    };
    let flow = run("flow");
    let none = run("none");
    for f in &frames(&flow)[1..] {
        let u = f["motion_px"].as_array().unwrap();
        let (ux, uy) = (u[0].as_f64().unwrap(), u[1].as_f64().unwrap());
        assert!((ux + 6.0).abs() < 0.1 && uy.abs() < 0.1, "{f}");
        let fill = f["fill_iterations"].as_f64().unwrap_or(0.0);
        let (warm, cold) = (
            f["iterations"].as_f64().unwrap() + fill,
            f["cold_iterations"].as_f64().unwrap(),
        );
        assert!(
            warm <= 0.6 * cold,
            "frame {}: {warm} against {cold}",
            f["frame"]
        );
        let along = &f["flicker_along_motion"];
        assert!(along["count"].as_u64().unwrap() > f["flicker"]["count"].as_u64().unwrap());
    }
    for f in &frames(&none)[1..] {
        assert!(f["iterations"].as_u64().unwrap() <= f["cold_iterations"].as_u64().unwrap());
        assert!(f["motion_px"].is_null());
    }
    let saved = |r: &Value| {
        r["summary"]["iterations_saved"]["saved_fraction"]
            .as_f64()
            .unwrap()
    };
    assert!(saved(&flow) > 0.5, "{}", flow["summary"]);
    assert!(saved(&none) >= 0.0, "{}", none["summary"]);
    assert!(saved(&flow) > saved(&none) + 0.2);
    let html = std::fs::read_to_string(d.path().join("flow/sequence.html")).unwrap();
    assert!(html.contains("along the motion"), "{html}");
}

/// An LED display on a pan of 6 px a frame: each warm frame measures
/// `J + T` at the LED levels and layers carried along the motion, at the
/// previous frame's where they were, and at the heuristic, and starts from
/// the lowest. Following the motion then costs no more iterations than
/// not following it, and no frame more than its cold count.
#[test]
fn led_frames_start_from_the_lowest_of_carried_unshifted_and_heuristic() {
    let d = tempfile::tempdir().unwrap();
    let pat = sequences::write_pan(
        &common::root(),
        "interior.exr",
        6,
        5,
        (160, 96),
        &d.path().join("in"),
        4,
    );
    let run = |motion: &str| -> (PathBuf, Value) {
        let out = d.path().join(motion);
        ok(&[
            "-q",
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&out),
            "--preset",
            "led-lcd",
            "--cold-baseline",
            "--motion",
            motion,
        ]);
        let r = json(&out.join("sequence.json"));
        (out, r)
    };
    let (flow_dir, flow) = run("flow");
    let (_, none) = run("none");
    let warm_iterations = |r: &Value| -> u64 {
        frames(r)[1..]
            .iter()
            .map(|f| f["iterations"].as_u64().unwrap())
            .sum()
    };
    for f in &frames(&flow)[1..] {
        let rep = json(
            &flow_dir
                .join(f["dir"].as_str().unwrap())
                .join("report.json"),
        );
        let st = &rep["solver"]["start"];
        let j = |k: &str| {
            st[k]
                .as_f64()
                .unwrap_or_else(|| panic!("frame {}: no {k} in {st}", f["frame"]))
        };
        let (carried, unshifted, cold) = (
            j("warm_objective_np2"),
            j("unshifted_objective_np2"),
            j("cold_objective_np2"),
        );
        let lowest = carried.min(unshifted).min(cold);
        let taken = match st["from"].as_str().unwrap() {
            "warm" => carried,
            "unshifted" => unshifted,
            "cold" => cold,
            other => panic!("frame {}: start {other}", f["frame"]),
        };
        assert_eq!(taken, lowest, "frame {}: {st}", f["frame"]);
        assert_eq!(f["started_from"], st["from"]);
        assert!(
            f["iterations"].as_u64().unwrap() <= f["cold_iterations"].as_u64().unwrap(),
            "frame {}: {f}",
            f["frame"]
        );
    }
    assert!(
        warm_iterations(&flow) <= warm_iterations(&none),
        "motion followed: {} iterations, not followed: {}",
        warm_iterations(&flow),
        warm_iterations(&none)
    );
}

/// `--views-every 3` on a 7-frame clip: frames 1, 4 and 7 (indices 0, 3
/// and 6) simulate the cone and write the views, previews and flicker; the
/// others write only the layers, their drive images and the report, which
/// says so and lists just those files. The layers are those of a run with
/// views on every frame, byte for byte, and `sequence-report` merges the
/// frames with and without views into the same `sequence.json`.
#[test]
fn views_every_k_frames_and_only_the_layers_between() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 7, d.path());
    let (every, sparse) = (d.path().join("every"), d.path().join("sparse"));
    ok(&["-q", "decompose-sequence", s(&pat), "-o", s(&every)]);
    ok(&[
        "-q",
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&sparse),
        "--views-every",
        "3",
    ]);
    let (all, some) = (outputs(&every), outputs(&sparse));
    let seq = json(&sparse.join("sequence.json"));
    assert_eq!(seq["summary"]["finished"], 7);
    assert_eq!(seq["summary"]["flicker_frames"], 2, "{}", seq["summary"]);
    for (i, f) in frames(&seq).iter().enumerate() {
        let name = f["dir"].as_str().unwrap();
        let rep = json(&sparse.join(name).join("report.json"));
        let views = i % 3 == 0;
        assert_eq!(rep["sequence"]["views_simulated"], views, "{name}");
        assert_eq!(f["views_simulated"], views, "{name}");
        assert_eq!(rep["metrics"].is_object(), views, "{name}");
        assert_eq!(rep["previews"].is_object(), views, "{name}");
        assert_eq!(
            rep["sequence"]["stability"].is_object(),
            views && i > 0,
            "{name}"
        );
        assert_eq!(f["flicker"].is_object(), views && i > 0, "{name}");
        let files: Vec<&String> = some
            .keys()
            .filter(|k| k.starts_with(&format!("{name}/")))
            .collect();
        let expected: Vec<&String> = all
            .keys()
            .filter(|k| k.starts_with(&format!("{name}/")))
            .filter(|k| views || !(k.contains("/view-") || k.ends_with("-preview.png")))
            .collect();
        assert_eq!(files, expected, "{name}");
        assert!(files.iter().any(|k| k.ends_with("/view-3-3.exr")) == views);
        // The report lists what the folder holds.
        let listed: Vec<String> = rep["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| format!("{name}/{}", v.as_str().unwrap()))
            .filter(|k| !k.ends_with("/report.json"))
            .collect();
        let mut listed_sorted = listed.clone();
        listed_sorted.sort();
        assert_eq!(
            listed_sorted.iter().collect::<Vec<_>>(),
            files,
            "{name} report outputs"
        );
        for k in &files {
            if k.contains("/layer-") && !k.ends_with("-preview.png") {
                assert!(
                    some[*k] == all[*k],
                    "{k} differs from the run with every frame's views"
                );
            }
        }
    }
    let html = std::fs::read_to_string(sparse.join("sequence.html")).unwrap();
    assert!(html.contains("over 2 frames"), "{html}");
    // The merge of the written frames gives the same summary.
    let before = seq.clone();
    std::fs::remove_file(sparse.join("sequence.json")).unwrap();
    ok(&["-q", "sequence-report", s(&sparse)]);
    assert_eq!(
        normalised(&json(&sparse.join("sequence.json"))),
        normalised(&before)
    );
    // Another cadence is another job: the folder is refused.
    let o = bin()
        .args([
            "-q",
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&sparse),
            "--views-every",
            "2",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success(), "{o:?}");
    // With views on the first frame only, no frame's flicker is measured:
    // the summary's flicker figures are absent, not zero.
    let first = d.path().join("first");
    ok(&[
        "-q",
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&first),
        "--frames",
        "1-3",
        "--views-every",
        "7",
    ]);
    let summary = &json(&first.join("sequence.json"))["summary"];
    assert_eq!(summary["flicker_frames"], 0, "{summary}");
    for k in [
        "flicker_rms_mean_np",
        "flicker_rms_max_np",
        "flicker_p99_max_np",
    ] {
        assert!(summary[k].is_null(), "{k}: {summary}");
    }
    let html = std::fs::read_to_string(first.join("sequence.html")).unwrap();
    assert!(html.contains("no frame's flicker measured"), "{html}");
}

/// `--temporal-baseline` solves the clip without the temporal term beside
/// the real one: its figures are those of a run with `W = 0` (to the
/// rounding of the written layers the run reads back), and the report and
/// the warning say whether the weight lowered the flicker.
#[test]
fn the_temporal_baseline_is_the_clip_without_the_term() {
    let d = tempfile::tempdir().unwrap();
    let pat = sequences::write_blob(
        &common::root(),
        "interior.exr",
        10.0,
        4.0,
        5,
        (160, 96),
        &d.path().join("in"),
        4,
    );
    let run = |w: &str, extra: &[&str]| -> (Value, String) {
        let out = d.path().join(format!("w{w}"));
        let mut args = vec![
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&out),
            "--no-previews",
            "--temporal-weight",
            w,
        ];
        args.extend_from_slice(extra);
        let o = bin().args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            json(&out.join("sequence.json")),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (free, _) = run("0", &[]);
    let free_flicker: Vec<f64> = frames(&free)[1..]
        .iter()
        .map(|f| f["flicker_along_motion"]["rms_np"].as_f64().unwrap())
        .collect();
    for w in ["0.1", "3"] {
        let (r, stderr) = run(w, &["--temporal-baseline"]);
        let e = &r["summary"]["temporal_effect"];
        assert_eq!(e["frames"], 4, "{e}");
        assert_eq!(e["flicker_measure"], "along the motion");
        for (f, want) in frames(&r)[1..].iter().zip(&free_flicker) {
            let got = f["without_temporal"]["flicker_along_motion"]["rms_np"]
                .as_f64()
                .unwrap();
            assert!(
                (got - want).abs() <= 0.02 * want + 1e-7,
                "W {w}: {got} against {want}"
            );
        }
        let (with, without) = (
            e["flicker_rms_mean_np"].as_f64().unwrap(),
            e["flicker_rms_mean_without_np"].as_f64().unwrap(),
        );
        assert!(
            e["objective_mean_np2"].as_f64().unwrap()
                > e["objective_mean_without_np2"].as_f64().unwrap()
        );
        assert_eq!(
            stderr.contains("raised the flicker"),
            with >= without,
            "W {w}: {stderr}"
        );
        let html = std::fs::read_to_string(d.path().join(format!("w{w}/sequence.html"))).unwrap();
        assert!(html.contains("The temporal term"), "{html}");
    }
}

/// On an LED backlight the temporal term trades `J` for stability: with
/// `W = 10` the flicker and the LED levels' change in the static region
/// fall to under half of theirs without it, while `J` rises, and each
/// frame reports the term's value. The heuristic's low-pass lowers its
/// LED levels' change against no low-pass.
#[test]
fn temporal_term_and_low_pass_trade_j_for_stability() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 24, d.path());
    let run = |name: &str, extra: &[&str]| -> Value {
        let out = d.path().join(name);
        let mut args = vec![
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&out),
            "-q",
            "--preset",
            "led-lcd",
        ];
        args.extend_from_slice(extra);
        ok(&args);
        json(&out.join("sequence.json"))
    };
    let mean = |r: &Value, f: &dyn Fn(&Value) -> f64| -> f64 {
        let fr = &frames(r)[1..];
        fr.iter().map(f).sum::<f64>() / fr.len() as f64
    };
    let led = |f: &Value| f["led_level_change"]["rms_np"].as_f64().unwrap();
    let flicker = |f: &Value| f["flicker"]["rms_np"].as_f64().unwrap();
    let plain = run("w0", &[]);
    let held = run("w10", &["--temporal-weight", "10"]);
    assert!(frames(&plain)
        .iter()
        .all(|f| f["temporal_term_np2"].is_null()));
    assert!(frames(&held)[1..]
        .iter()
        .all(|f| f["temporal_term_np2"].as_f64().unwrap() > 0.0));
    let (f0, f1) = (mean(&plain, &flicker), mean(&held, &flicker));
    let (l0, l1) = (mean(&plain, &led), mean(&held, &led));
    assert!(f1 < 0.5 * f0, "flicker {f0} -> {f1}");
    assert!(l1 < 0.5 * l0, "LED change {l0} -> {l1}");
    let j = |r: &Value| r["summary"]["objective_mean_np2"].as_f64().unwrap();
    assert!(j(&held) > j(&plain), "J {} -> {}", j(&plain), j(&held));
    let h_none = run("h1", &["--mode", "heuristic", "--low-pass", "1"]);
    let h_lp = run("h04", &["--mode", "heuristic"]);
    let (a, b) = (mean(&h_none, &led), mean(&h_lp, &led));
    assert!(b < a, "low-pass LED change {a} -> {b}");
}

/// Chunks run one after another write what one run writes; a chunk whose
/// predecessor has not finished starts cold, says so, and the merged
/// report lists it.
#[test]
fn chunks_in_order_equal_one_run_and_early_chunks_start_cold() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 12, d.path());
    let one = d.path().join("one");
    ok(&["decompose-sequence", s(&pat), "-o", s(&one), "-q"]);
    let chunked = d.path().join("chunked");
    for k in 1..=3 {
        ok(&[
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&chunked),
            "-q",
            "--chunk",
            &format!("{k}/3"),
        ]);
    }
    ok(&["sequence-report", s(&chunked), "-q"]);
    assert_same_frames(&one, &chunked);
    let merged = json(&chunked.join("sequence.json"));
    assert_eq!(merged["summary"]["finished"], 12);
    assert_eq!(merged["chunks"].as_array().unwrap().len(), 3);
    assert!(merged["summary"]["unplanned_cold_starts"]
        .as_array()
        .unwrap()
        .is_empty());

    // Chunk 3 first: frame 9 has no finished predecessor.
    let early = d.path().join("early");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&early),
        "-q",
        "--chunk",
        "3/3",
    ]);
    let c = json(&early.join("chunks/chunk-3-of-3.json"));
    assert_eq!(c["frames"], serde_json::json!([9, 10, 11, 12]));
    assert_eq!(c["cold_starts"], serde_json::json!([9]));
    let r9 = json(&early.join("frame-0009/report.json"));
    assert!(r9["sequence"]["start"]["note"]
        .as_str()
        .unwrap()
        .contains("not finished"));
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&early),
        "-q",
        "--chunk",
        "1/3",
    ]);
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&early),
        "-q",
        "--chunk",
        "2/3",
    ]);
    let text = ok(&["sequence-report", s(&early)]);
    assert!(text.contains("[9]"), "{text}");
    let merged = json(&early.join("sequence.json"));
    assert_eq!(
        merged["summary"]["unplanned_cold_starts"],
        serde_json::json!([9])
    );
    // A rerun of the chunk, now that frame 8 is finished, continues it.
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&early),
        "-q",
        "--chunk",
        "3/3",
        "--force",
    ]);
    assert_same_frames(&one, &early);
}

/// Under GNU Parallel, chunks of whole keyframe segments give the same
/// files as one run, whether the jobs run on this machine (two at once)
/// or through GNU Parallel's remote path on two "nodes" (an ssh stand-in
/// that runs the command here, `tests/data/local-ssh`).
#[test]
#[ignore = "needs GNU Parallel (scripts/setup --with-python installs it; scripts/test runs this)"]
fn chunks_under_gnu_parallel_equal_one_run() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 24, d.path());
    let one = d.path().join("one");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&one),
        "-q",
        "--keyframe-interval",
        "6",
    ]);
    let exe = bin_path();
    for (name, remote) in [("local", false), ("ssh", true)] {
        let out = d.path().join(name);
        let mut cmd = std::process::Command::new("parallel");
        if remote {
            // Without $SHELL, as under CI or cron: the stand-in must give
            // the remote side one, as sshd does.
            cmd.env_remove("SHELL")
                .arg("--ssh")
                .arg(common::root().join("tests/data/local-ssh"))
                .args(["-S", "1/node-a,1/node-b", "--workdir"])
                .arg(d.path());
        } else {
            cmd.arg("-j2");
        }
        let st = cmd
            .arg(&exe)
            .args(["-q", "decompose-sequence"])
            .arg(format!("'{}'", s(&pat)))
            .args([
                "-o",
                s(&out),
                "--keyframe-interval",
                "6",
                "--chunk",
                "{}/4",
                ":::",
                "1",
                "2",
                "3",
                "4",
            ])
            .output()
            .expect("GNU Parallel (parallel) is installed");
        assert!(
            st.status.success(),
            "parallel ({name}): {}",
            String::from_utf8_lossy(&st.stderr)
        );
        ok(&["sequence-report", s(&out), "-q"]);
        assert_same_frames(&one, &out);
        let merged = json(&out.join("sequence.json"));
        assert_eq!(merged["summary"]["finished"], 24);
        assert_eq!(merged["summary"]["keyframes"], 4);
        assert_eq!(merged["chunks"].as_array().unwrap().len(), 4);
    }
}

/// A run killed part-way through leaves whole frames behind; the rerun
/// solves only the frames that were not finished, and the folder then
/// holds what an uninterrupted run writes.
#[test]
fn a_killed_run_resumes_with_only_the_missing_frames() {
    let d = tempfile::tempdir().unwrap();
    let pat = sequences::write_at(
        &common::root(),
        "studio.exr",
        Kind::Highlight,
        16,
        &d.path().join("in"),
        4,
    );
    let reference = d.path().join("reference");
    ok(&["decompose-sequence", s(&pat), "-o", s(&reference), "-q"]);
    let out = d.path().join("out");
    let finished = |dir: &Path| -> usize {
        std::fs::read_dir(dir)
            .map(|r| {
                r.filter(|e| e.as_ref().unwrap().path().join("report.json").is_file())
                    .count()
            })
            .unwrap_or(0)
    };
    let mut child = std::process::Command::new(bin_path())
        .args(["-q", "decompose-sequence", s(&pat), "-o", s(&out)])
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while finished(&out) < 4 && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let _ = std::process::Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    let status = child.wait().unwrap();
    let before = finished(&out);
    assert!(before >= 4, "{before} frames finished before the kill");
    assert_eq!(status.code(), Some(130), "an interrupted run exits 130");
    assert!(
        before < 16,
        "the run finished all {before} frames before the kill: the frames are too fast for this machine"
    );
    let no_partials = walk(&out)
        .iter()
        .all(|p| !p.to_string_lossy().contains(".partial") && !p.ends_with(".l3d-hdr.lock"));
    assert!(no_partials, "{:?}", walk(&out));
    ok(&["decompose-sequence", s(&pat), "-o", s(&out), "-q"]);
    let c = json(&out.join("chunks/chunk-1-of-1.json"));
    assert_eq!(c["skipped"].as_array().unwrap().len(), before);
    assert_eq!(c["solved"].as_array().unwrap().len(), 16 - before);
    assert_eq!(c["solved"][0], before as u64 + 1);
    assert_same_frames(&reference, &out);
    // Nothing left to do: a third run solves nothing.
    ok(&["decompose-sequence", s(&pat), "-o", s(&out), "-q"]);
    let c = json(&out.join("chunks/chunk-1-of-1.json"));
    assert!(c["solved"].as_array().unwrap().is_empty());
}

/// Interrupted at any moment (while reading, solving, or writing a frame's
/// files), a run exits 130 at once and leaves no temporary file or lock:
/// the worker threads are not torn down under their feet by exit handlers.
#[test]
fn interrupts_at_any_moment_exit_130_and_leave_no_partial_files() {
    let d = tempfile::tempdir().unwrap();
    let pat = sequences::write_at(
        &common::root(),
        "studio.exr",
        Kind::Highlight,
        8,
        &d.path().join("in"),
        4,
    );
    let mut interrupted = 0;
    for i in 0..24u64 {
        let out = d.path().join(format!("out-{i}"));
        let child = std::process::Command::new(bin_path())
            .args(["-q", "decompose-sequence", s(&pat), "-o", s(&out)])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Spread over the first frames: 40 ms to 500 ms.
        std::thread::sleep(std::time::Duration::from_millis(40 + 20 * i));
        let _ = std::process::Command::new("kill")
            .arg("-TERM")
            .arg(child.id().to_string())
            .status();
        let o = child.wait_with_output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        if o.status.success() {
            continue;
        }
        interrupted += 1;
        assert_eq!(
            o.status.code(),
            Some(130),
            "kill after {} ms: {e}",
            40 + 20 * i
        );
        assert_eq!(
            e.trim(),
            "l3d-hdr: interrupted: unfinished outputs removed",
            "nothing but the interruption is reported"
        );
        if out.exists() {
            let left: Vec<_> = walk(&out)
                .into_iter()
                .filter(|p| {
                    p.to_string_lossy().contains(".partial") || p.ends_with(".l3d-hdr.lock")
                })
                .collect();
            assert!(left.is_empty(), "left behind: {left:?}");
        }
    }
    assert!(
        interrupted >= 12,
        "only {interrupted} of 24 runs were interrupted"
    );
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// A frame folder of another job's settings is refused with a clear error
/// (its files kept) unless --force; missing frames, bad ranges and bad
/// chunks are errors that write nothing.
#[test]
fn other_settings_and_bad_requests_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Fade, 4, d.path());
    let out = d.path().join("out");
    ok(&["decompose-sequence", s(&pat), "-o", s(&out), "-q"]);
    let before = outputs(&out);
    let o = bin()
        .args([
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&out),
            "-q",
            "--temporal-weight",
            "0.5",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("another job") && e.contains("--force"), "{e}");
    assert_eq!(outputs(&out), before, "nothing changed");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&out),
        "-q",
        "--temporal-weight",
        "0.5",
        "--force",
    ]);
    let r = json(&out.join("frame-0002/report.json"));
    assert_eq!(r["sequence"]["temporal_weight"], 0.5);
    let fresh = d.path().join("fresh");
    for (args, want) in [
        (
            vec!["--frames", "1-9"],
            "frame 5 of the range 1-9 is missing",
        ),
        (vec!["--frames", "3-1"], "empty"),
        (vec!["--chunk", "5/4"], "chunk must be K/N"),
        (vec!["--keyframe-interval", "0"], "keyframe-interval"),
        (vec!["--views-every", "0"], "views-every"),
        (vec!["--low-pass", "0"], "low-pass"),
        (vec!["--tile", "64"], "solved whole"),
    ] {
        let mut a = vec!["decompose-sequence", s(&pat), "-o", s(&fresh), "-q"];
        a.extend(args.iter().copied());
        let o = bin().args(&a).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(want), "{args:?}: {e}");
        assert!(!fresh.exists(), "{args:?} wrote {}", fresh.display());
    }
    let o = bin()
        .args([
            "decompose-sequence",
            s(&d.path().join("in/none.%04d.exr")),
            "-o",
            s(&fresh),
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("no frames match"));
    let o = bin()
        .args(["sequence-report", s(d.path())])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("no finished sequence frames"));
}

/// The Slurm array script runs the chunk its task number names: three
/// tasks (run here one after another, with the variables Slurm sets) give
/// the files of one run.
#[test]
fn the_slurm_array_script_runs_one_chunk_per_task() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Fade, 12, d.path());
    let one = d.path().join("one");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&one),
        "-q",
        "--keyframe-interval",
        "4",
    ]);
    let out = d.path().join("slurm");
    for k in [3, 1, 2] {
        let st = std::process::Command::new("bash")
            .arg(common::root().join("scripts/slurm-sequence.sbatch"))
            .args([s(&pat), s(&out), "--keyframe-interval", "4"])
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_CPUS_PER_TASK", "2")
            .env("L3D_HDR", bin_path())
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "task {k}: {}",
            String::from_utf8_lossy(&st.stderr)
        );
        let c = json(&out.join(format!("chunks/chunk-{k}-of-3.json")));
        assert_eq!(c["frames"].as_array().unwrap().len(), 4);
        assert!(
            c["cold_starts"].as_array().unwrap().is_empty(),
            "keyframes: no unplanned cold starts"
        );
    }
    ok(&["sequence-report", s(&out), "-q"]);
    assert_same_frames(&one, &out);
    let st = std::process::Command::new("bash")
        .arg(common::root().join("scripts/slurm-sequence.sbatch"))
        .args([s(&pat), s(&out)])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(!st.status.success() && String::from_utf8_lossy(&st.stderr).contains("array job"));
}

/// Frames that stop at the iteration limit are named on stderr and in the
/// chunk's summary; frames that meet the stop rule are not.
#[test]
fn frames_stopped_at_the_iteration_limit_are_warned_of() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 3, d.path());
    let short = d.path().join("short");
    let o = bin()
        .args(["decompose-sequence", s(&pat), "-o", s(&short)])
        .args(["--max-iterations", "2", "--no-previews"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: 3 frames stopped at --max-iterations"),
        "{err}"
    );
    let chunk = json(&short.join("chunks/chunk-1-of-1.json"));
    assert_eq!(chunk["unconverged"].as_array().unwrap().len(), 3, "{chunk}");
    let full = d.path().join("full");
    let o = bin()
        .args([
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&full),
            "--no-previews",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
    let chunk = json(&full.join("chunks/chunk-1-of-1.json"));
    assert!(chunk["unconverged"].as_array().unwrap().is_empty());
}

/// On an LED display each frame's energy is its report's LED power over
/// the frame rate, and the sequence's is their sum, shown for
/// `frames / rate` seconds; compare-sequence gives both modes' energy.
#[test]
fn led_energy_per_frame_and_over_the_clip_follow_the_frame_rate() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 4, d.path());
    let out = d.path().join("seq");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&out),
        "-q",
        "--preset",
        "led-lcd",
        "--frame-rate",
        "50",
    ]);
    let r = json(&out.join("sequence.json"));
    let mut total = 0.0;
    for f in frames(&r) {
        let dir = out.join(f["dir"].as_str().unwrap());
        let rep = json(&dir.join("report.json"));
        let p = rep["backlight"]["power_w"].as_f64().unwrap();
        assert!(p > 0.0);
        assert_eq!(f["led_power_w"].as_f64().unwrap(), p);
        let e = f["energy_ws"].as_f64().unwrap();
        assert!((e - p / 50.0).abs() <= 1e-12 * p, "{e} vs {p} / 50");
        total += e;
    }
    let sum = &r["summary"];
    assert!((sum["energy_ws"].as_f64().unwrap() - total).abs() <= 1e-12 * total);
    assert!((sum["shown_for_s"].as_f64().unwrap() - 4.0 / 50.0).abs() < 1e-12);
    let mean_p = sum["mean_power_w"].as_f64().unwrap();
    assert!((mean_p - total / (4.0 / 50.0)).abs() <= 1e-9 * mean_p);
    // A uniform backlight has no LED energy.
    let plain = d.path().join("plain");
    ok(&[
        "decompose-sequence",
        s(&pat),
        "-o",
        s(&plain),
        "-q",
        "--frames",
        "1-2",
    ]);
    let r = json(&plain.join("sequence.json"));
    assert!(r["summary"]["energy_ws"].is_null() && frames(&r)[0]["energy_ws"].is_null());
    // Both modes.
    let both = d.path().join("both");
    ok(&[
        "compare-sequence",
        s(&pat),
        "-o",
        s(&both),
        "-q",
        "--preset",
        "led-lcd",
        "--frames",
        "1-2",
    ]);
    let c = json(&both.join("compare-sequence.json"));
    for mode in ["tomographic", "heuristic"] {
        assert!(
            c[mode]["summary"]["energy_ws"].as_f64().unwrap() > 0.0,
            "{mode}"
        );
    }
    let html = std::fs::read_to_string(both.join("compare-sequence.html")).unwrap();
    assert!(html.contains("LED energy (Ws)"));
    // A frame rate must be positive.
    let a = bin()
        .args([
            "decompose-sequence",
            s(&pat),
            "-o",
            s(&d.path().join("bad")),
            "--frame-rate",
            "0",
        ])
        .assert()
        .failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("--frame-rate must be > 0"), "{err}");
}

/// `compare-sequence --equal-quality`: per frame, the heuristic's power
/// and quality as its frame was written, and the least power at which the
/// optimum reaches that quality; the clip's energies are the frames'
/// powers over the frame rate, and the saving is theirs. A uniform
/// backlight is refused with nothing written.
#[test]
fn the_clips_energy_at_equal_quality_sums_its_frames() {
    let d = tempfile::tempdir().unwrap();
    let pat = studio(Kind::Highlight, 3, d.path());
    let out = d.path().join("both");
    ok(&[
        "compare-sequence",
        s(&pat),
        "-o",
        s(&out),
        "-q",
        "--preset",
        "led-lcd",
        "--frame-rate",
        "50",
        "--equal-quality",
    ]);
    let c = json(&out.join("compare-sequence.json"));
    let e = &c["equal_quality"];
    let fs = e["frames"].as_array().unwrap();
    assert_eq!(fs.len(), 3);
    let (mut heuristic, mut matched) = (0.0, 0.0);
    for (f, h) in fs.iter().zip(frames(&c["heuristic"])) {
        let hp = f["heuristic_power_w"].as_f64().unwrap();
        assert_eq!(h["led_power_w"].as_f64().unwrap(), hp);
        let p = f["equal_quality_power_w"].as_f64().expect("matched");
        let j = f["equal_quality_objective_np2"].as_f64().unwrap();
        let target = f["heuristic_objective_np2"].as_f64().unwrap();
        assert!(j <= target, "{f}");
        // The heuristic's J as written is its report's, to the written
        // layers' rounding.
        let hj = h["objective_np2"].as_f64().unwrap();
        assert!((target - hj).abs() <= 1e-3 * hj, "{target} against {hj}");
        assert!(
            p < hp,
            "the optimum needs less power than the heuristic: {f}"
        );
        heuristic += hp;
        matched += p;
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
    assert!(close(
        e["heuristic_energy_ws"].as_f64().unwrap(),
        heuristic / 50.0
    ));
    assert!(close(
        e["equal_quality_energy_ws"].as_f64().unwrap(),
        matched / 50.0
    ));
    assert!(close(
        e["saving_fraction"].as_f64().unwrap(),
        1.0 - matched / heuristic
    ));
    assert_eq!(e["matched"].as_u64(), Some(3));
    let html = std::fs::read_to_string(out.join("compare-sequence.html")).unwrap();
    assert!(html.contains("Energy at equal quality"));

    let refused = d.path().join("refused");
    let a = bin()
        .args([
            "compare-sequence",
            s(&pat),
            "-o",
            s(&refused),
            "--equal-quality",
        ])
        .assert()
        .failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(
        err.contains("LED backlight") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!refused.exists());
}
