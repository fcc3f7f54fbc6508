//! The memory plan of a job: the bytes per pixel each part holds, and
//! whether an image must be solved in tiles to stay inside `--max-memory`.

use crate::backlight::{LedFootprint, PsfSpec};
use crate::config::DecomposeConfig;
use crate::display::Display;
use crate::error::{Error, Result};
use crate::solver;

/// Bytes an untiled job holds per pixel for `layers` planes besides the
/// solver's state (input, target, layers, front colour, outputs being
/// written). 128, with a margin over the peak resident size measured on a
/// 2048x2048 frame with 3 layers (docs/performance.md).
pub fn pipeline_bytes_per_pixel(layers: usize) -> u64 {
    (8 * layers + 104) as u64
}

/// Bytes a tiled job holds per pixel during its solve, besides one tile's
/// solver state: the working-space image (12, `f32` RGB), the target (8)
/// and the rear layers (4 each, `f32`), with 8 of margin.
pub fn tiled_solve_bytes_per_pixel(layers: usize) -> u64 {
    (4 * layers + 24) as u64
}

/// A tiled job's peak per pixel outside its solve: reading (the file's
/// channels and the image), then after the solve the image turned front
/// colour (12), the layers (4 each), and the largest output being written
/// (the front layer's four `f32` channels, 16; the target is dropped
/// first), with 4 of margin.
pub fn tiled_job_bytes_per_pixel(layers: usize) -> u64 {
    (4 * layers + 32) as u64
}

/// Bytes the tomographic solver's state takes per solved pixel: a bound
/// that also covers L-BFGS's and the evaluator's planes (iterates,
/// momentum, gradients, `H a`, per plane). FISTA's fused sweep, which
/// forms `b = P^T A*` on the fly, holds less (3840x2160, 3 layers: 682 MiB
/// peak for the whole job, against this plan's 1.24 GiB for the solve).
pub fn solver_bytes_per_pixel(layers: usize) -> u64 {
    (40 * layers + 40) as u64
}

/// Everything per pixel for an untiled job.
pub fn bytes_per_pixel(layers: usize) -> u64 {
    pipeline_bytes_per_pixel(layers) + solver_bytes_per_pixel(layers)
}

/// Bytes an LED solve holds per LED: the site and its sorted index (32),
/// its cell's pixel list header (24), and the L-BFGS state of its log
/// level (iterate, gradients, trial point and ten pairs of history, 8
/// each), with margin.
pub const LED_BYTES_PER_LED: u64 = 320;
/// Bytes per weight of the separable PSF's x kernels (`f64`).
pub const LED_BYTES_PER_X_TAP: u64 = 8;
/// Bytes per y-kernel entry (a grid row and a weight, held twice: by the
/// grid row and by the pixel row).
pub const LED_BYTES_PER_Y_TAP: u64 = 32;
/// Bytes per grid row and pixel column: the x kernel's entry (its first
/// LED and its weights' vector, 32) and the row profiles of a synthesis
/// and an adjoint (8 each).
pub const LED_BYTES_PER_ROW_PIXEL: u64 = 48;
/// Bytes per grid row and pixel column of each of the adjoint's bands
/// of pixel rows (its partial row profiles, `f64`, all held until they
/// are summed).
pub const LED_BYTES_PER_BAND_ROW_PIXEL: u64 = 8;

/// Bytes an LED backlight's solve of a `w x h` image holds beyond the
/// per-pixel planes of [`bytes_per_pixel`] (measured peak resident sizes
/// of led-lcd runs, less the 35 MiB of a run with few LEDs: 128x64 px at
/// 0.1 mm LED pitch, 149 MiB against 168 MiB counted here; 256x128 at
/// 0.3 mm, 72 against 114, or 52 against 70 with two layers; long
/// two-layer solves add up to 20 MiB of allocator growth, not counted):
/// its LEDs and sampled PSF
/// ([`crate::backlight::Led::footprint`]), for the field and, for a
/// display of one layer, the second field the solver's LED curvature
/// builds (the PSF squared: the Gaussian's sigma over sqrt 2). Returns the
/// bytes and the LED solve's footprint.
pub fn led_bytes(display: &Display, w: usize, h: usize) -> Option<(u64, LedFootprint)> {
    let led = display.led.as_ref()?;
    let bytes = |f: &LedFootprint| {
        f.leds * LED_BYTES_PER_LED
            + f.x_taps * LED_BYTES_PER_X_TAP
            + f.y_taps * LED_BYTES_PER_Y_TAP
            + f.row_pixels * LED_BYTES_PER_ROW_PIXEL
            + f.band_row_pixels * LED_BYTES_PER_BAND_ROW_PIXEL
    };
    let field = led.footprint(w, h, display.pitch_mm);
    let mut total = bytes(&field);
    if let (1, PsfSpec::Gaussian { sigma_mm }) = (display.num_layers(), &led.spec.psf) {
        let mut squared = led.clone();
        squared.spec.psf = PsfSpec::Gaussian {
            sigma_mm: sigma_mm / std::f64::consts::SQRT_2,
        };
        let f = squared.footprint(w, h, display.pitch_mm);
        // Its LEDs are the same ones: only the kernel counts again.
        total += bytes(&f) - f.leds * LED_BYTES_PER_LED;
    }
    Some((total, field))
}

/// An LED display's whole job must fit the budget (it cannot be tiled):
/// the image's planes and the LED solve's ([`led_bytes`]).
pub(crate) fn check_led_budget(
    cfg: &DecomposeConfig,
    display: &Display,
    w: usize,
    h: usize,
) -> Result<()> {
    let Some((led, f)) = led_bytes(display, w, h) else {
        return Ok(());
    };
    let needed = (w * h) as u64 * bytes_per_pixel(display.num_planes()) + led;
    if needed > cfg.max_memory_mib << 20 {
        return Err(Error::TooLarge {
            what: format!(
                "the LED solve of a {w}x{h} image ({} LEDs {} mm apart, {:.1} M PSF taps)",
                f.leds,
                display.led.as_ref().map_or(0.0, |l| l.spec.pitch_mm),
                (f.x_taps + f.y_taps) as f64 / 1e6
            ),
            needed_mib: needed.div_ceil(1 << 20),
            limit_mib: cfg.max_memory_mib,
        });
    }
    Ok(())
}

/// An explicit `--tile` must fit the job: the tomographic mode of a
/// stacked display.
pub(crate) fn check_tile_request(cfg: &DecomposeConfig, display: &Display) -> Result<()> {
    if cfg.tile_px.is_none() {
        return Ok(());
    }
    if cfg.mode != solver::Mode::Tomographic {
        return Err(Error::param(
            "--tile applies to the tomographic mode (the heuristic is local and needs no tiles)",
        ));
    }
    if display.led.is_some() {
        return Err(Error::param(
            "--tile: tiled solving covers stacked displays; an LED backlight couples the whole image",
        ));
    }
    Ok(())
}

/// Whether and how to tile the solve of a `w x h` image within
/// `budget_mib`: `Ok(None)` when the untiled solve fits (or tiling does
/// not apply: heuristic mode, LED backlights), the plan otherwise.
pub fn tile_plan(
    cfg: &DecomposeConfig,
    display: &Display,
    w: usize,
    h: usize,
) -> Result<Option<solver::tiled::TilePlan>> {
    check_tile_request(cfg, display)?;
    if let Some(core) = cfg.tile_px {
        let plan = solver::tiled::TilePlan::new(core)?;
        // Tiles that each solve the whole image (a core as large as the
        // image, or one whose halo reaches every edge) would repeat the
        // untiled solve once per tile.
        let tiles = plan.tiles(w, h);
        if tiles.iter().all(|t| t.region == [0, w, 0, h]) {
            log::warn!(
                "--tile {core}: each tile ({core} px core, {} px halo) would cover the whole {w}x{h} image, so it is solved untiled",
                plan.halo_px
            );
            return Ok(None);
        }
        let solved_px: usize = tiles
            .iter()
            .map(|t| (t.region[1] - t.region[0]) * (t.region[3] - t.region[2]))
            .sum();
        let overlap = solved_px as f64 / (w * h) as f64;
        if overlap >= 2.0 {
            log::warn!(
                "--tile {core}: the {} tiles with their {} px halos solve the {w}x{h} image {overlap:.1} times over (leave --tile out, or give a larger core)",
                tiles.len(),
                plan.halo_px
            );
        }
        return Ok(Some(plan));
    }
    if cfg.mode != solver::Mode::Tomographic || display.led.is_some() {
        return Ok(None);
    }
    let planes = display.num_planes();
    let np = (w * h) as u64;
    let budget = cfg.max_memory_mib << 20;
    if np * bytes_per_pixel(planes) <= budget {
        return Ok(None);
    }
    let too_large = |needed: u64| Error::TooLarge {
        what: format!("a {w}x{h} image, even solved in the smallest tiles,"),
        needed_mib: needed >> 20,
        limit_mib: cfg.max_memory_mib,
    };
    let outside = np * tiled_job_bytes_per_pixel(planes);
    if outside > budget {
        return Err(too_large(outside));
    }
    let left = budget.saturating_sub(np * tiled_solve_bytes_per_pixel(planes));
    solver::tiled::TilePlan::for_region_pixels(left / solver_bytes_per_pixel(planes))
        .map(Some)
        .ok_or_else(|| {
            too_large(
                np * tiled_solve_bytes_per_pixel(planes)
                    + (4 * solver::tiled::DEFAULT_BLEND_PX + 2 * solver::tiled::DEFAULT_HALO_PX)
                        .pow(2) as u64
                        * solver_bytes_per_pixel(planes),
            )
        })
}
