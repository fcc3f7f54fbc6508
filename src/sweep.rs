//! `l3d-hdr design-sweep`: one display parameter over a set of images, in
//! both modes; the HDR counterpart of the paper's Fig. 9.
//!
//! Every (image, value) pair is a full run: the display is resolved with
//! the value applied, the target is rebuilt for that display's range
//! (docs/model.md "Target"), then both modes solve it and are scored over the
//! cone with [`crate::metrics::cone_stats`]. Writes `sweep.csv`,
//! `sweep.json` and `sweep.svg`/`sweep.png` (PSNR of log10 luminance over
//! the cone against the parameter, one line per mode and image, or per
//! mode averaged over the images when there are more than four; a PSNR
//! above [`EXACT_DB`], a reproduction exact to rounding, is drawn on the
//! plot's top edge in a series of its own, labelled "exact (>150 dB)").

use crate::config::DecomposeConfig;
use crate::display::{Display, DisplayOverrides};
use crate::error::{Error, Result};
use crate::io::write;
use crate::metrics::{self, ErrorStats};
use crate::model::Geometry;
use crate::pipeline::{self, Progress};
use crate::plot::{self, Frame, Series};
use crate::projector::{NormalOperator, Projector};
use crate::solver::{self, Mode};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// The display parameter a sweep varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepParam {
    /// Number of layers (whole numbers >= 1).
    Layers,
    /// Uniform gap between layers, mm.
    Gap,
    /// LED pitch, mm (LED displays).
    LedPitch,
    /// PSF width, mm: Gaussian sigma or Lambertian height (LED displays).
    PsfWidth,
    /// Contrast of every layer (t_max kept).
    Contrast,
    /// Display thickness, front layer to rearmost, mm: the layers evenly
    /// spaced over it (light fields, and images on displays of two or more
    /// layers).
    Thickness,
}

impl SweepParam {
    /// Axis label with units.
    pub fn label(&self) -> &'static str {
        match self {
            SweepParam::Layers => "layers",
            SweepParam::Gap => "layer gap (mm)",
            SweepParam::LedPitch => "LED pitch (mm)",
            SweepParam::PsfWidth => "PSF width (mm)",
            SweepParam::Contrast => "layer contrast (t_max / t_min)",
            SweepParam::Thickness => "display thickness (mm)",
        }
    }

    /// `base` with `value` applied, on a display of `layers` layers.
    pub fn apply(
        &self,
        base: &DisplayOverrides,
        layers: usize,
        value: f64,
    ) -> Result<DisplayOverrides> {
        let mut ov = base.clone();
        match self {
            SweepParam::Layers => {
                if !(value >= 1.0 && value.fract() == 0.0 && value <= 16.0) {
                    return Err(Error::param(format!(
                        "layer counts must be whole numbers from 1 to 16, got {value}"
                    )));
                }
                ov.layers = Some(value as usize);
            }
            SweepParam::Gap => ov.gap_mm = Some(value),
            SweepParam::LedPitch => ov.led_pitch_mm = Some(value),
            SweepParam::PsfWidth => ov.psf_width_mm = Some(value),
            SweepParam::Contrast => ov.contrast = Some(value),
            SweepParam::Thickness => {
                if layers < 2 {
                    return Err(Error::param(
                        "a thickness sweep needs a display of two or more layers",
                    ));
                }
                if !(value.is_finite() && value > 0.0) {
                    return Err(Error::param(format!(
                        "display thicknesses must be > 0 mm, got {value}"
                    )));
                }
                ov.gap_mm = Some(value / (layers - 1) as f64);
            }
        }
        Ok(ov)
    }
}

/// `design-sweep` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepConfig {
    pub images: Vec<PathBuf>,
    pub param: SweepParam,
    pub values: Vec<f64>,
    /// Display, overrides, colour, peak, solver, downsampling, output
    /// folder (its `input` is set per image).
    pub job: DecomposeConfig,
    /// Error threshold, log10 units (as in `compare`).
    pub threshold_log10: f64,
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
    pub image: String,
    pub value: f64,
    pub mode: Mode,
    pub objective: f64,
    pub optimality: f64,
    pub led_optimality: Option<f64>,
    /// Whether the solve met its stop rule; `None` for the heuristic,
    /// which has no notion of convergence.
    pub converged: Option<bool>,
    #[serde(flatten)]
    pub cone: ErrorStats,
    pub power_w: Option<f64>,
    pub time_s: f64,
    /// Solver iterations (0 for the heuristic).
    #[serde(default)]
    pub iterations: usize,
}

/// `sweep.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepReport {
    pub tool_version: String,
    pub config: SweepConfig,
    /// The display at each value, as loadable display files.
    pub displays: Vec<crate::display::DisplayFile>,
    pub rows: Vec<SweepRow>,
    pub timings_s: BTreeMap<String, f64>,
    pub outputs: Vec<String>,
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Tomographic => "tomographic",
        Mode::Heuristic => "heuristic",
    }
}

/// A PSNR above this (dB) is a reproduction exact to rounding.
pub const EXACT_DB: f64 = 150.0;

/// The label of the plot's series of exact points.
pub const EXACT_LABEL: &str = "exact (>150 dB), on the top edge";

/// Move the exact points (PSNR above [`EXACT_DB`]) of `series` into one
/// series of their own, labelled [`EXACT_LABEL`] and the series they come
/// from, drawn on the top edge of a y range fitted to the other points.
/// Returns the series and that range (`None`: no exact point, the plot
/// fits itself).
fn exact_on_top_edge(series: Vec<Series>) -> (Vec<Series>, Option<(f64, f64)>) {
    let exact = |p: &(f64, f64)| p.1 > EXACT_DB;
    if !series.iter().flat_map(|s| &s.points).any(exact) {
        return (series, None);
    }
    let rest = || {
        series
            .iter()
            .flat_map(|s| &s.points)
            .filter(|p| !exact(p) && p.1.is_finite())
            .map(|p| p.1)
    };
    let (lo, hi) = (
        rest().fold(f64::INFINITY, f64::min),
        rest().fold(f64::NEG_INFINITY, f64::max),
    );
    let (lo, hi) = if lo.is_finite() {
        (lo, hi)
    } else {
        (0.0, EXACT_DB)
    };
    let pad = 0.05 * (hi - lo).max(1.0);
    let top = hi + 2.0 * pad;
    let mut out = Vec::with_capacity(series.len() + 1);
    let mut from = Vec::new();
    let mut edge: Vec<(f64, f64)> = Vec::new();
    for s in series {
        let (on_top, kept): (Vec<_>, Vec<_>) =
            s.points.into_iter().partition(|p: &(f64, f64)| exact(p));
        if !on_top.is_empty() {
            from.push(s.label.clone());
            for (x, _) in on_top {
                if !edge.iter().any(|e| e.0 == x) {
                    edge.push((x, top));
                }
            }
        }
        out.push(Series {
            label: s.label,
            points: kept,
        });
    }
    edge.sort_by(|a, b| a.0.total_cmp(&b.0));
    out.push(Series {
        label: format!("{EXACT_LABEL}: {}", from.join(", ")),
        points: edge,
    });
    (out, Some((lo - pad, top + pad)))
}

/// Run the sweep. Every display and image is checked before the output
/// folder is touched; `progress` gets `(done, total)` runs.
pub fn run(cfg: &SweepConfig, progress: &mut dyn FnMut(usize, usize)) -> Result<SweepReport> {
    if cfg.images.is_empty() {
        return Err(Error::param("design-sweep needs at least one image"));
    }
    if cfg.values.is_empty() {
        return Err(Error::param(
            "design-sweep needs at least one --values entry",
        ));
    }
    if !(cfg.threshold_log10.is_finite() && cfg.threshold_log10 > 0.0) {
        return Err(Error::param(format!(
            "error threshold must be > 0 log10 units, got {}",
            cfg.threshold_log10
        )));
    }
    cfg.job.validate()?;
    // Resolve every display first: a bad value fails before any work.
    let base_layers = cfg.job.display.resolve(&cfg.job.overrides)?.num_layers();
    let displays: Vec<(f64, DisplayOverrides, Display)> = cfg
        .values
        .iter()
        .map(|&v| {
            let ov = cfg.param.apply(&cfg.job.overrides, base_layers, v)?;
            let in_sweep = |e| match e {
                Error::InvalidParameter(m) => {
                    Error::param(format!("{} = {v}: {m}", cfg.param.label()))
                }
                other => other,
            };
            let d = cfg.job.display.resolve(&ov).map_err(in_sweep)?;
            if matches!(cfg.param, SweepParam::Gap | SweepParam::Thickness) {
                ov.check_applies_to(&d).map_err(in_sweep)?;
            }
            Ok((v, ov, d))
        })
        .collect::<Result<_>>()?;
    for img in &cfg.images {
        if !img.is_file() {
            return Err(Error::bad_input(img, "no such file"));
        }
    }
    let _held = write::prepare_output_dir(&cfg.job.output_dir, cfg.job.force)?;

    let total = cfg.images.len() * displays.len() * 2;
    let mut done = 0;
    let mut rows = Vec::with_capacity(total);
    let mut timings = BTreeMap::new();
    for img in &cfg.images {
        for (v, ov, _) in &displays {
            let job = DecomposeConfig {
                input: img.clone(),
                overrides: ov.clone(),
                ..cfg.job.clone()
            };
            let prep = pipeline::prepare(&job, false, &mut |_: Progress| {}, &mut timings)?;
            let d = &prep.display;
            let (w, h) = (prep.img.width, prep.img.height);
            let g = Geometry::new(d, w, h);
            let op = NormalOperator::new(g.clone());
            let proj = Projector::new(g);
            for mode in [Mode::Tomographic, Mode::Heuristic] {
                let t = Instant::now();
                let s = solver::decompose_luminance(
                    d,
                    &op,
                    &prep.tgt.absorbance,
                    mode,
                    &cfg.job.solver,
                    None,
                    &mut |_| {},
                )?;
                let time_s = t.elapsed().as_secs_f64();
                let (cone, _) = metrics::cone_stats(
                    d,
                    &proj,
                    &s.planes(),
                    &prep.tgt.absorbance,
                    cfg.threshold_log10,
                );
                rows.push(SweepRow {
                    image: img.display().to_string(),
                    value: *v,
                    mode,
                    objective: s.info.objective,
                    optimality: s.info.optimality,
                    led_optimality: s.info.led_optimality,
                    converged: (mode == Mode::Tomographic).then_some(s.info.converged),
                    cone,
                    power_w: s.led.as_ref().map(|l| l.power_w),
                    time_s,
                    iterations: s.info.iterations,
                });
                done += 1;
                progress(done, total);
            }
        }
    }

    let dir = &cfg.job.output_dir;
    // CSV.
    let mut csv = String::from("image,param,value,mode,objective,optimality,led_optimality,converged,rms_log_error,psnr_log10_db,pu21_psnr_db,pu21_psnr_display_peak_db,fraction_over_threshold,max_abs_error_log10,power_w,time_s,iterations\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6e}"));
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{},{},{:.8e},{:.3e},{},{},{:.6e},{:.4},{:.4},{:.4},{:.6},{:.5},{},{:.3},{}\n",
            r.image.replace(',', "_"),
            serde_json::to_value(cfg.param)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            r.value,
            mode_name(r.mode),
            r.objective,
            r.optimality,
            opt(r.led_optimality),
            r.converged.map_or("n/a".to_string(), |c| c.to_string()),
            r.cone.rms_log_error,
            r.cone.psnr_log10_db,
            r.cone.pu21_psnr_db,
            r.cone.pu21_psnr_display_peak_db,
            r.cone.fraction_over_threshold,
            r.cone.max_abs_error_log10,
            opt(r.power_w),
            r.time_s,
            r.iterations
        ));
    }
    let csv_path = dir.join("sweep.csv");
    write::atomic_write(&csv_path, |f| {
        use std::io::Write;
        f.write_all(csv.as_bytes())
            .map_err(|e| Error::io(&csv_path, e))
    })?;

    // Plot. A PSNR above EXACT_DB is a reproduction exact to rounding (at
    // zero gap, say); drawn at its value it would flatten every other
    // point, so such points go on the top edge, in series of their own.
    let per_image = cfg.images.len() <= 4;
    let mut series = Vec::new();
    for mode in [Mode::Tomographic, Mode::Heuristic] {
        if per_image {
            for img in &cfg.images {
                let name = img.display().to_string();
                let file = img
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_else(|| name.clone());
                series.push(Series {
                    label: format!("{} ({file})", mode_name(mode)),
                    points: rows
                        .iter()
                        .filter(|r| r.mode == mode && r.image == name)
                        .map(|r| (r.value, r.cone.psnr_log10_db))
                        .collect(),
                });
            }
        } else {
            series.push(Series {
                label: format!("{} (mean of {} images)", mode_name(mode), cfg.images.len()),
                points: cfg
                    .values
                    .iter()
                    .map(|&v| {
                        let sel: Vec<f64> = rows
                            .iter()
                            .filter(|r| r.mode == mode && r.value == v)
                            .map(|r| r.cone.psnr_log10_db)
                            .collect();
                        (v, sel.iter().sum::<f64>() / sel.len() as f64)
                    })
                    .collect(),
            });
        }
    }
    let (series, y_range) = exact_on_top_edge(series);
    let title = format!(
        "{}: PSNR over the cone against {}",
        displays[0].2.name,
        cfg.param.label()
    );
    plot::line_plots(
        &dir.join("sweep.svg"),
        &dir.join("sweep.png"),
        &series,
        &Frame {
            title: &title,
            x_desc: cfg.param.label(),
            y_desc: "PSNR of log10 luminance over the cone (dB)",
            y_range,
            y_log: false,
        },
    )?;
    let report = SweepReport {
        tool_version: crate::VERSION.into(),
        config: cfg.clone(),
        displays: displays.iter().map(|(_, _, d)| d.to_file()).collect(),
        rows,
        timings_s: timings,
        outputs: ["sweep.csv", "sweep.svg", "sweep.png", "sweep.json"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    write::write_json(&dir.join("sweep.json"), &report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thickness spreads the display's layers evenly over it: the gap is
    /// `h / (N - 1)`, and the rearmost layer lands at `h`.
    #[test]
    fn a_thickness_spaces_the_layers_evenly() {
        let base = DisplayOverrides::default();
        let ov = SweepParam::Thickness.apply(&base, 5, 10.0).unwrap();
        assert_eq!(ov.gap_mm, Some(2.5));
        let d = crate::config::DisplaySource::Preset("paper-lf-5".into())
            .resolve(&ov)
            .unwrap();
        assert_eq!(d.layers.last().unwrap().depth_mm, 10.0);
        assert!(SweepParam::Thickness.apply(&base, 1, 10.0).is_err());
        assert!(SweepParam::Thickness.apply(&base, 3, 0.0).is_err());
    }
}
