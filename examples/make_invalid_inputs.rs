//! Regenerates the broken inputs in `tests/invalid/` (every file there must
//! make `decompose` fail with a clear error):
//!
//!     cargo run --release --example make_invalid_inputs
use exr::prelude::*;
use std::path::Path;

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/invalid");
    std::fs::create_dir_all(&dir).unwrap();
    // An empty file and a text file with an image name.
    std::fs::write(dir.join("empty.exr"), b"").unwrap();
    std::fs::write(
        dir.join("not-an-image.exr"),
        b"this is a text file, not an image\n",
    )
    .unwrap();
    // A real EXR cut in half, and one with its pixel data scrambled.
    let sample =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/studio.exr")).unwrap();
    std::fs::write(dir.join("truncated.exr"), &sample[..sample.len() / 2]).unwrap();
    let mut corrupt = sample.clone();
    let n = corrupt.len();
    for b in corrupt[n / 3..n / 3 + 4096].iter_mut() {
        *b ^= 0x5a;
    }
    // Also break the offset table so the damage cannot go unnoticed.
    for b in corrupt[400..600].iter_mut() {
        *b = 0xff;
    }
    std::fs::write(dir.join("corrupt.exr"), &corrupt).unwrap();
    // An EXR with only a depth channel.
    let z = AnyChannel::new("Z", FlatSamples::F32(vec![1.0; 16 * 8]));
    let layer = Layer::new(
        (16, 8),
        LayerAttributes::default(),
        Encoding::UNCOMPRESSED,
        AnyChannels::sort(smallvec::smallvec![z]),
    );
    Image::from_layer(layer)
        .write()
        .to_file(dir.join("no-colour-channels.exr"))
        .unwrap();
    // A PFM whose header declares 100000 x 100000 pixels (and holds none).
    std::fs::write(dir.join("huge-declared.pfm"), b"PF\n100000 100000\n-1.0\n").unwrap();
    // A truncated PFM.
    let mut pfm = b"PF\n4 4\n-1.0\n".to_vec();
    pfm.extend(std::iter::repeat_n(0u8, 20));
    std::fs::write(dir.join("truncated.pfm"), &pfm).unwrap();
    // A PNG cut short.
    let img = image::RgbImage::from_pixel(32, 32, image::Rgb([10, 200, 30]));
    let png_path = dir.join("tmp.png");
    img.save(&png_path).unwrap();
    let png = std::fs::read(&png_path).unwrap();
    std::fs::remove_file(&png_path).unwrap();
    std::fs::write(dir.join("truncated.png"), &png[..png.len() / 2]).unwrap();
    // A valid small EXR whose data window is then rewritten to declare
    // 537088000 x 780587508 pixels (inside the exr crate's coordinate
    // limits; the byte count overflows a 64-bit product with the job's
    // bytes per pixel).
    let small = |name: &str, w: usize, h: usize| {
        let r = AnyChannel::new("R", FlatSamples::F32(vec![0.5; w * h]));
        let g = AnyChannel::new("G", FlatSamples::F32(vec![0.5; w * h]));
        let b = AnyChannel::new("B", FlatSamples::F32(vec![0.5; w * h]));
        Layer::new(
            (w, h),
            LayerAttributes::named(name),
            Encoding::UNCOMPRESSED,
            AnyChannels::sort(smallvec::smallvec![r, g, b]),
        )
    };
    let mut buf = std::io::Cursor::new(Vec::new());
    Image::from_layer(small("main", 4, 4))
        .write()
        .to_buffered(&mut buf)
        .unwrap();
    let mut bytes = buf.into_inner();
    set_data_window(&mut bytes, 0, [0, 0, 537_088_000 - 1, 780_587_508 - 1]);
    std::fs::write(dir.join("overflowing-window.exr"), &bytes).unwrap();
    // A two-part EXR: a small first part, and a second whose data window
    // declares 60000 x 60000 pixels (about 43 GB decoded; the decoder
    // decodes every part).
    let mut buf = std::io::Cursor::new(Vec::new());
    Image::empty(ImageAttributes::new(IntegerBounds::from_dimensions((4, 4))))
        .with_layer(small("small", 4, 4))
        .with_layer(small("huge", 4, 4))
        .write()
        .to_buffered(&mut buf)
        .unwrap();
    let mut bytes = buf.into_inner();
    set_data_window(&mut bytes, 1, [0, 0, 59_999, 59_999]);
    std::fs::write(dir.join("huge-second-part.exr"), &bytes).unwrap();
    println!("wrote broken inputs to {}", dir.display());
}

/// Rewrite the `dataWindow` attribute of part `part` (the `part`-th one
/// in the header bytes) to `[x_min, y_min, x_max, y_max]`.
fn set_data_window(bytes: &mut [u8], part: usize, window: [i32; 4]) {
    let key = b"dataWindow\0box2i\0";
    let mut at = 0;
    for _ in 0..=part {
        at += bytes[at..]
            .windows(key.len())
            .position(|w| w == key)
            .expect("a dataWindow attribute")
            + key.len();
    }
    // The attribute's size (16), then four little-endian i32.
    let values = at + 4;
    for (k, v) in window.iter().enumerate() {
        bytes[values + 4 * k..values + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
}
