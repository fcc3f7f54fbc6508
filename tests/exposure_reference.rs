//! The automatic exposure rule against an independent brute force
//! (tests/reference/exposure_reference.py scans the log scale on a fine
//! grid and refines it), on the bundled samples and on generated images
//! with known optima; and on `studio.exr` against every percentile rule.

mod common;

use l3d_hdr::colour::{self, Colour, ColourSettings};
use l3d_hdr::display::DisplayFile;
use l3d_hdr::target::{self, PeakRule};

/// The luminance the tool solves for: the sample read and converted to the
/// working space, as `decompose` does.
fn sample_luminance(name: &str) -> (Vec<f64>, usize, usize) {
    let img = l3d_hdr::io::read_image(
        &common::root().join("samples").join(name),
        &Default::default(),
    )
    .unwrap();
    let c = Colour::open(&ColourSettings::default()).unwrap();
    let ws = c.working_space(&ColourSettings::default()).unwrap();
    let space = c
        .input_space(
            &ColourSettings::default(),
            img.info.declared_chromaticities.as_ref(),
            false,
        )
        .unwrap();
    let mut rgb = img.rgb.clone();
    c.convert_input(&mut rgb, &space, &ws).unwrap();
    let (w, _) = c.luminance_weights(&ws).unwrap();
    (colour::luminance(&rgb, w), img.width, img.height)
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn auto_exposure_matches_a_brute_force_scan() {
    use rand::{Rng, SeedableRng};
    let display = DisplayFile::preset("paper-hdr-3")
        .unwrap()
        .resolve(&Default::default())
        .unwrap();
    let mut cases: Vec<(String, Vec<f64>, usize, usize)> = Vec::new();
    for name in ["studio.exr", "interior.exr"] {
        let (y, w, h) = sample_luminance(name);
        cases.push((name.into(), y, w, h));
    }
    // Generated: two levels further apart than the display's range (the
    // optimum splits the excess evenly), a log-normal scene wider than
    // the range, one that fits inside it (a plateau: the maximum maps to
    // peak), and one with zeros and a single bright pixel.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
    let (n, w) = (4096usize, 64usize);
    cases.push((
        "two levels".into(),
        (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 1e4 }).collect(),
        w,
        n / w,
    ));
    cases.push((
        "log-normal wide".into(),
        (0..n)
            .map(|_| {
                let g: f64 = (0..12).map(|_| rng.gen::<f64>()).sum::<f64>() - 6.0;
                (2.5 * g).exp()
            })
            .collect(),
        w,
        n / w,
    ));
    cases.push((
        "fits".into(),
        (0..n).map(|_| 0.2 + rng.gen::<f64>()).collect(),
        w,
        n / w,
    ));
    cases.push((
        "zeros and a spike".into(),
        (0..n)
            .map(|i| match i % 5 {
                0 => 0.0,
                _ if i == 7 => 5e3,
                _ => 0.1 + 0.01 * rng.gen::<f64>(),
            })
            .collect(),
        w,
        n / w,
    ));
    // Half the pixels at each level, D nepers apart against a range of R:
    // the optimum clips each by (D - R) / 2.
    let range = (display.peak_cd_m2() / display.black_cd_m2()).ln();
    let known = |name: &str| (name == "two levels").then(|| ((1e4f64.ln() - range) / 2.0).powi(2));
    let d = tempfile::tempdir().unwrap();
    let mut json = Vec::new();
    for (k, (name, y, w, h)) in cases.iter().enumerate() {
        let t = target::build(y, *w, *h, &display, PeakRule::Auto).unwrap();
        let file = d.path().join(format!("y-{k}.f64"));
        let bytes: Vec<u8> = y.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&file, bytes).unwrap();
        json.push(serde_json::json!({
            "name": name,
            "luminance": file,
            "ln_black": display.black_cd_m2().ln(),
            "ln_peak": display.peak_cd_m2().ln(),
            "log_scale": t.scale.ln(),
            "clipping_error": t.clipping_error,
            "zero_fraction": t.zero_fraction,
            "known_clipping_error": known(name),
        }));
    }
    let f = d.path().join("cases.json");
    std::fs::write(&f, serde_json::to_string(&json).unwrap()).unwrap();
    let out = common::python("exposure_reference.py", &[&f]);
    eprintln!("{out}");
    assert!(out.contains("exposure reference:"), "{out}");
}

#[test]
fn auto_exposure_clips_less_than_every_percentile_rule_on_studio() {
    let display = DisplayFile::preset("paper-hdr-3")
        .unwrap()
        .resolve(&Default::default())
        .unwrap();
    let (y, w, h) = sample_luminance("studio.exr");
    let auto = target::build(&y, w, h, &display, PeakRule::Auto).unwrap();
    let mut worst_gap = f64::INFINITY;
    for i in 0..=40 {
        let p = 90.0 + 0.25 * i as f64;
        let t = target::build(&y, w, h, &display, PeakRule::Percentile { percentile: p }).unwrap();
        assert!(
            auto.clipping_error <= t.clipping_error * (1.0 + 1e-12),
            "percentile {p}: {} < auto {}",
            t.clipping_error,
            auto.clipping_error
        );
        worst_gap = worst_gap.min(t.clipping_error - auto.clipping_error);
    }
    // The default percentile rule is far from it on this image.
    let p999 = target::build(
        &y,
        w,
        h,
        &display,
        PeakRule::Percentile { percentile: 99.9 },
    )
    .unwrap();
    assert!(p999.clipping_error > 2.0 * auto.clipping_error);
    eprintln!(
        "studio: auto {:.4} Np^2/px, 99.9th percentile {:.4}, closest percentile gap {worst_gap:.2e}",
        auto.clipping_error, p999.clipping_error
    );
}
