//! Colour management through OpenColorIO (`ocio-rs`, built from source).
//!
//! Input samples are converted from the input colourspace to a linear
//! working space (by default OCIO's `Linear Rec.709 (sRGB)`), where the
//! luminance/chrominance split and the solve happen; layers and views are
//! written in that space. The luminance weights are the `Y` row of the
//! working space's RGB -> CIE XYZ (D65) matrix, obtained by pushing the
//! unit primaries through OCIO (working -> the config's `aces_interchange`
//! role -> OCIO's built-in `ACES-AP0_to_CIE-XYZ-D65_BFD`), so they follow
//! whatever working space and config are chosen; no coefficients are typed
//! in here.
//!
//! An input whose primaries match no colourspace of the config (an EXR
//! `chromaticities` attribute such as sRGB primaries adapted to D50) is
//! converted by its own matrix: RGB -> CIE XYZ built from the primaries and
//! white point, then the Bradford chromatic adaptation from its white to
//! D65, applied as an OCIO `MatrixTransform` in front of the inverse of the
//! same built-in `ACES-AP0_to_CIE-XYZ-D65_BFD` and the config's
//! `aces_interchange` -> working conversion. Bradford is the transform
//! OCIO's built-in config uses: its AP0 -> XYZ D65 matrix is the AP0
//! primaries' matrix followed by Bradford from the ACES white to D65, which
//! the tests check against the built-in to 1e-6.

use crate::error::{Error, Result};
use nalgebra::{Matrix3, Vector3};
use ocio_rs::transform::{BuiltinTransform, ColorSpaceTransform, GroupTransform, MatrixTransform};
use ocio_rs::{Config, TransformDirection};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// OCIO's built-in default config (the CG config).
pub const BUILTIN_CONFIG: &str = "ocio://default";
/// Default input and working space for linear files.
pub const DEFAULT_LINEAR: &str = "Linear Rec.709 (sRGB)";
/// Default input space for display-encoded integer files (PNG/TIFF).
pub const DEFAULT_ENCODED: &str = "sRGB - Texture";

/// Rec.709 luminance weights, derived from its primaries and D65 (the values
/// `Colour::luminance_weights` derives through OCIO; tests/colour_reference.rs
/// checks them). Used where an image has no colourspace to speak of, as a
/// measured PSF.
pub const REC709_WEIGHTS: [f64; 3] = [0.212639, 0.715169, 0.072192];
const AP0_TO_XYZ_D65: &str = "UTILITY - ACES-AP0_to_CIE-XYZ-D65_BFD";

/// CIE 1931 xy of D65 as OCIO's built-in transforms use it.
pub const D65_XY: [f64; 2] = [0.3127, 0.3290];

/// The Bradford cone response matrix (Lam 1985), as OCIO builds its
/// chromatic adaptations.
const BRADFORD: [[f64; 3]; 3] = [
    [0.8951, 0.2664, -0.1614],
    [-0.7502, 1.7135, 0.0367],
    [0.0389, -0.0685, 1.0296],
];

/// Primaries and white point of an RGB space in CIE 1931 xy, as an EXR
/// `chromaticities` attribute carries them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chromaticities {
    pub red: [f64; 2],
    pub green: [f64; 2],
    pub blue: [f64; 2],
    pub white: [f64; 2],
}

/// Named colourspaces of OCIO's built-in CG config and their
/// chromaticities, matched to 2e-3 in x and y.
const KNOWN_CHROMATICITIES: &[(&str, [f64; 8])] = &[
    (
        "Linear Rec.709 (sRGB)",
        [0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290],
    ),
    (
        "Linear Rec.2020",
        [0.708, 0.292, 0.170, 0.797, 0.131, 0.046, 0.3127, 0.3290],
    ),
    (
        "Linear P3-D65",
        [0.680, 0.320, 0.265, 0.690, 0.150, 0.060, 0.3127, 0.3290],
    ),
    (
        "ACES2065-1",
        [0.7347, 0.2653, 0.0, 1.0, 0.0001, -0.077, 0.32168, 0.33767],
    ),
    (
        "ACEScg",
        [0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767],
    ),
];

fn xy_to_xyz(xy: [f64; 2]) -> Vector3<f64> {
    Vector3::new(xy[0] / xy[1], 1.0, (1.0 - xy[0] - xy[1]) / xy[1])
}

/// The Bradford adaptation of XYZ from white `src_xy` to white `dst_xy`.
pub fn bradford_adaptation(src_xy: [f64; 2], dst_xy: [f64; 2]) -> Matrix3<f64> {
    let b = Matrix3::from_fn(|i, j| BRADFORD[i][j]);
    let binv = b.try_inverse().expect("the Bradford matrix is invertible");
    let s = b * xy_to_xyz(src_xy);
    let d = b * xy_to_xyz(dst_xy);
    binv * Matrix3::from_diagonal(&d.component_div(&s)) * b
}

/// Row-major 3x3 as a 4x4 OCIO matrix.
fn matrix44(m: &Matrix3<f64>) -> [f64; 16] {
    let mut out = [0.0; 16];
    for i in 0..3 {
        for j in 0..3 {
            out[4 * i + j] = m[(i, j)];
        }
    }
    out[15] = 1.0;
    out
}

impl Chromaticities {
    /// From the eight numbers r x, r y, g x, g y, b x, b y, w x, w y.
    pub fn from_array(v: [f64; 8]) -> Self {
        Self {
            red: [v[0], v[1]],
            green: [v[2], v[3]],
            blue: [v[4], v[5]],
            white: [v[6], v[7]],
        }
    }

    fn to_array(self) -> [f64; 8] {
        [
            self.red[0],
            self.red[1],
            self.green[0],
            self.green[1],
            self.blue[0],
            self.blue[1],
            self.white[0],
            self.white[1],
        ]
    }

    /// The values in plain numbers, for messages and the report.
    pub fn describe(&self) -> String {
        let f = |p: [f64; 2]| format!("({}, {})", p[0], p[1]);
        format!(
            "red {} green {} blue {} white {}",
            f(self.red),
            f(self.green),
            f(self.blue),
            f(self.white)
        )
    }

    /// The built-in config's colourspace with these chromaticities, if any.
    pub fn known_colourspace(&self) -> Option<&'static str> {
        let got = self.to_array();
        KNOWN_CHROMATICITIES
            .iter()
            .find(|(_, k)| k.iter().zip(&got).all(|(a, b)| (a - b).abs() < 2e-3))
            .map(|(n, _)| *n)
    }

    /// RGB -> CIE XYZ for this space, normalised so that RGB (1, 1, 1) has
    /// Y = 1 (SMPTE RP 177). Degenerate values are an error naming them:
    /// non-finite numbers, a white point with y <= 0, collinear primaries,
    /// and a white point outside the primaries' triangle.
    pub fn rgb_to_xyz(&self) -> std::result::Result<Matrix3<f64>, String> {
        let bad = |why: &str| format!("chromaticities {} {why}", self.describe());
        if self.to_array().iter().any(|v| !v.is_finite()) {
            return Err(bad("are not all finite numbers"));
        }
        if self.white[1] <= 0.0 {
            return Err(bad("have a white point with y <= 0"));
        }
        // Columns (x, y, 1 - x - y): the primaries on the plane x + y + z = 1.
        let col = |p: [f64; 2]| Vector3::new(p[0], p[1], 1.0 - p[0] - p[1]);
        let p = Matrix3::from_columns(&[col(self.red), col(self.green), col(self.blue)]);
        // The determinant is twice the triangle's area in the xy plane
        // (times a constant); a real gamut has an area of at least 1e-4.
        if p.determinant().abs() < 1e-6 {
            return Err(bad("have collinear primaries (a gamut of no area)"));
        }
        let pinv = p
            .try_inverse()
            .ok_or_else(|| bad("have collinear primaries (a gamut of no area)"))?;
        // The white's barycentric weights: all positive when it lies inside
        // the triangle.
        let s = pinv * col(self.white);
        if s.iter().any(|v| *v <= 0.0) {
            return Err(bad("have a white point outside the primaries' triangle"));
        }
        let scale = Vector3::new(s[0], s[1], s[2]) / self.white[1];
        Ok(p * Matrix3::from_diagonal(&scale))
    }

    /// RGB -> CIE XYZ, Bradford-adapted from this space's white to D65.
    pub fn rgb_to_xyz_d65(&self) -> std::result::Result<Matrix3<f64>, String> {
        Ok(bradford_adaptation(self.white, D65_XY) * self.rgb_to_xyz()?)
    }
}

/// How input samples are interpreted.
#[derive(Debug, Clone, PartialEq)]
pub enum InputSpace {
    /// A colourspace of the config.
    Named(String),
    /// An RGB space given by its chromaticities; the matrix is its
    /// RGB -> CIE XYZ (D65, Bradford-adapted).
    Primaries {
        chromaticities: Chromaticities,
        to_xyz_d65: Matrix3<f64>,
    },
}

impl InputSpace {
    /// What the report calls it.
    pub fn label(&self) -> String {
        match self {
            InputSpace::Named(n) => n.clone(),
            InputSpace::Primaries { chromaticities, .. } => format!(
                "RGB with chromaticities {} (Bradford-adapted to D65)",
                chromaticities.describe()
            ),
        }
    }
}

/// What the user asked for.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ColourSettings {
    /// An OCIO config file, or one of OpenColorIO's built-in configs by its
    /// URI (`ocio://studio-config-latest`, whose displays include
    /// `Rec.2100-HLG - Display`); `None` = the built-in default config.
    pub ocio_config: Option<PathBuf>,
    /// Input colourspace; `None` = what the file declares, else the default.
    pub input_colourspace: Option<String>,
    /// Working (and output) colourspace; `None` = `Linear Rec.709 (sRGB)`
    /// (or the config's `scene_linear` role if it has no such space).
    pub working_colourspace: Option<String>,
}

/// The colour decisions of one run, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourSummary {
    pub ocio_version: String,
    pub config: String,
    pub input_colourspace: String,
    pub working_colourspace: String,
    /// The chromaticities every EXR output is tagged with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub working_chromaticities: Option<Chromaticities>,
    /// `Y = w . RGB` in the working space.
    pub luminance_weights: [f64; 3],
    /// How the weights were obtained.
    pub luminance_weights_source: String,
}

impl ColourSummary {
    /// What a run decided: `colour`'s config, the input space, the working
    /// space with its chromaticities (`None`: unknown, outputs untagged)
    /// and its luminance weights with their source.
    pub fn of(
        colour: &Colour,
        input_space: &InputSpace,
        working: String,
        working_chromaticities: Option<Chromaticities>,
        (luminance_weights, luminance_weights_source): ([f64; 3], String),
    ) -> Self {
        Self {
            ocio_version: ocio_version(),
            config: colour.config_label().to_string(),
            input_colourspace: input_space.label(),
            working_colourspace: working,
            working_chromaticities,
            luminance_weights,
            luminance_weights_source,
        }
    }
}

/// An open OCIO config.
pub struct Colour {
    config: Config,
    config_label: String,
}

fn ocio_err(context: &str, e: ocio_rs::OcioError) -> Error {
    Error::Colour(format!("{context}: {e}"))
}

/// The linked OpenColorIO version.
pub fn ocio_version() -> String {
    ocio_rs::version().unwrap_or_else(|| "unknown".into())
}

impl Colour {
    /// Open the config the settings name.
    pub fn open(settings: &ColourSettings) -> Result<Self> {
        if ocio_rs::is_stub_build() {
            return Err(Error::Colour(
                "ocio-rs was built without OpenColorIO (stub build)".into(),
            ));
        }
        let (config, config_label) = match &settings.ocio_config {
            Some(p) if p.to_string_lossy().starts_with("ocio://") => {
                let uri = p.to_string_lossy();
                let c = Config::create_from_builtin_config(&uri).map_err(|e| {
                    ocio_err(&format!("cannot load OCIO's built-in config {uri}"), e)
                })?;
                let name = c.name().unwrap_or_default();
                (c, format!("{uri} ({name})"))
            }
            Some(p) => {
                if !p.is_file() {
                    return Err(Error::Colour(format!(
                        "OCIO config {} does not exist",
                        p.display()
                    )));
                }
                let c = Config::from_file(p.to_string_lossy()).map_err(|e| {
                    ocio_err(&format!("cannot load OCIO config {}", p.display()), e)
                })?;
                (c, p.display().to_string())
            }
            None => {
                let c = Config::create_from_builtin_config(BUILTIN_CONFIG)
                    .map_err(|e| ocio_err("cannot load OCIO's built-in config", e))?;
                let name = c.name().unwrap_or_default();
                (c, format!("{BUILTIN_CONFIG} ({name})"))
            }
        };
        Ok(Self {
            config,
            config_label,
        })
    }

    /// Label of the config (path or built-in name).
    pub fn config_label(&self) -> &str {
        &self.config_label
    }

    fn has(&self, name: &str) -> bool {
        self.config.color_space(name).is_some()
    }

    fn require(&self, name: &str, what: &str) -> Result<String> {
        match self.config.color_space(name) {
            Some(cs) => Ok(cs.name().unwrap_or_else(|| name.to_string())),
            None => {
                let mut names = Vec::new();
                for i in 0..self.config.num_color_spaces().min(12) {
                    if let Some(n) = self.config.color_space_name_by_index(i) {
                        names.push(n);
                    }
                }
                Err(Error::Colour(format!(
                    "unknown {what} colourspace '{name}' in config {} (some known: {}{})",
                    self.config_label,
                    names.join(", "),
                    if self.config.num_color_spaces() > 12 {
                        ", ..."
                    } else {
                        ""
                    }
                )))
            }
        }
    }

    /// The working space the settings choose.
    pub fn working_space(&self, settings: &ColourSettings) -> Result<String> {
        let name = match &settings.working_colourspace {
            Some(n) => n.clone(),
            None if self.has(DEFAULT_LINEAR) => DEFAULT_LINEAR.to_string(),
            None => self.config.role_color_space("scene_linear").ok_or_else(|| {
                Error::Colour(format!(
                    "config {} has neither '{DEFAULT_LINEAR}' nor a scene_linear role; name a working space",
                    self.config_label
                ))
            })?,
        };
        let name = self.require(&name, "working")?;
        if !self
            .config
            .is_color_space_linear(&name, ocio_rs::ReferenceSpaceType::Scene)
        {
            return Err(Error::Colour(format!(
                "working colourspace '{name}' is not linear; the solve needs linear light"
            )));
        }
        Ok(name)
    }

    /// The input space: explicit (`--input-colourspace`, which always
    /// wins), else the colourspace the file's chromaticities name, else a
    /// matrix built from those chromaticities, else the default for the
    /// file's kind.
    pub fn input_space(
        &self,
        settings: &ColourSettings,
        declared: Option<&Chromaticities>,
        encoded: bool,
    ) -> Result<InputSpace> {
        if let Some(n) = &settings.input_colourspace {
            return Ok(InputSpace::Named(self.require(n, "input")?));
        }
        match declared {
            Some(c) => {
                if let Some(name) = c.known_colourspace().filter(|n| self.has(n)) {
                    return Ok(InputSpace::Named(self.require(name, "input")?));
                }
                let to_xyz_d65 = c.rgb_to_xyz_d65().map_err(|e| {
                    Error::Colour(format!(
                        "the input's {e}; name its colourspace with --input-colourspace"
                    ))
                })?;
                if self.config.role_color_space("aces_interchange").is_none() {
                    return Err(Error::Colour(format!(
                        "config {} has no aces_interchange role, through which input chromaticities {} are converted; name the input colourspace with --input-colourspace",
                        self.config_label,
                        c.describe()
                    )));
                }
                Ok(InputSpace::Primaries {
                    chromaticities: *c,
                    to_xyz_d65,
                })
            }
            None if encoded => Ok(InputSpace::Named(self.require(DEFAULT_ENCODED, "input")?)),
            None => Ok(InputSpace::Named(self.require(DEFAULT_LINEAR, "input")?)),
        }
    }

    /// Convert interleaved RGB in place from the input space to `dst`.
    pub fn convert_input(&self, rgb: &mut [f32], src: &InputSpace, dst: &str) -> Result<()> {
        match src {
            InputSpace::Named(n) => self.convert(rgb, n, dst),
            InputSpace::Primaries { to_xyz_d65, .. } => {
                if rgb.is_empty() {
                    return Ok(());
                }
                let interchange = self
                    .config
                    .role_color_space("aces_interchange")
                    .ok_or_else(|| Error::Colour("config has no aces_interchange role".into()))?;
                let oc = |e| ocio_err("cannot build the input's matrix conversion", e);
                let group = GroupTransform::create().map_err(oc)?;
                let m = MatrixTransform::create().map_err(oc)?;
                m.set_matrix(&matrix44(to_xyz_d65)).map_err(oc)?;
                group.append_transform(&m).map_err(oc)?;
                let bt = BuiltinTransform::create().map_err(oc)?;
                bt.set_style(AP0_TO_XYZ_D65).map_err(oc)?;
                bt.set_direction(TransformDirection::Inverse);
                group.append_transform(&bt).map_err(oc)?;
                let cs = ColorSpaceTransform::create().map_err(oc)?;
                cs.set_src(&interchange).map_err(oc)?;
                cs.set_dst(dst).map_err(oc)?;
                group.append_transform(&cs).map_err(oc)?;
                let proc = self
                    .config
                    .processor_from_transform(&group, TransformDirection::Forward)
                    .map_err(oc)?;
                let cpu = proc.default_cpu_processor().map_err(oc)?;
                for chunk in rgb.chunks_mut(3 * 65536) {
                    let n = (chunk.len() / 3) as i64;
                    cpu.try_apply_rgb_pixels(chunk, n, 3)
                        .map_err(|e| ocio_err("OCIO failed to apply a conversion", e))?;
                }
                Ok(())
            }
        }
    }

    /// Convert interleaved RGB in place from `src` to `dst`.
    pub fn convert(&self, rgb: &mut [f32], src: &str, dst: &str) -> Result<()> {
        if src == dst || rgb.is_empty() {
            return Ok(());
        }
        let proc = self
            .config
            .processor(src, dst)
            .map_err(|e| ocio_err(&format!("no conversion from '{src}' to '{dst}'"), e))?;
        let cpu = proc
            .default_cpu_processor()
            .map_err(|e| ocio_err("cannot build CPU processor", e))?;
        // Chunks keep OCIO's per-call buffers small.
        for chunk in rgb.chunks_mut(3 * 65536) {
            let n = (chunk.len() / 3) as i64;
            cpu.try_apply_rgb_pixels(chunk, n, 3)
                .map_err(|e| ocio_err("OCIO failed to apply a conversion", e))?;
        }
        Ok(())
    }

    /// RGB -> CIE XYZ (D65) of a linear colourspace, from OCIO: the unit
    /// primaries pushed through `space` -> the config's `aces_interchange`
    /// role -> the built-in AP0 -> XYZ D65 (Bradford). `None` when the
    /// config has no `aces_interchange` role.
    pub fn rgb_to_xyz_d65_of(&self, space: &str) -> Result<Option<Matrix3<f64>>> {
        let Some(interchange) = self.config.role_color_space("aces_interchange") else {
            return Ok(None);
        };
        let mut prim = [1f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        self.convert(&mut prim, space, &interchange)?;
        let bt = BuiltinTransform::create().map_err(|e| ocio_err("builtin transform", e))?;
        bt.set_style(AP0_TO_XYZ_D65)
            .map_err(|e| ocio_err("builtin transform", e))?;
        let proc = self
            .config
            .processor_from_transform(&bt, TransformDirection::Forward)
            .map_err(|e| ocio_err("AP0 -> XYZ processor", e))?;
        let cpu = proc
            .default_cpu_processor()
            .map_err(|e| ocio_err("AP0 -> XYZ processor", e))?;
        cpu.try_apply_rgb_pixels(&mut prim, 3, 3)
            .map_err(|e| ocio_err("AP0 -> XYZ", e))?;
        // Pixel j is the XYZ of primary j: column j.
        Ok(Some(Matrix3::from_fn(|i, j| prim[3 * j + i] as f64)))
    }

    /// Luminance weights of a linear working space, from OCIO (see the
    /// module doc). Returns the weights and a note of how they were found.
    pub fn luminance_weights(&self, working: &str) -> Result<([f64; 3], String)> {
        let Some(m) = self.rgb_to_xyz_d65_of(working)? else {
            let w = self
                .config
                .default_luma_coefs()
                .map_err(|e| ocio_err("cannot read the config's luma coefficients", e))?;
            log::warn!("config has no aces_interchange role: using its declared luma coefficients");
            return Ok((
                w,
                "config luma coefficients (no aces_interchange role)".into(),
            ));
        };
        let interchange = self
            .config
            .role_color_space("aces_interchange")
            .unwrap_or_default();
        let w = [m[(1, 0)], m[(1, 1)], m[(1, 2)]];
        let sum: f64 = w.iter().sum();
        if !(sum.is_finite() && (sum - 1.0).abs() < 0.02) {
            return Err(Error::Colour(format!(
                "luminance weights of '{working}' do not sum to 1 ({w:?}); is it a D65 linear space?"
            )));
        }
        Ok((
            w,
            format!("Y row of '{working}' -> '{interchange}' -> {AP0_TO_XYZ_D65}"),
        ))
    }

    /// The chromaticities that tag files written in `space`: the standard
    /// ones of the built-in config's named spaces, otherwise those of its
    /// D65-adapted RGB -> XYZ matrix from OCIO (primaries are the columns'
    /// xy, white that of RGB (1, 1, 1)). `None` when neither is known.
    pub fn chromaticities_of(&self, space: &str) -> Result<Option<Chromaticities>> {
        if let Some((_, arr)) = KNOWN_CHROMATICITIES.iter().find(|(n, _)| *n == space) {
            return Ok(Some(Chromaticities::from_array(*arr)));
        }
        let Some(m) = self.rgb_to_xyz_d65_of(space)? else {
            return Ok(None);
        };
        let xy = |v: Vector3<f64>| {
            let s = v.sum();
            [v[0] / s, v[1] / s]
        };
        let c = Chromaticities {
            red: xy(m.column(0).into()),
            green: xy(m.column(1).into()),
            blue: xy(m.column(2).into()),
            white: xy(m * Vector3::new(1.0, 1.0, 1.0)),
        };
        Ok(c.rgb_to_xyz().is_ok().then_some(c))
    }
}

/// The sRGB encoding (IEC 61966-2-1) of a linear value, clamped to
/// [0, 1], as an 8-bit code: what previews and figures are drawn with.
///
/// The code is a step function of `v`: the number of the 255 linear
/// values where it steps ([`srgb_8bit_steps`], found once from
/// [`srgb_encode_8bit_reference`] itself) that are at most `v`. A table
/// over [`SRGB_BUCKETS`] equal buckets of [0, 1] gives a count that is at
/// most one short for any `v` in the bucket, and the steps above it are
/// counted from there: a load and one or two comparisons a sample where
/// the definition takes a `powf`, and the same code for every `v`.
pub fn srgb_encode_8bit(v: f64) -> u8 {
    if v.is_nan() {
        return srgb_encode_8bit_reference(v);
    }
    let (steps, floor) = srgb_8bit_steps();
    let b = (v.clamp(0.0, 1.0) * SRGB_BUCKETS as f64) as usize;
    let mut code = floor[b.min(SRGB_BUCKETS)] as usize;
    while code < 255 && steps[code] <= v {
        code += 1;
    }
    code as u8
}

/// The buckets of [`srgb_encode_8bit`]'s table; the curve's steepest
/// slope, `12.92 x 255` codes per unit at black, puts at most one step in
/// each.
const SRGB_BUCKETS: usize = 8192;

/// [`srgb_encode_8bit`] by its definition: the sRGB curve, then rounding
/// to the nearest of 256 codes.
pub fn srgb_encode_8bit_reference(v: f64) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let e = if v <= 0.0031308 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (e * 255.0 + 0.5) as u8
}

/// `steps[c - 1]`, for codes `c` in 1..=255: the least `f64` whose
/// [`srgb_encode_8bit_reference`] is at least `c` (bisection on the
/// ordered bits of the non-negative doubles in [0, 1]; the curve is
/// non-decreasing). And per bucket `b` of [`SRGB_BUCKETS`] (and one for
/// `v = 1`), the code at `b / SRGB_BUCKETS` less one (at least 0): no more
/// than the code of any `v` that `v * SRGB_BUCKETS` rounds into the bucket.
#[allow(clippy::type_complexity)]
fn srgb_8bit_steps() -> &'static ([f64; 255], Vec<u8>) {
    static TABLES: std::sync::OnceLock<([f64; 255], Vec<u8>)> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let steps = srgb_steps();
        let floor = (0..=SRGB_BUCKETS)
            .map(|b| {
                let start = b as f64 / SRGB_BUCKETS as f64;
                (steps.partition_point(|&t| t <= start) as u8).saturating_sub(1)
            })
            .collect();
        (steps, floor)
    })
}

/// The steps of [`srgb_8bit_steps`].
fn srgb_steps() -> [f64; 255] {
    let mut steps = [0.0; 255];
    for (i, t) in steps.iter_mut().enumerate() {
        let c = i as u8 + 1;
        // Bits of non-negative doubles order as the values do.
        let (mut lo, mut hi) = (0.0f64.to_bits(), 1.0f64.to_bits());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if srgb_encode_8bit_reference(f64::from_bits(mid)) >= c {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        *t = f64::from_bits(lo);
    }
    steps
}

/// Luminance `Y = w . RGB` of interleaved RGB.
pub fn luminance(rgb: &[f32], weights: [f64; 3]) -> Vec<f64> {
    use rayon::prelude::*;
    rgb.par_chunks_exact(3)
        .map(|p| weights[0] * p[0] as f64 + weights[1] * p[1] as f64 + weights[2] * p[2] as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The step search gives the definition's code on both sides of every
    /// step, at the ends, outside [0, 1], and on a dense sweep.
    #[test]
    fn srgb_codes_by_their_steps_are_the_definition() {
        let mut samples = vec![
            -1.0,
            -0.0,
            0.0,
            1.0,
            1.5,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            0.0031308,
        ];
        for &t in &srgb_8bit_steps().0 {
            samples.extend([t, t.next_down(), t.next_up()]);
        }
        for b in 0..=SRGB_BUCKETS {
            let t = b as f64 / SRGB_BUCKETS as f64;
            samples.extend([t, t.next_down(), t.next_up()]);
        }
        samples.extend((0..200_000).map(|i| (i as f64 / 199_999.0).powi(3)));
        let mut codes = std::collections::BTreeSet::new();
        for v in samples {
            let want = srgb_encode_8bit_reference(v);
            assert_eq!(srgb_encode_8bit(v), want, "{v:e}");
            codes.insert(want);
        }
        assert_eq!(codes.len(), 256);
    }

    /// `--ocio-config` takes OpenColorIO's built-in configs by URI: the
    /// studio config's `Rec.2100-HLG - Display` decodes grey HLG signals to
    /// ITU-R BT.2100's display light on a 1000 cd/m^2 display (inverse
    /// OETF, then the OOTF with system gamma 1.2), 1.0 = 100 cd/m^2.
    #[test]
    fn hlg_through_the_builtin_studio_config_is_bt2100() {
        let s = ColourSettings {
            ocio_config: Some("ocio://studio-config-latest".into()),
            ..Default::default()
        };
        let c = Colour::open(&s).unwrap();
        assert!(c.config_label().starts_with("ocio://studio-config-latest"));
        let ws = c.working_space(&s).unwrap();
        let signals = [0.0f32, 0.1, 0.25, 0.5, 0.6, 0.75, 0.9, 1.0];
        let mut rgb: Vec<f32> = signals.iter().flat_map(|&v| [v; 3]).collect();
        c.convert_input(
            &mut rgb,
            &InputSpace::Named("Rec.2100-HLG - Display".into()),
            &ws,
        )
        .unwrap();
        let (a, b, cc) = (0.17883277, 1.0 - 4.0 * 0.17883277, 0.55991073);
        for (px, &e) in rgb.chunks(3).zip(&signals) {
            let e = e as f64;
            let scene = if e <= 0.5 {
                e * e / 3.0
            } else {
                (((e - cc) / a).exp() + b) / 12.0
            };
            let display_cd_m2 = 1000.0 * scene.powf(1.2);
            let want = display_cd_m2 / 100.0;
            for &v in px {
                assert!(
                    (v as f64 - want).abs() <= 1e-4 * want + 1e-6,
                    "HLG {e}: {v} against {want}"
                );
            }
        }
        let missing = ColourSettings {
            ocio_config: Some("ocio://no-such-config".into()),
            ..s.clone()
        };
        let err = Colour::open(&missing)
            .err()
            .expect("an unknown built-in config");
        assert!(err.to_string().contains("ocio://no-such-config"), "{err}");
    }

    #[test]
    fn rec709_weights_come_out_of_ocio() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let ws = c.working_space(&ColourSettings::default()).unwrap();
        let (w, _) = c.luminance_weights(&ws).unwrap();
        // ITU-R BT.709 Y row (to 4 decimals); the full check against
        // colour-science is in tests/colour_reference.rs.
        assert!((w[0] - 0.2126).abs() < 2e-4, "{w:?}");
        assert!((w[1] - 0.7152).abs() < 2e-4, "{w:?}");
        assert!((w[2] - 0.0722).abs() < 2e-4, "{w:?}");
    }

    #[test]
    fn unknown_colourspace_is_a_clear_error() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let s = ColourSettings {
            input_colourspace: Some("No Such Space".into()),
            ..Default::default()
        };
        let e = c.input_space(&s, None, false).unwrap_err().to_string();
        assert!(e.contains("No Such Space"), "{e}");
    }

    #[test]
    fn srgb_texture_linearises() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let mut px = [0.5f32, 0.5, 0.5];
        c.convert(&mut px, DEFAULT_ENCODED, DEFAULT_LINEAR).unwrap();
        // sRGB EOTF at 0.5 is 0.21404.
        assert!((px[0] - 0.21404).abs() < 1e-4, "{px:?}");
    }

    /// The sRGB primaries Bradford-adapted to D50, as some HDRI tools tag
    /// their files.
    fn srgb_d50() -> Chromaticities {
        Chromaticities::from_array([
            0.6484, 0.3309, 0.3212, 0.5978, 0.1559, 0.0661, 0.3457, 0.3585,
        ])
    }

    fn ocio_matrix(c: &Colour, style: &str) -> Matrix3<f64> {
        let bt = BuiltinTransform::create().unwrap();
        bt.set_style(style).unwrap();
        let cpu = c
            .config
            .processor_from_transform(&bt, TransformDirection::Forward)
            .unwrap()
            .default_cpu_processor()
            .unwrap();
        let mut prim = [1f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        cpu.try_apply_rgb_pixels(&mut prim, 3, 3).unwrap();
        Matrix3::from_fn(|i, j| prim[3 * j + i] as f64)
    }

    #[test]
    fn ocio_builtin_adapts_with_bradford_not_cat02() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let ocio = ocio_matrix(&c, AP0_TO_XYZ_D65);
        let ap0 = Chromaticities::from_array(KNOWN_CHROMATICITIES[3].1);
        let ours = ap0.rgb_to_xyz_d65().unwrap();
        let diff = (ours - ocio).abs().max();
        assert!(diff < 1e-6, "Bradford: {diff:e}\nours {ours}\nocio {ocio}");
        // CAT02 (CIECAM02's cone space), as a von Kries adaptation in the
        // same form, differs from the built-in by far more: the check can
        // tell the transforms apart.
        let cat02 = Matrix3::new(
            0.7328, 0.4296, -0.1624, -0.7036, 1.6975, 0.0061, 0.0030, 0.0136, 0.9834,
        );
        let s = cat02 * xy_to_xyz(ap0.white);
        let d = cat02 * xy_to_xyz(D65_XY);
        let cat =
            cat02.try_inverse().unwrap() * Matrix3::from_diagonal(&d.component_div(&s)) * cat02;
        let other = (cat * ap0.rgb_to_xyz().unwrap() - ocio).abs().max();
        assert!(other > 1e-3, "CAT02 differs by only {other:e}");
    }

    #[test]
    fn primaries_matrix_matches_the_named_spaces() {
        // The matrix route for the chromaticities of a named space gives
        // what OCIO's own definition of that space gives.
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let mut px = Vec::new();
        for i in 0..4 {
            px.extend([0.1 + i as f32, 0.7 * i as f32, 2.0 - 0.4 * i as f32]);
        }
        px.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        for (name, arr) in KNOWN_CHROMATICITIES {
            let chroma = Chromaticities::from_array(*arr);
            let m = InputSpace::Primaries {
                chromaticities: chroma,
                to_xyz_d65: chroma.rgb_to_xyz_d65().unwrap(),
            };
            let mut a = px.clone();
            c.convert_input(&mut a, &m, DEFAULT_LINEAR).unwrap();
            let mut b = px.clone();
            c.convert(&mut b, name, DEFAULT_LINEAR).unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    (x - y).abs() < 2e-4 * (1.0 + y.abs()),
                    "{name}: {a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn srgb_adapted_to_d50_reads_as_srgb() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let chroma = srgb_d50();
        assert_eq!(chroma.known_colourspace(), None);
        let space = c
            .input_space(&ColourSettings::default(), Some(&chroma), false)
            .unwrap();
        assert!(matches!(space, InputSpace::Primaries { .. }), "{space:?}");
        assert!(space.label().contains("0.6484"), "{}", space.label());
        // Bradford-adapted sRGB primaries adapted back to D65 are the sRGB
        // primaries, to the attribute's four decimals: the conversion is
        // close to the identity, and white stays white.
        let mut px = [
            1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0,
        ];
        c.convert_input(&mut px, &space, DEFAULT_LINEAR).unwrap();
        let want = [
            1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0,
        ];
        for (x, y) in px.iter().zip(&want) {
            assert!((x - y).abs() < 3e-3, "{px:?}");
        }
    }

    #[test]
    fn degenerate_chromaticities_are_named_in_plain_numbers() {
        let c = Colour::open(&ColourSettings::default()).unwrap();
        let good = srgb_d50();
        let cases = [
            (
                Chromaticities {
                    green: [0.5, 0.2],
                    red: [0.7, 0.1],
                    blue: [0.3, 0.3],
                    ..good
                },
                "collinear",
            ),
            (
                Chromaticities {
                    white: [0.7, 0.29],
                    ..good
                },
                "outside the primaries' triangle",
            ),
            (
                Chromaticities {
                    blue: [f64::NAN, 0.06],
                    ..good
                },
                "not all finite",
            ),
            (
                Chromaticities {
                    white: [0.3, 0.0],
                    ..good
                },
                "y <= 0",
            ),
        ];
        for (chroma, why) in cases {
            let e = c
                .input_space(&ColourSettings::default(), Some(&chroma), false)
                .unwrap_err();
            let msg = e.to_string();
            assert!(msg.contains(why), "{msg}");
            assert!(msg.contains("--input-colourspace"), "{msg}");
            assert!(!msg.contains("Vec2") && !msg.contains('['), "{msg}");
            assert_eq!(e.exit_code(), 4, "{msg}");
            // The option overrides the attribute, however broken.
            let s = ColourSettings {
                input_colourspace: Some("ACEScg".into()),
                ..Default::default()
            };
            assert_eq!(
                c.input_space(&s, Some(&chroma), false).unwrap(),
                InputSpace::Named("ACEScg".into())
            );
        }
    }

    #[test]
    fn known_chromaticities_are_recognised() {
        let acescg = Chromaticities::from_array([
            0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767,
        ]);
        assert_eq!(acescg.known_colourspace(), Some("ACEScg"));
        let odd = Chromaticities {
            red: [0.5, 0.3],
            ..acescg
        };
        assert_eq!(odd.known_colourspace(), None);
    }
}
