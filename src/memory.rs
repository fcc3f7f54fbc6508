//! The memory plan of a job: the bytes per pixel each part holds, and
//! whether an image must be solved in tiles to stay inside `--max-memory`.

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
        return solver::tiled::TilePlan::new(core).map(Some);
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
