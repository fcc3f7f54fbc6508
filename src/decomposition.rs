//! The in-memory entry point: an image in linear light and a display in,
//! the layers, the front layer's colour and the cone's error metrics out
//! ([`decompose_image`]). The file job ([`crate::pipeline::decompose`])
//! wraps the same stages: it reads and colour-manages the file, builds the
//! target, runs [`solve_stages`] and writes what they return.

use crate::chroma;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::model::Geometry;
use crate::projector::NormalOperator;
use crate::simulate::{self, ConeMetrics};
use crate::solver::{self, Bounds, IterationState, Mode, SolveInfo, SolverParams};
use crate::target::{self, PeakRule, Target};

/// An image in linear light, in the working colourspace the layers are to
/// be computed in (by default linear Rec.709: the file job converts to it
/// through OpenColorIO first).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearImage {
    pub width: usize,
    pub height: usize,
    /// Interleaved RGB, `3 * width * height` samples, row-major from the
    /// top. NaN, infinite and negative samples count as 0 (black).
    pub rgb: Vec<f32>,
    /// `Y = w . RGB`; default the Rec.709 weights.
    pub luminance_weights: [f64; 3],
}

impl LinearImage {
    /// An image of `width x height` pixels from interleaved RGB, with the
    /// Rec.709 luminance weights. Errors when the sizes do not match or
    /// the image is empty.
    pub fn new(width: usize, height: usize, rgb: Vec<f32>) -> Result<Self> {
        let image = Self {
            width,
            height,
            rgb,
            luminance_weights: crate::colour::REC709_WEIGHTS,
        };
        image.validate()?;
        Ok(image)
    }

    /// The sizes agree with the samples and the image is not empty.
    pub fn validate(&self) -> Result<()> {
        let (width, height) = (self.width, self.height);
        let n = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(3))
            .ok_or_else(|| Error::param(format!("a {width}x{height} image is too large")))?;
        if n == 0 {
            return Err(Error::param(format!(
                "the image is empty ({width}x{height})"
            )));
        }
        if self.rgb.len() != n {
            return Err(Error::param(format!(
                "a {width}x{height} RGB image needs {n} samples, got {}",
                self.rgb.len()
            )));
        }
        if !self
            .luminance_weights
            .iter()
            .all(|w| w.is_finite() && *w >= 0.0)
            || self.luminance_weights.iter().sum::<f64>() <= 0.0
        {
            return Err(Error::param(format!(
                "luminance weights must be finite, non-negative and not all 0, got {:?}",
                self.luminance_weights
            )));
        }
        Ok(())
    }

    /// The same image with other luminance weights (those of its working
    /// space, e.g. from [`crate::colour::Colour::luminance_weights`]).
    pub fn with_luminance_weights(mut self, weights: [f64; 3]) -> Self {
        self.luminance_weights = weights;
        self
    }
}

/// How [`decompose_image`] runs. Every field has a documented default.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Options {
    /// How the image's global scale is chosen (docs/model.md, "Target").
    /// Default [`PeakRule::Auto`], the least clipping error.
    pub exposure: PeakRule,
    /// The optimum of the tomographic objective, or the heuristic.
    /// Default [`Mode::Tomographic`].
    pub mode: Mode,
    /// Stopping rule and method. Default [`SolverParams::default`]: stop
    /// when the objective is proven within 0.1 % of the optimum.
    pub solver: SolverParams,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            exposure: PeakRule::Auto,
            mode: Mode::Tomographic,
            solver: SolverParams::default(),
        }
    }
}

/// An LED backlight's solution.
#[derive(Debug, Clone, PartialEq)]
pub struct Backlight {
    /// Drive level of each LED in [0, 1], row-major over the grid.
    pub levels: Vec<f64>,
    /// The backlight's luminance at every pixel centre, cd/m^2.
    pub field_cd_m2: Vec<f64>,
    /// Electrical power at these levels, W.
    pub power_w: f64,
}

/// What [`decompose_image`] computed.
#[derive(Debug, Clone)]
pub struct Decomposition {
    pub width: usize,
    pub height: usize,
    /// Luminance transmittance of every layer, front (0) first, one value
    /// per pixel.
    pub layers: Vec<Vec<f32>>,
    /// The front layer's colour transmittance, interleaved RGB.
    pub front_rgb: Vec<f32>,
    /// The LED backlight, for displays that have one.
    pub backlight: Option<Backlight>,
    /// Input units -> display cd/m^2.
    pub scale: f64,
    /// Fractions of pixels whose target luminance is clipped at black and
    /// at peak.
    pub clipped_low_fraction: f64,
    pub clipped_high_fraction: f64,
    /// The clipping error of the scale, nepers^2 per pixel with `Y > 0`.
    pub clipping_error_np2: f64,
    /// The solve: iterations, objective `J`, certificate.
    pub solver: SolveInfo,
    /// The method that produced the layers.
    pub method: &'static str,
    /// Errors over the viewing cone.
    pub metrics: ConeMetrics,
    /// Absorbances of the planes behind the front (rear layers, then the
    /// backlight plane), for rendering views.
    rear: Vec<Vec<f64>>,
}

impl Decomposition {
    /// What a viewer sees at angles `(theta_x, theta_y)` in degrees, as
    /// planar R, G, B in the input's units.
    pub fn render_view(&self, display: &Display, theta_deg: (f64, f64)) -> [Vec<f32>; 3] {
        let rear: Vec<&[f64]> = self.rear.iter().map(|p| p.as_slice()).collect();
        simulate::render_view_rgb(
            display,
            self.width,
            self.height,
            &self.front_rgb,
            &rear,
            theta_deg,
            self.scale,
        )
    }
}

/// Decompose `image` for `display`: the library's entry point. The image
/// is in linear light in its working space; the result holds the layers'
/// transmittances, the front layer's colour, the backlight of an LED
/// display, and the solve's certificate and metrics.
pub fn decompose_image(
    image: &LinearImage,
    display: &Display,
    options: &Options,
) -> Result<Decomposition> {
    image.validate()?;
    let (w, h) = (image.width, image.height);
    let mut rgb = image.rgb.clone();
    crate::io::read::apply_sample_rule(&mut rgb);
    let y = crate::colour::luminance(&rgb, image.luminance_weights);
    let tgt = target::build(&y, w, h, display, options.exposure)?;
    drop(y);
    let stages = solve_stages(
        display,
        &tgt,
        &mut rgb,
        options.mode,
        &options.solver,
        None,
        None,
        true,
        &mut |_| {},
    )?;
    let Stages {
        solved,
        info,
        method,
        metrics,
    } = stages;
    let (layers, rear, backlight) = match solved {
        Solved::Whole(s) => {
            let t: Vec<Vec<f32>> = s
                .layers
                .iter()
                .map(|a| a.iter().map(|&v| (-v).exp() as f32).collect())
                .collect();
            let rear = s.rear_planes();
            let backlight = s.led.map(|l| Backlight {
                levels: l.levels,
                field_cd_m2: l.field_cd_m2,
                power_w: l.power_w,
            });
            (t, rear, backlight)
        }
        Solved::Tiled(_) => unreachable!("decompose_image plans no tiles"),
    };
    Ok(Decomposition {
        width: w,
        height: h,
        layers,
        front_rgb: rgb,
        backlight,
        scale: tgt.scale,
        clipped_low_fraction: tgt.clipped_low_fraction,
        clipped_high_fraction: tgt.clipped_high_fraction,
        clipping_error_np2: tgt.clipping_error,
        solver: info,
        method,
        metrics: metrics.expect("the cone is simulated"),
        rear,
    })
}

/// The stages of a job, in the order they run; their names key the
/// reports' `timings_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    ColourSetup,
    Read,
    Colour,
    Target,
    Solve,
    /// One mode's solve in `compare`.
    SolveMode(crate::solver::Mode),
    /// `compare`'s quality-power frontier (LED displays).
    Frontier,
    Chroma,
    Simulate,
    Write,
    Report,
}

impl Stage {
    /// The stage's name, as progress messages and `timings_s` give it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::ColourSetup => "colour setup",
            Stage::Read => "read",
            Stage::Colour => "colour",
            Stage::Target => "target",
            Stage::Solve => "solve",
            Stage::SolveMode(crate::solver::Mode::Tomographic) => "solve tomographic",
            Stage::SolveMode(crate::solver::Mode::Heuristic) => "solve heuristic",
            Stage::Frontier => "frontier",
            Stage::Chroma => "chroma",
            Stage::Simulate => "simulate",
            Stage::Write => "write",
            Stage::Report => "report",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A solve's result: the whole image's (the solver's `f64` layers), or a
/// tiled one's (`f32` layers, the rear mean).
pub(crate) enum Solved {
    Whole(solver::LuminanceDecomposition),
    Tiled(solver::tiled::TiledSolution),
}

/// What the solve, chroma and simulate stages produce.
pub(crate) struct Stages {
    pub solved: Solved,
    pub info: SolveInfo,
    pub method: &'static str,
    /// The cone's error, where it was simulated.
    pub metrics: Option<ConeMetrics>,
}

/// Events of [`solve_stages`], for progress reports.
pub(crate) enum StageEvent<'a> {
    Stage(Stage),
    Solver(&'a IterationState),
    Tiles { done: usize, total: usize },
}

/// Solve the luminance target on `display` (whole, or in the tiles of
/// `plan`), turn `rgb` (the working-space image, interleaved) into the
/// front layer's colour transmittance in place, and measure the cone
/// where `simulate` says so.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_stages(
    display: &Display,
    tgt: &Target,
    rgb: &mut [f32],
    mode: Mode,
    params: &SolverParams,
    plan: Option<solver::tiled::TilePlan>,
    continuation: Option<&solver::Continuation>,
    simulate: bool,
    progress: &mut dyn FnMut(StageEvent),
) -> Result<Stages> {
    if plan.is_some() && continuation.is_some() {
        return Err(Error::param(
            "a sequence frame is solved whole, not in tiles: raise --max-memory",
        ));
    }
    let (w, h) = (tgt.width, tgt.height);
    progress(StageEvent::Stage(Stage::Solve));
    let geometry = Geometry::new(display, w, h);
    let bounds = Bounds::of_display(display);
    // Banded per axis: small whatever the image size.
    let op = NormalOperator::new(geometry.clone());
    let mut solved = match plan {
        Some(plan) => Solved::Tiled(solver::tiled::solve(
            display,
            &op,
            &tgt.absorbance,
            params,
            &plan,
            &mut |done, total| progress(StageEvent::Tiles { done, total }),
            &mut |_| {},
        )?),
        None => Solved::Whole(solver::decompose_luminance(
            display,
            &op,
            &tgt.absorbance,
            mode,
            params,
            continuation,
            &mut |s| progress(StageEvent::Solver(s)),
        )?),
    };
    let (info, method) = match &solved {
        Solved::Tiled(s) => (s.info.clone(), solver::tiled::METHOD),
        Solved::Whole(s) => (s.info.clone(), s.method),
    };

    // The image becomes the front layer's colour transmittance, in place.
    progress(StageEvent::Stage(Stage::Chroma));
    match &mut solved {
        Solved::Tiled(s) => {
            chroma::front_transmittance_in_place(rgb, &s.rear_mean, tgt.scale, display, bounds[0]);
            s.rear_mean = Vec::new();
        }
        Solved::Whole(s) => chroma::front_transmittance_in_place(
            rgb,
            &s.rear_view_mean(&op),
            tgt.scale,
            display,
            bounds[0],
        ),
    }

    progress(StageEvent::Stage(Stage::Simulate));
    let metrics = simulate.then(|| match &solved {
        Solved::Tiled(s) => {
            let planes: Vec<&[f32]> = s.layers.iter().map(|l| l.as_slice()).collect();
            simulate::cone_metrics(&geometry, &planes, &tgt.absorbance, display)
        }
        Solved::Whole(s) => {
            simulate::cone_metrics(&geometry, &s.planes(), &tgt.absorbance, display)
        }
    });
    Ok(Stages {
        solved,
        info,
        method,
        metrics,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::display::DisplayFile;

    fn scene(w: usize, h: usize) -> Vec<f32> {
        (0..w * h)
            .flat_map(|p| {
                let (x, y) = ((p % w) as f32 / w as f32, (p / w) as f32 / h as f32);
                let v = 0.05 + 3.0 * x * y + if (x - 0.5).abs() < 0.1 { 5.0 } else { 0.0 };
                [v, 0.8 * v, 0.6 * v]
            })
            .collect()
    }

    #[test]
    fn sizes_are_checked() {
        assert!(LinearImage::new(0, 4, vec![]).is_err());
        let e = LinearImage::new(4, 4, vec![0.0; 47])
            .unwrap_err()
            .to_string();
        assert!(e.contains("48") && e.contains("47"), "{e}");
        let mut img = LinearImage::new(2, 2, vec![1.0; 12]).unwrap();
        img.rgb.pop();
        let display = DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        assert!(decompose_image(&img, &display, &Options::default()).is_err());
    }

    #[test]
    fn the_centre_view_reproduces_the_image_where_it_is_in_range() {
        let (w, h) = (48, 32);
        let display = DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let img = LinearImage::new(w, h, scene(w, h)).unwrap();
        let d = decompose_image(&img, &display, &Options::default()).unwrap();
        assert!(d.solver.converged, "{:?}", d.solver);
        assert_eq!(d.layers.len(), display.layers.len());
        assert!(
            (d.solver.objective - d.metrics.mse_log).abs() < 1e-6 * d.solver.objective.max(1e-9)
        );
        let [r, _, _] = d.render_view(&display, (0.0, 0.0));
        // Unclipped pixels come back within the cone's error.
        let lo = display.black_cd_m2() / d.scale;
        let hi = display.peak_cd_m2() / d.scale;
        let mut worst = 0f64;
        for (got, px) in r.iter().zip(img.rgb.chunks_exact(3)) {
            let want = px[0] as f64;
            if want > 2.0 * lo && want < 0.5 * hi {
                worst = worst.max((*got as f64 / want).ln().abs());
            }
        }
        assert!(worst < 0.4, "worst log error {worst}");
    }
}
