//! `sequence.json` and `sequence.html`: every finished frame's report of a
//! sequence folder merged, by one run or by `l3d-hdr sequence-report` after
//! chunks ran anywhere.

use super::ChunkSummary;
use crate::error::{Error, Result};
use crate::io::write;
use crate::plot::{self, Series};
use crate::report::Change;
use crate::report::Report;
use crate::report::{FrameRecord, FrameStart};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One frame in `sequence.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameSummary {
    pub frame: u64,
    /// The frame's folder, relative to the sequence folder.
    pub dir: String,
    pub keyframe: bool,
    pub start: FrameStart,
    pub iterations: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_iterations: Option<usize>,
    pub objective_np2: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_term_np2: Option<f64>,
    /// The certified bound on `(J - J*) / J*` of the solved objective.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_gap: Option<f64>,
    pub converged: bool,
    pub solve_time_s: f64,
    /// Whether the frame's cone was simulated: its views, previews and
    /// flicker (`--views-every`).
    #[serde(default = "simulated")]
    pub views_simulated: bool,
    /// Flicker against the previous frame ([`crate::report::Stability`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flicker: Option<Change>,
    /// Flicker along the motion the frame followed
    /// ([`crate::report::Stability::along_motion`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flicker_along_motion: Option<Change>,
    /// The global translation from the previous frame, px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_px: Option<[f64; 2]>,
    /// Which start the solve took, where it continued.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_from: Option<crate::solver::StartFrom>,
    /// The work of the solve of the pixels the motion brought in, before
    /// the frame's: its iterations times its windows' share of the frame,
    /// in iterations over the whole frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill_iterations: Option<f64>,
    /// The frame solved without its temporal term, where measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub without_temporal: Option<crate::report::WithoutTemporal>,
    /// Per plane behind the front: its change in the static region.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plane_change: Vec<Change>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_level_change: Option<Change>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_fraction: Option<f64>,
    /// LED displays: the frame's LED power (W) and its energy over one
    /// frame time, `power / frame rate` (watt-seconds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_power_w: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_ws: Option<f64>,
}

/// The sequence's totals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceSummary {
    /// Frames of the sequence, and how many are finished.
    pub frames: usize,
    pub finished: usize,
    pub iterations: usize,
    /// Over the frames with a cold baseline: their warm iterations, their
    /// cold iterations, the difference and its fraction of the cold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations_saved: Option<IterationsSaved>,
    pub keyframes: usize,
    /// Frames that continued from the previous frame.
    pub continued: usize,
    /// Frames that should have continued but started cold (their previous
    /// frame was not finished when they began).
    pub unplanned_cold_starts: Vec<u64>,
    pub objective_mean_np2: f64,
    /// Frames whose flicker was measured: those with a previous frame
    /// whose cone was simulated (`--views-every`). The flicker figures
    /// are over them, and absent (`null`) where there are none.
    #[serde(default)]
    pub flicker_frames: usize,
    pub flicker_rms_mean_np: Option<f64>,
    pub flicker_rms_max_np: Option<f64>,
    pub flicker_p99_max_np: Option<f64>,
    /// The flicker along the motion the frames followed: mean and largest
    /// RMS, where it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flicker_along_motion_rms_mean_np: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flicker_along_motion_rms_max_np: Option<f64>,
    /// What the temporal term did, over the frames solved without it too
    /// (`--temporal-baseline`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_effect: Option<TemporalEffect>,
    /// LED displays: the finished frames' LED energy (watt-seconds), the
    /// time they are shown for (s) and the mean power over it (W).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_ws: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shown_for_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_power_w: Option<f64>,
}

/// The temporal term's effect over the frames measured without it: mean
/// `J` and flicker RMS (along the motion where it was measured, else per
/// pixel) with and without the term.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemporalEffect {
    pub frames: usize,
    /// Which flicker: "along the motion" or "per pixel".
    pub flicker_measure: String,
    pub flicker_rms_mean_np: f64,
    pub flicker_rms_mean_without_np: f64,
    pub objective_mean_np2: f64,
    pub objective_mean_without_np2: f64,
    /// Frames on which the term lowered the flicker.
    pub lowered_on: usize,
}

fn simulated() -> bool {
    true
}

impl TemporalEffect {
    fn of(frames: &[FrameSummary]) -> Option<Self> {
        let with: Vec<&FrameSummary> = frames
            .iter()
            .filter(|f| f.without_temporal.is_some())
            .collect();
        if with.is_empty() {
            return None;
        }
        let along = with.iter().all(|f| {
            f.flicker_along_motion.is_some()
                && f.without_temporal
                    .as_ref()
                    .is_some_and(|w| w.flicker_along_motion.is_some())
        });
        let pair = |f: &FrameSummary| -> (f64, f64) {
            let w = f.without_temporal.as_ref().expect("filtered");
            if along {
                (
                    f.flicker_along_motion.map_or(0.0, |c| c.rms_np),
                    w.flicker_along_motion.map_or(0.0, |c| c.rms_np),
                )
            } else {
                (f.flicker.map_or(0.0, |c| c.rms_np), w.flicker.rms_np)
            }
        };
        let n = with.len() as f64;
        Some(Self {
            frames: with.len(),
            flicker_measure: if along {
                "along the motion"
            } else {
                "per pixel"
            }
            .into(),
            flicker_rms_mean_np: with.iter().map(|f| pair(f).0).sum::<f64>() / n,
            flicker_rms_mean_without_np: with.iter().map(|f| pair(f).1).sum::<f64>() / n,
            objective_mean_np2: with.iter().map(|f| f.objective_np2).sum::<f64>() / n,
            objective_mean_without_np2: with
                .iter()
                .map(|f| f.without_temporal.as_ref().expect("filtered").objective_np2)
                .sum::<f64>()
                / n,
            lowered_on: with.iter().filter(|f| pair(f).0 < pair(f).1).count(),
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationsSaved {
    pub frames: usize,
    pub warm_iterations: usize,
    /// The fresh pixels' solves of those frames, in iterations over the
    /// whole frame ([`FrameSummary::fill_iterations`]); `saved` counts
    /// them as spent.
    #[serde(default)]
    pub fill_iterations: f64,
    pub cold_iterations: usize,
    pub saved: i64,
    pub saved_fraction: f64,
}

/// `sequence.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceReport {
    pub report_version: u32,
    pub tool_version: String,
    pub job_key: String,
    pub mode: crate::solver::Mode,
    pub temporal_weight: f64,
    pub summary: SequenceSummary,
    /// Frames of the sequence with no finished report yet.
    pub missing: Vec<u64>,
    pub frames: Vec<FrameSummary>,
    pub chunks: Vec<ChunkSummary>,
}

/// The finished frames of the sequence folder `dir`: each frame folder's
/// report with its sequence record, in frame order.
pub fn frame_reports(dir: &Path) -> Result<Vec<(String, Report, FrameRecord)>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().to_string();
        if !name.starts_with("frame-") {
            continue;
        }
        let path = e.path().join("report.json");
        if !path.is_file() {
            continue;
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let report: Report = serde_json::from_str(&text)
            .map_err(|e| Error::bad_input(&path, format!("not a frame report: {e}")))?;
        let record = report
            .sequence
            .clone()
            .ok_or_else(|| Error::bad_input(&path, "not a sequence frame's report"))?;
        out.push((name, report, record));
    }
    out.sort_by_key(|(_, _, r)| r.frame);
    Ok(out)
}

/// Merge the sequence folder `dir` into `sequence.json` and
/// `sequence.html` (with its plots); returns the report. Errors when the
/// folder holds no frames or frames of two jobs.
pub fn merge(dir: &Path) -> Result<SequenceReport> {
    let reports = frame_reports(dir)?;
    let Some((_, _, first)) = reports.first() else {
        return Err(Error::param(format!(
            "{}: no finished sequence frames (frame-*/report.json)",
            dir.display()
        )));
    };
    let key = first.job_key.clone();
    if let Some((name, _, r)) = reports.iter().find(|(_, _, r)| r.job_key != key) {
        return Err(Error::param(format!(
            "{}: {name} belongs to another job (key {} against {key}); one folder holds one sequence",
            dir.display(),
            r.job_key
        )));
    }
    let mut chunks: Vec<ChunkSummary> = Vec::new();
    let cdir = dir.join("chunks");
    if cdir.is_dir() {
        let mut names: Vec<_> = std::fs::read_dir(&cdir)
            .map_err(|e| Error::io(&cdir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        names.sort();
        for p in names {
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let c: ChunkSummary = serde_json::from_str(&text)
                .map_err(|e| Error::bad_input(&p, format!("not a chunk summary: {e}")))?;
            if c.job_key == key {
                chunks.push(c);
            }
        }
    }
    chunks.sort_by_key(|c| (c.chunk.count, c.chunk.index));
    let frames: Vec<FrameSummary> = reports
        .iter()
        .map(|(name, rep, r)| FrameSummary {
            frame: r.frame,
            dir: name.clone(),
            keyframe: r.keyframe,
            start: r.start.clone(),
            iterations: r.iterations,
            cold_iterations: r.cold_iterations,
            objective_np2: r.objective_np2,
            temporal_term_np2: r.temporal_term_np2,
            relative_gap: rep.solver.relative_gap,
            converged: rep.solver.converged,
            solve_time_s: rep.timings_s.get("solve").copied().unwrap_or(0.0),
            views_simulated: r.views_simulated,
            flicker: r.stability.as_ref().map(|s| s.flicker),
            flicker_along_motion: r
                .stability
                .as_ref()
                .and_then(|s| s.along_motion.as_ref())
                .map(|m| m.flicker),
            motion_px: rep
                .solver
                .start
                .as_ref()
                .and_then(|s| s.motion.as_ref())
                .map(|m| m.global_px),
            started_from: rep.solver.start.as_ref().map(|s| s.from),
            fill_iterations: rep
                .solver
                .start
                .as_ref()
                .and_then(|s| s.fill.as_ref())
                .map(|f| f.iterations as f64 * f.region_fraction),
            without_temporal: r.without_temporal.clone(),
            plane_change: r
                .stability
                .as_ref()
                .map(|s| s.planes.clone())
                .unwrap_or_default(),
            led_level_change: r.stability.as_ref().and_then(|s| s.led_levels),
            static_fraction: r.stability.as_ref().map(|s| s.static_fraction),
            led_power_w: rep.backlight.as_ref().map(|b| b.power_w),
            energy_ws: rep.backlight.as_ref().map(|b| b.power_w / r.frame_rate_hz),
        })
        .collect();
    let shown_for_s: f64 = reports.iter().map(|(_, _, r)| 1.0 / r.frame_rate_hz).sum();
    let energy_ws = frames
        .iter()
        .map(|f| f.energy_ws)
        .sum::<Option<f64>>()
        .filter(|_| !frames.is_empty());
    let all: Vec<u64> = chunks
        .iter()
        .flat_map(|c| c.sequence_frames.iter().copied())
        .collect::<std::collections::BTreeSet<u64>>()
        .into_iter()
        .collect();
    let found: std::collections::BTreeSet<u64> = frames.iter().map(|f| f.frame).collect();
    let missing: Vec<u64> = all.iter().copied().filter(|n| !found.contains(n)).collect();
    let with_cold: Vec<&FrameSummary> = frames
        .iter()
        .filter(|f| f.cold_iterations.is_some())
        .collect();
    let iterations_saved = (!with_cold.is_empty()).then(|| {
        let warm: usize = with_cold.iter().map(|f| f.iterations).sum();
        let fill: f64 = with_cold.iter().filter_map(|f| f.fill_iterations).sum();
        let cold: usize = with_cold
            .iter()
            .map(|f| f.cold_iterations.unwrap_or(0))
            .sum();
        let spent = warm as f64 + fill;
        IterationsSaved {
            frames: with_cold.len(),
            warm_iterations: warm,
            fill_iterations: fill,
            cold_iterations: cold,
            saved: (cold as f64 - spent).round() as i64,
            saved_fraction: if cold > 0 {
                (cold as f64 - spent) / cold as f64
            } else {
                0.0
            },
        }
    });
    let flickers: Vec<Change> = frames.iter().filter_map(|f| f.flicker).collect();
    let along: Vec<Change> = frames
        .iter()
        .filter_map(|f| f.flicker_along_motion)
        .collect();
    let mean_rms = |c: &[Change]| {
        (!c.is_empty()).then(|| c.iter().map(|c| c.rms_np).sum::<f64>() / c.len() as f64)
    };
    let n = frames.len() as f64;
    let summary = SequenceSummary {
        frames: all.len().max(frames.len()),
        finished: frames.len(),
        iterations: frames.iter().map(|f| f.iterations).sum(),
        iterations_saved,
        keyframes: frames.iter().filter(|f| f.keyframe).count(),
        continued: frames
            .iter()
            .filter(|f| f.start.continued_from.is_some())
            .count(),
        unplanned_cold_starts: frames
            .iter()
            .filter(|f| !f.keyframe && f.start.continued_from.is_none())
            .map(|f| f.frame)
            .collect(),
        objective_mean_np2: frames.iter().map(|f| f.objective_np2).sum::<f64>() / n,
        flicker_frames: flickers.len(),
        flicker_rms_mean_np: mean_rms(&flickers),
        flicker_rms_max_np: (!flickers.is_empty())
            .then(|| flickers.iter().map(|c| c.rms_np).fold(0.0, f64::max)),
        flicker_p99_max_np: (!flickers.is_empty())
            .then(|| flickers.iter().map(|c| c.p99_np).fold(0.0, f64::max)),
        flicker_along_motion_rms_mean_np: mean_rms(&along),
        flicker_along_motion_rms_max_np: (!along.is_empty())
            .then(|| along.iter().map(|c| c.rms_np).fold(0.0, f64::max)),
        temporal_effect: TemporalEffect::of(&frames),
        energy_ws,
        shown_for_s: energy_ws.map(|_| shown_for_s),
        mean_power_w: energy_ws.map(|e| e / shown_for_s),
    };
    let report = SequenceReport {
        report_version: crate::report::REPORT_VERSION,
        tool_version: crate::VERSION.into(),
        job_key: key,
        mode: first.mode,
        temporal_weight: reports
            .iter()
            .map(|(_, _, r)| r.temporal_weight)
            .fold(0.0, f64::max),
        summary,
        missing,
        frames,
        chunks,
    };
    write::write_json(&dir.join("sequence.json"), &report)?;
    write_html(dir, &report)?;
    Ok(report)
}

/// The per-frame series of a sequence report: `J`, flicker RMS and
/// iterations (warm, and cold where measured).
pub(crate) fn series(report: &SequenceReport, label: &str) -> [Vec<Series>; 3] {
    let pts = |f: &dyn Fn(&FrameSummary) -> Option<f64>| -> Vec<(f64, f64)> {
        report
            .frames
            .iter()
            .filter_map(|fr| f(fr).map(|v| (fr.frame as f64, v)))
            .collect()
    };
    let objective = vec![Series {
        label: format!("J {label}"),
        points: pts(&|f| Some(f.objective_np2)),
    }];
    let mut flicker = vec![Series {
        label: format!("flicker RMS {label}"),
        points: pts(&|f| f.flicker.map(|c| c.rms_np)),
    }];
    let along = pts(&|f| f.flicker_along_motion.map(|c| c.rms_np));
    if !along.is_empty() {
        flicker.push(Series {
            label: format!("along the motion {label}"),
            points: along,
        });
    }
    let mut iterations = vec![Series {
        label: format!("iterations {label}"),
        points: pts(&|f| Some(f.iterations as f64)),
    }];
    let cold = pts(&|f| f.cold_iterations.map(|c| c as f64));
    if !cold.is_empty() {
        iterations.push(Series {
            label: format!("cold-start iterations {label}"),
            points: cold,
        });
    }
    [objective, flicker, iterations]
}

/// The three plots of `series` as `{stem}-objective`, `-flicker` and
/// `-iterations` (SVG and PNG) in `dir`; returns the SVG names.
pub(crate) fn write_plots(
    dir: &Path,
    stem: &str,
    series: &[Vec<Series>; 3],
) -> Result<Vec<String>> {
    let frames = [
        ("objective", "J per frame", "J (nepers^2)"),
        (
            "flicker",
            "Flicker per frame (static region, every view)",
            "RMS change (nepers)",
        ),
        ("iterations", "Solver iterations per frame", "iterations"),
    ];
    let mut names = Vec::new();
    for (s, (name, title, y)) in series.iter().zip(frames) {
        // Flicker spans decades (a still frame's 1e-6 against a cut's
        // 1e-1): on a log axis where every value is positive.
        let y_log = name == "flicker" && s.iter().flat_map(|s| &s.points).any(|p| p.1 > 0.0);
        if s.iter().all(|s| s.points.is_empty()) {
            continue;
        }
        let svg = format!("{stem}-{name}.svg");
        plot::line_plots(
            &dir.join(&svg),
            &dir.join(format!("{stem}-{name}.png")),
            s,
            &plot::Frame {
                title,
                x_desc: "frame",
                y_desc: y,
                y_range: None,
                y_log,
            },
        )?;
        names.push(svg);
    }
    Ok(names)
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

fn write_html(dir: &Path, report: &SequenceReport) -> Result<()> {
    let plots = write_plots(dir, "sequence", &series(report, ""))?;
    let s = &report.summary;
    let mut html = format!(
        "<h1>Sequence: {} of {} frames finished</h1><p>Mode {:?}, temporal weight {}, {} iterations in all",
        s.finished, s.frames, report.mode, report.temporal_weight, s.iterations
    );
    if let Some(saved) = &s.iterations_saved {
        html.push_str(&format!(
            "; warm starts saved {} of {} cold-start iterations ({:.1} %) over {} frames",
            saved.saved,
            saved.cold_iterations,
            100.0 * saved.saved_fraction,
            saved.frames
        ));
    }
    html.push_str(&format!(". Mean J {:.5} Np&sup2;", s.objective_mean_np2));
    match (
        s.flicker_rms_mean_np,
        s.flicker_rms_max_np,
        s.flicker_p99_max_np,
    ) {
        (Some(mean), Some(max), Some(p99)) => html.push_str(&format!(
            "; flicker RMS mean {mean:.3e}, max {max:.3e} Np; p99 max {p99:.3e} Np, over {} frames",
            s.flicker_frames
        )),
        _ => html.push_str("; no frame's flicker measured"),
    }
    if let (Some(m), Some(x)) = (
        s.flicker_along_motion_rms_mean_np,
        s.flicker_along_motion_rms_max_np,
    ) {
        html.push_str(&format!(
            "; along the motion, flicker RMS mean {m:.3e}, max {x:.3e} Np"
        ));
    }
    html.push_str(".</p>");
    match &s.temporal_effect {
        Some(e) => {
            let verdict = if e.flicker_rms_mean_np < e.flicker_rms_mean_without_np {
                "lowered"
            } else {
                "<strong>raised</strong>"
            };
            html.push_str(&format!(
                "<p>The temporal term (W = {}) {verdict} the flicker {} on this clip: mean RMS {:.3e} Np against {:.3e} Np without it, lower on {} of {} frames, for a mean J of {:.5} Np&sup2; against {:.5} Np&sup2; ({:+.1} %).{}</p>",
                report.temporal_weight,
                e.flicker_measure,
                e.flicker_rms_mean_np,
                e.flicker_rms_mean_without_np,
                e.lowered_on,
                e.frames,
                e.objective_mean_np2,
                e.objective_mean_without_np2,
                100.0 * (e.objective_mean_np2 / e.objective_mean_without_np2 - 1.0),
                if e.flicker_rms_mean_np < e.flicker_rms_mean_without_np {
                    ""
                } else {
                    " This weight does not help here: a smaller one, or none, flickers less."
                }
            ));
        }
        None if report.temporal_weight > 0.0 => html.push_str(
            "<p>What the temporal term changed was not measured: <code>--temporal-baseline</code> solves each frame without it too and reports the flicker and J of both.</p>",
        ),
        None => {}
    }
    if let (Some(e), Some(t), Some(p)) = (s.energy_ws, s.shown_for_s, s.mean_power_w) {
        html.push_str(&format!(
            "<p>LED energy: {e:.4} Ws over the {t:.3} s the finished frames are shown for ({:.3} frames a second), a mean power of {p:.3} W.</p>",
            s.finished as f64 / t
        ));
    }
    if !report.missing.is_empty() {
        html.push_str(&format!("<p>Missing frames: {:?}</p>", report.missing));
    }
    if !s.unplanned_cold_starts.is_empty() {
        html.push_str(&format!(
            "<p>Frames that started cold because their previous frame was not finished: {:?}</p>",
            s.unplanned_cold_starts
        ));
    }
    html.push_str(&images(&plots));
    html.push_str(
        "<table><tr><th>frame</th><th>start</th><th>motion (px)</th><th>iterations</th><th>cold</th><th>J</th>\
         <th>temporal term</th><th>flicker RMS</th><th>along motion</th><th>flicker p99</th><th>static</th><th>LED power (W)</th><th>energy (Ws)</th></tr>",
    );
    for f in &report.frames {
        let from = match f.started_from {
            Some(crate::solver::StartFrom::Cold) => " (from the cold start)",
            Some(crate::solver::StartFrom::Blend) => " (blended with the cold start)",
            Some(crate::solver::StartFrom::Unshifted) => " (from the previous frame, unshifted)",
            _ => "",
        };
        html.push_str(&format!(
            "<tr><td>{}</td><td style=\"text-align:left\">{}{from}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.5}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            f.frame,
            f.start.note,
            f.motion_px
                .map_or("-".into(), |u| format!("{:.2}, {:.2}", u[0], u[1])),
            match f.fill_iterations {
                Some(e) => format!("{} + {e:.1}", f.iterations),
                None => f.iterations.to_string(),
            },
            f.cold_iterations.map_or("-".into(), |c| c.to_string()),
            f.objective_np2,
            fmt_opt(f.temporal_term_np2, 6),
            f.flicker.map_or("-".into(), |c| format!("{:.3e}", c.rms_np)),
            f.flicker_along_motion
                .map_or("-".into(), |c| format!("{:.3e}", c.rms_np)),
            f.flicker.map_or("-".into(), |c| format!("{:.3e}", c.p99_np)),
            fmt_opt(f.static_fraction, 3),
            fmt_opt(f.led_power_w, 3),
            f.energy_ws.map_or("-".into(), |e| format!("{e:.4e}")),
        ));
    }
    html.push_str("</table>");
    write_page(&dir.join("sequence.html"), "l3d-hdr sequence", &html)
}

/// `<img>` elements for the plots `svgs`.
pub(crate) fn images(svgs: &[String]) -> String {
    svgs.iter()
        .map(|p| format!("<img src=\"{p}\" alt=\"{p}\">"))
        .collect()
}

/// Write an HTML page of the sequence reports' style: `body` under the
/// title `title`, through a temporary name.
pub(crate) fn write_page(path: &Path, title: &str, body: &str) -> Result<()> {
    let html = format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>{title}</title>\
         <style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}img{{max-width:48%}}</style>\
         </head><body>{body}</body></html>\n"
    );
    write::atomic_write(path, |f| {
        use std::io::Write;
        f.write_all(html.as_bytes()).map_err(|e| Error::io(path, e))
    })
}
