//! The `decompose` job, end to end: read -> colour -> luminance target ->
//! solve -> chroma onto the front layer -> response LUT -> write layers and
//! views -> report.
//!
//! Everything that can be checked is checked before the output folder is
//! touched, so a bad input or parameter writes nothing.

use crate::colour::{self, Colour, ColourSummary};
use crate::decomposition::{solve_stages, Solved, StageEvent, Stages};
use crate::display::{Display, DisplayFile};
use crate::error::{Error, Result};
use crate::io::{self, write, ReadOptions};
use crate::lut::{self, ResponseLut};
use crate::print::{self, PrintOptions};
use crate::projector::Sample;
use crate::report::{
    BacklightReport, InputSummary, Report, TargetSummary, ToolInfo, REPORT_VERSION,
};
use crate::simulate;
use crate::solver::{self, Bounds, IterationState};
use crate::target;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::config::DecomposeConfig;
use crate::decomposition::Stage;
use crate::memory::{
    bytes_per_pixel, check_led_budget, check_tile_request, tile_plan, tiled_job_bytes_per_pixel,
};

/// Progress reported to the caller (the library never prints).
#[derive(Debug, Clone)]
pub enum Progress {
    /// A stage begins.
    Stage(Stage),
    /// One solver iteration.
    Solver(IterationState),
    /// Output files written so far.
    Writing { done: usize, total: usize },
    /// Tiles solved so far (tiled solves only).
    Tiles { done: usize, total: usize },
}

/// What a run produced, for the binary's summary.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub report: Report,
    pub output_dir: PathBuf,
}

/// What every job that decomposes an image needs before its solve: the
/// display, the colour setup, the working-space image and the targets.
pub struct Prepared {
    pub display: Display,
    pub colour: Colour,
    pub working: String,
    pub input_space: colour::InputSpace,
    pub weights: [f64; 3],
    pub weights_source: String,
    pub luts: Vec<ResponseLut>,
    /// The image in the working space, at the solved size.
    pub img: io::InputImage,
    /// The input's size before downsampling.
    pub input_size: (usize, usize),
    pub tgt: target::Target,
    pub channel_clipped_low: [f64; 3],
    pub channel_clipped_high: [f64; 3],
}

/// Validate `cfg`, read the image, manage its colour and build the targets
/// (stages "colour setup", "read", "colour", "target"). Writes nothing.
/// `can_tile`: the caller solves stacked displays in tiles when the solver
/// would not fit ([`tile_plan`]), so only the rest of the job must fit the
/// budget; otherwise all of it must.
pub fn prepare(
    cfg: &DecomposeConfig,
    can_tile: bool,
    progress: &mut dyn FnMut(Progress),
    timings: &mut BTreeMap<String, f64>,
) -> Result<Prepared> {
    let stage = |name: &'static str, t: Instant, timings: &mut BTreeMap<String, f64>| {
        timings.insert(name.to_string(), t.elapsed().as_secs_f64());
    };
    cfg.validate()?;
    let display = cfg.display.resolve(&cfg.overrides)?;
    check_tile_request(cfg, &display)?;
    if display.led.is_some() && cfg.dump_problem.is_some() {
        return Err(Error::param(
            "--dump-problem writes the stacked problem for the reference solvers, which model no LED backlight; use a display with a uniform backlight",
        ));
    }

    // Colour config and LUTs first: a bad name fails before any decoding.
    progress(Progress::Stage(Stage::ColourSetup));
    let colour = Colour::open(&cfg.colour)?;
    let working = colour.working_space(&cfg.colour)?;
    if cfg.colour.input_colourspace.is_some() {
        colour.input_space(&cfg.colour, None, false)?;
    }
    let luts: Vec<ResponseLut> = display
        .layers
        .iter()
        .map(|l| ResponseLut::for_layer(l.lut.as_deref()))
        .collect::<Result<_>>()?;

    progress(Progress::Stage(Stage::Read));
    let t = Instant::now();
    let read_opts = ReadOptions {
        part: cfg.part.clone(),
        sample_rule: cfg.sample_rule,
        max_bytes: Some(cfg.max_memory_mib << 20),
        // Stacked solves can be tiled, so then only the rest of the job
        // must fit; LED solves cannot.
        bytes_per_pixel: if can_tile && display.led.is_none() {
            tiled_job_bytes_per_pixel(display.num_planes())
        } else {
            bytes_per_pixel(display.num_planes())
        },
    };
    let original = io::read_image(&cfg.input, &read_opts)?;
    if original.info.invalid_samples.total() > 0 {
        let c = original.info.invalid_samples;
        log::warn!(
            "{}: {} NaN, {} infinite and {} negative samples set to 0",
            cfg.input.display(),
            c.nan,
            c.infinite,
            c.negative
        );
    }
    if let Some(note) = &original.info.not_hdr {
        log::warn!("{}: {note}", cfg.input.display());
    }
    let (in_w, in_h) = (original.width, original.height);
    cfg.check_solved_size(in_w, in_h)?;
    let mut img = original.into_downsampled(cfg.downsample);
    check_led_budget(cfg, &display, img.width, img.height)?;
    stage("read", t, timings);

    progress(Progress::Stage(Stage::Colour));
    let t = Instant::now();
    let input_space = colour.input_space(
        &cfg.colour,
        img.info.declared_chromaticities.as_ref(),
        img.info.encoded,
    )?;
    colour.convert_input(&mut img.rgb, &input_space, &working)?;
    // OCIO may produce small negatives for out-of-gamut colours; those
    // count as 0 like any other negative (docs/model.md, "Target").
    let gamut_neg = io::read::apply_sample_rule(&mut img.rgb);
    if gamut_neg.total() > 0 {
        log::info!(
            "{} samples outside the working gamut set to 0",
            gamut_neg.total()
        );
    }
    let (weights, weights_source) = colour.luminance_weights(&working)?;
    let y = colour::luminance(&img.rgb, weights);
    stage("colour", t, timings);

    progress(Progress::Stage(Stage::Target));
    let t = Instant::now();
    let (w, h) = (img.width, img.height);
    let tgt = target::build(&y, w, h, &display, cfg.peak)?;
    // Each channel's target is computed where it is used (chroma), from
    // the image: here only its clipping is counted, so that no extra
    // image-sized planes are held.
    let mut ch_lo = [0.0; 3];
    let mut ch_hi = [0.0; 3];
    let counts = target::clipped_counts(&img.rgb, tgt.scale, &display);
    for c in 0..3 {
        let (lo, hi) = counts[c];
        ch_lo[c] = lo as f64 / (w * h) as f64;
        ch_hi[c] = hi as f64 / (w * h) as f64;
    }
    drop(y);
    stage("target", t, timings);
    Ok(Prepared {
        display,
        colour,
        working,
        input_space,
        weights,
        weights_source,
        luts,
        img,
        input_size: (in_w, in_h),
        tgt,
        channel_clipped_low: ch_lo,
        channel_clipped_high: ch_hi,
    })
}

impl Prepared {
    /// Channel `c`'s target absorbance (`A*` of R, G or B with the
    /// luminance target's scale), computed from the image.
    pub fn channel_target(&self, c: usize) -> Vec<f64> {
        let vals: Vec<f64> = self
            .img
            .rgb
            .iter()
            .skip(c)
            .step_by(3)
            .map(|&v| v as f64)
            .collect();
        target::absorbance_of(&vals, self.tgt.scale, &self.display).0
    }
}

/// A drive image's entry in the print layout: file name, width and height
/// in mm.
type LayoutEntry = (String, f64, f64);

/// One output of `decompose`: the files it writes, and the work.
struct OutputJob<'a> {
    names: Vec<String>,
    #[allow(clippy::type_complexity)]
    work: Box<dyn FnOnce() -> Result<Option<LayoutEntry>> + Send + 'a>,
}

impl<'a> OutputJob<'a> {
    fn new(
        names: Vec<String>,
        work: impl FnOnce() -> Result<Option<LayoutEntry>> + Send + 'a,
    ) -> Self {
        Self {
            names,
            work: Box::new(work),
        }
    }
}

/// Run `jobs` on the thread pool, calling `finished(files)` on this thread
/// as each job ends. Returns each job's result, in job order. Every job
/// runs even when another fails, so that no file is left half-written
/// (each is written whole under a temporary name, then renamed).
fn run_output_jobs(
    jobs: Vec<OutputJob<'_>>,
    one_at_a_time: bool,
    finished: &mut dyn FnMut(usize),
) -> Vec<Result<Option<LayoutEntry>>> {
    use rayon::prelude::*;
    let (tx, rx) = std::sync::mpsc::channel::<usize>();
    let run = |tx: &mut std::sync::mpsc::Sender<usize>, job: OutputJob<'_>| {
        let files = job.names.len();
        let t = Instant::now();
        let r = (job.work)();
        log::debug!(
            "wrote {} in {:.3} s",
            job.names.join(", "),
            t.elapsed().as_secs_f64()
        );
        // The receiver outlives every sender.
        let _ = tx.send(files);
        r
    };
    std::thread::scope(|s| {
        let worker = s.spawn(move || {
            if one_at_a_time {
                // Each job is still parallel inside.
                let mut tx = tx;
                jobs.into_iter()
                    .map(|job| run(&mut tx, job))
                    .collect::<Vec<_>>()
            } else {
                jobs.into_par_iter().map_with(tx, run).collect::<Vec<_>>()
            }
        });
        for files in rx {
            finished(files);
        }
        worker.join().expect("an output job panicked")
    })
}

/// What every output job of `decompose` reads.
struct OutputContext<'a> {
    dir: &'a Path,
    w: usize,
    h: usize,
    display: &'a Display,
    print: &'a PrintOptions,
    chroma_tag: Option<exr::meta::attribute::Chromaticities>,
    view_precision: write::ExrPrecision,
    /// The compression asked for, if any (else by precision).
    compression: Option<write::ExrCompression>,
    /// Input units per cd/m^2 (the target's scale).
    scale: f64,
    /// The front layer's colour transmittance, interleaved RGB.
    front_t: &'a [f32],
    /// Written views: name and angles (degrees).
    views: &'a [(String, f64, f64)],
    /// The previews' tone map, on cd/m^2; `None`: no previews.
    previews: Option<crate::preview::ToneMap>,
}

impl<'a> OutputContext<'a> {
    /// The jobs that write every layer (EXR, then the drive images through
    /// its LUT) and every view, in report order. `planes` are the model's
    /// planes (the `layers` layers, then any backlight plane).
    fn jobs<T: Sample>(
        &self,
        planes: &[&'a [T]],
        layers: usize,
        luts: Vec<ResponseLut>,
    ) -> Vec<OutputJob<'a>> {
        let Self {
            dir,
            w,
            h,
            display,
            print,
            chroma_tag,
            view_precision,
            compression,
            scale,
            front_t,
            views,
            previews,
        } = *self;
        let layer_compression =
            write::ExrCompression::chosen(compression, write::ExrPrecision::Float);
        let np = w * h;
        let mut jobs: Vec<OutputJob> = Vec::new();
        for (k, (&a, lut)) in planes[..layers].iter().zip(luts).enumerate() {
            let name = format!("layer-{k}.exr");
            jobs.push(OutputJob::new(vec![name.clone()], move || {
                // Pulled per pixel by the writer: no image-sized copy.
                let y_t = |p: usize| written_transmittance(a[p].into());
                if k == 0 {
                    write::write_exr_pixels(
                        &dir.join(&name),
                        w,
                        h,
                        ["R", "G", "B", "Y"],
                        |p| {
                            [
                                front_t[3 * p],
                                front_t[3 * p + 1],
                                front_t[3 * p + 2],
                                y_t(p),
                            ]
                        },
                        layer_compression,
                        chroma_tag,
                    )?;
                } else {
                    write::write_exr_pixels(
                        &dir.join(&name),
                        w,
                        h,
                        ["Y"],
                        |p| [y_t(p)],
                        layer_compression,
                        chroma_tag,
                    )?;
                }
                Ok(None)
            }));
            // Drive values through the layer's response LUT, printed at
            // size; converted a block of rows at a time (the LUT works on
            // interleaved RGB).
            let names = vec![format!("layer-{k}.tif"), format!("layer-{k}.png")];
            jobs.push(OutputJob::new(names.clone(), move || {
                let nch = if k == 0 { 3 } else { 1 };
                let mut codes = vec![0u16; nch * np];
                const BLOCK: usize = 1 << 14;
                // (The LUT's processor is not shared between threads.)
                codes.chunks_mut(nch * BLOCK).enumerate().try_for_each(
                    |(bi, out)| -> Result<()> {
                        let p0 = bi * BLOCK;
                        let n = out.len() / nch;
                        let mut inter = vec![0f32; 3 * n];
                        layer_drive_rgb(k, a, front_t, &lut, p0..p0 + n, &mut inter)?;
                        for (o, px) in out.chunks_exact_mut(nch).zip(inter.chunks_exact(3)) {
                            for (c, v) in o.iter_mut().zip(px) {
                                *c = lut::to_code16(*v);
                            }
                        }
                        Ok(())
                    },
                )?;
                let img = print::prepare(&codes, w, h, nch, display.pitch_mm, k, print);
                drop(codes);
                type Writer = fn(&Path, usize, usize, usize, &[u16], f64) -> Result<()>;
                for (name, f) in names
                    .iter()
                    .zip([write::write_tiff16 as Writer, write::write_png16 as Writer])
                {
                    f(
                        &dir.join(name),
                        img.width,
                        img.height,
                        nch,
                        &img.codes,
                        img.pitch_mm,
                    )?;
                }
                Ok(Some((
                    names[1].clone(),
                    img.width as f64 * img.pitch_mm,
                    img.height as f64 * img.pitch_mm,
                )))
            }));
        }
        let rear: Vec<&'a [T]> = planes[1..].to_vec();
        for (name, tx, ty) in views {
            let file = format!("{name}.exr");
            let png = format!("{name}.png");
            let (tx, ty) = (*tx, *ty);
            let rear = rear.clone();
            let mut names = vec![file.clone()];
            if previews.is_some() {
                names.push(png.clone());
            }
            jobs.push(OutputJob::new(names, move || {
                let [r, g, b] =
                    simulate::render_view_rgb(display, w, h, front_t, &rear, (tx, ty), scale);
                if let Some(tm) = previews {
                    // The view is in input units: `scale` cd/m^2 each.
                    write_view_preview(&dir.join(&png), w, h, [&r, &g, &b], tm.in_units_of(scale))?;
                }
                // Half floats unless asked for floats or a value would not fit.
                let precision = match view_precision {
                    write::ExrPrecision::Half => {
                        write::ExrPrecision::half_if_it_fits(&[&r, &g, &b])
                    }
                    p => p,
                };
                write::write_exr(
                    &dir.join(&file),
                    w,
                    h,
                    vec![("R", r), ("G", g), ("B", b)],
                    precision,
                    write::ExrCompression::chosen(compression, precision),
                    chroma_tag,
                )?;
                Ok(None)
            }));
        }
        if previews.is_some() {
            for (k, &a) in planes[..layers].iter().enumerate() {
                let name = format!("layer-{k}-preview.png");
                jobs.push(OutputJob::new(vec![name.clone()], move || {
                    write_layer_preview(&dir.join(&name), w, h, k, a, front_t)
                }));
            }
        }
        jobs
    }
}

/// Layer `k`'s drive values at pixels `pixels`, interleaved RGB: its
/// transmittance (the front layer's colour `front_t`, interleaved RGB; a
/// rear layer's `exp(-a)` as grey) through its response LUT. What the
/// panels are driven with: `decompose`'s drive images and the stream
/// job's drive frames are these values.
pub fn layer_drive_rgb<T: Sample>(
    k: usize,
    a: &[T],
    front_t: &[f32],
    lut: &ResponseLut,
    pixels: std::ops::Range<usize>,
    out: &mut [f32],
) -> Result<()> {
    layer_transmittance_rgb(k, a, front_t, pixels, out);
    // (The LUT's processor is not shared between threads.)
    lut.to_drive(out)
}

/// Layer `k`'s transmittance at pixels `pixels` into `out`, interleaved
/// RGB, as [`layer_drive_rgb`] sends it through the LUT: the front
/// layer's colour `front_t`, a rear layer's `exp(-a)` (as `f32`, the value
/// its EXR holds) in all three channels.
/// A layer's transmittance as `layer-K.exr`'s `Y` channel holds it, from
/// its absorbance.
#[inline]
pub fn written_transmittance(a: f64) -> f32 {
    (-a).exp() as f32
}

/// The absorbance a sequence's next frame continues from: that of the
/// transmittance `layer-K.exr` holds ([`written_transmittance`]), whether
/// read back from the file or kept from the write.
#[inline]
pub fn absorbance_as_written(t: f32) -> f64 {
    -(t as f64).ln()
}

pub fn layer_transmittance_rgb<T: Sample>(
    k: usize,
    a: &[T],
    front_t: &[f32],
    pixels: std::ops::Range<usize>,
    out: &mut [f32],
) {
    use rayon::prelude::*;
    assert_eq!(out.len(), 3 * pixels.len());
    if k == 0 {
        out.copy_from_slice(&front_t[3 * pixels.start..3 * pixels.end]);
    } else {
        out.par_chunks_mut(3)
            .zip(a[pixels].par_iter())
            .for_each(|(o, &v)| o.fill((-v.into()).exp() as f32));
    }
}

/// `view-*.png`: the view's RGB planes through the run's tone map.
fn write_view_preview(
    path: &Path,
    w: usize,
    h: usize,
    rgb: [&[f32]; 3],
    tm: crate::preview::ToneMap,
) -> Result<()> {
    use rayon::prelude::*;
    let mut codes = vec![0u8; 3 * w * h];
    codes.par_chunks_mut(3).enumerate().for_each(|(p, o)| {
        o.copy_from_slice(&tm.map(&[rgb[0][p] as f64, rgb[1][p] as f64, rgb[2][p] as f64]));
    });
    write::write_png8(path, w, h, crate::preview::Pixels::Rgb(&codes))
}

/// `layer-K-preview.png`: layer `k`'s transmittance, sRGB-encoded (the
/// front layer's colour from `front_t`, the others' `exp(-a)`).
fn write_layer_preview<T: Sample>(
    path: &Path,
    w: usize,
    h: usize,
    k: usize,
    a: &[T],
    front_t: &[f32],
) -> Result<Option<LayoutEntry>> {
    use crate::preview::{transmittance_code, Pixels};
    use rayon::prelude::*;
    if k == 0 {
        let codes: Vec<u8> = front_t
            .par_iter()
            .map(|&t| transmittance_code(t as f64))
            .collect();
        write::write_png8(path, w, h, Pixels::Rgb(&codes))?;
    } else {
        let codes: Vec<u8> = a
            .par_iter()
            .map(|&v| transmittance_code((-v.into()).exp()))
            .collect();
        write::write_png8(path, w, h, Pixels::Grey(&codes))?;
    }
    Ok(None)
}

/// Run `decompose`.
pub fn decompose(cfg: &DecomposeConfig, progress: &mut dyn FnMut(Progress)) -> Result<Outcome> {
    decompose_frame(cfg, None, FrameOutputs::All, &mut |_| Ok(None), progress)
}

/// What a frame writes beside its layers and its report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameOutputs {
    /// Everything `decompose` writes: the cone simulated (the report's
    /// `metrics`), the views and the previews.
    All,
    /// Only what a display loads: the layers, their drive images, the
    /// print layout and any LED outputs. No cone simulation, views or
    /// previews: a sequence's frames between those of `--views-every`.
    Layers,
}

/// A frame's solution as the sequence job sees it, between the solve and
/// the writes ([`decompose_frame`]).
pub struct SolvedFrame<'a> {
    pub display: &'a Display,
    /// The luminance target's absorbance, one value per pixel.
    pub target: &'a [f64],
    pub width: usize,
    pub height: usize,
    /// Every plane's absorbance: the layers, front first, then any
    /// backlight plane.
    pub planes: Vec<&'a [f64]>,
    /// The LED levels, for LED displays.
    pub led_levels: Option<&'a [f64]>,
    pub info: &'a solver::SolveInfo,
    /// The motion followed from the previous frame, where one was.
    pub flow: Option<&'a crate::motion::Flow>,
}

/// What the sequence job adds to a frame's report.
pub type FrameHook<'a> = dyn FnMut(&SolvedFrame) -> Result<Option<crate::report::FrameRecord>> + 'a;

/// [`decompose`] as one frame of a sequence: the solve continues from the
/// previous frame's solution (`continuation`), and `hook` sees the
/// solution before anything is written; what it returns goes into the
/// report (`sequence`), which is written last.
pub fn decompose_frame(
    cfg: &DecomposeConfig,
    continuation: Option<&solver::Continuation>,
    outputs: FrameOutputs,
    hook: &mut FrameHook,
    progress: &mut dyn FnMut(Progress),
) -> Result<Outcome> {
    let t_all = Instant::now();
    let mut timings = BTreeMap::new();
    // The output folder stays held until the report is written.
    let simulate = outputs == FrameOutputs::All;
    let (mut frame, _held) = solve_frame(cfg, continuation, simulate, progress, &mut timings)?;
    let record = match &frame.solved {
        Solved::Whole(s) => hook(&SolvedFrame {
            display: &frame.prep.display,
            target: &frame.prep.tgt.absorbance,
            width: frame.w,
            height: frame.h,
            planes: s.planes(),
            led_levels: s.led.as_ref().map(|l| l.levels.as_slice()),
            info: &frame.info,
            flow: s.flow.as_ref(),
        })?,
        Solved::Tiled(_) => None,
    };
    let views = if simulate {
        views_to_write(cfg, &frame.prep.display)
    } else {
        Vec::new()
    };
    timings.insert(
        "simulate".to_string(),
        frame.t_simulate.elapsed().as_secs_f64(),
    );

    let t = Instant::now();
    progress(Progress::Stage(Stage::Write));
    let written = write_frame_outputs(cfg, &mut frame, &views, simulate, progress)?;
    timings.insert("write".to_string(), t.elapsed().as_secs_f64());

    let total = written.total;
    let mut report = frame_report(cfg, frame, written, record, timings);
    report.total_time_s = t_all.elapsed().as_secs_f64();
    // The report goes last: its presence marks a finished run.
    let dir = &cfg.output_dir;
    write::write_json(&dir.join("report.json"), &report)?;
    progress(Progress::Writing { done: total, total });
    Ok(Outcome {
        report,
        output_dir: dir.clone(),
    })
}

/// A frame between its solve and its writes: the prepared inputs and the
/// solution.
struct FrameSolve {
    /// The prepared job; its image's samples are `front_t` now.
    prep: Prepared,
    w: usize,
    h: usize,
    /// The working space's chromaticities, which tag every EXR written.
    working_chroma: Option<colour::Chromaticities>,
    /// The front layer's colour transmittance, interleaved RGB.
    front_t: Vec<f32>,
    /// A tiled job is bound by memory: its outputs are written one at a
    /// time, and the target is dropped before them.
    memory_bound: bool,
    solved: Solved,
    info: solver::SolveInfo,
    method: &'static str,
    metrics: Option<simulate::ConeMetrics>,
    /// When the simulate stage began.
    t_simulate: Instant,
}

/// Prepare ([`prepare`]), plan the tiles, take the output folder (after
/// every check) and run the solve, chroma and simulate stages that the
/// in-memory entry point runs too, timed as they report themselves.
/// Returns the solve and the output folder's lock.
fn solve_frame(
    cfg: &DecomposeConfig,
    continuation: Option<&solver::Continuation>,
    simulate: bool,
    progress: &mut dyn FnMut(Progress),
    timings: &mut BTreeMap<String, f64>,
) -> Result<(FrameSolve, write::OutputLock)> {
    let mut prep = prepare(cfg, true, progress, timings)?;
    let (w, h) = (prep.img.width, prep.img.height);
    let working_chroma = prep.colour.chromaticities_of(&prep.working)?;
    if working_chroma.is_none() {
        log::warn!(
            "the working space '{}' has no known chromaticities: EXR outputs are not tagged",
            prep.working
        );
    }
    let mut front_t = std::mem::take(&mut prep.img.rgb);
    let plan = tile_plan(cfg, &prep.display, w, h)?;
    let memory_bound = plan.is_some();

    // Everything is validated: now the output folder may be touched.
    let held = write::prepare_output_dir(&cfg.output_dir, cfg.force)?;

    let mut current: Option<(Stage, Instant)> = None;
    let stages = solve_stages(
        &prep.display,
        &prep.tgt,
        &mut front_t,
        cfg.mode,
        &cfg.solver,
        plan,
        continuation,
        simulate,
        &mut |e| match e {
            StageEvent::Stage(stage) => {
                if let Some((prev, t)) = current.replace((stage, Instant::now())) {
                    timings.insert(prev.name().to_string(), t.elapsed().as_secs_f64());
                }
                progress(Progress::Stage(stage));
            }
            StageEvent::Solver(s) => progress(Progress::Solver(*s)),
            StageEvent::Tiles { done, total } => progress(Progress::Tiles { done, total }),
        },
    )?;
    let t_simulate = current.map_or_else(Instant::now, |(_, t)| t);
    let Stages {
        solved,
        info,
        method,
        metrics,
    } = stages;
    let frame = FrameSolve {
        prep,
        w,
        h,
        working_chroma,
        front_t,
        memory_bound,
        solved,
        info,
        method,
        metrics,
        t_simulate,
    };
    Ok((frame, held))
}

/// The views `decompose` writes: the centre and corners, and with
/// `all_views` every other view of the cone after them.
fn views_to_write(cfg: &DecomposeConfig, display: &Display) -> Vec<(String, f64, f64)> {
    let mut views = simulate::written_views(display);
    if cfg.all_views {
        let a = crate::model::view_angles_deg(display.views_per_axis, display.fov_deg);
        for iy in 0..a.len() {
            for ix in 0..a.len() {
                let name = format!("view-{ix}-{iy}");
                if !views.iter().any(|(n, _, _)| *n == name) {
                    views.push((name, a[ix], a[iy]));
                }
            }
        }
    }
    views
}

/// What [`write_frame_outputs`] wrote, for the report.
struct FrameWrites {
    /// Every file written, in report order (`report.json` not yet).
    outputs: Vec<String>,
    /// Files written and to write, the report included (for progress).
    total: usize,
    backlight: Option<BacklightReport>,
    /// The previews' tone map and the target's log-average it is set by.
    previews: Option<(crate::preview::ToneMap, f64)>,
}

/// Write every output of a frame but its report: the layers, their drive
/// images and previews, the views, any LED outputs and problem dump (as
/// parallel jobs), then the print layout. Drops the target's absorbance
/// first (only its scalars are needed from here on).
fn write_frame_outputs(
    cfg: &DecomposeConfig,
    frame: &mut FrameSolve,
    views: &[(String, f64, f64)],
    previews: bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<FrameWrites> {
    let (w, h) = (frame.w, frame.h);
    let dir = &cfg.output_dir;
    let weights = frame.prep.weights;
    let dump = cfg.dump_problem.as_ref().map(|p| {
        (
            p.clone(),
            ProblemDump::new(
                &frame.prep.display,
                w,
                h,
                frame.prep.tgt.absorbance.clone(),
                frame.info.objective,
            ),
        )
    });
    let previews = (previews && !cfg.no_previews).then(|| {
        let la = crate::preview::log_average_of_target(
            &frame.prep.tgt.absorbance,
            frame.prep.display.backlight_cd_m2,
        );
        (crate::preview::ToneMap::from_log_average(la, weights), la)
    });
    frame.prep.tgt.absorbance = Vec::new();
    let luts = std::mem::take(&mut frame.prep.luts);
    let frame = &*frame;
    let display = &frame.prep.display;
    let out = OutputContext {
        dir,
        w,
        h,
        display,
        print: &cfg.print,
        chroma_tag: frame.working_chroma.as_ref().map(write::exr_chromaticities),
        view_precision: if cfg.float_views {
            write::ExrPrecision::Float
        } else {
            write::ExrPrecision::Half
        },
        compression: cfg.exr_compression,
        scale: frame.prep.tgt.scale,
        front_t: &frame.front_t,
        views,
        previews: previews.map(|(tm, _)| tm),
    };
    let mut jobs = match &frame.solved {
        Solved::Tiled(s) => {
            let planes: Vec<&[f32]> = s.layers.iter().map(|l| l.as_slice()).collect();
            out.jobs(&planes, display.layers.len(), luts)
        }
        Solved::Whole(s) => out.jobs(&s.planes(), display.layers.len(), luts),
    };
    let layer_jobs = 2 * display.layers.len();
    if let Solved::Whole(solver::LuminanceDecomposition { led: Some(sol), .. }) = &frame.solved {
        if let Some(led) = &display.led {
            let out = &out;
            jobs.push(OutputJob::new(
                vec!["backlight.exr".into(), "leds.csv".into()],
                move || {
                    out.write_led_outputs(led, sol)?;
                    Ok(None)
                },
            ));
        }
    }
    if let Some((p, problem)) = &dump {
        jobs.push(OutputJob::new(vec![p.display().to_string()], move || {
            write::write_json(p, problem)?;
            Ok(None)
        }));
    }
    // The print layout after the drive images (it needs their sizes), then
    // the report.
    let total = jobs.iter().map(|j| j.names.len()).sum::<usize>() + 2;
    let mut names: Vec<Vec<String>> = jobs.iter().map(|j| j.names.clone()).collect();
    let mut done = 0;
    let results = run_output_jobs(jobs, frame.memory_bound, &mut |n| {
        done += n;
        progress(Progress::Writing { done, total });
    });
    let mut layout = Vec::new();
    for r in results {
        if let Some(entry) = r? {
            layout.push(entry);
        }
    }
    let svg = print::layout_svg(&layout, &display.name, cfg.print.mirror);
    write::atomic_write(&dir.join("print-layout.svg"), |f| {
        use std::io::Write;
        f.write_all(svg.as_bytes())
            .map_err(|e| Error::io(dir.join("print-layout.svg"), e))
    })?;
    progress(Progress::Writing {
        done: total - 1,
        total,
    });
    names.insert(layer_jobs, vec!["print-layout.svg".into()]);
    let led_solution = match &frame.solved {
        Solved::Whole(s) => s.led.as_ref(),
        Solved::Tiled(_) => None,
    };
    Ok(FrameWrites {
        outputs: names.into_iter().flatten().collect(),
        total,
        backlight: backlight_report(display, led_solution),
        previews,
    })
}

/// The report's LED section, for LED displays solved whole.
fn backlight_report(
    display: &Display,
    solution: Option<&solver::led::LedSolution>,
) -> Option<BacklightReport> {
    let (sol, led) = (solution?, display.led.as_ref()?);
    let n = sol.levels.len();
    let fold = |f: fn(f64, f64) -> f64, init: f64, v: &[f64]| v.iter().copied().fold(init, f);
    Some(BacklightReport {
        leds: n,
        full_white_cd_m2: display.backlight_cd_m2,
        power_w: sol.power_w,
        full_power_w: n as f64 * led.spec.led_power_w,
        power_cap_w: led.spec.power_cap_w,
        level_min: fold(f64::min, f64::INFINITY, &sol.levels),
        level_mean: sol.levels.iter().sum::<f64>() / n as f64,
        level_max: fold(f64::max, 0.0, &sol.levels),
        field_min_cd_m2: fold(f64::min, f64::INFINITY, &sol.field_cd_m2),
        field_max_cd_m2: fold(f64::max, 0.0, &sol.field_cd_m2),
    })
}

/// The frame's `report.json` (its `total_time_s` left 0 for the caller),
/// from the solve, what was written and the sequence's `record`.
fn frame_report(
    cfg: &DecomposeConfig,
    frame: FrameSolve,
    written: FrameWrites,
    record: Option<crate::report::FrameRecord>,
    timings: BTreeMap<String, f64>,
) -> Report {
    let FrameSolve {
        prep,
        w,
        h,
        working_chroma,
        info,
        method,
        metrics,
        ..
    } = frame;
    let Prepared {
        display,
        colour,
        working,
        input_space,
        weights,
        weights_source,
        img,
        input_size: (in_w, in_h),
        tgt,
        channel_clipped_low: ch_lo,
        channel_clipped_high: ch_hi,
        ..
    } = prep;
    let mut outputs = written.outputs;
    outputs.push("report.json".into());
    Report {
        report_version: REPORT_VERSION,
        tool: ToolInfo {
            name: "l3d-hdr".into(),
            version: crate::VERSION.into(),
            opencolorio_version: colour::ocio_version(),
        },
        config: cfg.clone(),
        display: display.to_file(),
        input: InputSummary {
            path: cfg.input.clone(),
            width: in_w,
            height: in_h,
            downsample: cfg.downsample,
            solved_width: w,
            solved_height: h,
            info: img.info,
        },
        colour: ColourSummary::of(
            &colour,
            &input_space,
            working,
            working_chroma,
            (weights, weights_source),
        ),
        target: TargetSummary {
            peak_rule: cfg.peak,
            reference_peak: tgt.reference_peak,
            scale: tgt.scale,
            display_peak_cd_m2: display.peak_cd_m2(),
            display_black_cd_m2: display.black_cd_m2(),
            dynamic_range: display.dynamic_range(),
            clipped_low_fraction: tgt.clipped_low_fraction,
            clipped_high_fraction: tgt.clipped_high_fraction,
            clipping_error_np2: tgt.clipping_error,
            zero_fraction: tgt.zero_fraction,
            channel_clipped_low_fraction: ch_lo,
            channel_clipped_high_fraction: ch_hi,
        },
        solver_method: method.into(),
        backlight: written.backlight,
        objective: info.objective - info.temporal_term.unwrap_or(0.0),
        optimality: info.optimality,
        solver: info,
        metrics,
        previews: written
            .previews
            .map(|(tm, la)| crate::preview::PreviewReport {
                views: tm.describe(la),
                layers: crate::preview::LAYER_PREVIEW_ENCODING.into(),
            }),
        timings_s: timings,
        total_time_s: 0.0,
        outputs,
        sequence: record,
    }
}

impl OutputContext<'_> {
    /// Write `backlight.exr` (the backlight's luminance at every pixel
    /// centre, cd/m^2, channel Y) and `leds.csv` (one row per LED:
    /// position, level, drive value through the drive LUT, 16-bit code,
    /// power). Returns the two names.
    fn write_led_outputs(
        &self,
        led: &crate::backlight::Led,
        sol: &solver::led::LedSolution,
    ) -> Result<(String, String)> {
        let (dir, w, h, display, chroma_tag) =
            (self.dir, self.w, self.h, self.display, self.chroma_tag);
        let compression =
            write::ExrCompression::chosen(self.compression, write::ExrPrecision::Float);
        // The grid alone: the solve already built and checked the field.
        let sites = led.positions_mm(w, h, display.pitch_mm);
        let name = "backlight.exr".to_string();
        let y: Vec<f32> = sol.field_cd_m2.iter().map(|&v| v as f32).collect();
        write::write_exr(
            &dir.join(&name),
            w,
            h,
            vec![("Y", y)],
            write::ExrPrecision::Float,
            compression,
            chroma_tag,
        )?;
        let drive_lut = ResponseLut::for_layer(led.spec.drive_lut.as_deref())?;
        let mut rgb: Vec<f32> = sol.levels.iter().flat_map(|&u| [u as f32; 3]).collect();
        drive_lut.to_drive(&mut rgb)?;
        let csv_name = "leds.csv".to_string();
        let path = dir.join(&csv_name);
        write::atomic_write(&path, |f| {
            use std::io::Write;
            let mut text = String::from("led,row,x_mm,y_mm,level,drive,code16,power_w\n");
            for (i, (s, &u)) in sites.iter().zip(&sol.levels).enumerate() {
                let d = rgb[3 * i];
                text.push_str(&format!(
                    "{i},{},{:.4},{:.4},{:.6},{:.6},{},{:.6}\n",
                    s.row,
                    s.x_mm,
                    s.y_mm,
                    u,
                    d,
                    lut::to_code16(d),
                    u * led.spec.led_power_w
                ));
            }
            f.write_all(text.as_bytes())
                .map_err(|e| Error::io(&path, e))
        })?;
        Ok((name, csv_name))
    }
}

/// The solved problem, for the independent reference solvers in
/// `tests/reference/` (they rebuild the projection from these numbers and
/// docs/model.md alone).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProblemDump {
    pub width: usize,
    pub height: usize,
    pub depths_mm: Vec<f64>,
    pub pitch_mm: f64,
    pub spacer_index: f64,
    pub views_per_axis: usize,
    pub fov_deg: f64,
    /// `[lo, hi]` absorbance per layer, front first.
    pub bounds: Vec<[f64; 2]>,
    /// `A*`, row-major.
    pub target_absorbance: Vec<f64>,
    /// The objective this tool reached.
    pub objective: f64,
}

impl ProblemDump {
    /// The problem of `display` for target absorbance `target_absorbance`
    /// (`width x height`), with the objective this tool reached.
    pub fn new(
        display: &Display,
        width: usize,
        height: usize,
        target_absorbance: Vec<f64>,
        objective: f64,
    ) -> Self {
        Self {
            width,
            height,
            depths_mm: display.layers.iter().map(|l| l.depth_mm).collect(),
            pitch_mm: display.pitch_mm,
            spacer_index: display.spacer_index,
            views_per_axis: display.views_per_axis,
            fov_deg: display.fov_deg,
            bounds: Bounds::of_display(display)
                .iter()
                .map(|b| [b.lo, b.hi])
                .collect(),
            target_absorbance,
            objective,
        }
    }
}

/// What `l3d-hdr inspect` reports of a file: an image's size and what the
/// reader found (format, channels, samples, declared chromaticities,
/// invalid samples), or a display file's resolved display.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Inspection {
    Image {
        width: usize,
        height: usize,
        #[serde(flatten)]
        info: io::InputInfo,
    },
    Display {
        display: DisplayFile,
    },
}

/// Read `path` as `decompose` would (an image under the memory budget of
/// `max_memory_mib`, or a display file by its `.toml` extension) and say
/// what it holds, without solving anything.
pub fn inspect(path: &Path, max_memory_mib: u64) -> Result<Inspection> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"))
    {
        let display = DisplayFile::read(path)?.resolve(&Default::default())?;
        return Ok(Inspection::Display {
            display: display.to_file(),
        });
    }
    let opts = ReadOptions {
        max_bytes: Some(max_memory_mib << 20),
        bytes_per_pixel: 12,
        ..Default::default()
    };
    let img = io::read_image(path, &opts)?;
    Ok(Inspection::Image {
        width: img.width,
        height: img.height,
        info: img.info,
    })
}
