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
