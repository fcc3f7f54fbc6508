//! Writes the generated test sequences (a pan, a moving highlight and a
//! fade, 48 frames of 80x48 each, from the bundled samples) into a folder:
//!
//!     cargo run --release --example make_sequences -- [FOLDER] [FRAMES] [DOWNSAMPLE]
//!
//! (default `sequences`, 48 frames, the samples downsampled 8x; 1 gives
//! frames of 640x384), e.g. for
//! `l3d-hdr compare-sequence sequences/highlight.%04d.exr -o cmp`.
#[path = "../tests/common/sequences.rs"]
mod sequences;

use std::path::{Path, PathBuf};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(args.first().map_or("sequences", |s| s.as_str()));
    let frames: usize = args
        .get(1)
        .map_or(48, |s| s.parse().expect("FRAMES is a number"));
    let downsample: usize = args
        .get(2)
        .map_or(8, |s| s.parse().expect("DOWNSAMPLE is 1, 2, 4 or 8"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (kind, sample) in [
        (sequences::Kind::Pan, "interior.exr"),
        (sequences::Kind::Highlight, "studio.exr"),
        (sequences::Kind::Fade, "interior.exr"),
    ] {
        let p = sequences::write_at(root, sample, kind, frames, &dir, downsample);
        println!("{}", p.display());
    }
}
