//! MTF physics (one layer flat, zero gap ~1, monotone fall with the gap)
//! and the report files.

use assert_cmd::Command;
use l3d_hdr::display::{DisplayFile, DisplayOverrides};
use l3d_hdr::mtf::{self, MtfConfig, Orientation};
use l3d_hdr::solver::Mode;

fn display(preset: &str, ov: DisplayOverrides) -> l3d_hdr::display::Display {
    DisplayFile::preset(preset).unwrap().resolve(&ov).unwrap()
}

fn cfg() -> MtfConfig {
    MtfConfig {
        frequency_indices: vec![1, 4, 16, 32, 64],
        ..Default::default()
    }
}

#[test]
fn one_layer_mtf_is_flat_at_what_the_layer_shows() {
    let d = display("paper-hdr-1", DisplayOverrides::default());
    for mode in [Mode::Tomographic, Mode::Heuristic] {
        for o in [Orientation::Horizontal, Orientation::Vertical] {
            let c = mtf::measure_curve(&d, mode, 1.0, o, &cfg()).unwrap();
            for p in &c.points {
                assert!(
                    (p.mtf_mean - 1.0).abs() < 1e-3 && (p.mtf_worst - 1.0).abs() < 1e-3,
                    "{mode:?} {o:?} {p:?}"
                );
                // The largest modulation of one 3.3:1 layer.
                assert!((p.target_contrast - 2.3 / 4.3).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn two_layers_at_zero_gap_keep_all_contrast_and_lose_it_with_the_gap() {
    let c = cfg();
    let at = |gap: f64, mode: Mode| {
        let d = display(
            "paper-hdr-2",
            DisplayOverrides {
                gap_mm: Some(gap),
                ..Default::default()
            },
        );
        mtf::measure_curve(&d, mode, 1.0, Orientation::Horizontal, &c).unwrap()
    };
    for mode in [Mode::Tomographic, Mode::Heuristic] {
        let zero = at(0.0, mode);
        for p in &zero.points {
            assert!(p.mtf_mean > 0.99 && p.mtf_worst > 0.99, "{mode:?} {p:?}");
        }
    }
    // The single-layer level: what the front layer alone can modulate,
    // relative to the two-layer display's range.
    let single = (2.3 / 4.3) / ((3.3f64 * 3.3 - 1.0) / (3.3 * 3.3 + 1.0));
    let mut last = f64::INFINITY;
    let mut nyquist = Vec::new();
    for gap in [0.0, 0.5, 1.0, 2.0, 4.0, 8.0] {
        let curve = at(gap, Mode::Tomographic);
        let hf = curve.points.last().unwrap().mtf_mean;
        nyquist.push((gap, hf));
        assert!(
            hf <= last + 1e-6,
            "Nyquist MTF rose with the gap: {nyquist:?}"
        );
        assert!(
            hf >= single - 0.02,
            "below the single-layer level {single}: {nyquist:?}"
        );
        last = hf;
    }
    assert!(
        last - single < 0.05,
        "large gaps should approach the single-layer level {single}: {nyquist:?}"
    );
}

#[test]
fn report_files_are_valid() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("mtf");
    let o = Command::cargo_bin("l3d-hdr")
        .unwrap()
        .args([
            "mtf",
            "-q",
            "--preset",
            "paper-hdr-2",
            "--views",
            "3",
            "--mode",
            "both",
            "--modulation",
            "1,0.5",
            "--sweep",
            "gap=0,2",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(out.join("mtf.svg")).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("mtf.svg parses as XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert!(svg.contains("cycles/mm") && svg.contains("paper-hdr-2"));
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out.join("mtf.png")).unwrap(),
    ));
    let mut rd = dec.read_info().unwrap();
    let mut buf = vec![0u8; rd.output_buffer_size().unwrap()];
    let info = rd.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), l3d_hdr::plot::PNG_SIZE);
    assert!(
        buf.iter().any(|&b| b < 100),
        "the plot has dark pixels (axes, text)"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("mtf.json")).unwrap()).unwrap();
    // 2 modes x (1, 2 layers + 2 sweep gaps) x 2 modulations x 2 orientations.
    assert_eq!(json["curves"].as_array().unwrap().len(), 32);
    let csv = std::fs::read_to_string(out.join("mtf.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 32 * 15);
    assert!(csv.lines().next().unwrap().contains("cycles_per_degree"));
    let html = std::fs::read_to_string(out.join("mtf.html")).unwrap();
    assert_eq!(html.matches("data:image/png;base64,").count(), 4);
    for f in [
        "chart-target.png",
        "chart-centre-view.png",
        "chart-error.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // Bad options: one line, nothing written.
    for args in [
        vec!["--modulation", "1.5"],
        vec!["--sweep", "pitch=1"],
        vec!["--viewing-distance", "0"],
    ] {
        let o2 = d.path().join("never");
        let r = Command::cargo_bin("l3d-hdr")
            .unwrap()
            .arg("mtf")
            .args(&args)
            .arg("-o")
            .arg(&o2)
            .output()
            .unwrap();
        assert!(!r.status.success(), "{args:?}");
        assert!(!o2.exists(), "{args:?}");
    }
}
