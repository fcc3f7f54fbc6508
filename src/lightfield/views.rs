//! The views of a light field on disk: which files, in which order, and
//! their decoded images.
//!
//! [`discover`] turns a folder or a printf pattern into the `n x n` view
//! files in the order of [`super::LightField`] (`iy * n + ix`, `ix`
//! towards `+theta_x`, `iy` towards `+theta_y`); [`read_views`] decodes
//! them (colour conversion is the caller's).
//!
//! # Layouts
//!
//! - [`Layout::Numbered`]: one number per file, row-major with the
//!   vertical index outer: file `start + iy * n + ix`, `start` 0 or 1 (the
//!   smallest number found), any zero padding (`dragon-01.png` ..
//!   `dragon-49.png`, the Layered 3D authors' convention). In a folder the
//!   number is the last run of digits of the name before its extension,
//!   and the files sharing the text around it make one set.
//! - [`Layout::Hci`]: the HCI 4D light-field benchmark (Honauer et al.
//!   2016): `input_Cam000.png` .. with `parameters.cfg`, whose camera
//!   counts fix the grid and whose geometry is returned
//!   ([`HciParameters`]). The numbering maps to ours as `ix = k % n`,
//!   `iy = k / n` (see [`HciParameters`] for the sources).
//! - [`Layout::Tool`]: the views this tool writes, `view-IX-IY.exr`
//!   (column index first, as `pipeline.rs` and `simulate::written_views`
//!   name them; zero padding allowed). The grid must be complete.
//! - [`Layout::Grid`]: a printf pattern with two integer conversions,
//!   `views/v_%d_%d.exr` or `v_%02d_%02d.exr`: the first conversion is
//!   `iy`, the second `ix`; positional conversions swap them
//!   (`v_%2$d_%1$d.exr`: argument 1 is `iy`, 2 is `ix`). Indices start at
//!   0 or 1 (the smallest found, for both axes). A pattern with one
//!   conversion (`dragon-%02d.png`) is the numbered layout. `%0Wd` matches
//!   numbers of at least `W` digits, `%d` any; `%%` is a literal `%`; the
//!   conversions must be in the file name, not in the folders above it.
//!
//! # Which files count
//!
//! Only regular files whose names do not start with `.` are looked at.
//! Views are images by extension (`png`, `exr`, `hdr`, `pfm`, `tif`,
//! `tiff`, any case; read by content). In a folder, detection is:
//! HCI views (`input_CamNNN.png`) first: then every other file is
//! ignored (the benchmark's `gt_disp_lowres.pfm`, per-view depth maps,
//! masks); else the tool's views (`view-IX-IY.exr`): then the tool's other
//! outputs (`layer-*`, `view-*` previews, `view-centre.exr`, the
//! light-field job's `error-IX-IY` maps, reports) are
//! ignored, and any other numbered image set is a mixed folder; else the
//! one numbered set of images (files without digits, such as
//! `preview.png`, and non-images, such as `README`, `*.json`,
//! `parameters.cfg`, are ignored). HCI views beside tool views, or two
//! numbered sets, are an error: a pattern picks one.

use crate::colour::Chromaticities;
use crate::error::{Error, Result};
use crate::io::read::{read_image, InputImage, ReadOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How the view files are named and numbered (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// One number per file, `start + iy * n + ix`.
    Numbered,
    /// The HCI benchmark's `input_CamNNN.png` with `parameters.cfg`.
    Hci,
    /// The tool's own `view-IX-IY.exr`.
    Tool,
    /// A pattern with two conversions, `iy` then `ix`.
    Grid,
}

impl Layout {
    /// Every layout, in the order detection tries them.
    pub const ALL: [Layout; 4] = [Layout::Hci, Layout::Tool, Layout::Numbered, Layout::Grid];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Numbered => "numbered",
            Layout::Hci => "hci",
            Layout::Tool => "tool",
            Layout::Grid => "grid",
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Layout {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                Error::param(format!(
                    "unknown view layout '{s}' (known: numbered, hci, tool, grid)"
                ))
            })
    }
}

/// How to find the views (the defaults detect everything).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ViewsOptions {
    /// The layout; `None`: detected from the folder or the pattern.
    pub layout: Option<Layout>,
    /// Views per axis `n`: the files must be exactly `n * n` views. Needed
    /// where a view may be missing and the count alone cannot tell.
    pub grid: Option<usize>,
    /// Reverse `ix` (`ix -> n - 1 - ix`), for rigs that number cameras
    /// the other way.
    pub reverse_x: bool,
    /// Reverse `iy`.
    pub reverse_y: bool,
}

impl ViewsOptions {
    /// Checks the values: the grid holds 1 to [`MAX_VIEWS_PER_AXIS`]
    /// views per axis.
    pub fn validate(&self) -> Result<()> {
        match self.grid {
            Some(g) if g == 0 || g > MAX_VIEWS_PER_AXIS => Err(Error::param(format!(
                "--grid must be 1 to {MAX_VIEWS_PER_AXIS} views per axis, got {g}"
            ))),
            _ => Ok(()),
        }
    }
}

/// The view files of a light field, in [`super::LightField`] order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewFiles {
    pub layout: Layout,
    /// Views per axis `n`.
    pub views_per_axis: usize,
    /// The number of the first file or grid index, 0 or 1 (0 for HCI).
    pub first_index: u64,
    /// `paths[iy * n + ix]`, after the reversals.
    pub paths: Vec<PathBuf>,
    /// `parameters.cfg` of an HCI set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hci: Option<HciParameters>,
}

/// The geometry of an HCI benchmark scene, from its `parameters.cfg`.
///
/// The file is an INI file written by Python's `configparser` (blender
/// add-on `import_export.py`, `OBJECT_OT_save_lightfield`), read by the
/// toolkits as `[intrinsics]`, `[extrinsics]` and `[meta]` keys
/// (github.com/lightfield-analysis/python-tools at 1bdda64, `file_io.py`
/// `read_parameters`; evaluation-toolkit at f070f23,
/// `source/toolkit/scenes/base_scene.py` lines 77-92). Required here:
/// `[intrinsics]` `image_resolution_x_px`, `image_resolution_y_px`,
/// `focal_length_mm`, `sensor_size_mm`; `[extrinsics]` `num_cams_x`,
/// `num_cams_y`, `baseline_mm`, `focus_distance_m`. Read when present:
/// `[intrinsics] fstop`, `[meta] disp_min`, `disp_max`. Others are ignored.
///
/// # Camera numbering and our view order
///
/// In the benchmark's renderer (github.com/lightfield-analysis/blender-addon
/// at a6c7319), `lightfield_simulator.py` `create_cameras` (lines
/// 176-190) loops rows `i` over `num_cams_y` outside and columns `j` over
/// `num_cams_x` inside; `x` starts at `-baseline (num_cams_x - 1) / 2` and
/// grows by the baseline with `j` (line 186), `y` starts at
/// `+baseline (num_cams_y - 1) / 2` and falls with `i` (line 187). Camera
/// `(i, j)` is named `Cam%03d` of `i * num_cams_x + j` (`__init__.py`
/// line 350) and its view is written as `input_` + that name (line 450).
/// Every camera has rotation `(0, 0, 0)` in the rig's frame (line 195):
/// by Blender's camera convention it looks down `-Z` with `+X` to the
/// image's right and `+Y` up. Its lens shift `shift_x = -x f / (sensor focus_distance)`
/// (lines 208-212) keeps the focus plane at the same pixel in every view
/// (the add-on's README: "the cameras are shifted, not rotated"). The
/// python-tools reader agrees: `file_io.py` lines 21-27 sort the
/// `input_*.png` names and put view `idx` at `[idx / num_cams_x, idx %
/// num_cams_y]`, row then column (in an array it shapes `(num_cams_x,
/// num_cams_y, ...)`: the same for the benchmark's square grids).
///
/// So as `j` grows the camera moves towards the image's increasing
/// column, and a point behind the focus plane moves right (its image
/// coordinate `f/sensor ((X - x)/Z + x/focus)` grows with `x` when `Z >
/// focus`); as `i` grows the camera moves down the image and such a point
/// moves down. That is our convention (`ix` towards `+theta_x`, content
/// behind the zero-disparity plane moving right with `ix`, down with
/// `iy`), with the focus plane as the zero-disparity plane: `ix = j`,
/// `iy = i`, file `k = iy * n + ix`, no reversal. (The benchmark's
/// disparities are positive in front of the focus plane: `base_scene.py`
/// `depth2disp`, lines 156-158.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HciParameters {
    /// The file read.
    pub path: PathBuf,
    /// `image_resolution_x_px`, `image_resolution_y_px`.
    pub resolution_px: [usize; 2],
    /// `num_cams_x`, `num_cams_y`.
    pub num_cams: [usize; 2],
    /// Distance between neighbouring cameras, millimetres.
    pub baseline_mm: f64,
    /// Distance of the focus (zero-disparity) plane, metres; 0: focused
    /// at infinity (unshifted cameras).
    pub focus_distance_m: f64,
    pub focal_length_mm: f64,
    /// Sensor width and height (square sensor), millimetres.
    pub sensor_size_mm: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fstop: Option<f64>,
    /// `disp_min`, `disp_max`: the scene's disparities, pixels between
    /// neighbouring views, positive in front of the focus plane.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disparity_range_px: Option<[f64; 2]>,
}

impl HciParameters {
    /// The disparity of points at infinity, pixels between neighbouring
    /// views (the toolkit's `compute_offset`, `base_scene.py` lines
    /// 142-144): `baseline f / focus / sensor * max(resolution)`; 0 when
    /// focused at infinity.
    pub fn disparity_at_infinity_px(&self) -> f64 {
        if self.focus_distance_m <= 0.0 {
            return 0.0;
        }
        let res = self.resolution_px[0].max(self.resolution_px[1]) as f64;
        self.baseline_mm * self.focal_length_mm
            / (self.focus_distance_m * 1000.0)
            / self.sensor_size_mm
            * res
    }
}

/// The most views per axis a light field may have (a bound that keeps
/// every count in range, far above any rig's).
pub const MAX_VIEWS_PER_AXIS: usize = 1024;

/// The name of an HCI folder's parameters file.
pub const HCI_PARAMETERS: &str = "parameters.cfg";

/// Extensions of the files that can be views.
const IMAGE_EXTENSIONS: [&str; 6] = ["png", "exr", "hdr", "pfm", "tif", "tiff"];

/// The views of `input`, a folder or a printf pattern (module docs), in
/// [`super::LightField`] order. Every error is one line naming the file,
/// folder or pattern at fault.
pub fn discover(input: &Path, opts: &ViewsOptions) -> Result<ViewFiles> {
    opts.validate()?;
    let found = if input.is_dir() {
        discover_folder(input, opts)?
    } else if let Some(pattern) = NamePattern::parse(input)? {
        discover_pattern(input, pattern, opts)?
    } else if input.exists() {
        return Err(Error::bad_input(
            input,
            "is a file, not a folder of views or a pattern (views/v_%d_%d.exr, dragon-%02d.png)",
        ));
    } else {
        return Err(Error::bad_input(input, "no such folder"));
    };
    let Found {
        layout,
        n,
        first_index,
        paths,
        hci,
    } = found;
    Ok(ViewFiles {
        layout,
        views_per_axis: n,
        first_index,
        paths: reversed(paths, n, opts.reverse_x, opts.reverse_y),
        hci,
    })
}

/// The views of `files`, decoded in parallel, in their order.
///
/// The first view is read first; the whole light field, `n^2` views of
/// its size at `read.bytes_per_pixel` each pixel of each view (at least
/// the 12 of a decoded view: the caller spreads the job's bytes over the
/// views), must fit `read.max_bytes` before any other is decoded. Each
/// later view is admitted against what the budget leaves beside the
/// others. All views must have the first's size, format class (all
/// display-encoded or all linear) and declared chromaticities; an HCI
/// set's must match `parameters.cfg`. The first error in view order is
/// returned.
pub fn read_views(files: &ViewFiles, read: &ReadOptions) -> Result<Vec<InputImage>> {
    use rayon::prelude::*;
    let count = files.paths.len();
    let Some(first_path) = files.paths.first() else {
        return Err(Error::param("a light field needs at least one view"));
    };
    let first = read_image(first_path, read)?;
    let (w, h) = (first.width, first.height);
    if let Some(hci) = &files.hci {
        for (axis, key, have) in [
            (0, "image_resolution_x_px", w),
            (1, "image_resolution_y_px", h),
        ] {
            if hci.resolution_px[axis] != have {
                return Err(Error::bad_input(
                    &hci.path,
                    format!(
                        "[intrinsics] {key} = {}, but {} is {w}x{h} pixels",
                        hci.resolution_px[axis],
                        file_name(first_path)
                    ),
                ));
            }
        }
    }
    let per_pixel = read.bytes_per_pixel.max(12);
    let one = (w as u64)
        .checked_mul(h as u64)
        .and_then(|p| p.checked_mul(per_pixel));
    let total = one.and_then(|b| b.checked_mul(count as u64));
    let limit = read.max_bytes.unwrap_or(u64::MAX);
    let held = match (one, total) {
        (Some(one), Some(total)) if total <= limit => total - one,
        _ => {
            return Err(Error::TooLarge {
                what: format!(
                    "the light field of {count} views of {w}x{h} pixels (the first: {})",
                    first_path.display()
                ),
                needed_mib: total.map_or(u64::MAX >> 20, |t| t.div_ceil(1 << 20)),
                limit_mib: limit >> 20,
            })
        }
    };
    let rest = ReadOptions {
        max_bytes: read.max_bytes.map(|l| l - held),
        ..read.clone()
    };
    let decoded: Vec<Result<InputImage>> = files.paths[1..]
        .par_iter()
        .map(|p| {
            read_image(p, &rest).map_err(|e| match e {
                // Admitted beside the other views: say so, in the whole
                // budget's terms.
                Error::TooLarge {
                    what, needed_mib, ..
                } => Error::TooLarge {
                    what: format!(
                        "{what} beside the light field's other {} views ({} MiB)",
                        count - 1,
                        held.div_ceil(1 << 20)
                    ),
                    needed_mib: needed_mib.saturating_add(held.div_ceil(1 << 20)),
                    limit_mib: limit >> 20,
                },
                e => e,
            })
        })
        .collect();
    let mut views = Vec::with_capacity(count);
    views.push(first);
    for (path, view) in files.paths[1..].iter().zip(decoded) {
        let view = view?;
        check_like_first(path, &view, first_path, &views[0])?;
        views.push(view);
    }
    Ok(views)
}

/// A view must match the first in size, format class and chromaticities.
fn check_like_first(
    path: &Path,
    view: &InputImage,
    first_path: &Path,
    first: &InputImage,
) -> Result<()> {
    let first_name = file_name(first_path);
    if (view.width, view.height) != (first.width, first.height) {
        return Err(Error::bad_input(
            path,
            format!(
                "is {}x{} pixels, but the first view {first_name} is {}x{}: every view must have the same size",
                view.width, view.height, first.width, first.height
            ),
        ));
    }
    if view.info.encoded != first.info.encoded {
        let class = |i: &InputImage| {
            format!(
                "{} ({} {})",
                if i.info.encoded {
                    "display-encoded"
                } else {
                    "linear"
                },
                i.info.format,
                i.info.sample_type
            )
        };
        return Err(Error::bad_input(
            path,
            format!(
                "is {}, but the first view {first_name} is {}: the views must be all display-encoded or all linear",
                class(view),
                class(first)
            ),
        ));
    }
    if view.info.declared_chromaticities != first.info.declared_chromaticities {
        let c = |i: &InputImage| describe_chromaticities(i.info.declared_chromaticities.as_ref());
        return Err(Error::bad_input(
            path,
            format!(
                "declares chromaticities {}, but the first view {first_name} declares {}: every view must be in the same colourspace",
                c(view),
                c(first)
            ),
        ));
    }
    Ok(())
}

fn describe_chromaticities(c: Option<&Chromaticities>) -> String {
    match c {
        None => "none".into(),
        Some(c) => {
            let p = |v: [f64; 2]| format!("{} {}", v[0], v[1]);
            format!(
                "(red {}, green {}, blue {}, white {})",
                p(c.red),
                p(c.green),
                p(c.blue),
                p(c.white)
            )
        }
    }
}

/// The file name of `p` for messages (the whole path when it has none).
fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// `paths` (index `iy * n + ix`) with either index reversed.
fn reversed(paths: Vec<PathBuf>, n: usize, rx: bool, ry: bool) -> Vec<PathBuf> {
    if !rx && !ry {
        return paths;
    }
    let mut out = Vec::with_capacity(paths.len());
    for iy in 0..n {
        for ix in 0..n {
            let sx = if rx { n - 1 - ix } else { ix };
            let sy = if ry { n - 1 - iy } else { iy };
            out.push(paths[sy * n + sx].clone());
        }
    }
    out
}

/// What a folder or pattern resolved to, before the reversals.
struct Found {
    layout: Layout,
    n: usize,
    first_index: u64,
    paths: Vec<PathBuf>,
    hci: Option<HciParameters>,
}

/// A grid size that the files must fill, and who said so (for messages).
struct Expected {
    n: usize,
    by: String,
}

impl Expected {
    fn from_grid(opts: &ViewsOptions) -> Option<Self> {
        opts.grid.map(|n| Self {
            n,
            by: format!("--grid {n}"),
        })
    }
}

// ---------------------------------------------------------------------
// Patterns

/// One integer conversion: `%d`, `%0Wd`, `%N$d`, `%N$0Wd` (`i`, `u` as
/// `d`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Conversion {
    /// Which value it prints: 0 for `iy` (or the number), 1 for `ix`.
    arg: usize,
    /// Zero padding when naming a file (0: none).
    width: usize,
    /// The fewest digits a file's number may have to match: the padding
    /// of a user's pattern, 0 for a set found in a folder.
    min_digits: usize,
}

impl Conversion {
    fn new(arg: usize, width: usize) -> Self {
        Self {
            arg,
            width,
            min_digits: width,
        }
    }
}

/// A file name with integer conversions, in a folder.
#[derive(Debug, Clone, PartialEq, Eq)]
struct NamePattern {
    dir: PathBuf,
    /// The literal text around the conversions: one more than them.
    lits: Vec<String>,
    convs: Vec<Conversion>,
}

impl NamePattern {
    /// The pattern in `path`'s file name; `None` when it has no
    /// conversion (a `%` that starts none is an error).
    fn parse(path: &Path) -> Result<Option<Self>> {
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            return Ok(None);
        };
        if !name.contains('%') {
            return Ok(None);
        }
        let bad = |why: &str| {
            Error::param(format!(
                "{}: {why} (a view pattern is a file name with %d or %0Nd for iy then ix, or one for a numbered set: views/v_%d_%d.exr, dragon-%02d.png)",
                path.display()
            ))
        };
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf();
        let mut lits = vec![String::new()];
        let mut convs = Vec::new();
        let mut positional = Vec::new();
        let mut chars = name.chars().peekable();
        while let Some(c) = chars.next() {
            if c != '%' {
                lits.last_mut().expect("one literal per conversion").push(c);
                continue;
            }
            if chars.peek() == Some(&'%') {
                chars.next();
                lits.last_mut()
                    .expect("one literal per conversion")
                    .push('%');
                continue;
            }
            let mut spec = String::new();
            while let Some(&d) = chars.peek() {
                if d.is_ascii_digit() || d == '$' {
                    spec.push(d);
                    chars.next();
                } else {
                    break;
                }
            }
            match chars.next() {
                Some('d' | 'i' | 'u') => {}
                Some(other) => {
                    return Err(bad(&format!(
                        "'%{spec}{other}' is not an integer conversion"
                    )))
                }
                None => return Err(bad("it ends in the middle of a conversion")),
            }
            let (arg, flags) = match spec.split_once('$') {
                Some((a, rest)) => match a.parse::<usize>() {
                    Ok(a) if a >= 1 => (Some(a - 1), rest),
                    _ => return Err(bad(&format!("'%{spec}d' has no argument number"))),
                },
                None => (None, spec.as_str()),
            };
            let width = if flags.is_empty() {
                0
            } else if flags.len() > 1 && flags.starts_with('0') && !flags.contains('$') {
                flags[1..]
                    .parse()
                    .map_err(|_| bad(&format!("'%{spec}d' has a bad width")))?
            } else {
                return Err(bad(&format!(
                    "'%{spec}d' pads with spaces; file names pad with zeros (%0{flags}d)"
                )));
            };
            positional.push(arg);
            convs.push(Conversion::new(arg.unwrap_or(convs.len()), width));
            lits.push(String::new());
        }
        if convs.is_empty() {
            return Ok(None);
        }
        if convs.len() > 2 {
            return Err(bad(&format!(
                "it has {} conversions, not 1 or 2",
                convs.len()
            )));
        }
        if convs.len() == 2 && lits[1].is_empty() {
            return Err(bad("its two conversions need text between them"));
        }
        let explicit = positional.iter().filter(|a| a.is_some()).count();
        if explicit != 0 && explicit != convs.len() {
            return Err(bad("it mixes numbered (%1$d) and plain (%d) conversions"));
        }
        let mut args: Vec<usize> = convs.iter().map(|c| c.arg).collect();
        args.sort_unstable();
        if args != (0..convs.len()).collect::<Vec<_>>() {
            return Err(bad(
                "its numbered conversions must be %1$d and %2$d, once each",
            ));
        }
        Ok(Some(Self { dir, lits, convs }))
    }

    /// A pattern from literal pieces (no `%` interpretation).
    fn literal(dir: &Path, lits: &[&str], convs: &[Conversion]) -> Self {
        Self {
            dir: dir.to_path_buf(),
            lits: lits.iter().map(|s| s.to_string()).collect(),
            convs: convs.to_vec(),
        }
    }

    /// The file name of the view with `values` (by argument).
    fn name_of(&self, values: &[u64]) -> String {
        let mut s = self.lits[0].clone();
        for (c, lit) in self.convs.iter().zip(&self.lits[1..]) {
            s.push_str(&format!("{:0w$}", values[c.arg], w = c.width));
            s.push_str(lit);
        }
        s
    }

    fn path_of(&self, values: &[u64]) -> PathBuf {
        self.dir.join(self.name_of(values))
    }

    /// The digits of each conversion in `name` (in the name's order), if
    /// it matches.
    fn captures<'a>(&self, name: &'a str) -> Option<Vec<&'a str>> {
        let rest = name.strip_prefix(self.lits[0].as_str())?;
        let mut out = Vec::with_capacity(self.convs.len());
        self.capture_from(rest, 0, &mut out).then_some(out)
    }

    fn capture_from<'a>(&self, s: &'a str, i: usize, out: &mut Vec<&'a str>) -> bool {
        if i == self.convs.len() {
            return s.is_empty();
        }
        let run = s.bytes().take_while(u8::is_ascii_digit).count();
        for len in (1..=run).rev() {
            if len < self.convs[i].min_digits {
                break;
            }
            if let Some(rest) = s[len..].strip_prefix(self.lits[i + 1].as_str()) {
                out.push(&s[..len]);
                if self.capture_from(rest, i + 1, out) {
                    return true;
                }
                out.pop();
            }
        }
        false
    }

    /// The values (by argument) of `name`, if it matches and each number
    /// fits.
    fn values_of(&self, name: &str) -> Option<Vec<u64>> {
        let caps = self.captures(name)?;
        let mut values = vec![0u64; self.convs.len()];
        for (c, digits) in self.convs.iter().zip(caps) {
            values[c.arg] = digits.parse().ok()?;
        }
        Some(values)
    }

    /// The pattern as a user would write it, for messages.
    fn display(&self) -> String {
        self.dir.join(self.display_name()).display().to_string()
    }

    /// The file-name part of [`Self::display`].
    fn display_name(&self) -> String {
        let mut s = self.lits[0].replace('%', "%%");
        let positional = self.convs.iter().enumerate().any(|(i, c)| c.arg != i);
        for (c, lit) in self.convs.iter().zip(&self.lits[1..]) {
            s.push('%');
            if positional {
                s.push_str(&format!("{}$", c.arg + 1));
            }
            if c.width > 0 {
                s.push_str(&format!("0{}", c.width));
            }
            s.push('d');
            s.push_str(&lit.replace('%', "%%"));
        }
        s
    }

    /// The same pattern naming files as the matched ones are padded: a
    /// conversion whose numbers have a leading zero is as wide as they
    /// are, so that a missing view is named as its neighbours (matching
    /// is unchanged).
    fn padded_like(mut self, names: &[String]) -> Self {
        let mut w: Vec<usize> = self.convs.iter().map(|c| c.width).collect();
        for name in names {
            if let Some(caps) = self.captures(name) {
                for (k, d) in caps.iter().enumerate() {
                    if d.len() > 1 && d.starts_with('0') {
                        w[k] = w[k].max(d.len());
                    }
                }
            }
        }
        for (c, w) in self.convs.iter_mut().zip(w) {
            c.width = w;
        }
        self
    }
}

/// `input_CamNNN.png`.
fn hci_pattern(dir: &Path) -> NamePattern {
    NamePattern::literal(dir, &["input_Cam", ".png"], &[Conversion::new(0, 3)])
}

/// `view-IX-IY.exr`: the column index first.
fn tool_pattern(dir: &Path) -> NamePattern {
    NamePattern::literal(
        dir,
        &["view-", "-", ".exr"],
        &[Conversion::new(1, 0), Conversion::new(0, 0)],
    )
}

// ---------------------------------------------------------------------
// Folders

/// The names of the regular, non-hidden files of `dir` (UTF-8 names
/// only), sorted.
fn list_files(dir: &Path) -> Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut names = Vec::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let Some(name) = e.file_name().to_str().map(str::to_string) else {
            continue;
        };
        if name.starts_with('.') {
            continue;
        }
        // Follows links: a link to a view is a view.
        if std::fs::metadata(e.path()).is_ok_and(|m| m.is_file()) {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

fn is_image_name(name: &str) -> bool {
    name.rsplit_once('.').is_some_and(|(stem, ext)| {
        !stem.is_empty() && IMAGE_EXTENSIONS.iter().any(|e| ext.eq_ignore_ascii_case(e))
    })
}

/// The numbered sets among `names`: images split at the last run of
/// digits before the extension, grouped by the text around it. Each set
/// as its pattern and its names.
fn numbered_sets<'a>(
    dir: &Path,
    names: impl Iterator<Item = &'a String>,
) -> Vec<(NamePattern, Vec<String>)> {
    let mut sets: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    for name in names.filter(|n| is_image_name(n)) {
        let stem_end = name.rfind('.').expect("an image name has an extension");
        let b = name.as_bytes();
        let Some(end) = (0..stem_end)
            .rev()
            .find(|&i| b[i].is_ascii_digit())
            .map(|i| i + 1)
        else {
            continue;
        };
        let start = (0..end)
            .rev()
            .find(|&i| !b[i].is_ascii_digit())
            .map_or(0, |i| i + 1);
        sets.entry((name[..start].to_string(), name[end..].to_string()))
            .or_default()
            .push(name.clone());
    }
    sets.into_iter()
        .map(|((prefix, suffix), names)| {
            let p = NamePattern::literal(dir, &[&prefix, &suffix], &[Conversion::new(0, 0)])
                .padded_like(&names);
            (p, names)
        })
        .collect()
}

/// Up to `k` names, for messages.
fn some_names(names: &[String], k: usize) -> String {
    let mut s = names.iter().take(k).cloned().collect::<Vec<_>>().join(", ");
    if names.len() > k {
        s.push_str(&format!(", ... ({} in all)", names.len()));
    }
    s
}

fn discover_folder(dir: &Path, opts: &ViewsOptions) -> Result<Found> {
    let names = list_files(dir)?;
    if names.is_empty() {
        return Err(Error::bad_input(
            dir,
            "the folder holds no files (no views)",
        ));
    }
    let hci = hci_pattern(dir);
    let tool = tool_pattern(dir);
    let hci_names: Vec<String> = names
        .iter()
        .filter(|n| hci.captures(n).is_some())
        .cloned()
        .collect();
    let tool_names: Vec<String> = names
        .iter()
        .filter(|n| tool.captures(n).is_some())
        .cloned()
        .collect();
    let layout = match opts.layout {
        Some(l) => l,
        None => {
            if !hci_names.is_empty() && !tool_names.is_empty() {
                return Err(Error::bad_input(
                    dir,
                    format!(
                        "mixed layouts: HCI views ({}) and the tool's views ({}); give a pattern to pick one",
                        hci_names[0], tool_names[0]
                    ),
                ));
            }
            if !hci_names.is_empty() {
                Layout::Hci
            } else if !tool_names.is_empty() {
                Layout::Tool
            } else {
                Layout::Numbered
            }
        }
    };
    match layout {
        Layout::Hci => {
            if hci_names.is_empty() {
                return Err(Error::bad_input(
                    dir,
                    "--layout hci: no HCI views (input_Cam000.png ...) in the folder",
                ));
            }
            let cfg = dir.join(HCI_PARAMETERS);
            if !cfg.is_file() {
                return Err(Error::bad_input(
                    &cfg,
                    format!(
                        "no such file: the HCI views ({}) need their {HCI_PARAMETERS} (give the pattern {} to read them as a numbered set without it)",
                        hci_names[0],
                        dir.join("input_Cam%03d.png").display()
                    ),
                ));
            }
            let params = parse_hci_parameters(&cfg)?;
            hci_found(&hci, &hci_names, params, opts)
        }
        Layout::Tool => {
            if tool_names.is_empty() {
                return Err(Error::bad_input(
                    dir,
                    "--layout tool: no views named view-IX-IY.exr in the folder",
                ));
            }
            // The tool's other outputs sit beside its views; any other
            // numbered set is another light field.
            let others = numbered_sets(
                dir,
                names.iter().filter(|n| {
                    tool.captures(n).is_none()
                        && !["layer-", "view-", "error-"].iter().any(|p| n.starts_with(p))
                }),
            );
            if let Some((p, set)) = others.first() {
                return Err(Error::bad_input(
                    dir,
                    format!(
                        "mixed layouts: the tool's views ({}) and a numbered set {} ({} files); give a pattern to pick one",
                        tool_names[0],
                        p.display_name(),
                        set.len()
                    ),
                ));
            }
            grid_found(Layout::Tool, &tool.padded_like(&tool_names), &tool_names, opts)
        }
        Layout::Numbered => {
            let sets = numbered_sets(dir, names.iter());
            match sets.len() {
                0 => Err(Error::bad_input(
                    dir,
                    format!(
                        "no views found: looked for HCI views (input_Cam000.png ... with {HCI_PARAMETERS}), the tool's views (view-IX-IY.exr) and one numbered set of images (NAME-01.png ...; png, exr, hdr, pfm, tif); found {}",
                        some_names(&names, 5)
                    ),
                )),
                1 => {
                    let (p, set) = sets.into_iter().next().expect("one set");
                    numbered_found(Layout::Numbered, &p, &set, Expected::from_grid(opts), None)
                }
                k => {
                    let list: Vec<String> = sets
                        .iter()
                        .take(4)
                        .map(|(p, s)| format!("{} ({} files)", p.display_name(), s.len()))
                        .collect();
                    Err(Error::bad_input(
                        dir,
                        format!(
                            "mixed layouts: {k} numbered sets of images: {}{}; give a pattern to pick one",
                            list.join(", "),
                            if k > 4 { ", ..." } else { "" }
                        ),
                    ))
                }
            }
        }
        Layout::Grid => Err(Error::param(format!(
            "{}: --layout grid needs a pattern with two conversions (views/v_%d_%d.exr), not a folder",
            dir.display()
        ))),
    }
}

fn discover_pattern(input: &Path, pattern: NamePattern, opts: &ViewsOptions) -> Result<Found> {
    let layout = match (pattern.convs.len(), opts.layout) {
        (1, None | Some(Layout::Numbered)) => Layout::Numbered,
        (1, Some(Layout::Hci)) => Layout::Hci,
        (2, None | Some(Layout::Grid)) => Layout::Grid,
        (k, Some(l)) => {
            return Err(Error::param(format!(
                "{}: --layout {l} does not fit a pattern with {k} conversion{} ({})",
                input.display(),
                if k == 1 { "" } else { "s" },
                if k == 1 { "numbered or hci" } else { "grid" }
            )))
        }
        (k, None) => unreachable!("parse allows 1 or 2 conversions, got {k}"),
    };
    if !pattern.dir.is_dir() {
        return Err(Error::bad_input(
            &pattern.dir,
            "no such folder (of the view pattern)",
        ));
    }
    let names: Vec<String> = list_files(&pattern.dir)?
        .into_iter()
        .filter(|n| pattern.values_of(n).is_some())
        .collect();
    if names.is_empty() {
        return Err(Error::bad_input(input, "no files match the pattern"));
    }
    match layout {
        Layout::Grid => grid_found(Layout::Grid, &pattern, &names, opts),
        Layout::Hci => {
            let params = parse_hci_parameters(&pattern.dir.join(HCI_PARAMETERS))?;
            hci_found(&pattern, &names, params, opts)
        }
        _ => numbered_found(
            Layout::Numbered,
            &pattern,
            &names,
            Expected::from_grid(opts),
            None,
        ),
    }
}

fn hci_found(
    pattern: &NamePattern,
    names: &[String],
    params: HciParameters,
    opts: &ViewsOptions,
) -> Result<Found> {
    let [nx, ny] = params.num_cams;
    if nx > MAX_VIEWS_PER_AXIS {
        return Err(Error::bad_input(
            &params.path,
            format!("[extrinsics] num_cams_x = {nx}: at most {MAX_VIEWS_PER_AXIS} views per axis"),
        ));
    }
    if nx != ny {
        return Err(Error::bad_input(
            &params.path,
            format!("[extrinsics] num_cams_x = {nx} and num_cams_y = {ny}: a light field here is a square grid of views"),
        ));
    }
    if let Some(g) = opts.grid.filter(|&g| g != nx) {
        return Err(Error::bad_input(
            &params.path,
            format!("[extrinsics] num_cams_x = num_cams_y = {nx}, but --grid {g} was given"),
        ));
    }
    let expected = Expected {
        n: nx,
        by: format!("{HCI_PARAMETERS} (num_cams_x = num_cams_y = {nx})"),
    };
    let mut found = numbered_found(Layout::Hci, pattern, names, Some(expected), Some(0))?;
    found.hci = Some(params);
    Ok(found)
}

/// The views of a numbered set `names` (all matching `pattern`).
fn numbered_found(
    layout: Layout,
    pattern: &NamePattern,
    names: &[String],
    expected: Option<Expected>,
    fixed_start: Option<u64>,
) -> Result<Found> {
    let mut entries: Vec<(u64, &String)> = names
        .iter()
        .filter_map(|n| pattern.values_of(n).map(|v| (v[0], n)))
        .collect();
    entries.sort();
    if let Some(w) = entries.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(Error::bad_input(
            pattern.dir.join(w[1].1),
            format!(
                "view number {} appears twice: {} and {}",
                w[0].0, w[0].1, w[1].1
            ),
        ));
    }
    let Some(&(min, _)) = entries.first() else {
        return Err(Error::bad_input(
            &pattern.dir,
            format!("no files match {}", pattern.display()),
        ));
    };
    let start = match fixed_start {
        Some(s) => s,
        None if min <= 1 => min,
        None => {
            return Err(Error::bad_input(
                pattern.path_of(&[min]),
                format!(
                    "the views are numbered from {min}, not from 0 or 1 ({})",
                    pattern.display()
                ),
            ))
        }
    };
    let (n, by) = match expected {
        Some(e) => (e.n, Some(e.by)),
        None => {
            let count = entries.len();
            // A gap is a missing view; a count that is no square, too.
            if let Some(k) = (start..)
                .zip(&entries)
                .find(|(k, e)| e.0 != *k)
                .map(|(k, _)| k)
            {
                return Err(missing_numbered(pattern, k, start, None));
            }
            let n = count.isqrt();
            if n * n != count {
                return Err(Error::bad_input(
                    &pattern.dir,
                    format!(
                        "{count} views ({} .. {}) do not make a square grid ({n} x {n} = {}, {} x {} = {}): is a view missing? --grid N states the grid",
                        entries[0].1,
                        entries[count - 1].1,
                        n * n,
                        n + 1,
                        n + 1,
                        (n + 1) * (n + 1)
                    ),
                ));
            }
            (n, None)
        }
    };
    let total = (n as u64).saturating_mul(n as u64);
    if let Some(by) = &by {
        if let Some((k, name)) = entries
            .iter()
            .find(|(k, _)| *k < start || *k - start >= total)
        {
            return Err(Error::bad_input(
                pattern.dir.join(name),
                format!(
                    "view number {k} is outside the {n} x {n} grid that {by} gives ({start} .. {}; {} files match)",
                    start + total - 1,
                    entries.len()
                ),
            ));
        }
        if let Some(k) = (start..start + total)
            .zip(
                entries
                    .iter()
                    .map(|e| e.0)
                    .chain(std::iter::repeat(u64::MAX)),
            )
            .find(|(k, e)| e != k)
            .map(|(k, _)| k)
        {
            return Err(missing_numbered(pattern, k, start, Some((n, by))));
        }
    }
    Ok(Found {
        layout,
        n,
        first_index: start,
        paths: entries
            .iter()
            .map(|(_, name)| pattern.dir.join(name))
            .collect(),
        hci: None,
    })
}

fn missing_numbered(
    pattern: &NamePattern,
    k: u64,
    start: u64,
    grid: Option<(usize, &String)>,
) -> Error {
    let at = match grid {
        Some((n, by)) => {
            let v = (k - start) as usize;
            format!(
                " (ix {}, iy {} of the {n} x {n} grid that {by} gives)",
                v % n,
                v / n
            )
        }
        None => String::new(),
    };
    Error::bad_input(pattern.path_of(&[k]), format!("view {k} is missing{at}"))
}

/// The views of a two-index set `names` (all matching `pattern`).
fn grid_found(
    layout: Layout,
    pattern: &NamePattern,
    names: &[String],
    opts: &ViewsOptions,
) -> Result<Found> {
    let mut entries: Vec<([u64; 2], &String)> = names
        .iter()
        .filter_map(|n| pattern.values_of(n).map(|v| ([v[0], v[1]], n)))
        .collect();
    entries.sort();
    if let Some(w) = entries.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(Error::bad_input(
            pattern.dir.join(w[1].1),
            format!(
                "view (iy {}, ix {}) appears twice: {} and {}",
                w[0].0[0], w[0].0[1], w[0].1, w[1].1
            ),
        ));
    }
    let Some(min) = entries.iter().flat_map(|e| e.0).min() else {
        return Err(Error::bad_input(
            &pattern.dir,
            format!("no files match {}", pattern.display()),
        ));
    };
    if min > 1 {
        return Err(Error::bad_input(
            &pattern.dir,
            format!(
                "the view indices start at {min}, not at 0 or 1 ({})",
                pattern.display()
            ),
        ));
    }
    let start = min;
    let rows = entries.iter().map(|e| e.0[0]).max().unwrap_or(start) - start + 1;
    let cols = entries.iter().map(|e| e.0[1]).max().unwrap_or(start) - start + 1;
    let n = match opts.grid {
        Some(g) => {
            if let Some((k, name)) = entries
                .iter()
                .find(|(k, _)| k.iter().any(|&i| i - start >= g as u64))
            {
                return Err(Error::bad_input(
                    pattern.dir.join(name),
                    format!(
                        "view (iy {}, ix {}) is outside the {g} x {g} grid that --grid {g} gives (indices {start} .. {}; {} files match)",
                        k[0],
                        k[1],
                        start + g as u64 - 1,
                        entries.len()
                    ),
                ));
            }
            g
        }
        None => {
            if rows != cols && rows.checked_mul(cols) == Some(entries.len() as u64) {
                return Err(Error::bad_input(
                    &pattern.dir,
                    format!(
                        "the views make {rows} rows of {cols} ({}): a light field here is a square grid",
                        pattern.display()
                    ),
                ));
            }
            rows.max(cols) as usize
        }
    };
    let mut paths = Vec::with_capacity(entries.len());
    let mut it = entries.iter().peekable();
    for iy in 0..n as u64 {
        for ix in 0..n as u64 {
            let key = [start + iy, start + ix];
            match it.peek() {
                Some((k, name)) if *k == key => {
                    paths.push(pattern.dir.join(name));
                    it.next();
                }
                _ => {
                    return Err(Error::bad_input(
                        pattern.path_of(&key),
                        format!(
                        "view (iy {}, ix {}) of the {n} x {n} grid is missing ({} files match {})",
                        key[0],
                        key[1],
                        entries.len(),
                        pattern.display_name()
                    ),
                    ))
                }
            }
        }
    }
    Ok(Found {
        layout,
        n,
        first_index: start,
        paths,
        hci: None,
    })
}

// ---------------------------------------------------------------------
// parameters.cfg

/// An HCI `parameters.cfg` (see [`HciParameters`]), strictly: every
/// required key present once, numbers where numbers belong, counts and
/// sizes positive. Errors are one line naming the file and the key.
pub fn parse_hci_parameters(path: &Path) -> Result<HciParameters> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => {
            Error::bad_input(path, "no such file (HCI views need their parameters.cfg)")
        }
        _ => Error::io(path, e),
    })?;
    if meta.len() > 1 << 20 {
        return Err(Error::bad_input(
            path,
            format!(
                "{} bytes: not a parameters file (at most 1 MiB)",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|_| Error::bad_input(path, "not a text file"))?;
    let ini = Ini::parse(&text).map_err(|e| Error::bad_input(path, e))?;
    let bad = |why: String| Error::bad_input(path, why);
    let resolution_px = [
        ini.count("intrinsics", "image_resolution_x_px")
            .map_err(bad)?,
        ini.count("intrinsics", "image_resolution_y_px")
            .map_err(bad)?,
    ];
    let num_cams = [
        ini.count("extrinsics", "num_cams_x").map_err(bad)?,
        ini.count("extrinsics", "num_cams_y").map_err(bad)?,
    ];
    let positive = |s: &str, k: &str| -> Result<f64> {
        let v = ini.number(s, k).map_err(bad)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(bad(format!("[{s}] {k} = {v}: must be > 0")))
        }
    };
    let focal_length_mm = positive("intrinsics", "focal_length_mm")?;
    let sensor_size_mm = positive("intrinsics", "sensor_size_mm")?;
    let baseline_mm = positive("extrinsics", "baseline_mm")?;
    let focus_distance_m = ini.number("extrinsics", "focus_distance_m").map_err(bad)?;
    if focus_distance_m < 0.0 {
        return Err(bad(format!(
            "[extrinsics] focus_distance_m = {focus_distance_m}: must be >= 0 (0: focused at infinity)"
        )));
    }
    let fstop = ini.optional_number("intrinsics", "fstop").map_err(bad)?;
    let disparity_range_px = match (
        ini.optional_number("meta", "disp_min").map_err(bad)?,
        ini.optional_number("meta", "disp_max").map_err(bad)?,
    ) {
        (None, None) => None,
        (Some(a), Some(b)) if a <= b => Some([a, b]),
        (Some(a), Some(b)) => {
            return Err(bad(format!(
                "[meta] disp_min = {a} is above disp_max = {b}"
            )))
        }
        (Some(_), None) => {
            return Err(bad("[meta] disp_max is missing (disp_min is given)".into()))
        }
        (None, Some(_)) => {
            return Err(bad("[meta] disp_min is missing (disp_max is given)".into()))
        }
    };
    Ok(HciParameters {
        path: path.to_path_buf(),
        resolution_px,
        num_cams,
        baseline_mm,
        focus_distance_m,
        focal_length_mm,
        sensor_size_mm,
        fstop,
        disparity_range_px,
    })
}

/// The INI dialect of Python's `configparser`: `[section]`, `key = value`
/// or `key: value`, keys case-insensitive, `#`/`;` comment lines. A
/// duplicate section or key, a key outside a section, a continuation
/// line or any other line is an error (as `configparser` in strict mode).
struct Ini {
    sections: BTreeMap<String, BTreeMap<String, String>>,
}

impl Ini {
    fn parse(text: &str) -> std::result::Result<Self, String> {
        let mut sections: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        let mut current: Option<String> = None;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            let at = i + 1;
            if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
                continue;
            }
            if raw.starts_with(char::is_whitespace) {
                return Err(format!("line {at}: an indented (continuation) line"));
            }
            if let Some(rest) = line.strip_prefix('[') {
                let name = rest
                    .strip_suffix(']')
                    .ok_or_else(|| format!("line {at}: a section header without ']'"))?
                    .trim();
                if sections.insert(name.to_string(), BTreeMap::new()).is_some() {
                    return Err(format!("line {at}: section [{name}] appears twice"));
                }
                current = Some(name.to_string());
                continue;
            }
            let split = line
                .find(['=', ':'])
                .ok_or_else(|| format!("line {at}: not 'key = value': '{}'", clip(line)))?;
            let key = line[..split].trim().to_ascii_lowercase();
            let value = line[split + 1..].trim().to_string();
            if key.is_empty() {
                return Err(format!("line {at}: a value without a key"));
            }
            let Some(section) = &current else {
                return Err(format!("line {at}: '{key}' comes before any [section]"));
            };
            let keys = sections.get_mut(section).expect("inserted with its header");
            if keys.insert(key.clone(), value).is_some() {
                return Err(format!("line {at}: [{section}] {key} appears twice"));
            }
        }
        Ok(Self { sections })
    }

    fn get(&self, section: &str, key: &str) -> std::result::Result<Option<&str>, String> {
        let keys = self
            .sections
            .get(section)
            .ok_or_else(|| format!("the [{section}] section is missing (needed for {key})"))?;
        Ok(keys.get(key).map(String::as_str))
    }

    fn required(&self, section: &str, key: &str) -> std::result::Result<&str, String> {
        self.get(section, key)?
            .ok_or_else(|| format!("[{section}] {key} is missing"))
    }

    /// A whole number >= 1.
    fn count(&self, section: &str, key: &str) -> std::result::Result<usize, String> {
        let v = self.required(section, key)?;
        match v.parse::<usize>() {
            Ok(n) if (1..=1 << 20).contains(&n) => Ok(n),
            Ok(_) => Err(format!("[{section}] {key} = {v}: must be 1 to {}", 1 << 20)),
            Err(_) => Err(format!(
                "[{section}] {key} = '{}': not a whole number",
                clip(v)
            )),
        }
    }

    fn parse_number(section: &str, key: &str, v: &str) -> std::result::Result<f64, String> {
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(format!(
                "[{section}] {key} = '{}': not a finite number",
                clip(v)
            )),
        }
    }

    fn number(&self, section: &str, key: &str) -> std::result::Result<f64, String> {
        Self::parse_number(section, key, self.required(section, key)?)
    }

    /// `None` when the key (or its whole section) is absent.
    fn optional_number(
        &self,
        section: &str,
        key: &str,
    ) -> std::result::Result<Option<f64>, String> {
        match self.sections.get(section).and_then(|k| k.get(key)) {
            Some(v) => Self::parse_number(section, key, v).map(Some),
            None => Ok(None),
        }
    }
}

/// At most 40 characters of `s`, for messages.
fn clip(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(40).collect::<String>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An 8-bit RGB PNG (whatever the name) whose blue channel is `tag`
    /// everywhere (red and green: the pixel's column and row).
    fn png(path: &Path, w: u32, h: u32, tag: u8) {
        image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, tag]))
            .save_with_format(path, image::ImageFormat::Png)
            .unwrap();
    }

    /// The tags of the views, read in order.
    fn tags(files: &ViewFiles) -> Vec<u8> {
        read_views(files, &ReadOptions::default())
            .unwrap()
            .iter()
            .map(|v| (v.rgb[2] * 255.0).round() as u8)
            .collect()
    }

    fn names(files: &ViewFiles) -> Vec<String> {
        files.paths.iter().map(|p| file_name(p)).collect()
    }

    /// The error's message, which must be one line.
    fn message<T: std::fmt::Debug>(r: Result<T>) -> String {
        let m = r.unwrap_err().to_string();
        assert!(!m.contains('\n') && !m.is_empty(), "{m:?}");
        m
    }

    fn opts() -> ViewsOptions {
        ViewsOptions::default()
    }

    fn numbered(dir: &Path, fmt: impl Fn(usize) -> String, numbers: impl Iterator<Item = usize>) {
        for k in numbers {
            png(&dir.join(fmt(k)), 4, 3, k as u8);
        }
    }

    /// A `parameters.cfg` as the benchmark ships it (evaluation-toolkit
    /// `data/training/boxes/parameters.cfg`), with `n x n` cameras and a
    /// `w x h` resolution.
    fn hci_cfg(n: usize, w: usize, h: usize) -> String {
        format!(
            "[intrinsics]\nfocal_length_mm = 100.0\nimage_resolution_x_px = {w}\nimage_resolution_y_px = {h}\nsensor_size_mm = 35.0\nfstop = 100.0\n\n\
             [extrinsics]\nnum_cams_x = {n}\nnum_cams_y = {n}\nbaseline_mm = 6.0\nfocus_distance_m = 1.149999976158142\ncenter_cam_x_m = -1.0278820991516113\n\
             center_cam_y_m = -0.5961611866950989\ncenter_cam_z_m = 0.28974613547325134\ncenter_cam_rx_rad = 1.4508237838745117\ncenter_cam_ry_rad = -0.0\n\
             center_cam_rz_rad = -1.153737187385559\n\n\
             [meta]\nscene = boxes\ncategory = training\ndate = 2017-03-14\nversion = v2.0\nauthors = Katrin Honauer, Ole Johannsen, Daniel Kondermann, Bastian Goldluecke\n\
             contact = contact@lightfield-analysis.net\ncycles_seed = 89910808\ndisp_min = -2.2\ndisp_max = 1.4\nfrustum_disp_min = -2.0\nfrustum_disp_max = 2.0\ndepth_map_scale = 10.0\n"
        )
    }

    fn hci_folder(dir: &Path, n: usize) {
        numbered(dir, |k| format!("input_Cam{k:03}.png"), 0..n * n);
        std::fs::write(dir.join(HCI_PARAMETERS), hci_cfg(n, 4, 3)).unwrap();
    }

    #[test]
    fn numbered_from_one_in_row_major_order_ignoring_unrelated_files() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("dragon-{k:02}.png"), 1..=9);
        for f in [
            "README",
            "notes.json",
            HCI_PARAMETERS,
            "preview.png",
            ".dragon-05.png",
        ] {
            std::fs::write(d.path().join(f), b"not a view").unwrap();
        }
        std::fs::create_dir(d.path().join("dragon-10.png")).unwrap();
        let v = discover(d.path(), &opts()).unwrap();
        assert_eq!(
            (v.layout, v.views_per_axis, v.first_index),
            (Layout::Numbered, 3, 1)
        );
        let want: Vec<String> = (1..=9).map(|k| format!("dragon-{k:02}.png")).collect();
        assert_eq!(names(&v), want);
        assert_eq!(tags(&v), (1..=9).collect::<Vec<u8>>());
        assert!(v.hci.is_none());
    }

    #[test]
    fn numbered_from_zero_without_padding_sorts_by_number() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("shot_{k}.png"), 0..16);
        let v = discover(d.path(), &opts()).unwrap();
        assert_eq!((v.views_per_axis, v.first_index), (4, 0));
        assert_eq!(tags(&v), (0..16).collect::<Vec<u8>>());
        assert_eq!(file_name(&v.paths[10]), "shot_10.png");
    }

    #[test]
    fn hci_order_parameters_and_the_files_it_ignores() {
        let d = tempfile::tempdir().unwrap();
        hci_folder(d.path(), 3);
        for f in [
            "gt_disp_lowres.pfm",
            "gt_depth_highres.pfm",
            "gt_disp_lowres_Cam000.pfm",
            "gt_disp_lowres_Cam001.pfm",
            "objectids_highres.png",
            "valid_mask.png",
            "stratified_01.png",
        ] {
            std::fs::write(d.path().join(f), b"not a view").unwrap();
        }
        let v = discover(d.path(), &opts()).unwrap();
        assert_eq!(
            (v.layout, v.views_per_axis, v.first_index),
            (Layout::Hci, 3, 0)
        );
        let want: Vec<String> = (0..9).map(|k| format!("input_Cam{k:03}.png")).collect();
        assert_eq!(names(&v), want);
        assert_eq!(tags(&v), (0..9).collect::<Vec<u8>>());
        let p = v.hci.as_ref().unwrap();
        assert_eq!(p.path, d.path().join(HCI_PARAMETERS));
        assert_eq!((p.resolution_px, p.num_cams), ([4, 3], [3, 3]));
        assert_eq!(
            (
                p.baseline_mm,
                p.focus_distance_m,
                p.focal_length_mm,
                p.sensor_size_mm
            ),
            (6.0, 1.149999976158142, 100.0, 35.0)
        );
        assert_eq!(
            (p.fstop, p.disparity_range_px),
            (Some(100.0), Some([-2.2, 1.4]))
        );
        // The toolkit's offset for this scene: 6 * 100 / 1.15 / 1000 / 35 * 4.
        assert!(
            (p.disparity_at_infinity_px() - 6.0 * 100.0 / 1149.999976158142 / 35.0 * 4.0).abs()
                < 1e-12
        );
        // Named explicitly, and through a pattern with --layout hci.
        let mut o = opts();
        o.layout = Some(Layout::Hci);
        assert_eq!(discover(d.path(), &o).unwrap(), v);
        let p = discover(&d.path().join("input_Cam%03d.png"), &o).unwrap();
        assert_eq!(
            (p.layout, &p.paths, &p.hci),
            (Layout::Hci, &v.paths, &v.hci)
        );
        // Without --layout the pattern is a numbered set, in the same order.
        let p = discover(&d.path().join("input_Cam%03d.png"), &opts()).unwrap();
        assert_eq!(
            (p.layout, &p.paths, p.hci.is_none()),
            (Layout::Numbered, &v.paths, true)
        );
    }

    /// Views rendered by the benchmark's camera model (blender add-on
    /// `create_cameras`/`create_camera`, see [`HciParameters`]): camera
    /// `(i, j)` at `x = (j - c) b`, `y = (c - i) b`, looking down `-Z`,
    /// shifted to keep the focus plane `D` fixed. A point behind that
    /// plane (red) must move right with `ix` and down with `iy`, one in
    /// front (green) the other way.
    #[test]
    fn hci_camera_model_maps_to_our_view_convention() {
        let d = tempfile::tempdir().unwrap();
        let (n, res) = (5usize, 32usize);
        let (f, s, focus, b) = (100.0, 35.0, 1.0, 0.044);
        let c = (n - 1) as f64 / 2.0;
        let pixel = |x: f64, y: f64, z: f64| {
            // Image coordinates in sensor widths, then pixels from the top left.
            let u = f / s * ((0.0 - x) / z + x / focus);
            let v = f / s * ((0.0 - y) / z + y / focus);
            let col = (res as f64 / 2.0 + u * res as f64).floor() as u32;
            let row = (res as f64 / 2.0 - v * res as f64).floor() as u32;
            (col, row)
        };
        for i in 0..n {
            for j in 0..n {
                let (x, y) = ((j as f64 - c) * b, (c - i as f64) * b);
                let behind = pixel(x, y, 2.0);
                let front = pixel(x, y, 0.5);
                let img = image::RgbImage::from_fn(res as u32, res as u32, |px, py| {
                    image::Rgb([
                        if (px, py) == behind { 255 } else { 0 },
                        if (px, py) == front { 255 } else { 0 },
                        0,
                    ])
                });
                img.save(d.path().join(format!("input_Cam{:03}.png", i * n + j)))
                    .unwrap();
            }
        }
        std::fs::write(d.path().join(HCI_PARAMETERS), hci_cfg(n, res, res)).unwrap();
        let files = discover(d.path(), &opts()).unwrap();
        let views = read_views(&files, &ReadOptions::default()).unwrap();
        let find = |v: &InputImage, ch: usize| {
            let p = (0..v.width * v.height)
                .find(|&p| v.rgb[3 * p + ch] > 0.5)
                .expect("the point is in view");
            (p % v.width, p / v.width)
        };
        for iy in 0..n {
            for ix in 0..n {
                let v = &views[iy * n + ix];
                let (bx, by) = find(v, 0);
                let (fx, fy) = find(v, 1);
                if ix + 1 < n {
                    let next = &views[iy * n + ix + 1];
                    assert!(find(next, 0).0 > bx, "behind moves right with ix");
                    assert!(find(next, 1).0 < fx, "in front moves left with ix");
                    assert_eq!(find(next, 0).1, by);
                }
                if iy + 1 < n {
                    let next = &views[(iy + 1) * n + ix];
                    assert!(find(next, 0).1 > by, "behind moves down with iy");
                    assert!(find(next, 1).1 < fy, "in front moves up with iy");
                    assert_eq!(find(next, 0).0, bx);
                }
            }
        }
    }

    /// The tool names view `(ix, iy)` `view-IX-IY` (simulate.rs,
    /// pipeline.rs): reading its folder puts each at `iy * n + ix`, with
    /// the writer's angles.
    #[test]
    fn tool_layout_reads_the_views_as_the_writer_names_them() {
        use crate::io::write::{write_exr, ExrCompression, ExrPrecision};
        let d = tempfile::tempdir().unwrap();
        let ov = crate::display::DisplayOverrides {
            views_per_axis: Some(3),
            ..Default::default()
        };
        let display = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&ov)
            .unwrap();
        let n = display.views_per_axis;
        let a = crate::model::view_angles_deg(n, display.fov_deg);
        for iy in 0..n {
            for ix in 0..n {
                write_exr(
                    &d.path().join(format!("view-{ix}-{iy}.exr")),
                    4,
                    3,
                    vec![
                        ("R", vec![ix as f32; 12]),
                        ("G", vec![iy as f32; 12]),
                        ("B", vec![0.5; 12]),
                    ],
                    ExrPrecision::Float,
                    ExrCompression::None,
                    None,
                )
                .unwrap();
            }
        }
        // The tool's other outputs are ignored.
        for f in [
            "layer-0.exr",
            "layer-1.tif",
            "layer-0-preview.png",
            "view-0-0.png",
            "view-centre.exr",
            "error-0-0.exr",
            "error-1-0.png",
            "report.json",
        ] {
            std::fs::write(d.path().join(f), b"not a view").unwrap();
        }
        let files = discover(d.path(), &opts()).unwrap();
        assert_eq!(
            (files.layout, files.views_per_axis, files.first_index),
            (Layout::Tool, n, 0)
        );
        let written = crate::simulate::written_views(&display);
        assert!(written.len() >= 4);
        for (name, tx, ty) in written {
            let Some(k) = files
                .paths
                .iter()
                .position(|p| file_name(p) == format!("{name}.exr"))
            else {
                assert_eq!(name, "view-centre");
                continue;
            };
            assert_eq!((a[k % n], a[k / n]), (tx, ty), "{name}");
        }
        let views = read_views(&files, &ReadOptions::default()).unwrap();
        for (k, v) in views.iter().enumerate() {
            assert_eq!((v.rgb[0], v.rgb[1]), ((k % n) as f32, (k / n) as f32));
        }
    }

    #[test]
    fn tool_layout_takes_padding_and_names_a_missing_view_as_its_neighbours() {
        let d = tempfile::tempdir().unwrap();
        for (ix, iy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            png(&d.path().join(format!("view-{ix:02}-{iy:02}.exr")), 4, 3, 0);
        }
        let v = discover(d.path(), &opts()).unwrap();
        assert_eq!(
            names(&v),
            [
                "view-00-00.exr",
                "view-01-00.exr",
                "view-00-01.exr",
                "view-01-01.exr"
            ]
        );
        std::fs::remove_file(d.path().join("view-01-00.exr")).unwrap();
        let m = message(discover(d.path(), &opts()));
        assert!(m.contains("view-01-00.exr") && m.contains("missing"), "{m}");
        // A numbered set beside the tool's views is another light field.
        png(&d.path().join("view-01-00.exr"), 4, 3, 0);
        numbered(d.path(), |k| format!("other-{k}.png"), 1..=4);
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("mixed layouts") && m.contains("other-%d.png"),
            "{m}"
        );
    }

    #[test]
    fn grid_patterns_from_zero_or_one_padded_or_not_and_positional() {
        for start in [0usize, 1] {
            for pad in [false, true] {
                let d = tempfile::tempdir().unwrap();
                for iy in start..start + 3 {
                    for ix in start..start + 3 {
                        let name = if pad {
                            format!("v_{iy:02}_{ix:02}.png")
                        } else {
                            format!("v_{iy}_{ix}.png")
                        };
                        png(&d.path().join(name), 4, 3, (10 * iy + ix) as u8);
                    }
                }
                png(&d.path().join("v_preview.png"), 4, 3, 99);
                let pattern = d.path().join(if pad {
                    "v_%02d_%02d.png"
                } else {
                    "v_%d_%d.png"
                });
                let v = discover(&pattern, &opts()).unwrap();
                assert_eq!(
                    (v.layout, v.views_per_axis, v.first_index),
                    (Layout::Grid, 3, start as u64)
                );
                let want: Vec<u8> = (start..start + 3)
                    .flat_map(|iy| (start..start + 3).map(move |ix| (10 * iy + ix) as u8))
                    .collect();
                assert_eq!(tags(&v), want, "start {start}, padded {pad}");
                // Positional conversions: the name holds ix first.
                let swapped = d.path().join(if pad {
                    "v_%2$02d_%1$02d.png"
                } else {
                    "v_%2$d_%1$d.png"
                });
                let s = discover(&swapped, &opts()).unwrap();
                let transposed: Vec<u8> = (start..start + 3)
                    .flat_map(|iy| (start..start + 3).map(move |ix| (10 * ix + iy) as u8))
                    .collect();
                assert_eq!(tags(&s), transposed);
            }
        }
    }

    #[test]
    fn one_conversion_is_a_numbered_set() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("dragon-{k:02}.png"), 1..=4);
        numbered(d.path(), |k| format!("other-{k:02}.png"), 1..=9);
        png(&d.path().join("dragon-preview.png"), 4, 3, 0);
        let v = discover(&d.path().join("dragon-%02d.png"), &opts()).unwrap();
        assert_eq!(
            (v.layout, v.views_per_axis, v.first_index),
            (Layout::Numbered, 2, 1)
        );
        assert_eq!(tags(&v), [1, 2, 3, 4]);
        // %02d takes at least two digits.
        png(&d.path().join("dragon-5.png"), 4, 3, 5);
        assert_eq!(
            discover(&d.path().join("dragon-%02d.png"), &opts()).unwrap(),
            v
        );
    }

    #[test]
    fn reversal_flags_flip_either_index() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("v{k}.png"), 0..9);
        let read = |rx: bool, ry: bool| {
            let mut o = opts();
            o.reverse_x = rx;
            o.reverse_y = ry;
            tags(&discover(d.path(), &o).unwrap())
        };
        assert_eq!(read(false, false), [0, 1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(read(true, false), [2, 1, 0, 5, 4, 3, 8, 7, 6]);
        assert_eq!(read(false, true), [6, 7, 8, 3, 4, 5, 0, 1, 2]);
        assert_eq!(read(true, true), [8, 7, 6, 5, 4, 3, 2, 1, 0]);
    }

    #[test]
    fn grid_option_fixes_the_count() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("dragon-{k:02}.png"), 1..=8);
        let grid = |g: usize| {
            let mut o = opts();
            o.grid = Some(g);
            o
        };
        // 8 views: no square; with --grid 3 the ninth is missing.
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("8 views")
                && m.contains("square")
                && m.contains(&d.path().display().to_string()),
            "{m}"
        );
        let m = message(discover(d.path(), &grid(3)));
        assert!(
            m.contains("dragon-09.png") && m.contains("view 9 is missing"),
            "{m}"
        );
        numbered(d.path(), |k| format!("dragon-{k:02}.png"), 9..=9);
        assert_eq!(discover(d.path(), &grid(3)).unwrap().views_per_axis, 3);
        let m = message(discover(d.path(), &grid(2)));
        assert!(m.contains("dragon-05.png") && m.contains("--grid 2"), "{m}");
        // 98 views with --grid 7: the count must be 49.
        numbered(d.path(), |k| format!("dragon-{k:02}.png"), 10..=98);
        let m = message(discover(d.path(), &grid(7)));
        assert!(m.contains("dragon-50.png") && m.contains("98 files"), "{m}");
        let m = message(discover(d.path(), &opts()));
        assert!(m.contains("98 views"), "{m}");
        assert!(discover(d.path(), &grid(0))
            .unwrap_err()
            .to_string()
            .contains("--grid"));
        // A grid pattern with --grid: views beyond it are an error.
        let g = tempfile::tempdir().unwrap();
        for iy in 0..3 {
            for ix in 0..3 {
                png(&g.path().join(format!("v_{iy}_{ix}.png")), 4, 3, 0);
            }
        }
        let pattern = g.path().join("v_%d_%d.png");
        assert_eq!(discover(&pattern, &grid(3)).unwrap().views_per_axis, 3);
        let m = message(discover(&pattern, &grid(2)));
        assert!(m.contains("v_0_2.png") && m.contains("--grid 2"), "{m}");
        let m = message(discover(&pattern, &grid(4)));
        assert!(m.contains("v_0_3.png") && m.contains("missing"), "{m}");
    }

    #[test]
    fn folder_errors_name_the_folder_or_file() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().display().to_string();
        // Empty.
        let m = message(discover(d.path(), &opts()));
        assert!(m.contains(&dir) && m.contains("no files"), "{m}");
        // Nothing recognisable: says what it looked for and what it found.
        for f in ["README", "notes.json", "preview.png"] {
            std::fs::write(d.path().join(f), b"x").unwrap();
        }
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("looked for")
                && m.contains("input_Cam000.png")
                && m.contains("view-IX-IY.exr")
                && m.contains("README"),
            "{m}"
        );
        // Two numbered sets.
        numbered(d.path(), |k| format!("a-{k}.png"), 1..=4);
        numbered(d.path(), |k| format!("b-{k}.exr"), 1..=4);
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("mixed layouts") && m.contains("a-%d.png") && m.contains("b-%d.exr"),
            "{m}"
        );
        // HCI views beside the tool's.
        let h = tempfile::tempdir().unwrap();
        hci_folder(h.path(), 2);
        png(&h.path().join("view-0-0.exr"), 4, 3, 0);
        let m = message(discover(h.path(), &opts()));
        assert!(
            m.contains("mixed layouts")
                && m.contains("input_Cam000.png")
                && m.contains("view-0-0.exr"),
            "{m}"
        );
        // --layout grid wants a pattern; --layout hci/tool want their files.
        let mut o = opts();
        o.layout = Some(Layout::Grid);
        assert!(message(discover(d.path(), &o)).contains("pattern"));
        o.layout = Some(Layout::Tool);
        assert!(message(discover(d.path(), &o)).contains("view-IX-IY.exr"));
        o.layout = Some(Layout::Hci);
        assert!(message(discover(d.path(), &o)).contains("input_Cam000.png"));
    }

    #[test]
    fn numbering_errors_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        // A gap: the missing view, named as its neighbours.
        numbered(
            d.path(),
            |k| format!("dragon-{k:02}.png"),
            (1..=9).filter(|&k| k != 5),
        );
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("dragon-05.png") && m.contains("view 5 is missing"),
            "{m}"
        );
        // One number twice.
        png(&d.path().join("dragon-05.png"), 4, 3, 5);
        png(&d.path().join("dragon-5.png"), 4, 3, 5);
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("dragon-05.png") && m.contains("dragon-5.png") && m.contains("twice"),
            "{m}"
        );
        // Numbers from 2.
        let e = tempfile::tempdir().unwrap();
        numbered(e.path(), |k| format!("v{k}.png"), 2..=5);
        let m = message(discover(e.path(), &opts()));
        assert!(m.contains("v2.png") && m.contains("from 2"), "{m}");
        // A grid index twice, and a grid that is not square.
        let g = tempfile::tempdir().unwrap();
        for iy in 0..2 {
            for ix in 0..3 {
                png(&g.path().join(format!("v_{iy}_{ix}.png")), 4, 3, 0);
            }
        }
        let m = message(discover(&g.path().join("v_%d_%d.png"), &opts()));
        assert!(
            m.contains("2 rows of 3") && m.contains("v_%d_%d.png"),
            "{m}"
        );
        png(&g.path().join("v_01_1.png"), 4, 3, 0);
        let m = message(discover(&g.path().join("v_%d_%d.png"), &opts()));
        assert!(
            m.contains("v_01_1.png") && m.contains("v_1_1.png") && m.contains("twice"),
            "{m}"
        );
    }

    #[test]
    fn input_and_pattern_errors() {
        let d = tempfile::tempdir().unwrap();
        png(&d.path().join("a.png"), 4, 3, 0);
        let m = message(discover(&d.path().join("a.png"), &opts()));
        assert!(m.contains("a.png") && m.contains("not a folder"), "{m}");
        let m = message(discover(&d.path().join("nothing"), &opts()));
        assert!(m.contains("nothing") && m.contains("no such folder"), "{m}");
        let m = message(discover(&d.path().join("gone/v_%d_%d.png"), &opts()));
        assert!(m.contains("gone") && m.contains("no such folder"), "{m}");
        let m = message(discover(&d.path().join("v_%d_%d.png"), &opts()));
        assert!(
            m.contains("v_%d_%d.png") && m.contains("no files match"),
            "{m}"
        );
        for (bad, why) in [
            ("v_%d_%d_%d.png", "3 conversions"),
            ("v_%2d.png", "spaces"),
            ("v_%s.png", "not an integer conversion"),
            ("v_%d%d.png", "text between"),
            ("v_%1$d_%d.png", "mixes"),
            ("v_%1$d_%1$d.png", "once each"),
            ("v_%", "middle of a conversion"),
        ] {
            let m = message(discover(&d.path().join(bad), &opts()));
            assert!(m.contains(bad) && m.contains(why), "{bad}: {m}");
        }
        let mut o = opts();
        o.layout = Some(Layout::Tool);
        assert!(message(discover(&d.path().join("v_%d_%d.png"), &o)).contains("--layout tool"));
    }

    #[test]
    fn patterns_parse_match_and_print() {
        let p = NamePattern::parse(Path::new("a/v_%02d_%d.exr"))
            .unwrap()
            .unwrap();
        assert_eq!(p.path_of(&[3, 12]), Path::new("a/v_03_12.exr"));
        assert_eq!(p.values_of("v_03_12.exr"), Some(vec![3, 12]));
        assert_eq!(p.values_of("v_123_0.exr"), Some(vec![123, 0]));
        assert_eq!(p.values_of("v_3_12.exr"), None, "narrower than the padding");
        assert_eq!(p.values_of("v_03_x.exr"), None);
        assert_eq!(p.display(), "a/v_%02d_%d.exr");
        // Positional: the name's first number is ix.
        let p = NamePattern::parse(Path::new("v%2$d-%1$d.png"))
            .unwrap()
            .unwrap();
        assert_eq!(p.values_of("v7-2.png"), Some(vec![2, 7]));
        assert_eq!(p.name_of(&[2, 7]), "v7-2.png");
        // Digits in the text between conversions: the split that fits.
        let p = NamePattern::parse(Path::new("c%d1%d.png"))
            .unwrap()
            .unwrap();
        assert_eq!(p.values_of("c2314.png"), Some(vec![23, 4]));
        // A literal percent.
        let p = NamePattern::parse(Path::new("100%%_%d.png"))
            .unwrap()
            .unwrap();
        assert_eq!(p.values_of("100%_4.png"), Some(vec![4]));
        assert_eq!(p.display_name(), "100%%_%d.png");
        assert!(NamePattern::parse(Path::new("plain.png"))
            .unwrap()
            .is_none());
        assert_eq!("hci".parse::<Layout>().unwrap(), Layout::Hci);
        assert!("stanford".parse::<Layout>().is_err());
    }

    #[test]
    fn read_errors_name_the_view() {
        let d = tempfile::tempdir().unwrap();
        numbered(d.path(), |k| format!("v-{k}.png"), 1..=4);
        // A view of another size.
        png(&d.path().join("v-4.png"), 5, 3, 4);
        let files = discover(d.path(), &opts()).unwrap();
        let m = message(read_views(&files, &ReadOptions::default()));
        assert!(
            m.contains("v-4.png") && m.contains("5x3") && m.contains("v-1.png is 4x3"),
            "{m}"
        );
        // A truncated PNG: the reader's error, with the file.
        png(&d.path().join("v-4.png"), 4, 3, 4);
        let bytes = std::fs::read(d.path().join("v-3.png")).unwrap();
        std::fs::write(d.path().join("v-3.png"), &bytes[..bytes.len() / 2]).unwrap();
        let m = message(read_views(&files, &ReadOptions::default()));
        assert!(m.contains("v-3.png"), "{m}");
        // A linear view among encoded ones (a PFM with a PNG name: read by
        // content).
        png(&d.path().join("v-3.png"), 4, 3, 3);
        let mut pfm = b"PF\n4 3\n-1.0\n".to_vec();
        pfm.extend(std::iter::repeat_n(0.5f32.to_le_bytes(), 36).flatten());
        std::fs::write(d.path().join("v-2.png"), &pfm).unwrap();
        let m = message(read_views(&files, &ReadOptions::default()));
        assert!(
            m.contains("v-2.png") && m.contains("linear") && m.contains("display-encoded"),
            "{m}"
        );
    }

    #[test]
    fn views_must_declare_the_same_chromaticities() {
        use crate::io::write::{write_exr, ExrCompression, ExrPrecision};
        let d = tempfile::tempdir().unwrap();
        let p3 = crate::colour::Chromaticities::from_array([
            0.68, 0.32, 0.265, 0.69, 0.15, 0.06, 0.3127, 0.329,
        ]);
        for (ix, iy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let tag = ((ix, iy) == (1, 1)).then(|| crate::io::write::exr_chromaticities(&p3));
            write_exr(
                &d.path().join(format!("view-{ix}-{iy}.exr")),
                4,
                3,
                vec![
                    ("R", vec![0.5; 12]),
                    ("G", vec![0.5; 12]),
                    ("B", vec![0.5; 12]),
                ],
                ExrPrecision::Half,
                ExrCompression::None,
                tag,
            )
            .unwrap();
        }
        let files = discover(d.path(), &opts()).unwrap();
        let m = message(read_views(&files, &ReadOptions::default()));
        assert!(
            m.contains("view-1-1.exr")
                && m.contains("chromaticities")
                && m.contains("0.68")
                && m.contains("none"),
            "{m}"
        );
    }

    #[test]
    fn the_whole_light_field_is_checked_against_the_budget_before_decoding() {
        let d = tempfile::tempdir().unwrap();
        for k in 1..=9 {
            png(&d.path().join(format!("v-{k}.png")), 16, 16, k as u8);
        }
        // A corrupt later view: the budget is checked before it is read.
        std::fs::write(d.path().join("v-5.png"), b"\x89PNG broken").unwrap();
        let files = discover(d.path(), &opts()).unwrap();
        // One view (16 x 16 x 12 bytes) fits; nine do not.
        let read = ReadOptions {
            max_bytes: Some(16 * 16 * 12 * 5),
            ..ReadOptions::default()
        };
        let e = read_views(&files, &read).unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        let m = e.to_string();
        assert!(
            m.contains("9 views of 16x16") && m.contains("v-1.png"),
            "{m}"
        );
        // bytes_per_pixel counts per pixel of each view.
        let read = ReadOptions {
            max_bytes: Some(16 * 16 * 9 * 100),
            bytes_per_pixel: 101,
            ..ReadOptions::default()
        };
        assert!(matches!(
            read_views(&files, &read),
            Err(Error::TooLarge { .. })
        ));
        let read = ReadOptions {
            bytes_per_pixel: 100,
            ..read
        };
        let m = message(read_views(&files, &read));
        assert!(
            m.contains("v-5.png"),
            "within the budget, the corrupt view: {m}"
        );
    }

    #[test]
    fn hci_parameter_errors_name_the_file_and_the_key() {
        let good = hci_cfg(3, 4, 3);
        let cases: Vec<(String, &str)> = vec![
            (
                good.replace("[extrinsics]", "[extra]"),
                "[extrinsics] section is missing",
            ),
            (
                good.replace("num_cams_x = 3\n", ""),
                "[extrinsics] num_cams_x is missing",
            ),
            (
                good.replace("num_cams_x = 3", "num_cams_x = nine"),
                "num_cams_x = 'nine': not a whole number",
            ),
            (
                good.replace("num_cams_y = 3", "num_cams_y = 3.0"),
                "num_cams_y = '3.0'",
            ),
            (
                good.replace("num_cams_y = 3", "num_cams_y = 0"),
                "num_cams_y = 0",
            ),
            (
                good.replace("baseline_mm = 6.0", "baseline_mm = abc"),
                "baseline_mm = 'abc': not a finite number",
            ),
            (
                good.replace("baseline_mm = 6.0", "baseline_mm = -6"),
                "baseline_mm = -6: must be > 0",
            ),
            (
                good.replace("focal_length_mm = 100.0", "focal_length_mm = inf"),
                "focal_length_mm = 'inf'",
            ),
            (
                good.replace(
                    "focus_distance_m = 1.149999976158142",
                    "focus_distance_m = -1",
                ),
                "focus_distance_m = -1",
            ),
            (
                good.replace("image_resolution_x_px = 4\n", ""),
                "image_resolution_x_px is missing",
            ),
            (
                good.replace("disp_max = 1.4\n", ""),
                "[meta] disp_max is missing",
            ),
            (
                good.replace("disp_min = -2.2", "disp_min = 2.2"),
                "disp_min = 2.2 is above disp_max",
            ),
            (
                good.replace("fstop = 100.0", "fstop = f/8"),
                "fstop = 'f/8'",
            ),
            (
                good.replace("num_cams_y = 3", "num_cams_y = 3\nnum_cams_y = 3"),
                "num_cams_y appears twice",
            ),
            (
                good.replace("baseline_mm = 6.0", "baseline_mm 6.0"),
                "not 'key = value'",
            ),
            (format!("stray = 1\n{good}"), "before any [section]"),
            (
                good.replace("num_cams_y = 3", "num_cams_y = 2"),
                "num_cams_x = 3 and num_cams_y = 2",
            ),
        ];
        for (text, want) in cases {
            let d = tempfile::tempdir().unwrap();
            hci_folder(d.path(), 3);
            std::fs::write(d.path().join(HCI_PARAMETERS), &text).unwrap();
            let m = message(discover(d.path(), &opts()));
            assert!(
                m.contains("parameters.cfg") && m.contains(want),
                "want '{want}': {m}"
            );
        }
        // The real format parses with ':' too, as configparser reads it.
        let d = tempfile::tempdir().unwrap();
        hci_folder(d.path(), 3);
        std::fs::write(
            d.path().join(HCI_PARAMETERS),
            good.replace("baseline_mm = 6.0", "baseline_mm: 6.0"),
        )
        .unwrap();
        assert_eq!(
            discover(d.path(), &opts())
                .unwrap()
                .hci
                .unwrap()
                .baseline_mm,
            6.0
        );
    }

    #[test]
    fn hci_counts_and_sizes_must_agree_with_the_files() {
        // A missing view: the count comes from parameters.cfg.
        let d = tempfile::tempdir().unwrap();
        hci_folder(d.path(), 3);
        std::fs::remove_file(d.path().join("input_Cam004.png")).unwrap();
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("input_Cam004.png") && m.contains("missing") && m.contains("parameters.cfg"),
            "{m}"
        );
        // The last one missing, too.
        png(&d.path().join("input_Cam004.png"), 4, 3, 4);
        std::fs::remove_file(d.path().join("input_Cam008.png")).unwrap();
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("input_Cam008.png") && m.contains("missing"),
            "{m}"
        );
        // More views than it says.
        png(&d.path().join("input_Cam008.png"), 4, 3, 8);
        png(&d.path().join("input_Cam009.png"), 4, 3, 9);
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("input_Cam009.png") && m.contains("parameters.cfg"),
            "{m}"
        );
        std::fs::remove_file(d.path().join("input_Cam009.png")).unwrap();
        // --grid that disagrees with it.
        let mut o = opts();
        o.grid = Some(4);
        let m = message(discover(d.path(), &o));
        assert!(
            m.contains("parameters.cfg") && m.contains("--grid 4"),
            "{m}"
        );
        // A resolution the images do not have.
        std::fs::write(d.path().join(HCI_PARAMETERS), hci_cfg(3, 512, 3)).unwrap();
        let files = discover(d.path(), &opts()).unwrap();
        let m = message(read_views(&files, &ReadOptions::default()));
        assert!(
            m.contains("parameters.cfg")
                && m.contains("image_resolution_x_px = 512")
                && m.contains("input_Cam000.png is 4x3"),
            "{m}"
        );
        // No parameters.cfg at all: the pattern reads the views without it.
        std::fs::remove_file(d.path().join(HCI_PARAMETERS)).unwrap();
        let m = message(discover(d.path(), &opts()));
        assert!(
            m.contains("parameters.cfg")
                && m.contains("no such file")
                && m.contains("input_Cam%03d.png"),
            "{m}"
        );
    }
}
