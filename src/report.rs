//! `report.json`: everything needed to rerun a decomposition and judge it.

use crate::colour::ColourSummary;
use crate::display::DisplayFile;
use crate::io::InputInfo;
use crate::simulate::ConeMetrics;
use crate::solver::SolveInfo;
use crate::target::PeakRule;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Version of the report layout.
pub const REPORT_VERSION: u32 = 1;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ToolInfo {
    pub name: String,
    pub version: String,
    pub opencolorio_version: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InputSummary {
    pub path: PathBuf,
    /// Size as read.
    pub width: usize,
    pub height: usize,
    /// Box-downsampling factor applied before the solve.
    pub downsample: usize,
    /// Size solved.
    pub solved_width: usize,
    pub solved_height: usize,
    #[serde(flatten)]
    pub info: InputInfo,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TargetSummary {
    pub peak_rule: PeakRule,
    /// Reference peak in input units.
    pub reference_peak: f64,
    /// Input units -> display cd/m^2.
    pub scale: f64,
    pub display_peak_cd_m2: f64,
    pub display_black_cd_m2: f64,
    pub dynamic_range: f64,
    /// Fraction of luminance pixels clipped at black / at peak.
    pub clipped_low_fraction: f64,
    pub clipped_high_fraction: f64,
    /// The clipping error of the chosen scale (nepers^2 per pixel with
    /// `Y > 0`): the part of the log error no layers can recover, beside
    /// the objective.
    #[serde(default)]
    pub clipping_error_np2: f64,
    /// Fraction of pixels with `Y = 0`, black at any scale.
    #[serde(default)]
    pub zero_fraction: f64,
    /// Per channel (R, G, B) clipped fractions.
    pub channel_clipped_low_fraction: [f64; 3],
    pub channel_clipped_high_fraction: [f64; 3],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub report_version: u32,
    pub tool: ToolInfo,
    /// The run's full configuration (rerun with `--config report.json`'s
    /// `config` section or by the same flags).
    pub config: crate::config::DecomposeConfig,
    /// The effective display, as a loadable display file.
    pub display: DisplayFile,
    pub input: InputSummary,
    pub colour: ColourSummary,
    pub target: TargetSummary,
    pub solver_method: String,
    /// The LED backlight's solution, for LED displays.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backlight: Option<BacklightReport>,
    pub solver: SolveInfo,
    /// `J` at the solution (nepers^2), docs/model.md "Objective"; a
    /// sequence's temporal term is not in it (it is in `solver.objective`,
    /// the objective solved).
    pub objective: f64,
    /// Infinity norm of the projected gradient (nepers).
    pub optimality: f64,
    pub metrics: ConeMetrics,
    /// How the 8-bit previews (`view-*.png`, `layer-K-preview.png`) were
    /// made; absent when none were written (`--no-previews`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub previews: Option<crate::preview::PreviewReport>,
    /// Wall time per stage, seconds.
    pub timings_s: BTreeMap<String, f64>,
    pub total_time_s: f64,
    /// Files written, relative to the output folder.
    pub outputs: Vec<String>,
    /// A sequence frame's link to its sequence: start, temporal term and
    /// stability figures (`l3d-hdr decompose-sequence`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequence: Option<crate::sequence::FrameRecord>,
}

/// What an LED backlight did in one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BacklightReport {
    pub leds: usize,
    /// Nominal full white `B`, cd/m^2.
    pub full_white_cd_m2: f64,
    /// Electrical power of the solution, W.
    pub power_w: f64,
    /// Power with every LED at full output, W.
    pub full_power_w: f64,
    pub power_cap_w: Option<f64>,
    pub level_min: f64,
    pub level_mean: f64,
    pub level_max: f64,
    /// Backlight luminance over the image, cd/m^2.
    pub field_min_cd_m2: f64,
    pub field_max_cd_m2: f64,
}
