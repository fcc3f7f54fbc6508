//! The energy an LED display saves over a clip at equal quality
//! (docs/model.md, "Sequences", "Energy at equal quality"): per frame, the
//! least power at which the tomographic optimum shows the frame as well as
//! the heuristic did (its objective `J`, the quality the frontier
//! compares, of the heuristic frame as it was written, low-pass
//! included), found by the frontier's power search
//! ([`crate::frontier::power_for_quality`]); summed over the frames at the
//! clip's frame rate, against the heuristic's own energy.

use super::{finished, frame_job, frames, load_carry, reference_peak, Finished, SequenceConfig};
use crate::error::{Error, Result};
use crate::frontier::{self, QualityTarget};
use crate::metrics::cone_stats;
use crate::model::Geometry;
use crate::pipeline;
use crate::projector::{NormalOperator, Projector};
use crate::solver::{self, Mode};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// The error threshold of the cone figures, log10 units: `compare`'s
/// default (a 10 % luminance error).
pub fn threshold_log10() -> f64 {
    1.1f64.log10()
}

/// One frame at equal quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameEnergy {
    pub frame: u64,
    /// The heuristic frame's LED power (W), `J` (nepers^2) and PU21-PSNR
    /// (peak 256, dB).
    pub heuristic_power_w: f64,
    pub heuristic_objective_np2: f64,
    pub heuristic_pu21_psnr_peak256_db: f64,
    /// The least power at which the optimum's `J` is at most the
    /// heuristic's, W; `None` where the optimum does not reach it within
    /// the display's power (then the frame counts at the heuristic's
    /// power).
    pub equal_quality_power_w: Option<f64>,
    /// `J` of that solve, nepers^2.
    pub equal_quality_objective_np2: Option<f64>,
    /// The search's status ([`crate::frontier::PowerForQuality::status`]),
    /// solves and iterations, with the unconstrained solve's iterations.
    pub status: String,
    pub solves: usize,
    pub iterations: usize,
    pub time_s: f64,
}

/// `compare-sequence.json`'s `equal_quality`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipEnergy {
    pub frame_rate_hz: f64,
    pub frames: Vec<FrameEnergy>,
    /// Over the frames: the heuristic's LED energy, the optimum's at equal
    /// quality (a frame it cannot match counts at the heuristic's power),
    /// watt-seconds, and the saving as a fraction of the heuristic's.
    pub heuristic_energy_ws: f64,
    pub equal_quality_energy_ws: f64,
    pub saving_fraction: f64,
    /// Frames the optimum matched.
    pub matched: usize,
    pub time_s: f64,
}

/// The clip's energy at equal quality for the sequence `cfg` whose
/// heuristic frames are finished under `heuristic_dir` (a
/// `decompose-sequence` run of `cfg` in the heuristic mode). Refuses a
/// display without LEDs.
pub fn equal_quality(
    cfg: &SequenceConfig,
    heuristic_dir: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ClipEnergy> {
    let start = Instant::now();
    let mut hcfg = cfg.clone();
    hcfg.job.mode = Mode::Heuristic;
    hcfg.output_dir = heuristic_dir.to_path_buf();
    let display = hcfg.job.display.resolve(&hcfg.job.overrides)?;
    if display.led.is_none() {
        return Err(Error::param(
            "the energy at equal quality needs a display with an LED backlight",
        ));
    }
    let all = frames::discover(&hcfg.input, hcfg.frames)?;
    let reference = reference_peak(&hcfg, &all[0])?;
    let key = super::job_key(&hcfg, reference, all[0].number);
    let widest = all.last().map_or(0, |f| f.number);
    let mut out = Vec::with_capacity(all.len());
    for (i, frame) in all.iter().enumerate() {
        progress(i, all.len());
        let t = Instant::now();
        let dir = heuristic_dir.join(frames::frame_dir_name(frame.number, widest));
        let Finished::Yes(report) = finished(&dir, &key, false)? else {
            continue;
        };
        let record = report.sequence.as_ref().expect("checked by finished");
        let job = frame_job(&hcfg, frame, &dir, reference);
        let prep = pipeline::prepare(&job, false, &mut |_| {}, &mut BTreeMap::new())?;
        let carry = load_carry(
            &job,
            &display,
            i,
            frame.number,
            &dir,
            record,
            Some(prep.tgt.absorbance.clone()),
            None,
        )?;
        let (w, h) = (prep.img.width, prep.img.height);
        let geometry = Geometry::new(&prep.display, w, h);
        let op = NormalOperator::new(geometry.clone());
        let projector = Projector::new(geometry);
        let planes: Vec<&[f64]> = carry.planes.iter().map(|p| p.as_slice()).collect();
        let (shown, _) = cone_stats(
            &prep.display,
            &projector,
            &planes,
            &prep.tgt.absorbance,
            threshold_log10(),
        );
        let rays = projector.forward(&planes);
        let heuristic_objective = rays
            .iter()
            .flat_map(|v| v.iter().zip(&prep.tgt.absorbance))
            .map(|(a, t)| (a - t) * (a - t))
            .sum::<f64>()
            / (rays.len() * w * h) as f64;
        let heuristic_power_w = report
            .backlight
            .as_ref()
            .map(|b| b.power_w)
            .ok_or_else(|| Error::bad_input(dir.join("report.json"), "no LED power"))?;
        let free = solver::decompose_luminance(
            &prep.display,
            &op,
            &prep.tgt.absorbance,
            Mode::Tomographic,
            &hcfg.job.solver,
            None,
            &mut |_| {},
        )?;
        let search = frontier::power_for_quality(
            &prep.display,
            &op,
            &projector,
            &prep.tgt.absorbance,
            &hcfg.job.solver,
            &free,
            QualityTarget::ObjectiveNp2(heuristic_objective),
            threshold_log10(),
            &mut |_| {},
        )?;
        let r = search.report;
        out.push(FrameEnergy {
            frame: frame.number,
            heuristic_power_w,
            heuristic_objective_np2: heuristic_objective,
            heuristic_pu21_psnr_peak256_db: shown.pu21_psnr_db,
            equal_quality_power_w: r.power_w,
            equal_quality_objective_np2: r.objective,
            status: r.status,
            solves: r.solves,
            iterations: r.iterations + free.info.iterations,
            time_s: t.elapsed().as_secs_f64(),
        });
    }
    progress(all.len(), all.len());
    Ok(ClipEnergy::of(
        out,
        cfg.frame_rate_hz,
        start.elapsed().as_secs_f64(),
    ))
}

impl ClipEnergy {
    /// The clip's sums over `frames` shown at `frame_rate_hz`.
    pub fn of(frames: Vec<FrameEnergy>, frame_rate_hz: f64, time_s: f64) -> Self {
        let heuristic: f64 = frames.iter().map(|f| f.heuristic_power_w).sum();
        let matched: f64 = frames
            .iter()
            .map(|f| f.equal_quality_power_w.unwrap_or(f.heuristic_power_w))
            .sum();
        Self {
            frame_rate_hz,
            heuristic_energy_ws: heuristic / frame_rate_hz,
            equal_quality_energy_ws: matched / frame_rate_hz,
            saving_fraction: if heuristic > 0.0 {
                1.0 - matched / heuristic
            } else {
                0.0
            },
            matched: frames
                .iter()
                .filter(|f| f.equal_quality_power_w.is_some())
                .count(),
            frames,
            time_s,
        }
    }
}
