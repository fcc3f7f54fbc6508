//! Response LUTs: a layer's measured curve, drive value -> transmittance,
//! in any format OpenColorIO reads (`.spi1d`, `.cube`, `.clf`, ...).
//!
//! The solver finds transmittances; drive images need the inverse, which
//! OpenColorIO computes (a `FileTransform` in the inverse direction). No LUT
//! format is parsed here. With no LUT the response is the identity: drive
//! value = transmittance.

use crate::error::{Error, Result};
use ocio_rs::transform::FileTransform;
use ocio_rs::{CPUProcessor, Config, TransformDirection};
use std::path::{Path, PathBuf};

/// A layer's response, ready to map transmittance to drive values.
pub struct ResponseLut {
    path: Option<PathBuf>,
    to_drive: Option<CPUProcessor>,
    to_transmittance: Option<CPUProcessor>,
}

fn lut_err(path: &Path, e: ocio_rs::OcioError) -> Error {
    Error::Colour(format!("response LUT {}: {e}", path.display()))
}

impl ResponseLut {
    /// The identity response (no LUT given).
    pub fn identity() -> Self {
        Self {
            path: None,
            to_drive: None,
            to_transmittance: None,
        }
    }

    /// Load a LUT file through OpenColorIO.
    pub fn open(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::Colour(format!(
                "response LUT {} does not exist",
                path.display()
            )));
        }
        let config = Config::raw().map_err(|e| lut_err(path, e))?;
        let build = |dir: TransformDirection| -> Result<CPUProcessor> {
            let ft = FileTransform::create().map_err(|e| lut_err(path, e))?;
            ft.set_src(path.to_string_lossy())
                .map_err(|e| lut_err(path, e))?;
            ft.set_direction(dir);
            let p = config
                .processor_from_transform(&ft, TransformDirection::Forward)
                .map_err(|e| lut_err(path, e))?;
            p.default_cpu_processor().map_err(|e| lut_err(path, e))
        };
        Ok(Self {
            path: Some(path.to_path_buf()),
            to_drive: Some(build(TransformDirection::Inverse)?),
            to_transmittance: Some(build(TransformDirection::Forward)?),
        })
    }

    /// Open `path` if given, else the identity.
    pub fn for_layer(path: Option<&Path>) -> Result<Self> {
        match path {
            Some(p) => Self::open(p),
            None => Ok(Self::identity()),
        }
    }

    /// The LUT file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    fn apply(proc: Option<&CPUProcessor>, rgb: &mut [f32], what: &str) -> Result<()> {
        if let Some(p) = proc {
            for chunk in rgb.chunks_mut(3 * 65536) {
                let n = (chunk.len() / 3) as i64;
                p.try_apply_rgb_pixels(chunk, n, 3)
                    .map_err(|e| Error::Colour(format!("{what}: {e}")))?;
            }
        }
        Ok(())
    }

    /// Transmittance -> drive value, interleaved RGB in place.
    pub fn to_drive(&self, rgb: &mut [f32]) -> Result<()> {
        Self::apply(self.to_drive.as_ref(), rgb, "transmittance -> drive")
    }

    /// Drive value -> transmittance, interleaved RGB in place.
    pub fn to_transmittance(&self, rgb: &mut [f32]) -> Result<()> {
        Self::apply(
            self.to_transmittance.as_ref(),
            rgb,
            "drive -> transmittance",
        )
    }
}

/// A drive value in [0, 1] as a 16-bit code value.
pub fn to_code16(v: f32) -> u16 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    (v * 65535.0).round() as u16
}
