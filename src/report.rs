//! `report.json`: everything needed to rerun a decomposition and judge it.

use crate::colour::ColourSummary;
use crate::display::DisplayFile;
use crate::io::InputInfo;
use crate::simulate::ConeMetrics;
use crate::solver::{Mode, SolveInfo};
use crate::target::{percentile_in_place, PeakRule};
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
    /// The cone's error; absent on a sequence frame whose cone was not
    /// simulated (`--views-every`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<ConeMetrics>,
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
    pub sequence: Option<FrameRecord>,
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

// The records a sequence frame's report carries (its `sequence` section),
// kept here with the report so that the jobs that write them and the
// merge that reads them share one definition below both.

/// How a frame's solve began.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameStart {
    /// From the previous frame's solution.
    pub warm: bool,
    /// The frame continued from (warm start, temporal term or low-pass).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub continued_from: Option<u64>,
    /// Why, in words.
    pub note: String,
}

/// What a sequence frame's `report.json` adds (its `sequence` section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// The job's key ([`crate::sequence::job_key`]): frames of one job carry the same.
    pub job_key: String,
    pub frame: u64,
    /// Position in the sequence (0: the range's first frame).
    pub index: usize,
    pub keyframe: bool,
    pub start: FrameStart,
    pub mode: Mode,
    pub iterations: usize,
    /// Whether the solve met its stop rule (a heuristic, which has none,
    /// counts as met).
    #[serde(default = "met")]
    pub converged: bool,
    /// The same frame's iterations from a cold start, where measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_iterations: Option<usize>,
    /// The same frame solved without the temporal term, where measured
    /// (`--temporal-baseline`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub without_temporal: Option<WithoutTemporal>,
    /// `J` without the temporal term, nepers^2.
    pub objective_np2: f64,
    /// The temporal term's value (its `W` below), where there was one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_term_np2: Option<f64>,
    pub temporal_weight: f64,
    /// The input luminance mapped to the display peak, held for the
    /// whole sequence.
    pub reference_peak: f64,
    /// Change from the previous frame, where there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability: Option<Stability>,
    /// Whether the cone was simulated on this frame: the report's
    /// `metrics`, the views, the previews and `stability` (on every
    /// `--views-every`-th frame).
    #[serde(default = "met")]
    pub views_simulated: bool,
    /// The LED levels, exactly (the next frame continues from them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_levels: Option<Vec<f64>>,
    /// Frames per second the sequence is shown at.
    #[serde(default = "default_frame_rate_hz")]
    pub frame_rate_hz: f64,
}

fn met() -> bool {
    true
}

/// The frame rate a sequence is shown at unless told: 24 frames a second.
pub const DEFAULT_FRAME_RATE_HZ: f64 = 24.0;

fn default_frame_rate_hz() -> f64 {
    DEFAULT_FRAME_RATE_HZ
}

/// RMS and 99th percentile of `|change|`, nepers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Change {
    pub rms_np: f64,
    pub p99_np: f64,
    /// How many values were measured.
    pub count: usize,
}

impl Change {
    /// Of the values `d` (signed changes); zeros when there are none.
    pub fn of(mut d: Vec<f64>) -> Self {
        if d.is_empty() {
            return Self {
                rms_np: 0.0,
                p99_np: 0.0,
                count: 0,
            };
        }
        let n = d.len();
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        d.iter_mut().for_each(|v| *v = v.abs());
        Self {
            rms_np: rms,
            p99_np: percentile_in_place(&mut d, 99.0),
            count: n,
        }
    }
}

/// One frame's change from the previous frame, over the static region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stability {
    /// Fraction of pixels in the static region.
    pub static_fraction: f64,
    /// The mask's radius around target changes, pixels.
    pub static_radius_px: usize,
    /// Per plane behind the front (rear layers, then any backlight
    /// plane): the change of its absorbance.
    pub planes: Vec<Change>,
    /// The change of the LEDs' log levels `ln u`, over the LEDs whose
    /// centre lies in the static region (LED displays).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub led_levels: Option<Change>,
    /// Flicker: the change of the light each view shows, `sum_k a_k`
    /// sampled along the view's rays, over every view of the cone and
    /// every static pixel (nepers; 0.01 is a 1 % luminance step).
    pub flicker: Change,
    /// The same figures along the motion the frame followed: the previous
    /// frame's target, planes and LED levels carried along it first, and
    /// the static region that of the carried target, within the pixels
    /// the previous frame showed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub along_motion: Option<Box<Stability>>,
}

/// A sequence frame solved without its temporal term, from the same
/// start ([`FrameRecord::without_temporal`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WithoutTemporal {
    /// Its `J`, nepers^2.
    pub objective_np2: f64,
    /// Its flicker against the previous frame, per pixel and along the
    /// motion ([`Stability`]).
    pub flicker: Change,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flicker_along_motion: Option<Change>,
}

/// FNV-1a (64 bits) of `text`, as 16 hex digits: the key under which a
/// resumable job records a finished piece of work.
pub fn fnv1a_64_hex(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// A record a resumable job wrote (a finished cell or frame), or `None`
/// where it is missing or unreadable (then the work is done again).
pub fn read_record<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The file name of `path`, with every character but ASCII letters,
/// digits, `-` and `_` replaced by `_`: a part of a record's file name.
pub fn file_stem_safe(path: &std::path::Path) -> String {
    path.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
