//! The real binary in temporary folders: the bundled sample, generated
//! files of every supported kind, and every broken input in tests/invalid/.

mod common;

use assert_cmd::Command;
use exr::prelude::*;
use std::path::{Path, PathBuf};

fn bin() -> Command {
    Command::cargo_bin("l3d-hdr").unwrap()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// Decompose `input` with small-cone options, returning the output folder.
fn decompose_ok(input: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut cmd = bin();
    cmd.arg("decompose").arg(input).arg("-o").arg(out).arg("-q");
    cmd.args(extra);
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "decompose {} failed: {}",
        input.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let r = report(out);
    let nl = r["display"]["layer"].as_array().unwrap().len();
    for k in 0..nl {
        for ext in ["exr", "tif", "png"] {
            assert!(
                out.join(format!("layer-{k}.{ext}")).is_file(),
                "layer-{k}.{ext}"
            );
        }
    }
    for f in r["outputs"].as_array().unwrap() {
        assert!(out.join(f.as_str().unwrap()).is_file(), "{f}");
    }
    // No temporary file is left behind.
    for e in std::fs::read_dir(out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".partial"), "{name}");
    }
    r
}

/// The channels of an EXR's first part, in the file's (sorted) order.
fn exr_first_part(path: &Path) -> SmallVec<[AnyChannel<FlatSamples>; 4]> {
    read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .unwrap()
        .layer_data
        .channel_data
        .list
}

/// The float channels of an EXR's first part, as `(name, samples)` in
/// the file's (sorted) order.
fn exr_channels(path: &Path) -> Vec<(String, Vec<f32>)> {
    exr_first_part(path)
        .iter()
        .map(|c| match &c.sample_data {
            FlatSamples::F32(v) => (c.name.to_string(), v.clone()),
            FlatSamples::F16(v) => (c.name.to_string(), v.iter().map(|h| h.to_f32()).collect()),
            _ => panic!("{}: float samples expected", c.name),
        })
        .collect()
}

/// Whether every channel of an EXR holds half floats (else all float).
fn exr_is_half(path: &Path) -> bool {
    let list = exr_first_part(path);
    let half = list
        .iter()
        .filter(|c| matches!(c.sample_data, FlatSamples::F16(_)))
        .count();
    let float = list
        .iter()
        .filter(|c| matches!(c.sample_data, FlatSamples::F32(_)))
        .count();
    assert_eq!(half + float, list.len());
    assert!(half == 0 || float == 0, "mixed sample types in {path:?}");
    half > 0
}

/// The compression an EXR's first part is stored with.
fn exr_compression(path: &Path) -> Compression {
    exr::meta::MetaData::read_from_file(path, false)
        .unwrap()
        .headers[0]
        .compression
}

fn exr_channel(path: &Path, name: &str) -> Vec<f32> {
    exr_channels(path)
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap()
        .1
}

/// A small HDR test pattern: a dim gradient with a bright patch and colour.
fn pattern(w: usize, h: usize) -> Vec<[f32; 3]> {
    (0..w * h)
        .map(|p| {
            let (x, y) = ((p % w) as f32 / w as f32, (p / w) as f32 / h as f32);
            let base = 0.05 + 0.5 * x * y;
            let bright = if (x - 0.6).abs() < 0.15 && (y - 0.5).abs() < 0.2 {
                4.0
            } else {
                0.0
            };
            [
                base + bright,
                0.8 * base + bright,
                0.5 * base + 0.6 * bright,
            ]
        })
        .collect()
}

fn write_exr_rgb(
    path: &Path,
    w: usize,
    h: usize,
    compression: Compression,
    tiled: bool,
    half: bool,
    alpha: bool,
) {
    let px = pattern(w, h);
    let chan = |name: &str, c: usize| {
        let v: Vec<f32> = px.iter().map(|p| p[c]).collect();
        if half {
            AnyChannel::new(
                name,
                FlatSamples::F16(v.iter().map(|&x| f16::from_f32(x)).collect()),
            )
        } else {
            AnyChannel::new(name, FlatSamples::F32(v))
        }
    };
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> =
        smallvec::smallvec![chan("R", 0), chan("G", 1), chan("B", 2)];
    if alpha {
        list.push(AnyChannel::new("A", FlatSamples::F32(vec![1.0; w * h])));
    }
    let enc = Encoding {
        compression,
        blocks: if tiled {
            Blocks::Tiles(Vec2(16, 16))
        } else {
            Blocks::ScanLines
        },
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        enc,
        AnyChannels::sort(list),
    );
    Image::from_layer(layer).write().to_file(path).unwrap();
}

const W: usize = 40;
const H: usize = 24;
const FAST: &[&str] = &["--views", "3"];

#[test]
fn bundled_dwab_sample_default_preset() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let sample = common::root().join("samples/studio.exr");
    let r = decompose_ok(&sample, &out, &["--downsample", "4"]);
    assert_eq!(r["display"]["name"], "paper-hdr-3");
    assert!(r["input"]["compression"]
        .as_str()
        .unwrap()
        .starts_with("DWAB"));
    assert_eq!(r["input"]["width"], 1024);
    assert_eq!(r["input"]["solved_width"], 256);
    assert!(r["input"]["invalid_samples"]["negative"].as_u64().unwrap() > 0);
    assert!(r["solver"]["converged"].as_bool().unwrap());
    assert!(r["objective"].as_f64().unwrap() > 0.0);
    // The default stop: the duality gap certifies J within 0.1 %.
    let (j, gap) = (
        r["objective"].as_f64().unwrap(),
        r["solver"]["gap"].as_f64().unwrap(),
    );
    assert_eq!(r["solver"]["gap_tolerance"], 1e-3);
    assert!(gap > 0.0 && gap <= 1e-3 * (j - gap), "J {j} gap {gap}");
    assert_eq!(r["solver"]["relative_gap"], gap / (j - gap));
    assert_eq!(r["metrics"]["per_view"].as_array().unwrap().len(), 49);
    for v in ["view-0-0", "view-6-0", "view-0-6", "view-6-6", "view-3-3"] {
        assert!(out.join(format!("{v}.exr")).is_file(), "{v}");
        // Views are half floats by default; layers stay float.
        assert!(exr_is_half(&out.join(format!("{v}.exr"))), "{v}");
    }
    assert!(!exr_is_half(&out.join("layer-0.exr")));
    // Float layers are written uncompressed, half views with PIZ.
    for k in 0..3 {
        let p = out.join(format!("layer-{k}.exr"));
        assert_eq!(exr_compression(&p), Compression::Uncompressed, "{p:?}");
    }
    assert_eq!(exr_compression(&out.join("view-3-3.exr")), Compression::PIZ);
    assert!(r["tool"]["opencolorio_version"]
        .as_str()
        .unwrap()
        .starts_with('2'));
    // The front layer has R, G, B and Y; a rear one only Y.
    let names: Vec<String> = exr_channels(&out.join("layer-0.exr"))
        .into_iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(names, ["B", "G", "R", "Y"]);
    let names: Vec<String> = exr_channels(&out.join("layer-2.exr"))
        .into_iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(names, ["Y"]);
}

#[test]
fn every_exr_flavour_decomposes() {
    let d = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Compression, bool, bool, bool)> = vec![
        (
            "none-f32-scan",
            Compression::Uncompressed,
            false,
            false,
            false,
        ),
        ("rle-f16-tiled", Compression::RLE, true, true, false),
        ("zip1-f32-rgba", Compression::ZIP1, false, false, true),
        ("zip16-f16-tiled", Compression::ZIP16, true, true, false),
        ("piz-f16-rgba", Compression::PIZ, false, true, true),
        ("pxr24-f32", Compression::PXR24, false, false, false),
        ("b44-f16", Compression::B44, false, true, false),
        ("b44a-f16-tiled", Compression::B44A, true, true, false),
        ("dwaa-f16", Compression::DWAA(None), false, true, false),
        (
            "dwab-f32-tiled",
            Compression::DWAB(None),
            true,
            false,
            false,
        ),
    ];
    let mut objectives = Vec::new();
    for (name, c, tiled, half, alpha) in cases {
        let p = d.path().join(format!("{name}.exr"));
        write_exr_rgb(&p, W, H, c, tiled, half, alpha);
        let r = decompose_ok(&p, &d.path().join(name), FAST);
        assert_eq!(
            r["input"]["sample_type"],
            if half { "f16" } else { "f32" },
            "{name}"
        );
        objectives.push((name, r["objective"].as_f64().unwrap()));
    }
    // Lossless files of the same pattern give the same problem.
    let lossless: Vec<f64> = objectives
        .iter()
        .filter(|(n, _)| n.contains("f32") && !n.contains("pxr24") && !n.contains("dwa"))
        .map(|x| x.1)
        .collect();
    for o in &lossless {
        assert!(
            (o - lossless[0]).abs() <= 1e-9 * lossless[0],
            "{objectives:?}"
        );
    }
}

#[test]
fn luminance_only_exr_gives_a_neutral_front_layer() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("y.exr");
    let y: Vec<f32> = pattern(W, H).iter().map(|p| p[0]).collect();
    let layer = Layer::new(
        (W, H),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(smallvec::smallvec![AnyChannel::new(
            "Y",
            FlatSamples::F32(y)
        )]),
    );
    Image::from_layer(layer).write().to_file(&p).unwrap();
    let out = d.path().join("o");
    let r = decompose_ok(&p, &out, FAST);
    assert_eq!(r["input"]["channels"], serde_json::json!(["Y"]));
    let get = |n: &str| exr_channel(&out.join("layer-0.exr"), n);
    let (r_, g_, b_) = (get("R"), get("G"), get("B"));
    for i in 0..W * H {
        assert!((r_[i] - g_[i]).abs() < 1e-6 && (g_[i] - b_[i]).abs() < 1e-6);
    }
}

#[test]
fn multipart_and_data_window() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("multi.exr");
    let px = pattern(W, H);
    let rgb = |s: f32| -> SmallVec<[AnyChannel<FlatSamples>; 4]> {
        smallvec::smallvec![
            AnyChannel::new("R", FlatSamples::F32(px.iter().map(|q| s * q[0]).collect())),
            AnyChannel::new("G", FlatSamples::F32(px.iter().map(|q| s * q[1]).collect())),
            AnyChannel::new("B", FlatSamples::F32(px.iter().map(|q| s * q[2]).collect())),
        ]
    };
    let depth = Layer::new(
        (W, H),
        LayerAttributes::named("depth"),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(smallvec::smallvec![AnyChannel::new(
            "Z",
            FlatSamples::F32(vec![1.0; W * H])
        )]),
    );
    let mut beauty_attrs = LayerAttributes::named("beauty");
    beauty_attrs.layer_position = Vec2(10, -7);
    let beauty = Layer::new(
        (W, H),
        beauty_attrs,
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(rgb(1.0)),
    );
    let mut diffuse_attrs = LayerAttributes::named("diffuse");
    diffuse_attrs.layer_position = Vec2(10, -7);
    let diffuse = Layer::new(
        (W, H),
        diffuse_attrs,
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(rgb(0.25)),
    );
    Image::from_layers(
        ImageAttributes::new(IntegerBounds::new((0, -7), (60, 40))),
        vec![depth, beauty, diffuse],
    )
    .write()
    .to_file(&p)
    .unwrap();
    // Default: the first part with colour channels.
    let r = decompose_ok(&p, &d.path().join("a"), FAST);
    assert_eq!(r["input"]["part"], "beauty");
    assert_eq!(
        r["input"]["data_window_origin"],
        serde_json::json!([10, -7])
    );
    // --part picks another.
    let r2 = decompose_ok(
        &p,
        &d.path().join("b"),
        &["--views", "3", "--part", "diffuse"],
    );
    assert_eq!(r2["input"]["part"], "diffuse");
    // Percentile scaling makes the two identical problems.
    assert!((r["objective"].as_f64().unwrap() - r2["objective"].as_f64().unwrap()).abs() < 1e-9);
    // A missing part is an error naming the parts.
    let o = bin()
        .args([
            "decompose",
            p.to_str().unwrap(),
            "--part",
            "nope",
            "-q",
            "-o",
        ])
        .arg(d.path().join("c"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("beauty"));
    assert!(!d.path().join("c").exists());
}

#[test]
fn hdr_pfm_png_and_tiff_inputs() {
    let d = tempfile::tempdir().unwrap();
    let px = pattern(W, H);
    // Radiance HDR.
    let hdr = d.path().join("a.hdr");
    let buf = image::Rgb32FImage::from_fn(W as u32, H as u32, |x, y| {
        image::Rgb(px[y as usize * W + x as usize])
    });
    image::DynamicImage::ImageRgb32F(buf).save(&hdr).unwrap();
    let r = decompose_ok(&hdr, &d.path().join("hdr"), FAST);
    assert_eq!(r["input"]["format"], "hdr");
    // PFM (bottom-up rows, little-endian).
    let pfm = d.path().join("a.pfm");
    let mut bytes = format!("PF\n{W} {H}\n-1.0\n").into_bytes();
    for y in (0..H).rev() {
        for x in 0..W {
            for v in px[y * W + x] {
                bytes.extend(v.to_le_bytes());
            }
        }
    }
    std::fs::write(&pfm, bytes).unwrap();
    let r_pfm = decompose_ok(&pfm, &d.path().join("pfm"), FAST);
    assert_eq!(r_pfm["input"]["format"], "pfm");
    // The same pixels as float EXR give the same objective (PFM row order).
    let exr_path = d.path().join("a.exr");
    write_exr_rgb(&exr_path, W, H, Compression::ZIP16, false, false, false);
    let r_exr = decompose_ok(&exr_path, &d.path().join("exr"), FAST);
    assert!(
        (r_pfm["objective"].as_f64().unwrap() - r_exr["objective"].as_f64().unwrap()).abs() < 1e-12
    );
    // 16-bit PNG and TIFF: encoded, linearised by OCIO from sRGB.
    let enc =
        image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(W as u32, H as u32, |x, y| {
            let v = ((x as f32 / W as f32) * 60000.0) as u16 + (y as u16) * 10;
            image::Rgb([v, v / 2, 65535 - v])
        });
    for ext in ["png", "tif"] {
        let p = d.path().join(format!("a.{ext}"));
        enc.save(&p).unwrap();
        let r = decompose_ok(&p, &d.path().join(ext), FAST);
        assert_eq!(r["input"]["encoded"], true);
        assert_eq!(r["input"]["sample_type"], "u16");
        assert!(r["colour"]["input_colourspace"]
            .as_str()
            .unwrap()
            .starts_with("sRGB"));
    }
}

#[test]
fn drive_images_carry_the_pitch_and_views_match_the_input_scale() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    // Zero gap: every view equals the centre and a flat-enough image is
    // reproduced exactly inside the display range.
    let r = decompose_ok(&p, &out, &["--views", "3", "--gap", "0", "--peak-max"]);
    let pitch = r["display"]["stack"]["pitch_mm"].as_f64().unwrap();
    // TIFF resolution in DPI.
    let mut dec =
        tiff::decoder::Decoder::new(std::fs::File::open(out.join("layer-1.tif")).unwrap()).unwrap();
    let xres = match dec.get_tag(tiff::tags::Tag::XResolution).unwrap() {
        tiff::decoder::ifd::Value::Rational(n, d) => n as f64 / d as f64,
        other => panic!("XResolution is {other:?}"),
    };
    assert!((xres - 25.4 / pitch).abs() < 0.01, "{xres}");
    let unit = dec
        .get_tag(tiff::tags::Tag::ResolutionUnit)
        .unwrap()
        .into_u16()
        .unwrap();
    assert_eq!(unit, 2); // inch
    assert_eq!(dec.colortype().unwrap(), tiff::ColorType::Gray(16));
    // PNG pHYs in pixels per metre.
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out.join("layer-0.png")).unwrap(),
    ));
    let rd = dec.read_info().unwrap();
    let dims = rd.info().pixel_dims.unwrap();
    assert_eq!(dims.xppu, (1000.0 / pitch).round() as u32);
    assert_eq!(rd.info().bit_depth, png::BitDepth::Sixteen);
    // The centre view, in input units, matches the input where nothing
    // clips (peak-max: nothing clips at the top; dark pixels may).
    let rch = exr_channel(&out.join("view-1-1.exr"), "R");
    let src = pattern(W, H);
    let peak = src
        .iter()
        .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
        .fold(0f32, f32::max);
    let range = r["target"]["dynamic_range"].as_f64().unwrap() as f32;
    let mut checked = 0;
    for (i, p) in src.iter().enumerate() {
        if p[0] > 1.05 * peak / range && p[0] < 0.95 * peak {
            assert!(
                (rch[i] - p[0]).abs() <= 2e-3 * p[0],
                "pixel {i}: {} vs {}",
                rch[i],
                p[0]
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");
}

/// Views hold the input's units; where those exceed half's range (an
/// input in absolute luminance with highlights past 65504), the views are
/// written as floats and still match the input.
#[test]
fn views_beyond_half_range_are_written_as_floats() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("bright.exr");
    let px = pattern(W, H);
    let gain = 1e5f32;
    let chans: Vec<(&str, Vec<f32>)> = ["R", "G", "B"]
        .iter()
        .enumerate()
        .map(|(c, n)| (*n, px.iter().map(|q| q[c] * gain).collect()))
        .collect();
    l3d_hdr::io::write::write_exr(
        &p,
        W,
        H,
        chans,
        l3d_hdr::io::write::ExrPrecision::Float,
        l3d_hdr::io::write::ExrCompression::Piz,
        None,
    )
    .unwrap();
    let out = d.path().join("o");
    let r = decompose_ok(&p, &out, &["--views", "3", "--gap", "0", "--peak-max"]);
    let view = out.join("view-1-1.exr");
    assert!(!exr_is_half(&view));
    let rch = exr_channel(&view, "R");
    assert!(rch.iter().any(|&v| v > 65504.0));
    let range = r["target"]["dynamic_range"].as_f64().unwrap() as f32;
    let peak = px
        .iter()
        .map(|q| 0.2126 * q[0] + 0.7152 * q[1] + 0.0722 * q[2])
        .fold(0f32, f32::max);
    let mut checked = 0;
    for (i, q) in px.iter().enumerate() {
        if q[0] > 1.05 * peak / range && q[0] < 0.95 * peak {
            let want = q[0] * gain;
            assert!(
                (rch[i] - want).abs() <= 2e-3 * want,
                "pixel {i}: {} vs {want}",
                rch[i]
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn every_broken_input_fails_cleanly_and_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let invalid = common::root().join("tests/invalid");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&invalid)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(files.len() >= 8);
    let expect = |name: &str| -> &str {
        match name {
            "empty.exr" => "empty",
            "not-an-image.exr" => "not an OpenEXR",
            "truncated.exr" | "corrupt.exr" => "OpenEXR",
            "no-colour-channels.exr" => "no colour channels",
            "huge-declared.pfm" => "memory limit",
            "overflowing-window.exr" => "declared 537088000x780587508 pixels",
            "huge-second-part.exr" => "60000x60000",
            "truncated.pfm" => "truncated",
            "truncated.png" => "decode",
            other => panic!("add an expectation for {other}"),
        }
    };
    for f in files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let out = d.path().join(&name);
        let o = bin()
            .arg("decompose")
            .arg(&f)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name} succeeded");
        assert!(
            o.status.code().unwrap() > 0 && o.status.code().unwrap() < 100,
            "{name}: {:?}",
            o.status
        );
        assert!(err.contains(expect(&name)), "{name}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{name}: {err}"
        );
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{name}: one line expected: {err}"
        );
        assert!(!out.exists(), "{name}: wrote output");
    }
}

#[test]
fn bad_parameters_and_display_files_fail_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let sample = common::root().join("samples/studio.exr");
    let displays = common::root().join("tests/invalid/displays");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["missing.exr".into()], "no such file"),
        (
            vec![
                sample.display().to_string(),
                "--preset".into(),
                "nope".into(),
            ],
            "unknown preset",
        ),
        (
            vec![
                sample.display().to_string(),
                "--input-colourspace".into(),
                "Nope".into(),
            ],
            "unknown input colourspace 'Nope'",
        ),
        (
            vec![
                sample.display().to_string(),
                "--max-memory".into(),
                "1".into(),
            ],
            "memory limit",
        ),
        (
            vec![
                sample.display().to_string(),
                "--display".into(),
                displays.join("negative-gap.toml").display().to_string(),
            ],
            "gap must be >= 0",
        ),
        (
            vec![
                sample.display().to_string(),
                "--display".into(),
                displays.join("tmin-above-tmax.toml").display().to_string(),
            ],
            "t_min must be < t_max",
        ),
        (
            vec![
                sample.display().to_string(),
                "--display".into(),
                displays.join("zero-views.toml").display().to_string(),
            ],
            "views per axis must be >= 1",
        ),
        (
            vec![sample.display().to_string(), "--views".into(), "0".into()],
            "views per axis must be >= 1",
        ),
        (
            vec![
                sample.display().to_string(),
                "--contrast".into(),
                "1".into(),
            ],
            "contrast",
        ),
        (
            vec![sample.display().to_string(), "--gap".into(), "-1".into()],
            "gap must be >= 0",
        ),
        (
            vec![
                sample.display().to_string(),
                "--gap-tolerance".into(),
                "-0.001".into(),
            ],
            "gap tolerance must be >= 0",
        ),
        (
            vec![
                sample.display().to_string(),
                "--peak-percentile".into(),
                "0".into(),
            ],
            "percentile",
        ),
        (
            vec![
                sample.display().to_string(),
                "--ocio-config".into(),
                "/nonexistent/config.ocio".into(),
            ],
            "does not exist",
        ),
        (
            vec![sample.display().to_string(), "--strict".into()],
            "negative samples",
        ),
        (
            vec![sample.display().to_string(), "--tile".into(), "10".into()],
            "tile size must be >= 64 px",
        ),
        (
            vec![
                sample.display().to_string(),
                "--tile".into(),
                "200".into(),
                "--mode".into(),
                "heuristic".into(),
            ],
            "--tile applies to the tomographic mode",
        ),
        (
            vec![
                sample.display().to_string(),
                "--tile".into(),
                "200".into(),
                "--preset".into(),
                "led-lcd".into(),
            ],
            "tiled solving covers stacked displays",
        ),
    ];
    for (i, (args, want)) in cases.iter().enumerate() {
        let out = d.path().join(format!("o{i}"));
        let o = bin()
            .arg("decompose")
            .args(args)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote output");
    }
    // An existing non-empty folder needs --force, and is left as it was.
    let out = d.path().join("full");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let o = bin()
        .arg("decompose")
        .arg(&sample)
        .arg("-o")
        .arg(&out)
        .arg("--downsample")
        .arg("8")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
    assert_eq!(std::fs::read(out.join("keep.txt")).unwrap(), b"mine");
}

#[test]
fn overrides_reach_the_report_and_presets_list() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let r = decompose_ok(
        &p,
        &d.path().join("o"),
        &[
            "--preset",
            "dual-lcd",
            "--layers",
            "3",
            "--gap",
            "0.7",
            "--views",
            "5",
            "--fov",
            "12",
            "--contrast",
            "500",
            "--pitch",
            "0.3",
            "--spacer-index",
            "1.2",
            "--backlight-nits",
            "800",
        ],
    );
    let disp = &r["display"];
    assert_eq!(disp["layer"].as_array().unwrap().len(), 3);
    assert_eq!(disp["views"]["n"], 5);
    assert_eq!(disp["views"]["fov_deg"], 12.0);
    assert_eq!(disp["stack"]["pitch_mm"], 0.3);
    assert_eq!(disp["stack"]["spacer_index"], 1.2);
    assert_eq!(disp["backlight"]["luminance_cd_m2"], 800.0);
    let depths = disp["stack"]["depths_mm"].as_array().unwrap();
    assert!((depths[2].as_f64().unwrap() - 1.4).abs() < 1e-12);
    let c =
        disp["layer"][1]["t_max"].as_f64().unwrap() / disp["layer"][1]["t_min"].as_f64().unwrap();
    assert!((c - 500.0).abs() < 1e-9);
    // The effective display written into the report loads back as a
    // display file and gives the same problem.
    let disp_file = d.path().join("effective.toml");
    std::fs::write(
        &disp_file,
        toml::to_string(
            &serde_json::from_value::<l3d_hdr::display::DisplayFile>(disp.clone()).unwrap(),
        )
        .unwrap(),
    )
    .unwrap();
    let r2 = decompose_ok(
        &p,
        &d.path().join("o2"),
        &["--display", disp_file.to_str().unwrap()],
    );
    assert!((r["objective"].as_f64().unwrap() - r2["objective"].as_f64().unwrap()).abs() < 1e-12);
    let o = bin().arg("presets").output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    for n in ["paper-hdr-1", "paper-hdr-2", "paper-hdr-3", "dual-lcd"] {
        assert!(s.contains(n));
    }
}

#[test]
fn response_lut_maps_transmittance_to_drive_values() {
    let d = tempfile::tempdir().unwrap();
    // A gamma-2.2 response: drive d -> transmittance d^2.2.
    let n = 4096;
    let mut lut = format!("Version 1\nFrom 0.0 1.0\nLength {n}\nComponents 1\n{{\n");
    for i in 0..n {
        let dv = i as f64 / (n - 1) as f64;
        lut.push_str(&format!("{:.9}\n", dv.powf(2.2)));
    }
    lut.push_str("}\n");
    std::fs::write(d.path().join("gamma22.spi1d"), lut).unwrap();
    let preset =
        std::fs::read_to_string(common::root().join("calibration/presets/paper-hdr-2.toml"))
            .unwrap();
    let with_lut = preset.replace(
        "contrast = 3.3\nt_max = 1.0\n",
        "contrast = 3.3\nt_max = 1.0\nlut = \"gamma22.spi1d\"\n",
    );
    assert!(with_lut.contains("gamma22"));
    let disp = d.path().join("display.toml");
    std::fs::write(&disp, with_lut).unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    decompose_ok(
        &p,
        &out,
        &["--display", disp.to_str().unwrap(), "--views", "3"],
    );
    let t = exr_channel(&out.join("layer-1.exr"), "Y");
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out.join("layer-1.png")).unwrap(),
    ));
    let mut rd = dec.read_info().unwrap();
    let mut buf = vec![0u8; rd.output_buffer_size().unwrap()];
    rd.next_frame(&mut buf).unwrap();
    let codes: Vec<u16> = buf
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    assert_eq!(codes.len(), t.len());
    let mut worst = 0f64;
    for (c, tv) in codes.iter().zip(&t) {
        let want = (*tv as f64).powf(1.0 / 2.2);
        worst = worst.max((*c as f64 / 65535.0 - want).abs());
    }
    // OCIO inverts the 4096-entry LUT numerically.
    assert!(worst < 1e-3, "worst drive error {worst}");
    // And the identity response (no LUT) writes the transmittance itself.
    let out2 = d.path().join("o2");
    decompose_ok(&p, &out2, &["--preset", "paper-hdr-2", "--views", "3"]);
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out2.join("layer-1.png")).unwrap(),
    ));
    let mut rd = dec.read_info().unwrap();
    let mut buf = vec![0u8; rd.output_buffer_size().unwrap()];
    rd.next_frame(&mut buf).unwrap();
    let t = exr_channel(&out2.join("layer-1.exr"), "Y");
    for (b, tv) in buf.chunks_exact(2).zip(&t) {
        let c = u16::from_be_bytes([b[0], b[1]]);
        assert_eq!(c, (tv * 65535.0).round() as u16);
    }
}

#[test]
fn print_options_resample_mark_and_mirror_drive_images() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let plain = d.path().join("plain");
    let r = decompose_ok(&p, &plain, &["--views", "3", "--pitch", "0.254"]);
    let printed = d.path().join("printed");
    decompose_ok(
        &p,
        &printed,
        &[
            "--views",
            "3",
            "--pitch",
            "0.254",
            "--print-dpi",
            "300",
            "--marks",
            "--mirror",
        ],
    );
    let load = |path: &Path| -> (u32, u32, Vec<u16>) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut rd = dec.read_info().unwrap();
        let mut buf = vec![0u8; rd.output_buffer_size().unwrap()];
        let info = rd.next_frame(&mut buf).unwrap();
        (
            info.width,
            info.height,
            buf.chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect(),
        )
    };
    let (w0, h0, c0) = load(&plain.join("layer-1.png"));
    let (w1, h1, c1) = load(&printed.join("layer-1.png"));
    assert_eq!((w0, h0), (W as u32, H as u32));
    // 40 px of 0.254 mm at 300 dpi = 120 dots, plus a 6 mm margin (71 dots) each side.
    let margin = (6.0f64 / (25.4 / 300.0)).round() as u32;
    assert_eq!((w1, h1), (120 + 2 * margin, 72 + 2 * margin));
    // Inside: each layer pixel becomes 3x3 dots, mirrored left-right.
    for y in 0..72u32 {
        for x in 0..120u32 {
            let src = c0[((y / 3) * w0 + (W as u32 - 1 - x / 3)) as usize];
            assert_eq!(c1[((y + margin) * w1 + x + margin) as usize], src);
        }
    }
    // Marks (drive 0) only in the margin.
    assert!(c1.iter().enumerate().any(|(i, &v)| {
        let (x, y) = (i as u32 % w1, i as u32 / w1);
        v == 0 && (x < margin || y < margin)
    }));
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(printed.join("layer-1.png")).unwrap(),
    ));
    let dims = dec.read_info().unwrap().info().pixel_dims.unwrap();
    assert_eq!(dims.xppu, (300.0f64 / 0.0254).round() as u32);
    // The layout page names every layer, in order, at physical size.
    let svg = std::fs::read_to_string(printed.join("print-layout.svg")).unwrap();
    assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
    let n = r["display"]["layer"].as_array().unwrap().len();
    for k in 0..n {
        assert!(svg.contains(&format!("href=\"layer-{k}.png\"")), "{svg}");
        assert!(svg.contains(&format!("layer {k} (")));
    }
    assert!(svg.contains("mirrored"));
}

/// A memory budget below the untiled solve's needs switches to tiles sized
/// to the budget, with the same result as the untiled solve (measured:
/// 3.6e-5 nepers at most in the centre view).
/// The gap rule by default; `--tolerance` alone replaces it with the
/// gradient rule; both given, the first met stops.
#[test]
fn stopping_rules_from_the_command_line() {
    let d = tempfile::tempdir().unwrap();
    let sample = common::root().join("samples/studio.exr");
    let base = ["--downsample", "4"];
    let run = |name: &str, extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend(extra);
        decompose_ok(&sample, &d.path().join(name), &a)["solver"].clone()
    };
    let loose = run("loose", &["--gap-tolerance", "1e-1"]);
    let tight = run("tight", &["--gap-tolerance", "1e-6"]);
    // Both rules given: the first met stops (here the gradient rule).
    let both = run("both", &["--gap-tolerance", "1e-9", "--tolerance", "1e-3"]);
    let grad = run("grad", &["--tolerance", "1e-8"]);
    let its = |s: &serde_json::Value| s["iterations"].as_u64().unwrap();
    // The relative rule with the RMS floor beside it: the floor stops.
    let floor = run(
        "floor",
        &["--gap-tolerance", "1e-6", "--rms-tolerance", "1e-3"],
    );
    assert_eq!(floor["stop_rule"], "rms-excess", "{floor}");
    assert!(floor["rms_excess_np"].as_f64().unwrap() <= 1e-3, "{floor}");
    assert!(floor["relative_gap"].as_f64().unwrap() > 1e-6, "{floor}");
    assert!(its(&floor) < its(&tight), "{floor} {tight}");
    // A relative tolerance given alone asks for that proof alone.
    assert_eq!(tight["stop_rule"], "relative-gap", "{tight}");
    assert_eq!(tight["rms_tolerance_np"], 0.0, "{tight}");
    assert_eq!(loose["gap_tolerance"], 0.1);
    assert!(loose["relative_gap"].as_f64().unwrap() <= 0.1);
    assert!(tight["relative_gap"].as_f64().unwrap() <= 1e-6);
    assert!(its(&loose) < its(&tight), "{loose} {tight}");
    // The gap rule alone: no gradient tolerance applies.
    assert!(loose.get("tolerance").is_none() && tight.get("tolerance").is_none());
    assert_eq!(grad["gap_tolerance"], 0.0);
    assert_eq!(grad["tolerance"], 1e-8);
    assert!(grad["optimality"].as_f64().unwrap() <= 1e-8, "{grad}");
    assert!(both["optimality"].as_f64().unwrap() <= 1e-3, "{both}");
    assert!(both["relative_gap"].as_f64().unwrap() > 1e-9, "{both}");
    assert!(its(&both) < its(&tight), "{both} {tight}");
    // Each certificate holds against the tightest solve.
    let j_best = grad["objective"]
        .as_f64()
        .unwrap()
        .min(tight["objective"].as_f64().unwrap());
    for s in [&loose, &tight] {
        let (j, gap) = (s["objective"].as_f64().unwrap(), s["gap"].as_f64().unwrap());
        assert!(j - gap <= j_best * (1.0 + 1e-12), "{s}");
    }
}

#[test]
fn memory_budget_tiles_the_solve() {
    let d = tempfile::tempdir().unwrap();
    let sample = common::root().join("samples/studio.exr");
    // Gradient tolerance 1e-7: at 1e-5 the untiled solve's own views lie
    // 6.1e-3 from its 1e-7 solution, more than tiling changes them.
    // Float views: half floats would round the views by up to 2^-11.
    let common_args = [
        "--layers",
        "2",
        "--peak-percentile",
        "50",
        "--tolerance",
        "1e-7",
        "--float-views",
    ];
    let full = decompose_ok(&sample, &d.path().join("full"), &common_args);
    assert!(full["solver"].get("tiles").is_none());
    assert!(!exr_is_half(&d.path().join("full/view-3-3.exr")));
    // 1024x512, 2 layers: a tiled job holds 32 bytes per pixel besides the
    // tile's solver during its solve (f32 layers: 16 MiB), 40 outside it
    // (20 MiB), and a tile's solver 120 per pixel; 100 MiB leaves 84 MiB,
    // a tile region of 856 px square.
    let mut args = common_args.to_vec();
    args.extend(["--max-memory", "100"]);
    let tiled = decompose_ok(&sample, &d.path().join("tiled"), &args);
    let t = &tiled["solver"]["tiles"];
    assert_eq!(t["plan"]["halo_px"], 160);
    let core = t["plan"]["core_px"].as_u64().unwrap();
    let region_px = (84u64 << 20) / 120;
    assert!((core + 320) * (core + 320) <= region_px, "core {core}");
    assert!(
        region_px < (core + 321) * (core + 321),
        "core {core} is not the largest"
    );
    assert!(t["count"].as_u64().unwrap() > 1);
    assert_eq!(t["all_tiles_converged"], true);
    let (jf, jt) = (
        full["objective"].as_f64().unwrap(),
        tiled["objective"].as_f64().unwrap(),
    );
    assert!(((jt - jf) / jf).abs() < 1e-6, "untiled {jf} tiled {jt}");
    // The centre views agree.
    let a = exr_channel(&d.path().join("full/view-3-3.exr"), "G");
    let b = exr_channel(&d.path().join("tiled/view-3-3.exr"), "G");
    let worst = a
        .iter()
        .zip(&b)
        .filter(|(x, _)| **x > 0.0)
        .map(|(x, y)| ((*y as f64) / (*x as f64)).ln().abs())
        .fold(0.0f64, f64::max);
    assert!(worst <= 1e-3, "centre view differs by {worst} nepers");
}

/// `--exr-compression` applies to every EXR written, and, being lossless,
/// leaves every sample as the default encodings store it.
#[test]
fn exr_compression_applies_to_every_exr() {
    let d = tempfile::tempdir().unwrap();
    let input = d.path().join("in.exr");
    write_exr_rgb(&input, W, H, Compression::ZIP16, false, false, false);
    let base = d.path().join("default");
    decompose_ok(&input, &base, FAST);
    for (arg, want) in [("zip", Compression::ZIP16), ("rle", Compression::RLE)] {
        let out = d.path().join(arg);
        let r = decompose_ok(&input, &out, &["--views", "3", "--exr-compression", arg]);
        let exrs: Vec<String> = r["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_str().unwrap().to_string())
            .filter(|f| f.ends_with(".exr"))
            .collect();
        assert!(exrs.len() >= 3 + 5, "{exrs:?}");
        for f in &exrs {
            assert_eq!(exr_compression(&out.join(f)), want, "{f}");
            let (a, b) = (exr_channels(&base.join(f)), exr_channels(&out.join(f)));
            assert_eq!(a.len(), b.len(), "{f}");
            for ((na, va), (nb, vb)) in a.iter().zip(&b) {
                assert_eq!(na, nb);
                assert!(
                    va.iter().zip(vb).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{f} {na}"
                );
            }
        }
    }
    // An unknown compression is refused before anything is written.
    let bad = d.path().join("bad");
    bin()
        .args(["decompose"])
        .arg(&input)
        .arg("-o")
        .arg(&bad)
        .args(["--exr-compression", "dwaa"])
        .assert()
        .failure()
        .code(2);
    assert!(!bad.exists());
}

/// The default exposure on the bundled sample: the least clipping error,
/// reported in `report.json`, and far less of the image at black than a
/// 99.9th-percentile reference peak (whose error it must not exceed);
/// `--exposure` and a `--peak-*` option together are refused.
#[test]
fn default_exposure_minimises_the_clipping_error() {
    let d = tempfile::tempdir().unwrap();
    let sample = common::root().join("samples/studio.exr");
    let fast = ["--downsample", "8", "--views", "3", "--max-iterations", "5"];
    let auto = decompose_ok(&sample, &d.path().join("auto"), &fast);
    let mut with_pct = fast.to_vec();
    with_pct.extend(["--peak-percentile", "99.9"]);
    let pct = decompose_ok(&sample, &d.path().join("pct"), &with_pct);
    let (ta, tp) = (&auto["target"], &pct["target"]);
    assert_eq!(ta["peak_rule"]["rule"], "auto");
    assert_eq!(tp["peak_rule"]["rule"], "percentile");
    let err = |t: &serde_json::Value| t["clipping_error_np2"].as_f64().unwrap();
    let low = |t: &serde_json::Value| t["clipped_low_fraction"].as_f64().unwrap();
    assert!(
        err(ta) > 0.0 && err(ta) < err(tp),
        "{} vs {}",
        err(ta),
        err(tp)
    );
    assert!(low(tp) > 0.9 && low(ta) < 0.5, "{} vs {}", low(ta), low(tp));
    assert_eq!(ta["zero_fraction"], 0.0);
    // The reported reference peak is the luminance the scale maps to peak.
    let (peak, scale) = (
        ta["display_peak_cd_m2"].as_f64().unwrap(),
        ta["scale"].as_f64().unwrap(),
    );
    let rp = ta["reference_peak"].as_f64().unwrap();
    assert!((rp * scale / peak - 1.0).abs() < 1e-12);
    let bad = d.path().join("bad");
    bin()
        .arg("decompose")
        .arg(&sample)
        .arg("-o")
        .arg(&bad)
        .args(["--exposure", "auto", "--peak-max"])
        .assert()
        .failure()
        .code(2);
    assert!(!bad.exists());
}

/// A float RGB EXR of the test pattern tagged with `chroma`
/// (r x, r y, g x, g y, b x, b y, w x, w y).
fn write_tagged_exr(path: &Path, chroma: [f32; 8]) {
    let px = pattern(W, H);
    let chan = |name: &str, c: usize| {
        AnyChannel::new(name, FlatSamples::F32(px.iter().map(|p| p[c]).collect()))
    };
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> =
        smallvec::smallvec![chan("R", 0), chan("G", 1), chan("B", 2)];
    let layer = Layer::new(
        (W, H),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(list),
    );
    let mut image = Image::from_layer(layer);
    image.attributes.chromaticities = Some(exr::meta::attribute::Chromaticities {
        red: Vec2(chroma[0], chroma[1]),
        green: Vec2(chroma[2], chroma[3]),
        blue: Vec2(chroma[4], chroma[5]),
        white: Vec2(chroma[6], chroma[7]),
    });
    image.write().to_file(path).unwrap();
}

#[test]
fn any_chromaticities_are_read_and_degenerate_ones_named() {
    let d = tempfile::tempdir().unwrap();
    // sRGB primaries adapted to D50: no named colourspace, read through
    // their own matrix.
    let d50 = d.path().join("d50.exr");
    write_tagged_exr(
        &d50,
        [
            0.6484, 0.3309, 0.3212, 0.5978, 0.1559, 0.0661, 0.3457, 0.3585,
        ],
    );
    let r = decompose_ok(&d50, &d.path().join("out-d50"), FAST);
    let space = r["colour"]["input_colourspace"].as_str().unwrap();
    assert!(
        space.contains("0.6484") && space.contains("Bradford"),
        "{space}"
    );
    let declared = &r["input"]["declared_chromaticities"];
    assert!(
        (declared["white"][0].as_f64().unwrap() - 0.3457).abs() < 1e-6,
        "{declared}"
    );
    // The same pixels read as Rec.709 give nearly the same target: the
    // adapted primaries are sRGB's, to four decimals.
    let plain = d.path().join("plain.exr");
    write_tagged_exr(&plain, [0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290]);
    let rp = decompose_ok(&plain, &d.path().join("out-plain"), FAST);
    assert_eq!(rp["colour"]["input_colourspace"], "Linear Rec.709 (sRGB)");
    let (s1, s2) = (
        r["target"]["scale"].as_f64().unwrap(),
        rp["target"]["scale"].as_f64().unwrap(),
    );
    assert!((s1 / s2 - 1.0).abs() < 0.01, "{s1} vs {s2}");

    // Collinear primaries: exit 4, the numbers in plain form, nothing written.
    let bad = d.path().join("bad.exr");
    write_tagged_exr(&bad, [0.7, 0.1, 0.5, 0.2, 0.3, 0.3, 0.3127, 0.3290]);
    let out = d.path().join("out-bad");
    let o = bin()
        .arg("decompose")
        .arg(&bad)
        .arg("-o")
        .arg(&out)
        .args(FAST)
        .arg("-q")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("degenerate attribute: {err}");
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(
        err.contains("collinear") && err.contains("(0.7, 0.1)"),
        "{err}"
    );
    assert!(!err.contains("Vec2"), "{err}");
    assert!(!out.join("report.json").exists());
    // --input-colourspace overrides even a broken attribute.
    let r = decompose_ok(
        &bad,
        &d.path().join("out-override"),
        &["--views", "3", "--input-colourspace", "ACEScg"],
    );
    assert_eq!(r["colour"]["input_colourspace"], "ACEScg");
}

/// Every tagged RGB space decomposes end to end, and gives what the same
/// pixels give when converted to the working space first and written
/// untagged: the attribute is honoured through the whole job.
#[test]
fn every_tagged_rgb_space_decomposes_as_its_working_space_pixels() {
    use l3d_hdr::colour::{Chromaticities, Colour, ColourSettings, DEFAULT_LINEAR};
    let d = tempfile::tempdir().unwrap();
    let colour = Colour::open(&ColourSettings::default()).unwrap();
    for (k, (label, arr)) in common::tagged_spaces().into_iter().enumerate() {
        let f32s = arr.map(|v| v as f32);
        let tagged = d.path().join(format!("tagged-{k}.exr"));
        write_tagged_exr(&tagged, f32s);
        let r = decompose_ok(&tagged, &d.path().join(format!("out-{k}")), FAST);
        let space = r["colour"]["input_colourspace"].as_str().unwrap();
        assert!(space.contains("Bradford"), "{label}: {space}");
        // The same pixels converted by the library and written as Rec.709.
        let chroma = Chromaticities::from_array(f32s.map(|v| v.to_string().parse().unwrap()));
        let input = colour
            .input_space(&ColourSettings::default(), Some(&chroma), false)
            .unwrap();
        let mut rgb: Vec<f32> = pattern(W, H).into_iter().flatten().collect();
        colour
            .convert_input(&mut rgb, &input, DEFAULT_LINEAR)
            .unwrap();
        let plain = d.path().join(format!("plain-{k}.exr"));
        let planes: Vec<(&str, Vec<f32>)> = ["R", "G", "B"]
            .iter()
            .enumerate()
            .map(|(c, n)| (*n, rgb.iter().skip(c).step_by(3).copied().collect()))
            .collect();
        l3d_hdr::io::write::write_exr(
            &plain,
            W,
            H,
            planes,
            l3d_hdr::io::write::ExrPrecision::Float,
            l3d_hdr::io::write::ExrCompression::Piz,
            None,
        )
        .unwrap();
        let rp = decompose_ok(&plain, &d.path().join(format!("plain-out-{k}")), FAST);
        assert_eq!(r["target"]["scale"], rp["target"]["scale"], "{label}");
        assert_eq!(r["objective"], rp["objective"], "{label}");
        let (a, b) = (
            exr_channel(&d.path().join(format!("out-{k}/layer-0.exr")), "R"),
            exr_channel(&d.path().join(format!("plain-out-{k}/layer-0.exr")), "R"),
        );
        assert_eq!(a, b, "{label}: front layer R");
    }
}

/// Every EXR output carries the working space's chromaticities, whatever
/// the working space, and reading one back makes the same colour decision
/// and gives the same pixels.
#[test]
fn outputs_are_tagged_with_their_working_space_and_read_back_unchanged() {
    use l3d_hdr::colour::{Colour, ColourSettings, InputSpace};
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("in.exr");
    write_exr_rgb(&src, W, H, Compression::ZIP16, false, false, false);
    let colour = Colour::open(&ColourSettings::default()).unwrap();
    for (k, ws) in [
        "Linear Rec.709 (sRGB)",
        "ACEScg",
        "ACES2065-1",
        "Linear Rec.2020",
        "Linear P3-D65",
        "Linear AdobeRGB",
    ]
    .into_iter()
    .enumerate()
    {
        let out = d.path().join(format!("out-{k}"));
        let r = decompose_ok(&src, &out, &["--views", "3", "--working-colourspace", ws]);
        assert_eq!(r["colour"]["working_colourspace"], ws);
        let tagged = &r["colour"]["working_chromaticities"];
        assert!(tagged.is_object(), "{ws}: {tagged}");
        for f in ["layer-0.exr", "layer-1.exr", "view-1-1.exr", "view-0-0.exr"] {
            let meta = exr::meta::MetaData::read_from_file(out.join(f), false).unwrap();
            let c = meta.headers[0]
                .shared_attributes
                .chromaticities
                .unwrap_or_else(|| panic!("{ws}: {f} is untagged"));
            assert!(
                (c.white.0 as f64 - tagged["white"][0].as_f64().unwrap()).abs() < 1e-6,
                "{ws}: {f}"
            );
        }
        if ws == "Linear AdobeRGB" {
            // Derived from OCIO's matrix: the published Adobe RGB (1998)
            // chromaticities.
            let want = [0.64, 0.33, 0.21, 0.71, 0.15, 0.06, 0.3127, 0.3290];
            let got: Vec<f64> = ["red", "green", "blue", "white"]
                .iter()
                .flat_map(|n| (0..2).map(move |i| tagged[n][i].as_f64().unwrap()))
                .collect();
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-4, "{got:?}");
            }
        }
        // Read back: the view decomposes in the same working space, as the
        // colourspace it was written in, with unchanged pixels.
        let view = out.join("view-1-1.exr");
        let back = decompose_ok(
            &view,
            &d.path().join(format!("back-{k}")),
            &["--views", "3", "--working-colourspace", ws],
        );
        let decided = back["colour"]["input_colourspace"].as_str().unwrap();
        let img = l3d_hdr::io::read_image(&view, &Default::default()).unwrap();
        let space = colour
            .input_space(
                &ColourSettings::default(),
                img.info.declared_chromaticities.as_ref(),
                false,
            )
            .unwrap();
        assert_eq!(decided, space.label());
        if ws != "Linear AdobeRGB" {
            assert_eq!(space, InputSpace::Named(ws.into()), "{ws}");
        }
        let mut px = img.rgb.clone();
        colour.convert_input(&mut px, &space, ws).unwrap();
        for (a, b) in px.iter().zip(&img.rgb) {
            assert!((a - b).abs() <= 2e-6 * (1.0 + b.abs()), "{ws}: {a} vs {b}");
        }
    }
}

/// A full-resolution luminance/chroma EXR (`Y`, `RY`, `BY`) is converted to
/// RGB, not read as grey: it decomposes as the RGB file it came from.
#[test]
fn luminance_chroma_exr_is_converted_not_read_as_grey() {
    let d = tempfile::tempdir().unwrap();
    let rgb_path = d.path().join("rgb.exr");
    write_exr_rgb(&rgb_path, W, H, Compression::ZIP16, false, false, false);
    let w709 = [0.212639f64, 0.715169, 0.072192];
    let px = pattern(W, H);
    let plane =
        |f: &dyn Fn(&[f32; 3]) -> f64| -> Vec<f32> { px.iter().map(|p| f(p) as f32).collect() };
    let y = |p: &[f32; 3]| w709[0] * p[0] as f64 + w709[1] * p[1] as f64 + w709[2] * p[2] as f64;
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = smallvec::smallvec![
        AnyChannel::new("Y", FlatSamples::F32(plane(&y))),
        AnyChannel::new(
            "RY",
            FlatSamples::F32(plane(&|p| (p[0] as f64 - y(p)) / y(p)))
        ),
        AnyChannel::new(
            "BY",
            FlatSamples::F32(plane(&|p| (p[2] as f64 - y(p)) / y(p)))
        ),
    ];
    let layer = Layer::new(
        (W, H),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(list),
    );
    let yc_path = d.path().join("yc.exr");
    Image::from_layer(layer).write().to_file(&yc_path).unwrap();
    let a = decompose_ok(&rgb_path, &d.path().join("out-rgb"), FAST);
    let b = decompose_ok(&yc_path, &d.path().join("out-yc"), FAST);
    assert_eq!(b["input"]["channels"], serde_json::json!(["Y", "RY", "BY"]));
    let (sa, sb) = (
        a["target"]["scale"].as_f64().unwrap(),
        b["target"]["scale"].as_f64().unwrap(),
    );
    assert!((sa / sb - 1.0).abs() < 1e-4, "{sa} vs {sb}");
    // The front layer's colour comes back: red and blue differ from grey.
    for c in ["R", "G", "B"] {
        let fa = exr_channel(&d.path().join("out-rgb/layer-0.exr"), c);
        let fb = exr_channel(&d.path().join("out-yc/layer-0.exr"), c);
        let worst = fa
            .iter()
            .zip(&fb)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-3, "{c}: {worst}");
    }
    let fr = exr_channel(&d.path().join("out-yc/layer-0.exr"), "R");
    let fbl = exr_channel(&d.path().join("out-yc/layer-0.exr"), "B");
    assert!(fr.iter().zip(&fbl).any(|(r, b)| (r - b).abs() > 0.05));
}

/// The library's in-memory entry point and the file job run the same
/// stages: on the same pixels they give the same layers, bit for bit, and
/// the same objective.
#[test]
fn decompose_image_gives_what_the_file_job_writes() {
    use l3d_hdr::{decompose_image, DisplayFile, DisplayOverrides, LinearImage, Options};
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("in.exr");
    write_exr_rgb(&src, W, H, Compression::ZIP16, false, false, false);
    let r = decompose_ok(&src, &d.path().join("out"), FAST);
    let rgb: Vec<f32> = pattern(W, H).into_iter().flatten().collect();
    let display = DisplayFile::preset("paper-hdr-3")
        .unwrap()
        .resolve(&DisplayOverrides {
            views_per_axis: Some(3),
            ..Default::default()
        })
        .unwrap();
    // The weights the file job derives through OpenColorIO.
    let colour = l3d_hdr::colour::Colour::open(&Default::default()).unwrap();
    let (weights, _) = colour
        .luminance_weights(l3d_hdr::colour::DEFAULT_LINEAR)
        .unwrap();
    let lib = decompose_image(
        &LinearImage::new(W, H, rgb)
            .unwrap()
            .with_luminance_weights(weights),
        &display,
        &Options::default(),
    )
    .unwrap();
    assert_eq!(r["objective"].as_f64().unwrap(), lib.solver.objective);
    assert_eq!(r["solver"]["iterations"], lib.solver.iterations);
    for (k, layer) in lib.layers.iter().enumerate() {
        let file = exr_channel(&d.path().join(format!("out/layer-{k}.exr")), "Y");
        assert_eq!(&file, layer, "layer {k}");
    }
    let front_r = exr_channel(&d.path().join("out/layer-0.exr"), "R");
    let lib_r: Vec<f32> = lib.front_rgb.iter().step_by(3).copied().collect();
    assert_eq!(front_r, lib_r);
}

/// `lut apply` makes the same admission check from the headers, over
/// every part it would decode, before decoding anything.
#[test]
fn lut_apply_refuses_what_the_headers_say_will_not_fit() {
    let d = tempfile::tempdir().unwrap();
    for (name, want) in [
        ("overflowing-window.exr", "537088000x780587508"),
        ("huge-second-part.exr", "60000x60000"),
    ] {
        let out = d.path().join(name);
        let o = bin()
            .args(["lut", "apply"])
            .arg(common::root().join("tests/invalid").join(name))
            .arg("--lut")
            .arg(common::root().join("luts/gamma22-lcd-1000.cube"))
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{name}: {err}");
        assert!(
            err.contains(want) && err.contains("memory limit"),
            "{name}: {err}"
        );
        assert!(!out.exists(), "{name}");
    }
}

/// Write a `w x h` float RGB EXR of the test pattern.
fn write_pattern_exr(path: &Path, w: usize, h: usize) {
    let px = pattern(w, h);
    let planes: Vec<(&str, Vec<f32>)> = ["R", "G", "B"]
        .iter()
        .enumerate()
        .map(|(c, n)| (*n, px.iter().map(|p| p[c]).collect()))
        .collect();
    l3d_hdr::io::write::write_exr(
        path,
        w,
        h,
        planes,
        l3d_hdr::io::write::ExrPrecision::Float,
        l3d_hdr::io::write::ExrCompression::None,
        None,
    )
    .unwrap();
}

/// Files of `dir` that a run in progress or an interrupted one would
/// leave: temporary outputs and the folder's lock.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains(".partial") || n == l3d_hdr::LOCK_FILE)
                .collect()
        })
        .unwrap_or_default()
}

/// `decompose` killed by SIGTERM or SIGINT at several points (colour,
/// solve, writing) leaves no temporary file, no lock and no report.json:
/// nothing that looks finished, even over the outputs of an earlier run.
#[test]
fn interrupted_runs_leave_nothing_half_written() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("in.exr");
    write_pattern_exr(&src, 1024, 768);
    let bin_path = assert_cmd::cargo::cargo_bin("l3d-hdr");
    let out = d.path().join("out");
    // A finished run first: what the interrupted ones write over.
    decompose_ok(&src, &out, &["--views", "3"]);
    let old_report = std::fs::read(out.join("report.json")).unwrap();
    let mut interrupted = 0;
    for (k, (delay_ms, signal)) in [
        (50, "TERM"),
        (300, "INT"),
        (800, "TERM"),
        (1500, "TERM"),
        (2500, "INT"),
        (4000, "TERM"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut child = std::process::Command::new(&bin_path)
            .arg("decompose")
            .arg(&src)
            .arg("-o")
            .arg(&out)
            .args(["-q", "--force"])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = std::process::Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(child.id().to_string())
            .status();
        let status = child.wait().unwrap();
        let left = leftovers(&out);
        assert!(
            left.is_empty(),
            "run {k} ({signal} at {delay_ms} ms): left {left:?}"
        );
        if status.success() {
            // It finished first: a complete run.
            assert!(out.join("report.json").is_file(), "run {k}");
        } else {
            interrupted += 1;
            assert_eq!(status.code(), Some(130), "run {k}: {status:?}");
            // Either the run never touched the folder (killed before the
            // solve: the earlier run's files stand, none newer than its
            // report), or the report is gone.
            let report = out.join("report.json");
            if report.exists() {
                assert_eq!(
                    std::fs::read(&report).unwrap(),
                    old_report,
                    "run {k} ({signal} at {delay_ms} ms) looks finished"
                );
                let stamp = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
                for e in std::fs::read_dir(&out).unwrap() {
                    let p = e.unwrap().path();
                    assert!(
                        stamp(&p) <= stamp(&report),
                        "run {k} ({signal} at {delay_ms} ms) wrote {} beside an old report",
                        p.display()
                    );
                }
            }
        }
    }
    assert!(interrupted >= 3, "only {interrupted} runs were interrupted");
}

/// Two runs into one output folder do not interleave: while one holds it,
/// the other is refused with a clear error, and the first completes.
#[test]
fn a_second_run_into_a_held_folder_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("in.exr");
    write_pattern_exr(&src, 1024, 768);
    let bin_path = assert_cmd::cargo::cargo_bin("l3d-hdr");
    let out = d.path().join("out");
    let first = std::process::Command::new(&bin_path)
        .arg("decompose")
        .arg(&src)
        .arg("-o")
        .arg(&out)
        .arg("-q")
        .spawn()
        .unwrap();
    // Wait until it holds the folder.
    let lock = out.join(l3d_hdr::LOCK_FILE);
    let t0 = std::time::Instant::now();
    while !lock.exists() && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(lock.exists(), "the first run never took the folder");
    let second = bin()
        .arg("decompose")
        .arg(&src)
        .arg("-o")
        .arg(&out)
        .args(["-q", "--force"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(6), "{err}");
    assert!(err.contains("in use by another l3d-hdr run"), "{err}");
    let first = first.wait_with_output().unwrap();
    assert!(first.status.success());
    assert!(out.join("report.json").is_file());
    assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));
}

/// An 8-bit PNG's info and samples.
fn png8(path: &Path) -> (png::OutputInfo, Option<png::SrgbRenderingIntent>, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut rd = dec.read_info().unwrap();
    let srgb = rd.info().srgb;
    let mut buf = vec![0; rd.output_buffer_size().unwrap()];
    let info = rd.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info, srgb, buf)
}

/// The sRGB transfer function to an 8-bit code, written out here from its
/// definition (IEC 61966-2-1).
fn srgb_code(v: f64) -> f64 {
    let v = v.clamp(0.0, 1.0);
    let e = if v <= 0.0031308 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    255.0 * e
}

/// Every written view has an 8-bit sRGB preview beside its EXR, tone-mapped
/// by the operator report.json states (checked here from the EXR and that
/// statement), and every layer a display-encoded preview of its
/// transmittance; a mid-grey scene's preview is mid-grey, not black. The
/// drive images are the same bytes with or without previews, and
/// `--no-previews` writes none.
#[test]
fn views_and_layers_have_srgb_previews_and_drive_images_are_unchanged() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let r = decompose_ok(&p, &out, FAST);
    let scale = r["target"]["scale"].as_f64().unwrap();
    let tm = &r["previews"]["views"];
    let k = tm["k_per_cd_m2"].as_f64().unwrap();
    assert_eq!(tm["key"], 0.18);
    assert!(
        (k * tm["log_average_cd_m2"].as_f64().unwrap() - 0.18).abs() < 1e-12,
        "{tm}"
    );
    assert!(tm["operator"].as_str().unwrap().contains("Reinhard"));
    let outputs: Vec<&str> = r["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let views: Vec<&str> = outputs
        .iter()
        .filter(|f| f.starts_with("view-") && f.ends_with(".exr"))
        .copied()
        .collect();
    assert_eq!(views.len(), 5, "{outputs:?}");
    let w = [0.2126, 0.7152, 0.0722];
    for v in &views {
        let png_name = v.replace(".exr", ".png");
        assert!(outputs.contains(&png_name.as_str()), "{png_name}");
        let (info, srgb, codes) = png8(&out.join(&png_name));
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert!(srgb.is_some(), "{png_name}: no sRGB chunk");
        assert_eq!((info.width as usize, info.height as usize), (W, H));
        let ch: Vec<Vec<f32>> = ["R", "G", "B"]
            .iter()
            .map(|c| exr_channel(&out.join(v), c))
            .collect();
        for px in 0..W * H {
            let rgb = [0, 1, 2].map(|c| scale * ch[c][px] as f64);
            let y: f64 = (0..3).map(|c| w[c] * rgb[c]).sum();
            let s = k / (1.0 + k * y);
            for c in 0..3 {
                let want = srgb_code(rgb[c] * s);
                let got = codes[3 * px + c] as f64;
                // The EXR holds half floats: within a code.
                assert!(
                    (got - want).abs() <= 1.0,
                    "{png_name} {px}/{c}: {got} vs {want}"
                );
            }
        }
    }
    let layers = r["display"]["layer"].as_array().unwrap().len();
    for k in 0..layers {
        let name = format!("layer-{k}-preview.png");
        assert!(outputs.contains(&name.as_str()), "{name}");
        let (info, srgb, codes) = png8(&out.join(&name));
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        assert!(srgb.is_some());
        let chans: &[&str] = if k == 0 { &["R", "G", "B"] } else { &["Y"] };
        assert_eq!(
            info.color_type,
            if k == 0 {
                png::ColorType::Rgb
            } else {
                png::ColorType::Grayscale
            }
        );
        let t: Vec<Vec<f32>> = chans
            .iter()
            .map(|c| exr_channel(&out.join(format!("layer-{k}.exr")), c))
            .collect();
        for px in 0..W * H {
            for (c, tc) in t.iter().enumerate() {
                let want = srgb_code(tc[px] as f64);
                let got = codes[chans.len() * px + c] as f64;
                assert!(
                    (got - want).abs() <= 0.5 + 1e-9,
                    "{name} {px}: {got} vs {want}"
                );
            }
        }
    }

    // Without previews: none written or listed, the drive images byte for
    // byte the same.
    let bare = d.path().join("bare");
    let rb = decompose_ok(&p, &bare, &["--views", "3", "--no-previews"]);
    assert!(rb["previews"].is_null());
    for f in rb["outputs"].as_array().unwrap() {
        let f = f.as_str().unwrap();
        assert!(
            !(f.ends_with("-preview.png") || (f.starts_with("view-") && f.ends_with(".png"))),
            "{f}"
        );
    }
    for k in 0..layers {
        for ext in ["png", "tif"] {
            let name = format!("layer-{k}.{ext}");
            assert_eq!(
                std::fs::read(out.join(&name)).unwrap(),
                std::fs::read(bare.join(&name)).unwrap(),
                "{name}"
            );
        }
        assert!(!bare.join(format!("layer-{k}-preview.png")).exists());
    }
    assert!(!bare.join("view-1-1.png").exists());

    // A uniform mid-grey scene: its views' previews are mid-range codes,
    // not near black.
    let grey = d.path().join("grey.exr");
    let g = vec![0.18f32; W * H];
    l3d_hdr::io::write::write_exr(
        &grey,
        W,
        H,
        vec![("R", g.clone()), ("G", g.clone()), ("B", g)],
        l3d_hdr::io::write::ExrPrecision::Float,
        l3d_hdr::io::write::ExrCompression::None,
        None,
    )
    .unwrap();
    let go = d.path().join("grey-out");
    decompose_ok(&grey, &go, FAST);
    let (_, _, codes) = png8(&go.join("view-1-1.png"));
    let mean = codes.iter().map(|&c| c as f64).sum::<f64>() / codes.len() as f64;
    assert!((90.0..=130.0).contains(&mean), "mid grey shows as {mean}");
    assert!(codes.iter().all(|&c| c > 64), "a mid-grey pixel near black");
}

/// Run `args` and return (exit code, stdout, stderr).
fn run_bin(args: &[&str]) -> (Option<i32>, String, String) {
    let o = bin().args(args).output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A refusal: the exit code, one line on stderr holding every one of
/// `needles`, and no output folder.
fn assert_refused(args: &[&str], out: &Path, code: i32, needles: &[&str]) {
    let (c, _, err) = run_bin(args);
    assert_eq!(c, Some(code), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: no '{n}' in {err}");
    }
    assert!(!out.exists(), "{args:?} wrote output");
}

#[test]
fn led_backlights_finer_than_pixels_or_over_budget_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, 128, 64, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let (p, o) = (p.to_str().unwrap(), out.to_str().unwrap());
    let led = ["decompose", p, "-o", o, "-q", "--preset", "led-lcd"];
    // LEDs closer than the 0.2745 mm pixels.
    for pitch in ["0.1", "0.01"] {
        let mut a = led.to_vec();
        a.extend(["--led-pitch", pitch, "--max-memory", "100"]);
        assert_refused(
            &a,
            &out,
            2,
            &[&format!("LED pitch {pitch} mm"), "pixel pitch 0.2745 mm"],
        );
    }
    // At 0.3 mm the 128x64 image has about 119 x 70 LEDs, each pixel
    // reached by all 119 of its grid row's LEDs (the cut-off is 31.6 mm):
    // 70 x 128 x 119 = 1.07 M taps of 8 bytes for the field, as many for
    // the curvature's squared PSF, about 17 MiB; the image's planes
    // (8192 px x 240 bytes, 1.9 MiB) fit 10 MiB, the LED solve does not.
    let mut a = led.to_vec();
    a.extend(["--led-pitch", "0.3", "--max-memory", "10"]);
    assert_refused(&a, &out, 3, &["LED solve", "LEDs", "--max-memory"]);
    let (_, _, err) = run_bin(&a);
    let needed: u64 = err
        .split(" needs ")
        .nth(1)
        .and_then(|s| s.split(" MiB").next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(needed >= 17, "{err}");
    // Within a budget that holds it, it runs.
    let mut a = led.to_vec();
    a.extend(["--led-pitch", "0.3", "--max-memory", "200"]);
    let (c, _, err) = run_bin(&a);
    assert_eq!(c, Some(0), "{err}");
    let r = report(&out);
    let leds = r["backlight"]["leds"].as_u64().unwrap();
    assert!((8000..8600).contains(&leds), "{leds}");
}

#[test]
fn downsampling_below_eight_pixels_a_side_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, 128, 64, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let (p, o) = (p.to_str().unwrap(), out.to_str().unwrap());
    for (f, size) in [("1000", "1x1"), ("10", "13x7")] {
        assert_refused(
            &["decompose", p, "-o", o, "-q", "--downsample", f],
            &out,
            2,
            &[&format!("--downsample {f}"), size, "8x8", "--downsample 9"],
        );
    }
    // 64 / 9 rounds up to 8 rows.
    let r = decompose_ok(Path::new(p), &out, &["--downsample", "9", "--views", "3"]);
    assert_eq!(r["input"]["solved_height"], 8);
}

#[test]
fn a_solve_stopped_short_warns_on_stderr() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let (p, o) = (p.to_str().unwrap(), out.to_str().unwrap());
    let (c, stdout, err) = run_bin(&["decompose", p, "-o", o, "--max-iterations", "3"]);
    assert_eq!(c, Some(0), "{err}");
    assert!(stdout.contains("NOT converged"), "{stdout}");
    let lines: Vec<&str> = err.trim().lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("l3d-hdr: warning:"), "{err}");
    for n in [
        "3 iterations",
        "reached",
        "asked for",
        "1.0e-3",
        "--require-convergence",
    ] {
        assert!(lines[0].contains(n), "no '{n}' in {err}");
    }
    // compare says so too, for its optimum.
    let cmp = d.path().join("c");
    let cmp = cmp.to_str().unwrap();
    let (c, _, err) = run_bin(&["compare", p, "-o", cmp, "--max-iterations", "3"]);
    assert_eq!(c, Some(0), "{err}");
    let lines: Vec<&str> = err.trim().lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("l3d-hdr: warning: the tomographic solve stopped at 3 iterations"),
        "{err}"
    );
    // A converged run says nothing on stderr.
    let (c, _, err) = run_bin(&["decompose", p, "-o", o, "--force", "--views", "3"]);
    assert_eq!(c, Some(0), "{err}");
    assert_eq!(err.trim(), "", "{err}");
    // --require-convergence still makes it an error.
    let (c, _, err) = run_bin(&[
        "decompose",
        p,
        "-o",
        o,
        "--force",
        "--max-iterations",
        "3",
        "--require-convergence",
    ]);
    assert_eq!(c, Some(5), "{err}");
}

#[test]
fn a_gap_on_a_one_layer_display_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let (p, o) = (p.to_str().unwrap(), out.to_str().unwrap());
    for extra in [
        &["--preset", "paper-hdr-1", "--gap", "2"][..],
        &["--preset", "led-lcd", "--gap", "1"][..],
        &["--layers", "1", "--gap", "0"][..],
    ] {
        let mut a = vec!["decompose", p, "-o", o];
        a.extend(extra);
        assert_refused(&a, &out, 2, &["--gap", "one layer"]);
    }
    let sweep = d.path().join("s");
    assert_refused(
        &[
            "design-sweep",
            p,
            "-o",
            sweep.to_str().unwrap(),
            "--preset",
            "paper-hdr-1",
            "--param",
            "gap",
            "--values",
            "0,1",
        ],
        &sweep,
        2,
        &["one layer"],
    );
    // A gap with more layers than one stays valid.
    decompose_ok(
        Path::new(p),
        &out,
        &["--layers", "2", "--gap", "1", "--views", "3"],
    );
}

#[test]
fn a_tile_as_large_as_the_image_solves_untiled() {
    // decompose IMAGE -o OUT --views 3 --tile PX, then `extra`.
    let tiled = |p: &Path, out: &Path, px: &str, extra: &[&str]| {
        let mut a = vec![
            "decompose",
            p.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--views",
            "3",
            "--tile",
            px,
        ];
        a.extend(extra);
        run_bin(&a)
    };
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let out = d.path().join("o");
    let (c, _, err) = tiled(&p, &out, "4096", &["-q"]);
    assert_eq!(c, Some(0), "{err}");
    let r = report(&out);
    assert!(r["solver"].get("tiles").is_none(), "{}", r["solver"]);
    // -q prints only errors; without it the warning says what happened.
    let (c, _, err) = tiled(&p, &out, "4096", &["--force"]);
    assert_eq!(c, Some(0), "{err}");
    assert!(
        err.contains("--tile 4096") && err.contains("untiled"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // Two 64 px cores of a 128x64 image, each with its halo reaching
    // every edge: both tiles would be the whole image.
    let p = d.path().join("b.exr");
    write_exr_rgb(&p, 128, 64, Compression::ZIP16, false, false, false);
    let out = d.path().join("o2");
    let (c, _, err) = tiled(&p, &out, "64", &[]);
    assert_eq!(c, Some(0), "{err}");
    assert!(
        err.contains("--tile 64") && err.contains("untiled"),
        "{err}"
    );
    assert!(report(&out)["solver"].get("tiles").is_none());
    // 256x128 in 64 px cores: 8 tiles, most of them nearly the whole
    // image, are solved as asked, with a warning of the overlap.
    let p = d.path().join("c.exr");
    write_exr_rgb(&p, 256, 128, Compression::ZIP16, false, false, false);
    let out = d.path().join("o3");
    let (c, _, err) = tiled(&p, &out, "64", &[]);
    assert_eq!(c, Some(0), "{err}");
    assert_eq!(report(&out)["solver"]["tiles"]["count"], 8);
    assert!(
        err.contains("8 tiles") && err.contains("times over"),
        "{err}"
    );
}

#[test]
fn eight_bit_input_is_flagged_as_not_hdr() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.png");
    image::RgbImage::from_fn(W as u32, H as u32, |x, y| {
        image::Rgb([(x * 6) as u8, (y * 10) as u8, 128])
    })
    .save(&p)
    .unwrap();
    let out = d.path().join("o");
    let (c, _, err) = run_bin(&[
        "decompose",
        p.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--views",
        "3",
    ]);
    assert_eq!(c, Some(0), "{err}");
    assert!(
        err.contains("8-bit") && err.contains("not an HDR image"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let r = report(&out);
    assert_eq!(r["input"]["sample_type"], "u8");
    let note = r["input"]["not_hdr"].as_str().unwrap();
    // The darkest non-zero 8-bit code through the sRGB curve.
    let decades = -(1.0f64 / 255.0 / 12.92).log10();
    assert!(note.contains(&format!("{decades:.1} decades")), "{note}");
    // A 16-bit PNG carries no such note.
    let p16 = d.path().join("b.png");
    image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(W as u32, H as u32, |x, y| {
        image::Rgb([(x * 1500) as u16, (y * 2500) as u16, 30000])
    })
    .save(&p16)
    .unwrap();
    let r = decompose_ok(&p16, &d.path().join("o16"), FAST);
    assert!(r["input"].get("not_hdr").is_none(), "{}", r["input"]);
}

#[test]
fn argument_errors_are_one_line_with_exit_code_2() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let p = p.to_str().unwrap();
    for (args, needle) in [
        (vec!["decompose", p, "--bogus"], "--bogus"),
        (vec!["decompose"], "required"),
        (vec!["decompose", p, "--mode", "fast"], "fast"),
        (vec!["frobnicate"], "frobnicate"),
    ] {
        let (c, stdout, err) = run_bin(&args);
        assert_eq!(c, Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("l3d-hdr: error: "), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.contains("--help"),
            "{args:?}: {err}"
        );
        assert!(stdout.is_empty(), "{args:?}: {stdout}");
    }
    let (_, _, err) = run_bin(&["decompose", p, "--bogus"]);
    assert!(err.contains("see l3d-hdr decompose --help"), "{err}");
    for args in [
        &["--help"][..],
        &["decompose", "--help"][..],
        &["--version"][..],
    ] {
        let (c, stdout, err) = run_bin(args);
        assert_eq!(c, Some(0), "{args:?}: {err}");
        assert!(stdout.lines().count() >= 1 && err.is_empty(), "{args:?}");
    }
    // Negative numbers reach the tool's own checks.
    let out = d.path().join("o");
    let o = out.to_str().unwrap();
    for (opt, value, needle) in [
        ("--peak-nits", "-5", "peak luminance must be > 0"),
        ("--pitch", "-1", "pixel pitch must be > 0"),
        ("--contrast", "-3", "contrast"),
        ("--fov", "-10", "field of view"),
    ] {
        assert_refused(&["decompose", p, "-o", o, opt, value], &out, 2, &[needle]);
    }
    // A display file that cannot be read is a display-file error.
    let missing = d.path().join("no-such-display.toml");
    assert_refused(
        &[
            "decompose",
            p,
            "-o",
            o,
            "--display",
            missing.to_str().unwrap(),
        ],
        &out,
        2,
        &["no-such-display.toml"],
    );
}

#[test]
fn tile_help_states_the_halo_the_tiles_use() {
    let (c, stdout, _) = run_bin(&["decompose", "--help"]);
    assert_eq!(c, Some(0));
    let want = format!("({} px halo)", l3d_hdr::TILE_HALO_PX);
    assert!(stdout.contains(&want), "{stdout}");
}

#[test]
fn presets_table_marks_the_default_and_prints_a_preset_file() {
    let (c, stdout, err) = run_bin(&["presets"]);
    assert_eq!(c, Some(0), "{err}");
    for n in [
        "layers",
        "contrast",
        "peak cd/m2",
        "black cd/m2",
        "built in",
        "l3d-hdr presets NAME",
    ] {
        assert!(stdout.contains(n), "no '{n}' in {stdout}");
    }
    let default = stdout
        .lines()
        .find(|l| l.starts_with('*'))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        default.contains(l3d_hdr::display::DEFAULT_PRESET),
        "{default}"
    );
    for (name, _) in l3d_hdr::display::PRESETS {
        let display = l3d_hdr::DisplayFile::preset(name)
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let row = stdout
            .lines()
            .find(|l| l.split_whitespace().any(|w| w == *name))
            .unwrap_or_else(|| panic!("{name}: {stdout}"));
        let cols: Vec<&str> = row.trim_start_matches('*').split_whitespace().collect();
        assert_eq!(cols[1], display.layers.len().to_string(), "{row}");
        let peak: f64 = cols[3].parse().unwrap();
        let black: f64 = cols[4].parse().unwrap();
        // Peak B prod t_max, black B floor prod t_min.
        let b = display.backlight_cd_m2;
        let tmax: f64 = display.layers.iter().map(|l| l.t_max).product();
        let tmin: f64 = display.layers.iter().map(|l| l.t_min).product();
        let floor = display.led.as_ref().map_or(1.0, |l| l.spec.min_level);
        // Three significant digits (or whole units, above 1000).
        assert!((peak / (b * tmax) - 1.0).abs() < 5e-3, "{row}");
        assert!((black / (b * floor * tmin) - 1.0).abs() < 5e-3, "{row}");
        let contrast: f64 = cols[2].trim_end_matches(":1").parse().unwrap();
        assert!(
            (contrast / display.dynamic_range() - 1.0).abs() < 5e-3,
            "{row}"
        );
    }
    // One preset as a display file: it loads back as the same display.
    let d = tempfile::tempdir().unwrap();
    let (c, text, err) = run_bin(&["presets", "dual-lcd"]);
    assert_eq!(c, Some(0), "{err}");
    let file = d.path().join("mine.toml");
    std::fs::write(&file, &text).unwrap();
    let mine = l3d_hdr::DisplayFile::read(&file).unwrap();
    assert_eq!(mine, l3d_hdr::DisplayFile::preset("dual-lcd").unwrap());
    let (c, _, err) = run_bin(&["presets", "no-such"]);
    assert_eq!(c, Some(2), "{err}");
    assert!(err.contains("unknown preset"), "{err}");
}

#[test]
fn inspect_prints_indented_json_or_compact_on_request() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.exr");
    write_exr_rgb(&p, W, H, Compression::ZIP16, false, false, false);
    let (c, stdout, err) = run_bin(&["inspect", p.to_str().unwrap()]);
    assert_eq!(c, Some(0), "{err}");
    assert!(stdout.trim().lines().count() > 5, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["width"], W);
    let (c, stdout, err) = run_bin(&["inspect", p.to_str().unwrap(), "--compact"]);
    assert_eq!(c, Some(0), "{err}");
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    let w: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(w["height"], H);
}

#[test]
fn design_sweep_marks_exact_points_and_has_no_heuristic_convergence() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sweep");
    let o = out.to_str().unwrap();
    let sample = common::root().join("samples/studio.exr");
    let (c, stdout, err) = run_bin(&[
        "design-sweep",
        sample.to_str().unwrap(),
        "-o",
        o,
        "--preset",
        "paper-hdr-2",
        "--downsample",
        "16",
        "--param",
        "gap",
        "--values",
        "0,2",
        "--peak-percentile",
        "90",
    ]);
    assert_eq!(c, Some(0), "{err}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    let exact = rows
        .iter()
        .filter(|row| row["psnr_log10_db"].as_f64().is_none_or(|v| v > 150.0))
        .count();
    assert!(exact > 0, "no exact point at gap 0: {rows:?}");
    for row in rows {
        match row["mode"].as_str().unwrap() {
            "heuristic" => assert!(row["converged"].is_null(), "{row}"),
            _ => assert!(row["converged"].is_boolean(), "{row}"),
        }
    }
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let col = csv
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "converged")
        .unwrap();
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let want_na = cells[3] == "heuristic";
        assert_eq!(cells[col] == "n/a", want_na, "{line}");
    }
    assert!(
        stdout.contains("exact") && stdout.contains("150 dB"),
        "{stdout}"
    );
    let svg = std::fs::read_to_string(out.join("sweep.svg")).unwrap();
    assert!(
        svg.contains("exact (&gt;150 dB)") || svg.contains("exact (>150 dB)"),
        "no exact label"
    );
}
