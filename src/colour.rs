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

use crate::error::{Error, Result};
use ocio_rs::transform::BuiltinTransform;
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

/// What the user asked for.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ColourSettings {
    /// An OCIO config file; `None` = the built-in default config.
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
    /// `Y = w . RGB` in the working space.
    pub luminance_weights: [f64; 3],
    /// How the weights were obtained.
    pub luminance_weights_source: String,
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

    /// The input space: explicit, else declared by the file, else default.
    pub fn input_space(
        &self,
        settings: &ColourSettings,
        declared: Option<&str>,
        encoded: bool,
    ) -> Result<String> {
        let name = match (&settings.input_colourspace, declared) {
            (Some(n), _) => n.clone(),
            (None, Some(d)) => d.to_string(),
            (None, None) if encoded => DEFAULT_ENCODED.to_string(),
            (None, None) => DEFAULT_LINEAR.to_string(),
        };
        self.require(&name, "input")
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

    /// Luminance weights of a linear working space, from OCIO (see the
    /// module doc). Returns the weights and a note of how they were found.
    pub fn luminance_weights(&self, working: &str) -> Result<([f64; 3], String)> {
        let Some(interchange) = self.config.role_color_space("aces_interchange") else {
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
        let mut prim = [1f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        self.convert(&mut prim, working, &interchange)?;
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
        let w = [prim[1] as f64, prim[4] as f64, prim[7] as f64];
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
}
