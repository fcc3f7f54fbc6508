//! LED backlights: the grid, the PSF, power, and both modes.

use l3d_hdr::backlight::{Layout, Led, LedField, LedSpec, PsfSpec};
use l3d_hdr::display::{Display, DisplayFile, DisplayOverrides};
use l3d_hdr::model::Geometry;
use l3d_hdr::projector::NormalOperator;
use l3d_hdr::solver::{self, Mode, SolverParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn spec(layout: Layout, psf: PsfSpec) -> LedSpec {
    LedSpec {
        layout,
        pitch_mm: 10.0,
        extent_mm: None,
        distance_mm: 4.0,
        cavity_index: 1.0,
        led_peak_cd_m2: 1000.0,
        min_level: 1e-3,
        drive_lut: None,
        led_power_w: 0.5,
        power_cap_w: None,
        psf,
    }
}

fn gaussian(sigma_mm: f64) -> PsfSpec {
    PsfSpec::Gaussian { sigma_mm }
}

/// The led-lcd preset at 1 mm pixels (small images, few LEDs), with
/// `layers` LCD layers 1 mm apart and any further overrides.
fn led_display(layers: usize, ov: DisplayOverrides) -> Display {
    DisplayFile::preset("led-lcd")
        .unwrap()
        .resolve(&DisplayOverrides {
            layers: Some(layers),
            gap_mm: Some(if layers > 1 { 1.0 } else { 0.0 }),
            pitch_mm: Some(1.0),
            ..ov
        })
        .unwrap()
}

#[test]
fn one_led_lit_gives_exactly_its_psf() {
    let sigma = 6.0;
    let (w, h, p) = (80, 60, 1.0);
    let cut = (2.0 * 1e6f64.ln()).sqrt() * sigma;
    for layout in [Layout::Rect, Layout::Hex] {
        let led = Led::resolve(spec(layout, gaussian(sigma))).unwrap();
        let field = LedField::new(&led, w, h, p).unwrap();
        for i in [0, field.num_leds() / 2, field.num_leds() - 1] {
            let mut u = vec![0.0; field.num_leds()];
            u[i] = 1.0;
            let s = field.sites[i];
            for got in [field.synthesize(&u), field.synthesize_reference(&u)] {
                for y in 0..h {
                    for x in 0..w {
                        let dx = (x as f64 + 0.5) * p - s.x_mm;
                        let dy = (y as f64 + 0.5) * p - s.y_mm;
                        let want = if dx.abs() <= cut && dy.abs() <= cut {
                            1000.0 * (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp()
                        } else {
                            0.0
                        };
                        let g = got[y * w + x];
                        assert!(
                            (g - want).abs() <= 1e-12 * 1000.0,
                            "{layout:?} LED {i} at ({x},{y}): {g} vs {want}"
                        );
                    }
                }
            }
        }
    }
    // The Lambertian profile (1 + r^2/h^2)^-2, through the direct path.
    let hgt = 5.0;
    let led = Led::resolve(spec(Layout::Hex, PsfSpec::Lambertian { height_mm: hgt })).unwrap();
    let field = LedField::new(&led, w, h, p).unwrap();
    let i = field.num_leds() / 2;
    let mut u = vec![0.0; field.num_leds()];
    u[i] = 1.0;
    let got = field.synthesize(&u);
    let s = field.sites[i];
    for y in 0..h {
        for x in 0..w {
            let dx = (x as f64 + 0.5) * p - s.x_mm;
            let dy = (y as f64 + 0.5) * p - s.y_mm;
            let q = 1.0 + (dx * dx + dy * dy) / (hgt * hgt);
            let v = 1.0 / (q * q);
            let want = if v < 1e-4 { 0.0 } else { 1000.0 * v };
            assert!((got[y * w + x] - want).abs() <= 1e-12 * 1000.0);
        }
    }
}

#[test]
fn separable_fast_path_matches_the_direct_sum_and_is_adjoint() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (w, h) = (97, 61);
    for layout in [Layout::Rect, Layout::Hex] {
        let led = Led::resolve(spec(layout, gaussian(4.5))).unwrap();
        let field = LedField::new(&led, w, h, 0.8).unwrap();
        let u: Vec<f64> = (0..field.num_leds()).map(|_| rng.gen::<f64>()).collect();
        let g: Vec<f64> = (0..w * h).map(|_| rng.gen::<f64>() - 0.5).collect();
        let fast = field.synthesize(&u);
        let slow = field.synthesize_reference(&u);
        let scale = slow.iter().copied().fold(0.0, f64::max);
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() <= 1e-12 * scale, "{layout:?}: {a} vs {b}");
        }
        let ta = field.adjoint(&g);
        let tb = field.adjoint_reference(&g);
        for (a, b) in ta.iter().zip(&tb) {
            assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
        }
        // <K u, g> = <u, K^T g>.
        let lhs: f64 = fast.iter().zip(&g).map(|(a, b)| a * b).sum();
        let rhs: f64 = u.iter().zip(&ta).map(|(a, b)| a * b).sum();
        assert!(
            (lhs - rhs).abs() <= 1e-9 * lhs.abs().max(1.0),
            "{lhs} vs {rhs}"
        );
    }
}

#[test]
fn grids_have_the_documented_pitch() {
    for (layout, neighbours) in [(Layout::Hex, 6), (Layout::Rect, 4)] {
        let mut s = spec(layout, gaussian(6.0));
        s.pitch_mm = 7.5;
        let led = Led::resolve(s).unwrap();
        let sites = led.positions_mm(400, 300, 0.25);
        assert!(sites.len() > 100);
        let mut interior_checked = 0;
        for (i, a) in sites.iter().enumerate() {
            let mut d: Vec<f64> = sites
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, b)| (a.x_mm - b.x_mm).hypot(a.y_mm - b.y_mm))
                .collect();
            d.sort_by(f64::total_cmp);
            // Every LED's nearest neighbour is exactly one pitch away.
            assert!((d[0] - 7.5).abs() < 1e-9, "{layout:?} LED {i}: {}", d[0]);
            let at_pitch = d.iter().filter(|x| (**x - 7.5).abs() < 1e-9).count();
            assert!(at_pitch <= neighbours);
            if at_pitch == neighbours {
                interior_checked += 1;
                // The next ring is farther: sqrt(3) p (hex) or sqrt(2) p (rect).
                let ring2 = if layout == Layout::Hex {
                    3f64.sqrt()
                } else {
                    2f64.sqrt()
                };
                assert!((d[neighbours] - ring2 * 7.5).abs() < 1e-9);
            }
        }
        assert!(interior_checked > sites.len() / 2, "{layout:?}");
    }
}

#[test]
fn full_white_is_the_nominal_backlight_away_from_the_edges() {
    let d = led_display(1, DisplayOverrides::default());
    let led = d.led.clone().unwrap();
    // 2612 cd/m^2 = 1000 * 2 pi 36 / (100 sqrt(3)/2).
    let want = 1000.0 * 2.0 * std::f64::consts::PI * 36.0 / (100.0 * 3f64.sqrt() / 2.0);
    assert!((d.backlight_cd_m2 - want).abs() < 1e-9 * want);
    let field = LedField::new(&led, 200, 160, 1.0).unwrap();
    let all_on = field.synthesize(&vec![1.0; field.num_leds()]);
    // The central 100 x 80 mm, a PSF radius from the array's edge.
    for y in 40..120 {
        for x in 50..150 {
            let r = all_on[y * 200 + x] / want;
            assert!((r - 1.0).abs() < 0.01, "ripple {r} at ({x},{y})");
        }
    }
}

fn random_target(d: &Display, w: usize, h: usize, seed: u64) -> Vec<f64> {
    // Smooth blobs plus fine texture, spanning the display's whole range.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = (d.black_cd_m2().ln(), d.peak_cd_m2().ln());
    let blobs: Vec<(f64, f64, f64, f64)> = (0..6)
        .map(|_| {
            (
                rng.gen::<f64>() * w as f64,
                rng.gen::<f64>() * h as f64,
                3.0 + rng.gen::<f64>() * 10.0,
                rng.gen::<f64>(),
            )
        })
        .collect();
    (0..w * h)
        .map(|p| {
            let (x, y) = ((p % w) as f64, (p / w) as f64);
            let mut v = 0.15 * rng.gen::<f64>();
            for &(bx, by, r, a) in &blobs {
                v += a * (-((x - bx).powi(2) + (y - by).powi(2)) / (2.0 * r * r)).exp();
            }
            let l = (lo + (hi - lo) * v.min(1.0)).exp();
            -(l / d.backlight_cd_m2).ln()
        })
        .collect()
}

fn studio_target(d: &Display, w: usize, h: usize) -> Vec<f64> {
    let img = l3d_hdr::io::read_image(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/studio.exr"),
        &Default::default(),
    )
    .unwrap();
    let f = img.width / w;
    let small = img.downsample(f);
    let y = l3d_hdr::colour::luminance(&small.rgb, l3d_hdr::colour::REC709_WEIGHTS);
    let y: Vec<f64> = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .map(|(i, j)| y[j * small.width + i])
        .collect();
    let t = l3d_hdr::target::build(
        &y,
        w,
        h,
        d,
        l3d_hdr::target::PeakRule::Percentile { percentile: 99.0 },
    )
    .unwrap();
    t.absorbance
}

fn both(
    d: &Display,
    target: &[f64],
    w: usize,
    h: usize,
) -> (
    solver::LuminanceDecomposition,
    solver::LuminanceDecomposition,
) {
    let op = NormalOperator::new(Geometry::new(d, w, h));
    let params = SolverParams {
        tolerance: Some(1e-5),
        max_iterations: 5000,
        ..Default::default()
    };
    let opt = solver::decompose_luminance(
        d,
        &op,
        target,
        Mode::Tomographic,
        &params,
        None,
        &mut |_| {},
    )
    .unwrap();
    let heu =
        solver::decompose_luminance(d, &op, target, Mode::Heuristic, &params, None, &mut |_| {})
            .unwrap();
    (opt, heu)
}

#[test]
fn heuristic_never_beats_the_led_optimum() {
    let (w, h) = (64, 32);
    for (layers, power_cap) in [(1, None), (1, Some(3.0)), (2, None)] {
        let d = led_display(
            layers,
            DisplayOverrides {
                power_cap_w: power_cap,
                ..Default::default()
            },
        );
        let targets = [
            random_target(&d, w, h, 1),
            random_target(&d, w, h, 2),
            studio_target(&d, w, h),
        ];
        for (ti, target) in targets.iter().enumerate() {
            let (opt, heu) = both(&d, target, w, h);
            let (jo, jh) = (opt.info.objective, heu.info.objective);
            assert!(
                jh >= jo * (1.0 - 1e-9),
                "{layers} layers, cap {power_cap:?}, target {ti}: heuristic {jh} < optimum {jo}"
            );
            assert!(opt.info.led_optimality.unwrap() < 1e-3, "{:?}", opt.info);
            // Both respect the power cap.
            if let Some(cap) = power_cap {
                for s in [&opt, &heu] {
                    let p = s.led.as_ref().unwrap().power_w;
                    assert!(p <= cap * (1.0 + 1e-9), "power {p} W over the cap {cap} W");
                }
            }
        }
    }
}

#[test]
fn power_cap_binds_and_costs_error() {
    let (w, h) = (64, 32);
    let free = led_display(1, DisplayOverrides::default());
    let target = random_target(&free, w, h, 3);
    let (opt_free, _) = both(&free, &target, w, h);
    let used = opt_free.led.as_ref().unwrap().power_w;
    let cap = 0.5 * used;
    let capped = led_display(
        1,
        DisplayOverrides {
            power_cap_w: Some(cap),
            ..Default::default()
        },
    );
    let (opt_cap, heu_cap) = both(&capped, &target, w, h);
    let p = opt_cap.led.as_ref().unwrap().power_w;
    assert!(
        p <= cap * (1.0 + 1e-9) && p >= 0.99 * cap,
        "{p} vs cap {cap}"
    );
    assert!(heu_cap.led.as_ref().unwrap().power_w <= cap * (1.0 + 1e-9));
    assert!(opt_cap.info.objective > opt_free.info.objective);
    // A cap below the LEDs' floor is an error naming the numbers.
    let tiny = led_display(
        1,
        DisplayOverrides {
            power_cap_w: Some(1e-6),
            ..Default::default()
        },
    );
    let op = NormalOperator::new(Geometry::new(&tiny, w, h));
    let e = solver::decompose_luminance(
        &tiny,
        &op,
        &target,
        Mode::Tomographic,
        &SolverParams::default(),
        None,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("power cap") && e.contains("floor"), "{e}");
}

#[test]
fn bad_led_parameters_are_rejected_by_name() {
    for (s, needle) in [
        (
            LedSpec {
                pitch_mm: 0.0,
                ..spec(Layout::Hex, gaussian(6.0))
            },
            "LED pitch",
        ),
        (
            LedSpec {
                min_level: 0.0,
                ..spec(Layout::Hex, gaussian(6.0))
            },
            "min_level",
        ),
        (spec(Layout::Hex, gaussian(-1.0)), "sigma"),
        (
            LedSpec {
                power_cap_w: Some(-3.0),
                ..spec(Layout::Rect, gaussian(6.0))
            },
            "power cap",
        ),
    ] {
        let e = Led::resolve(s).unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
    }
    // A PSF too narrow for the pitch leaves pixels dark.
    let led = Led::resolve(spec(Layout::Rect, gaussian(0.3))).unwrap();
    let e = LedField::new(&led, 50, 50, 1.0).unwrap_err().to_string();
    assert!(e.contains("gets no light"), "{e}");
}

#[test]
fn measured_psf_reproduces_the_profile_it_was_sampled_from() {
    // A Gaussian of sigma 6 mm sampled at 0.25 mm on 129 x 129 pixels.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("psf.exr");
    let (n, pitch, sigma) = (129usize, 0.25, 6.0);
    let c = (n as f64 - 1.0) / 2.0;
    let y: Vec<f32> = (0..n * n)
        .map(|p| {
            let dx = ((p % n) as f64 - c) * pitch;
            let dy = ((p / n) as f64 - c) * pitch;
            (2.0 * (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp()) as f32
        })
        .collect();
    let chans = vec![("B", y.clone()), ("G", y.clone()), ("R", y)];
    l3d_hdr::io::write::write_exr(
        &path,
        n,
        n,
        chans,
        l3d_hdr::io::write::ExrPrecision::Float,
        l3d_hdr::io::write::ExrCompression::Piz,
        None,
    )
    .unwrap();
    let mut s = spec(
        Layout::Hex,
        PsfSpec::Measured {
            path: path.clone(),
            pitch_mm: pitch,
        },
    );
    s.pitch_mm = 5.0;
    let led = Led::resolve(s).unwrap();
    let field = LedField::new(&led, 80, 60, 0.5).unwrap();
    let i = field.num_leds() / 2;
    let mut u = vec![0.0; field.num_leds()];
    u[i] = 1.0;
    let got = field.synthesize(&u);
    let site = field.sites[i];
    let half = c * pitch;
    let mut checked = 0;
    for yy in 0..60 {
        for xx in 0..80 {
            let dx = (xx as f64 + 0.5) * 0.5 - site.x_mm;
            let dy = (yy as f64 + 0.5) * 0.5 - site.y_mm;
            let g = got[yy * 80 + xx] / 1000.0;
            if dx.abs() < half - pitch && dy.abs() < half - pitch {
                // Normalised to peak 1; bilinear between samples.
                let want = (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp();
                assert!((g - want).abs() < 1e-3, "({dx}, {dy}): {g} vs {want}");
                checked += 1;
            } else if dx.abs() > half + pitch || dy.abs() > half + pitch {
                assert_eq!(g, 0.0, "outside the PSF image at ({dx}, {dy})");
            }
        }
    }
    assert!(checked > 1000);
    // The integral sets the nominal full white: 2 pi sigma^2 within the
    // image's truncation (2.7 sigma) and the sampling.
    let ratio = led.psf_integral_mm2() / (2.0 * std::f64::consts::PI * sigma * sigma);
    assert!((ratio - 1.0).abs() < 0.03, "{ratio}");
    // An encoded (8-bit) image is refused.
    let png = dir.path().join("psf.png");
    image::RgbImage::from_pixel(9, 9, image::Rgb([200, 200, 200]))
        .save(&png)
        .unwrap();
    let e = Led::resolve(spec(
        Layout::Hex,
        PsfSpec::Measured {
            path: png,
            pitch_mm: 1.0,
        },
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("linear"), "{e}");
}

#[test]
fn decompose_writes_led_drive_values_through_the_drive_lut() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let lut = root.join("luts/gamma22-lcd-1000.cube");
    let text = std::fs::read_to_string(root.join("calibration/presets/led-lcd.toml"))
        .unwrap()
        .replace(
            "led_power_w = 0.5",
            &format!("led_power_w = 0.5\ndrive_lut = \"{}\"", lut.display()),
        );
    let display = dir.path().join("led.toml");
    std::fs::write(&display, text).unwrap();
    let out = dir.path().join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_l3d-hdr"))
        .args([
            "decompose",
            "-q",
            "--downsample",
            "8",
            "--peak-percentile",
            "99",
        ])
        .arg(root.join("samples/studio.exr"))
        .arg("--display")
        .arg(&display)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(out.join("backlight.exr").is_file());
    let csv = std::fs::read_to_string(out.join("leds.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "led,row,x_mm,y_mm,level,drive,code16,power_w"
    );
    let mut power = 0.0;
    let mut n = 0;
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
        let (level, drive, code, p) = (f[4], f[5], f[6], f[7]);
        // The LUT: light = 0.001 + 0.999 drive^2.2.
        let back = 0.001 + 0.999 * drive.powf(2.2);
        assert!(
            (back - level).abs() < 2e-4 * level.max(0.01),
            "{level} -> {drive}"
        );
        assert!((code - (drive * 65535.0).round()).abs() <= 1.0);
        assert!((p - 0.5 * level).abs() < 1e-6);
        power += p;
        n += 1;
    }
    assert_eq!(n, r["backlight"]["leds"].as_u64().unwrap() as usize);
    assert!((power - r["backlight"]["power_w"].as_f64().unwrap()).abs() < 1e-3);
    assert!(r["solver"]["led_optimality"].as_f64().unwrap() <= 1e-5);
}

/// The memory plan's count of an LED solve ([`Led::footprint`]) against
/// the field as built: the same LEDs, and at least the PSF taps the
/// separable kernels hold, within the rounding of a tap count per pixel.
#[test]
fn the_footprint_counts_the_leds_and_taps_the_field_holds() {
    for layout in [Layout::Rect, Layout::Hex] {
        for (pitch_mm, sigma_mm) in [(0.3, 6.0), (1.0, 6.0), (10.0, 6.0), (2.0, 0.8)] {
            for (w, h) in [(64, 48), (100, 30)] {
                let mut s = spec(layout, gaussian(sigma_mm));
                s.pitch_mm = pitch_mm;
                let led = Led::resolve(s).unwrap();
                let field = LedField::new(&led, w, h, 0.2745).unwrap();
                let f = led.footprint(w, h, 0.2745);
                let case = format!("{layout:?} pitch {pitch_mm} sigma {sigma_mm} {w}x{h}");
                assert_eq!(f.leds, field.num_leds() as u64, "{case}");
                let (x, y) = field.kernel_taps();
                assert!(f.x_taps >= x && f.y_taps >= y, "{case}: {f:?} {x} {y}");
                // At most one tap per pixel and grid row over, or 10 %.
                let slack = |n: u64| n / 10 + f.row_pixels;
                assert!(f.x_taps <= x + slack(x), "{case}: {f:?} {x}");
                assert!(f.y_taps <= y + slack(y), "{case}: {f:?} {y}");
            }
        }
    }
    // The direct path (non-Gaussian PSFs) holds no kernel.
    let led = Led::resolve(spec(Layout::Hex, PsfSpec::Lambertian { height_mm: 5.0 })).unwrap();
    assert_eq!(
        LedField::new(&led, 64, 48, 1.0).unwrap().kernel_taps(),
        (0, 0)
    );
    assert_eq!(led.footprint(64, 48, 1.0).x_taps, 0);
}
