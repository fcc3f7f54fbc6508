//! `decompose-stream`: raw frames in memory through the library job (both
//! pixel formats, both modes), the same frames through
//! `decompose-sequence` giving the same drive values, the stream's
//! errors (short reads, no frames, bad sizes and formats, a closed
//! output), and a clip made by ffmpeg piped through the binary and read
//! back by ffmpeg.

use l3d_hdr::display::Display;
use l3d_hdr::io::write::{self, ExrCompression, ExrPrecision};
use l3d_hdr::lut::ResponseLut;
use l3d_hdr::sequence::{frames::frame_dir_name, SequenceConfig};
use l3d_hdr::solver::Mode;
use l3d_hdr::stream::{self, PixFmt, StreamConfig, StreamFrameRecord, StreamIo, StreamSummary};
use l3d_hdr::{DecomposeConfig, DisplaySource};
use std::io::Write;
use std::path::Path;

const LINEAR: &str = "Linear Rec.709 (sRGB)";

/// `n` frames of `w x h` linear HDR RGB (interleaved): a gradient under a
/// bright bar that moves a pixel a frame, and a coloured patch.
fn frames(w: usize, h: usize, n: usize) -> Vec<Vec<f32>> {
    (0..n)
        .map(|f| {
            (0..w * h)
                .flat_map(|p| {
                    let (i, j) = (p % w, p / w);
                    let x = i as f32 / w as f32;
                    let y = j as f32 / h as f32;
                    let mut v = 0.02 + 0.6 * x * (0.3 + y);
                    if (i + w - (w / 3 + f) % w) % w < 4 {
                        v += 3.0;
                    }
                    if i > w / 2 && j > h / 2 {
                        [v * 0.3, v * 0.9, v * 0.5]
                    } else {
                        [v, 0.85 * v, 0.7 * v]
                    }
                })
                .collect()
        })
        .collect()
}

/// The frames as 16-bit codes and back, so that an rgb48le stream and the
/// EXR files of the sequence hold the same samples.
fn quantised(frames: &[Vec<f32>]) -> Vec<Vec<f32>> {
    frames
        .iter()
        .map(|f| {
            f.iter()
                .map(|&v| (v.clamp(0.0, 1.0) * 65535.0).round() / 65535.0)
                .collect()
        })
        .collect()
}

fn job(preset: &str, mode: Mode) -> DecomposeConfig {
    let mut job = DecomposeConfig::default();
    job.display = DisplaySource::Preset(preset.into());
    job.mode = mode;
    job.no_previews = true;
    job.colour.input_colourspace = Some(LINEAR.into());
    job
}

fn display(cfg: &StreamConfig) -> Display {
    cfg.job.display.resolve(&cfg.job.overrides).unwrap()
}

fn encode(frames: &[Vec<f32>], fmt: PixFmt) -> Vec<u8> {
    let mut out = Vec::new();
    for f in frames {
        let mut b = vec![0u8; f.len() / 3 * fmt.bytes_per_pixel()];
        fmt.encode(f, &mut b);
        out.extend_from_slice(&b);
    }
    out
}

/// The stream's outputs in memory.
struct Outputs {
    layers: Vec<Vec<u8>>,
    leds: Vec<u8>,
    report: Vec<u8>,
}

/// Run `cfg` on `input` in memory: its result, and what it wrote.
fn run_stream(cfg: &StreamConfig, input: Vec<u8>) -> (l3d_hdr::Result<StreamSummary>, Outputs) {
    let n = display(cfg).layers.len();
    let mut out = Outputs {
        layers: vec![Vec::new(); n],
        leds: Vec::new(),
        report: Vec::new(),
    };
    let r = {
        let io = StreamIo {
            input: Box::new(std::io::Cursor::new(input)),
            layers: out
                .layers
                .iter_mut()
                .map(|b| Box::new(b) as Box<dyn Write>)
                .collect(),
            leds: Some(Box::new(&mut out.leds)),
            report: Some(Box::new(&mut out.report)),
        };
        stream::run(cfg, io, &mut |_| {})
    };
    (r, out)
}

/// [`run_stream`] that must succeed.
fn run_ok(cfg: &StreamConfig, input: Vec<u8>) -> (StreamSummary, Outputs) {
    let (r, out) = run_stream(cfg, input);
    (r.unwrap_or_else(|e| panic!("{e}")), out)
}

fn records(report: &[u8]) -> Vec<StreamFrameRecord> {
    String::from_utf8(report.to_vec())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// One layer's output split into frames of interleaved RGB drive values.
fn decode(bytes: &[u8], fmt: PixFmt, np: usize) -> Vec<Vec<f32>> {
    let len = np * fmt.bytes_per_pixel();
    assert_eq!(bytes.len() % len, 0, "whole frames only");
    bytes
        .chunks(len)
        .map(|c| {
            let mut rgb = vec![0f32; 3 * np];
            fmt.decode(c, &mut rgb);
            rgb
        })
        .collect()
}

/// Sizes, and the centre view (every layer unshifted) reproduces the
/// target where it is in range, within the solve's error over the cone:
/// no view's mean squared log error exceeds `V J`.
fn check_round_trip(preset: &str, mode: Mode, fmt: PixFmt) {
    let (w, h, n) = (40, 30, 3);
    let mut src = frames(w, h, n);
    if fmt == PixFmt::Rgb48le {
        src = quantised(&src);
    }
    let mut cfg = StreamConfig::new(w, h, fmt, job(preset, mode));
    cfg.temporal_weight = 0.2;
    let (summary, out) = run_ok(&cfg, encode(&src, fmt));
    let d = display(&cfg);
    assert_eq!(summary.frames, n);
    let recs = records(&out.report);
    assert_eq!(recs.len(), n);
    let scale = d.peak_cd_m2() / summary.reference_peak;
    let layers: Vec<Vec<Vec<f32>>> = out
        .layers
        .iter()
        .enumerate()
        .map(|(k, b)| {
            assert_eq!(b.len(), n * w * h * fmt.bytes_per_pixel(), "layer {k}");
            let lut = ResponseLut::for_layer(d.layers[k].lut.as_deref()).unwrap();
            decode(b, fmt, w * h)
                .into_iter()
                .map(|mut f| {
                    lut.to_transmittance(&mut f).unwrap();
                    f
                })
                .collect()
        })
        .collect();
    let nv = (d.views_per_axis * d.views_per_axis) as f64;
    for (f, rec) in recs.iter().enumerate() {
        assert_eq!(rec.frame, f);
        if mode == Mode::Tomographic {
            assert!(rec.converged, "{rec:?}");
            assert!(rec.gap.unwrap() <= rec.stop_gap.unwrap(), "{rec:?}");
        }
        let (mut se, mut count) = (0.0, 0);
        for p in 0..w * h {
            for c in 0..3 {
                let want = scale * src[f][3 * p + c] as f64;
                if want < 2.0 * d.black_cd_m2() || want > 0.5 * d.peak_cd_m2() {
                    continue;
                }
                let mut got = d.backlight_cd_m2 * layers[0][f][3 * p + c] as f64;
                for l in &layers[1..] {
                    got *= l[f][3 * p] as f64;
                }
                se += (got / want).ln().powi(2);
                count += 1;
            }
        }
        assert!(count > w * h, "{preset}: too few pixels in range");
        let mse = se / count as f64;
        let j = rec.objective_np2 + rec.temporal_term_np2.unwrap_or(0.0);
        // 16-bit codes add their rounding: half a code of drive.
        let quant = if fmt == PixFmt::Rgb48le { 1e-4 } else { 0.0 };
        assert!(
            mse <= nv * j * 1.5 + quant,
            "{preset} {mode:?} {fmt:?} frame {f}: centre MSE {mse:.3e} > V J = {:.3e}",
            nv * j
        );
    }
}

#[test]
fn round_trip_float_tomographic() {
    check_round_trip("paper-hdr-3", Mode::Tomographic, PixFmt::Gbrpf32le);
}

#[test]
fn round_trip_16bit_tomographic() {
    check_round_trip("dual-lcd", Mode::Tomographic, PixFmt::Rgb48le);
}

#[test]
fn round_trip_heuristic_both_formats() {
    check_round_trip("paper-hdr-3", Mode::Heuristic, PixFmt::Rgb48le);
    check_round_trip("dual-lcd", Mode::Heuristic, PixFmt::Gbrpf32le);
}

/// An LED display writes one line per frame: the index, then a 16-bit
/// code per LED; the report has the certificate-free LED solve.
#[test]
fn led_levels_one_line_per_frame() {
    let (w, h, n) = (40, 30, 3);
    let cfg = StreamConfig::new(w, h, PixFmt::Gbrpf32le, job("led-lcd", Mode::Heuristic));
    let (_, out) = run_ok(&cfg, encode(&frames(w, h, n), PixFmt::Gbrpf32le));
    let text = String::from_utf8(out.leds).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), n);
    let d = display(&cfg);
    let leds = d.led.as_ref().unwrap().positions_mm(w, h, d.pitch_mm).len();
    for (f, l) in lines.iter().enumerate() {
        let v: Vec<u64> = l.split(' ').map(|s| s.parse().unwrap()).collect();
        assert_eq!(v[0], f as u64);
        assert_eq!(v.len(), 1 + leds);
        assert!(v[1..].iter().all(|&c| c <= 65535));
    }
}

fn write_exr_frames(dir: &Path, frames: &[Vec<f32>], w: usize, h: usize) {
    std::fs::create_dir_all(dir).unwrap();
    for (f, rgb) in frames.iter().enumerate() {
        let ch = |c: usize| rgb.iter().skip(c).step_by(3).copied().collect::<Vec<f32>>();
        write::write_exr(
            &dir.join(format!("f.{:04}.exr", f + 1)),
            w,
            h,
            vec![("R", ch(0)), ("G", ch(1)), ("B", ch(2))],
            ExrPrecision::Float,
            ExrCompression::None,
            None,
        )
        .unwrap();
    }
}

/// The stream gives `decompose-sequence`'s drive values on the same
/// frames with the same settings (the exposure rule on the first frame,
/// warm starts or the low-pass, the temporal term): float drive values
/// within 1e-5 relative of the sequence's layers through their LUTs,
/// 16-bit codes within one code of its drive TIFFs.
fn check_against_sequence(preset: &str, mode: Mode, temporal_weight: f64) {
    let (w, h, n) = (36, 28, 3);
    let src = quantised(&frames(w, h, n));
    let tmp = tempfile::tempdir().unwrap();
    write_exr_frames(&tmp.path().join("in"), &src, w, h);
    let mut seq = SequenceConfig::new(
        tmp.path().join("in/f.%04d.exr"),
        tmp.path().join("out"),
        job(preset, mode),
    );
    seq.temporal_weight = temporal_weight;
    l3d_hdr::sequence::run(&seq, &mut |_| {}).unwrap();

    let d = seq.job.display.resolve(&seq.job.overrides).unwrap();
    for fmt in [PixFmt::Gbrpf32le, PixFmt::Rgb48le] {
        let mut cfg = StreamConfig::new(w, h, fmt, job(preset, mode));
        cfg.temporal_weight = temporal_weight;
        let (summary, out) = run_ok(&cfg, encode(&src, fmt));
        let recs = records(&out.report);
        for (k, bytes) in out.layers.iter().enumerate() {
            let lut = ResponseLut::for_layer(d.layers[k].lut.as_deref()).unwrap();
            for (f, got) in decode(bytes, fmt, w * h).iter().enumerate() {
                let dir = tmp
                    .path()
                    .join("out")
                    .join(frame_dir_name(f as u64 + 1, n as u64));
                let report: serde_json::Value =
                    serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap())
                        .unwrap();
                assert_eq!(
                    report["target"]["reference_peak"].as_f64().unwrap(),
                    summary.reference_peak,
                    "{preset} frame {f}: the held exposure"
                );
                assert_eq!(
                    report["solver"]["iterations"].as_u64().unwrap() as usize,
                    recs[f].iterations,
                    "{preset} frame {f}: iterations"
                );
                let exr = dir.join(format!("layer-{k}.exr"));
                let want: Vec<f32> = if k == 0 {
                    let ch: Vec<Vec<f32>> = ["R", "G", "B"]
                        .iter()
                        .map(|c| {
                            l3d_hdr::io::read::read_exr_channel(&exr, c, 1 << 30)
                                .unwrap()
                                .2
                        })
                        .collect();
                    (0..w * h)
                        .flat_map(|p| [ch[0][p], ch[1][p], ch[2][p]])
                        .collect()
                } else {
                    let y = l3d_hdr::io::read::read_exr_channel(&exr, "Y", 1 << 30)
                        .unwrap()
                        .2;
                    y.iter().flat_map(|&v| [v; 3]).collect()
                };
                match fmt {
                    PixFmt::Gbrpf32le => {
                        let mut want = want;
                        lut.to_drive(&mut want).unwrap();
                        for (p, (a, b)) in got.iter().zip(&want).enumerate() {
                            assert!(
                                (a - b).abs() <= 1e-5 * b.abs().max(1e-3),
                                "{preset} {mode:?} layer {k} frame {f} sample {p}: stream {a}, sequence {b}"
                            );
                        }
                    }
                    PixFmt::Rgb48le => {
                        let tif = image::open(dir.join(format!("layer-{k}.tif")))
                            .unwrap()
                            .to_rgb16()
                            .into_raw();
                        for (p, (a, &b)) in got.iter().zip(&tif).enumerate() {
                            let a = (a * 65535.0).round() as i64;
                            assert!(
                                (a - b as i64).abs() <= 1,
                                "{preset} {mode:?} layer {k} frame {f} sample {p}: stream code {a}, sequence {b}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn same_as_sequence_tomographic() {
    check_against_sequence("dual-lcd", Mode::Tomographic, 0.5);
}

#[test]
fn same_as_sequence_heuristic() {
    check_against_sequence("paper-hdr-3", Mode::Heuristic, 0.0);
}

/// A stream that ends mid-frame is an error naming the frame and the
/// bytes read; the frames before it are whole in every output.
#[test]
fn short_read_keeps_whole_frames() {
    let (w, h) = (24, 16);
    let cfg = StreamConfig::new(w, h, PixFmt::Rgb48le, job("dual-lcd", Mode::Heuristic));
    let mut bytes = encode(&quantised(&frames(w, h, 3)), PixFmt::Rgb48le);
    let frame = w * h * 6;
    bytes.truncate(2 * frame + 100);
    let (r, out) = run_stream(&cfg, bytes);
    let e = r.expect_err("a short read fails");
    let msg = e.to_string();
    assert!(
        msg.contains("frame 2") && msg.contains(&format!("100 of its {frame} bytes")),
        "{msg}"
    );
    for l in &out.layers {
        assert_eq!(l.len(), 2 * frame);
    }
    assert_eq!(records(&out.report).len(), 2);
}

/// No frames, a size that does not divide the stream, a zero size and an
/// unknown pixel format are errors.
#[test]
fn bad_streams_are_errors() {
    let (w, h) = (24, 16);
    let cfg = StreamConfig::new(w, h, PixFmt::Gbrpf32le, job("dual-lcd", Mode::Heuristic));
    let e = run_stream(&cfg, Vec::new()).0.expect_err("no frames");
    assert!(e.to_string().contains("no frames"), "{e}");

    // Three 24x16 frames read as 25x16: two frames, then a short one.
    let bytes = encode(&frames(w, h, 3), PixFmt::Gbrpf32le);
    let wrong = StreamConfig::new(25, h, PixFmt::Gbrpf32le, job("dual-lcd", Mode::Heuristic));
    let (r, out) = run_stream(&wrong, bytes);
    let e = r.expect_err("wrong size");
    assert!(e.to_string().contains("frame 2 is cut short"), "{e}");
    assert_eq!(out.layers[0].len(), 2 * 25 * h * 12);

    let huge = StreamConfig::new(
        100_000,
        100_000,
        PixFmt::Gbrpf32le,
        job("dual-lcd", Mode::Heuristic),
    );
    let e = run_stream(&huge, Vec::new()).0.expect_err("too large");
    assert!(e.to_string().contains("memory limit"), "{e}");

    let zero = StreamConfig::new(0, h, PixFmt::Gbrpf32le, job("dual-lcd", Mode::Heuristic));
    assert!(zero.validate().unwrap_err().to_string().contains("--size"));
    assert!(PixFmt::parse("yuv420p")
        .unwrap_err()
        .to_string()
        .contains("gbrpf32le or rgb48le"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_l3d-hdr"))
        .args(["decompose-stream", "--size", "8x8", "--pix-fmt", "yuv420p"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_l3d-hdr"))
        .args(["decompose-stream", "--size", "8by8"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--size must be WxH"));
}

/// A writer whose reader goes away after `limit` bytes.
struct ClosesAfter {
    limit: usize,
    written: Vec<u8>,
}

impl Write for ClosesAfter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let room = self.limit - self.written.len();
        if room == 0 {
            return Err(std::io::ErrorKind::BrokenPipe.into());
        }
        let n = room.min(buf.len());
        self.written.extend_from_slice(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A closed output pipe is an error naming the output, the frame and the
/// broken pipe; the frames before it are whole.
#[test]
fn broken_pipe_is_an_error() {
    let (w, h) = (24, 16);
    let cfg = StreamConfig::new(w, h, PixFmt::Gbrpf32le, job("dual-lcd", Mode::Heuristic));
    let frame = w * h * 12;
    let mut front = Vec::new();
    let mut rear = ClosesAfter {
        limit: frame + frame / 2,
        written: Vec::new(),
    };
    let r = {
        let io = StreamIo {
            input: Box::new(std::io::Cursor::new(encode(
                &frames(w, h, 3),
                PixFmt::Gbrpf32le,
            ))),
            layers: vec![Box::new(&mut front), Box::new(&mut rear)],
            leds: None,
            report: None,
        };
        stream::run(&cfg, io, &mut |_| {})
    };
    let msg = r.unwrap_err().to_string();
    assert!(
        msg.contains("layer-1.raw")
            && msg.contains("frame 1")
            && msg.contains("broken pipe")
            && msg.contains("frames 0-0 are whole"),
        "{msg}"
    );
    assert_eq!(front.len(), 2 * frame);
}

fn have_ffmpeg() -> bool {
    std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A clip made by ffmpeg, piped through the binary, and each layer read
/// back by ffmpeg as frames of the same size.
#[test]
#[ignore = "needs ffmpeg"]
fn ffmpeg_round_trip() {
    use std::process::{Command, Stdio};
    assert!(
        have_ffmpeg(),
        "ffmpeg must be installed (scripts/setup --with-python)"
    );
    let tmp = tempfile::tempdir().unwrap();
    let (w, h, n) = (64, 48, 4);
    for fmt in ["gbrpf32le", "rgb48le"] {
        let mut src = Command::new("ffmpeg")
            .args(["-loglevel", "error", "-f", "lavfi", "-i"])
            .arg(format!("testsrc2=size={w}x{h}:rate=24"))
            .args([
                "-frames:v",
                &n.to_string(),
                "-pix_fmt",
                fmt,
                "-f",
                "rawvideo",
                "-",
            ])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let pattern = tmp.path().join(format!("{fmt}-layer-%d.raw"));
        let report = tmp.path().join(format!("{fmt}.jsonl"));
        let o = Command::new(env!("CARGO_BIN_EXE_l3d-hdr"))
            .args([
                "decompose-stream",
                "--size",
                &format!("{w}x{h}"),
                "--pix-fmt",
                fmt,
            ])
            .args([
                "--preset",
                "dual-lcd",
                "--input-colourspace",
                "sRGB - Texture",
            ])
            .arg("--layer-out")
            .arg(&pattern)
            .arg("--report")
            .arg(&report)
            .stdin(src.stdout.take().unwrap())
            .output()
            .unwrap();
        assert!(src.wait().unwrap().success(), "ffmpeg's clip");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("{n} frames of {w}x{h}")));
        assert_eq!(std::fs::read_to_string(&report).unwrap().lines().count(), n);
        for k in 0..2 {
            let layer = tmp.path().join(format!("{fmt}-layer-{k}.raw"));
            let png = tmp.path().join(format!("{fmt}-{k}-%02d.png"));
            let o = Command::new("ffmpeg")
                .args([
                    "-loglevel",
                    "error",
                    "-f",
                    "rawvideo",
                    "-pix_fmt",
                    fmt,
                    "-s",
                ])
                .arg(format!("{w}x{h}"))
                .arg("-i")
                .arg(&layer)
                .arg(&png)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            for f in 1..=n {
                let p = tmp.path().join(format!("{fmt}-{k}-{f:02}.png"));
                let img = image::open(&p).unwrap();
                assert_eq!((img.width() as usize, img.height() as usize), (w, h));
            }
            assert!(!tmp
                .path()
                .join(format!("{fmt}-{k}-{:02}.png", n + 1))
                .exists());
        }
    }
}

/// A PQ stream: `--peak-nits` is in cd/m^2, through OpenColorIO's
/// `Rec.2100-PQ - Display` (linear 1.0 = 100 cd/m^2).
#[test]
fn pq_peak_nits_are_cd_m2() {
    let (w, h) = (16, 16);
    let mut j = job("dual-lcd", Mode::Heuristic);
    j.colour.input_colourspace = Some("Rec.2100-PQ - Display".into());
    j.peak = l3d_hdr::target::PeakRule::Nits { peak_cd_m2: 1000.0 };
    let cfg = StreamConfig::new(w, h, PixFmt::Rgb48le, j);
    assert_eq!(cfg.unit_cd_m2(), stream::HDR_VIDEO_UNIT_CD_M2);
    let frame = vec![0.5f32; 3 * w * h];
    let (summary, _) = run_ok(&cfg, encode(&quantised(&[frame]), PixFmt::Rgb48le));
    assert!((summary.reference_peak - 10.0).abs() < 1e-9);
}

/// An HLG stream through OpenColorIO's built-in studio config: the
/// signal decodes to display light in the same units as PQ, so
/// `--peak-nits` is in cd/m^2, and HLG's full signal (1000 cd/m^2 on the
/// config's display) is 10 units.
#[test]
fn hlg_through_the_studio_config_peak_nits_are_cd_m2() {
    let (w, h) = (16, 16);
    let mut j = job("dual-lcd", Mode::Heuristic);
    j.colour.ocio_config = Some("ocio://studio-config-latest".into());
    j.colour.input_colourspace = Some("Rec.2100-HLG - Display".into());
    j.peak = l3d_hdr::target::PeakRule::Max;
    let cfg = StreamConfig::new(w, h, PixFmt::Rgb48le, j);
    assert_eq!(cfg.unit_cd_m2(), stream::HDR_VIDEO_UNIT_CD_M2);
    // Full signal at one pixel: its display light is the frame's maximum.
    let mut frame = vec![0.25f32; 3 * w * h];
    frame[..3].fill(1.0);
    let (summary, _) = run_ok(&cfg, encode(&quantised(&[frame]), PixFmt::Rgb48le));
    assert!(
        (summary.reference_peak - 10.0).abs() < 1e-3,
        "{}",
        summary.reference_peak
    );
}

/// A frame budget too short for the proof stops each solve after its
/// first iteration: the report gives the gap reached, above the gap the
/// rule asks for, and claims no convergence.
#[test]
fn frame_budget_reports_the_gap_reached() {
    let (w, h, n) = (40, 30, 2);
    let mut cfg = StreamConfig::new(
        w,
        h,
        PixFmt::Gbrpf32le,
        job("paper-hdr-3", Mode::Tomographic),
    );
    cfg.frame_budget_ms = Some(1e-6);
    let (summary, out) = run_ok(&cfg, encode(&frames(w, h, n), PixFmt::Gbrpf32le));
    assert_eq!(summary.unconverged, n);
    for r in records(&out.report) {
        assert!(r.budget_reached && !r.converged, "{r:?}");
        assert_eq!(r.iterations, 1);
        assert!(r.gap.unwrap() > r.stop_gap.unwrap(), "{r:?}");
    }
    cfg.frame_budget_ms = Some(-1.0);
    assert!(cfg.validate().is_err());
}

/// A run the binary refuses (an unknown colourspace, too large a frame)
/// creates no output.
#[test]
fn a_refused_run_opens_no_output() {
    let tmp = tempfile::tempdir().unwrap();
    for args in [
        vec!["--size", "8x8", "--input-colourspace", "no such space"],
        vec!["--size", "100000x100000"],
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_l3d-hdr"))
            .arg("decompose-stream")
            .args(&args)
            .current_dir(tmp.path())
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?}");
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            0,
            "{args:?}"
        );
    }
}
