//! Never panic, never abort, never allocate past the budget: deterministic
//! mutants (tests/common/mutate.rs) of small valid files of every kind the
//! tool reads, through the readers in process under `catch_unwind`, and a
//! sample of them through the real binary (`l3d-hdr inspect`) in child
//! processes, which also catch aborts and measure peak memory; and
//! mutated light-field view folders (a view or `parameters.cfg`
//! mutated, dropped or duplicated) through the view reader. A longer run:
//! `cargo run --release --example soak -- --minutes 10`.

mod common;

#[path = "common/mutate.rs"]
mod mutate;

#[path = "common/broken_views.rs"]
mod broken_views;

use std::path::Path;
use std::time::{Duration, Instant};

/// The readers' memory budget for the suite.
const BUDGET_MIB: u64 = 64;
const SEED: u64 = 0x19;
const MUTANTS: usize = 12_000;

/// Read `path` as `decompose` would; the error, if any, as its message.
fn read(path: &Path, ext: &str) -> Result<(), String> {
    if ext == "toml" {
        return l3d_hdr::display::DisplayFile::read(path)
            .and_then(|f| f.resolve(&Default::default()))
            .map(|_| ())
            .map_err(|e| e.to_string());
    }
    l3d_hdr::pipeline::inspect(path, BUDGET_MIB)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn no_mutant_panics_in_process() {
    let seeds = mutate::seeds();
    assert!(seeds.len() >= 25, "{} seeds", seeds.len());
    let d = tempfile::tempdir().unwrap();
    let mut rng = mutate::rng(SEED);
    let (mut ok, mut err) = (0usize, 0usize);
    let mut panics = Vec::new();
    let mut multi_line = Vec::new();
    let mut slowest = (Duration::ZERO, String::new());
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let t0 = Instant::now();
    for i in 0..MUTANTS {
        let seed = &seeds[i % seeds.len()];
        let bytes = mutate::mutate(seed, &mut rng);
        let path = d.path().join(format!("m.{}", seed.ext));
        std::fs::write(&path, &bytes).unwrap();
        let t = Instant::now();
        match std::panic::catch_unwind(|| read(&path, seed.ext)) {
            Ok(Ok(())) => ok += 1,
            Ok(Err(msg)) => {
                err += 1;
                if msg.is_empty() || msg.contains('\n') {
                    multi_line.push(format!("mutant {i} of {}: {msg:?}", seed.name));
                }
            }
            Err(_) => {
                let keep = d
                    .path()
                    .join(format!("panic-{i}-{}.{}", seed.name, seed.ext));
                std::fs::write(&keep, &bytes).unwrap();
                panics.push(format!("mutant {i} of {} ({})", seed.name, keep.display()));
            }
        }
        let dt = t.elapsed();
        if dt > slowest.0 {
            slowest = (dt, format!("mutant {i} of {}", seed.name));
        }
    }
    std::panic::set_hook(hook);
    eprintln!(
        "mutation suite: {MUTANTS} mutants of {} seeds (seed {SEED:#x}) in {:.1} s: {ok} read, {err} clear errors, {} panics; slowest {:.3} s ({})",
        seeds.len(),
        t0.elapsed().as_secs_f64(),
        panics.len(),
        slowest.0.as_secs_f64(),
        slowest.1
    );
    assert!(panics.is_empty(), "{panics:#?}");
    assert!(
        multi_line.is_empty(),
        "not one-line errors: {multi_line:#?}"
    );
    assert!(
        slowest.0 < Duration::from_secs(5),
        "{} took {:?}",
        slowest.1,
        slowest.0
    );
    // The mutations reach both outcomes.
    assert!(
        ok > MUTANTS / 50 && err > MUTANTS / 4,
        "{ok} read, {err} errors"
    );
}

#[test]
fn no_mutant_aborts_or_overspends_in_a_child_process() {
    let seeds = mutate::seeds();
    let d = tempfile::tempdir().unwrap();
    let bin = assert_cmd::cargo::cargo_bin("l3d-hdr");
    let mut rng = mutate::rng(SEED ^ 0xC41D);
    let (mut ok, mut err) = (0usize, 0usize);
    let mut peak_kib = 0u64;
    let n = 2 * seeds.len() * 6;
    for i in 0..n {
        let seed = &seeds[i % seeds.len()];
        let bytes = mutate::mutate(seed, &mut rng);
        let path = d.path().join(format!("c{i}.{}", seed.ext));
        std::fs::write(&path, &bytes).unwrap();
        let out = std::process::Command::new(&bin)
            .arg("inspect")
            .arg(&path)
            .args(["--max-memory", &BUDGET_MIB.to_string()])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => {
                ok += 1;
                let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
                if let Some(kib) = v["peak_rss_kib"].as_u64() {
                    peak_kib = peak_kib.max(kib);
                }
            }
            Some(c) if (1..100).contains(&c) => {
                err += 1;
                assert_eq!(
                    stderr.trim().lines().count(),
                    1,
                    "mutant {i} of {}: {stderr}",
                    seed.name
                );
                assert!(
                    !stderr.contains("panicked"),
                    "mutant {i} of {}: {stderr}",
                    seed.name
                );
            }
            other => {
                let keep = d
                    .path()
                    .join(format!("abort-{i}-{}.{}", seed.name, seed.ext));
                std::fs::write(&keep, &bytes).unwrap();
                panic!(
                    "mutant {i} of {} ended with {other:?} ({}): {stderr}",
                    seed.name,
                    keep.display()
                );
            }
        }
    }
    eprintln!(
        "child harness: {n} mutants: {ok} read, {err} clear errors, peak RSS {peak_kib} KiB (budget {BUDGET_MIB} MiB)"
    );
    // The budget plus the process's own baseline (code, OpenColorIO).
    assert!(
        peak_kib < (BUDGET_MIB + 64) << 10,
        "peak RSS {peak_kib} KiB"
    );
}

/// Mutants of light-field view folders: an HCI folder of 3 x 3 PNG views
/// with its `parameters.cfg`, and a numbered one. Each mutant changes one
/// file of a fresh copy: its bytes mutated as the file mutants are (text
/// mutations for `parameters.cfg`), or the file removed, or copied under
/// the next free number. `discover` and `read_views` never panic and
/// every error is one line.
#[test]
fn no_view_folder_mutant_panics() {
    use l3d_hdr::io::ReadOptions;
    use l3d_hdr::lightfield::views::{discover, read_views, ViewsOptions};
    use rand::Rng;
    const FOLDER_MUTANTS: usize = 600;
    let d = tempfile::tempdir().unwrap();
    let n = 3;
    let png = |w: u32, h: u32| {
        let mut b = Vec::new();
        image::RgbImage::from_fn(w, h, |x, y| image::Rgb([40 * x as u8, 60 * y as u8, 100]))
            .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
            .unwrap();
        b
    };
    let view = png(6, 4);
    let hci: Vec<(String, Vec<u8>)> = (0..n * n)
        .map(|k| (format!("input_Cam{k:03}.png"), view.clone()))
        .chain([(
            "parameters.cfg".to_string(),
            broken_views::hci_parameters(n, 6, 4).into_bytes(),
        )])
        .collect();
    let numbered: Vec<(String, Vec<u8>)> = (1..=n * n)
        .map(|k| (format!("lf-{k:02}.png"), view.clone()))
        .collect();
    let folders = [("hci", hci), ("numbered", numbered)];
    let mut rng = mutate::rng(SEED + 1);
    let (mut ok, mut err) = (0usize, 0usize);
    let mut bad = Vec::new();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for i in 0..FOLDER_MUTANTS {
        let (kind, files) = &folders[i % folders.len()];
        let dir = d.path().join(format!("m{i}"));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in files {
            std::fs::write(dir.join(name), bytes).unwrap();
        }
        let (name, bytes) = &files[rng.gen_range(0..files.len())];
        match rng.gen_range(0..10) {
            0 => std::fs::remove_file(dir.join(name)).unwrap(),
            1 => {
                let extra = if *kind == "hci" {
                    format!("input_Cam{:03}.png", n * n)
                } else {
                    format!("lf-{:02}.png", n * n + 1)
                };
                std::fs::write(dir.join(extra), bytes).unwrap();
            }
            _ => {
                let seed = mutate::Seed {
                    name: name.clone(),
                    ext: if name.ends_with(".cfg") {
                        "toml"
                    } else {
                        "png"
                    },
                    bytes: bytes.clone(),
                };
                std::fs::write(dir.join(name), mutate::mutate(&seed, &mut rng)).unwrap();
            }
        }
        let read = ReadOptions {
            max_bytes: Some(BUDGET_MIB << 20),
            ..Default::default()
        };
        let result = std::panic::catch_unwind(|| {
            discover(&dir, &ViewsOptions::default())
                .and_then(|files| read_views(&files, &read))
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
        match result {
            Ok(Ok(())) => ok += 1,
            Ok(Err(msg)) => {
                err += 1;
                if msg.is_empty() || msg.contains('\n') {
                    bad.push(format!("{kind} mutant {i} ({name}): {msg:?}"));
                }
            }
            Err(_) => bad.push(format!(
                "{kind} mutant {i} ({name}) panicked, kept in {}",
                dir.display()
            )),
        }
        if bad.is_empty() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
    std::panic::set_hook(hook);
    eprintln!("view folders: {FOLDER_MUTANTS} mutants: {ok} read, {err} clear errors");
    assert!(bad.is_empty(), "{bad:#?}");
    // PNG checksums turn most byte mutations into errors: 1 % still read.
    assert!(
        ok >= FOLDER_MUTANTS / 100 && err > FOLDER_MUTANTS / 4,
        "{ok} read, {err} errors"
    );
}
