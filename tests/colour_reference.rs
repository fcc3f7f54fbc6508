//! OpenColorIO conversions and luminance weights, as the tool uses them,
//! against colour-science (tests/reference/colour_reference.py).

mod common;

use l3d_hdr::colour::{Chromaticities, Colour, ColourSettings};

#[test]
fn conversions_and_weights_match_colour_science() {
    let c = Colour::open(&ColourSettings::default()).unwrap();
    // A spread of pixels: greys, primaries, saturated and HDR values.
    let mut pixels = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..4 {
                pixels.extend([i as f32 * 0.23, j as f32 * 0.19 + 0.01, k as f32 * 0.31]);
            }
        }
    }
    pixels.extend([
        1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 8.0, 4.0, 2.0, 150.0, 60.0, 20.0,
    ]);
    let linear = "Linear Rec.709 (sRGB)";
    let pairs = [
        ("sRGB - Texture", linear),
        ("ACEScg", linear),
        ("ACES2065-1", linear),
        ("Linear Rec.2020", linear),
        ("Linear P3-D65", linear),
        (linear, "ACEScg"),
    ];
    let mut conversions = Vec::new();
    for (src, dst) in pairs {
        let mut input = pixels.clone();
        if src == "sRGB - Texture" {
            // Encoded values live in [0, 1].
            input.iter_mut().for_each(|v| *v = v.min(1.0));
        }
        let mut out = input.clone();
        c.convert(&mut out, src, dst).unwrap();
        conversions
            .push(serde_json::json!({"src": src, "dst": dst, "input": input, "output": out}));
    }
    // Inputs tagged with chromaticities that name no colourspace: sRGB
    // primaries adapted to D50, and a wide made-up gamut with a D55-like
    // white.
    for arr in [
        [
            0.6484, 0.3309, 0.3212, 0.5978, 0.1559, 0.0661, 0.3457, 0.3585,
        ],
        [0.69, 0.30, 0.20, 0.76, 0.14, 0.05, 0.3324, 0.3474],
    ] {
        let chroma = Chromaticities::from_array(arr);
        let space = c
            .input_space(&ColourSettings::default(), Some(&chroma), false)
            .unwrap();
        let mut out = pixels.clone();
        c.convert_input(&mut out, &space, linear).unwrap();
        conversions.push(serde_json::json!({
            "src": "primaries", "primaries": arr, "dst": linear,
            "input": pixels, "output": out
        }));
    }
    let mut weights = serde_json::Map::new();
    for ws in [linear, "ACEScg", "Linear Rec.2020", "ACES2065-1"] {
        let settings = ColourSettings {
            working_colourspace: Some(ws.into()),
            ..Default::default()
        };
        let name = c.working_space(&settings).unwrap();
        let (w, _) = c.luminance_weights(&name).unwrap();
        weights.insert(ws.into(), serde_json::json!(w));
    }
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("cases.json");
    std::fs::write(
        &f,
        serde_json::to_string(&serde_json::json!({"conversions": conversions, "weights": weights}))
            .unwrap(),
    )
    .unwrap();
    let out = common::python("colour_reference.py", &[&f]);
    eprintln!("{out}");
    assert!(out.contains("colour reference:"), "{out}");
}
