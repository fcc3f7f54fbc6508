//! Banded 1-D operators and their separable 2-D products.
//!
//! Every linear map the solver applies (the per-view sums `F_k = sum_v S_kv`
//! and the normal-operator blocks `H_kl = sum_v S_kv^T S_lv`) is a
//! Kronecker product `Mx ⊗ My` of two banded matrices (see `model`), so
//! one type serves them all. Weights are stored diagonal by diagonal, so
//! that applying one is a handful of vectorisable `axpy`s per row.

use rayon::prelude::*;

/// An image of `n` zeros whose pages are first touched by writes, in
/// parallel: what every buffer that is then accumulated into (`+=`) should
/// start from. `vec![0.0; n]` maps an untouched zero allocation; a first
/// read maps the shared zero page and the following write then takes a
/// copy-on-write fault that flushes the other threads' TLBs (an IPI per
/// page): on a 4K frame that was a sixth of a run's CPU time.
pub fn zeroed(n: usize) -> Vec<f64> {
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(0.0, n));
    v
}

/// The arithmetic type of the row kernels: `f64`, and `f32` for the
/// solver's single-precision sweeps (twice the lanes per vector register).
/// Weights are stored in `f64` and rounded to `Self` as they are read;
/// with `f64` the kernels compute exactly what they would without the
/// parameter.
pub trait Real:
    Copy
    + Default
    + PartialEq
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + 'static
{
    /// Zero.
    const ZERO: Self;
    /// Whether this is `f64` (a value of it is the `f64` itself).
    const IS_F64: bool;
    /// `v` rounded to this type.
    fn of(v: f64) -> Self;
    /// The value as an `f64` (exact).
    fn f64(self) -> f64;
    /// `s + a * b`, one fused multiply-add where the target has FMA
    /// ([`madd`]).
    fn madd(a: Self, b: Self, s: Self) -> Self;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const IS_F64: bool = true;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn madd(a: Self, b: Self, s: Self) -> Self {
        madd(a, b, s)
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const IS_F64: bool = false;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn madd(a: Self, b: Self, s: Self) -> Self {
        #[cfg(target_feature = "fma")]
        {
            a.mul_add(b, s)
        }
        #[cfg(not(target_feature = "fma"))]
        {
            s + a * b
        }
    }
}

/// An `n x n` banded matrix with half-bandwidth `half`.
#[derive(Debug, Clone, PartialEq)]
pub struct Banded {
    n: usize,
    half: usize,
    /// `diag[(d + half) * n + p] = M[p][p + d]` for `d in -half..=half`.
    diag: Vec<f64>,
    /// Rows `interior.0..interior.1` have every diagonal inside the matrix
    /// and the same weights, `interior_weights[d + half]`: there the
    /// product is a constant stencil (shift invariance away from the
    /// borders), applied without reading per-row weights.
    interior: (usize, usize),
    interior_weights: Vec<f64>,
}

impl Banded {
    /// Build from `(row, column, value)` triplets (duplicates add up).
    pub fn from_triplets(n: usize, triplets: &[(usize, usize, f64)]) -> Self {
        let half = triplets
            .iter()
            .map(|&(p, q, _)| p.abs_diff(q))
            .max()
            .unwrap_or(0);
        let mut diag = vec![0.0; (2 * half + 1) * n];
        for &(p, q, v) in triplets {
            let d = q as isize - p as isize + half as isize;
            diag[d as usize * n + p] += v;
        }
        Self::from_diagonals(n, half, diag)
    }

    fn from_diagonals(n: usize, half: usize, diag: Vec<f64>) -> Self {
        let mut m = Self {
            n,
            half,
            diag,
            interior: (0, 0),
            interior_weights: vec![0.0; 2 * half + 1],
        };
        if n > 2 * half {
            // The rows whose band lies inside the matrix, grown from the
            // middle while the weights stay exactly the middle row's.
            let mid = n / 2;
            let row =
                |p: usize| -> Vec<f64> { (0..=2 * half).map(|d| m.diag[d * n + p]).collect() };
            let w = row(mid);
            let (mut lo, mut hi) = (mid, mid + 1);
            while lo > half && row(lo - 1) == w {
                lo -= 1;
            }
            while hi < n - half && row(hi) == w {
                hi += 1;
            }
            m.interior = (lo, hi);
            m.interior_weights = w;
        }
        m
    }

    /// The constant-stencil rows (diagnostics and tests).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn interior(&self) -> (usize, usize) {
        self.interior
    }

    /// Size of the matrix.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub fn half(&self) -> usize {
        self.half
    }

    /// Entry `M[p][q]` (zero outside the band).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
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
        let mut diag = vec![0.0; self.diag.len()];
        for d in -h..=h {
            for p in 0..self.n {
                let q = p as isize + d;
                if q >= 0 && (q as usize) < self.n {
                    // T[q][p] = M[p][q]; in T, row q, offset -d.
                    diag[(-d + h) as usize * self.n + q as usize] =
                        self.diag[(d + h) as usize * self.n + p];
                }
            }
        }
        Self::from_diagonals(self.n, self.half, diag)
    }

    /// Valid range of rows `p` for diagonal `d`: `0 <= p + d < n`.
    fn rows_for(&self, d: isize) -> std::ops::Range<usize> {
        let n = self.n as isize;
        let lo = (-d).max(0).min(n) as usize;
        let hi = (n - d).clamp(0, n) as usize;
        lo..hi.max(lo)
    }

    /// The sum of each row, `M 1`, its diagonals added in order.
    pub fn row_sums(&self) -> Vec<f64> {
        let h = self.half as isize;
        (0..self.n)
            .map(|p| {
                (-h..=h)
                    .filter(|&d| self.rows_for(d).contains(&p))
                    .map(|d| self.diag[(d + h) as usize * self.n + p])
                    .sum()
            })
            .collect()
    }

    /// `dst += M v` for one vector. Each output is its value plus the
    /// band's terms in diagonal order (border rows: the diagonals inside
    /// the matrix); the interior uses the constant stencil, which holds the
    /// same weights, so every row gets the same bits as
    /// [`Self::mul_add_vec_reference`].
    pub fn mul_add_vec<T: Real>(&self, v: &[T], dst: &mut [T]) {
        self.apply_vec::<T, true>(v, dst);
    }

    /// `dst = M v`, each output `0` plus the terms of [`Self::mul_add_vec`]
    /// in the same order (the same bits as zeroing `dst` and adding),
    /// without reading `dst` (tests; the solver writes whole rows with
    /// [`Separable::mul_row`]).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn mul_vec<T: Real>(&self, v: &[T], dst: &mut [T]) {
        self.apply_vec::<T, false>(v, dst);
    }

    /// [`Self::mul_add_vec`] (`ADD`) or [`Self::mul_vec`].
    #[inline(always)]
    fn apply_vec<T: Real, const ADD: bool>(&self, v: &[T], dst: &mut [T]) {
        let (lo, hi) = self.interior;
        let border = |p: usize, o: &mut T| {
            let mut s = if ADD { *o } else { T::ZERO };
            for d in -(self.half as isize)..=self.half as isize {
                let q = p as isize + d;
                if q >= 0 && q < self.n as isize {
                    let wgt = T::of(self.diag[(d + self.half as isize) as usize * self.n + p]);
                    s = T::madd(wgt, v[q as usize], s);
                }
            }
            *o = s;
        };
        if lo >= hi {
            for (p, o) in dst.iter_mut().enumerate() {
                border(p, o);
            }
            return;
        }
        for (p, o) in dst[..lo].iter_mut().enumerate() {
            border(p, o);
        }
        stencil_add::<T, ADD>(
            &self.interior_weights,
            &v[lo - self.half..hi + self.half],
            &mut dst[lo..hi],
        );
        for (p, o) in dst.iter_mut().enumerate().skip(hi) {
            border(p, o);
        }
    }

    /// `dst += M v` by diagonals, the plain definition (tests).
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn mul_add_vec_reference(&self, v: &[f64], dst: &mut [f64]) {
        let h = self.half as isize;
        for d in -h..=h {
            let w = &self.diag[(d + h) as usize * self.n..][..self.n];
            let r = self.rows_for(d);
            let (lo, hi) = (r.start, r.end);
            let src = &v[(lo as isize + d) as usize..(hi as isize + d) as usize];
            for ((o, &wi), &s) in dst[lo..hi].iter_mut().zip(&w[lo..hi]).zip(src) {
                *o = madd(wi, s, *o);
            }
        }
    }

    /// Largest eigenvalue of a symmetric positive semi-definite banded
    /// matrix, by power iteration to a relative change below 1e-10.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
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

/// `s + a * b`: one fused multiply-add where the target has FMA
/// (x86-64-v3, aarch64), which rounds once; else a product and a sum. Every
/// row kernel and its plain reference adds through this, so within one
/// build they agree bit for bit, whatever the thread count.
#[inline(always)]
pub(crate) fn madd(a: f64, b: f64, s: f64) -> f64 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, s)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        s + a * b
    }
}

/// Outputs per step of the row kernels (registers of partial sums). Each
/// output's terms are a chain of dependent additions, so the lanes are what
/// keeps the adders busy: 32 lanes are eight four-wide chains, enough to
/// cover the addition's latency on both ports; 8 lanes leave the kernels
/// latency bound (an iteration takes 1.15-1.4x as long,
/// `research/notes.md`, "One solver iteration"). The lane count does not change any output's
/// bits: each is summed in the same order whatever it is.
const LANES: usize = 32;

/// [`LANES`] for `f32`: the same eight registers of partial sums hold
/// twice the outputs, and the per-group work of walking the rows and
/// taps is spread over twice as many of them.
const LANES_F32: usize = 64;

/// `dst[i] += sum_d c[d] src[i + d]` (`src.len() = dst.len() + c.len() - 1`),
/// the terms added in `d` order (`ADD`; else `dst[i] = 0 + ...`, the same
/// bits as adding onto zeros, without reading `dst`). Eight outputs at a
/// time are summed in registers; fixed stencil sizes are unrolled.
fn stencil_add<T: Real, const ADD: bool>(c: &[f64], src: &[T], dst: &mut [T]) {
    #[inline(always)]
    fn fixed<T: Real, const N: usize, const ADD: bool>(c: &[f64], src: &[T], dst: &mut [T]) {
        if T::IS_F64 {
            lanes::<T, N, ADD, LANES>(c, src, dst)
        } else {
            lanes::<T, N, ADD, LANES_F32>(c, src, dst)
        }
    }
    #[inline(always)]
    fn lanes<T: Real, const N: usize, const ADD: bool, const L: usize>(
        c: &[f64],
        src: &[T],
        dst: &mut [T],
    ) {
        let c: [f64; N] = c.try_into().expect("stencil size");
        let c: [T; N] = c.map(T::of);
        let len = dst.len();
        let full = len / L * L;
        for i in (0..full).step_by(L) {
            let o: &mut [T; L] = (&mut dst[i..i + L]).try_into().unwrap();
            let mut s = if ADD { *o } else { [T::ZERO; L] };
            for (d, &cd) in c.iter().enumerate() {
                let v: &[T; L] = src[i + d..i + d + L].try_into().unwrap();
                for j in 0..L {
                    s[j] = T::madd(cd, v[j], s[j]);
                }
            }
            *o = s;
        }
        for i in full..len {
            let mut s = if ADD { dst[i] } else { T::ZERO };
            for (d, &cd) in c.iter().enumerate() {
                s = T::madd(cd, src[i + d], s);
            }
            dst[i] = s;
        }
    }
    debug_assert_eq!(src.len(), dst.len() + c.len() - 1);
    match c.len() {
        1 => fixed::<T, 1, ADD>(c, src, dst),
        3 => fixed::<T, 3, ADD>(c, src, dst),
        5 => fixed::<T, 5, ADD>(c, src, dst),
        7 => fixed::<T, 7, ADD>(c, src, dst),
        9 => fixed::<T, 9, ADD>(c, src, dst),
        11 => fixed::<T, 11, ADD>(c, src, dst),
        13 => fixed::<T, 13, ADD>(c, src, dst),
        15 => fixed::<T, 15, ADD>(c, src, dst),
        17 => fixed::<T, 17, ADD>(c, src, dst),
        _ => {
            for (i, o) in dst.iter_mut().enumerate() {
                let mut s = if ADD { *o } else { T::ZERO };
                for (d, &cd) in c.iter().enumerate() {
                    s = T::madd(T::of(cd), src[i + d], s);
                }
                *o = s;
            }
        }
    }
}

/// `dst[i] = 0 + sum_r w[r] rows[r][i]`, the rows added in order, eight
/// outputs at a time in registers.
fn combine_rows<T: Real>(w: &[f64], rows: &[&[T]], dst: &mut [T]) {
    if T::IS_F64 {
        combine_lanes::<T, LANES>(w, rows, dst)
    } else {
        combine_lanes::<T, LANES_F32>(w, rows, dst)
    }
}

#[inline(always)]
fn combine_lanes<T: Real, const L: usize>(w: &[f64], rows: &[&[T]], dst: &mut [T]) {
    let len = dst.len();
    let full = len / L * L;
    let mut wt = [T::ZERO; MAX_ROWS];
    for (o, &v) in wt.iter_mut().zip(w) {
        *o = T::of(v);
    }
    let wt = &wt[..w.len()];
    for i in (0..full).step_by(L) {
        let mut s = [T::ZERO; L];
        for (&wr, row) in wt.iter().zip(rows) {
            let v: &[T; L] = row[i..i + L].try_into().unwrap();
            for j in 0..L {
                s[j] = T::madd(wr, v[j], s[j]);
            }
        }
        dst[i..i + L].copy_from_slice(&s);
    }
    for i in full..len {
        let mut s = T::ZERO;
        for (&wr, row) in wt.iter().zip(rows) {
            s = T::madd(wr, row[i], s);
        }
        dst[i] = s;
    }
}

/// Gather `rows` into `tmp` (`started`: add them to what `tmp` holds, in
/// order, as the plain sum would).
fn flush<T: Real>(w: &[f64], rows: &[&[T]], tmp: &mut [T], started: bool) {
    if started {
        for (&wr, row) in w.iter().zip(rows) {
            let wr = T::of(wr);
            for (o, &v) in tmp.iter_mut().zip(row.iter()) {
                *o = T::madd(wr, v, *o);
            }
        }
    } else {
        combine_rows(w, rows, tmp);
    }
}

/// Most source rows one output row of a [`Separable`] gathers in one
/// register pass; wider bands add the rest in further passes.
const MAX_ROWS: usize = 16;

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
        debug_assert_eq!(src.len(), w * self.y.n);
        // Row by row, fused: the y combination of the source rows into a
        // row buffer, then the x band of that row into the output row (no
        // intermediate image goes through memory).
        dst.par_chunks_mut(w).enumerate().for_each_init(
            || vec![0.0; w],
            |tmp, (p, out)| self.mul_add_row(p, |q| &src[q * w..][..w], tmp, out),
        );
    }

    /// Row `p` of `(Mx ⊗ My) src` added to `out`, with `row(q)` giving
    /// source row `q` and `tmp` one row of scratch: the y combination of
    /// the source rows, then the x band. [`Self::mul_add`] is this for
    /// every row, so fused kernels that call it get the same bits.
    #[inline]
    pub fn mul_add_row<'s, T: Real>(
        &self,
        p: usize,
        row: impl Fn(usize) -> &'s [T],
        tmp: &mut [T],
        out: &mut [T],
    ) {
        self.apply_row::<T, true>(p, row, tmp, out);
    }

    /// Row `p` of `(Mx ⊗ My) src` written to `out`: the same bits as
    /// zeroing `out` and [`Self::mul_add_row`], without reading `out`.
    #[inline]
    pub fn mul_row<'s, T: Real>(
        &self,
        p: usize,
        row: impl Fn(usize) -> &'s [T],
        tmp: &mut [T],
        out: &mut [T],
    ) {
        self.apply_row::<T, false>(p, row, tmp, out);
    }

    #[inline(always)]
    fn apply_row<'s, T: Real, const ADD: bool>(
        &self,
        p: usize,
        row: impl Fn(usize) -> &'s [T],
        tmp: &mut [T],
        out: &mut [T],
    ) {
        let my = &self.y;
        let h = my.n;
        let hy = my.half as isize;
        // tmp = 0 + sum_d wy_d src[p + d] over the rows inside the image
        // with non-zero weight, in diagonal order.
        let mut weights = [0.0; MAX_ROWS];
        let mut rows: [&[T]; MAX_ROWS] = [&[]; MAX_ROWS];
        let mut count = 0;
        let mut started = false;
        for d in -hy..=hy {
            let q = p as isize + d;
            if q < 0 || q >= h as isize {
                continue;
            }
            let wgt = my.diag[(d + hy) as usize * h + p];
            if wgt == 0.0 {
                continue;
            }
            if count == MAX_ROWS {
                flush(&weights, &rows, tmp, started);
                started = true;
                count = 0;
            }
            weights[count] = wgt;
            rows[count] = row(q as usize);
            count += 1;
        }
        flush(&weights[..count], &rows[..count], tmp, started);
        self.x.apply_vec::<T, ADD>(tmp, out);
    }

    /// The rows `p - half ..= p + half` (clipped to the image) that output
    /// row `p` reads.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn source_rows(&self, p: usize) -> std::ops::Range<usize> {
        p.saturating_sub(self.y.half)..(p + self.y.half + 1).min(self.y.n)
    }

    /// `(Mx ⊗ My) src` into a new image.
    pub fn apply(&self, src: &[f64]) -> Vec<f64> {
        let mut dst = zeroed(src.len());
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

    #[test]
    fn zeroed_is_n_zeros_and_apply_matches_accumulating_onto_zeros() {
        for n in [0, 1, 4097, 100_003] {
            let z = zeroed(n);
            assert_eq!(z.len(), n);
            assert!(z.iter().all(|&v| v == 0.0 && v.is_sign_positive()));
        }
        let m = Separable {
            x: toeplitz_with_borders(40, &[0.25, 0.5, 1.0, -0.5, 0.125]),
            y: toeplitz_with_borders(30, &[0.5, 1.0, 0.25]),
        };
        let src: Vec<f64> = (0..1200).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut want = vec![0.0; 1200];
        m.mul_add(&src, &mut want);
        assert_eq!(m.apply(&src), want);
    }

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

    /// A shift-invariant band with distinct border rows, like the
    /// operators': `weights` in the interior, perturbed near the ends.
    fn toeplitz_with_borders(n: usize, weights: &[f64]) -> Banded {
        let half = weights.len() / 2;
        let mut trip = vec![];
        for p in 0..n {
            for (j, &wt) in weights.iter().enumerate() {
                let q = p as isize + j as isize - half as isize;
                if q >= 0 && (q as usize) < n {
                    let edge = if p < 2 * half || p + 2 * half >= n {
                        0.1 * (p % 3) as f64
                    } else {
                        0.0
                    };
                    trip.push((p, q as usize, wt + edge));
                }
            }
        }
        Banded::from_triplets(n, &trip)
    }

    /// The constant-stencil product against the per-diagonal definition,
    /// bit for bit, and the interior found where the rows agree.
    #[test]
    fn stencil_product_equals_the_diagonal_definition() {
        for (n, half) in [(40, 1), (1000, 3), (37, 8), (9, 5), (3, 1), (200, 0)] {
            let weights: Vec<f64> = (0..=2 * half).map(|j| 0.3 + 0.17 * j as f64).collect();
            let m = toeplitz_with_borders(n, &weights);
            let (lo, hi) = m.interior();
            if n > 4 * half + 2 {
                assert!(
                    lo <= 2 * half && hi >= n - 2 * half && lo < hi,
                    "{n} {half}: {lo}..{hi}"
                );
                assert_eq!(m.interior_weights, weights);
            }
            for p in lo..hi {
                for d in 0..=2 * half {
                    assert_eq!(m.get(p, p + d - half), m.interior_weights[d]);
                }
            }
            let v: Vec<f64> = (0..n)
                .map(|i| ((i * 31 % 17) as f64 - 8.0) * 0.37)
                .collect();
            let (mut fast, mut slow) = (vec![1.5; n], vec![1.5; n]);
            m.mul_add_vec(&v, &mut fast);
            m.mul_add_vec_reference(&v, &mut slow);
            for (a, b) in fast.iter().zip(&slow) {
                assert_eq!(a.to_bits(), b.to_bits(), "n {n} half {half}");
            }
            // The writing form: the bits of adding onto zeros, whatever
            // the output held (NaN would spread if it were read).
            let (mut set, mut zero_add) = (vec![f64::NAN; n], vec![0.0; n]);
            m.mul_vec(&v, &mut set);
            m.mul_add_vec(&v, &mut zero_add);
            for (a, b) in set.iter().zip(&zero_add) {
                assert_eq!(a.to_bits(), b.to_bits(), "n {n} half {half}");
            }
        }
    }

    /// Separable products with bands wider than one register pass of rows
    /// (`MAX_ROWS`) against the dense Kronecker product.
    #[test]
    fn wide_separable_matches_dense() {
        // Two full groups of lanes and a tail along x.
        let (w, h) = (2 * LANES + 11, 41);
        let mx = toeplitz_with_borders(w, &[0.5, -0.25, 1.0, 0.75, 0.125]);
        let wy: Vec<f64> = (0..23).map(|j| 1.0 / (1.0 + j as f64)).collect();
        let my = toeplitz_with_borders(h, &wy);
        assert!(my.half() * 2 + 1 > MAX_ROWS);
        let s = Separable {
            x: mx.clone(),
            y: my.clone(),
        };
        let src: Vec<f64> = (0..w * h).map(|i| ((i * 7) % 13) as f64 - 6.0).collect();
        let out = s.apply(&src);
        // Row by row, the writing form gives the same bits.
        let mut tmp = vec![0.0; w];
        for p in 0..h {
            let mut row = vec![f64::NAN; w];
            s.mul_row(p, |q| &src[q * w..][..w], &mut tmp, &mut row);
            for (a, b) in row.iter().zip(&out[p * w..][..w]) {
                assert_eq!(a.to_bits(), b.to_bits(), "row {p}");
            }
        }
        for j in 0..h {
            for i in 0..w {
                let mut want = 0.0;
                for jj in 0..h {
                    for ii in 0..w {
                        want += my.get(j, jj) * mx.get(i, ii) * src[jj * w + ii];
                    }
                }
                assert!(
                    (out[j * w + i] - want).abs() < 1e-9 * want.abs().max(1.0),
                    "({i},{j})"
                );
            }
        }
    }

    /// The `f32` rows against the dense `f64` sum (the same reference as
    /// above): each output within a few `f32` roundings of the sum of its
    /// terms' magnitudes, with a narrow band (the interior stencil, its
    /// borders) and a wide one (more source rows than one register pass).
    #[test]
    fn single_precision_rows_match_dense_to_their_rounding() {
        let (w, h) = (2 * LANES + 11, 41);
        let mx = toeplitz_with_borders(w, &[0.5, -0.25, 1.0, 0.75, 0.125]);
        for ny in [7, 23] {
            let wy: Vec<f64> = (0..ny).map(|j| 1.0 / (1.0 + j as f64)).collect();
            let my = toeplitz_with_borders(h, &wy);
            let s = Separable {
                x: mx.clone(),
                y: my.clone(),
            };
            // Values exact in f32, so that only the arithmetic rounds.
            let src: Vec<f32> = (0..w * h)
                .map(|i| ((i * 7) % 13) as f32 * 0.37 - 2.1)
                .collect();
            let mut tmp = vec![0.0f32; w];
            let mut worst = 0.0f64;
            for p in 0..h {
                let mut row = vec![f32::NAN; w];
                s.mul_row(p, |q| &src[q * w..][..w], &mut tmp, &mut row);
                let mut added = vec![1.0f32; w];
                s.mul_add_row(p, |q| &src[q * w..][..w], &mut tmp, &mut added);
                for i in 0..w {
                    let (mut want, mut size) = (0.0, 0.0);
                    for jj in 0..h {
                        for ii in 0..w {
                            let t = my.get(p, jj) * mx.get(i, ii) * src[jj * w + ii] as f64;
                            want += t;
                            size += t.abs();
                        }
                    }
                    let err = (row[i] as f64 - want).abs() / size.max(1e-30);
                    worst = worst.max(err);
                    assert!(err < 2e-6, "rows {ny}, ({i},{p}): {} vs {want}", row[i]);
                    let err = (added[i] as f64 - 1.0 - want).abs() / (size + 1.0);
                    assert!(err < 2e-6, "rows {ny}, ({i},{p}) added");
                }
            }
            // Single precision indeed: the rounding is there to be bounded.
            assert!(worst > 1e-9, "rows {ny}: worst {worst}");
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
