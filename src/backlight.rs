//! LED backlights: the LED grid, its point-spread function (PSF), the
//! backlight field, its adjoint, power, and the set of feasible LED levels.
//!
//! The model (README, "LED backlights"; an extension of docs/model.md, whose
//! uniform backlight it replaces when the display file asks for one):
//!
//! - LED `i` sits at `x_i` (mm, in the image's coordinates: pixel `(i, j)`
//!   has its centre at `((i + 0.5) p, (j + 0.5) p)`) and shines at level
//!   `u_i` in `[min_level, 1]` of its full output.
//! - The backlight's luminance on its emitting plane (the diffuser) is
//!   `L_B(x) = L_led * sum_i u_i psf(x - x_i)`, with `psf(0) = 1`, so
//!   `L_led` is the luminance at an LED's centre when it alone is lit at
//!   full output.
//! - The emitting plane lies `distance_mm` behind the rearmost layer, in a
//!   cavity of refractive index `cavity_index`; every view sees it through
//!   the same cone as the layers, shifted by its own parallax, and samples
//!   it like a layer: bilinearly in `a_B = -ln(L_B / B)` between pixel
//!   centres (the field is smooth on the pixel scale, so this is exact to
//!   far below the solver's tolerance).
//! - `B`, the nominal full-white luminance, is what every LED at full output
//!   gives on an unbounded grid: `L_led * (integral of psf) / (cell area)`.
//!   It plays docs/model.md's uniform `B`: the target maps its reference peak to
//!   `B * prod t_max` and its black to `B * min_level * prod t_min`.
//! - Power is linear in the LEDs' light output: `P = led_power_w * sum u_i`,
//!   capped by `power_cap_w` where the display gives one.
//!
//! PSFs are cut off where they are negligible: the Gaussian on a square of
//! half-width `sqrt(2 ln 1e6) sigma` (each axis factor below 1e-6 beyond
//! it, which keeps it exactly separable), the Lambertian (`cos^4` law of a
//! bare emitter at height `h` under the diffuser, `(1 + r^2/h^2)^-2`)
//! where it falls below 1e-4, a measured PSF at its image's edges.
//! [`LedField::synthesize`] uses the separable fast path for Gaussians;
//! [`LedField::synthesize_reference`] evaluates the sum directly for every
//! kind and is the slow reference the tests hold the fast path to.

use crate::error::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Arrangement of the LEDs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// Square grid, `pitch_mm` between neighbours along both axes.
    Rect,
    /// Hexagonal grid: rows `pitch_mm * sqrt(3)/2` apart, odd rows offset
    /// by half a pitch; every LED's six nearest neighbours are `pitch_mm`
    /// away.
    Hex,
}

/// The PSF as written in a display file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PsfSpec {
    /// `exp(-r^2 / (2 sigma^2))`.
    Gaussian { sigma_mm: f64 },
    /// `(1 + r^2/h^2)^-2`: a Lambertian emitter at height `h` below the
    /// diffuser (irradiance falls as `cos^4`).
    Lambertian { height_mm: f64 },
    /// A measured PSF image (any format the tool reads; its luminance is
    /// used), centred on the LED, `pitch_mm` per image pixel; normalised
    /// to peak 1. Relative paths are relative to the display file.
    Measured { path: PathBuf, pitch_mm: f64 },
}

fn one() -> f64 {
    1.0
}

fn default_min_level() -> f64 {
    1e-3
}

/// An LED backlight as written in a display file (`[backlight] kind =
/// "led"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LedSpec {
    pub layout: Layout,
    /// Distance between neighbouring LEDs, mm.
    pub pitch_mm: f64,
    /// Size of the LED array `[width, height]`, mm, centred on the image;
    /// default: the image plus one pitch on every side.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extent_mm: Option<[f64; 2]>,
    /// Depth of the emitting plane (diffuser) behind the rearmost layer, mm.
    pub distance_mm: f64,
    /// Refractive index between the rearmost layer and the emitting plane.
    #[serde(default = "one")]
    pub cavity_index: f64,
    /// Luminance at an LED's centre with only it lit at full output, cd/m^2.
    pub led_peak_cd_m2: f64,
    /// Lowest level an LED can be dimmed to, as a fraction of full output
    /// (the driver's dimming floor); default 0.001.
    #[serde(default = "default_min_level")]
    pub min_level: f64,
    /// Optional drive LUT (drive value -> relative light output), any format
    /// OpenColorIO reads; used to write the LED drive values.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drive_lut: Option<PathBuf>,
    /// Electrical power of one LED at full output, W; default 1.
    #[serde(default = "one")]
    pub led_power_w: f64,
    /// Cap on the total electrical power, W.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub power_cap_w: Option<f64>,
    pub psf: PsfSpec,
}

/// A measured PSF, loaded and normalised to peak 1.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredPsf {
    pub width: usize,
    pub height: usize,
    pub pitch_mm: f64,
    pub data: Vec<f64>,
}

/// A resolved, validated LED backlight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Led {
    pub spec: LedSpec,
    #[serde(skip)]
    pub measured: Option<MeasuredPsf>,
}

/// Gaussian cut-off in standard deviations: each axis factor is below 1e-6
/// beyond it.
pub fn gaussian_cutoff_sigmas() -> f64 {
    (2.0 * 1e6f64.ln()).sqrt()
}

/// Lambertian cut-off: `(1 + r^2/h^2)^-2 = 1e-4` at `r = h sqrt(99)`.
const LAMBERTIAN_CUTOFF: f64 = 1e-4;

impl Led {
    /// Validate `spec`, loading a measured PSF (its path already absolute).
    pub fn resolve(spec: LedSpec) -> Result<Self> {
        let p = |m: String| Err(Error::param(format!("LED backlight: {m}")));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(spec.pitch_mm) {
            return p(format!("LED pitch must be > 0 mm, got {}", spec.pitch_mm));
        }
        if let Some([ew, eh]) = spec.extent_mm {
            if !(pos(ew) && pos(eh)) {
                return p(format!("extent must be > 0 mm, got [{ew}, {eh}]"));
            }
        }
        if !(spec.distance_mm.is_finite() && spec.distance_mm >= 0.0) {
            return p(format!(
                "distance to the layers must be >= 0 mm, got {}",
                spec.distance_mm
            ));
        }
        if !(spec.cavity_index.is_finite() && spec.cavity_index >= 1.0) {
            return p(format!(
                "cavity refractive index must be >= 1, got {}",
                spec.cavity_index
            ));
        }
        if !pos(spec.led_peak_cd_m2) {
            return p(format!(
                "LED peak luminance must be > 0 cd/m^2, got {}",
                spec.led_peak_cd_m2
            ));
        }
        if !(spec.min_level > 0.0 && spec.min_level < 1.0) {
            return p(format!(
                "min_level must be in (0, 1), got {} (an LED fully off would make log luminance infinite)",
                spec.min_level
            ));
        }
        if !pos(spec.led_power_w) {
            return p(format!("LED power must be > 0 W, got {}", spec.led_power_w));
        }
        if let Some(c) = spec.power_cap_w {
            if !pos(c) {
                return p(format!("power cap must be > 0 W, got {c}"));
            }
        }
        let measured = match &spec.psf {
            PsfSpec::Gaussian { sigma_mm } if !pos(*sigma_mm) => {
                return p(format!("PSF sigma must be > 0 mm, got {sigma_mm}"))
            }
            PsfSpec::Lambertian { height_mm } if !pos(*height_mm) => {
                return p(format!("PSF height must be > 0 mm, got {height_mm}"))
            }
            PsfSpec::Measured { path, pitch_mm } => {
                if !pos(*pitch_mm) {
                    return p(format!("PSF image pitch must be > 0 mm, got {pitch_mm}"));
                }
                Some(load_measured(path, *pitch_mm)?)
            }
            _ => None,
        };
        Ok(Self { spec, measured })
    }

    /// PSF value (peak 1) at offset `(dx, dy)` mm from the LED.
    pub fn psf(&self, dx: f64, dy: f64) -> f64 {
        match &self.spec.psf {
            PsfSpec::Gaussian { sigma_mm } => gauss1(dx, *sigma_mm) * gauss1(dy, *sigma_mm),
            PsfSpec::Lambertian { height_mm } => {
                let q = 1.0 + (dx * dx + dy * dy) / (height_mm * height_mm);
                let v = 1.0 / (q * q);
                if v < LAMBERTIAN_CUTOFF {
                    0.0
                } else {
                    v
                }
            }
            PsfSpec::Measured { .. } => {
                let m = self.measured.as_ref().expect("loaded at resolve");
                // Image centre at (w/2, h/2) pixels; pixel centres at +0.5.
                let fx = dx / m.pitch_mm + m.width as f64 / 2.0 - 0.5;
                let fy = dy / m.pitch_mm + m.height as f64 / 2.0 - 0.5;
                if fx < 0.0 || fy < 0.0 {
                    return 0.0;
                }
                let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
                if x0 + 1 >= m.width || y0 + 1 >= m.height {
                    return 0.0;
                }
                let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
                let at = |x: usize, y: usize| m.data[y * m.width + x];
                (1.0 - ty) * ((1.0 - tx) * at(x0, y0) + tx * at(x0 + 1, y0))
                    + ty * ((1.0 - tx) * at(x0, y0 + 1) + tx * at(x0 + 1, y0 + 1))
            }
        }
    }

    /// Radius (mm, Chebyshev for the Gaussian) beyond which the PSF is 0.
    pub fn psf_radius_mm(&self) -> f64 {
        match &self.spec.psf {
            PsfSpec::Gaussian { sigma_mm } => gaussian_cutoff_sigmas() * sigma_mm,
            PsfSpec::Lambertian { height_mm } => {
                height_mm * (1.0 / LAMBERTIAN_CUTOFF.sqrt() - 1.0).sqrt()
            }
            PsfSpec::Measured { .. } => {
                let m = self.measured.as_ref().expect("loaded at resolve");
                0.5 * m.pitch_mm * ((m.width * m.width + m.height * m.height) as f64).sqrt()
            }
        }
    }

    /// Integral of the PSF over the plane, mm^2.
    pub fn psf_integral_mm2(&self) -> f64 {
        match &self.spec.psf {
            PsfSpec::Gaussian { sigma_mm } => {
                // Truncation at the cut-off removes less than 1e-6 relative.
                2.0 * std::f64::consts::PI * sigma_mm * sigma_mm
            }
            PsfSpec::Lambertian { height_mm } => {
                // pi h^2 (1 - 1/(1 + R^2/h^2)) with the cut-off radius R.
                let r = self.psf_radius_mm() / height_mm;
                std::f64::consts::PI * height_mm * height_mm * (1.0 - 1.0 / (1.0 + r * r))
            }
            PsfSpec::Measured { .. } => {
                let m = self.measured.as_ref().expect("loaded at resolve");
                m.data.iter().sum::<f64>() * m.pitch_mm * m.pitch_mm
            }
        }
    }

    /// Area of one LED's cell, mm^2.
    pub fn cell_area_mm2(&self) -> f64 {
        let p = self.spec.pitch_mm;
        match self.spec.layout {
            Layout::Rect => p * p,
            Layout::Hex => p * p * 3f64.sqrt() / 2.0,
        }
    }

    /// Nominal full-white luminance `B` (every LED at full output, on an
    /// unbounded grid), cd/m^2.
    pub fn full_white_cd_m2(&self) -> f64 {
        self.spec.led_peak_cd_m2 * self.psf_integral_mm2() / self.cell_area_mm2()
    }

    /// LED positions (mm, image coordinates) for a `width x height` image
    /// of pixel pitch `pitch_mm`, row by row; with the row of each LED.
    pub fn positions_mm(&self, width: usize, height: usize, pitch_mm: f64) -> Vec<LedSite> {
        let lp = self.spec.pitch_mm;
        let (img_w, img_h) = (width as f64 * pitch_mm, height as f64 * pitch_mm);
        let (cx, cy) = (img_w / 2.0, img_h / 2.0);
        let g = self.grid(width, height, pitch_mm);
        let mut out = Vec::new();
        for r in 0..g.rows {
            let y = cy + (r as f64 - (g.rows - 1) as f64 / 2.0) * g.row_spacing_mm;
            let nx = g.row_len(r);
            for c in 0..nx {
                let x = cx + (c as f64 - (nx - 1) as f64 / 2.0) * lp;
                out.push(LedSite {
                    x_mm: x,
                    y_mm: y,
                    row: r,
                });
            }
        }
        out
    }

    /// The grid's shape for a `width x height` image of pixel pitch
    /// `pitch_mm` (what [`Self::positions_mm`] lays out).
    fn grid(&self, width: usize, height: usize, pitch_mm: f64) -> Grid {
        let lp = self.spec.pitch_mm;
        let (img_w, img_h) = (width as f64 * pitch_mm, height as f64 * pitch_mm);
        let [ew, eh] = self
            .spec
            .extent_mm
            .unwrap_or([img_w + 2.0 * lp, img_h + 2.0 * lp]);
        let row_spacing_mm = match self.spec.layout {
            Layout::Rect => lp,
            Layout::Hex => lp * 3f64.sqrt() / 2.0,
        };
        Grid {
            rows: (eh / row_spacing_mm).floor() as usize + 1,
            row_spacing_mm,
            full_row: (ew / lp).floor() as usize + 1,
            hex: self.spec.layout == Layout::Hex,
        }
    }

    /// What a solve for a `width x height` image of pixel pitch
    /// `pitch_mm` holds for this backlight beyond its per-pixel planes
    /// (counted without building the grid): see [`LedFootprint`].
    pub fn footprint(&self, width: usize, height: usize, pitch_mm: f64) -> LedFootprint {
        let g = self.grid(width, height, pitch_mm);
        let leds = (0..g.rows).map(|r| g.row_len(r) as u64).sum();
        let (w, h) = (width as u64, height as u64);
        let PsfSpec::Gaussian { sigma_mm } = self.spec.psf else {
            // The direct path samples the PSF as it goes: no kernel held.
            return LedFootprint {
                leds,
                grid_rows: g.rows as u64,
                ..LedFootprint::default()
            };
        };
        let rad = gaussian_cutoff_sigmas() * sigma_mm;
        // LEDs of a row within the cut-off of a pixel centre, and grid
        // rows within it of a pixel row (one more for the fractional
        // part), at most all of them.
        let across = |spacing: f64| (2.0 * rad / spacing).floor() as u64 + 1;
        let x_taps = (0..g.rows)
            .map(|r| w * (g.row_len(r) as u64).min(across(self.spec.pitch_mm)))
            .sum();
        let rows_per_px = (g.rows as u64).min(across(g.row_spacing_mm));
        let bands = h.div_ceil(ADJOINT_BAND as u64);
        let rows_per_band = (g.rows as u64).min(
            ((ADJOINT_BAND as f64 * pitch_mm + 2.0 * rad) / g.row_spacing_mm).floor() as u64 + 1,
        );
        LedFootprint {
            leds,
            grid_rows: g.rows as u64,
            x_taps,
            y_taps: h * rows_per_px,
            row_pixels: g.rows as u64 * w,
            band_row_pixels: bands * rows_per_band * w,
        }
    }

    /// Write this LED backlight back as it appears in a display file.
    pub fn to_spec(&self) -> LedSpec {
        self.spec.clone()
    }
}

fn gauss1(d: f64, sigma: f64) -> f64 {
    if d.abs() > gaussian_cutoff_sigmas() * sigma {
        0.0
    } else {
        (-d * d / (2.0 * sigma * sigma)).exp()
    }
}

fn load_measured(path: &std::path::Path, pitch_mm: f64) -> Result<MeasuredPsf> {
    let img = crate::io::read_image(path, &crate::io::ReadOptions::default())?;
    if img.info.encoded {
        return Err(Error::bad_input(
            path,
            "a measured PSF must hold linear values (EXR, Radiance HDR, PFM or float TIFF), not an encoded 8/16-bit image",
        ));
    }
    let y = crate::colour::luminance(&img.rgb, crate::colour::REC709_WEIGHTS);
    let peak = y.iter().copied().fold(0.0, f64::max);
    if peak.is_nan() || peak <= 0.0 {
        return Err(Error::bad_input(path, "the measured PSF image is black"));
    }
    if img.width < 3 || img.height < 3 {
        return Err(Error::bad_input(
            path,
            format!(
                "a measured PSF needs at least 3x3 pixels, got {}x{}",
                img.width, img.height
            ),
        ));
    }
    Ok(MeasuredPsf {
        width: img.width,
        height: img.height,
        pitch_mm,
        data: y.iter().map(|v| v / peak).collect(),
    })
}

/// The shape of an LED grid over one image.
struct Grid {
    rows: usize,
    row_spacing_mm: f64,
    /// LEDs in a full row.
    full_row: usize,
    hex: bool,
}

impl Grid {
    /// LEDs in row `r`: odd hex rows hold one fewer, so that the array
    /// stays symmetric.
    fn row_len(&self, r: usize) -> usize {
        if self.hex && r % 2 == 1 {
            self.full_row.saturating_sub(1).max(1)
        } else {
            self.full_row
        }
    }
}

/// The sizes an LED solve's memory grows with besides the image's pixels
/// ([`Led::footprint`]; bytes in `crate::memory`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LedFootprint {
    pub leds: u64,
    pub grid_rows: u64,
    /// Weights of the separable PSF's x kernels: per grid row and pixel
    /// column, the row's LEDs within the cut-off (Gaussian PSFs only).
    pub x_taps: u64,
    /// `(grid row, weight)` entries of the y kernels, per pixel row.
    pub y_taps: u64,
    /// Grid rows times pixel columns: a kernel entry per pair, and the
    /// row profiles of each synthesis and adjoint.
    pub row_pixels: u64,
    /// The adjoint's partial row profiles, summed over its bands of pixel
    /// rows.
    pub band_row_pixels: u64,
}

/// One LED of a grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LedSite {
    pub x_mm: f64,
    pub y_mm: f64,
    /// Grid row.
    pub row: usize,
}

/// Sparse 1-D kernel: for each output pixel, `(first LED slot, weights)`.
#[derive(Debug, Clone)]
struct AxisKernel {
    /// `taps[px] = (start, weights)`: weights for LEDs `start..start+len`.
    taps: Vec<(usize, Vec<f64>)>,
}

impl AxisKernel {
    /// `k[px][m] = g(centre(px) - pos[m])` for sorted `pos`, keeping the
    /// non-zero run.
    fn new(n_px: usize, pitch_mm: f64, pos: &[f64], g: &dyn Fn(f64) -> f64) -> Self {
        let taps = (0..n_px)
            .map(|px| {
                let c = (px as f64 + 0.5) * pitch_mm;
                let vals: Vec<(usize, f64)> = pos
                    .iter()
                    .enumerate()
                    .map(|(m, &p)| (m, g(c - p)))
                    .filter(|(_, v)| *v != 0.0)
                    .collect();
                match vals.first() {
                    None => (0, Vec::new()),
                    Some(&(start, _)) => (start, vals.iter().map(|v| v.1).collect()),
                }
            })
            .collect();
        Self { taps }
    }
}

/// The backlight of one image size: the LED grid with its PSF sampled at
/// the pixel centres.
#[derive(Debug, Clone)]
pub struct LedField {
    pub led: Led,
    pub width: usize,
    pub height: usize,
    pub pitch_mm: f64,
    pub sites: Vec<LedSite>,
    /// Separable fast path (Gaussian PSFs): per grid row, its LEDs' slice
    /// of `sites`, the x kernel over them and the y kernel of the row.
    rows: Option<Vec<RowKernel>>,
    /// For each pixel row, the grid rows of `rows` reaching it, with
    /// their y weights.
    reach: Vec<Vec<(usize, f64)>>,
    /// LEDs sorted by y for the direct path: indices into `sites`.
    by_y: Vec<usize>,
}

#[derive(Debug, Clone)]
struct RowKernel {
    first: usize,
    x: AxisKernel,
    /// `(pixel row, weight)` for the rows this grid row reaches.
    y: Vec<(usize, f64)>,
}

impl LedField {
    /// The field for a `width x height` image of pitch `pitch_mm`.
    /// Fails when some pixel would get no light at all.
    pub fn new(led: &Led, width: usize, height: usize, pitch_mm: f64) -> Result<Self> {
        let sites = led.positions_mm(width, height, pitch_mm);
        let mut by_y: Vec<usize> = (0..sites.len()).collect();
        by_y.sort_by(|&a, &b| sites[a].y_mm.total_cmp(&sites[b].y_mm));
        let rows = match led.spec.psf {
            PsfSpec::Gaussian { sigma_mm } => {
                let g = move |d: f64| gauss1(d, sigma_mm);
                let mut rows = Vec::new();
                let mut first = 0;
                while first < sites.len() {
                    let r = sites[first].row;
                    let end = sites[first..]
                        .iter()
                        .position(|s| s.row != r)
                        .map_or(sites.len(), |k| first + k);
                    let xs: Vec<f64> = sites[first..end].iter().map(|s| s.x_mm).collect();
                    let ymm = sites[first].y_mm;
                    let y = (0..height)
                        .map(|j| (j, g((j as f64 + 0.5) * pitch_mm - ymm)))
                        .filter(|(_, v)| *v != 0.0)
                        .collect();
                    rows.push(RowKernel {
                        first,
                        x: AxisKernel::new(width, pitch_mm, &xs, &g),
                        y,
                    });
                    first = end;
                }
                Some(rows)
            }
            _ => None,
        };
        let mut reach: Vec<Vec<(usize, f64)>> = vec![Vec::new(); height];
        for (ri, r) in rows.iter().flatten().enumerate() {
            for &(j, wv) in &r.y {
                reach[j].push((ri, wv));
            }
        }
        let field = Self {
            led: led.clone(),
            width,
            height,
            pitch_mm,
            sites,
            rows,
            reach,
            by_y,
        };
        let all_on = field.synthesize(&vec![1.0; field.num_leds()]);
        let (lo, at) =
            all_on.iter().enumerate().fold(
                (f64::INFINITY, 0),
                |m, (p, &v)| if v < m.0 { (v, p) } else { m },
            );
        if lo.is_nan() || lo <= 1e-6 * field.led.full_white_cd_m2() {
            return Err(Error::param(format!(
                "LED backlight: pixel ({}, {}) gets no light with every LED on ({} LEDs, pitch {} mm, PSF radius {:.3} mm): widen the PSF or the extent, or reduce the pitch",
                at % width,
                at / width,
                field.num_leds(),
                led.spec.pitch_mm,
                led.psf_radius_mm()
            )));
        }
        Ok(field)
    }

    pub fn num_leds(&self) -> usize {
        self.sites.len()
    }

    /// The separable kernels' sizes as built: the x kernels' weights and
    /// the y kernels' entries ((0, 0) on the direct path), which
    /// [`Led::footprint`] counts ahead of building them (what the tests
    /// check that count against).
    #[cfg(any(test, feature = "internals"))]
    pub fn kernel_taps(&self) -> (u64, u64) {
        let Some(rows) = &self.rows else {
            return (0, 0);
        };
        let x = rows
            .iter()
            .flat_map(|r| &r.x.taps)
            .map(|(_, w)| w.len() as u64)
            .sum();
        let y = rows.iter().map(|r| r.y.len() as u64).sum();
        (x, y)
    }

    /// Backlight luminance (cd/m^2) at every pixel centre for levels `u`.
    pub fn synthesize(&self, u: &[f64]) -> Vec<f64> {
        if self.rows.is_none() {
            return self.synthesize_reference(u);
        }
        let mut out = crate::banded::zeroed(self.width * self.height);
        self.synthesize_into(u, &mut out);
        out
    }

    /// [`Self::synthesize`] into `out` (`width x height`), whatever it
    /// holds.
    pub fn synthesize_into(&self, u: &[f64], out: &mut [f64]) {
        assert_eq!(u.len(), self.num_leds());
        assert_eq!(out.len(), self.width * self.height);
        let Some(rows) = &self.rows else {
            out.copy_from_slice(&self.synthesize_reference(u));
            return;
        };
        let w = self.width;
        let l_led = self.led.spec.led_peak_cd_m2;
        // Row profiles R_r(x) = sum_i u_ri g(x - x_ri).
        let profiles: Vec<Vec<f64>> = rows
            .par_iter()
            .map(|r| {
                r.x.taps
                    .iter()
                    .map(|(s, wts)| {
                        wts.iter()
                            .enumerate()
                            .map(|(m, wv)| wv * u[r.first + s + m])
                            .sum::<f64>()
                    })
                    .collect()
            })
            .collect();
        out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            // Zeroed here, in cache, rather than in a pass of its own.
            row.iter_mut().for_each(|o| *o = 0.0);
            for &(ri, wv) in &self.reach[j] {
                for (o, p) in row.iter_mut().zip(&profiles[ri]) {
                    *o += wv * p;
                }
            }
            row.iter_mut().for_each(|o| *o *= l_led);
        });
    }

    /// `d/du_i sum_p g_p L_B(p)`: the adjoint of [`Self::synthesize`].
    pub fn adjoint(&self, g: &[f64]) -> Vec<f64> {
        assert_eq!(g.len(), self.width * self.height);
        let Some(rows) = &self.rows else {
            return self.adjoint_reference(g);
        };
        let (w, h) = (self.width, self.height);
        let l_led = self.led.spec.led_peak_cd_m2;
        let mut out = vec![0.0; self.num_leds()];
        // T_r(x) = sum_y g_y(y - y_r) G(x, y) for every grid row r. Each
        // band of pixel rows is read once, adding into the profiles of
        // the grid rows reaching it (they fit in cache); the bands'
        // partial profiles are then summed in band order. The bands are
        // fixed, so the sums do not depend on the threads.
        let bands: Vec<(usize, Vec<Vec<f64>>)> = (0..h.div_ceil(ADJOINT_BAND))
            .into_par_iter()
            .map(|bi| {
                let js = bi * ADJOINT_BAND..((bi + 1) * ADJOINT_BAND).min(h);
                let reach = &self.reach[js.clone()];
                let first = reach.iter().flatten().map(|&(ri, _)| ri).min().unwrap_or(0);
                let last = reach
                    .iter()
                    .flatten()
                    .map(|&(ri, _)| ri + 1)
                    .max()
                    .unwrap_or(0);
                let mut t = vec![vec![0.0; w]; last.saturating_sub(first)];
                for (j, reach) in js.zip(reach) {
                    let gr = &g[j * w..(j + 1) * w];
                    for &(ri, wv) in reach {
                        for (tv, gv) in t[ri - first].iter_mut().zip(gr) {
                            *tv += wv * gv;
                        }
                    }
                }
                (first, t)
            })
            .collect();
        let mut profiles = vec![vec![0.0; w]; rows.len()];
        for (first, t) in bands {
            for (k, tk) in t.into_iter().enumerate() {
                for (a, b) in profiles[first + k].iter_mut().zip(tk) {
                    *a += b;
                }
            }
        }
        let per_row: Vec<Vec<f64>> = rows
            .par_iter()
            .zip(profiles.par_iter())
            .map(|(r, t)| {
                let n = rows_len(rows, r, self.num_leds());
                let mut acc = vec![0.0; n];
                for (x, (s, wts)) in r.x.taps.iter().enumerate() {
                    for (m, wv) in wts.iter().enumerate() {
                        acc[s + m] += wv * t[x];
                    }
                }
                acc
            })
            .collect();
        for (r, acc) in rows.iter().zip(per_row) {
            for (m, v) in acc.into_iter().enumerate() {
                out[r.first + m] = l_led * v;
            }
        }
        out
    }

    /// The direct sum `L_led sum_i u_i psf(x_p - x_i)` at every pixel: the
    /// slow reference (and the path for non-separable PSFs).
    pub fn synthesize_reference(&self, u: &[f64]) -> Vec<f64> {
        let (w, h, p) = (self.width, self.height, self.pitch_mm);
        let rad = self.led.psf_radius_mm();
        let l_led = self.led.spec.led_peak_cd_m2;
        let ys: Vec<f64> = self.by_y.iter().map(|&i| self.sites[i].y_mm).collect();
        let mut out = vec![0.0; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            let yc = (j as f64 + 0.5) * p;
            let lo = ys.partition_point(|&y| y < yc - rad);
            let hi = ys.partition_point(|&y| y <= yc + rad);
            for &i in &self.by_y[lo..hi] {
                let s = self.sites[i];
                if u[i] == 0.0 {
                    continue;
                }
                let (x0, x1) = px_range(s.x_mm, rad, p, w);
                for (x, o) in row.iter_mut().enumerate().take(x1).skip(x0) {
                    *o += u[i] * self.led.psf((x as f64 + 0.5) * p - s.x_mm, yc - s.y_mm);
                }
            }
            row.iter_mut().for_each(|o| *o *= l_led);
        });
        out
    }

    /// The adjoint of [`Self::synthesize_reference`].
    pub fn adjoint_reference(&self, g: &[f64]) -> Vec<f64> {
        let (w, h, p) = (self.width, self.height, self.pitch_mm);
        let rad = self.led.psf_radius_mm();
        let l_led = self.led.spec.led_peak_cd_m2;
        self.sites
            .par_iter()
            .map(|s| {
                let (x0, x1) = px_range(s.x_mm, rad, p, w);
                let (y0, y1) = px_range(s.y_mm, rad, p, h);
                let mut acc = 0.0;
                for y in y0..y1 {
                    let dy = (y as f64 + 0.5) * p - s.y_mm;
                    for x in x0..x1 {
                        acc += g[y * w + x] * self.led.psf((x as f64 + 0.5) * p - s.x_mm, dy);
                    }
                }
                l_led * acc
            })
            .collect()
    }

    /// Electrical power of levels `u`, W.
    pub fn power_w(&self, u: &[f64]) -> f64 {
        self.led.spec.led_power_w * u.iter().sum::<f64>()
    }

    /// The most `sum u_i` allowed (the number of LEDs without a cap).
    pub fn level_budget(&self) -> f64 {
        let n = self.num_leds() as f64;
        match self.led.spec.power_cap_w {
            Some(c) => (c / self.led.spec.led_power_w).min(n),
            None => n,
        }
    }

    /// Check that the power cap leaves room for every LED at its floor.
    pub fn check_feasible(&self) -> Result<()> {
        let floor = self.num_leds() as f64 * self.led.spec.min_level;
        if self.level_budget() < floor {
            return Err(Error::param(format!(
                "LED backlight: the power cap {} W is below the {:.4} W that {} LEDs draw at their floor level {}",
                self.led.spec.power_cap_w.unwrap_or(0.0),
                floor * self.led.spec.led_power_w,
                self.num_leds(),
                self.led.spec.min_level
            )));
        }
        Ok(())
    }
}

/// Pixel rows per task of [`LedField::adjoint`].
const ADJOINT_BAND: usize = 32;

fn rows_len(rows: &[RowKernel], r: &RowKernel, n_leds: usize) -> usize {
    let idx = rows
        .iter()
        .position(|q| q.first == r.first)
        .expect("row of this field");
    rows.get(idx + 1).map_or(n_leds, |q| q.first) - r.first
}

/// Pixels `x0..x1` whose centres lie within `rad` of `c` (mm).
fn px_range(c: f64, rad: f64, p: f64, n: usize) -> (usize, usize) {
    let x0 = ((c - rad) / p - 0.5).ceil().max(0.0) as usize;
    let x1 = (((c + rad) / p - 0.5).floor() + 1.0).clamp(0.0, n as f64) as usize;
    (x0.min(n), x1.max(x0.min(n)))
}
