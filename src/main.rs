//! The `l3d-hdr` binary: parses arguments into the library's config
//! structs, runs one library function per subcommand, shows progress, and
//! maps errors to exit codes.

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use l3d_hdr::colour::ColourSettings;
use l3d_hdr::display::{DisplayOverrides, PRESETS};
use l3d_hdr::pipeline::{self, DecomposeConfig, DisplaySource, Progress, Stage};
use l3d_hdr::PeakRule;
use l3d_hdr::SampleRule;
use l3d_hdr::SolverParams;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// A command-line mirror of a library enum, so that the library does not
/// depend on clap: the same variants, converted with `From`.
macro_rules! cli_enum {
    ($(#[$doc:meta])* $cli:ident => $lib:path { $($(#[$vdoc:meta])* $v:ident),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
        enum $cli { $($(#[$vdoc])* $v),* }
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
});
cli_enum!(CliMethod => l3d_hdr::Method {
    /// FISTA with adaptive restart.
    Fista,
    /// Projected L-BFGS.
    Lbfgs,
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
struct Cli {
    /// Print only errors.
    #[arg(short, long, global = true)]
    quiet: bool,
    /// More detail (-v: info, -vv: debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Decompose an HDR image into layer transmittances for a display.
    Decompose(Box<DecomposeArgs>),
    /// List the shipped display presets.
    Presets,
    /// MTF report: contrast surviving at each frequency across the cone.
    Mtf(Box<MtfArgs>),
    /// Fit a response LUT to step-wedge measurements (CSV).
    Calibrate(CalibrateArgs),
    /// Run both modes on one display and write compare.html and compare.json.
    Compare(Box<CompareArgs>),
    /// Sweep one display parameter over images, in both modes.
    DesignSweep(Box<SweepArgs>),
    /// Response LUT tools.
    Lut {
        #[command(subcommand)]
        command: LutCommand,
    },
}

#[derive(Args)]
struct CompareArgs {
    #[command(flatten)]
    job: JobArgs,
    /// Error threshold for the "pixels over" figure and the halo, log10
    /// units (default log10 1.1 = 0.0414: a 10 % luminance error).
    #[arg(long = "threshold-log10", value_name = "LOG10")]
    threshold_log10: Option<f64>,
    /// How far from bright sources the halo is searched, mm.
    #[arg(long = "halo-radius", value_name = "MM", default_value_t = 60.0)]
    halo_radius_mm: f64,
    /// Top of the error maps' colour scale, log10 units.
    #[arg(long = "error-max-log10", value_name = "LOG10", default_value_t = 0.5)]
    error_max_log10: f64,
}

#[derive(Args)]
struct SweepArgs {
    /// Input images (any format decompose reads).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// The display parameter to vary.
    #[arg(long, value_enum)]
    param: CliSweepParam,
    /// Its values, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        allow_negative_numbers = true
    )]
    values: Vec<f64>,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "sweep")]
    output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    display: DisplayArgs,
    #[command(flatten)]
    shared: SharedArgs,
    /// Error threshold, log10 units (default log10 1.1).
    #[arg(long = "threshold-log10", value_name = "LOG10")]
    threshold_log10: Option<f64>,
}

fn run_sweep(a: &SweepArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    let cfg = l3d_hdr::sweep::SweepConfig {
        images: a.images.clone(),
        param: a.param.into(),
        values: a.values.clone(),
        job: DecomposeConfig {
            output_dir: a.output.clone(),
            force: a.force,
            display: a.display.source(),
            overrides: a.display.overrides(),
            colour: a.shared.colour(),
            peak: a.shared.peak(),
            solver: a.shared.solver(),
            downsample: a.shared.downsample,
            ..DecomposeConfig::default()
        },
        threshold_log10: a.threshold_log10.unwrap_or(1.1f64.log10()),
    };
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0).with_style(
            ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} runs")
                .expect("template")
                .progress_chars("=> "),
        )
    };
    let report = l3d_hdr::sweep::run(&cfg, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let r = report?;
    if !quiet {
        println!(
            "l3d-hdr design-sweep: {} image(s), {} = {:?}",
            cfg.images.len(),
            cfg.param.label(),
            cfg.values
        );
        for row in &r.rows {
            println!(
                "  {:>8} {:<12} PSNR(log10) {:6.2} dB  PU21-PSNR {:6.2} dB  J {:.4e}  {}",
                row.value,
                format!("{:?}", row.mode).to_lowercase(),
                row.cone.psnr_log10_db,
                row.cone.pu21_psnr_db,
                row.objective,
                row.image
            );
        }
        println!(
            "  wrote      sweep.csv, sweep.json, sweep.svg, sweep.png to {}",
            cfg.job.output_dir.display()
        );
    }
    Ok(())
}

/// `--exposure`: how the global scale is chosen when no `--peak-*` option
/// is given.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Exposure {
    /// The scale with the least clipping error (docs/model.md, "Target").
    Auto,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum MtfMode {
    Tomographic,
    Heuristic,
    Both,
}

#[derive(Args)]
struct MtfArgs {
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "mtf")]
    output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    display: DisplayArgs,
    /// Decomposition(s) to measure.
    #[arg(long, value_enum, default_value = "tomographic")]
    mode: MtfMode,
    /// Grating modulations as fractions of the largest the display shows.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    modulation: Vec<f64>,
    /// Viewing distance for cycles/degree, mm.
    #[arg(long = "viewing-distance", value_name = "MM", default_value_t = 500.0)]
    viewing_distance_mm: f64,
    /// Parameter sweep, e.g. `gap=0,1,2,4` (mm).
    #[arg(long)]
    sweep: Option<String>,
}

#[derive(Args)]
struct CalibrateArgs {
    /// Measurements: drive values with luminance, density or transmittance
    /// (see calibration/README.md).
    measurements: PathBuf,
    /// Output LUT; the format follows the extension (.spi1d, .cube, .clf).
    #[arg(short, long)]
    output: PathBuf,
    /// LUT entries.
    #[arg(long, default_value_t = 4096)]
    size: usize,
    /// Stray light added to every luminance reading, cd/m^2 (overrides
    /// the file's `# flare_cd_m2`).
    #[arg(long, value_name = "CD_M2")]
    flare: Option<f64>,
    /// Replace an existing LUT file.
    #[arg(long)]
    force: bool,
}

#[derive(Subcommand)]
enum LutCommand {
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
struct DisplayArgs {
    /// Shipped display preset (see `l3d-hdr presets`). Default: paper-hdr-3.
    #[arg(long, conflicts_with = "display")]
    preset: Option<String>,
    /// Display description file (TOML, see README).
    #[arg(long)]
    display: Option<PathBuf>,
    /// Number of layers (each new layer copies the last one's response).
    #[arg(long)]
    layers: Option<usize>,
    /// Uniform gap between layers, mm.
    #[arg(long = "gap", value_name = "MM", allow_negative_numbers = true)]
    gap_mm: Option<f64>,
    /// Pixel pitch, mm.
    #[arg(long = "pitch", value_name = "MM")]
    pitch_mm: Option<f64>,
    /// Refractive index of the spacer.
    #[arg(long)]
    spacer_index: Option<f64>,
    /// Views per axis (n x n views).
    #[arg(long = "views", value_name = "N")]
    views: Option<usize>,
    /// Field of view, degrees.
    #[arg(long = "fov", value_name = "DEG")]
    fov_deg: Option<f64>,
    /// Contrast t_max/t_min of every layer.
    #[arg(long)]
    contrast: Option<f64>,
    /// Black level (t_min) of every layer.
    #[arg(long)]
    black_level: Option<f64>,
    /// Clearest transmittance (t_max) of every layer.
    #[arg(long)]
    t_max: Option<f64>,
    /// Backlight luminance, cd/m^2.
    #[arg(long = "backlight-nits", value_name = "CD_M2")]
    backlight_cd_m2: Option<f64>,
    /// LED backlights: distance between neighbouring LEDs, mm.
    #[arg(long = "led-pitch", value_name = "MM")]
    led_pitch_mm: Option<f64>,
    /// LED backlights: PSF width, mm (Gaussian sigma, Lambertian height).
    #[arg(long = "psf-width", value_name = "MM")]
    psf_width_mm: Option<f64>,
    /// LED backlights: distance of the diffuser behind the rearmost layer, mm.
    #[arg(long = "led-distance", value_name = "MM")]
    led_distance_mm: Option<f64>,
    /// LED backlights: cap on the total LED power, W.
    #[arg(long = "power-cap", value_name = "W")]
    power_cap_w: Option<f64>,
}

impl DisplayArgs {
    fn source(&self) -> DisplaySource {
        match (&self.preset, &self.display) {
            (_, Some(p)) => DisplaySource::File(p.clone()),
            (Some(n), None) => DisplaySource::Preset(n.clone()),
            (None, None) => DisplaySource::default(),
        }
    }
    fn overrides(&self) -> DisplayOverrides {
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
struct SharedArgs {
    /// OpenColorIO config file (default: OCIO's built-in default config).
    #[arg(long)]
    ocio_config: Option<PathBuf>,
    /// Input colourspace (default: the EXR's chromaticities, else
    /// "Linear Rec.709 (sRGB)"; "sRGB - Texture" for PNG/TIFF).
    #[arg(long)]
    input_colourspace: Option<String>,
    /// Linear working and output colourspace.
    #[arg(long)]
    working_colourspace: Option<String>,
    /// Exposure: `auto` (the default) chooses the scale with the least
    /// clipping error in the log domain; the `--peak-*` options choose a
    /// reference peak instead.
    #[arg(long, value_enum, default_value = "auto", conflicts_with_all = ["peak_percentile", "peak_max", "peak_nits"])]
    exposure: Exposure,
    /// Reference peak: this percentile of the luminance.
    #[arg(long, conflicts_with_all = ["peak_max", "peak_nits"])]
    peak_percentile: Option<f64>,
    /// Reference peak: the maximum luminance.
    #[arg(long, conflicts_with = "peak_nits")]
    peak_max: bool,
    /// Input is in cd/m^2; this luminance maps to the display peak.
    #[arg(long, value_name = "CD_M2")]
    peak_nits: Option<f64>,
    /// Stop when the projected-gradient norm (nepers) is below this. Given
    /// alone, it replaces the default gap rule (a tight solve: `--tolerance
    /// 1e-9`); with `--gap-tolerance`, the first rule met stops.
    #[arg(long)]
    tolerance: Option<f64>,
    /// Stop when the duality gap proves the objective within this fraction
    /// of the optimum (default 1e-3, i.e. 0.1 %; 0 turns the rule off).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    gap_tolerance: Option<f64>,
    /// Solver iteration limit.
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Fail if the solver does not reach its tolerance.
    #[arg(long)]
    require_convergence: bool,
    /// First-order method for stacked displays.
    #[arg(long, value_enum, default_value = "fista")]
    method: CliMethod,
    /// Start FISTA from the target split evenly over the layers, not from
    /// a solve of the same display at twice the pixel pitch (the default
    /// for frames of 128 px a side and up).
    #[arg(long)]
    no_coarse_start: bool,
    /// Box-downsample the input by this integer factor first.
    #[arg(long, default_value_t = 1)]
    downsample: usize,
}

impl SharedArgs {
    fn colour(&self) -> ColourSettings {
        ColourSettings {
            ocio_config: self.ocio_config.clone(),
            input_colourspace: self.input_colourspace.clone(),
            working_colourspace: self.working_colourspace.clone(),
        }
    }

    fn peak(&self) -> PeakRule {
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

    fn solver(&self) -> SolverParams {
        let mut solver = SolverParams::default();
        if let Some(t) = self.tolerance {
            solver.tolerance = Some(t);
            solver.gap_tolerance = 0.0;
        }
        if let Some(g) = self.gap_tolerance {
            solver.gap_tolerance = g;
        }
        if let Some(m) = self.max_iterations {
            solver.max_iterations = m;
        }
        solver.require_convergence = self.require_convergence;
        solver.method = self.method.into();
        solver.coarse_start = !self.no_coarse_start;
        solver
    }
}

#[derive(Args)]
struct JobArgs {
    /// Input image: OpenEXR, Radiance .hdr, PFM, 16-bit PNG or TIFF.
    input: PathBuf,
    /// Output folder (created if missing).
    #[arg(short, long, default_value = "out")]
    output: PathBuf,
    /// Write into a non-empty output folder.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    display: DisplayArgs,
    #[command(flatten)]
    shared: SharedArgs,
    /// EXR part (layer) to read.
    #[arg(long)]
    part: Option<String>,
    /// Fail on NaN, infinite or negative samples instead of setting them to 0.
    #[arg(long)]
    strict: bool,
    /// Memory budget in MiB (default: half the machine's memory).
    #[arg(long, value_name = "MIB")]
    max_memory: Option<u64>,
}

#[derive(Args)]
struct DecomposeArgs {
    #[command(flatten)]
    job: JobArgs,
    /// Write every view of the cone, not only the centre and corners.
    #[arg(long)]
    all_views: bool,
    /// Write the views as 32-bit float EXRs (default: half floats, which
    /// hold 11 significant bits and write about 5x faster, unless a value
    /// falls outside half's normal range).
    #[arg(long)]
    float_views: bool,
    /// Compression of every EXR written (all lossless). Default: none for
    /// the 32-bit float layers (PIZ packs them only 1.6x, at half the
    /// write time of a 4K frame), PIZ for the half-float views (3.1x).
    #[arg(long, value_enum, value_name = "C")]
    exr_compression: Option<CliCompression>,
    /// Also write the solved problem as JSON (for reference solvers).
    #[arg(long, value_name = "FILE")]
    dump_problem: Option<PathBuf>,
    /// Decomposition: the tomographic optimum or the Seetzen-style heuristic.
    #[arg(long, value_enum, default_value = "tomographic")]
    mode: CliMode,
    /// Resample drive images to this printer resolution (dots per inch).
    #[arg(long, value_name = "DPI")]
    print_dpi: Option<f64>,
    /// Registration marks in a margin around each drive image.
    #[arg(long)]
    marks: bool,
    /// Mirror drive images left-right (printing on the film's back).
    #[arg(long)]
    mirror: bool,
    /// Solve in overlapping tiles with this core size in pixels (96 px
    /// halo); without it, tiles are used only when the solve would exceed
    /// --max-memory.
    #[arg(long, value_name = "PX")]
    tile: Option<usize>,
}

impl JobArgs {
    fn config(&self) -> DecomposeConfig {
        DecomposeConfig {
            input: self.input.clone(),
            output_dir: self.output.clone(),
            display: self.display.source(),
            overrides: self.display.overrides(),
            colour: self.shared.colour(),
            peak: self.shared.peak(),
            solver: self.shared.solver(),
            part: self.part.clone(),
            sample_rule: if self.strict {
                SampleRule::Strict
            } else {
                SampleRule::ClampToZero
            },
            max_memory_mib: self
                .max_memory
                .unwrap_or_else(pipeline::default_max_memory_mib),
            force: self.force,
            downsample: self.shared.downsample,
            ..DecomposeConfig::default()
        }
    }
}

impl DecomposeArgs {
    fn config(&self) -> DecomposeConfig {
        DecomposeConfig {
            all_views: self.all_views,
            float_views: self.float_views,
            exr_compression: self.exr_compression.map(Into::into),
            dump_problem: self.dump_problem.clone(),
            mode: self.mode.into(),
            tile_px: self.tile,
            print: l3d_hdr::PrintOptions {
                dpi: self.print_dpi,
                marks: self.marks,
                mirror: self.mirror,
            },
            ..self.job.config()
        }
    }
}

fn stage_spinner(quiet: bool) -> ProgressBar {
    if quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new_spinner();
        b.enable_steady_tick(Duration::from_millis(120));
        b
    }
}

fn run_compare(args: &CompareArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    let mut cfg = l3d_hdr::compare::CompareConfig {
        job: args.job.config(),
        halo_radius_mm: args.halo_radius_mm,
        error_map_max_log10: args.error_max_log10,
        ..Default::default()
    };
    if let Some(t) = args.threshold_log10 {
        cfg.threshold_log10 = t;
    }
    let bar = stage_spinner(quiet);
    let report = l3d_hdr::compare::run(&cfg, &mut |p| {
        if let Progress::Stage(s) = p {
            bar.set_message(s.to_string());
        }
    });
    bar.finish_and_clear();
    let r = report?;
    if !quiet {
        println!("l3d-hdr compare: {}", cfg.job.input.display());
        println!(
            "  display    {} ({}x{} solved)",
            r.display.name, r.width, r.height
        );
        for m in &r.modes {
            println!(
                "  {:<12} J {:.4e}  PSNR(log10) {:.2} dB  PU21-PSNR {:.2} dB  over thr {:.2} %  halo {}  {}time {:.2} s",
                format!("{:?}", m.mode).to_lowercase(),
                m.objective,
                m.cone.psnr_log10_db,
                m.cone.pu21_psnr_db,
                100.0 * m.cone.fraction_over_threshold,
                m.halo
                    .as_ref()
                    .map_or("-".to_string(), |h| format!("{:.1} mm", h.extent_mm)),
                m.power_w.map_or(String::new(), |p| format!("power {p:.2} W  ")),
                m.time_s
            );
        }
        println!(
            "  wrote      compare.html, compare.json to {}",
            cfg.job.output_dir.display()
        );
    }
    Ok(())
}

fn run_decompose(args: &DecomposeArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    let cfg = args.config();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new_spinner();
        b.enable_steady_tick(Duration::from_millis(120));
        b
    };
    let solve_style =
        ProgressStyle::with_template("{spinner} solve   [{bar:30}] iter {pos}/{len}  {msg}")
            .expect("template")
            .progress_chars("=> ");
    let write_style =
        ProgressStyle::with_template("{spinner} write   [{bar:30}] {pos}/{len} files")
            .expect("template")
            .progress_chars("=> ");
    let tile_style = ProgressStyle::with_template(
        "{spinner} solve   [{bar:30}] tile {pos}/{len}  {elapsed} (eta {eta})",
    )
    .expect("template")
    .progress_chars("=> ");
    let mut mode = None;
    let outcome = pipeline::decompose(&cfg, &mut |p| match p {
        Progress::Stage(s) => {
            if s != Stage::Solve && s != Stage::Write {
                bar.set_style(ProgressStyle::default_spinner());
                bar.set_message(s.to_string());
            }
            mode = Some(s);
        }
        Progress::Solver(st) => {
            if mode == Some(Stage::Solve) && st.iteration == 1 {
                bar.set_style(solve_style.clone());
                bar.set_length(st.max_iterations as u64);
            }
            if st.iteration % 16 == 1 {
                bar.set_position(st.iteration as u64);
                bar.set_message(match st.gap {
                    Some(g) => format!(
                        "optimality {:.2e}, within {:.1e}",
                        st.optimality,
                        l3d_hdr::relative_gap(st.objective, g)
                    ),
                    None => format!("optimality {:.2e}", st.optimality),
                });
            }
        }
        Progress::Writing { done, total } => {
            if done <= 1 {
                bar.set_style(write_style.clone());
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
        Progress::Tiles { done, total } => {
            if done == 0 {
                bar.set_style(tile_style.clone());
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
    });
    bar.finish_and_clear();
    let outcome = outcome?;
    if !quiet {
        let r = &outcome.report;
        println!("l3d-hdr decompose: {}", r.input.path.display());
        println!(
            "  display    {} ({} layers, {}x{} views over {} deg, range {:.0}:1)",
            r.display.name,
            r.display.layer.len(),
            r.display.views.n,
            r.display.views.n,
            r.display.views.fov_deg,
            r.target.dynamic_range
        );
        println!(
            "  image      {}x{} solved at {}x{}, clipped {:.3}% black / {:.3}% peak",
            r.input.width,
            r.input.height,
            r.input.solved_width,
            r.input.solved_height,
            100.0 * r.target.clipped_low_fraction,
            100.0 * r.target.clipped_high_fraction
        );
        println!(
            "  colour     {} -> {}{}",
            r.colour.input_colourspace,
            r.colour.working_colourspace,
            if r.colour.working_chromaticities.is_some() {
                " (EXR outputs tagged with its chromaticities)"
            } else {
                " (no chromaticities known: EXR outputs untagged)"
            }
        );
        println!(
            "  exposure   {}: scale {:.4e}, clipping error {:.3e} nepers^2 per pixel, {:.3}% of pixels zero",
            r.target.peak_rule.label(),
            r.target.scale,
            r.target.clipping_error_np2,
            100.0 * r.target.zero_fraction
        );
        println!(
            "  solver     {} iterations, objective {:.6e}, optimality {:.2e} ({})",
            r.solver.iterations,
            r.objective,
            r.optimality,
            if r.config.mode == l3d_hdr::Mode::Heuristic {
                "heuristic, not an optimum"
            } else if r.solver.converged {
                "converged"
            } else {
                "NOT converged"
            }
        );
        if let Some(c) = &r.solver.coarse {
            println!(
                "  start      coarse solve at {}x{}: {} iterations, {:.2} s",
                c.width, c.height, c.iterations, c.time_s
            );
        }
        if let Some(rel) = r.solver.relative_gap {
            println!(
                "  certified  objective within {:.2e} of the optimum (duality gap {:.2e})",
                rel,
                r.solver.gap.unwrap_or(f64::NAN)
            );
        }
        println!(
            "  error      RMS {:.4} nepers, PSNR(log10 Y) {:.2} dB over the cone, max {:.3} log10",
            r.metrics.rms_log_error, r.metrics.psnr_log10_db, r.metrics.max_abs_error_log10
        );
        if let Some(t) = &r.solver.tiles {
            println!(
                "  tiles      {} tiles of {} px (+{} px halo), slowest {} iterations, {} iterations in all, {}",
                t.count,
                t.plan.core_px,
                t.plan.halo_px,
                t.max_tile_iterations,
                t.total_iterations,
                if t.all_tiles_converged {
                    "every tile converged"
                } else {
                    "NOT every tile converged"
                }
            );
        }
        if let Some(b) = &r.backlight {
            println!(
                "  backlight  {} LEDs, {:.2} W of {:.1} W{}, levels {:.4}..{:.4}{}",
                b.leds,
                b.power_w,
                b.full_power_w,
                b.power_cap_w
                    .map_or(String::new(), |c| format!(" (cap {c} W)")),
                b.level_min,
                b.level_max,
                r.solver
                    .led_optimality
                    .map_or(String::new(), |o| format!(", LED optimality {o:.2e}"))
            );
        }
        println!(
            "  wrote      {} files to {}",
            r.outputs.len(),
            outcome.output_dir.display()
        );
        println!(
            "  time       {:.2} s (solve {:.2} s)",
            r.total_time_s,
            r.timings_s.get("solve").copied().unwrap_or(0.0)
        );
    }
    Ok(())
}

fn run_mtf(a: &MtfArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    use l3d_hdr::Mode;
    let sweep_gap_mm = match &a.sweep {
        None => Vec::new(),
        Some(s) => {
            let (name, values) = s.split_once('=').ok_or_else(|| {
                l3d_hdr::Error::param(format!("--sweep must look like gap=0,1,2 (got '{s}')"))
            })?;
            if name.trim() != "gap" {
                return Err(l3d_hdr::Error::param(format!(
                    "--sweep supports 'gap' (mm), got '{name}'"
                )));
            }
            values
                .split(',')
                .map(|v| {
                    v.trim().parse::<f64>().map_err(|_| {
                        l3d_hdr::Error::param(format!("--sweep gap value '{v}' is not a number"))
                    })
                })
                .collect::<Result<Vec<f64>, _>>()?
        }
    };
    let cfg = l3d_hdr::mtf::MtfConfig {
        display: a.display.source(),
        overrides: a.display.overrides(),
        modes: match a.mode {
            MtfMode::Tomographic => vec![Mode::Tomographic],
            MtfMode::Heuristic => vec![Mode::Heuristic],
            MtfMode::Both => vec![Mode::Tomographic, Mode::Heuristic],
        },
        modulations: a.modulation.clone(),
        viewing_distance_mm: a.viewing_distance_mm,
        sweep_gap_mm,
        ..Default::default()
    };
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0).with_style(
            ProgressStyle::with_template("{spinner} mtf     [{bar:30}] curve {pos}/{len}")
                .expect("template")
                .progress_chars("=> "),
        )
    };
    let report = l3d_hdr::mtf::run(&cfg, &a.output, a.force, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let report = report?;
    if !quiet {
        println!(
            "l3d-hdr mtf: {} ({} curves)",
            report.display.name,
            report.curves.len()
        );
        for c in report
            .curves
            .iter()
            .filter(|c| c.orientation == l3d_hdr::mtf::Orientation::Horizontal)
        {
            println!(
                "  {:40} MTF50 {:>9}  finest grille {}",
                c.label,
                c.mtf50_cycles_per_mm
                    .map(|v| format!("{v:.2}/mm"))
                    .unwrap_or_else(|| "> Nyquist".into()),
                c.finest_grille_contrast
                    .map(|v| format!("{v:.3}"))
                    .unwrap_or_else(|| "-".into())
            );
        }
        println!(
            "  wrote      {} files to {}",
            report.outputs.len(),
            a.output.display()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = if cli.quiet {
        log::LevelFilter::Error
    } else {
        match cli.verbose {
            0 => log::LevelFilter::Warn,
            1 => log::LevelFilter::Info,
            _ => log::LevelFilter::Debug,
        }
    };
    env_logger::Builder::new()
        .filter_level(level)
        .format_timestamp(None)
        .init();
    let result = match &cli.command {
        Command::Decompose(a) => run_decompose(a, cli.quiet),
        Command::Mtf(a) => run_mtf(a, cli.quiet),
        Command::Compare(a) => run_compare(a, cli.quiet),
        Command::DesignSweep(a) => run_sweep(a, cli.quiet),
        Command::Calibrate(a) => {
            l3d_hdr::calibrate::run(&a.measurements, &a.output, a.size, a.flare, a.force).map(|r| {
                if !cli.quiet {
                    let f = &r.response;
                    println!("l3d-hdr calibrate: {}", r.measurements.display());
                    println!(
                        "  fit        RMS {:.4} density, max {:.4} density over {} readings",
                        f.rms_error_density,
                        f.max_error_density,
                        f.knots.len()
                    );
                    if f.corrected_points > 0 {
                        println!(
                            "  corrected  the readings were not monotone: {} of them moved to make the response monotone",
                            f.corrected_points
                        );
                    }
                    if f.dropped_points > 0 {
                        println!("  dropped    {} readings at or below the flare level", f.dropped_points);
                    }
                    println!(
                        "  range      t_min {:.6} (black level), t_max {:.6}, contrast {:.2}:1",
                        f.t_min, f.t_max, r.contrast
                    );
                    println!("  wrote      {} ({} entries)\n\ndisplay-file snippet:\n{}", r.lut.display(), r.lut_size, r.display_snippet());
                }
            })
        }
        Command::Lut {
            command: LutCommand::Apply { image, lut, inverse, output, force, all_channels },
        } => l3d_hdr::lut::apply_exr(image, lut, *inverse, output, *force, *all_channels).map(|n| {
            if !cli.quiet {
                println!(
                    "l3d-hdr lut apply: {} channels of {} through {}{} -> {}",
                    n,
                    image.display(),
                    lut.display(),
                    if *inverse { " (inverse)" } else { "" },
                    output.display()
                );
            }
        }),
        Command::Presets => {
            PRESETS.iter().try_for_each(|(name, _)| {
                let file = l3d_hdr::display::DisplayFile::preset(name)?;
                println!("{name:12} {}", file.description);
                Ok(())
            })
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("l3d-hdr: error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
