//! `compare-sequence`: a sequence decomposed in both modes (the optimum
//! with its warm starts and temporal term, the heuristic with its
//! low-pass), and `J` and flicker per frame of each, side by side.

use super::energy::{self, ClipEnergy};
use super::merge::{self, SequenceReport};
use super::{SequenceConfig, SequenceProgress};
use crate::error::{Error, Result};
use crate::io::write;
use crate::solver::Mode;
use serde::{Deserialize, Serialize};

/// What a `compare-sequence` run is asked to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompareSequenceConfig {
    /// The sequence, run in both modes.
    pub sequence: SequenceConfig,
    /// LED displays: also find, per frame, the least power at which the
    /// optimum matches the heuristic frame's quality, and the clip's
    /// energy at equal quality ([`super::energy`]).
    #[serde(default)]
    pub equal_quality: bool,
}

/// `compare-sequence.json`: each mode's sequence report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceComparison {
    pub tomographic: SequenceReport,
    pub heuristic: SequenceReport,
    /// The clip's energy at equal quality, where asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equal_quality: Option<ClipEnergy>,
}

/// Progress of a `compare-sequence` run.
#[derive(Debug, Clone)]
pub enum CompareSequenceProgress {
    /// A frame of one mode's sequence.
    Sequence(Mode, SequenceProgress),
    /// The equal-quality search: `done` of `total` frames.
    EqualQuality { done: usize, total: usize },
}

/// Run `cfg` in both modes, into `tomographic/` and `heuristic/` under
/// its output folder, and write `compare-sequence.json`,
/// `compare-sequence.html` and its plots there.
pub fn run(
    config: &CompareSequenceConfig,
    progress: &mut dyn FnMut(CompareSequenceProgress),
) -> Result<SequenceComparison> {
    let cfg = &config.sequence;
    if config.equal_quality && cfg.job.display.resolve(&cfg.job.overrides)?.led.is_none() {
        return Err(Error::param(
            "--equal-quality needs a display with an LED backlight",
        ));
    }
    if cfg.chunk.count != 1 {
        return Err(Error::param(
            "compare-sequence runs whole sequences; run chunks with decompose-sequence",
        ));
    }
    let mut reports = Vec::new();
    for mode in [Mode::Tomographic, Mode::Heuristic] {
        let mut c = cfg.clone();
        c.job.mode = mode;
        c.output_dir = cfg.output_dir.join(match mode {
            Mode::Tomographic => "tomographic",
            Mode::Heuristic => "heuristic",
        });
        super::run(&c, &mut |p| {
            progress(CompareSequenceProgress::Sequence(mode, p))
        })?;
        reports.push(merge::merge(&c.output_dir)?);
    }
    let heuristic = reports.pop().expect("two modes");
    let tomographic = reports.pop().expect("two modes");
    let equal_quality = if config.equal_quality {
        Some(energy::equal_quality(
            cfg,
            &cfg.output_dir.join("heuristic"),
            &mut |done, total| progress(CompareSequenceProgress::EqualQuality { done, total }),
        )?)
    } else {
        None
    };
    let out = SequenceComparison {
        tomographic,
        heuristic,
        equal_quality,
    };
    let dir = &cfg.output_dir;
    write::write_json(&dir.join("compare-sequence.json"), &out)?;
    let [mut j, mut f, mut it] = merge::series(&out.tomographic, "tomographic");
    let [j2, f2, it2] = merge::series(&out.heuristic, "heuristic");
    j.extend(j2);
    f.extend(f2);
    it.extend(
        it2.into_iter()
            .filter(|s| !s.points.iter().all(|p| p.1 == 0.0)),
    );
    let plots = merge::write_plots(dir, "compare-sequence", &[j, f, it])?;
    let mut html = String::from(
        "<h1>Optimum and heuristic over a sequence</h1><table>\
         <tr><th>mode</th><th>frames</th><th>mean J (Np&sup2;)</th><th>flicker RMS mean (Np)</th>\
         <th>flicker RMS max</th><th>flicker p99 max</th><th>iterations</th><th>saved by warm starts</th>\
         <th>LED energy (Ws)</th><th>mean LED power (W)</th></tr>",
    );
    for (name, r) in [
        ("tomographic", &out.tomographic),
        ("heuristic", &out.heuristic),
    ] {
        let s = &r.summary;
        html.push_str(&format!(
            "<tr><td>{name}</td><td>{}</td><td>{:.5}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            s.finished,
            s.objective_mean_np2,
            s.flicker_rms_mean_np.map_or("-".into(), |v| format!("{v:.2e}")),
            s.flicker_rms_max_np.map_or("-".into(), |v| format!("{v:.2e}")),
            s.flicker_p99_max_np.map_or("-".into(), |v| format!("{v:.2e}")),
            s.iterations,
            s.iterations_saved.as_ref().map_or("-".into(), |x| format!(
                "{} of {} ({:.1} %)",
                x.saved,
                x.cold_iterations,
                100.0 * x.saved_fraction
            )),
            s.energy_ws.map_or("-".into(), |e| format!("{e:.4}")),
            s.mean_power_w.map_or("-".into(), |p| format!("{p:.3}")),
        ));
    }
    html.push_str("</table>");
    if let Some(e) = &out.equal_quality {
        html.push_str(&format!(
            "<h2>Energy at equal quality</h2><p>Per frame, the least LED power at which the optimum's J is at most the heuristic frame's (as it was written, low-pass included): \
             {:.4} Ws over the clip against the heuristic's {:.4} Ws at {} frames a second, a saving of {:.1} % ({} of {} frames matched).</p>\
             <table><tr><th>frame</th><th>heuristic power (W)</th><th>heuristic J (Np&sup2;)</th><th>heuristic PU21-PSNR (dB)</th><th>optimum's power at equal quality (W)</th><th>its J (Np&sup2;)</th><th>search</th><th>solves</th><th>iterations</th><th>time (s)</th></tr>",
            e.equal_quality_energy_ws,
            e.heuristic_energy_ws,
            e.frame_rate_hz,
            100.0 * e.saving_fraction,
            e.matched,
            e.frames.len()
        ));
        for f in &e.frames {
            html.push_str(&format!(
                "<tr><td>{}</td><td>{:.4}</td><td>{:.4e}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2}</td></tr>",
                f.frame,
                f.heuristic_power_w,
                f.heuristic_objective_np2,
                f.heuristic_pu21_psnr_peak256_db,
                f.equal_quality_power_w.map_or("-".into(), |p| format!("{p:.4}")),
                f.equal_quality_objective_np2.map_or("-".into(), |q| format!("{q:.4e}")),
                f.status,
                f.solves,
                f.iterations,
                f.time_s
            ));
        }
        html.push_str("</table>");
    }
    html.push_str(&merge::images(&plots));
    html.push_str(
        "<p>Per-frame detail: <a href=\"tomographic/sequence.html\">tomographic</a>, \
         <a href=\"heuristic/sequence.html\">heuristic</a>.</p>",
    );
    merge::write_page(
        &dir.join("compare-sequence.html"),
        "l3d-hdr compare-sequence",
        &html,
    )?;
    Ok(out)
}
