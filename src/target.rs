//! The target (docs/model.md, "Target"): the input luminance scaled so that its
//! reference peak maps to the display peak, clipped to the display range,
//! and turned into absorbance `A* = -ln(L*/B)`.

use crate::display::Display;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// How the global scale of the input is chosen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "lowercase")]
pub enum PeakRule {
    /// The scale that minimises the clipping error: the mean over pixels
    /// with `Y > 0` of the squared distance of `ln(scale Y)` from the
    /// display's log range (see [`auto_log_scale`]). The default.
    #[default]
    Auto,
    /// The given percentile of `Y` over all pixels (default 99.9),
    /// linearly interpolated between ranks.
    Percentile { percentile: f64 },
    /// The maximum of `Y`.
    Max,
    /// The input is in absolute cd/m^2 and this luminance maps to the
    /// display peak.
    Nits { peak_cd_m2: f64 },
}

/// The exposure rule's optimum: for the positive log luminances `ln_y`
/// (any order) and the display's log range `[ln_black, ln_peak]`, the log
/// scale `s` that minimises `E(s) = sum_i d(ln_y_i + s)^2`, where `d` is
/// the distance from the range, with `E(s) / n` (nepers^2 per pixel).
///
/// `E` is convex and piecewise quadratic in `s`; its derivative
/// `E'(s) / 2 = (n_hi + n_lo) s + S_hi + S_lo - n_hi ln_peak - n_lo ln_black`
/// (counts and sums of the values above and below the range at `s`) is
/// non-decreasing, so bisection on the sorted values finds the piece where
/// it changes sign, and that piece's root is exact. Where the image's log
/// range fits the display's, every scale of a plateau clips nothing; the
/// rule then maps the maximum to the peak (the brightest of them). `None`
/// when no value is given.
pub fn auto_log_scale(ln_y: &mut [f64], ln_black: f64, ln_peak: f64) -> Option<(f64, f64)> {
    use rayon::prelude::*;
    let n = ln_y.len();
    if n == 0 {
        return None;
    }
    ln_y.par_sort_unstable_by(f64::total_cmp);
    let l = &*ln_y;
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for &v in l {
        acc += v;
        prefix.push(acc);
    }
    // The piece at s: (values below the range, first value above it).
    let piece = |s: f64| -> (usize, usize) {
        (
            l.partition_point(|&v| v + s < ln_black),
            l.partition_point(|&v| v + s <= ln_peak),
        )
    };
    let slope_root = |(lo, hi): (usize, usize)| -> Option<f64> {
        let (n_lo, n_hi) = (lo as f64, (n - hi) as f64);
        if lo == 0 && hi == n {
            return None;
        }
        let (s_lo, s_hi) = (prefix[lo], prefix[n] - prefix[hi]);
        Some((n_hi * ln_peak + n_lo * ln_black - s_hi - s_lo) / (n_hi + n_lo))
    };
    let derivative = |s: f64| -> f64 {
        let (lo, hi) = piece(s);
        let (n_lo, n_hi) = (lo as f64, (n - hi) as f64);
        let (s_lo, s_hi) = (prefix[lo], prefix[n] - prefix[hi]);
        (n_hi + n_lo) * s + s_hi + s_lo - n_hi * ln_peak - n_lo * ln_black
    };
    let (l_min, l_max) = (l[0], l[n - 1]);
    // Below a everything is under the range (E' < 0), above b over it.
    let (mut a, mut b) = (ln_black - l_max - 1.0, ln_peak - l_min + 1.0);
    let s = loop {
        let m = 0.5 * (a + b);
        let pm = piece(m);
        if piece(a) == pm && pm == piece(b) || m <= a || m >= b {
            break match slope_root(pm) {
                Some(r) => r.clamp(a, b),
                // A plateau: nothing clips.
                None => ln_peak - l_max,
            };
        }
        // On a plateau (E' = 0) move right: the search then ends at the
        // plateau's upper edge, the brightest scale that clips nothing.
        if derivative(m) <= 0.0 {
            a = m;
        } else {
            b = m;
        }
    };
    let error = l
        .par_iter()
        .map(|&v| clip_distance(v + s, ln_black, ln_peak).powi(2))
        .sum::<f64>();
    Some((s, error / n as f64))
}

/// The distance of `x` from `[lo, hi]`.
#[inline]
fn clip_distance(x: f64, lo: f64, hi: f64) -> f64 {
    (lo - x).max(x - hi).max(0.0)
}

/// The clipping error of `scale` on luminance `y`: the mean over samples
/// with `Y > 0` (after [`clean_sample`]) of the squared distance of
/// `ln(scale Y)` from `[ln black, ln peak]` (nepers^2), and the count of
/// those samples. The part of the log error that no layers can recover.
///
/// The reference of [`exposure`]'s one-pass figures.
#[cfg_attr(not(any(test, feature = "internals")), allow(dead_code))]
pub fn clipping_error(y: &[f64], scale: f64, display: &Display) -> (f64, usize) {
    use rayon::prelude::*;
    let (lb, lp) = (display.black_cd_m2().ln(), display.peak_cd_m2().ln());
    let ls = scale.ln();
    let (sum, count) = y
        .par_chunks(1 << 14)
        .map(|c| {
            let (mut s, mut n) = (0.0, 0usize);
            for &v in c {
                let v = clean_sample(v);
                if v > 0.0 {
                    s += clip_distance(v.ln() + ls, lb, lp).powi(2);
                    n += 1;
                }
            }
            (s, n)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0.0, 0), |(s, n), (a, b)| (s + a, n + b));
    (if count > 0 { sum / count as f64 } else { 0.0 }, count)
}

impl PeakRule {
    /// What the rule maps to the display peak, for reports.
    pub fn label(&self) -> String {
        match *self {
            PeakRule::Auto => "auto (least clipping error)".into(),
            PeakRule::Percentile { percentile } => format!("{percentile}th percentile to peak"),
            PeakRule::Max => "maximum to peak".into(),
            PeakRule::Nits { peak_cd_m2 } => format!("{peak_cd_m2} cd/m^2 to peak"),
        }
    }

    pub fn validate(&self) -> Result<()> {
        match *self {
            PeakRule::Percentile { percentile } if !(percentile > 0.0 && percentile <= 100.0) => {
                Err(Error::param(format!(
                    "peak percentile must be in (0, 100], got {percentile}"
                )))
            }
            PeakRule::Nits { peak_cd_m2 } if !(peak_cd_m2.is_finite() && peak_cd_m2 > 0.0) => {
                Err(Error::param(format!(
                    "peak luminance must be > 0 cd/m^2, got {peak_cd_m2}"
                )))
            }
            _ => Ok(()),
        }
    }
}

/// The `p`-th percentile (0..=100) of `values`, linearly interpolated
/// between ranks (rank `p/100 * (n-1)`, as numpy's default).
#[cfg_attr(not(feature = "internals"), allow(dead_code))]
pub fn percentile(values: &[f64], p: f64) -> f64 {
    percentile_in_place(&mut values.to_vec(), p)
}

/// [`percentile`] on values it may reorder (no copy).
pub fn percentile_in_place(v: &mut [f64], p: f64) -> f64 {
    assert!(!v.is_empty());
    let rank = p / 100.0 * (v.len() - 1) as f64;
    let lo = rank.floor() as usize;
    let hi = rank.ceil() as usize;
    let (_, &mut vlo, rest) = v.select_nth_unstable_by(lo, f64::total_cmp);
    let vhi = if hi == lo {
        vlo
    } else {
        // The next order statistic is the minimum of the upper part.
        rest.iter().copied().fold(f64::INFINITY, f64::min)
    };
    vlo + (vhi - vlo) * (rank - lo as f64)
}

/// The luminance target of one run.
#[derive(Debug, Clone)]
pub struct Target {
    pub width: usize,
    pub height: usize,
    /// Input units -> cd/m^2 on the display.
    pub scale: f64,
    /// The reference peak in input units.
    pub reference_peak: f64,
    /// `A*`, nepers, one per pixel.
    pub absorbance: Vec<f64>,
    pub clipped_low_fraction: f64,
    pub clipped_high_fraction: f64,
    /// The clipping error ([`clipping_error`], nepers^2 per pixel with
    /// `Y > 0`), whatever rule chose the scale.
    pub clipping_error: f64,
    /// Fraction of pixels with `Y = 0` (or negative or not finite): black
    /// at any scale, left out of the clipping error.
    pub zero_fraction: f64,
}

/// What an exposure rule makes of a luminance image, without the target
/// absorbance itself ([`build`] adds it).
#[derive(Debug, Clone, PartialEq)]
pub struct Exposure {
    /// Input units -> cd/m^2 on the display.
    pub scale: f64,
    /// The reference peak in input units.
    pub reference_peak: f64,
    pub clipped_low_fraction: f64,
    pub clipped_high_fraction: f64,
    /// [`clipping_error`] of the scale.
    pub clipping_error: f64,
    /// Fraction of samples with `Y = 0` (or negative, or not finite).
    pub zero_fraction: f64,
}

/// The exposure of luminance `y` (any sample type: a light field's `f32`
/// luminance over every view needs no `f64` copy) under `rule`.
pub fn exposure<T: Copy + Into<f64> + Send + Sync>(
    y: &[T],
    display: &Display,
    rule: PeakRule,
) -> Result<Exposure> {
    use rayon::prelude::*;
    rule.validate()?;
    let clean = |v: T| clean_sample(v.into());
    // Non-finite and negative samples count as 0 ([`clean_sample`], as in
    // absorbance_of); only the auto rule and the percentile need a copy.
    let reference_peak = match rule {
        PeakRule::Auto => {
            // Filled in order into a vector of the exact size: a parallel
            // collect of a filter would hold its pieces and the whole at
            // once (twice the light field's luminance, for a light field).
            let positive = y.par_iter().filter(|&&v| clean(v) > 0.0).count();
            let mut ln_y: Vec<f64> = Vec::with_capacity(positive);
            ln_y.extend(
                y.iter()
                    .map(|&v| clean(v))
                    .filter(|&v| v > 0.0)
                    .map(f64::ln),
            );
            let (lb, lp) = (display.black_cd_m2().ln(), display.peak_cd_m2().ln());
            match auto_log_scale(&mut ln_y, lb, lp) {
                // The input luminance that the scale maps to the peak.
                Some((s, _)) => (lp - s).exp(),
                None => {
                    return Err(Error::param(
                        "the input luminance is zero (or negative, or not finite) everywhere: no exposure can show it",
                    ))
                }
            }
        }
        PeakRule::Percentile { percentile: p } => {
            percentile_in_place(&mut y.par_iter().map(|&v| clean(v)).collect::<Vec<_>>(), p)
        }
        PeakRule::Max => y.par_iter().map(|&v| clean(v)).reduce(|| 0.0, f64::max),
        PeakRule::Nits { peak_cd_m2 } => peak_cd_m2,
    };
    if reference_peak.is_nan() || reference_peak <= 0.0 {
        return Err(Error::param(format!(
            "the reference peak of the input luminance is {reference_peak} (the image is black at that percentile); choose --peak-max or a higher --peak-percentile"
        )));
    }
    let scale = display.peak_cd_m2() / reference_peak;
    let (black, peak) = (display.black_cd_m2(), display.peak_cd_m2());
    let (lb, lp, ls) = (black.ln(), peak.ln(), scale.ln());
    // Per block: clipped counts, the clipping error's sum and the count
    // of positive samples; the blocks' sums added in order.
    let parts: Vec<(usize, usize, f64, usize)> = y
        .par_chunks(1 << 14)
        .map(|c| {
            let (mut lo, mut hi, mut e, mut pos) = (0, 0, 0.0, 0);
            for &v in c {
                let v = clean(v);
                let clip = clip_sign(scale * v, black, peak);
                lo += (clip < 0) as usize;
                hi += (clip > 0) as usize;
                if v > 0.0 {
                    e += clip_distance(v.ln() + ls, lb, lp).powi(2);
                    pos += 1;
                }
            }
            (lo, hi, e, pos)
        })
        .collect();
    let (mut lo, mut hi, mut e, mut pos) = (0, 0, 0.0, 0);
    for (a, b, c, d) in parts {
        lo += a;
        hi += b;
        e += c;
        pos += d;
    }
    let n = y.len().max(1) as f64;
    Ok(Exposure {
        scale,
        reference_peak,
        clipped_low_fraction: lo as f64 / n,
        clipped_high_fraction: hi as f64 / n,
        clipping_error: if pos > 0 { e / pos as f64 } else { 0.0 },
        zero_fraction: (y.len() - pos) as f64 / n,
    })
}

/// Scale factor, clipping range and fractions for a luminance image.
pub fn build(
    y: &[f64],
    width: usize,
    height: usize,
    display: &Display,
    rule: PeakRule,
) -> Result<Target> {
    assert_eq!(y.len(), width * height);
    let e = exposure(y, display, rule)?;
    let (absorbance, _, _) = absorbance_of(y, e.scale, display);
    Ok(Target {
        width,
        height,
        scale: e.scale,
        reference_peak: e.reference_peak,
        absorbance,
        clipped_low_fraction: e.clipped_low_fraction,
        clipped_high_fraction: e.clipped_high_fraction,
        clipping_error: e.clipping_error,
        zero_fraction: e.zero_fraction,
    })
}

/// Per channel of the interleaved RGB image `rgb`, the counts of samples
/// that `scale` puts strictly below the display's black and above its
/// peak ([`absorbance_of`] clips them), without the absorbances.
pub fn clipped_counts(rgb: &[f32], scale: f64, display: &Display) -> [(usize, usize); 3] {
    use rayon::prelude::*;
    let (black, peak) = (display.black_cd_m2(), display.peak_cd_m2());
    let add = |a: [(usize, usize); 3], b: [(usize, usize); 3]| {
        [0, 1, 2].map(|c| (a[c].0 + b[c].0, a[c].1 + b[c].1))
    };
    // Per block of pixels, all three channels in one pass; the counts are
    // integers, so the split does not matter.
    rgb.par_chunks(3 << 14)
        .map(|px| {
            let mut n = [(0, 0); 3];
            for p in px.chunks_exact(3) {
                for (c, &v) in p.iter().enumerate() {
                    let clip = clip_sign(scale * clean_sample(v as f64), black, peak);
                    n[c].0 += (clip < 0) as usize;
                    n[c].1 += (clip > 0) as usize;
                }
            }
            n
        })
        .reduce(|| [(0, 0); 3], add)
}

/// `A* = -ln(clip(scale * v) / B)` for any channel, with the counts of
/// samples clipped at black and at peak (strictly outside the range).
pub fn absorbance_of(values: &[f64], scale: f64, display: &Display) -> (Vec<f64>, usize, usize) {
    use rayon::prelude::*;
    // Per pixel, in parallel; the counts are integers, so their sum does
    // not depend on the split.
    // Written before it is read: a plain (untouched) allocation.
    let mut a = vec![0.0; values.len()];
    let (lo, hi) = a
        .par_chunks_mut(1 << 14)
        .zip(values.par_chunks(1 << 14))
        .map(|(out, vals)| {
            let (mut lo, mut hi) = (0, 0);
            for (o, &v) in out.iter_mut().zip(vals) {
                let (av, clip) = absorbance_of_sample(v, scale, display);
                lo += (clip < 0) as usize;
                hi += (clip > 0) as usize;
                *o = av;
            }
            (lo, hi)
        })
        .reduce(|| (0, 0), |x, y| (x.0 + y.0, x.1 + y.1));
    (a, lo, hi)
}

/// One sample's `A* = -ln(clip(scale * v) / B)` ([`absorbance_of`]), with
/// -1 when it clipped at black, +1 at peak, 0 otherwise.
#[inline]
pub fn absorbance_of_sample(v: f64, scale: f64, display: &Display) -> (f64, i8) {
    let (black, peak, b) = (
        display.black_cd_m2(),
        display.peak_cd_m2(),
        display.backlight_cd_m2,
    );
    let l = scale * clean_sample(v);
    (-(l.clamp(black, peak) / b).ln(), clip_sign(l, black, peak))
}

/// One sample's target transmittance `clip(scale * v) / B`, the `exp(-A*)`
/// of [`absorbance_of_sample`].
#[inline]
pub fn transmittance_of_sample(v: f64, scale: f64, display: &Display) -> f64 {
    let l = scale * clean_sample(v);
    l.clamp(display.black_cd_m2(), display.peak_cd_m2()) / display.backlight_cd_m2
}

/// A sample as the target counts it: non-finite and negative samples are 0.
#[inline]
fn clean_sample(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v
    } else {
        0.0
    }
}

/// A scaled sample within this relative distance of the range's ends
/// counts as inside: the scale that maps an image's maximum to the peak
/// reproduces the peak only to rounding, and the maximum (a saturated 8-bit
/// white, say) is not clipped.
const CLIP_EDGE: f64 = 1e-12;

/// -1 for luminance `l` below `black`, +1 above `peak` (each by more than
/// [`CLIP_EDGE`]), else 0: the clip of [`absorbance_of_sample`] and
/// [`clipped_counts`].
#[inline]
fn clip_sign(l: f64, black: f64, peak: f64) -> i8 {
    if l < black * (1.0 - CLIP_EDGE) {
        -1
    } else if l > peak * (1.0 + CLIP_EDGE) {
        1
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The maximum that a rule maps to the peak is not clipped, whatever
    /// the rounding of the scale.
    #[test]
    fn the_maximum_mapped_to_the_peak_is_not_clipped() {
        let d = crate::display::DisplayFile::preset("paper-lf-5")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        // Saturated whites among darker samples, at maxima whose scales
        // do not round-trip exactly.
        for max in [1.0, 0.7, 3.3, 1.0 / 3.0, 255.0] {
            let y: Vec<f64> = (0..400)
                .map(|i| {
                    if i % 7 == 0 {
                        max
                    } else {
                        max * (0.01 + (i % 13) as f64 / 20.0)
                    }
                })
                .collect();
            for rule in [PeakRule::Auto, PeakRule::Max] {
                let t = build(&y, 20, 20, &d, rule).unwrap();
                assert_eq!(
                    t.clipped_high_fraction, 0.0,
                    "{max} {rule:?} scale {}",
                    t.scale
                );
                assert_eq!(t.clipped_low_fraction, 0.0);
            }
        }
    }

    /// The exposure's one-pass clipping figures are the reference's
    /// ([`clipping_error`], [`absorbance_of`]), for every rule, on `f32`
    /// and `f64` samples alike.
    #[test]
    fn exposure_figures_match_their_references() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let y: Vec<f64> = (0..3000)
            .map(|i| match i % 17 {
                0 => 0.0,
                1 => -1.0,
                _ => (0.013 * i as f64).exp() * 1e-4,
            })
            .collect();
        let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
        let rules = [
            PeakRule::Auto,
            PeakRule::Max,
            PeakRule::Percentile { percentile: 90.0 },
            PeakRule::Nits { peak_cd_m2: 3.0 },
        ];
        for rule in rules {
            let e = exposure(&y, &d, rule).unwrap();
            let (err, positive) = clipping_error(&y, e.scale, &d);
            let (_, lo, hi) = absorbance_of(&y, e.scale, &d);
            let n = y.len() as f64;
            assert!(
                (e.clipping_error - err).abs() <= 1e-12 * err.max(1e-300),
                "{rule:?}"
            );
            assert_eq!(e.zero_fraction, (y.len() - positive) as f64 / n);
            assert_eq!(e.clipped_low_fraction, lo as f64 / n);
            assert_eq!(e.clipped_high_fraction, hi as f64 / n);
            let e32 = exposure(&y32, &d, rule).unwrap();
            assert!((e32.scale / e.scale - 1.0).abs() < 1e-6, "{rule:?}");
        }
    }

    #[test]
    fn percentile_interpolates_between_ranks() {
        let v = [4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 100.0), 5.0);
        assert_eq!(percentile(&v, 50.0), 3.0);
        // rank 0.999 * 4 = 3.996 -> 4 + 0.996 * (5 - 4)
        assert!((percentile(&v, 99.9) - 4.996).abs() < 1e-12);
    }

    /// The parallel per-pixel passes against plain loops over the samples,
    /// across several blocks and a partial one.
    #[test]
    fn absorbances_and_clip_counts_match_plain_loops() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let np = 2 * (1 << 14) + 123;
        let rgb: Vec<f32> = (0..3 * np)
            .map(|i| match i % 11 {
                0 => -1.0,
                1 => f32::NAN,
                _ => 1e-3 * ((i * 37) % 4001) as f32,
            })
            .collect();
        let scale = d.peak_cd_m2() / 2.0;
        let counts = clipped_counts(&rgb, scale, &d);
        for (c, &got) in counts.iter().enumerate() {
            let vals: Vec<f64> = rgb.iter().skip(c).step_by(3).map(|&v| v as f64).collect();
            let (a, lo, hi) = absorbance_of(&vals, scale, &d);
            let mut want = (0, 0);
            for (&v, &av) in vals.iter().zip(&a) {
                let (w, clip) = absorbance_of_sample(v, scale, &d);
                assert_eq!(av.to_bits(), w.to_bits());
                want.0 += (clip < 0) as usize;
                want.1 += (clip > 0) as usize;
            }
            assert_eq!((lo, hi), want, "channel {c}");
            assert_eq!(got, want, "channel {c}");
            assert!(want.0 > 0 && want.1 > 0, "both clips occur");
        }
    }

    /// `E(s)` summed directly, the definition the exact rule must minimise.
    fn clip_error_sum(l: &[f64], s: f64, lb: f64, lp: f64) -> f64 {
        l.iter()
            .map(|&v| clip_distance(v + s, lb, lp).powi(2))
            .sum()
    }

    /// The exact rule against a dense scan of `E(s)` refined by golden
    /// section: the same minimum, on wide and narrow images, with heavy
    /// tails at either end.
    #[test]
    fn auto_exposure_minimises_the_clipping_error() {
        let (lb, lp) = ((0.5f64).ln(), (500.0f64).ln());
        let mut state = 0x2545F4914F6CDD1Du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for (n, spread, tail) in [
            (1, 1.0, 0.0),
            (7, 30.0, 0.0),
            (500, 12.0, 0.2),
            (4001, 4.0, 0.05),
        ] {
            let l: Vec<f64> = (0..n)
                .map(|_| {
                    let base = spread * (uniform() - 0.5);
                    if uniform() < tail {
                        base + 15.0 * uniform()
                    } else {
                        base
                    }
                })
                .collect();
            let (s, err) = auto_log_scale(&mut l.clone(), lb, lp).unwrap();
            let e = |s: f64| clip_error_sum(&l, s, lb, lp);
            assert!((err - e(s) / n as f64).abs() <= 1e-12 * (1.0 + err));
            // Dense scan, then golden section around the best sample.
            let (a0, b0) = (lb - 40.0, lp + 40.0);
            let steps = 20000;
            let best = (0..=steps)
                .map(|i| a0 + (b0 - a0) * i as f64 / steps as f64)
                .min_by(|x, y| e(*x).total_cmp(&e(*y)))
                .unwrap();
            let h = (b0 - a0) / steps as f64;
            let (mut a, mut b) = (best - h, best + h);
            let g = (5f64.sqrt() - 1.0) / 2.0;
            for _ in 0..200 {
                let (c, d) = (b - g * (b - a), a + g * (b - a));
                if e(c) < e(d) {
                    b = d;
                } else {
                    a = c;
                }
            }
            let reference = e(0.5 * (a + b));
            assert!(
                e(s) <= reference * (1.0 + 1e-9) + 1e-12,
                "n {n}: exact {} vs scanned {reference}",
                e(s)
            );
            if reference > 0.0 {
                assert!(
                    e(s - 1e-3) > e(s) && e(s + 1e-3) > e(s),
                    "n {n}: a strict minimum"
                );
            }
        }
    }

    /// An image whose log range fits the display's clips nothing, and the
    /// rule maps its maximum to the peak.
    #[test]
    fn auto_exposure_of_a_narrow_image_maps_the_maximum_to_the_peak() {
        let (lb, lp) = (0.0, 5.0);
        let mut l = vec![-3.0, -1.0, -2.5, 0.5];
        let (s, err) = auto_log_scale(&mut l, lb, lp).unwrap();
        assert_eq!(err, 0.0);
        assert!((s - (lp - 0.5)).abs() < 1e-12);
        assert!(auto_log_scale(&mut [], lb, lp).is_none());
    }

    /// Whatever the values and the range, a plateau's search ends at its
    /// upper edge: the image's maximum maps to the peak exactly, not its
    /// minimum to black (which floating-point rounding of the bisection's
    /// last midpoint would otherwise decide).
    #[test]
    fn auto_exposure_of_any_narrow_image_maps_the_maximum_to_the_peak() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(34);
        for case in 0..400 {
            // A display range of 3-12 nepers at an arbitrary offset, and
            // an image range of 5-95 % of it.
            let lb = rng.gen_range(-8.0..2.0);
            let lp = lb + rng.gen_range(3.0..12.0);
            let width = (lp - lb) * rng.gen_range(0.05..0.95);
            let offset = rng.gen_range(-20.0..20.0);
            let n = rng.gen_range(2..300);
            let mut l: Vec<f64> = (0..n).map(|_| offset + width * rng.gen::<f64>()).collect();
            let max = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let (s, err) = auto_log_scale(&mut l, lb, lp).unwrap();
            // Nothing clips but by the rounding of `max + s` (an ulp).
            assert!(err <= 1e-24, "case {case}: clipping error {err}");
            assert!(
                (s - (lp - max)).abs() <= 1e-12 * (1.0 + lp.abs() + max.abs()),
                "case {case}: scale {s}, want {} (the plateau is [{}, {}])",
                lp - max,
                lb - l[0],
                lp - max
            );
        }
    }

    /// On an image of dim content with a few bright sources (a captured
    /// environment map), the default rule clips far less than the 99.9th
    /// percentile rule, which puts most of the image below black. (The
    /// least clipping error still gives up the darkest tenth or so, zero
    /// pixels included, to pull the sources, 11 nepers above the dim
    /// content on a 3.6-neper display, down towards the peak.)
    #[test]
    fn auto_exposure_keeps_dim_content_above_black() {
        let d = crate::display::DisplayFile::preset("paper-hdr-3")
            .unwrap()
            .resolve(&Default::default())
            .unwrap();
        let (w, h) = (100, 50);
        let y: Vec<f64> = (0..w * h)
            .map(|p| {
                if p % 500 == 0 {
                    3e4
                } else if p % 37 == 0 {
                    0.0
                } else {
                    0.1 + 0.4 * ((p as f64) * 0.13).sin().abs()
                }
            })
            .collect();
        let auto = build(&y, w, h, &d, PeakRule::Auto).unwrap();
        let pct = build(&y, w, h, &d, PeakRule::Percentile { percentile: 99.9 }).unwrap();
        assert!(
            pct.clipped_low_fraction > 0.9,
            "{}",
            pct.clipped_low_fraction
        );
        assert!(
            auto.clipped_low_fraction < 0.2,
            "{}",
            auto.clipped_low_fraction
        );
        assert!(auto.clipping_error < pct.clipping_error);
        let zeros = (0..w * h).filter(|p| p % 37 == 0 && p % 500 != 0).count();
        assert!((auto.zero_fraction - zeros as f64 / (w * h) as f64).abs() < 1e-12);
        // The reported error is the definition's, at the chosen scale.
        let (lb, lp) = (d.black_cd_m2().ln(), d.peak_cd_m2().ln());
        let l: Vec<f64> = y.iter().filter(|&&v| v > 0.0).map(|v| v.ln()).collect();
        let want = clip_error_sum(&l, auto.scale.ln(), lb, lp) / l.len() as f64;
        assert!((auto.clipping_error - want).abs() <= 1e-9 * want);
        assert!(build(&[0.0; 6], 3, 2, &d, PeakRule::Auto).is_err());
    }

    #[test]
    fn bad_peak_rules_are_rejected() {
        assert!(PeakRule::Percentile { percentile: 0.0 }.validate().is_err());
        assert!(PeakRule::Percentile { percentile: 101.0 }
            .validate()
            .is_err());
        assert!(PeakRule::Nits { peak_cd_m2: -1.0 }.validate().is_err());
        assert!(PeakRule::default().validate().is_ok());
    }
}
