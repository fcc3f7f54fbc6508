//! The `decompose-stream` job: raw video frames in, each layer's drive
//! frames out, one frame after another, so that the tool sits between two
//! `ffmpeg` processes (docs/sequences.md, "Streaming").
//!
//! Each frame is read whole, colour-managed and turned into its luminance
//! target as `decompose` does ([`crate::pipeline::prepare`]), solved
//! continuing from the previous frame's solution held in memory
//! ([`crate::solver::Continuation`], as `decompose-sequence` continues
//! from its written frames), its front layer given the colour
//! ([`crate::chroma`]), and every layer's drive values (through its
//! response LUT, as [`crate::pipeline::layer_drive_rgb`] gives them) written to that
//! layer's output in one `write_all`. Nothing else is computed per frame:
//! no views, previews or EXR files; the cone's metrics and the flicker
//! only every `metrics_every` frames.
//!
//! The exposure is fixed for the whole stream: `--peak-nits`, or the
//! exposure rule applied to the first frame and that frame's reference
//! peak held.

use crate::colour::{self, Colour};
use crate::config::DecomposeConfig;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::lut::{self, ResponseLut};
use crate::model::Geometry;
use crate::projector::NormalOperator;
use crate::report::Stability;
use crate::sequence::temporal::{self, FrameSolution};
use crate::solver::{self, Bounds, Continuation, LuminanceDecomposition, Mode};
use crate::target::{self, PeakRule};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::Instant;

/// A raw frame's pixel layout, named as `ffmpeg -pix_fmt` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixFmt {
    /// Planar 32-bit float, little-endian, planes in ffmpeg's gbrp order:
    /// G, then B, then R (`width * height * 12` bytes a frame).
    Gbrpf32le,
    /// Packed 16-bit RGB, little-endian, `R G B` per pixel, codes
    /// `0..=65535` for `0..=1` (`width * height * 6` bytes a frame).
    Rgb48le,
}

impl PixFmt {
    /// The format `ffmpeg` calls `name`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "gbrpf32le" => Ok(PixFmt::Gbrpf32le),
            "rgb48le" => Ok(PixFmt::Rgb48le),
            _ => Err(Error::param(format!(
                "pixel format must be gbrpf32le or rgb48le, got '{name}'"
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            PixFmt::Gbrpf32le => "gbrpf32le",
            PixFmt::Rgb48le => "rgb48le",
        }
    }

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixFmt::Gbrpf32le => 12,
            PixFmt::Rgb48le => 6,
        }
    }

    /// Integer codes (an encoded signal, e.g. PQ or HLG), not floats.
    pub fn is_integer(self) -> bool {
        self == PixFmt::Rgb48le
    }

    /// One frame's bytes as interleaved RGB samples (`rgb.len() / 3`
    /// pixels).
    pub fn decode(self, bytes: &[u8], rgb: &mut [f32]) {
        let np = rgb.len() / 3;
        assert_eq!(bytes.len(), np * self.bytes_per_pixel());
        match self {
            PixFmt::Gbrpf32le => {
                let f = |plane: usize, p: usize| {
                    let i = 4 * (plane * np + p);
                    f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]])
                };
                rgb.par_chunks_mut(3).enumerate().for_each(|(p, px)| {
                    px[0] = f(2, p);
                    px[1] = f(0, p);
                    px[2] = f(1, p);
                });
            }
            PixFmt::Rgb48le => {
                rgb.par_chunks_mut(3)
                    .zip(bytes.par_chunks(6))
                    .for_each(|(px, b)| {
                        for c in 0..3 {
                            px[c] = u16::from_le_bytes([b[2 * c], b[2 * c + 1]]) as f32 / 65535.0;
                        }
                    });
            }
        }
    }

    /// Interleaved RGB drive values as one frame's bytes (16-bit codes by
    /// [`lut::to_code16`], as `decompose`'s drive images hold them).
    pub fn encode(self, rgb: &[f32], bytes: &mut [u8]) {
        let np = rgb.len() / 3;
        assert_eq!(bytes.len(), np * self.bytes_per_pixel());
        match self {
            PixFmt::Gbrpf32le => {
                // ffmpeg's plane order G, B, R from interleaved R, G, B.
                bytes
                    .par_chunks_mut(4 * np)
                    .zip([1usize, 2, 0])
                    .for_each(|(plane, c)| {
                        for (o, px) in plane.chunks_exact_mut(4).zip(rgb.chunks_exact(3)) {
                            o.copy_from_slice(&px[c].to_le_bytes());
                        }
                    });
            }
            PixFmt::Rgb48le => {
                bytes
                    .par_chunks_mut(6)
                    .zip(rgb.par_chunks(3))
                    .for_each(|(o, px)| {
                        for c in 0..3 {
                            o[2 * c..2 * c + 2]
                                .copy_from_slice(&lut::to_code16(px[c]).to_le_bytes());
                        }
                    });
            }
        }
    }
}

/// Everything a `decompose-stream` run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct StreamConfig {
    /// Frame size, pixels.
    pub width: usize,
    pub height: usize,
    /// The input frames' layout.
    pub pix_fmt: PixFmt,
    /// The drive frames' layout; `None`: the input's.
    pub out_pix_fmt: Option<PixFmt>,
    /// Where the frames come from, for messages and the CLI (`None`:
    /// standard input).
    pub input: Option<PathBuf>,
    /// Each layer's output: `%d` is the layer index (front = 0).
    pub layer_out: String,
    /// LED displays: the LED levels' output, one line per frame.
    pub led_out: Option<PathBuf>,
    /// The per-frame report (JSON lines).
    pub report: Option<PathBuf>,
    /// The display, colour, exposure, mode and solver settings, as for
    /// `decompose` (its input, output folder and file options are not
    /// used).
    pub job: DecomposeConfig,
    /// `W` of the temporal term (0: none).
    pub temporal_weight: f64,
    /// Start each frame's solve from the previous frame's solution.
    pub warm_start: bool,
    /// The heuristic's low-pass factor `alpha` in (0, 1] (1: none).
    pub low_pass: f64,
    /// How a frame follows the motion from the previous one.
    #[serde(default)]
    pub motion: crate::sequence::MotionModel,
    /// A wall-time budget for each tomographic solve, milliseconds.
    pub frame_budget_ms: Option<f64>,
    /// Compute the cone's metrics and the flicker every this many frames
    /// (frame 0, K, 2K, ...); `None`: never.
    pub metrics_every: Option<usize>,
    /// The luminance of one input unit after colour conversion (cd/m^2),
    /// which turns `--peak-nits` into input units; `None`:
    /// [`HDR_VIDEO_UNIT_CD_M2`] for a PQ or HLG input colourspace (display
    /// light),
    /// else 1 (the input is taken to be in cd/m^2, as `decompose` takes
    /// it).
    #[serde(default)]
    pub input_unit_cd_m2: Option<f64>,
}

/// The luminance of 1.0 in the linear light that OpenColorIO's PQ and HLG
/// display colourspaces (`Rec.2100-PQ - Display`, `ST2084-P3-D65 -
/// Display`, and `Rec.2100-HLG - Display` of the studio config, whose
/// 1000 cd/m^2 display decodes HLG's full signal to 10) decode to: 100
/// cd/m^2.
pub const HDR_VIDEO_UNIT_CD_M2: f64 = 100.0;

impl StreamConfig {
    /// A `width x height` stream in `pix_fmt` with the defaults: drive
    /// frames in the input's format to `layer-%d.raw`, warm starts, no
    /// temporal term, the sequence job's low-pass, no budget, no metrics.
    pub fn new(width: usize, height: usize, pix_fmt: PixFmt, job: DecomposeConfig) -> Self {
        Self {
            width,
            height,
            pix_fmt,
            out_pix_fmt: None,
            input: None,
            layer_out: "layer-%d.raw".into(),
            led_out: None,
            report: None,
            job,
            temporal_weight: 0.0,
            warm_start: true,
            low_pass: crate::sequence::DEFAULT_LOW_PASS,
            motion: crate::sequence::MotionModel::default(),
            frame_budget_ms: None,
            metrics_every: None,
            input_unit_cd_m2: None,
        }
    }

    /// The drive frames' layout.
    pub fn output_format(&self) -> PixFmt {
        self.out_pix_fmt.unwrap_or(self.pix_fmt)
    }

    /// Bytes of one input frame.
    pub fn frame_bytes(&self) -> usize {
        self.width * self.height * self.pix_fmt.bytes_per_pixel()
    }

    /// The luminance of one input unit (cd/m^2): given, or by the input
    /// colourspace's name ([`StreamConfig::input_unit_cd_m2`]).
    pub fn unit_cd_m2(&self) -> f64 {
        self.input_unit_cd_m2.unwrap_or_else(|| {
            match self.job.colour.input_colourspace.as_deref() {
                Some(n) if n.contains("PQ") || n.contains("ST2084") || n.contains("HLG") => {
                    HDR_VIDEO_UNIT_CD_M2
                }
                _ => 1.0,
            }
        })
    }

    /// Layer `k`'s output path, from [`StreamConfig::layer_out`].
    pub fn layer_path(&self, k: usize) -> PathBuf {
        PathBuf::from(self.layer_out.replace("%d", &k.to_string()))
    }

    /// The input's name in messages.
    pub fn input_name(&self) -> PathBuf {
        self.input
            .clone()
            .unwrap_or_else(|| PathBuf::from("standard input"))
    }

    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::param(format!(
                "--size must be WxH with W, H >= 1, got {}x{}",
                self.width, self.height
            )));
        }
        if self
            .width
            .checked_mul(self.height)
            .and_then(|n| n.checked_mul(12))
            .is_none()
        {
            return Err(Error::param(format!(
                "a {}x{} frame is too large",
                self.width, self.height
            )));
        }
        if self.layer_out.matches("%d").count() > 1 {
            return Err(Error::param(format!(
                "--layer-out takes one %d (the layer index), got '{}'",
                self.layer_out
            )));
        }
        crate::sequence::check_continuation(self.temporal_weight, self.low_pass)?;
        if let Some(b) = self.frame_budget_ms {
            if !(b.is_finite() && b > 0.0) {
                return Err(Error::param(format!(
                    "--frame-budget must be > 0 ms, got {b}"
                )));
            }
        }
        if let Some(u) = self.input_unit_cd_m2 {
            if !(u.is_finite() && u > 0.0) {
                return Err(Error::param(format!(
                    "--input-unit-nits must be > 0 cd/m^2, got {u}"
                )));
            }
        }
        if self.metrics_every == Some(0) {
            return Err(Error::param("--metrics-every must be >= 1, got 0"));
        }
        self.job.peak.validate()?;
        self.job.solver.validate()?;
        Ok(())
    }
}

/// Where a run reads and writes: any reader and writers, so that tests
/// drive it in memory and the binary with files and pipes.
pub struct StreamIo<'a> {
    pub input: Box<dyn Read + 'a>,
    /// One per layer, front first.
    pub layers: Vec<Box<dyn Write + 'a>>,
    /// LED displays: where the LED levels go (else nothing is written).
    pub leds: Option<Box<dyn Write + 'a>>,
    /// The per-frame report, JSON lines.
    pub report: Option<Box<dyn Write + 'a>>,
}

/// Seconds one frame spent in each step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameTimes {
    /// Reading the bytes and decoding them to RGB.
    pub read_s: f64,
    /// Colour conversion, luminance and target.
    pub colour_s: f64,
    pub solve_s: f64,
    /// The front layer's colour, the drive values (LUTs) and their
    /// encoding, and the next frame's continuation.
    pub drive_s: f64,
    /// Writing every output.
    pub write_s: f64,
    /// Metrics and flicker, on the frames that compute them.
    pub metrics_s: f64,
    pub total_s: f64,
}

/// One line of the report: one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamFrameRecord {
    /// Index in the stream, from 0.
    pub frame: usize,
    pub mode: Mode,
    pub iterations: usize,
    /// A stop rule was met (always true for the heuristic).
    pub converged: bool,
    /// The certificate reached: `J - J* <= gap` (nepers^2; tomographic
    /// stacked displays).
    pub gap: Option<f64>,
    /// The gap the stop rule asks for at this `J` (nepers^2).
    pub stop_gap: Option<f64>,
    /// The solve stopped at `--frame-budget` before a stop rule was met.
    pub budget_reached: bool,
    /// `J` without the temporal term (nepers^2).
    pub objective_np2: f64,
    pub temporal_term_np2: Option<f64>,
    /// The cone's mean squared log error over every view (nepers^2), on
    /// the frames that compute metrics.
    pub cone_mse_log_np2: Option<f64>,
    /// The change from the previous frame over the static region and the
    /// flicker ([`temporal::stability`]), on the frames that compute
    /// metrics.
    pub stability: Option<Stability>,
    /// How the frame started: the motion it followed from the previous
    /// frame and which start it took ([`solver::StartReport`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<solver::StartReport>,
    pub times: FrameTimes,
}

/// What a whole run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamSummary {
    pub frames: usize,
    /// The input luminance held at the display peak.
    pub reference_peak: f64,
    /// Frames whose solve met no stop rule.
    pub unconverged: usize,
    /// Wall time from the first byte read to the last written, s.
    pub time_s: f64,
    pub frames_per_s: f64,
    /// Per frame, the mean of each step.
    pub mean: FrameTimes,
    pub mean_iterations: f64,
}

/// The colour setup, display and operator a run keeps across frames.
pub struct Setup {
    display: Display,
    colour: Colour,
    working: String,
    input_space: colour::InputSpace,
    weights: [f64; 3],
    luts: Vec<ResponseLut>,
    /// LED displays: the LEDs' drive LUT.
    led_lut: Option<ResponseLut>,
    op: NormalOperator,
    front_bounds: Bounds,
}

fn setup(cfg: &StreamConfig) -> Result<Setup> {
    let display = cfg.job.display.resolve(&cfg.job.overrides)?;
    if display.layers.len() > 1 && !cfg.layer_out.contains("%d") {
        return Err(Error::param(format!(
            "--layer-out needs %d (the layer index) for a display of {} layers, got '{}'",
            display.layers.len(),
            cfg.layer_out
        )));
    }
    let colour = Colour::open(&cfg.job.colour)?;
    let working = colour.working_space(&cfg.job.colour)?;
    let input_space = colour.input_space(&cfg.job.colour, None, cfg.pix_fmt.is_integer())?;
    let (weights, _) = colour.luminance_weights(&working)?;
    let luts = display
        .layers
        .iter()
        .map(|l| ResponseLut::for_layer(l.lut.as_deref()))
        .collect::<Result<Vec<_>>>()?;
    let led_lut = match &display.led {
        Some(led) => Some(ResponseLut::for_layer(led.spec.drive_lut.as_deref())?),
        None => None,
    };
    let op = NormalOperator::new(Geometry::new(&display, cfg.width, cfg.height));
    let front_bounds = Bounds::of_display(&display)[0];
    Ok(Setup {
        display,
        colour,
        working,
        input_space,
        weights,
        luts,
        led_lut,
        op,
        front_bounds,
    })
}

/// Everything about `cfg` that can be checked before a frame is read:
/// its ranges, the memory budget, the display, the colour spaces and the
/// LUTs. What the binary runs before it opens any output.
pub fn check(cfg: &StreamConfig) -> Result<Setup> {
    cfg.validate()?;
    check_memory(cfg)?;
    setup(cfg)
}

/// A frame's job must fit the memory budget (`job.max_memory_mib`): the
/// whole-frame job's bytes per pixel ([`crate::memory::bytes_per_pixel`]),
/// the previous frame's solution and continuation, and the frame buffers.
fn check_memory(cfg: &StreamConfig) -> Result<()> {
    let display = cfg.job.display.resolve(&cfg.job.overrides)?;
    let planes = display.num_planes();
    let per_pixel = crate::memory::bytes_per_pixel(planes)
        + 16 * planes as u64
        + (cfg.pix_fmt.bytes_per_pixel() + (display.layers.len() + 1) * 12) as u64;
    let needed = per_pixel.saturating_mul((cfg.width * cfg.height) as u64);
    let limit = cfg.job.max_memory_mib << 20;
    if needed > limit {
        return Err(Error::TooLarge {
            what: format!("a {}x{} stream", cfg.width, cfg.height),
            needed_mib: needed >> 20,
            limit_mib: cfg.job.max_memory_mib,
        });
    }
    Ok(())
}

/// Read one frame into `buf`: its length, or fewer bytes where the stream
/// ended (0: it ended at the frame boundary).
fn read_frame(r: &mut dyn Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// A write error on output `path` at frame `frame`, saying what is whole.
fn write_error(path: PathBuf, frame: usize, what: &str, e: std::io::Error) -> Error {
    let cause = if e.kind() == std::io::ErrorKind::BrokenPipe {
        "broken pipe: its reader closed it".to_string()
    } else {
        e.to_string()
    };
    let whole = if frame == 0 {
        "no frame was written whole".to_string()
    } else {
        format!("frames 0-{} are whole in every output", frame - 1)
    };
    Error::Output {
        path,
        reason: format!("frame {frame}: {what} could not be written ({cause}); {whole}"),
    }
}

/// The previous frame's solution, for the next frame's continuation and
/// the flicker.
struct Previous {
    target: Vec<f64>,
    solution: LuminanceDecomposition,
    /// Its rear layers as the drive frames show them (`f32`
    /// transmittance), which the next frame continues from, as
    /// `decompose-sequence` continues from its written layers.
    rear: Vec<Vec<f64>>,
}

/// Run `cfg` on `io`: every frame until the input ends at a frame
/// boundary. `progress` sees each frame's record after its outputs are
/// written.
pub fn run(
    cfg: &StreamConfig,
    io: StreamIo<'_>,
    progress: &mut dyn FnMut(&StreamFrameRecord),
) -> Result<StreamSummary> {
    let s = check(cfg)?;
    let StreamIo {
        mut input,
        mut layers,
        mut leds,
        mut report,
    } = io;
    let nlcd = s.display.layers.len();
    if layers.len() != nlcd {
        return Err(Error::param(format!(
            "the display has {nlcd} layers, but {} layer outputs were given",
            layers.len()
        )));
    }
    if s.display.led.is_none() {
        leds = None;
    }
    let (w, h) = (cfg.width, cfg.height);
    let np = w * h;
    let out_fmt = cfg.output_format();
    let mut params = cfg.job.solver;
    params.time_limit_s = cfg.frame_budget_ms.map(|ms| ms / 1000.0);
    // The records give the heuristic's J and no gap.
    params.heuristic_objective_only = true;
    let rule = params.gap_rule();
    let frame_len = cfg.frame_bytes();
    let mut in_buf = vec![0u8; frame_len];
    let mut rgb = vec![0f32; 3 * np];
    let mut drive = vec![0f32; 3 * np];
    let mut out_bufs: Vec<Vec<u8>> = (0..nlcd)
        .map(|_| vec![0u8; np * out_fmt.bytes_per_pixel()])
        .collect();
    let mut reference_peak: Option<f64> = None;
    let mut previous: Option<Previous> = None;
    let mut sum = FrameTimes::default();
    let mut iterations = 0usize;
    let mut unconverged = 0;
    let t_run = Instant::now();
    let mut frame = 0usize;
    loop {
        let t0 = Instant::now();
        let got =
            read_frame(&mut *input, &mut in_buf).map_err(|e| Error::io(cfg.input_name(), e))?;
        if got == 0 {
            if frame == 0 {
                return Err(Error::bad_input(
                    cfg.input_name(),
                    "the stream holds no frames (it ended before the first byte)",
                ));
            }
            break;
        }
        if got < frame_len {
            return Err(Error::bad_input(
                cfg.input_name(),
                format!(
                    "frame {frame} is cut short: {got} of its {frame_len} bytes read ({w}x{h} {}); the stream ended mid-frame, or --size or --pix-fmt does not match it",
                    cfg.pix_fmt.name()
                ),
            ));
        }
        cfg.pix_fmt.decode(&in_buf, &mut rgb);
        let mut times = FrameTimes {
            read_s: t0.elapsed().as_secs_f64(),
            ..Default::default()
        };

        // Colour and target, as `pipeline::prepare` does for an image.
        let t = Instant::now();
        crate::io::read::apply_sample_rule(&mut rgb);
        s.colour
            .convert_input(&mut rgb, &s.input_space, &s.working)?;
        crate::io::read::apply_sample_rule(&mut rgb);
        let y = colour::luminance(&rgb, s.weights);
        let peak = match (reference_peak, cfg.job.peak) {
            (Some(p), _) => p,
            (None, PeakRule::Nits { peak_cd_m2 }) => peak_cd_m2 / cfg.unit_cd_m2(),
            (None, rule) => target::build(&y, w, h, &s.display, rule)?.reference_peak,
        };
        reference_peak = Some(peak);
        let tgt = target::build(&y, w, h, &s.display, PeakRule::Nits { peak_cd_m2: peak })?;
        drop(y);
        times.colour_s = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let continuation = previous.as_ref().map(|p| Continuation {
            rear: p.rear.clone(),
            led_levels: p.solution.led.as_ref().map(|l| l.levels.clone()),
            warm_start: cfg.warm_start,
            temporal_weight: cfg.temporal_weight,
            low_pass: cfg.low_pass,
            motion: (cfg.motion != crate::sequence::MotionModel::None).then(|| {
                solver::MotionFrom {
                    previous_target: p.target.clone(),
                    model: cfg.motion,
                }
            }),
        });
        let sol = solver::decompose_luminance(
            &s.display,
            &s.op,
            &tgt.absorbance,
            cfg.job.mode,
            &params,
            continuation.as_ref(),
            &mut |_| {},
        )?;
        drop(continuation);
        times.solve_s = t.elapsed().as_secs_f64();

        // The front layer's colour, then every layer's drive values.
        let t = Instant::now();
        let planes = sol.planes();
        crate::chroma::front_transmittance_in_place(
            &mut rgb,
            &sol.rear_view_mean(&s.op),
            tgt.scale,
            &s.display,
            s.front_bounds,
        );
        // The rear layers' transmittances, as the drive frames show them,
        // are what the next frame continues from.
        let mut rear: Vec<Vec<f64>> = Vec::with_capacity(nlcd - 1);
        for (k, (lut, buf)) in s.luts.iter().zip(out_bufs.iter_mut()).enumerate() {
            crate::pipeline::layer_transmittance_rgb(k, planes[k], &rgb, 0..np, &mut drive);
            if k > 0 {
                rear.push(
                    drive
                        .par_chunks_exact(3)
                        .map(|t| -(t[0] as f64).ln())
                        .collect(),
                );
            }
            lut.to_drive(&mut drive)?;
            out_fmt.encode(&drive, buf);
        }
        let led_line = match (&s.led_lut, &sol.led) {
            (Some(lut), Some(l)) if leds.is_some() => Some(led_line(frame, &l.levels, lut)?),
            _ => None,
        };
        drop(planes);
        times.drive_s = t.elapsed().as_secs_f64();

        let t = Instant::now();
        for (k, (out, buf)) in layers.iter_mut().zip(&out_bufs).enumerate() {
            let what = format!("layer {k}");
            out.write_all(buf)
                .and_then(|_| out.flush())
                .map_err(|e| write_error(cfg.layer_path(k), frame, &what, e))?;
        }
        if let (Some(out), Some(line)) = (leds.as_mut(), &led_line) {
            out.write_all(line.as_bytes())
                .and_then(|_| out.flush())
                .map_err(|e| {
                    write_error(
                        cfg.led_out.clone().unwrap_or_else(|| "LED output".into()),
                        frame,
                        "the LED levels",
                        e,
                    )
                })?;
        }
        times.write_s = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let metrics_now = cfg.metrics_every.is_some_and(|k| frame.is_multiple_of(k));
        let (cone_mse, stability) = if metrics_now {
            let planes = sol.planes();
            let m =
                crate::simulate::cone_metrics(&s.op.geometry, &planes, &tgt.absorbance, &s.display);
            let st = previous.as_ref().map(|p| {
                let prev = FrameSolution {
                    target: &p.target,
                    planes: p.solution.planes(),
                    led_levels: p.solution.led.as_ref().map(|l| l.levels.as_slice()),
                };
                let cur = FrameSolution {
                    target: &tgt.absorbance,
                    planes: planes.clone(),
                    led_levels: sol.led.as_ref().map(|l| l.levels.as_slice()),
                };
                temporal::stability(&s.display, w, h, &prev, &cur, sol.flow.as_ref())
            });
            (Some(m.mse_log), st)
        } else {
            (None, None)
        };
        times.metrics_s = t.elapsed().as_secs_f64();
        times.total_s = t0.elapsed().as_secs_f64();

        let info = &sol.info;
        let heuristic = cfg.job.mode == Mode::Heuristic;
        let converged = info.converged || heuristic;
        let record = StreamFrameRecord {
            frame,
            mode: cfg.job.mode,
            iterations: info.iterations,
            converged,
            gap: info.gap.filter(|_| !heuristic),
            stop_gap: (!heuristic && info.gap.is_some() && rule.relative > 0.0)
                .then(|| rule.threshold(info.objective)),
            budget_reached: !converged
                && params.time_limit_s.is_some()
                && info.iterations < params.max_iterations,
            objective_np2: info.objective - info.temporal_term.unwrap_or(0.0),
            temporal_term_np2: info.temporal_term,
            cone_mse_log_np2: cone_mse,
            stability,
            start: info.start.clone(),
            times,
        };
        if let Some(out) = report.as_mut() {
            let mut line = serde_json::to_string(&record).expect("a record serialises");
            line.push('\n');
            out.write_all(line.as_bytes())
                .and_then(|_| out.flush())
                .map_err(|e| {
                    write_error(
                        cfg.report.clone().unwrap_or_else(|| "report".into()),
                        frame,
                        "the report line",
                        e,
                    )
                })?;
        }
        progress(&record);
        iterations += record.iterations;
        unconverged += usize::from(!record.converged);
        for (a, b) in [
            (&mut sum.read_s, times.read_s),
            (&mut sum.colour_s, times.colour_s),
            (&mut sum.solve_s, times.solve_s),
            (&mut sum.drive_s, times.drive_s),
            (&mut sum.write_s, times.write_s),
            (&mut sum.metrics_s, times.metrics_s),
            (&mut sum.total_s, times.total_s),
        ] {
            *a += b;
        }
        previous = Some(Previous {
            target: tgt.absorbance,
            solution: sol,
            rear,
        });
        frame += 1;
    }
    let n = frame as f64;
    let time_s = t_run.elapsed().as_secs_f64();
    Ok(StreamSummary {
        frames: frame,
        reference_peak: reference_peak.unwrap_or(0.0),
        unconverged,
        time_s,
        frames_per_s: n / time_s.max(1e-12),
        mean: FrameTimes {
            read_s: sum.read_s / n,
            colour_s: sum.colour_s / n,
            solve_s: sum.solve_s / n,
            drive_s: sum.drive_s / n,
            write_s: sum.write_s / n,
            metrics_s: sum.metrics_s / n,
            total_s: sum.total_s / n,
        },
        mean_iterations: iterations as f64 / n,
    })
}

/// One frame's LED line: the frame index, then every LED's 16-bit drive
/// code (its level through the LED drive LUT), in `leds.csv`'s order,
/// separated by spaces.
fn led_line(frame: usize, levels: &[f64], lut: &ResponseLut) -> Result<String> {
    let mut rgb: Vec<f32> = levels.iter().flat_map(|&u| [u as f32; 3]).collect();
    lut.to_drive(&mut rgb)?;
    let mut line = frame.to_string();
    for px in rgb.chunks_exact(3) {
        line.push(' ');
        line.push_str(&lut::to_code16(px[0]).to_string());
    }
    line.push('\n');
    Ok(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both layouts round-trip, and gbrp's planes are G, B, R.
    #[test]
    fn formats_round_trip() {
        let rgb: Vec<f32> = (0..12).map(|i| i as f32 / 11.0).collect();
        for f in [PixFmt::Gbrpf32le, PixFmt::Rgb48le] {
            let mut bytes = vec![0u8; 4 * f.bytes_per_pixel()];
            f.encode(&rgb, &mut bytes);
            let mut back = vec![0f32; 12];
            f.decode(&bytes, &mut back);
            for (a, b) in rgb.iter().zip(&back) {
                assert!((a - b).abs() <= 1.0 / 65535.0, "{f:?}: {a} {b}");
            }
        }
        let mut bytes = vec![0u8; 48];
        PixFmt::Gbrpf32le.encode(&rgb, &mut bytes);
        // The first plane holds G: pixel 0's G is rgb[1].
        assert_eq!(f32::from_le_bytes(bytes[0..4].try_into().unwrap()), rgb[1]);
        assert_eq!(
            f32::from_le_bytes(bytes[32..36].try_into().unwrap()),
            rgb[0]
        );
        assert!(PixFmt::parse("yuv420p").is_err());
    }
}
