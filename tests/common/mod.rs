//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Run a Python reference script; panics with its output if it fails.
/// The reference checks are part of the suite: a missing Python or
/// package is a failure, not a skip (scripts/test installs them).
pub fn python(script: &str, args: &[&Path]) -> String {
    python_at(&format!("tests/reference/{script}"), args)
}

/// Run the Python script at `path` (relative to the repository root) and
/// return its standard output; panics with both streams if it fails.
pub fn python_at(path: &str, args: &[&Path]) -> String {
    let out = Command::new("python3")
        .arg(root().join(path))
        .args(args)
        .output()
        .expect("python3 must be installed (scripts/test installs it)");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{path} failed:\n{stdout}\n{stderr}");
    stdout
}

/// RGB spaces as EXR chromaticities (r, g, b, white in CIE xy) that the
/// built-in config has no colourspace for, plus random valid ones from a
/// fixed seed.
pub fn tagged_spaces() -> Vec<(String, [f64; 8])> {
    use rand::{Rng, SeedableRng};
    let mut v: Vec<(String, [f64; 8])> = vec![
        (
            "sRGB adapted to D50".into(),
            [
                0.6484, 0.3309, 0.3212, 0.5978, 0.1559, 0.0661, 0.3457, 0.3585,
            ],
        ),
        (
            "Adobe RGB (1998)".into(),
            [0.64, 0.33, 0.21, 0.71, 0.15, 0.06, 0.3127, 0.3290],
        ),
        (
            "ProPhoto RGB".into(),
            [
                0.7347, 0.2653, 0.1596, 0.8404, 0.0366, 0.0001, 0.3457, 0.3585,
            ],
        ),
        (
            "DCI-P3 (DCI white)".into(),
            [0.680, 0.320, 0.265, 0.690, 0.150, 0.060, 0.314, 0.351],
        ),
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x1A3D);
    while v.len() < 10 {
        // A white near the daylight locus and primaries around it, jittered
        // in angle and distance.
        let w = [
            0.31 + rng.gen_range(-0.03..0.03),
            0.33 + rng.gen_range(-0.03..0.03),
        ];
        let mut arr = [0.0; 8];
        for k in 0..3 {
            let a = (k as f64 * 120.0 + rng.gen_range(-25.0..25.0) - 20.0).to_radians();
            let r = rng.gen_range(0.15..0.4);
            arr[2 * k] = w[0] + r * a.cos();
            arr[2 * k + 1] = w[1] + r * a.sin();
        }
        arr[6] = w[0];
        arr[7] = w[1];
        let c = l3d_hdr::colour::Chromaticities::from_array(arr);
        if c.rgb_to_xyz().is_ok() && c.known_colourspace().is_none() {
            v.push((format!("random #{}", v.len() - 3), arr));
        }
    }
    v
}

/// Chromium flags for this machine's closed network (see the env notes).
pub fn chromium(profile: &Path) -> std::process::Command {
    let mut c = std::process::Command::new("chromium");
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--virtual-time-budget=10000",
    ]);
    c.arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// Recorded at load on <body>: images, images decoded, script and console
/// errors.
pub const HOOK: &str = r#"<script>
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message)); });
(function () { var orig = console.error; console.error = function () { window.__errors.push(Array.prototype.join.call(arguments, ' ')); orig.apply(console, arguments); }; })();
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.setAttribute('data-images', String(imgs.length));
  document.body.setAttribute('data-images-decoded', String(ok));
  document.body.setAttribute('data-errors', String(window.__errors.length));
});
</script>"#;

/// What [`open_in_chromium`] saw.
#[derive(Debug)]
pub struct PageCheck {
    pub images: usize,
    pub images_decoded: usize,
    pub errors: usize,
    /// The page's DOM after load.
    pub dom: String,
}

/// Open the self-contained report `shipped` in headless Chromium (profiles
/// under `work`): it must hold no script and load nothing from elsewhere;
/// a copy with [`HOOK`] records its images, those decoded and any script
/// or console error, and a screenshot (1280 x 1600, the top of the page) must show a
/// rendered page, not a blank one: more than `min_drawn` of its pixels darker than
/// `luma_below` (8-bit grey).
pub fn open_in_chromium(shipped: &Path, work: &Path, luma_below: f64, min_drawn: f64) -> PageCheck {
    std::fs::create_dir_all(work).unwrap();
    let text = std::fs::read_to_string(shipped).unwrap();
    assert!(!text.contains("src=\"http") && !text.contains("src=\"file"));
    assert!(!text.contains("<script"), "the shipped page has a script");
    let html = work.join("hooked.html");
    std::fs::write(
        &html,
        text.replacen("</head>", &format!("{HOOK}</head>"), 1),
    )
    .unwrap();
    let dom = chromium(&work.join("profile-dom"))
        .arg("--dump-dom")
        .arg(format!("file://{}", html.display()))
        .output()
        .expect("chromium must be installed (scripts/setup installs it)");
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout).into_owned();
    let attr = |name: &str| -> usize {
        let key = format!("{name}=\"");
        let at = dom
            .find(&key)
            .unwrap_or_else(|| panic!("no {name} in the DOM"));
        dom[at + key.len()..]
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let check = PageCheck {
        images: attr("data-images"),
        images_decoded: attr("data-images-decoded"),
        errors: attr("data-errors"),
        dom: dom.clone(),
    };
    let shot = work.join("shot.png");
    let s = chromium(&work.join("profile-shot"))
        .arg("--window-size=1280,1600")
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let img = image::open(&shot).unwrap().to_luma8();
    assert_eq!((img.width(), img.height()), (1280, 1600));
    let px: Vec<f64> = img.pixels().map(|p| p.0[0] as f64).collect();
    let mean = px.iter().sum::<f64>() / px.len() as f64;
    let var = px.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / px.len() as f64;
    assert!(
        var.sqrt() > 20.0,
        "{}: screenshot nearly uniform",
        shipped.display()
    );
    let dark = px.iter().filter(|v| **v < luma_below).count() as f64 / px.len() as f64;
    eprintln!(
        "{}: {:.1} % of the screenshot below {luma_below}",
        shipped.display(),
        100.0 * dark
    );
    assert!(
        dark > min_drawn,
        "{}: no image content drawn ({dark})",
        shipped.display()
    );
    check
}
