//! Broken light-field view folders, each built in a temporary folder:
//! for tests/lightfield_views.rs (the library), and for the binary-level
//! checks of `decompose-lightfield` (one-line error, exit code 3).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// One broken set of views and the error it must give.
pub struct BrokenViews {
    pub name: &'static str,
    /// The folder or pattern to read.
    pub input: PathBuf,
    /// `--grid N` to give with it.
    pub grid: Option<usize>,
    /// The file or folder the one-line error must name.
    pub culprit: PathBuf,
    /// Words the error must hold.
    pub reason: &'static str,
    /// Whether finding the views fails already (else reading them does).
    pub fails_in_discovery: bool,
}

/// A 4x3 (or `w x h`) 8-bit PNG whatever its name.
fn png(path: &Path, w: u32, h: u32) {
    image::RgbImage::from_fn(w, h, |x, y| image::Rgb([40 * x as u8, 60 * y as u8, 100]))
        .save_with_format(path, image::ImageFormat::Png)
        .unwrap();
}

fn numbered(dir: &Path, name: impl Fn(usize) -> String, numbers: impl Iterator<Item = usize>) {
    std::fs::create_dir_all(dir).unwrap();
    for k in numbers {
        png(&dir.join(name(k)), 4, 3);
    }
}

/// A `parameters.cfg` in the benchmark's format (its `boxes` scene's,
/// with `n x n` cameras and a `w x h` resolution).
pub fn hci_parameters(n: usize, w: usize, h: usize) -> String {
    format!(
        "[intrinsics]\nfocal_length_mm = 100.0\nimage_resolution_x_px = {w}\nimage_resolution_y_px = {h}\n\
         sensor_size_mm = 35.0\nfstop = 100.0\n\n[extrinsics]\nnum_cams_x = {n}\nnum_cams_y = {n}\n\
         baseline_mm = 6.0\nfocus_distance_m = 1.149999976158142\n\n[meta]\nscene = boxes\n\
         disp_min = -2.2\ndisp_max = 1.4\n"
    )
}

/// An HCI folder of `n x n` 4x3 views without the views `skip`, and
/// `cfg` as its `parameters.cfg`.
fn hci(dir: &Path, n: usize, skip: &[usize], cfg: &str) {
    numbered(
        dir,
        |k| format!("input_Cam{k:03}.png"),
        (0..n * n).filter(|k| !skip.contains(k)),
    );
    std::fs::write(dir.join("parameters.cfg"), cfg).unwrap();
    std::fs::write(dir.join("gt_disp_lowres.pfm"), b"ignored").unwrap();
}

/// Every broken set, built under `root`.
pub fn write_all(root: &Path) -> Vec<BrokenViews> {
    let mut v = Vec::new();

    let dir = root.join("missing-view");
    numbered(
        &dir,
        |k| format!("dragon-{k:02}.png"),
        (1..=9).filter(|&k| k != 5),
    );
    v.push(BrokenViews {
        name: "missing-view",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("dragon-05.png"),
        reason: "view 5 is missing",
        fails_in_discovery: true,
    });

    let dir = root.join("hci-missing-view");
    hci(&dir, 3, &[8], &hci_parameters(3, 4, 3));
    v.push(BrokenViews {
        name: "hci-missing-view",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("input_Cam008.png"),
        reason: "missing",
        fails_in_discovery: true,
    });

    let dir = root.join("mixed-sizes");
    numbered(&dir, |k| format!("v-{k}.png"), 1..=4);
    png(&dir.join("v-3.png"), 5, 3);
    v.push(BrokenViews {
        name: "mixed-sizes",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("v-3.png"),
        reason: "same size",
        fails_in_discovery: false,
    });

    let dir = root.join("truncated-png");
    numbered(&dir, |k| format!("v-{k}.png"), 1..=4);
    let bytes = std::fs::read(dir.join("v-2.png")).unwrap();
    std::fs::write(dir.join("v-2.png"), &bytes[..bytes.len() / 2]).unwrap();
    v.push(BrokenViews {
        name: "truncated-png",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("v-2.png"),
        reason: "",
        fails_in_discovery: false,
    });

    let dir = root.join("non-square-count");
    numbered(&dir, |k| format!("dragon-{k:02}.png"), 1..=8);
    v.push(BrokenViews {
        name: "non-square-count",
        input: dir.clone(),
        grid: None,
        culprit: dir.clone(),
        reason: "square",
        fails_in_discovery: true,
    });

    let dir = root.join("wrong-grid-count");
    numbered(&dir, |k| format!("dragon-{k:02}.png"), 1..=9);
    v.push(BrokenViews {
        name: "wrong-grid-count",
        input: dir.clone(),
        grid: Some(2),
        culprit: dir.join("dragon-05.png"),
        reason: "--grid 2",
        fails_in_discovery: true,
    });

    let dir = root.join("bad-parameters-cfg");
    hci(
        &dir,
        3,
        &[],
        &hci_parameters(3, 4, 3).replace("num_cams_x = 3", "num_cams_x = nine"),
    );
    v.push(BrokenViews {
        name: "bad-parameters-cfg",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("parameters.cfg"),
        reason: "num_cams_x",
        fails_in_discovery: true,
    });

    let dir = root.join("hci-wrong-resolution");
    hci(&dir, 3, &[], &hci_parameters(3, 512, 512));
    v.push(BrokenViews {
        name: "hci-wrong-resolution",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("parameters.cfg"),
        reason: "image_resolution_x_px",
        fails_in_discovery: false,
    });

    let dir = root.join("mixed-layouts");
    hci(&dir, 2, &[], &hci_parameters(2, 4, 3));
    png(&dir.join("view-0-0.exr"), 4, 3);
    v.push(BrokenViews {
        name: "mixed-layouts",
        input: dir.clone(),
        grid: None,
        culprit: dir.clone(),
        reason: "mixed layouts",
        fails_in_discovery: true,
    });

    let dir = root.join("duplicate-index");
    numbered(&dir, |k| format!("v-{k:02}.png"), 1..=4);
    png(&dir.join("v-1.png"), 4, 3);
    v.push(BrokenViews {
        name: "duplicate-index",
        input: dir.clone(),
        grid: None,
        culprit: dir.join("v-1.png"),
        reason: "twice",
        fails_in_discovery: true,
    });

    let dir = root.join("empty");
    std::fs::create_dir_all(&dir).unwrap();
    v.push(BrokenViews {
        name: "empty",
        input: dir.clone(),
        grid: None,
        culprit: dir.clone(),
        reason: "no files",
        fails_in_discovery: true,
    });

    v
}
