//! Write one synthetic 3840x2160 RGB frame with each EXR compression, as
//! float and as half, and print the time and size (the measurements quoted
//! in `src/io/write.rs`).
//!
//!     cargo run --release --example exr_encodings

use exr::prelude::*;
use std::time::Instant;
fn main() {
    let (w, h) = (3840usize, 2160usize);
    let mk = |c: f32| -> Vec<f32> {
        (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f32 / w as f32, (p / w) as f32 / h as f32);
                let base = 0.02 + 0.4 * (0.5 + 0.5 * (9.0 * x).sin() * (7.0 * y).cos()).powi(2);
                let tex = 0.05 * ((97.0 * x).sin() * (61.0 * y).sin());
                (base + tex).max(0.001) * c * (1.0 + 0.01 * ((p * 7919 % 101) as f32 / 101.0))
            })
            .collect()
    };
    let (r, g, b) = (mk(0.9), mk(1.0), mk(1.1));
    for (name, comp) in [
        ("none", Compression::Uncompressed),
        ("rle", Compression::RLE),
        ("zips", Compression::ZIP1),
        ("zip", Compression::ZIP16),
        ("piz", Compression::PIZ),
        ("pxr24", Compression::PXR24),
    ] {
        for half in [false, true] {
            let ch = |n: &str, v: &Vec<f32>| {
                if half {
                    AnyChannel::new(
                        n,
                        FlatSamples::F16(v.iter().map(|&x| f16::from_f32(x)).collect()),
                    )
                } else {
                    AnyChannel::new(n, FlatSamples::F32(v.clone()))
                }
            };
            let layer = Layer::new(
                (w, h),
                LayerAttributes::default(),
                Encoding {
                    compression: comp,
                    blocks: Blocks::ScanLines,
                    line_order: LineOrder::Increasing,
                },
                AnyChannels::sort(smallvec::smallvec![ch("R", &r), ch("G", &g), ch("B", &b)]),
            );
            let img = Image::from_layer(layer);
            let t = Instant::now();
            let path = format!("/tmp/eb-{name}-{half}.exr");
            img.write().to_file(&path).unwrap();
            let dt = t.elapsed().as_secs_f64();
            let sz = std::fs::metadata(&path).unwrap().len();
            println!("{name} half={half} {dt:.3} s {:.1} MB", sz as f64 / 1e6);
            std::fs::remove_file(&path).unwrap();
        }
    }
}
