//! The `decompose-sequence` job: every frame of an image sequence
//! decomposed as `decompose` does, each continuing from the previous
//! frame's solution (docs/model.md, "Sequences"), into one output folder
//! per frame, with the frames' temporal stability measured.
//!
//! A run is resumable and can be cut into chunks ([`frames::Chunk`]):
//! a frame whose `report.json` (written last) holds this job's key is
//! finished and skipped. A frame continues from the previous frame's
//! solution as read back from that frame's written files, whether the
//! previous frame was solved a moment ago or by another process, so that
//! a chunked or resumed run writes the same bytes as one uninterrupted
//! run wherever its frames continue from the same frames.

pub mod compare;
pub mod energy;
pub mod frames;
pub mod merge;
pub mod temporal;

use crate::backlight::LedField;
use crate::config::DecomposeConfig;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::io;
use crate::pipeline::{self, Progress, SolvedFrame};
use crate::projector::NormalOperator;
use crate::report::{FrameRecord, FrameStart};
use crate::solver::{self, Continuation, Mode};
use crate::target::PeakRule;
use frames::{Chunk, Frame};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use temporal::FrameSolution;

/// The default low-pass factor of the heuristic's LED levels (and rear
/// layers): a first-order filter `u <- u' + alpha (u_raw - u')` with a
/// time constant of about 2 frames (`alpha = 1 - exp(-1/2)`).
pub const DEFAULT_LOW_PASS: f64 = 0.3934693402873666;

/// Everything a `decompose-sequence` run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceConfig {
    /// A frame pattern (`shot.%04d.exr`, `shot.####.exr`) or a folder.
    pub input: PathBuf,
    /// Inclusive frame range; `None`: every frame found.
    pub frames: Option<(u64, u64)>,
    /// The root folder: one `frame-NNNN` folder per frame in it.
    pub output_dir: PathBuf,
    /// The per-frame job (its input, output folder and force are set per
    /// frame; its exposure rule is applied to the range's first frame and
    /// that frame's scale held for every frame).
    pub job: DecomposeConfig,
    /// `W` of the temporal term (0: none).
    pub temporal_weight: f64,
    /// Start each frame's solve from the previous frame's solution.
    pub warm_start: bool,
    /// Also solve each continuing frame from a cold start, to count the
    /// iterations the warm start saves (the outputs are the warm
    /// solve's).
    pub cold_baseline: bool,
    /// With a temporal term, also solve the clip without it, frame by frame
    /// beside the real one (each frame continuing from the previous frame
    /// of that clip), and report each frame's `J` and flicker in both, to
    /// measure what the term does (the outputs are the solve with it). A
    /// run's first frame after a skipped one is not measured.
    #[serde(default)]
    pub temporal_baseline: bool,
    /// The heuristic's low-pass factor `alpha` in (0, 1] (1: none).
    pub low_pass: f64,
    /// How a continuing frame follows the motion from the previous one
    /// (its warm start, temporal term and low-pass, and the stability
    /// figures along the motion).
    #[serde(default)]
    pub motion: MotionModel,
    /// Frames that start a segment cold, every this many frames from the
    /// range's first; `None`: only the first.
    pub keyframe_interval: Option<usize>,
    pub chunk: Chunk,
    /// Frames per second at which the display shows the sequence: a
    /// frame's LED energy is its power over this rate. It does not change
    /// a frame's result, so it is not part of the job's key.
    pub frame_rate_hz: f64,
    /// Simulate the cone (the report's metrics and the stability figures)
    /// and write the views and previews on every this many frames from
    /// the range's first (frames 0, K, 2K, ...); the others write only what
    /// a display loads and their report. 1: every frame.
    #[serde(default = "every_frame")]
    pub views_every: usize,
    /// Solve finished frames again.
    pub force: bool,
}

fn every_frame() -> usize {
    1
}

pub use crate::motion::MotionModel;
pub use crate::report::DEFAULT_FRAME_RATE_HZ;

impl SequenceConfig {
    /// A sequence of `input` into `output_dir` with the defaults: warm
    /// starts, no temporal term, the default low-pass, one chunk.
    pub fn new(input: PathBuf, output_dir: PathBuf, job: DecomposeConfig) -> Self {
        Self {
            input,
            frames: None,
            output_dir,
            job,
            temporal_weight: 0.0,
            warm_start: true,
            cold_baseline: false,
            temporal_baseline: false,
            low_pass: DEFAULT_LOW_PASS,
            motion: MotionModel::default(),
            keyframe_interval: None,
            chunk: Chunk::whole(),
            frame_rate_hz: DEFAULT_FRAME_RATE_HZ,
            views_every: 1,
            force: false,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.frame_rate_hz.is_finite() && self.frame_rate_hz > 0.0) {
            return Err(Error::param(format!(
                "--frame-rate must be > 0 frames a second, got {}",
                self.frame_rate_hz
            )));
        }
        check_continuation(self.temporal_weight, self.low_pass)?;
        if self.keyframe_interval == Some(0) {
            return Err(Error::param("--keyframe-interval must be >= 1, got 0"));
        }
        if self.views_every == 0 {
            return Err(Error::param("--views-every must be >= 1, got 0"));
        }
        if self.job.tile_px.is_some() {
            return Err(Error::param(
                "a sequence frame is solved whole: --tile is not available",
            ));
        }
        if self.job.dump_problem.is_some() {
            return Err(Error::param(
                "--dump-problem writes one problem; decompose a single frame for it",
            ));
        }
        self.job.validate()
    }
}

/// The settings of how a frame continues from the previous one, as the
/// sequence and stream jobs take them: `--temporal-weight` finite and
/// `>= 0`, `--low-pass` in `(0, 1]`.
pub fn check_continuation(temporal_weight: f64, low_pass: f64) -> Result<()> {
    if !(temporal_weight.is_finite() && temporal_weight >= 0.0) {
        return Err(Error::param(format!(
            "--temporal-weight must be finite and >= 0, got {temporal_weight}"
        )));
    }
    if !(low_pass > 0.0 && low_pass <= 1.0) {
        return Err(Error::param(format!(
            "--low-pass must lie in (0, 1], got {low_pass}"
        )));
    }
    Ok(())
}

/// What one chunk's run did, written to `chunks/chunk-K-of-N.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkSummary {
    pub chunk: Chunk,
    pub job_key: String,
    /// Every frame number of the sequence (all chunks).
    pub sequence_frames: Vec<u64>,
    /// This chunk's frames.
    pub frames: Vec<u64>,
    pub solved: Vec<u64>,
    /// Frames found finished and left as they were.
    pub skipped: Vec<u64>,
    /// Frames that are not keyframes but started cold: the previous frame
    /// was not finished when they began.
    pub cold_starts: Vec<u64>,
    /// Frames solved here whose solve stopped short of its stop rule (the
    /// iteration limit).
    #[serde(default)]
    pub unconverged: Vec<u64>,
    pub time_s: f64,
}

/// Progress of a sequence run.
#[derive(Debug, Clone)]
pub enum SequenceProgress {
    /// A frame begins (`skipped`: it was finished).
    Frame {
        done: usize,
        total: usize,
        number: u64,
        skipped: bool,
    },
    /// Inside the current frame's job.
    Job(Progress),
}

/// A frame's solution as read back from its folder, with its target.
struct Carry {
    index: usize,
    number: u64,
    target: Vec<f64>,
    /// Every plane: layers (front first), then any backlight plane.
    planes: Vec<Vec<f64>>,
    led_levels: Option<Vec<f64>>,
}

/// A frame of the clip solved without the temporal term
/// ([`SequenceConfig::temporal_baseline`]), held in memory.
struct Baseline {
    index: usize,
    target: Vec<f64>,
    /// Every plane, front first.
    planes: Vec<Vec<f64>>,
    led_levels: Option<Vec<f64>>,
}

/// The job's key: a hash of everything that decides a frame's result
/// (the per-frame job, the temporal settings, the exposure and the
/// sequence's first frame), not of where, on which machine or in how many
/// chunks it runs.
pub fn job_key(cfg: &SequenceConfig, reference_peak: f64, first_frame: u64) -> String {
    let mut job = cfg.job.clone();
    job.input = PathBuf::new();
    job.output_dir = PathBuf::new();
    job.force = false;
    // The memory budget defaults to half of each machine's memory; a
    // sequence frame is never tiled, so it does not change the result.
    job.max_memory_mib = 0;
    let mut text = serde_json::json!({
        "job": job,
        "temporal_weight": cfg.temporal_weight,
        "warm_start": cfg.warm_start,
        "low_pass": cfg.low_pass,
        "motion": cfg.motion,
        "keyframe_interval": cfg.keyframe_interval,
        "reference_peak": reference_peak,
        "first_frame": first_frame,
    });
    // Which frames hold views decides which files a frame writes (the
    // default, every frame, leaves the key as it was without the option).
    if cfg.views_every != 1 {
        text["views_every"] = cfg.views_every.into();
    }
    crate::report::fnv1a_64_hex(&text.to_string())
}

/// A frame folder's state.
enum Finished {
    /// Its report holds this job's key.
    Yes(Box<crate::report::Report>),
    No,
}

fn finished(dir: &Path, key: &str, force: bool) -> Result<Finished> {
    let path = dir.join("report.json");
    if !path.is_file() {
        return Ok(Finished::No);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let report: Option<crate::report::Report> = serde_json::from_str(&text).ok();
    match report {
        Some(r) if r.sequence.as_ref().is_some_and(|s| s.job_key == key) => {
            if force {
                Ok(Finished::No)
            } else {
                Ok(Finished::Yes(Box::new(r)))
            }
        }
        _ if force => Ok(Finished::No),
        _ => Err(Error::param(format!(
            "{} holds another job's result (other settings, or not a sequence frame); use --force to replace it",
            dir.display()
        ))),
    }
}

/// The input luminance that maps to the display peak for the whole
/// sequence: the job's exposure rule on the range's first frame.
fn reference_peak(cfg: &SequenceConfig, first: &Frame) -> Result<f64> {
    if let PeakRule::Nits { peak_cd_m2 } = cfg.job.peak {
        return Ok(peak_cd_m2);
    }
    let mut job = cfg.job.clone();
    job.input = first.path.clone();
    let prep = pipeline::prepare(&job, false, &mut |_| {}, &mut BTreeMap::new())?;
    Ok(prep.tgt.reference_peak)
}

/// The per-frame job of `frame` into `dir`.
fn frame_job(
    cfg: &SequenceConfig,
    frame: &Frame,
    dir: &Path,
    reference_peak: f64,
) -> DecomposeConfig {
    let mut job = cfg.job.clone();
    job.input = frame.path.clone();
    job.output_dir = dir.to_path_buf();
    job.peak = PeakRule::Nits {
        peak_cd_m2: reference_peak,
    };
    // The folder is the sequence's own: either new, unfinished or forced.
    job.force = true;
    job
}

/// A finished frame's solution as its layers hold it (and its report's LED
/// levels), and its target from its input. `kept` are the layers' planes
/// as written ([`kept_as_written`]) with their size, from the run that
/// just wrote them; otherwise they are read back from the folder.
#[allow(clippy::too_many_arguments)]
fn load_carry(
    job: &DecomposeConfig,
    display: &Display,
    index: usize,
    number: u64,
    dir: &Path,
    record: &FrameRecord,
    target: Option<Vec<f64>>,
    kept: Option<(usize, usize, Vec<Vec<f64>>)>,
) -> Result<Carry> {
    let budget = job.max_memory_mib << 20;
    let (w, h, mut planes) = match kept {
        Some(k) => k,
        None => {
            let mut planes = Vec::new();
            let (mut w, mut h) = (0, 0);
            for k in 0..display.layers.len() {
                let (lw, lh, t) =
                    io::read::read_exr_channel(&dir.join(format!("layer-{k}.exr")), "Y", budget)?;
                (w, h) = (lw, lh);
                planes.push(
                    t.par_iter()
                        .map(|&v| pipeline::absorbance_as_written(v))
                        .collect::<Vec<f64>>(),
                );
            }
            (w, h, planes)
        }
    };
    if let Some(led) = &display.led {
        let levels = record.led_levels.clone().ok_or_else(|| {
            Error::bad_input(
                dir.join("report.json"),
                "an LED frame's report has no LED levels",
            )
        })?;
        let field = LedField::new(led, w, h, display.pitch_mm)?;
        let sol = solver::led::LedSolution::of_levels(&field, display.backlight_cd_m2, levels);
        planes.push(sol.absorbance);
    }
    let target = match target {
        Some(t) => t,
        None => {
            pipeline::prepare(job, false, &mut |_| {}, &mut BTreeMap::new())?
                .tgt
                .absorbance
        }
    };
    if target.len() != w * h || planes.iter().any(|p| p.len() != w * h) {
        return Err(Error::bad_input(
            dir,
            "the frame's layers do not match its input's size",
        ));
    }
    Ok(Carry {
        index,
        number,
        target,
        planes,
        led_levels: record.led_levels.clone(),
    })
}

/// The layers' planes (`planes[..layers]`) as `layer-K.exr` holds them: the
/// absorbances of their written transmittances, the values a later run
/// reads back ([`load_carry`]).
fn kept_as_written(planes: &[&[f64]], layers: usize) -> Vec<Vec<f64>> {
    planes[..layers]
        .iter()
        .map(|a| {
            a.par_iter()
                .map(|&v| pipeline::absorbance_as_written(pipeline::written_transmittance(v)))
                .collect()
        })
        .collect()
}

/// Run `cfg`'s chunk: every unfinished frame of it, in order. Writes the
/// chunk's summary under `chunks/`, and, for a whole-sequence run,
/// `sequence.json` and `sequence.html` ([`merge::merge`]).
pub fn run(
    cfg: &SequenceConfig,
    progress: &mut dyn FnMut(SequenceProgress),
) -> Result<ChunkSummary> {
    let t0 = std::time::Instant::now();
    cfg.validate()?;
    let frames = frames::discover(&cfg.input, cfg.frames)?;
    let display = cfg.job.display.resolve(&cfg.job.overrides)?;
    let reference_peak = reference_peak(cfg, &frames[0])?;
    let key = job_key(cfg, reference_peak, frames[0].number);
    let widest = frames.last().map_or(0, |f| f.number);
    let range = frames::chunk_frames(frames.len(), cfg.keyframe_interval, cfg.chunk);
    let dir_of = |i: usize| {
        cfg.output_dir
            .join(frames::frame_dir_name(frames[i].number, widest))
    };
    std::fs::create_dir_all(&cfg.output_dir).map_err(|e| Error::io(&cfg.output_dir, e))?;

    let mut summary = ChunkSummary {
        chunk: cfg.chunk,
        job_key: key.clone(),
        sequence_frames: frames.iter().map(|f| f.number).collect(),
        frames: range.clone().map(|i| frames[i].number).collect(),
        solved: Vec::new(),
        skipped: Vec::new(),
        cold_starts: Vec::new(),
        unconverged: Vec::new(),
        time_s: 0.0,
    };
    let total = range.len();
    let mut carry: Option<Carry> = None;
    // The clip as solved without the temporal term (`temporal_baseline`),
    // frame by frame beside the real one: its last frame.
    let mut baseline: Option<Baseline> = None;
    for (done, i) in range.clone().enumerate() {
        let frame = &frames[i];
        let dir = dir_of(i);
        let job = frame_job(cfg, frame, &dir, reference_peak);
        if let Finished::Yes(_) = finished(&dir, &key, cfg.force)? {
            progress(SequenceProgress::Frame {
                done,
                total,
                number: frame.number,
                skipped: true,
            });
            summary.skipped.push(frame.number);
            carry = None;
            baseline = None;
            continue;
        }
        progress(SequenceProgress::Frame {
            done,
            total,
            number: frame.number,
            skipped: false,
        });
        let keyframe = frames::is_keyframe(i, cfg.keyframe_interval);
        // The cone, its views and the stability figures on every
        // `views_every`-th frame of the range.
        let views = i % cfg.views_every == 0;
        // The previous frame's solution: the one just solved, or read back
        // from its folder when another run finished it.
        let previous = if keyframe {
            None
        } else {
            match carry.take() {
                Some(c) if c.index + 1 == i => Some(c),
                _ => {
                    let pdir = dir_of(i - 1);
                    match finished(&pdir, &key, false) {
                        Ok(Finished::Yes(r)) => {
                            let record = r.sequence.expect("checked by finished");
                            let pjob = frame_job(cfg, &frames[i - 1], &pdir, reference_peak);
                            Some(load_carry(
                                &pjob,
                                &display,
                                i - 1,
                                frames[i - 1].number,
                                &pdir,
                                &record,
                                None,
                                None,
                            )?)
                        }
                        _ => None,
                    }
                }
            }
        };
        let start = match (&previous, keyframe) {
            (_, true) if i == 0 => FrameStart {
                warm: false,
                continued_from: None,
                note: "the sequence's first frame: cold start".into(),
            },
            (_, true) => FrameStart {
                warm: false,
                continued_from: None,
                note: "keyframe: cold start, no temporal term".into(),
            },
            (Some(p), false) => FrameStart {
                warm: cfg.warm_start && cfg.job.mode == Mode::Tomographic,
                continued_from: Some(p.number),
                note: match (cfg.job.mode, cfg.warm_start) {
                    (Mode::Heuristic, _) => format!("low-pass from frame {}", p.number),
                    (_, true) => format!("warm start from frame {}", p.number),
                    (_, false) => format!(
                        "cold start (warm starts off), continuing frame {}",
                        p.number
                    ),
                },
            },
            (None, false) => {
                summary.cold_starts.push(frame.number);
                FrameStart {
                    warm: false,
                    continued_from: None,
                    note: format!(
                        "cold start: the previous frame ({}) was not finished when this frame began",
                        frames[i - 1].number
                    ),
                }
            }
        };
        let nlcd = display.layers.len();
        let continuation = previous.as_ref().map(|p| Continuation {
            rear: p.planes[1..nlcd].to_vec(),
            led_levels: p.led_levels.clone(),
            warm_start: cfg.warm_start,
            temporal_weight: cfg.temporal_weight,
            low_pass: cfg.low_pass,
            motion: (cfg.motion != MotionModel::None).then(|| solver::MotionFrom {
                previous_target: p.target.clone(),
                model: cfg.motion,
            }),
        });
        let mut target_kept: Option<Vec<f64>> = None;
        let mut layers_kept: Option<(usize, usize, Vec<Vec<f64>>)> = None;
        let mut record_kept: Option<FrameRecord> = None;
        let mut baseline_next: Option<Baseline> = None;
        let mut hook = |sf: &SolvedFrame| -> Result<Option<FrameRecord>> {
            let stability = previous.as_ref().filter(|_| views).map(|p| {
                let prev = FrameSolution {
                    target: &p.target,
                    planes: p.planes.iter().map(|v| v.as_slice()).collect(),
                    led_levels: p.led_levels.as_deref(),
                };
                let cur = FrameSolution {
                    target: sf.target,
                    planes: sf.planes.clone(),
                    led_levels: sf.led_levels,
                };
                temporal::stability(sf.display, sf.width, sf.height, &prev, &cur, sf.flow)
            });
            // The frame's operator, for the baseline solves: built once,
            // when one runs.
            let cell = std::cell::OnceCell::new();
            let op = || {
                cell.get_or_init(|| {
                    NormalOperator::new(crate::model::Geometry::new(
                        sf.display, sf.width, sf.height,
                    ))
                })
            };
            let cold_iterations = match &continuation {
                Some(c)
                    if cfg.cold_baseline && c.warm_start && cfg.job.mode == Mode::Tomographic =>
                {
                    let cold = Continuation {
                        warm_start: false,
                        ..c.clone()
                    };
                    let s = solver::decompose_luminance(
                        sf.display,
                        op(),
                        sf.target,
                        cfg.job.mode,
                        &cfg.job.solver,
                        Some(&cold),
                        &mut |_| {},
                    )?;
                    Some(s.info.iterations)
                }
                _ => None,
            };
            // The same frame without the temporal term, continuing the clip
            // solved without it: what the term changed.
            let without_temporal = match (&continuation, baseline.as_ref()) {
                (Some(c), Some(base))
                    if cfg.temporal_baseline && c.temporal_weight > 0.0 && base.index + 1 == i =>
                {
                    let free = Continuation {
                        rear: base.planes[1..nlcd].to_vec(),
                        led_levels: base.led_levels.clone(),
                        temporal_weight: 0.0,
                        motion: c.motion.as_ref().map(|m| solver::MotionFrom {
                            previous_target: base.target.clone(),
                            model: m.model,
                        }),
                        ..c.clone()
                    };
                    let s = solver::decompose_luminance(
                        sf.display,
                        op(),
                        sf.target,
                        cfg.job.mode,
                        &cfg.job.solver,
                        Some(&free),
                        &mut |_| {},
                    )?;
                    let prev = FrameSolution {
                        target: &base.target,
                        planes: base.planes.iter().map(|v| v.as_slice()).collect(),
                        led_levels: base.led_levels.as_deref(),
                    };
                    let planes = s.planes();
                    let cur = FrameSolution {
                        target: sf.target,
                        planes: planes.clone(),
                        led_levels: s.led.as_ref().map(|l| l.levels.as_slice()),
                    };
                    let st = views.then(|| {
                        temporal::stability(
                            sf.display,
                            sf.width,
                            sf.height,
                            &prev,
                            &cur,
                            s.flow.as_ref(),
                        )
                    });
                    baseline_next = Some(Baseline {
                        index: i,
                        target: sf.target.to_vec(),
                        planes: planes.iter().map(|p| p.to_vec()).collect(),
                        led_levels: s.led.as_ref().map(|l| l.levels.clone()),
                    });
                    // Compared where the frame's own flicker is measured.
                    st.map(|st| crate::report::WithoutTemporal {
                        objective_np2: s.info.objective,
                        flicker: st.flicker,
                        flicker_along_motion: st.along_motion.map(|m| m.flicker),
                    })
                }
                _ => None,
            };
            // Where the frame has no temporal term (a keyframe, the first
            // frame), the clip without it is the clip itself.
            if cfg.temporal_baseline
                && continuation
                    .as_ref()
                    .is_none_or(|c| c.temporal_weight == 0.0)
            {
                baseline_next = Some(Baseline {
                    index: i,
                    target: sf.target.to_vec(),
                    planes: sf.planes.iter().map(|p| p.to_vec()).collect(),
                    led_levels: sf.led_levels.map(|l| l.to_vec()),
                });
            }
            target_kept = Some(sf.target.to_vec());
            layers_kept = Some((sf.width, sf.height, kept_as_written(&sf.planes, nlcd)));
            let record = FrameRecord {
                without_temporal,
                job_key: key.clone(),
                frame: frame.number,
                index: i,
                keyframe,
                start: start.clone(),
                mode: cfg.job.mode,
                iterations: sf.info.iterations,
                converged: sf.info.converged || cfg.job.mode == Mode::Heuristic,
                cold_iterations,
                objective_np2: sf.info.objective - sf.info.temporal_term.unwrap_or(0.0),
                temporal_term_np2: sf.info.temporal_term,
                temporal_weight: if previous.is_some() {
                    cfg.temporal_weight
                } else {
                    0.0
                },
                reference_peak,
                stability,
                views_simulated: views,
                led_levels: sf.led_levels.map(|l| l.to_vec()),
                frame_rate_hz: cfg.frame_rate_hz,
            };
            record_kept = Some(record.clone());
            Ok(Some(record))
        };
        let outputs = if views {
            pipeline::FrameOutputs::All
        } else {
            pipeline::FrameOutputs::Layers
        };
        pipeline::decompose_frame(&job, continuation.as_ref(), outputs, &mut hook, &mut |p| {
            progress(SequenceProgress::Job(p))
        })?;
        summary.solved.push(frame.number);
        let record = record_kept.expect("the hook ran");
        if !record.converged {
            summary.unconverged.push(frame.number);
        }
        baseline = baseline_next;
        carry = Some(load_carry(
            &job,
            &display,
            i,
            frame.number,
            &dir,
            &record,
            target_kept,
            layers_kept,
        )?);
    }
    progress(SequenceProgress::Frame {
        done: total,
        total,
        number: frames[range
            .end
            .saturating_sub(1)
            .max(range.start)
            .min(frames.len() - 1)]
        .number,
        skipped: false,
    });
    summary.time_s = t0.elapsed().as_secs_f64();
    let chunks = cfg.output_dir.join("chunks");
    std::fs::create_dir_all(&chunks).map_err(|e| Error::io(&chunks, e))?;
    io::write::write_json(
        &chunks.join(format!(
            "chunk-{}-of-{}.json",
            cfg.chunk.index, cfg.chunk.count
        )),
        &summary,
    )?;
    if cfg.chunk.count == 1 {
        merge::merge(&cfg.output_dir)?;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key follows what decides a frame's result, and not where or
    /// how the job runs: output folder, chunking, memory budget, force and
    /// the cold baseline leave it alone.
    #[test]
    fn job_key_follows_the_result() {
        let base = SequenceConfig::new(
            "a.%04d.exr".into(),
            "out".into(),
            DecomposeConfig::default(),
        );
        let k = job_key(&base, 2.0, 1);
        let mut same = base.clone();
        same.output_dir = "elsewhere".into();
        same.chunk = Chunk { index: 2, count: 5 };
        same.job.max_memory_mib = 123;
        same.force = true;
        same.job.force = true;
        same.cold_baseline = true;
        same.temporal_baseline = true;
        assert_eq!(job_key(&same, 2.0, 1), k);
        let mut other = base.clone();
        other.temporal_weight = 0.5;
        assert_ne!(job_key(&other, 2.0, 1), k);
        let mut other = base.clone();
        other.keyframe_interval = Some(12);
        assert_ne!(job_key(&other, 2.0, 1), k);
        let mut other = base.clone();
        other.job.mode = Mode::Heuristic;
        assert_ne!(job_key(&other, 2.0, 1), k);
        let mut other = base.clone();
        other.views_every = 4;
        assert_ne!(job_key(&other, 2.0, 1), k);
        assert_ne!(job_key(&base, 2.5, 1), k);
        assert_ne!(job_key(&base, 2.0, 7), k);
    }
}
