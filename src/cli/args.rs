//! Command-line arguments: clap structs, one per subcommand, and their
//! conversion into the library's config structs.

use clap::{Args, Parser, Subcommand};
use l3d_hdr::colour::ColourSettings;
use l3d_hdr::display::DisplayOverrides;
use l3d_hdr::PeakRule;
use l3d_hdr::SampleRule;
use l3d_hdr::SolverParams;
use l3d_hdr::{DecomposeConfig, DisplaySource};
use std::path::PathBuf;

/// A command-line mirror of a library enum, so that the library does not
/// depend on clap: the same variants, converted with `From`.
macro_rules! cli_enum {
    ($(#[$doc:meta])* $cli:ident => $lib:path { $($(#[$vdoc:meta])* $v:ident),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
        pub(crate) enum $cli { $($(#[$vdoc])* $v),* }
        impl From<$cli> for $lib {
            fn from(c: $cli) -> Self {
                match c { $($cli::$v => <$lib>::$v),* }
            }
        }
    };
}

cli_enum!(CliSweepParam => l3d_hdr::sweep::SweepParam {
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
    /// Display thickness, front layer to rearmost, mm, the layers evenly
    /// spaced over it.
    Thickness,
    /// Distance of the LEDs' emitting plane behind the rearmost layer, mm
    /// (LED displays).
    LedDistance,
    /// The LEDs' total power cap, W (LED displays).
    PowerCap,
});
cli_enum!(CliMethod => l3d_hdr::Method {
    /// FISTA with adaptive restart.
    Fista,
    /// Projected L-BFGS.
    Lbfgs,
});
cli_enum!(CliMetric => l3d_hdr::StepMetric {
    /// The pixels' 2x2 rear blocks for three layers, the front-aware
    /// diagonal for two close layers, row sums otherwise.
    Blocks,
    /// Each rear pixel's own row sum of the rear Hessian.
    RowSums,
});
cli_enum!(CliPrecision => l3d_hdr::Precision {
    /// f32 products until their estimates meet the stop, then f64 to prove it.
    Mixed,
    /// f64 products in every sweep.
    Double,
});
cli_enum!(CliMode => l3d_hdr::Mode {
    /// The optimum of the tomographic objective.
    Tomographic,
    /// The Seetzen-style heuristic.
    Heuristic,
});
cli_enum!(CliCompression => l3d_hdr::ExrCompression {
    /// Uncompressed.
    None,
    /// Run-length.
    Rle,
    /// zlib, one scanline per block.
    Zips,
    /// zlib, 16 scanlines per block.
    Zip,
    /// Wavelet and Huffman, 32 scanlines per block.
    Piz,
});

#[derive(Parser)]
#[command(
    name = "l3d-hdr",
    version,
    about = "Layer decomposition for stacked-attenuator HDR displays (Layered 3D, 2D HDR mode)"
)]
pub(crate) struct Cli {
    /// Print only errors.
    #[arg(short, long, global = true)]
    pub(crate) quiet: bool,
    /// More detail (-v: info, -vv: debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub(crate) verbose: u8,
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Decompose an HDR image into layer transmittances for a display.
    Decompose(Box<DecomposeArgs>),
    /// List the shipped display presets, or print one as a display file.
    Presets {
        /// Print this preset's display file (TOML), to start a display
        /// file of your own: `l3d-hdr presets NAME > my-display.toml`.
        name: Option<String>,
    },
    /// Read an image (or a display file) as decompose would and print, as
    /// JSON, what it holds and the process's peak memory; solves nothing.
    Inspect {
        /// Image or display file (.toml).
        file: PathBuf,
        /// Memory budget, MiB (default: half the machine's memory).
        #[arg(long, value_name = "MIB")]
        max_memory: Option<u64>,
        /// Print the JSON on one line instead of indented.
        #[arg(long)]
        compact: bool,
    },
    /// MTF report: contrast surviving at each frequency across the cone.
    Mtf(Box<MtfArgs>),
    /// Depth-of-field report: the highest frequency a layered display (and
    /// a parallax barrier or integral-imaging display of the same
    /// thickness) shows on planes at each depth; default display
    /// paper-lf-5.
    Dof(Box<DofArgs>),
    /// Fit a response LUT to step-wedge measurements (CSV).
    Calibrate(CalibrateArgs),
    /// Run both modes on one display and write compare.html and compare.json.
    Compare(Box<CompareArgs>),
    /// Decompose every frame of an image sequence, each continuing from
    /// the previous frame's solution; resumable, and cut into chunks for
    /// a scheduler with --chunk K/N.
    DecomposeSequence(Box<SequenceArgs>),
    /// Decompose raw video frames read from standard input (or a pipe)
    /// into each layer's drive frames, frame after frame, each continuing
    /// from the previous one: the tool between two ffmpeg processes.
    DecomposeStream(Box<StreamArgs>),
    /// Merge a sequence folder's finished frames (from any chunks) into
    /// sequence.json and sequence.html.
    SequenceReport {
        /// The sequence's output folder.
        folder: PathBuf,
    },
    /// Decompose a sequence in both modes and write compare-sequence.html
    /// (J and flicker per frame of each).
    CompareSequence(Box<CompareSequenceArgs>),
    /// Decompose a light field (a folder or pattern of n x n views) into
    /// the layers of a multi-layer 3D display; default display paper-lf-5.
    DecomposeLightfield(Box<LightFieldArgs>),
    /// Render a light field of textured planes and boxes (a scene file,
    /// TOML) as view-IX-IY.exr files; default display paper-lf-5.
    RenderLightfield(Box<RenderArgs>),
    /// Sweep one display parameter over images, in both modes.
    DesignSweep(Box<SweepArgs>),
    /// Response LUT tools.
    Lut {
        #[command(subcommand)]
        command: LutCommand,
    },
}

#[derive(Args)]
pub(crate) struct CompareSequenceArgs {
    #[command(flatten)]
    pub(crate) sequence: SequenceArgs,
    /// LED displays: also find, per frame, the least LED power at which
    /// the optimum's J is at most the heuristic frame's, and the clip's
    /// energy at equal quality.
    #[arg(long)]
    pub(crate) equal_quality: bool,
}

#[derive(Args)]
pub(crate) struct SequenceArgs {
    /// The per-frame job. Its input is a frame pattern (shot.%04d.exr,
    /// shot.####.exr) or a folder of numbered EXR files; its output folder
    /// gets one frame-NNNN folder per frame.
    #[command(flatten)]
    pub(crate) decompose: DecomposeArgs,
    /// Inclusive frame range, e.g. 1001-1048 (default: every frame found).
    #[arg(long, value_name = "FIRST-LAST")]
    pub(crate) frames: Option<String>,
    /// Weight W of the temporal term: W times the mean squared change of
    /// the rear layers' (and LED levels') absorbance from the previous
    /// frame, added to J (docs/model.md). 0: none.
    #[arg(
        long,
        value_name = "W",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub(crate) temporal_weight: f64,
    /// Solve every frame from a cold start (the temporal term still
    /// applies).
    #[arg(long)]
    pub(crate) no_warm_start: bool,
    /// Also solve each continuing frame from a cold start and report the
    /// iterations the warm start saved (the outputs are the warm solve's).
    #[arg(long)]
    pub(crate) cold_baseline: bool,
    /// With --temporal-weight, also solve each continuing frame without
    /// the temporal term and report what the term changed: J and flicker
    /// with and without it (the outputs are the solve with it).
    #[arg(long)]
    pub(crate) temporal_baseline: bool,
    /// The heuristic's first-order temporal low-pass of LED levels and
    /// rear layers, new = previous + ALPHA (raw - previous); 1: none.
    #[arg(long, value_name = "ALPHA", default_value_t = l3d_hdr::sequence::DEFAULT_LOW_PASS, allow_negative_numbers = true)]
    pub(crate) low_pass: f64,
    /// How a continuing frame follows the motion from the previous one:
    /// its warm start, temporal term and low-pass carry the previous
    /// layers and LED levels along a global translation (translation), or
    /// along a translation refined per block (flow), or not at all (none).
    #[arg(long, value_enum, default_value = "flow")]
    pub(crate) motion: Motion,
    /// Start a segment cold every L frames (no warm start, no temporal
    /// term at its first frame); chunks then hold whole segments and are
    /// independent of each other.
    #[arg(long, value_name = "L")]
    pub(crate) keyframe_interval: Option<usize>,
    /// Run chunk K of N (e.g. 3/8) only: a contiguous run of frames.
    #[arg(long, value_name = "K/N")]
    pub(crate) chunk: Option<String>,
    /// Frames per second at which the display shows the sequence: each
    /// frame's LED energy is its power over this rate.
    #[arg(long, value_name = "HZ", default_value_t = l3d_hdr::sequence::DEFAULT_FRAME_RATE_HZ, allow_negative_numbers = true)]
    pub(crate) frame_rate: f64,
    /// Simulate the cone (its error and the flicker figures) and write the
    /// views and previews on every K-th frame only (0, K, 2K, ... of the
    /// range); the others write the layers, their drive images, any LED
    /// outputs and the report.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub(crate) views_every: usize,
}

impl SequenceArgs {
    pub(crate) fn config(&self) -> Result<l3d_hdr::sequence::SequenceConfig, l3d_hdr::Error> {
        use l3d_hdr::sequence::{frames::Chunk, SequenceConfig};
        let job = self.decompose.config();
        let mut cfg = SequenceConfig::new(job.input.clone(), job.output_dir.clone(), job);
        cfg.force = self.decompose.job.force;
        cfg.frames = match &self.frames {
            None => None,
            Some(r) => {
                let bad = || {
                    l3d_hdr::Error::param(format!(
                        "--frames must be FIRST-LAST (e.g. 1001-1048), got '{r}'"
                    ))
                };
                let (a, b) = r.split_once('-').ok_or_else(bad)?;
                Some((
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                ))
            }
        };
        cfg.temporal_weight = self.temporal_weight;
        cfg.warm_start = !self.no_warm_start;
        cfg.cold_baseline = self.cold_baseline;
        cfg.temporal_baseline = self.temporal_baseline;
        cfg.low_pass = self.low_pass;
        cfg.frame_rate_hz = self.frame_rate;
        cfg.views_every = self.views_every;
        cfg.keyframe_interval = self.keyframe_interval;
        cfg.motion = self.motion.into();
        if let Some(c) = &self.chunk {
            cfg.chunk = Chunk::parse(c)?;
        }
        Ok(cfg)
    }
}

#[derive(Args)]
pub(crate) struct StreamArgs {
    /// Frame size in pixels, WxH (e.g. 1920x1080).
    #[arg(long, value_name = "WxH")]
    pub(crate) size: String,
    /// The input frames' layout, as ffmpeg names it: gbrpf32le (planar
    /// float G, B, R) or rgb48le (packed 16-bit RGB).
    #[arg(long, value_name = "FMT", default_value = "gbrpf32le")]
    pub(crate) pix_fmt: String,
    /// The drive frames' layout (default: the input's).
    #[arg(long, value_name = "FMT")]
    pub(crate) out_pix_fmt: Option<String>,
    /// Read the frames from this file or named pipe instead of standard
    /// input.
    #[arg(long, value_name = "FILE")]
    pub(crate) input: Option<PathBuf>,
    /// Each layer's drive frames go to this file or named pipe; %d is the
    /// layer index (front = 0).
    #[arg(long, value_name = "PATTERN", default_value = "layer-%d.raw")]
    pub(crate) layer_out: String,
    /// LED displays: one text line per frame, the frame index and every
    /// LED's 16-bit drive code, to this file or pipe.
    #[arg(long, value_name = "FILE")]
    pub(crate) led_out: Option<PathBuf>,
    /// One JSON object per frame (iterations, certificate, J, times).
    #[arg(long, value_name = "FILE")]
    pub(crate) report: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    #[command(flatten)]
    pub(crate) shared: SharedArgs,
    /// Decomposition: the tomographic optimum or the Seetzen-style heuristic.
    #[arg(long, value_enum, default_value = "tomographic")]
    pub(crate) mode: CliMode,
    /// Weight W of the temporal term (docs/model.md); 0: none.
    #[arg(
        long,
        value_name = "W",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub(crate) temporal_weight: f64,
    /// Solve every frame from a cold start.
    #[arg(long)]
    pub(crate) no_warm_start: bool,
    /// The heuristic's temporal low-pass, new = previous + ALPHA (raw -
    /// previous); 1: none.
    #[arg(long, value_name = "ALPHA", default_value_t = l3d_hdr::sequence::DEFAULT_LOW_PASS, allow_negative_numbers = true)]
    pub(crate) low_pass: f64,
    /// How a frame follows the motion from the previous one (its warm
    /// start, temporal term and low-pass), as for decompose-sequence.
    #[arg(long, value_enum, default_value = "flow")]
    pub(crate) motion: Motion,
    /// Stop each FISTA solve (stacked displays) after this many
    /// milliseconds; the report gives the certificate reached.
    #[arg(long, value_name = "MS", allow_negative_numbers = true)]
    pub(crate) frame_budget: Option<f64>,
    /// Compute the cone's error and the flicker every K frames (into the
    /// report).
    #[arg(long, value_name = "K")]
    pub(crate) metrics_every: Option<usize>,
    /// The luminance of one input unit after colour conversion, cd/m^2,
    /// for --peak-nits (default: 100 for a PQ input colourspace, whose
    /// linear light has 1.0 = 100 cd/m^2; else 1).
    #[arg(long, value_name = "CD_M2", allow_negative_numbers = true)]
    pub(crate) input_unit_nits: Option<f64>,
    /// Memory budget in MiB (default: half the machine's memory).
    #[arg(long, value_name = "MIB")]
    pub(crate) max_memory: Option<u64>,
}

impl StreamArgs {
    pub(crate) fn config(&self) -> Result<l3d_hdr::stream::StreamConfig, l3d_hdr::Error> {
        use l3d_hdr::stream::{PixFmt, StreamConfig};
        let bad = || {
            l3d_hdr::Error::param(format!(
                "--size must be WxH (e.g. 1920x1080), got '{}'",
                self.size
            ))
        };
        let (w, h) = self.size.split_once('x').ok_or_else(bad)?;
        let (w, h): (usize, usize) = (
            w.trim().parse().map_err(|_| bad())?,
            h.trim().parse().map_err(|_| bad())?,
        );
        let mut job = DecomposeConfig::default();
        job.display = self.display.source();
        job.overrides = self.display.overrides();
        job.colour = self.shared.colour();
        job.peak = self.shared.peak();
        job.solver = self.shared.solver();
        job.mode = self.mode.into();
        job.max_memory_mib = self
            .max_memory
            .unwrap_or_else(l3d_hdr::default_max_memory_mib);
        let mut cfg = StreamConfig::new(w, h, PixFmt::parse(&self.pix_fmt)?, job);
        cfg.out_pix_fmt = self.out_pix_fmt.as_deref().map(PixFmt::parse).transpose()?;
        cfg.input = self.input.clone();
        cfg.layer_out = self.layer_out.clone();
        cfg.led_out = self.led_out.clone();
        cfg.report = self.report.clone();
        cfg.temporal_weight = self.temporal_weight;
        cfg.warm_start = !self.no_warm_start;
        cfg.low_pass = self.low_pass;
        cfg.motion = self.motion.into();
        cfg.frame_budget_ms = self.frame_budget;
        cfg.metrics_every = self.metrics_every;
        cfg.input_unit_cd_m2 = self.input_unit_nits;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[derive(Args)]
pub(crate) struct CompareArgs {
    #[command(flatten)]
    pub(crate) job: JobArgs,
    /// Error threshold for the "pixels over" figure and the halo, log10
    /// units (default log10 1.1 = 0.0414: a 10 % luminance error).
    #[arg(
        long = "threshold-log10",
        value_name = "LOG10",
        allow_negative_numbers = true
    )]
    pub(crate) threshold_log10: Option<f64>,
    /// How far from bright sources the halo is searched, mm.
    #[arg(
        long = "halo-radius",
        value_name = "MM",
        default_value_t = 60.0,
        allow_negative_numbers = true
    )]
    pub(crate) halo_radius_mm: f64,
    /// Top of the error maps' colour scale, log10 units.
    #[arg(
        long = "error-max-log10",
        value_name = "LOG10",
        default_value_t = 0.5,
        allow_negative_numbers = true
    )]
    pub(crate) error_max_log10: f64,
    /// LED displays: points of the quality-power frontier (the optimum at
    /// power caps from a tenth of the heuristic's power up to the
    /// unconstrained optimum's); 0 leaves it out.
    #[arg(long = "frontier-points", value_name = "N", default_value_t = l3d_hdr::compare::DEFAULT_FRONTIER_POINTS)]
    pub(crate) frontier_points: usize,
}

#[derive(Args)]
pub(crate) struct SweepArgs {
    /// Input images (any format decompose reads), or light fields (folders
    /// or printf patterns of views, as decompose-lightfield takes).
    #[arg(required = true)]
    pub(crate) images: Vec<PathBuf>,
    /// The display parameter to vary.
    #[arg(long, value_enum)]
    pub(crate) param: CliSweepParam,
    /// Its values, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        allow_negative_numbers = true
    )]
    pub(crate) values: Vec<f64>,
    /// A second parameter, for a grid of designs (e.g. LED pitch with PSF
    /// width; light fields: layers with thickness).
    #[arg(long, value_enum, requires = "values2")]
    pub(crate) param2: Option<CliSweepParam>,
    /// Its values, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        requires = "param2",
        allow_negative_numbers = true
    )]
    pub(crate) values2: Vec<f64>,
    /// Light fields: start each thickness after a row's first from the
    /// previous thickness's solution.
    #[arg(long)]
    pub(crate) warm_start_cells: bool,
    /// Light fields: also solve each warm-started cell from its own start,
    /// to measure the saving.
    #[arg(long, requires = "warm_start_cells")]
    pub(crate) cold_baseline: bool,
    /// Light fields: the darkest value the samples hold, as for
    /// decompose-lightfield.
    #[arg(long, value_name = "auto|VALUE", value_parser = parse_black_floor, default_value = "auto")]
    pub(crate) black_floor: l3d_hdr::lightfield::BlackFloor,
    /// Run chunk K of N of the cells (images: image x design; light
    /// fields: rows of light field x layer count), for a scheduler; the
    /// last chunk to finish writes the tables.
    #[arg(long, value_name = "K/N")]
    pub(crate) chunk: Option<String>,
    /// LED displays: find, per design and image, the least power at which
    /// the optimum reaches this quality: pu21=DB (PU21-PSNR, peak 256) or
    /// max-error=LOG10 (largest |log10 error| over the cone).
    #[arg(long, value_name = "pu21=DB|max-error=LOG10")]
    pub(crate) target_quality: Option<String>,
    /// With --target-quality: the power budget, W; the summary names the
    /// cheapest design meeting the target on every image within it.
    #[arg(
        long,
        value_name = "W",
        requires = "target_quality",
        allow_negative_numbers = true
    )]
    pub(crate) power_budget: Option<f64>,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "sweep")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder (light fields: solve every
    /// cell again).
    #[arg(long)]
    pub(crate) force: bool,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    #[command(flatten)]
    pub(crate) shared: SharedArgs,
    /// Error threshold, log10 units (default log10 1.1).
    #[arg(
        long = "threshold-log10",
        value_name = "LOG10",
        allow_negative_numbers = true
    )]
    pub(crate) threshold_log10: Option<f64>,
}

impl SweepArgs {
    /// Whether the inputs are light fields: folders or printf patterns.
    /// Mixed inputs are an error.
    pub(crate) fn light_fields(&self) -> Result<bool, l3d_hdr::Error> {
        let is_lf = |p: &PathBuf| p.is_dir() || p.to_string_lossy().contains('%');
        let n = self.images.iter().filter(|p| is_lf(p)).count();
        if n > 0 && n < self.images.len() {
            return Err(l3d_hdr::Error::param(
                "design-sweep takes images or light fields (folders or patterns of views), not both",
            ));
        }
        Ok(n > 0)
    }

    /// The light-field design study: layer counts and thicknesses from
    /// `--param`/`--values` and `--param2`/`--values2`.
    pub(crate) fn study_config(
        &self,
    ) -> Result<l3d_hdr::lightfield::study::StudyConfig, l3d_hdr::Error> {
        let mut layers = Vec::new();
        let mut thickness = Vec::new();
        let mut take = |p: CliSweepParam, v: &[f64]| -> Result<(), l3d_hdr::Error> {
            match p {
                CliSweepParam::Layers => {
                    for &x in v {
                        if !(x.fract() == 0.0 && (1.0..=16.0).contains(&x)) {
                            return Err(l3d_hdr::Error::param(format!(
                                "layer counts must be whole numbers from 1 to 16, got {x}"
                            )));
                        }
                        layers.push(x as usize);
                    }
                    Ok(())
                }
                CliSweepParam::Thickness => {
                    thickness.extend_from_slice(v);
                    Ok(())
                }
                _ => Err(l3d_hdr::Error::param(
                    "a light-field design-sweep varies layers and thickness",
                )),
            }
        };
        take(self.param, &self.values)?;
        if let Some(p2) = self.param2 {
            if p2 == self.param {
                return Err(l3d_hdr::Error::param("--param2 must differ from --param"));
            }
            take(p2, &self.values2)?;
        }
        // The one not swept is the display's own.
        let base = self.display_source().resolve(&self.display.overrides())?;
        if layers.is_empty() {
            layers.push(base.num_layers());
        }
        if thickness.is_empty() {
            let z = base.layers.last().map_or(0.0, |l| l.depth_mm);
            thickness.push(z);
        }
        let mut cfg = l3d_hdr::lightfield::study::StudyConfig::default();
        cfg.inputs = self.images.clone();
        cfg.display = Some(self.display_source());
        cfg.overrides = self.display.overrides();
        cfg.colour = self.shared.colour();
        cfg.options.exposure = self.shared.peak();
        cfg.options.solver = self.shared.solver();
        cfg.layers = layers;
        cfg.thickness_mm = thickness;
        cfg.warm_start = self.warm_start_cells;
        cfg.cold_baseline = self.cold_baseline;
        cfg.chunk = match &self.chunk {
            None => l3d_hdr::sequence::frames::Chunk::whole(),
            Some(s) => l3d_hdr::sequence::frames::Chunk::parse(s)?,
        };
        cfg.downsample = self.shared.downsample;
        cfg.black_floor = self.black_floor;
        cfg.output_dir = self.output.clone();
        cfg.force = self.force;
        Ok(cfg)
    }

    /// The display: `paper-lf-5` for light fields when none is named.
    fn display_source(&self) -> DisplaySource {
        if self.display.preset.is_some() || self.display.display.is_some() {
            self.display.source()
        } else {
            DisplaySource::Preset(l3d_hdr::lightfield::job::DEFAULT_LIGHTFIELD_PRESET.into())
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Exposure {
    /// The scale with the least clipping error (docs/model.md, "Target").
    Auto,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Motion {
    None,
    Translation,
    Flow,
}

impl From<Motion> for l3d_hdr::sequence::MotionModel {
    fn from(m: Motion) -> Self {
        match m {
            Motion::None => Self::None,
            Motion::Translation => Self::Translation,
            Motion::Flow => Self::Flow,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum MtfMode {
    Tomographic,
    Heuristic,
    Both,
}

#[derive(Args)]
pub(crate) struct MtfArgs {
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "mtf")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    pub(crate) force: bool,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    /// Decomposition(s) to measure.
    #[arg(long, value_enum, default_value = "tomographic")]
    pub(crate) mode: MtfMode,
    /// Grating modulations as fractions of the largest the display shows.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1",
        allow_negative_numbers = true
    )]
    pub(crate) modulation: Vec<f64>,
    /// Viewing distance for cycles/degree, mm.
    #[arg(
        long = "viewing-distance",
        value_name = "MM",
        default_value_t = 500.0,
        allow_negative_numbers = true
    )]
    pub(crate) viewing_distance_mm: f64,
    /// Parameter sweep, e.g. `gap=0,1,2,4` (mm).
    #[arg(long)]
    pub(crate) sweep: Option<String>,
}

#[derive(Args)]
pub(crate) struct DofArgs {
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "dof")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    pub(crate) force: bool,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    /// Depths d_o from the middle of the display, mm (positive behind it):
    /// MIN,MAX. Default: -2h,2h for a stack of thickness h.
    #[arg(
        long = "depth-range",
        value_name = "MIN,MAX",
        allow_hyphen_values = true
    )]
    pub(crate) depth_range_mm: Option<String>,
    /// Depth samples over the range.
    #[arg(long, default_value_t = 201)]
    pub(crate) depth_samples: usize,
    /// Stacks to compare: `layers=2,3,5` (evenly spaced over the display's
    /// thickness) or `thickness=6,12.5,25` (mm, the display's layers
    /// scaled). Default: the display's own stack.
    #[arg(long)]
    pub(crate) sweep: Option<String>,
    /// Views per axis of the parallax-barrier / integral-imaging curves
    /// (default: the display's).
    #[arg(long, value_delimiter = ',', value_name = "N")]
    pub(crate) barrier_views: Vec<usize>,
    /// Viewing distance for cycles/degree, mm.
    #[arg(
        long = "viewing-distance",
        value_name = "MM",
        default_value_t = 500.0,
        allow_negative_numbers = true
    )]
    pub(crate) viewing_distance_mm: f64,
}

impl DofArgs {
    /// The job's config; the default display is `paper-lf-5`.
    pub(crate) fn config(&self) -> Result<l3d_hdr::dof::DofConfig, l3d_hdr::Error> {
        let source = if self.display.preset.is_some() || self.display.display.is_some() {
            self.display.source()
        } else {
            DisplaySource::Preset(l3d_hdr::lightfield::job::DEFAULT_LIGHTFIELD_PRESET.into())
        };
        let overrides = self.display.overrides();
        overrides.check_applies_to(&source.resolve(&overrides)?)?;
        let mut cfg = l3d_hdr::dof::DofConfig::default();
        cfg.display = source;
        cfg.overrides = overrides;
        cfg.output_dir = self.output.clone();
        cfg.force = self.force;
        cfg.depth_range_mm = match &self.depth_range_mm {
            None => None,
            Some(s) => {
                let bad = || {
                    l3d_hdr::Error::param(format!(
                        "--depth-range must be MIN,MAX in mm (got '{s}')"
                    ))
                };
                let (lo, hi) = s.split_once(',').ok_or_else(bad)?;
                Some((
                    lo.trim().parse::<f64>().map_err(|_| bad())?,
                    hi.trim().parse::<f64>().map_err(|_| bad())?,
                ))
            }
        };
        cfg.depth_samples = self.depth_samples;
        cfg.sweep = match &self.sweep {
            None => l3d_hdr::dof::DofSweep::None,
            Some(s) => l3d_hdr::dof::DofSweep::parse(s)?,
        };
        cfg.barrier_views = self.barrier_views.clone();
        cfg.viewing_distance_mm = self.viewing_distance_mm;
        Ok(cfg)
    }
}

#[derive(Args)]
pub(crate) struct CalibrateArgs {
    /// Measurements: drive values with luminance, density or transmittance
    /// (see calibration/README.md).
    pub(crate) measurements: PathBuf,
    /// Output LUT; the format follows the extension (.spi1d, .cube, .clf).
    #[arg(short, long)]
    pub(crate) output: PathBuf,
    /// LUT entries.
    #[arg(long, default_value_t = l3d_hdr::calibrate::DEFAULT_LUT_SIZE)]
    pub(crate) size: usize,
    /// Stray light added to every luminance reading, cd/m^2 (overrides
    /// the file's `# flare_cd_m2`).
    #[arg(long, value_name = "CD_M2", allow_negative_numbers = true)]
    pub(crate) flare: Option<f64>,
    /// Replace an existing LUT file.
    #[arg(long)]
    pub(crate) force: bool,
}

#[derive(Subcommand)]
pub(crate) enum LutCommand {
    /// Apply a LUT (drive -> transmittance; --inverse for transmittance ->
    /// drive) to the colour channels (R, G, B, Y) of an EXR; alpha, depth
    /// and other channels are copied unchanged unless --all-channels.
    Apply {
        /// Input OpenEXR.
        image: PathBuf,
        /// Any LUT OpenColorIO reads.
        #[arg(long)]
        lut: PathBuf,
        /// Apply the inverse (transmittance -> drive value).
        #[arg(long)]
        inverse: bool,
        /// Output OpenEXR (float).
        #[arg(short, long)]
        output: PathBuf,
        /// Replace an existing output file.
        #[arg(long)]
        force: bool,
        /// Send every channel through the LUT, alpha and data channels
        /// included.
        #[arg(long)]
        all_channels: bool,
    },
}

#[derive(Args)]
pub(crate) struct DisplayArgs {
    /// Shipped display preset (see `l3d-hdr presets`). Default: paper-hdr-3.
    #[arg(long, conflicts_with = "display")]
    pub(crate) preset: Option<String>,
    /// Display description file (TOML, see docs/display-files.md).
    #[arg(long)]
    pub(crate) display: Option<PathBuf>,
    /// Number of layers (each new layer copies the last one's response).
    #[arg(long)]
    pub(crate) layers: Option<usize>,
    /// Uniform gap between layers, mm.
    #[arg(long = "gap", value_name = "MM", allow_negative_numbers = true)]
    pub(crate) gap_mm: Option<f64>,
    /// Pixel pitch, mm.
    #[arg(long = "pitch", value_name = "MM", allow_negative_numbers = true)]
    pub(crate) pitch_mm: Option<f64>,
    /// Refractive index of the spacer.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) spacer_index: Option<f64>,
    /// Views per axis (n x n views).
    #[arg(long = "views", value_name = "N")]
    pub(crate) views: Option<usize>,
    /// Field of view, degrees.
    #[arg(long = "fov", value_name = "DEG", allow_negative_numbers = true)]
    pub(crate) fov_deg: Option<f64>,
    /// Contrast t_max/t_min of every layer.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) contrast: Option<f64>,
    /// Black level (t_min) of every layer.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) black_level: Option<f64>,
    /// Clearest transmittance (t_max) of every layer.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) t_max: Option<f64>,
    /// Backlight luminance, cd/m^2.
    #[arg(
        long = "backlight-nits",
        value_name = "CD_M2",
        allow_negative_numbers = true
    )]
    pub(crate) backlight_cd_m2: Option<f64>,
    /// LED backlights: distance between neighbouring LEDs, mm.
    #[arg(long = "led-pitch", value_name = "MM", allow_negative_numbers = true)]
    pub(crate) led_pitch_mm: Option<f64>,
    /// LED backlights: PSF width, mm (Gaussian sigma, Lambertian height).
    #[arg(long = "psf-width", value_name = "MM", allow_negative_numbers = true)]
    pub(crate) psf_width_mm: Option<f64>,
    /// LED backlights: distance of the diffuser behind the rearmost layer, mm.
    #[arg(
        long = "led-distance",
        value_name = "MM",
        allow_negative_numbers = true
    )]
    pub(crate) led_distance_mm: Option<f64>,
    /// LED backlights: cap on the total LED power, W.
    #[arg(long = "power-cap", value_name = "W", allow_negative_numbers = true)]
    pub(crate) power_cap_w: Option<f64>,
}

impl DisplayArgs {
    /// Refuse overrides the chosen display has nothing to apply to
    /// (`--gap` on a display of one layer), before any work.
    pub(crate) fn check(&self) -> Result<(), l3d_hdr::Error> {
        if self.gap_mm.is_none() {
            return Ok(());
        }
        let overrides = self.overrides();
        let display = self.source().resolve(&overrides)?;
        overrides.check_applies_to(&display)
    }
    pub(crate) fn source(&self) -> DisplaySource {
        match (&self.preset, &self.display) {
            (_, Some(p)) => DisplaySource::File(p.clone()),
            (Some(n), None) => DisplaySource::Preset(n.clone()),
            (None, None) => DisplaySource::default(),
        }
    }
    pub(crate) fn overrides(&self) -> DisplayOverrides {
        DisplayOverrides {
            layers: self.layers,
            gap_mm: self.gap_mm,
            pitch_mm: self.pitch_mm,
            spacer_index: self.spacer_index,
            views_per_axis: self.views,
            fov_deg: self.fov_deg,
            contrast: self.contrast,
            black_level: self.black_level,
            t_max: self.t_max,
            backlight_cd_m2: self.backlight_cd_m2,
            led_pitch_mm: self.led_pitch_mm,
            psf_width_mm: self.psf_width_mm,
            led_distance_mm: self.led_distance_mm,
            power_cap_w: self.power_cap_w,
        }
    }
}

/// Colour, target and solver options every decomposing job takes.
#[derive(Args)]
pub(crate) struct SharedArgs {
    /// OpenColorIO config: a file, or a built-in config's URI such as
    /// ocio://studio-config-latest (default: ocio://default).
    #[arg(long)]
    pub(crate) ocio_config: Option<PathBuf>,
    /// Input colourspace (default: the EXR's chromaticities, else
    /// "Linear Rec.709 (sRGB)"; "sRGB - Texture" for PNG/TIFF).
    #[arg(long)]
    pub(crate) input_colourspace: Option<String>,
    /// Linear working and output colourspace.
    #[arg(long)]
    pub(crate) working_colourspace: Option<String>,
    /// Exposure: `auto` (the default) chooses the scale with the least
    /// clipping error in the log domain; the `--peak-*` options choose a
    /// reference peak instead.
    #[arg(long, value_enum, default_value = "auto", conflicts_with_all = ["peak_percentile", "peak_max", "peak_nits"])]
    pub(crate) exposure: Exposure,
    /// Reference peak: this percentile of the luminance.
    #[arg(long, conflicts_with_all = ["peak_max", "peak_nits"], allow_negative_numbers = true)]
    pub(crate) peak_percentile: Option<f64>,
    /// Reference peak: the maximum luminance.
    #[arg(long, conflicts_with = "peak_nits")]
    pub(crate) peak_max: bool,
    /// Input is in cd/m^2; this luminance maps to the display peak.
    #[arg(long, value_name = "CD_M2", allow_negative_numbers = true)]
    pub(crate) peak_nits: Option<f64>,
    /// Stop when the projected-gradient norm (nepers) is below this. Given
    /// alone, it replaces the default gap rule (a tight solve: `--tolerance
    /// 1e-9`); with `--gap-tolerance`, the first rule met stops.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) tolerance: Option<f64>,
    /// Stop when the duality gap proves the objective within this fraction
    /// of the optimum (default 1e-3, i.e. 0.1 %; 0 turns the rule off).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub(crate) gap_tolerance: Option<f64>,
    /// The gap rule's absolute floor: also stop once the duality gap
    /// proves every view within this RMS log error of the optimum's
    /// (nepers; default 1e-3, a 0.1 % luminance error, a tenth of a 1 %
    /// Weber step, unless --gap-tolerance is given without it; 0 turns the
    /// floor off).
    #[arg(long, value_name = "NEPERS", allow_negative_numbers = true)]
    pub(crate) rms_tolerance: Option<f64>,
    /// Solver iteration limit.
    #[arg(long)]
    pub(crate) max_iterations: Option<usize>,
    /// Fail if the solver does not reach its tolerance.
    #[arg(long)]
    pub(crate) require_convergence: bool,
    /// First-order method for stacked displays.
    #[arg(long, value_enum, default_value = "fista")]
    pub(crate) method: CliMethod,
    /// FISTA's step metric.
    #[arg(long, value_enum, default_value = "blocks")]
    pub(crate) metric: CliMetric,
    /// The arithmetic of FISTA's sweeps (the stop is proven in f64 either
    /// way).
    #[arg(long, value_enum, default_value = "mixed")]
    pub(crate) precision: CliPrecision,
    /// Start FISTA from the target split evenly over the layers, not from
    /// a solve of the same display at twice the pixel pitch (the default
    /// for frames of 128 px a side and up).
    #[arg(long)]
    pub(crate) no_coarse_start: bool,
    /// Box-downsample the input by this integer factor first.
    #[arg(long, default_value_t = 1)]
    pub(crate) downsample: usize,
}

impl SharedArgs {
    pub(crate) fn colour(&self) -> ColourSettings {
        let mut c = ColourSettings::default();
        c.ocio_config = self.ocio_config.clone();
        c.input_colourspace = self.input_colourspace.clone();
        c.working_colourspace = self.working_colourspace.clone();
        c
    }

    pub(crate) fn peak(&self) -> PeakRule {
        if self.peak_max {
            PeakRule::Max
        } else if let Some(n) = self.peak_nits {
            PeakRule::Nits { peak_cd_m2: n }
        } else if let Some(p) = self.peak_percentile {
            PeakRule::Percentile { percentile: p }
        } else {
            match self.exposure {
                Exposure::Auto => PeakRule::Auto,
            }
        }
    }

    pub(crate) fn solver(&self) -> SolverParams {
        let mut solver = SolverParams::default();
        if let Some(t) = self.tolerance {
            solver.tolerance = Some(t);
            solver.gap_tolerance = 0.0;
        }
        if let Some(g) = self.gap_tolerance {
            solver.gap_tolerance = g;
            // A relative tolerance given alone asks for that proof alone,
            // as `--tolerance` alone replaces the gap rule.
            solver.rms_tolerance_np = 0.0;
        }
        if let Some(r) = self.rms_tolerance {
            solver.rms_tolerance_np = r;
        }
        if let Some(m) = self.max_iterations {
            solver.max_iterations = m;
        }
        solver.require_convergence = self.require_convergence;
        solver.method = self.method.into();
        solver.coarse_start = !self.no_coarse_start;
        solver.metric = self.metric.into();
        solver.precision = self.precision.into();
        solver
    }
}

#[derive(Args)]
pub(crate) struct JobArgs {
    /// Input image: OpenEXR, Radiance .hdr, PFM, 16-bit PNG or TIFF.
    pub(crate) input: PathBuf,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "out")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    pub(crate) force: bool,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    #[command(flatten)]
    pub(crate) shared: SharedArgs,
    /// EXR part (layer) to read.
    #[arg(long)]
    pub(crate) part: Option<String>,
    /// Fail on NaN, infinite or negative samples instead of setting them to 0.
    #[arg(long)]
    pub(crate) strict: bool,
    /// Memory budget in MiB (default: half the machine's memory).
    #[arg(long, value_name = "MIB")]
    pub(crate) max_memory: Option<u64>,
}

#[derive(Args)]
pub(crate) struct DecomposeArgs {
    #[command(flatten)]
    pub(crate) job: JobArgs,
    /// Write every view of the cone, not only the centre and corners.
    #[arg(long)]
    pub(crate) all_views: bool,
    /// Write the views as 32-bit float EXRs (default: half floats, which
    /// hold 11 significant bits and write about 5x faster, unless a value
    /// falls outside half's normal range).
    #[arg(long)]
    pub(crate) float_views: bool,
    /// Write no 8-bit sRGB previews (view-*.png beside the view EXRs,
    /// layer-K-preview.png beside the drive images).
    #[arg(long)]
    pub(crate) no_previews: bool,
    /// Compression of every EXR written (all lossless). Default: none for
    /// the 32-bit float layers (PIZ packs them only 1.6x, at half the
    /// write time of a 4K frame), PIZ for the half-float views (3.1x).
    #[arg(long, value_enum, value_name = "C")]
    pub(crate) exr_compression: Option<CliCompression>,
    /// Also write the solved problem as JSON (for reference solvers).
    #[arg(long, value_name = "FILE")]
    pub(crate) dump_problem: Option<PathBuf>,
    /// Decomposition: the tomographic optimum or the Seetzen-style heuristic.
    #[arg(long, value_enum, default_value = "tomographic")]
    pub(crate) mode: CliMode,
    /// Resample drive images to this printer resolution (dots per inch).
    #[arg(long, value_name = "DPI", allow_negative_numbers = true)]
    pub(crate) print_dpi: Option<f64>,
    /// Registration marks in a margin around each drive image.
    #[arg(long)]
    pub(crate) marks: bool,
    /// Mirror drive images left-right (printing on the film's back).
    #[arg(long)]
    pub(crate) mirror: bool,
    /// Solve in overlapping tiles with this core size in pixels (help text
    /// from [`tile_help`]).
    #[arg(long, value_name = "PX", help = tile_help())]
    pub(crate) tile: Option<usize>,
}

/// `--tile`'s help, with the halo the tiled solve uses.
fn tile_help() -> String {
    format!(
        "Solve in overlapping tiles with this core size in pixels ({} px halo); without it, tiles are used only when the solve would exceed --max-memory",
        l3d_hdr::TILE_HALO_PX
    )
}

impl JobArgs {
    pub(crate) fn config(&self) -> DecomposeConfig {
        let mut c = DecomposeConfig::default();
        c.input = self.input.clone();
        c.output_dir = self.output.clone();
        c.display = self.display.source();
        c.overrides = self.display.overrides();
        c.colour = self.shared.colour();
        c.peak = self.shared.peak();
        c.solver = self.shared.solver();
        c.part = self.part.clone();
        c.sample_rule = if self.strict {
            SampleRule::Strict
        } else {
            SampleRule::ClampToZero
        };
        c.max_memory_mib = self
            .max_memory
            .unwrap_or_else(l3d_hdr::default_max_memory_mib);
        c.force = self.force;
        c.downsample = self.shared.downsample;
        c
    }
}

impl DecomposeArgs {
    pub(crate) fn config(&self) -> DecomposeConfig {
        let mut c = self.job.config();
        c.all_views = self.all_views;
        c.float_views = self.float_views;
        c.no_previews = self.no_previews;
        c.exr_compression = self.exr_compression.map(Into::into);
        c.dump_problem = self.dump_problem.clone();
        c.mode = self.mode.into();
        c.tile_px = self.tile;
        c.print = print_options(self.print_dpi, self.marks, self.mirror);
        c
    }
}

/// The print options from `--print-dpi`, `--marks` and `--mirror`.
fn print_options(dpi: Option<f64>, marks: bool, mirror: bool) -> l3d_hdr::PrintOptions {
    let mut p = l3d_hdr::PrintOptions::default();
    p.dpi = dpi;
    p.marks = marks;
    p.mirror = mirror;
    p
}

/// `--reference-plane`: `front`, `middle` or a depth in mm behind the front
/// layer.
fn parse_black_floor(s: &str) -> Result<l3d_hdr::lightfield::BlackFloor, String> {
    use l3d_hdr::lightfield::BlackFloor;
    match s {
        "auto" => Ok(BlackFloor::Auto),
        _ => match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(BlackFloor::Value(v)),
            _ => Err(format!(
                "expected auto or a value >= 0 in input units, got {s:?}"
            )),
        },
    }
}

fn parse_reference_plane(s: &str) -> Result<l3d_hdr::lightfield::ReferencePlane, String> {
    use l3d_hdr::lightfield::ReferencePlane;
    match s {
        "front" => Ok(ReferencePlane::Front),
        "middle" => Ok(ReferencePlane::Middle),
        _ => match s.parse::<f64>() {
            Ok(z) if z.is_finite() && z >= 0.0 => Ok(ReferencePlane::DepthMm(z)),
            _ => Err(format!(
                "expected front, middle or a depth in mm behind the front layer (>= 0), got {s:?}"
            )),
        },
    }
}

cli_enum!(CliDepthUnits => l3d_hdr::lightfield::prefilter::DepthUnits {
    /// Pixels of disparity per view step, positive behind the reference plane.
    DisparityPx,
    /// The HCI benchmark's disparity per view step, positive in front of the focus plane.
    HciDisparityPx,
    /// Millimetres in the spacer from the reference plane, positive behind it.
    Mm,
});

cli_enum!(CliLayout => l3d_hdr::lightfield::views::Layout {
    /// One number per file, row-major, the vertical angle outer (dragon-01.png ...).
    Numbered,
    /// The HCI 4D light-field benchmark (input_Cam000.png ... with parameters.cfg).
    Hci,
    /// This tool's own view-IX-IY.exr.
    Tool,
});

#[derive(Args)]
pub(crate) struct LightFieldArgs {
    /// A folder of views, or a printf pattern with the view indices
    /// (`views/v_%d_%d.exr`: the first is iy, the second ix).
    pub(crate) input: PathBuf,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "out")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    pub(crate) force: bool,
    /// How the folder's files are ordered (default: detected).
    #[arg(long, value_enum)]
    pub(crate) layout: Option<CliLayout>,
    /// Views per axis, where the file count alone does not say.
    #[arg(long, value_name = "N")]
    pub(crate) grid: Option<usize>,
    /// The files number the views right to left.
    #[arg(long)]
    pub(crate) reverse_x: bool,
    /// The files number the views bottom to top.
    #[arg(long)]
    pub(crate) reverse_y: bool,
    /// The light field's zero-disparity plane: front, middle (the
    /// default) or a depth in mm behind the front layer.
    #[arg(long, value_name = "front|middle|MM", value_parser = parse_reference_plane)]
    pub(crate) reference_plane: Option<l3d_hdr::lightfield::ReferencePlane>,
    /// A flip animation: each view is a different picture, shown on the
    /// front layer at the resolution of a barrier of the views' period;
    /// the report compares the flip's layers with the plain decomposition
    /// and a parallax barrier (docs/model.md, "Flip animations").
    #[arg(
        long,
        conflicts_with_all = ["reference_plane", "disparity_offset", "prefilter", "baselines"]
    )]
    pub(crate) flip: bool,
    /// With --flip, at most this many iterations of the flip's solve per
    /// channel.
    #[arg(long, value_name = "N", requires = "flip", default_value_t = l3d_hdr::lightfield::flip::FlipOptions::default().max_iterations)]
    pub(crate) flip_iterations: usize,
    /// With --flip, stop when the flip's objective falls by less than this
    /// fraction over 10 iterations.
    #[arg(long, value_name = "FRACTION", requires = "flip", default_value_t = l3d_hdr::lightfield::flip::FlipOptions::default().tolerance)]
    pub(crate) flip_tolerance: f64,
    /// The darkest value the samples hold: auto (integer files: half a
    /// code step, linearised; float files: none) or a value in input
    /// units (0: none, zeros target the display's black).
    #[arg(long, value_name = "auto|VALUE", value_parser = parse_black_floor, default_value = "auto")]
    pub(crate) black_floor: l3d_hdr::lightfield::BlackFloor,
    /// Shear the light field by this many pixels of disparity per view
    /// step (positive: the scene moves back into the display).
    #[arg(
        long,
        value_name = "PX",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub(crate) disparity_offset: f64,
    /// Solve each channel from scratch instead of from the previous
    /// channel's layers.
    #[arg(long)]
    pub(crate) no_channel_warm_start: bool,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    #[command(flatten)]
    pub(crate) shared: SharedArgs,
    /// Write every view (default: the corners and the centre).
    #[arg(long)]
    pub(crate) all_views: bool,
    /// Write no 8-bit previews and no lightfield.html.
    #[arg(long)]
    pub(crate) no_previews: bool,
    /// Also simulate a parallax barrier and integral imaging on the same
    /// light field (default: for light fields of at most 2^24 rays).
    #[arg(long, conflicts_with = "no_baselines")]
    pub(crate) baselines: bool,
    /// Never simulate the baselines.
    #[arg(long)]
    pub(crate) no_baselines: bool,
    /// Low-pass every view to the display's depth of field before the
    /// solve, by the light field's depth map (default: the folder's
    /// gt_disp_lowres.pfm or depth.pfm).
    #[arg(long)]
    pub(crate) prefilter: bool,
    /// The depth or disparity map of the central view (PFM, or an EXR of
    /// one channel), on the views' pixel grid.
    #[arg(
        long,
        value_name = "FILE",
        requires = "prefilter",
        requires = "depth_units"
    )]
    pub(crate) depth_map: Option<PathBuf>,
    /// The depth map's samples: disparity per view step (this tool's
    /// sign: positive behind the reference plane), the HCI benchmark's
    /// disparity (positive in front), or mm from the reference plane.
    #[arg(long, value_enum, requires = "prefilter")]
    pub(crate) depth_units: Option<CliDepthUnits>,
    /// With --prefilter, skip the solve of the unfiltered light field that
    /// the report compares with.
    #[arg(long, requires = "prefilter")]
    pub(crate) no_plain_solve: bool,
    /// Printer resolution of the drive images, dots per inch.
    #[arg(long, value_name = "DPI", allow_negative_numbers = true)]
    pub(crate) print_dpi: Option<f64>,
    /// Registration marks around the drive images.
    #[arg(long)]
    pub(crate) marks: bool,
    /// Mirror the drive images (printed side facing the viewer).
    #[arg(long)]
    pub(crate) mirror: bool,
    /// Fail on NaN, infinite or negative samples instead of setting them to 0.
    #[arg(long)]
    pub(crate) strict: bool,
    /// Memory budget in MiB (default: half the machine's memory).
    #[arg(long, value_name = "MIB")]
    pub(crate) max_memory: Option<u64>,
}

impl LightFieldArgs {
    pub(crate) fn config(&self) -> l3d_hdr::lightfield::LightFieldConfig {
        use l3d_hdr::lightfield::{LightFieldConfig, LightFieldOptions};
        let mut c = LightFieldConfig::default();
        c.black_floor = self.black_floor;
        c.input = self.input.clone();
        c.output_dir = self.output.clone();
        c.views = {
            let mut v = l3d_hdr::lightfield::views::ViewsOptions::default();
            v.layout = self.layout.map(Into::into);
            v.grid = self.grid;
            v.reverse_x = self.reverse_x;
            v.reverse_y = self.reverse_y;
            v
        };
        c.downsample = self.shared.downsample;
        c.display = (self.display.preset.is_some() || self.display.display.is_some())
            .then(|| self.display.source());
        c.overrides = self.display.overrides();
        c.colour = self.shared.colour();
        c.options = {
            let mut o = LightFieldOptions::default();
            o.reference_plane = if self.flip {
                l3d_hdr::lightfield::ReferencePlane::Front
            } else {
                self.reference_plane.unwrap_or_default()
            };
            o.disparity_offset_px = self.disparity_offset;
            o.exposure = self.shared.peak();
            o.solver = self.shared.solver();
            o.warm_start_channels = !self.no_channel_warm_start;
            o
        };
        c.sample_rule = if self.strict {
            SampleRule::Strict
        } else {
            SampleRule::ClampToZero
        };
        c.max_memory_mib = self
            .max_memory
            .unwrap_or_else(l3d_hdr::default_max_memory_mib);
        c.all_views = self.all_views;
        c.no_previews = self.no_previews;
        c.baselines = if self.baselines {
            l3d_hdr::lightfield::BaselineRule::Always
        } else if self.no_baselines {
            l3d_hdr::lightfield::BaselineRule::Never
        } else {
            l3d_hdr::lightfield::BaselineRule::Auto
        };
        c.print = print_options(self.print_dpi, self.marks, self.mirror);
        c.prefilter = self.prefilter.then(|| {
            let mut p = l3d_hdr::lightfield::prefilter::PrefilterOptions::new();
            p.depth_map = self.depth_map.clone();
            p.units = self.depth_units.map(Into::into);
            p.plain_solve = !self.no_plain_solve;
            p
        });
        c.flip = self.flip.then_some(l3d_hdr::lightfield::flip::FlipOptions {
            max_iterations: self.flip_iterations,
            tolerance: self.flip_tolerance,
        });
        c.force = self.force;
        c
    }
}

#[derive(Args)]
pub(crate) struct RenderArgs {
    /// The scene file (TOML; samples/lightfield/scene.toml is an example).
    pub(crate) scene: PathBuf,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "out")]
    pub(crate) output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    pub(crate) force: bool,
    /// The plane the scene's depths are measured from: front, middle (the
    /// default) or a depth in mm behind the front layer.
    #[arg(long, value_name = "front|middle|MM", value_parser = parse_reference_plane)]
    pub(crate) reference_plane: Option<l3d_hdr::lightfield::ReferencePlane>,
    #[command(flatten)]
    pub(crate) display: DisplayArgs,
    /// OpenColorIO config: a file, or a built-in config's URI such as
    /// ocio://studio-config-latest (default: ocio://default).
    #[arg(long)]
    pub(crate) ocio_config: Option<PathBuf>,
    /// Image textures' colourspace (default: as decompose reads inputs).
    #[arg(long)]
    pub(crate) input_colourspace: Option<String>,
    /// Linear working and output colourspace.
    #[arg(long)]
    pub(crate) working_colourspace: Option<String>,
    /// Write no contact sheet.
    #[arg(long)]
    pub(crate) no_previews: bool,
    /// Write the views as 32-bit float EXRs (default: half floats where
    /// every value fits).
    #[arg(long)]
    pub(crate) float_views: bool,
}

impl RenderArgs {
    pub(crate) fn config(&self) -> l3d_hdr::lightfield::render::RenderConfig {
        use l3d_hdr::lightfield::render::RenderConfig;
        let defaults = RenderConfig::default();
        RenderConfig {
            scene: self.scene.clone(),
            output_dir: self.output.clone(),
            display: if self.display.preset.is_some() || self.display.display.is_some() {
                self.display.source()
            } else {
                defaults.display.clone()
            },
            overrides: self.display.overrides(),
            reference_plane: self.reference_plane.unwrap_or_default(),
            colour: {
                let mut c = ColourSettings::default();
                c.ocio_config = self.ocio_config.clone();
                c.input_colourspace = self.input_colourspace.clone();
                c.working_colourspace = self.working_colourspace.clone();
                c
            },
            force: self.force,
            previews: !self.no_previews,
            float_views: self.float_views,
        }
    }
}
