//! 8-bit sRGB previews: images to look at, beside the files that carry the
//! results (EXR views in input units, 16-bit drive images through the
//! layers' LUTs), so that nobody needs a tone mapper of their own.
//!
//! One global operator for every luminance image of a run, so that its
//! images compare: Reinhard's global operator with key 0.18 on the
//! log-average of the target's luminance (cd/m^2 on the display's scale),
//! `L_d = k L / (1 + k L)` with `k = 0.18 / exp(mean ln max(L*, 1e-6))`,
//! each colour channel scaled by `L_d / L`, then the sRGB transfer
//! function. Transmittances (layers, in `[0, 1]`) need no tone mapping: they
//! are sRGB-encoded as they are, so that a layer that is linear in light
//! does not look black on a screen.

use crate::colour::srgb_encode_8bit as srgb;
use serde::{Deserialize, Serialize};

/// Reinhard's key: the log-average maps to this before compression.
pub const REINHARD_KEY: f64 = 0.18;

/// Luminances below this (cd/m^2) count as it in the log-average, so that
/// black pixels do not send it to zero.
pub const LOG_AVERAGE_FLOOR_CD_M2: f64 = 1e-6;

/// The global Reinhard tone map of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToneMap {
    /// Scale of `L` before compression, per unit of the mapped values.
    k: f64,
    weights: [f64; 3],
}

impl ToneMap {
    /// The map for a target whose log-average luminance is
    /// `log_average_cd_m2`.
    pub fn from_log_average(log_average_cd_m2: f64, weights: [f64; 3]) -> Self {
        Self {
            k: REINHARD_KEY / log_average_cd_m2,
            weights,
        }
    }

    /// The same map for values in units of `unit_cd_m2` cd/m^2 (a view in
    /// input units: the target's scale).
    pub fn in_units_of(self, unit_cd_m2: f64) -> Self {
        Self {
            k: self.k * unit_cd_m2,
            ..self
        }
    }

    /// One linear RGB pixel to 8-bit sRGB.
    pub fn map(&self, rgb: &[f64]) -> [u8; 3] {
        let y = self.weights[0] * rgb[0] + self.weights[1] * rgb[1] + self.weights[2] * rgb[2];
        let lm = self.k * y;
        let s = if y > 0.0 { lm / (1.0 + lm) / y } else { 0.0 };
        [srgb(rgb[0] * s), srgb(rgb[1] * s), srgb(rgb[2] * s)]
    }

    /// What `report.json` says of it.
    pub fn describe(&self, log_average_cd_m2: f64) -> ToneMapReport {
        ToneMapReport {
            operator: "global Reinhard: L_d = k L / (1 + k L), k = key / log-average of the target luminance, RGB scaled by L_d / L, sRGB transfer, 8 bit".into(),
            key: REINHARD_KEY,
            log_average_cd_m2,
            k_per_cd_m2: REINHARD_KEY / log_average_cd_m2,
        }
    }
}

/// The log-average `exp(mean ln max(L*, floor))` (cd/m^2) of the
/// luminance `L* = B exp(-A*)` of target absorbance `absorbance` under
/// backlight `backlight_cd_m2`, floor [`LOG_AVERAGE_FLOOR_CD_M2`].
pub fn log_average_of_target(absorbance: &[f64], backlight_cd_m2: f64) -> f64 {
    let (lb, lf) = (backlight_cd_m2.ln(), LOG_AVERAGE_FLOOR_CD_M2.ln());
    let n = absorbance.len().max(1) as f64;
    (absorbance.iter().map(|a| (lb - a).max(lf)).sum::<f64>() / n).exp()
}

/// The tone map of a run, as `report.json` states it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToneMapReport {
    pub operator: String,
    pub key: f64,
    /// Log-average of the target's luminance (black pixels floored at
    /// 1e-6 cd/m^2).
    pub log_average_cd_m2: f64,
    /// `k = key / log_average`.
    pub k_per_cd_m2: f64,
}

/// The previews of a `decompose` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreviewReport {
    /// `view-*.png`: each written view, tone-mapped by this.
    pub views: ToneMapReport,
    /// `layer-K-preview.png`: how the layers are shown.
    pub layers: String,
}

/// How the layer previews are encoded.
pub const LAYER_PREVIEW_ENCODING: &str =
    "transmittance in [0, 1] through the sRGB transfer function, 8 bit (not a drive image: the 16-bit drive files go to the printer or panel)";

/// The pixels of an 8-bit PNG.
#[derive(Debug, Clone, Copy)]
pub enum Pixels<'a> {
    /// One code a pixel.
    Grey(&'a [u8]),
    /// Interleaved RGB.
    Rgb(&'a [u8]),
    /// One palette index a pixel, with the palette (RGB triples).
    Indexed(&'a [u8], &'a [u8]),
}

/// An 8-bit PNG of `width x height` `pixels` onto `out`, tagged sRGB
/// (`sRGB` chunk, perceptual intent), under `compression` (previews
/// written beside the results use `Fast`, fdeflate: their encoding time
/// matters more than their last bytes).
pub fn encode_png8<W: std::io::Write>(
    out: W,
    width: usize,
    height: usize,
    pixels: Pixels,
    compression: png::Compression,
) -> std::result::Result<(), png::EncodingError> {
    let mut enc = png::Encoder::new(out, width as u32, height as u32);
    let data = match pixels {
        Pixels::Grey(d) => {
            enc.set_color(png::ColorType::Grayscale);
            d
        }
        Pixels::Rgb(d) => {
            enc.set_color(png::ColorType::Rgb);
            d
        }
        Pixels::Indexed(d, palette) => {
            enc.set_color(png::ColorType::Indexed);
            enc.set_palette(palette);
            d
        }
    };
    enc.set_depth(png::BitDepth::Eight);
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    enc.set_compression(compression);
    let mut w = enc.write_header()?;
    w.write_image_data(data)?;
    w.finish()
}

/// Transmittance to an 8-bit sRGB code.
pub fn transmittance_code(t: f64) -> u8 {
    srgb(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A target at its own log-average maps to the key before compression:
    /// `0.18 / 1.18`, sRGB 0.43, code 110, whatever its absolute level;
    /// grey stays grey and black stays black.
    #[test]
    fn the_log_average_maps_to_the_key() {
        let w = [0.2126, 0.7152, 0.0722];
        for level in [0.05f64, 1.0, 350.0, 4000.0] {
            let a = vec![-level.ln(); 64];
            let tm = ToneMap::from_log_average(log_average_of_target(&a, 1.0), w);
            let c = tm.map(&[level, level, level]);
            let want = srgb(REINHARD_KEY / (1.0 + REINHARD_KEY));
            assert_eq!(c, [want; 3], "{level}");
            assert!((105..=115).contains(&want));
            // The same pixel in units of `level` cd/m^2.
            assert_eq!(tm.in_units_of(level).map(&[1.0, 1.0, 1.0]), c);
        }
        let tm = ToneMap::from_log_average(1.0, w);
        assert_eq!(tm.map(&[0.0, 0.0, 0.0]), [0, 0, 0]);
        // Brighter is brighter, and never past white.
        let a = tm.map(&[10.0; 3])[0];
        let b = tm.map(&[1000.0; 3])[0];
        assert!(a < b && b < 255);
    }
}
