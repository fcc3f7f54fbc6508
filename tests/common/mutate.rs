//! Deterministic mutants of small valid files of every kind the tool
//! reads, for the never-panic suite (tests/mutation.rs) and the soak run
//! (examples/soak.rs).
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A valid file to mutate.
pub struct Seed {
    pub name: String,
    /// Extension the readers choose the format by.
    pub ext: &'static str,
    pub bytes: Vec<u8>,
}

fn pattern(w: usize, h: usize, c: usize) -> Vec<f32> {
    (0..w * h)
        .map(|p| 0.05 + ((p * (c + 3)) % 17) as f32 * 0.4)
        .collect()
}

fn exr_seed(
    name: &str,
    compression: exr::prelude::Compression,
    tiled: bool,
    half: bool,
    parts: usize,
) -> Option<Seed> {
    use exr::prelude::*;
    let (w, h) = (24, 20);
    let layer = |label: &str| {
        let chans: SmallVec<[AnyChannel<FlatSamples>; 4]> = ["B", "G", "R"]
            .iter()
            .enumerate()
            .map(|(c, n)| {
                let v = pattern(w, h, c);
                let samples = if half {
                    FlatSamples::F16(v.iter().map(|&x| f16::from_f32(x)).collect())
                } else {
                    FlatSamples::F32(v)
                };
                AnyChannel::new(*n, samples)
            })
            .collect();
        Layer::new(
            (w, h),
            LayerAttributes::named(label),
            Encoding {
                compression,
                blocks: if tiled {
                    Blocks::Tiles(Vec2(8, 8))
                } else {
                    Blocks::ScanLines
                },
                line_order: LineOrder::Increasing,
            },
            AnyChannels::sort(chans),
        )
    };
    let mut buf = std::io::Cursor::new(Vec::new());
    let ok = if parts == 1 {
        Image::from_layer(layer("main"))
            .write()
            .to_buffered(&mut buf)
            .is_ok()
    } else {
        let layers: Vec<_> = (0..parts).map(|k| layer(&format!("part{k}"))).collect();
        Image::from_layers(
            ImageAttributes::new(IntegerBounds::from_dimensions((w, h))),
            layers,
        )
        .write()
        .to_buffered(&mut buf)
        .is_ok()
    };
    ok.then(|| Seed {
        name: name.into(),
        ext: "exr",
        bytes: buf.into_inner(),
    })
}

fn image_seed(name: &str, ext: &'static str, format: image::ImageFormat) -> Seed {
    let (w, h) = (16u32, 12u32);
    let mut buf = std::io::Cursor::new(Vec::new());
    match format {
        image::ImageFormat::Hdr => {
            let img = image::Rgb32FImage::from_fn(w, h, |x, y| {
                image::Rgb([x as f32 * 0.3, y as f32 * 0.1 + 0.01, 2.5])
            });
            image::DynamicImage::ImageRgb32F(img)
                .write_to(&mut buf, format)
                .unwrap();
        }
        _ => {
            let img = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
                image::Rgb([(x * 4000) as u16, (y * 5000) as u16, 30000])
            });
            image::DynamicImage::ImageRgb16(img)
                .write_to(&mut buf, format)
                .unwrap();
        }
    }
    Seed {
        name: name.into(),
        ext,
        bytes: buf.into_inner(),
    }
}

fn pfm_seed() -> Seed {
    let (w, h) = (9, 7);
    let mut b = format!("PF\n{w} {h}\n-1.0\n").into_bytes();
    for v in pattern(w, h, 0)
        .iter()
        .flat_map(|&v| [v, v * 0.5, v * 0.25])
    {
        b.extend(v.to_le_bytes());
    }
    Seed {
        name: "pfm".into(),
        ext: "pfm",
        bytes: b,
    }
}

/// Every seed: OpenEXR in every compression the `exr` crate writes,
/// scanline and tiled, half and float, one and two parts, and the bundled
/// DWAB sample; Radiance `.hdr`;
/// 16-bit PNG and TIFF; PFM; the shipped display files.
pub fn seeds() -> Vec<Seed> {
    use exr::prelude::Compression as C;
    let mut v = Vec::new();
    for (cname, c) in [
        ("none", C::Uncompressed),
        ("rle", C::RLE),
        ("zips", C::ZIP1),
        ("zip", C::ZIP16),
        ("piz", C::PIZ),
        ("pxr24", C::PXR24),
        ("b44", C::B44),
        ("b44a", C::B44A),
    ] {
        for tiled in [false, true] {
            for half in [false, true] {
                let name = format!(
                    "exr-{cname}-{}-{}",
                    if tiled { "tiled" } else { "scanline" },
                    if half { "half" } else { "float" }
                );
                v.extend(exr_seed(&name, c, tiled, half, 1));
            }
        }
    }
    v.extend(exr_seed("exr-multipart-zip", C::ZIP16, false, false, 2));
    v.extend(exr_seed("exr-multipart-tiled-piz", C::PIZ, true, true, 2));
    v.push(image_seed("hdr", "hdr", image::ImageFormat::Hdr));
    v.push(image_seed("png16", "png", image::ImageFormat::Png));
    v.push(image_seed("tiff16", "tif", image::ImageFormat::Tiff));
    v.push(pfm_seed());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // DWAB, which the `exr` crate reads but does not write: the bundled
    // sample.
    if let Ok(b) = std::fs::read(root.join("samples/studio.exr")) {
        v.push(Seed {
            name: "exr-dwab-sample".into(),
            ext: "exr",
            bytes: b,
        });
    }
    let mut displays: Vec<_> = std::fs::read_dir(root.join("calibration"))
        .into_iter()
        .flatten()
        .chain(
            std::fs::read_dir(root.join("tests/invalid/displays"))
                .into_iter()
                .flatten(),
        )
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    displays.sort();
    for p in displays {
        if let Ok(b) = std::fs::read(&p) {
            v.push(Seed {
                name: format!("toml-{}", p.file_stem().unwrap().to_string_lossy()),
                ext: "toml",
                bytes: b,
            });
        }
    }
    for (name, text) in l3d_hdr::display::PRESETS {
        v.push(Seed {
            name: format!("toml-preset-{name}"),
            ext: "toml",
            bytes: text.as_bytes().to_vec(),
        });
    }
    v
}

/// An OpenEXR file's header layout: where each attribute's value starts
/// and how long it is, where each header ends, and where the offset
/// tables begin. Empty for anything that does not parse as one.
pub struct ExrLayout {
    pub boundaries: Vec<usize>,
    pub values: Vec<(usize, usize)>,
    pub tables: usize,
}

pub fn exr_layout(b: &[u8]) -> ExrLayout {
    let mut out = ExrLayout {
        boundaries: vec![4, 8],
        values: Vec::new(),
        tables: b.len(),
    };
    if b.len() < 8 || b[..4] != [0x76, 0x2f, 0x31, 0x01] {
        return out;
    }
    let multipart = b[5] & 0x10 != 0;
    let mut at = 8;
    let cstr = |at: usize| b[at..].iter().position(|&c| c == 0).map(|n| at + n);
    loop {
        // One header: attributes up to an empty name.
        loop {
            let Some(end) = cstr(at) else { return out };
            if end == at {
                at += 1;
                out.boundaries.push(at);
                break;
            }
            let Some(tend) = cstr(end + 1) else {
                return out;
            };
            if tend + 5 > b.len() {
                return out;
            }
            let size = i32::from_le_bytes(b[tend + 1..tend + 5].try_into().unwrap());
            if size < 0 || tend + 5 + size as usize > b.len() {
                return out;
            }
            out.values.push((tend + 5, size as usize));
            at = tend + 5 + size as usize;
            out.boundaries.push(at);
        }
        if !multipart || b.get(at) == Some(&0) {
            if multipart {
                at += 1;
                out.boundaries.push(at);
            }
            break;
        }
    }
    out.tables = at;
    out
}

const EXTREME_I32: [i32; 9] = [
    0,
    1,
    -1,
    i32::MAX,
    i32::MIN,
    0x7fff,
    0xffff,
    1 << 24,
    -(1 << 30),
];

/// One mutant of `seed`, drawn from `rng`: a truncation (at a header
/// boundary or anywhere), byte flips, extreme integers written into header
/// fields (or anywhere in the first bytes), chunk offsets pointing
/// anywhere, or a block of bytes duplicated over, or swapped with, another.
/// Display files get text mutations: numbers replaced by extreme values,
/// lines duplicated or dropped, bytes flipped.
pub fn mutate(seed: &Seed, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = seed.bytes.clone();
    if b.is_empty() {
        return b;
    }
    if seed.ext == "toml" && rng.gen_bool(0.6) {
        return mutate_text(&b, rng);
    }
    let layout = if seed.ext == "exr" {
        exr_layout(&b)
    } else {
        ExrLayout {
            boundaries: vec![],
            values: vec![],
            tables: b.len().min(64),
        }
    };
    let n = b.len();
    match rng.gen_range(0..7) {
        0 => {
            // Truncate at a header boundary (or just before or after one).
            let cut = if !layout.boundaries.is_empty() && rng.gen_bool(0.7) {
                let at = layout.boundaries[rng.gen_range(0..layout.boundaries.len())];
                (at as isize + rng.gen_range(-1..=1)).clamp(0, n as isize) as usize
            } else {
                rng.gen_range(0..n)
            };
            b.truncate(cut);
        }
        1 => {
            for _ in 0..rng.gen_range(1..=8) {
                let i = rng.gen_range(0..n);
                b[i] ^= 1 << rng.gen_range(0..8);
            }
        }
        2 | 3 => {
            // An extreme integer into a header field.
            let v = EXTREME_I32[rng.gen_range(0..EXTREME_I32.len())];
            let at = if !layout.values.is_empty() {
                let (start, size) = layout.values[rng.gen_range(0..layout.values.len())];
                start + 4 * rng.gen_range(0..(size / 4).max(1))
            } else {
                rng.gen_range(0..layout.tables.max(1))
            };
            if at + 4 <= n {
                b[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        4 => {
            // A chunk offset pointing anywhere.
            let entries = (n.saturating_sub(layout.tables)) / 8;
            if entries > 0 {
                let e = layout.tables + 8 * rng.gen_range(0..entries.min(64));
                let v: u64 = match rng.gen_range(0..4) {
                    0 => 0,
                    1 => u64::MAX,
                    2 => rng.gen_range(0..2 * n as u64),
                    _ => rng.gen::<u64>(),
                };
                if e + 8 <= n {
                    b[e..e + 8].copy_from_slice(&v.to_le_bytes());
                }
            } else {
                let i = rng.gen_range(0..n);
                b[i] = rng.gen();
            }
        }
        5 => {
            // Duplicate a block over another place.
            let len = rng.gen_range(1..=(n / 2).max(1));
            let from = rng.gen_range(0..=n - len);
            let to = rng.gen_range(0..=n - len);
            let block = b[from..from + len].to_vec();
            b[to..to + len].copy_from_slice(&block);
        }
        _ => {
            // Swap two blocks (reordered chunks).
            let len = rng.gen_range(1..=(n / 3).max(1));
            if 2 * len <= n {
                let a = rng.gen_range(0..=n - 2 * len);
                let c = rng.gen_range(a + len..=n - len);
                let (x, y) = b.split_at_mut(c);
                x[a..a + len].swap_with_slice(&mut y[..len]);
            }
        }
    }
    b
}

fn mutate_text(b: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let text = String::from_utf8_lossy(b).into_owned();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return b.to_vec();
    }
    const EXTREME: [&str; 10] = [
        "0",
        "-1",
        "1e308",
        "-1e308",
        "nan",
        "inf",
        "9223372036854775807",
        "1e-320",
        "\"x\"",
        "[]",
    ];
    match rng.gen_range(0..3) {
        0 => {
            // A number (the value after `=`) replaced.
            let i = rng.gen_range(0..lines.len());
            if let Some(eq) = lines[i].find('=') {
                let key = lines[i][..eq].to_string();
                lines[i] = format!("{key}= {}", EXTREME[rng.gen_range(0..EXTREME.len())]);
            }
        }
        1 => {
            let i = rng.gen_range(0..lines.len());
            let l = lines[i].clone();
            lines.insert(rng.gen_range(0..=lines.len()), l);
        }
        _ => {
            lines.remove(rng.gen_range(0..lines.len()));
        }
    }
    let mut out = lines.join("\n").into_bytes();
    out.push(b'\n');
    out
}

/// The mutant stream of `seed_value`: mutant `i` of seed `i % seeds.len()`.
pub fn rng(seed_value: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed_value)
}
