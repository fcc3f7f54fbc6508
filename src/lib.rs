//! l3d-hdr: tomographic layer decomposition for stacked-attenuator HDR
//! displays (Wetzstein et al. 2011, "Layered 3D"), with the forward model of
//! `docs/model.md`.
//!
//! The pipeline, one module per stage (see `ARCHITECTURE.md`):
//!
//! | stage | module |
//! |---|---|
//! | read the input image | [`io::read`] |
//! | colour management (OpenColorIO) | [`colour`] |
//! | luminance target, peak scaling, clipping | [`target`] |
//! | display description and presets | [`display`] |
//! | geometry of the viewing cone | [`model`] |
//! | projector and normal operator | [`projector`], [`banded`] |
//! | the tomographic solver | [`solver`] |
//! | chrominance onto the front layer | [`chroma`] |
//! | simulated views and error metrics | [`simulate`] |
//! | response LUTs (transmittance -> drive) | [`lut`] |
//! | print preparation: DPI, marks, mirror, layout page | [`print`] |
//! | writing layers, views and the report | [`io::write`], [`report`] |
//! | the whole `decompose` job | [`pipeline`] |
//! | MTF reports and the contrast-resolution chart | [`mtf`], [`plot`] |
//! | step-wedge calibration, LUT writing | [`calibrate`] |
//! | LED backlights: grid, PSF, field, power | [`backlight`] |
//! | optimum against heuristic, side by side | [`compare`] |
//! | one display parameter swept over images | [`sweep`] |
#![deny(unsafe_code)]

pub mod backlight;
pub mod banded;
pub mod calibrate;
pub mod chroma;
pub mod colour;
pub mod compare;
pub mod display;
pub mod error;
pub mod io;
pub mod lut;
pub mod model;
pub mod mtf;
pub mod pipeline;
pub mod plot;
pub mod print;
pub mod projector;
pub mod report;
pub mod simulate;
pub mod solver;
pub mod sweep;
pub mod target;

pub use error::{Error, Result};

/// Version of this tool, as written into reports.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
