//! Banded 1-D operators and their separable 2-D products.
//!
//! Every linear map the solver applies (the per-view sums `F_k = sum_v S_kv`
//! and the normal-operator blocks `H_kl = sum_v S_kv^T S_lv`) is a
//! Kronecker product `Mx ⊗ My` of two banded matrices (see `model`), so
//! one type serves them all. Weights are stored diagonal by diagonal, so
//! that applying one is a handful of vectorisable `axpy`s per row.

use rayon::prelude::*;

/// An `n x n` banded matrix with half-bandwidth `half`.
#[derive(Debug, Clone, PartialEq)]
pub struct Banded {
    n: usize,
    half: usize,
    /// `diag[(d + half) * n + p] = M[p][p + d]` for `d in -half..=half`.
    diag: Vec<f64>,
}

impl Banded {
    /// Build from `(row, column, value)` triplets (duplicates add up).
    pub fn from_triplets(n: usize, triplets: &[(usize, usize, f64)]) -> Self {
        let half = triplets
            .iter()
            .map(|&(p, q, _)| p.abs_diff(q))
            .max()
            .unwrap_or(0);
        let mut m = Self {
            n,
            half,
            diag: vec![0.0; (2 * half + 1) * n],
        };
        for &(p, q, v) in triplets {
            let d = q as isize - p as isize + half as isize;
            m.diag[d as usize * n + p] += v;
        }
        m
    }

    /// Size of the matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub fn half(&self) -> usize {
        self.half
    }

    /// Entry `M[p][q]` (zero outside the band).
    pub fn get(&self, p: usize, q: usize) -> f64 {
        let d = q as isize - p as isize;
        if d.unsigned_abs() > self.half {
            0.0
        } else {
            self.diag[(d + self.half as isize) as usize * self.n + p]
        }
    }

    /// The transpose.
    pub fn transpose(&self) -> Self {
        let h = self.half as isize;
        let mut t = Self {
            n: self.n,
            half: self.half,
            diag: vec![0.0; self.diag.len()],
        };
        for d in -h..=h {
            for p in 0..self.n {
                let q = p as isize + d;
                if q >= 0 && (q as usize) < self.n {
                    // T[q][p] = M[p][q]; in T, row q, offset -d.
                    t.diag[(-d + h) as usize * self.n + q as usize] =
                        self.diag[(d + h) as usize * self.n + p];
                }
            }
        }
        t
    }

    /// Valid range of rows `p` for diagonal `d`: `0 <= p + d < n`.
    fn rows_for(&self, d: isize) -> std::ops::Range<usize> {
        let n = self.n as isize;
        let lo = (-d).max(0).min(n) as usize;
        let hi = (n - d).clamp(0, n) as usize;
        lo..hi.max(lo)
    }

    /// `dst += M v` for one vector.
    pub fn mul_add_vec(&self, v: &[f64], dst: &mut [f64]) {
        let h = self.half as isize;
        for d in -h..=h {
            let w = &self.diag[(d + h) as usize * self.n..][..self.n];
            let r = self.rows_for(d);
            let (lo, hi) = (r.start, r.end);
            let src = &v[(lo as isize + d) as usize..(hi as isize + d) as usize];
            for ((o, &wi), &s) in dst[lo..hi].iter_mut().zip(&w[lo..hi]).zip(src) {
                *o += wi * s;
            }
        }
    }

    /// Largest eigenvalue of a symmetric positive semi-definite banded
    /// matrix, by power iteration to a relative change below 1e-10.
    pub fn lambda_max_psd(&self) -> f64 {
        let n = self.n;
        if n == 0 {
            return 0.0;
        }
        // A deterministic, non-symmetric start so no eigenvector is missed.
        let mut v: Vec<f64> = (0..n)
            .map(|i| 1.0 + 0.37 * ((i * 7919) % 13) as f64)
            .collect();
        let mut lambda = 0.0;
        for _ in 0..5000 {
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm == 0.0 {
                return 0.0;
            }
            v.iter_mut().for_each(|x| *x /= norm);
            let mut w = vec![0.0; n];
            self.mul_add_vec(&v, &mut w);
            let new = v.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>();
            v = w;
            if (new - lambda).abs() <= 1e-10 * new.abs() {
                return new;
            }
            lambda = new;
        }
        lambda
    }
}

/// A separable 2-D operator `Mx ⊗ My` on row-major `width x height` images:
/// `Mx` acts along each row (over columns `i`), `My` along each column.
#[derive(Debug, Clone, PartialEq)]
pub struct Separable {
    pub x: Banded,
    pub y: Banded,
}

impl Separable {
    /// `dst += (Mx ⊗ My) src`. Parallel over rows; every output value is
    /// computed by the same sequence of operations whatever the thread
    /// count.
    pub fn mul_add(&self, src: &[f64], dst: &mut [f64]) {
        let w = self.x.n;
        let h = self.y.n;
        debug_assert_eq!(src.len(), w * h);
        // Row by row, fused: the y combination of the source rows into a
        // row buffer, then the x band of that row into the output row (no
        // intermediate image goes through memory).
        let my = &self.y;
        let mx = &self.x;
        let hy = my.half as isize;
        dst.par_chunks_mut(w).enumerate().for_each_init(
            || vec![0.0; w],
            |tmp, (p, out)| {
                tmp.iter_mut().for_each(|o| *o = 0.0);
                for d in -hy..=hy {
                    let q = p as isize + d;
                    if q < 0 || q >= h as isize {
                        continue;
                    }
                    let wgt = my.diag[(d + hy) as usize * h + p];
                    if wgt == 0.0 {
                        continue;
                    }
                    let row = &src[q as usize * w..][..w];
                    for (o, &s) in tmp.iter_mut().zip(row) {
                        *o += wgt * s;
                    }
                }
                mx.mul_add_vec(tmp, out);
            },
        );
    }

    /// `(Mx ⊗ My) src` into a new image.
    pub fn apply(&self, src: &[f64]) -> Vec<f64> {
        let mut dst = vec![0.0; src.len()];
        self.mul_add(src, &mut dst);
        dst
    }

    /// The transpose `Mx^T ⊗ My^T`.
    pub fn transpose(&self) -> Self {
        Self {
            x: self.x.transpose(),
            y: self.y.transpose(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(m: &Banded) -> Vec<Vec<f64>> {
        (0..m.n())
            .map(|p| (0..m.n()).map(|q| m.get(p, q)).collect())
            .collect()
    }

    #[test]
    fn banded_matches_dense() {
        let trip = vec![
            (0, 0, 1.0),
            (0, 2, 2.0),
            (3, 1, -1.5),
            (4, 4, 3.0),
            (2, 2, 0.5),
            (2, 2, 0.5),
        ];
        let m = Banded::from_triplets(5, &trip);
        assert_eq!(m.half(), 2);
        let d = dense(&m);
        assert_eq!(d[2][2], 1.0);
        let v = [1.0, -2.0, 0.5, 4.0, 3.0];
        let mut out = vec![0.0; 5];
        m.mul_add_vec(&v, &mut out);
        for p in 0..5 {
            let want: f64 = (0..5).map(|q| d[p][q] * v[q]).sum();
            assert!((out[p] - want).abs() < 1e-12);
        }
        let t = dense(&m.transpose());
        for p in 0..5 {
            for q in 0..5 {
                assert_eq!(t[p][q], d[q][p]);
            }
        }
    }

    #[test]
    fn separable_is_the_kronecker_product() {
        let mx = Banded::from_triplets(3, &[(0, 1, 2.0), (1, 1, 1.0), (2, 0, 0.5)]);
        let my = Banded::from_triplets(2, &[(0, 0, 1.0), (1, 0, 3.0), (1, 1, -1.0)]);
        let s = Separable {
            x: mx.clone(),
            y: my.clone(),
        };
        let src: Vec<f64> = (0..6).map(|i| i as f64 + 1.0).collect();
        let out = s.apply(&src);
        for j in 0..2 {
            for i in 0..3 {
                let mut want = 0.0;
                for jj in 0..2 {
                    for ii in 0..3 {
                        want += my.get(j, jj) * mx.get(i, ii) * src[jj * 3 + ii];
                    }
                }
                assert!((out[j * 3 + i] - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn power_iteration_finds_the_top_eigenvalue() {
        // Tridiagonal [2 -1; -1 2 -1; ...] of size n: lambda_max = 2 + 2 cos(pi/(n+1)).
        let n = 20;
        let mut t = vec![];
        for p in 0..n {
            t.push((p, p, 2.0));
            if p + 1 < n {
                t.push((p, p + 1, -1.0));
                t.push((p + 1, p, -1.0));
            }
        }
        let m = Banded::from_triplets(n, &t);
        let want = 2.0 + 2.0 * (std::f64::consts::PI / (n as f64 + 1.0)).cos();
        assert!((m.lambda_max_psd() - want).abs() < 1e-6);
    }
}
