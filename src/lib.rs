//! l3d-hdr: tomographic layer decomposition for stacked-attenuator HDR
//! displays (Wetzstein et al. 2011, "Layered 3D"), with the forward model of
//! `docs/model.md`.
//!
//! # In memory
//!
//! [`decompose_image`] takes an image in linear light, a [`Display`] and
//! [`Options`], and returns the layers' transmittances, the front layer's
//! colour and the certificate of the solve:
//!
//! ```
//! use l3d_hdr::{decompose_image, DisplayFile, LinearImage, Options};
//!
//! // A small HDR scene: a gradient with a bright bar, linear Rec.709.
//! let (w, h) = (48, 32);
//! let rgb: Vec<f32> = (0..w * h)
//!     .flat_map(|p| {
//!         let x = (p % w) as f32 / w as f32;
//!         let v = 0.05 + 2.0 * x + if (x - 0.7).abs() < 0.05 { 20.0 } else { 0.0 };
//!         [v, 0.9 * v, 0.8 * v]
//!     })
//!     .collect();
//! let image = LinearImage::new(w, h, rgb)?;
//! // Three printed films 36:1 overall, viewed over a 7x7 cone.
//! let display = DisplayFile::preset("paper-hdr-3")?.resolve(&Default::default())?;
//! let d = decompose_image(&image, &display, &Options::default())?;
//!
//! assert_eq!(d.layers.len(), 3);
//! assert!(d.solver.converged); // proven within 0.1 % of the optimum
//! let [red, _green, _blue] = d.render_view(&display, (0.0, 0.0));
//! assert_eq!(red.len(), w * h);
//! # Ok::<(), l3d_hdr::Error>(())
//! ```
//!
//! # From files
//!
//! The command-line jobs are library functions too: [`pipeline::decompose`]
//! (read, colour-manage, decompose, write layers, views and the report),
//! [`compare::run`], [`sweep::run`], [`mtf::run`], [`dof::run`], [`calibrate::run`],
//! [`lut::apply_exr`], and for light fields (the multi-layer 3D display)
//! [`lightfield::run`] and [`lightfield::render::run`]; in memory,
//! [`lightfield::decompose_lightfield`]. `default-features = false` leaves out the
//! command-line dependencies (clap, indicatif, env_logger).
//!
//! # The stages
//!
//! One module per stage, in the order the file job runs them:
//!
//! | stage | module |
//! |---|---|
//! | read the input image | `io::read` |
//! | box-mean downsampling (`--downsample`, the coarse start's target) | `resample` |
//! | colour management (OpenColorIO) | [`colour`] |
//! | luminance target, exposure, clipping | `target` |
//! | display description and presets | [`display`] |
//! | geometry of the viewing cone | `model` |
//! | projector and normal operator | `projector`, `banded` |
//! | the tomographic solver and the heuristic | `solver` |
//! | chrominance onto the front layer | `chroma` |
//! | simulated views and error metrics | `simulate` |
//! | the stages above, in memory | [`decomposition`] |
//! | response LUTs (transmittance -> drive) | [`lut`] |
//! | print preparation: DPI, marks, mirror, layout page | `print` |
//! | writing layers, views and the report | `io::write`, [`report`] |
//! | 8-bit sRGB previews and their tone map | `preview` |
//! | the whole `decompose` job | [`pipeline`] |
//! | MTF reports and the contrast-resolution chart | [`mtf`], `plot` |
//! | step-wedge calibration, LUT writing | [`calibrate`] |
//! | LED backlights: grid, PSF, field, power | `backlight` |
//! | optimum against heuristic, side by side | [`compare`] |
//! | one display parameter swept over images | [`sweep`] |
//! | light fields: views, renderer, decomposition, report | [`lightfield`] |
//! | depth-of-field bounds of layered and barrier displays | [`dof`] |
//! | motion between sequence frames, and the warp along it | `motion` |
//!
//! The unlinked stages are internal: the `internals` feature makes them
//! public for this crate's own tests and benchmarks, with no stability
//! promise.
#![deny(unsafe_code)]

// Internal stages: public with the `internals` feature (this crate's
// tests and benchmarks, no stability promise), crate-private otherwise.
// Written out one by one so that rustfmt reaches every file.
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod backlight;
#[cfg(not(feature = "internals"))]
pub(crate) mod backlight;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod banded;
#[cfg(not(feature = "internals"))]
pub(crate) mod banded;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod chroma;
#[cfg(not(feature = "internals"))]
pub(crate) mod chroma;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod io;
#[cfg(not(feature = "internals"))]
pub(crate) mod io;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod memory;
#[cfg(not(feature = "internals"))]
pub(crate) mod memory;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod metrics;
#[cfg(not(feature = "internals"))]
pub(crate) mod metrics;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod model;
#[cfg(not(feature = "internals"))]
pub(crate) mod model;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod motion;
#[cfg(not(feature = "internals"))]
pub(crate) mod motion;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod plot;
#[cfg(not(feature = "internals"))]
pub(crate) mod plot;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod preview;
#[cfg(not(feature = "internals"))]
pub(crate) mod preview;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod print;
#[cfg(not(feature = "internals"))]
pub(crate) mod print;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod projector;
#[cfg(not(feature = "internals"))]
pub(crate) mod projector;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod resample;
#[cfg(not(feature = "internals"))]
pub(crate) mod resample;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod simulate;
#[cfg(not(feature = "internals"))]
pub(crate) mod simulate;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod solver;
#[cfg(not(feature = "internals"))]
pub(crate) mod solver;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod target;
#[cfg(not(feature = "internals"))]
pub(crate) mod target;

pub mod calibrate;
pub mod colour;
pub mod compare;
pub mod config;
pub mod decomposition;
pub mod display;
pub mod dof;
pub mod error;
pub mod frontier;
pub mod lightfield;
pub mod lut;
pub mod mtf;
pub mod pipeline;
pub mod report;
pub mod sequence;
pub mod stream;
pub mod sweep;

pub use config::{DecomposeConfig, DisplaySource};
pub use decomposition::{decompose_image, Backlight, Decomposition, LinearImage, Options, Stage};
pub use display::{Display, DisplayFile, DisplayOverrides};
pub use error::{Error, Result};
pub use io::default_max_memory_mib;
pub use io::write::ExrCompression;
pub use io::write::{remove_unfinished_outputs, UnfinishedOutputsRemoved, LOCK_FILE};
pub use io::SampleRule;
pub use metrics::{ErrorSources, Outliers, PixelClass};
pub use print::PrintOptions;
pub use simulate::{ConeMetrics, ViewMetrics};
pub use solver::metric::StepMetric;
/// Halo (pixels) solved around each tile's core.
pub use solver::tiled::DEFAULT_HALO_PX as TILE_HALO_PX;
pub use solver::{
    relative_gap, Continuation, GapRule, IterationState, Method, Mode, Precision, SolveInfo,
    SolverParams, StopRule,
};
pub use target::PeakRule;

/// Version of this tool, as written into reports.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
