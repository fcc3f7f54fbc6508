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
    println!("wrote broken inputs to {}", dir.display());
}
