//! The listings: `l3d-hdr presets` (a table of the shipped displays, or
//! one preset's display file) and `l3d-hdr inspect`.

use l3d_hdr::display::{DisplayFile, DEFAULT_PRESET, PRESETS};
use l3d_hdr::DisplayOverrides;

/// `l3d-hdr presets`: without a name, a table of every preset (name,
/// layers, contrast, peak and black luminance, description), the default
/// marked, and where presets come from; with a name, that preset's
/// display file as shipped.
pub(crate) fn run_presets(name: Option<&str>) -> Result<(), l3d_hdr::Error> {
    if let Some(name) = name {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            // The library's own message for an unknown name.
            DisplayFile::preset(name)
                .err()
                .unwrap_or_else(|| l3d_hdr::Error::param(format!("unknown preset '{name}'")))
        })?;
        print!("{text}");
        return Ok(());
    }
    println!(
        "  {:<13} {:>6} {:>10} {:>11} {:>11}  description",
        "preset", "layers", "contrast", "peak cd/m2", "black cd/m2"
    );
    for (name, _) in PRESETS {
        let display = DisplayFile::preset(name)?.resolve(&DisplayOverrides::default())?;
        println!(
            "{} {:<13} {:>6} {:>10} {:>11} {:>11}  {}",
            if *name == DEFAULT_PRESET { "*" } else { " " },
            name,
            display.num_layers(),
            format!("{}:1", significant(display.dynamic_range())),
            significant(display.peak_cd_m2()),
            significant(display.black_cd_m2()),
            display.description
        );
    }
    println!("* default (used when neither --preset nor --display is given)");
    println!(
        "Presets are built into the binary (from calibration/presets/*.toml in the source). \
         To start a display file of your own: l3d-hdr presets NAME > my-display.toml, \
         edit it, then pass --display my-display.toml."
    );
    Ok(())
}

/// `v` (> 0) to three significant digits, without an exponent (a
/// 1000000:1 contrast, a 0.00261 cd/m^2 black).
fn significant(v: f64) -> String {
    let decimals = (2 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

/// `l3d-hdr inspect`'s JSON: indented, or on one line with `compact`.
pub(crate) fn inspection_json(v: &serde_json::Value, compact: bool) -> String {
    if compact {
        v.to_string()
    } else {
        serde_json::to_string_pretty(v).unwrap_or_else(|_| v.to_string())
    }
}
