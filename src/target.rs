//! The target (MODEL.md, "Target"): the input luminance scaled so that its
//! reference peak maps to the display peak, clipped to the display range,
//! and turned into absorbance `A* = -ln(L*/B)`.

use crate::display::Display;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// How the reference peak of the input is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "lowercase")]
pub enum PeakRule {
    /// The given percentile of `Y` over all pixels (default 99.9),
    /// linearly interpolated between ranks.
    Percentile { percentile: f64 },
    /// The maximum of `Y`.
    Max,
    /// The input is in absolute cd/m^2 and this luminance maps to the
    /// display peak.
    Nits { peak_cd_m2: f64 },
}

impl Default for PeakRule {
    fn default() -> Self {
        PeakRule::Percentile { percentile: 99.9 }
    }
}

impl PeakRule {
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
}

/// Scale factor, clipping range and fractions for a luminance image.
pub fn build(
    y: &[f64],
    width: usize,
    height: usize,
    display: &Display,
    rule: PeakRule,
) -> Result<Target> {
    rule.validate()?;
    assert_eq!(y.len(), width * height);
    // Non-finite and negative samples count as 0 ([`clean_sample`], as in
    // absorbance_of); only the percentile needs a copy (it reorders).
    let reference_peak = match rule {
        PeakRule::Percentile { percentile: p } => percentile_in_place(
            &mut y.iter().map(|&v| clean_sample(v)).collect::<Vec<_>>(),
            p,
        ),
        PeakRule::Max => y.iter().map(|&v| clean_sample(v)).fold(0.0, f64::max),
        PeakRule::Nits { peak_cd_m2 } => peak_cd_m2,
    };
    if reference_peak.is_nan() || reference_peak <= 0.0 {
        return Err(Error::param(format!(
            "the reference peak of the input luminance is {reference_peak} (the image is black at that percentile); choose --peak-max or a higher --peak-percentile"
        )));
    }
    let scale = display.peak_cd_m2() / reference_peak;
    let (absorbance, lo, hi) = absorbance_of(y, scale, display);
    let n = y.len() as f64;
    Ok(Target {
        width,
        height,
        scale,
        reference_peak,
        absorbance,
        clipped_low_fraction: lo as f64 / n,
        clipped_high_fraction: hi as f64 / n,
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
    let (l, clip) = match clip_sign(l, black, peak) {
        -1 => (black, -1),
        1 => (peak, 1),
        _ => (l, 0),
    };
    (-(l / b).ln(), clip)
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

/// -1 for luminance `l` strictly below `black`, +1 strictly above `peak`,
/// else 0: the clip of [`absorbance_of_sample`] and [`clipped_counts`].
#[inline]
fn clip_sign(l: f64, black: f64, peak: f64) -> i8 {
    if l < black {
        -1
    } else if l > peak {
        1
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
