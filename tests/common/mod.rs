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
