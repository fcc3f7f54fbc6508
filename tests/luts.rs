//! Shipped LUTs against colour-science, drive/transmittance round trips,
//! `calibrate` on synthetic wedges, LUT-derived bounds, `lut apply`.

mod common;

use assert_cmd::Command;
use l3d_hdr::lut::ResponseLut;
use std::path::{Path, PathBuf};

fn shipped_luts() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(common::root().join("luts"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            matches!(
                p.extension().and_then(|e| e.to_str()),
                Some("spi1d" | "cube" | "clf")
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
#[ignore = "needs Python with the reference packages (scripts/test runs it)"]
fn shipped_luts_match_colour_science() {
    let luts = shipped_luts();
    assert!(luts.len() >= 3, "{luts:?}");
    let x: Vec<f32> = (0..=1000)
        .map(|i| i as f32 / 1000.0)
        .chain([0.00013, 0.5001, 0.99987])
        .collect();
    let mut cases = Vec::new();
    for p in &luts {
        let lut = ResponseLut::open(p).unwrap();
        let mut rgb: Vec<f32> = x.iter().flat_map(|&v| [v, v, v]).collect();
        lut.to_transmittance(&mut rgb).unwrap();
        let out: Vec<f32> = rgb.iter().step_by(3).copied().collect();
        cases.push(serde_json::json!({"lut": p, "input": x, "output": out}));
    }
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("cases.json");
    std::fs::write(&f, serde_json::to_string(&cases).unwrap()).unwrap();
    let out = common::python("lut_reference.py", &[&f]);
    eprintln!("{out}");
    assert!(out.contains("lut reference:"));
}

#[test]
fn drive_transmittance_drive_round_trips_within_one_code_value() {
    for p in shipped_luts() {
        let lut = ResponseLut::open(&p).unwrap();
        let codes: Vec<f32> = (0..=65535u32).map(|c| c as f32 / 65535.0).collect();
        let mut rgb: Vec<f32> = codes.iter().flat_map(|&v| [v, v, v]).collect();
        lut.to_transmittance(&mut rgb).unwrap();
        lut.to_drive(&mut rgb).unwrap();
        let mut worst = 0u32;
        for (c, back) in rgb.iter().step_by(3).enumerate() {
            let b = l3d_hdr::lut::to_code16(*back) as i64;
            worst = worst.max((b - c as i64).unsigned_abs() as u32);
        }
        eprintln!("{}: worst round trip {worst} code values", p.display());
        assert!(worst <= 1, "{}: {worst} code values", p.display());
    }
}

fn calibrate(csv: &Path, lut: &Path) -> std::process::Output {
    Command::cargo_bin("l3d-hdr")
        .unwrap()
        .arg("calibrate")
        .arg(csv)
        .arg("-o")
        .arg(lut)
        .output()
        .unwrap()
}

/// A known response: film base 0.05 D, 0.55 D of ink, toe and shoulder.
fn truth(d: f64) -> f64 {
    let ink = (1.0 - d).powf(1.5) * (1.0 + 0.2 * d * (1.0 - d));
    10f64.powf(-(0.05 + 0.55 * ink))
}

#[test]
fn calibrate_recovers_a_known_curve_through_noise_and_flare() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let d = tempfile::tempdir().unwrap();
    let (backlight, flare) = (800.0, 0.6);
    let mut csv = format!("# backlight_cd_m2 = {backlight}\n# flare_cd_m2 = {flare}\n# drive_max = 255\ndrive,luminance_cd_m2\n");
    for i in 0..33 {
        let code = (i as f64 * 255.0 / 32.0).round();
        // 0.5 % multiplicative photometer noise, plus the flare.
        let noise = 1.0 + 0.005 * (rng.gen::<f64>() * 2.0 - 1.0);
        csv.push_str(&format!(
            "{code},{}\n",
            backlight * truth(code / 255.0) * noise + flare
        ));
    }
    let m = d.path().join("wedge.csv");
    std::fs::write(&m, csv).unwrap();
    let lut = d.path().join("film.spi1d");
    let o = calibrate(&m, &lut);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("t_min") && stdout.contains("lut = "),
        "{stdout}"
    );
    let r = ResponseLut::open(&lut).unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..=200 {
        let dv = i as f64 / 200.0;
        let mut px = [dv as f32; 3];
        r.to_transmittance(&mut px).unwrap();
        worst = worst.max(((px[0] as f64).log10() - truth(dv).log10()).abs());
    }
    // Stated accuracy: within 0.005 density of the true curve everywhere
    // (noise 0.005 relative = 0.002 density; flare subtracted).
    eprintln!("calibrate: worst error against the true curve {worst:.5} density");
    assert!(worst < 0.005, "worst {worst} density");
    // Without the flare correction the black level would be off by
    // flare / (backlight * t_min) = 0.6 / (800 * 0.28) = 0.3 %; with it:
    let (lo, _) = r.range().unwrap();
    assert!(
        (lo / truth(0.0) - 1.0).abs() < 0.01,
        "{lo} vs {}",
        truth(0.0)
    );
}

/// Transmittance of a fitted LUT at drive `d` (OpenColorIO reading it).
fn lut_at(r: &ResponseLut, d: f64) -> f64 {
    let mut px = [d as f32; 3];
    r.to_transmittance(&mut px).unwrap();
    px[0] as f64
}

/// The contrast `calibrate` printed ("contrast 1003.84:1").
fn printed_contrast(stdout: &str) -> f64 {
    let at = stdout.find("contrast ").expect("a contrast line") + "contrast ".len();
    let rest = &stdout[at..];
    rest[..rest.find(":1").expect(":1")].parse().unwrap()
}

/// A gamma-2.2 LCD with black leakage `1 / contrast` (the generating curve
/// of `calibration/samples/lcd-wedge.csv` at contrast 1000).
fn gamma_panel(d: f64, contrast: f64) -> f64 {
    1.0 / contrast + (1.0 - 1.0 / contrast) * d.powf(2.2)
}

/// Standard normal deviates (Box-Muller), seeded.
fn gaussian(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    use rand::Rng;
    let (u, v): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// Runs `calibrate` on `csv` and returns the LUT and the printed contrast.
fn calibrate_text(d: &Path, csv: &str) -> (ResponseLut, f64, String) {
    let m = d.join("wedge.csv");
    std::fs::write(&m, csv).unwrap();
    let lut = d.join("fit.spi1d");
    let o = calibrate(&m, &lut);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    (
        ResponseLut::open(&lut).unwrap(),
        printed_contrast(&stdout),
        stdout,
    )
}

/// Largest |t_fit / t_true - 1| over `codes` (of 255).
fn worst_relative(r: &ResponseLut, codes: &[f64], truth: impl Fn(f64) -> f64) -> (f64, f64) {
    codes
        .iter()
        .map(|&c| ((lut_at(r, c / 255.0) / truth(c / 255.0) - 1.0).abs(), c))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

#[test]
fn calibrate_keeps_the_dark_end_of_the_shipped_lcd_wedge() {
    // The shipped wedge is synthetic: gamma 2.2, 1000:1, 0.4 % noise, 39
    // patches laid out denser near black (round(255 u^2)). At every code
    // 0..=255, measured or not, the fit is within 1.5 % of the generating
    // curve (the noise is 0.4 %), and the contrast within 3 sigma of the
    // two end readings' noise (3 x 0.4 % x sqrt 2).
    let wedge = common::root().join("calibration/samples/lcd-wedge.csv");
    let text = std::fs::read_to_string(&wedge).unwrap();
    let codes: Vec<f64> = text
        .lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(codes, dark_dense_codes());
    let d = tempfile::tempdir().unwrap();
    let (r, contrast, stdout) = calibrate_text(d.path(), &text);
    let every: Vec<f64> = (0..=255).map(f64::from).collect();
    for &c in &codes {
        let e = lut_at(&r, c / 255.0) / gamma_panel(c / 255.0, 1000.0) - 1.0;
        eprintln!("code {c:3}: {:+.2} %", 100.0 * e);
    }
    let (worst, at) = worst_relative(&r, &every, |d| gamma_panel(d, 1000.0));
    eprintln!(
        "lcd wedge: worst {:.2} % at code {at} of 256, contrast {contrast}:1",
        100.0 * worst
    );
    assert!(worst < 0.015, "{:.2} % at code {at}", 100.0 * worst);
    assert!(
        (contrast / 1000.0 - 1.0).abs() < 0.017,
        "contrast {contrast}:1"
    );
    // The file states its noise, so the contrast carries its uncertainty;
    // no step between neighbouring patches is large enough to be named
    // as interpolated.
    assert!(stdout.contains("1 sigma"), "{stdout}");
    assert!(!stdout.contains("interpolated"), "{stdout}");
}

/// Codes denser near black, as a wedge for a high-contrast panel is laid
/// out: `round(255 u^2)` for 40 evenly spaced `u`.
fn dark_dense_codes() -> Vec<f64> {
    let mut c: Vec<f64> = (0..40)
        .map(|i| (255.0 * (i as f64 / 39.0).powi(2)).round())
        .collect();
    c.dedup();
    c
}

/// `n` codes evenly spaced over 0..=255 (the shipped wedge's layout for
/// `n = 18`).
fn even_codes(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (i as f64 * 255.0 / (n - 1) as f64).round())
        .collect()
}

/// Where a generated wedge is checked: at its own codes (a wedge too
/// coarse to resolve the curve between patches) or at every code.
fn check_codes(wedge: &[f64], every_code: bool) -> Vec<f64> {
    if every_code {
        (0..=255).map(f64::from).collect()
    } else {
        wedge.to_vec()
    }
}

#[test]
fn calibrate_follows_a_10000_to_1_panel() {
    use rand::SeedableRng;
    let (backlight, flare, noise) = (1000.0, 0.02, 0.004);
    for (seed, codes, every_code) in [
        (18, even_codes(18), false),
        (10_000, dark_dense_codes(), true),
    ] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut csv = format!(
            "# backlight_cd_m2 = {backlight}\n# flare_cd_m2 = {flare}\n# noise_percent = 0.4\n# drive_max = 255\ndrive,luminance_cd_m2\n"
        );
        for &c in &codes {
            let l = backlight * gamma_panel(c / 255.0, 1e4) * (1.0 + noise * gaussian(&mut rng));
            csv.push_str(&format!("{c},{:.6}\n", l + flare));
        }
        let d = tempfile::tempdir().unwrap();
        let (r, contrast, _) = calibrate_text(d.path(), &csv);
        let at = check_codes(&codes, every_code);
        let (worst, at) = worst_relative(&r, &at, |d| gamma_panel(d, 1e4));
        eprintln!(
            "10000:1 panel, {} patches: worst {:.2} % at code {at}, contrast {contrast}:1",
            codes.len(),
            100.0 * worst
        );
        assert!(
            worst < 0.015,
            "{} patches: {:.2} % at code {at}",
            codes.len(),
            100.0 * worst
        );
        // 3 sigma of the end readings' noise: 3 x 0.4 % x sqrt 2 = 1.7 %.
        assert!(
            (contrast / 1e4 - 1.0).abs() < 0.017,
            "contrast {contrast}:1"
        );
    }
}

#[test]
fn calibrate_follows_a_printers_s_curve() {
    use rand::SeedableRng;
    // A logistic in density: paper base 0.05 D, 1.6 D of ink at full
    // coverage (38:1), the steepest rise at code 128.
    let density = |d: f64| 0.05 + 1.6 / (1.0 + ((d - 0.5) / 0.1).exp());
    let truth = |d: f64| 10f64.powf(-density(d));
    let sigma_d = 0.0017; // 0.4 % in transmittance
    let want = truth(1.0) / truth(0.0);
    for (seed, codes, every_code) in [(18, even_codes(18), false), (35, even_codes(33), true)] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut csv = String::from("# noise_density = 0.0017\n# drive_max = 255\ndrive,density\n");
        for &c in &codes {
            csv.push_str(&format!(
                "{c},{:.5}\n",
                density(c / 255.0) + sigma_d * gaussian(&mut rng)
            ));
        }
        let d = tempfile::tempdir().unwrap();
        let (r, contrast, _) = calibrate_text(d.path(), &csv);
        let at = check_codes(&codes, every_code);
        let (worst, at) = worst_relative(&r, &at, truth);
        eprintln!(
            "S-curve, {} patches: worst {:.2} % at code {at}, contrast {contrast}:1 (true {want:.2}:1)",
            codes.len(),
            100.0 * worst
        );
        assert!(
            worst < 0.015,
            "{} patches: {:.2} % at code {at}",
            codes.len(),
            100.0 * worst
        );
        assert!(
            (contrast / want - 1.0).abs() < 0.017,
            "contrast {contrast}:1 vs {want}:1"
        );
    }
}

#[test]
fn calibrate_makes_non_monotone_readings_monotone_and_says_so() {
    let d = tempfile::tempdir().unwrap();
    let m = d.path().join("wedge.csv");
    std::fs::write(
        &m,
        "drive,density\n0,0.60\n0.2,0.50\n0.4,0.52\n0.6,0.30\n0.8,0.33\n1.0,0.05\n",
    )
    .unwrap();
    let lut = d.path().join("film.cube");
    let o = calibrate(&m, &lut);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("not monotone"));
    let r = ResponseLut::open(&lut).unwrap();
    let mut last = 0.0f32;
    for i in 0..=1000 {
        let mut px = [i as f32 / 1000.0; 3];
        r.to_transmittance(&mut px).unwrap();
        assert!(px[0] >= last, "not monotone at {i}");
        last = px[0];
    }
    // An existing LUT is not replaced without --force.
    let o = calibrate(&m, &lut);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    // Bad measurement files fail with one line.
    for (text, want) in [
        ("drive,luminance_cd_m2\n0,1\n1,100\n", "backlight_cd_m2"),
        ("drive,density\n0,0.5\n", "at least 2"),
        ("drive,colour\n0,1\n1,2\n", "column"),
        ("drive,density\n0,abc\n1,0.1\n", "expected numbers"),
        (
            "# noise_percent = -1\ndrive,density\n0,0.5\n1,0.1\n",
            "noise_percent",
        ),
    ] {
        let bad = d.path().join("bad.csv");
        std::fs::write(&bad, text).unwrap();
        let out = d.path().join("never.spi1d");
        let o = calibrate(&bad, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{text}: {err}");
        assert_eq!(err.trim().lines().count(), 1);
        assert!(!out.exists());
    }
}

#[test]
fn bounds_from_a_lut_are_the_ones_the_solver_respects() {
    let d = tempfile::tempdir().unwrap();
    let lut = common::root().join("luts/inkjet-film.clf");
    let (lo, hi) = ResponseLut::open(&lut).unwrap().range().unwrap();
    let display = format!(
        "version = 1\nname = \"film-lut\"\n[stack]\npitch_mm = 0.149\nspacer_index = 1.49\ngap_mm = 3.175\n[[layer]]\nlut = \"{0}\"\n[[layer]]\nlut = \"{0}\"\n[backlight]\nkind = \"uniform\"\nluminance_cd_m2 = 1000.0\n[views]\nn = 3\nfov_deg = 10.0\n",
        lut.display()
    );
    let dp = d.path().join("display.toml");
    std::fs::write(&dp, display).unwrap();
    let out = d.path().join("o");
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .args([
            "decompose",
            "-q",
            "--downsample",
            "8",
            "--peak-percentile",
            "90",
            "--display",
        ])
        .arg(&dp)
        .arg(common::root().join("samples/studio.exr"))
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for layer in r["display"]["layer"].as_array().unwrap() {
        assert!((layer["t_min"].as_f64().unwrap() - lo).abs() < 1e-12);
        assert!((layer["t_max"].as_f64().unwrap() - hi).abs() < 1e-12);
    }
    // The rear layer's transmittance stays inside [lo, hi] and reaches both.
    let img = exr::prelude::read_first_flat_layer_from_file(out.join("layer-1.exr")).unwrap();
    let t: Vec<f32> = match &img.layer_data.channel_data.list[0].sample_data {
        exr::prelude::FlatSamples::F32(v) => v.clone(),
        _ => panic!(),
    };
    let (mn, mx) = t
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(
        mn as f64 >= lo * (1.0 - 1e-6) && mx as f64 <= hi * (1.0 + 1e-6),
        "{mn} {mx} vs {lo} {hi}"
    );
    assert!(
        (mn as f64 - lo).abs() < 1e-6 * lo.max(1.0),
        "lower bound not reached: {mn} vs {lo}"
    );
}

#[test]
fn lut_apply_and_inverse_round_trip_every_channel() {
    use exr::prelude::*;
    let d = tempfile::tempdir().unwrap();
    let (w, h) = (16, 8);
    let vals = |o: f32| -> Vec<f32> {
        (0..w * h)
            .map(|i| 0.3 + 0.6 * ((i as f32 + o) % 17.0) / 17.0)
            .collect()
    };
    let chans: SmallVec<[AnyChannel<FlatSamples>; 4]> = smallvec::smallvec![
        AnyChannel::new("R", FlatSamples::F32(vals(0.0))),
        AnyChannel::new("G", FlatSamples::F32(vals(3.0))),
        AnyChannel::new(
            "B",
            FlatSamples::F16(vals(5.0).iter().map(|&v| f16::from_f32(v)).collect())
        ),
        AnyChannel::new("Y", FlatSamples::F32(vals(7.0))),
    ];
    let src = d.path().join("t.exr");
    Image::from_layer(Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(chans),
    ))
    .write()
    .to_file(&src)
    .unwrap();
    let lut = common::root().join("luts/gamma22-lcd-1000.cube");
    let drive = d.path().join("drive.exr");
    let back = d.path().join("back.exr");
    for (i, o, inv) in [(&src, &drive, true), (&drive, &back, false)] {
        let mut c = Command::cargo_bin("l3d-hdr").unwrap();
        c.args(["lut", "apply"])
            .arg(i)
            .arg("--lut")
            .arg(&lut)
            .arg("-o")
            .arg(o);
        if inv {
            c.arg("--inverse");
        }
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("4 channels"));
    }
    let read = |p: &Path| -> Vec<(String, Vec<f32>)> {
        let img = read_first_flat_layer_from_file(p).unwrap();
        img.layer_data
            .channel_data
            .list
            .iter()
            .map(|c| {
                let v = match &c.sample_data {
                    FlatSamples::F32(v) => v.clone(),
                    FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
                    FlatSamples::U32(_) => panic!(),
                };
                (c.name.to_string(), v)
            })
            .collect()
    };
    let (a, dr, b) = (read(&src), read(&drive), read(&back));
    for ((na, va), ((_, vd), (nb, vb))) in a.iter().zip(dr.iter().zip(&b)) {
        assert_eq!(na, nb);
        for i in 0..va.len() {
            // The drive value is the inverse gamma of the transmittance.
            let want = ((va[i] - 0.001) / 0.999).powf(1.0 / 2.2);
            assert!(
                (vd[i] - want).abs() < 2e-4,
                "{na}[{i}]: {} vs {want}",
                vd[i]
            );
            assert!(
                (vb[i] - va[i]).abs() < 2e-4,
                "{na}[{i}]: {} vs {}",
                vb[i],
                va[i]
            );
        }
    }
    // Replacing an output needs --force; a missing LUT is one clear error.
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .args(["lut", "apply"])
        .arg(&src)
        .arg("--lut")
        .arg(&lut)
        .arg("-o")
        .arg(&back)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--force"));
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .args(["lut", "apply"])
        .arg(&src)
        .arg("--lut")
        .arg("/nonexistent.cube")
        .arg("-o")
        .arg(d.path().join("z.exr"))
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("does not exist"));
}

/// `lut apply` changes colour channels (R, G, B, Y, bare or in a layer)
/// and copies alpha and data channels unchanged, unless --all-channels;
/// the chromaticities tag is kept.
#[test]
fn lut_apply_leaves_alpha_and_data_channels_alone() {
    use exr::prelude::*;
    let d = tempfile::tempdir().unwrap();
    let (w, h) = (8, 4);
    let vals = |o: f32| -> Vec<f32> {
        (0..w * h)
            .map(|i| 0.3 + 0.6 * ((i as f32 + o) % 7.0) / 7.0)
            .collect()
    };
    let names = [
        "A",
        "Z",
        "diffuse.R",
        "diffuse.G",
        "diffuse.B",
        "R",
        "G",
        "B",
    ];
    let chans: SmallVec<[AnyChannel<FlatSamples>; 4]> = names
        .iter()
        .enumerate()
        .map(|(k, n)| AnyChannel::new(*n, FlatSamples::F32(vals(k as f32))))
        .collect();
    let src = d.path().join("t.exr");
    let mut image = Image::from_layer(Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(chans),
    ));
    image.attributes.chromaticities = Some(exr::meta::attribute::Chromaticities {
        red: Vec2(0.713, 0.293),
        green: Vec2(0.165, 0.830),
        blue: Vec2(0.128, 0.044),
        white: Vec2(0.32168, 0.33767),
    });
    image.write().to_file(&src).unwrap();
    let lut = common::root().join("luts/gamma22-lcd-1000.cube");
    let run = |out: &Path, extra: &[&str]| -> String {
        let o = Command::cargo_bin("l3d-hdr")
            .unwrap()
            .args(["lut", "apply"])
            .arg(&src)
            .arg("--lut")
            .arg(&lut)
            .arg("--inverse")
            .arg("-o")
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let read = |p: &Path| {
        let img = read_first_flat_layer_from_file(p).unwrap();
        let chroma = img.attributes.chromaticities;
        let chans: Vec<(String, Vec<f32>)> = img
            .layer_data
            .channel_data
            .list
            .iter()
            .map(|c| match &c.sample_data {
                FlatSamples::F32(v) => (c.name.to_string(), v.clone()),
                _ => panic!("float channels"),
            })
            .collect();
        (chroma, chans)
    };
    let plain = d.path().join("plain.exr");
    assert!(run(&plain, &[]).contains("6 channels"));
    let all = d.path().join("all.exr");
    assert!(run(&all, &["--all-channels"]).contains("8 channels"));
    let (c0, a) = read(&src);
    let (c1, b) = read(&plain);
    let (_, c) = read(&all);
    assert_eq!(c0, c1, "chromaticities kept");
    for (((n, va), (_, vb)), (_, vc)) in a.iter().zip(&b).zip(&c) {
        let data = n == "A" || n == "Z";
        let drive = |v: f32| ((v - 0.001) / 0.999).powf(1.0 / 2.2);
        for i in 0..va.len() {
            let want = if data { va[i] } else { drive(va[i]) };
            assert!((vb[i] - want).abs() < 2e-4, "{n}[{i}]: {} vs {want}", vb[i]);
            assert!(
                (vc[i] - drive(va[i])).abs() < 2e-4,
                "--all-channels {n}[{i}]"
            );
        }
    }
}
