//! Writes the generated motion sequences into a folder: pans of 2, 6 and
//! 12 pixels a frame across the bundled `interior.exr`, and a bright blob
//! moving 20 pixels a frame over a still crop of it:
//!
//!     cargo run --release --example make_motion_sequences -- [FOLDER] [FRAMES] [DOWNSAMPLE]
//!
//! (default `sequences`, 8 frames, the sample downsampled 2x into frames
//! of 320x192; 1 gives 640x384), e.g. for
//! `l3d-hdr decompose-sequence sequences/pan-6px.%04d.exr --cold-baseline -o out`.
#[path = "../tests/common/sequences.rs"]
mod sequences;

use std::path::{Path, PathBuf};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(args.first().map_or("sequences", |s| s.as_str()));
    let frames: usize = args
        .get(1)
        .map_or(8, |s| s.parse().expect("FRAMES is a number"));
    let downsample: usize = args
        .get(2)
        .map_or(2, |s| s.parse().expect("DOWNSAMPLE is 1 or 2"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let size = (640 / downsample, 384 / downsample);
    for speed in [2, 6, 12] {
        let p = sequences::write_pan(root, "interior.exr", speed, frames, size, &dir, downsample);
        println!("{}", p.display());
    }
    let speed = 20.0;
    let sigma = 12.0 / downsample as f32;
    let p = sequences::write_blob(
        root,
        "interior.exr",
        speed,
        sigma,
        frames,
        size,
        &dir,
        downsample,
    );
    println!("{}", p.display());
}
