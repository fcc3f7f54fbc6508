//! Box-mean downsampling, shared by the input's `--downsample` and the
//! solver's coarse start.

/// The mean of `src` (`w x h` pixels of `channels` interleaved values)
/// over blocks of `factor x factor` pixels: a `w.div_ceil(factor) x
/// h.div_ceil(factor)` image in `f64`. The last partial block of a row or
/// column is the mean of what it holds. Each mean adds its block's
/// values row by row, left to right, and divides by their count.
pub fn box_mean<T: Copy + Into<f64>>(
    src: &[T],
    w: usize,
    h: usize,
    channels: usize,
    factor: usize,
) -> Vec<f64> {
    assert!(factor >= 1 && src.len() == w * h * channels);
    let (wc, hc) = (w.div_ceil(factor), h.div_ceil(factor));
    let mut out = vec![0.0; wc * hc * channels];
    let mut acc = vec![0.0f64; channels];
    for y in 0..hc {
        for x in 0..wc {
            acc.iter_mut().for_each(|a| *a = 0.0);
            let mut n = 0usize;
            for sy in y * factor..((y + 1) * factor).min(h) {
                for sx in x * factor..((x + 1) * factor).min(w) {
                    let o = channels * (sy * w + sx);
                    for (a, &v) in acc.iter_mut().zip(&src[o..o + channels]) {
                        *a += v.into();
                    }
                    n += 1;
                }
            }
            for (dst, a) in out[channels * (y * wc + x)..][..channels]
                .iter_mut()
                .zip(&acc)
            {
                *dst = a / n as f64;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whole and partial blocks against their means written out, for one
    /// and three channels.
    #[test]
    fn box_mean_averages_whole_and_partial_blocks() {
        // 5x3, factor 2: blocks of 4, 4 and 2 values, then 2, 2 and 1.
        let img: Vec<f64> = (0..15).map(|v| v as f64).collect();
        let want = [
            (0.0 + 1.0 + 5.0 + 6.0) / 4.0,
            (2.0 + 3.0 + 7.0 + 8.0) / 4.0,
            (4.0 + 9.0) / 2.0,
            (10.0 + 11.0) / 2.0,
            (12.0 + 13.0) / 2.0,
            14.0,
        ];
        assert_eq!(box_mean(&img, 5, 3, 1, 2), want);
        let rgb: Vec<f32> = img
            .iter()
            .flat_map(|&v| [v as f32, -v as f32, 2.0 * v as f32])
            .collect();
        let got = box_mean(&rgb, 5, 3, 3, 2);
        for (i, w) in want.iter().enumerate() {
            assert_eq!(got[3 * i..3 * i + 3], [*w, -*w, 2.0 * *w]);
        }
        assert_eq!(box_mean(&img, 5, 3, 1, 1), img);
        assert_eq!(box_mean(&img, 5, 3, 1, 7), [7.0]);
    }
}
