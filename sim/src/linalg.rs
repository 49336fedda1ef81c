//! Small dense kernels on flat slices; none allocates, so `step` and the QP solves allocate
//! nothing here.
//!
//! - [`lu_factor`], [`lu_solve`]: LU with partial pivoting (row-major) for the small (6 to 30
//!   unknowns) linear systems of the implicit step;
//! - [`cholesky_in_place`], [`cholesky_solve`]: Cholesky (column-major, lower triangle) for the
//!   positive definite systems of [`crate::qp`];
//! - [`dot`], [`axpy`]: the vector kernels of [`crate::qp`], with a fixed summation order;
//! - [`all_finite`], [`first_non_finite`]: finiteness checks that vectorize (for the checks of
//!   every step and QP).

use crate::avx::avx_dispatch;

/// Factor the row-major `n x n` matrix `a` in place (L unit-lower, U upper) and record the row
/// pivots. Returns false when the matrix is singular or not finite. Always inlined, so that a
/// caller built for wider vectors (the step's AVX build) gets the row updates that wide.
#[inline(always)]
pub fn lu_factor(a: &mut [f64], n: usize, piv: &mut [usize]) -> bool {
    for k in 0..n {
        let Some(p) = pivot(a, n, n, k) else {
            return false;
        };
        piv[k] = p;
        if p != k {
            for j in 0..n {
                a.swap(k * n + j, p * n + j);
            }
        }
        let inv = 1.0 / a[k * n + k];
        // Rows below k, each updated with the pivot row's tail (slices, so the update vectorizes;
        // every element still gets the same single multiply-subtract).
        let (upper, lower) = a.split_at_mut((k + 1) * n);
        let pivot_tail = &upper[k * n + k + 1..k * n + n];
        for row in lower.chunks_exact_mut(n) {
            let f = row[k] * inv;
            row[k] = f;
            if f != 0.0 {
                for (x, y) in row[k + 1..].iter_mut().zip(pivot_tail) {
                    *x -= f * y;
                }
            }
        }
    }
    true
}

/// Row stride of a matrix for [`lu_factor_padded`]: `n` rounded up to a multiple of four.
pub fn padded_stride(n: usize) -> usize {
    n.div_ceil(4) * 4
}

/// [`lu_factor`] of the `n x n` matrix stored row-major with row stride `stride` (a multiple of
/// four, at least `n`; the padding columns must be zero), with the same result: every entry
/// right of the pivot gets the same single multiply-subtract, so L and U are the same bits (only
/// an exactly zero multiplier of L can come out as -0 instead of +0, which changes no sum). The
/// row updates run over whole aligned groups of four columns, the columns left of the pivot
/// multiplied by zeros from a copy of the pivot row (scratch `pivot_row`, `2 stride` long), so
/// that they vectorize without a scalar head or tail.
///
/// Built for AVX when the CPU has it (detected at run time: the row updates in 256-bit
/// registers, two pivots per pass, still separate multiplies and subtractions, so the same
/// bits), else the portable build.
pub fn lu_factor_padded(
    a: &mut [f64],
    n: usize,
    stride: usize,
    piv: &mut [usize],
    pivot_row: &mut [f64],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        return unsafe { lu_factor_padded_avx(a, n, stride, piv, pivot_row) };
    }
    lu_factor_padded_portable(a, n, stride, piv, pivot_row)
}

/// [`lu_factor_padded`]'s portable build: one pivot per pass, the row updates by slices.
fn lu_factor_padded_portable(
    a: &mut [f64],
    n: usize,
    stride: usize,
    piv: &mut [usize],
    pivot_row: &mut [f64],
) -> bool {
    lu_factor_padded_with(a, n, stride, piv, pivot_row, |rows, k, j0, inv, tail| {
        for row in rows.chunks_exact_mut(stride) {
            let f = row[k] * inv;
            row[k] = f;
            if f != 0.0 {
                // Left of column k + 1 the pivot row copy is zero: x - f 0 = x.
                for (x, y) in row[j0..].iter_mut().zip(tail) {
                    *x -= f * y;
                }
            }
        }
    })
}

/// [`lu_factor_padded`] built for AVX, two pivot steps per pass over the rows below them: for
/// pivots k and k + 1, column k + 1 is first brought up to date (for the second pivot's search)
/// and row k + 1 finished, then every row below takes both updates, `(x - f u_k) - g u_{k+1}`,
/// in one load and store. Each entry still gets the same multiply-subtracts in the same order
/// as one step at a time, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn lu_factor_padded_avx(
    a: &mut [f64],
    n: usize,
    stride: usize,
    piv: &mut [usize],
    pivot_row: &mut [f64],
) -> bool {
    use std::arch::x86_64::*;
    assert!(
        stride & 3 == 0
            && stride >= n
            && a.len() >= n * stride
            && piv.len() >= n
            && pivot_row.len() >= 2 * stride
    );
    let mut k = 0;
    while k < n {
        let Some(p) = pivot(a, n, stride, k) else {
            return false;
        };
        piv[k] = p;
        swap_padded_rows(a, stride, k, p);
        if k + 1 == n {
            break;
        }
        let k1 = k + 1;
        let inv = 1.0 / a[k * stride + k];
        // Step k on columns k and k + 1 of the rows below (the multipliers, and column k + 1 as
        // the second pivot's search needs it), that search in the same pass.
        let u = a[k * stride + k1];
        let step_k = |row: &mut [f64]| {
            let f = row[k] * inv;
            row[k] = f;
            if f != 0.0 {
                row[k1] -= f * u;
            }
            row[k1]
        };
        let mut rows = (k1..n).zip(a[k1 * stride..n * stride].chunks_exact_mut(stride));
        let (i, first) = rows.next().expect("row k + 1 (k + 1 < n)");
        let mut search = PivotSearch::new(i, step_k(first));
        for (i, row) in rows {
            search.offer(i, step_k(row));
        }
        let Some(p1) = search.pivot() else {
            return false;
        };
        piv[k1] = p1;
        swap_padded_rows(a, stride, k1, p1);
        // The two pivot rows right of column k + 1 (zero left of it, from the aligned group
        // that holds column k + 2), row k + 1 first finishing step k there.
        let j0 = (k + 2) & !3;
        let len = stride - j0;
        let (tk, tk1) = pivot_row.split_at_mut(stride);
        let f1 = a[k1 * stride + k];
        // The aligned group that holds column k + 2 entry by entry (the columns left of it
        // zero in the copies and left as they are in row k + 1), the groups right of it four
        // at a time: the same multiply-subtracts, so the same bits.
        // (j0 and stride are multiples of four: a group starts at j0 unless j0 is the end.)
        if j0 < stride {
            for c in j0..j0 + 4 {
                let keep = c >= k + 2;
                let (x, y) = (a[k1 * stride + c], a[k * stride + c]);
                let x = if keep && f1 != 0.0 { x - f1 * y } else { x };
                if keep {
                    a[k1 * stride + c] = x;
                }
                tk[c] = if keep { y } else { 0.0 };
                tk1[c] = if keep { x } else { 0.0 };
            }
        }
        let f1b = _mm256_set1_pd(f1);
        let mut c = j0 + 4;
        while c < stride {
            // SAFETY: c + 4 <= stride (both multiples of four): within rows k and k + 1 (the
            // assert above: n rows of `stride`) and within both copies (`stride` each).
            let xp = a.as_mut_ptr().add(k1 * stride + c);
            let y = _mm256_loadu_pd(a.as_ptr().add(k * stride + c));
            let mut x = _mm256_loadu_pd(xp);
            if f1 != 0.0 {
                x = _mm256_sub_pd(x, _mm256_mul_pd(f1b, y));
                _mm256_storeu_pd(xp, x);
            }
            _mm256_storeu_pd(tk.as_mut_ptr().add(c), y);
            _mm256_storeu_pd(tk1.as_mut_ptr().add(c), x);
            c += 4;
        }
        let inv1 = 1.0 / a[k1 * stride + k1];
        let (yk, yk1) = (tk.as_ptr().add(j0), tk1.as_ptr().add(j0));
        // `x -= f y` over the `len` entries from `xp`.
        let one = |xp: *mut f64, yp: *const f64, f: f64| {
            let fb = _mm256_set1_pd(f);
            let mut c = 0;
            while c < len {
                // SAFETY: c + 4 <= len: within the row (from column j0) and the pivot row copy.
                let x = _mm256_loadu_pd(xp.add(c));
                let y = _mm256_loadu_pd(yp.add(c));
                _mm256_storeu_pd(xp.add(c), _mm256_sub_pd(x, _mm256_mul_pd(fb, y)));
                c += 4;
            }
        };
        // Row i (below k + 1): its second multiplier, then both updates where they apply.
        let row_ptr = |a: &mut [f64], i: usize| a.as_mut_ptr().add(i * stride);
        let multipliers = |xp: *mut f64| {
            let (f, g) = (*xp.add(k), *xp.add(k1) * inv1);
            *xp.add(k1) = g;
            (f, g)
        };
        let mut i = k + 2;
        while i + 4 <= n {
            // (Plain loops: `array::map` and `from_fn` are not inlined into this AVX build.)
            let base = row_ptr(a, i);
            let mut xp = [base; 4];
            let mut fg = [(0.0, 0.0); 4];
            for r in 0..4 {
                xp[r] = base.add(r * stride);
                fg[r] = multipliers(xp[r]);
            }
            if fg.iter().all(|&(f, g)| f != 0.0 && g != 0.0) {
                let mut fb = [_mm256_setzero_pd(); 4];
                let mut gb = [_mm256_setzero_pd(); 4];
                let mut xs = [base; 4];
                for r in 0..4 {
                    fb[r] = _mm256_set1_pd(fg[r].0);
                    gb[r] = _mm256_set1_pd(fg[r].1);
                    xs[r] = xp[r].add(j0);
                }
                let xp = xs;
                let mut c = 0;
                while c < len {
                    // SAFETY: c + 4 <= len, within each row from column j0 and both copies.
                    let (y0, y1) = (_mm256_loadu_pd(yk.add(c)), _mm256_loadu_pd(yk1.add(c)));
                    for r in 0..4 {
                        let x = _mm256_loadu_pd(xp[r].add(c));
                        let x = _mm256_sub_pd(x, _mm256_mul_pd(fb[r], y0));
                        let x = _mm256_sub_pd(x, _mm256_mul_pd(gb[r], y1));
                        _mm256_storeu_pd(xp[r].add(c), x);
                    }
                    c += 4;
                }
            } else {
                for r in 0..4 {
                    let (f, g) = fg[r];
                    if f != 0.0 {
                        one(xp[r].add(j0), yk, f);
                    }
                    if g != 0.0 {
                        one(xp[r].add(j0), yk1, g);
                    }
                }
            }
            i += 4;
        }
        while i < n {
            let xp = row_ptr(a, i);
            let (f, g) = multipliers(xp);
            if f != 0.0 {
                one(xp.add(j0), yk, f);
            }
            if g != 0.0 {
                one(xp.add(j0), yk1, g);
            }
            i += 1;
        }
        k += 2;
    }
    true
}

/// [`lu_factor_padded`] with the elimination below the pivot supplied by the caller:
/// `eliminate(rows, k, j0, inv, tail)` takes the rows below row k (`stride` apart), sets each
/// row's entry k to its multiplier `f = row[k] inv` and, where f is not zero, subtracts `f tail`
/// from the row's entries `j0..stride` (`tail`: the pivot row's, zero left of column k + 1).
#[inline(always)]
fn lu_factor_padded_with(
    a: &mut [f64],
    n: usize,
    stride: usize,
    piv: &mut [usize],
    pivot_row: &mut [f64],
    eliminate: impl Fn(&mut [f64], usize, usize, f64, &[f64]),
) -> bool {
    assert!(stride & 3 == 0 && stride >= n && a.len() >= n * stride && pivot_row.len() >= stride);
    for k in 0..n {
        let Some(p) = pivot(a, n, stride, k) else {
            return false;
        };
        piv[k] = p;
        swap_padded_rows(a, stride, k, p);
        let inv = 1.0 / a[k * stride + k];
        let j0 = (k + 1) & !3;
        let tail = &mut pivot_row[j0..stride];
        tail.copy_from_slice(&a[k * stride + j0..(k + 1) * stride]);
        tail[..k + 1 - j0].fill(0.0);
        eliminate(
            &mut a[(k + 1) * stride..n * stride],
            k,
            j0,
            inv,
            &pivot_row[j0..stride],
        );
    }
    true
}

avx_dispatch! {
    /// [`lu_solve`] for a factorization from [`lu_factor_padded`] (row stride `stride`), each row's
    /// sum by [`dot`] (four partial sums; the same result as [`lu_solve`] up to rounding).
    /// Built for AVX when the CPU has it (the same operations, so the same bits).
    pub fn lu_solve_padded via lu_solve_padded_avx => lu_solve_padded_portable(
        lu: &[f64],
        n: usize,
        stride: usize,
        piv: &[usize],
        b: &mut [f64],
    )
}

/// [`lu_solve_padded`]'s portable build (also what its AVX build inlines).
#[inline(always)]
pub(crate) fn lu_solve_padded_portable(
    lu: &[f64],
    n: usize,
    stride: usize,
    piv: &[usize],
    b: &mut [f64],
) {
    for k in 0..n {
        b.swap(k, piv[k]);
    }
    for i in 0..n {
        b[i] -= dot(&lu[i * stride..i * stride + i], &b[..i]);
    }
    for i in (0..n).rev() {
        let row = &lu[i * stride..i * stride + n];
        b[i] = (b[i] - dot(&row[i + 1..], &b[i + 1..n])) / row[i];
    }
}

/// Partial pivoting at step `k` of the LU of the `n x n` matrix `a` (row stride `stride`): the
/// row at or below k with the largest magnitude in column k (the first of equals); `None` when
/// that magnitude is zero or not finite (the matrix is singular or not finite).
#[inline(always)]
fn pivot(a: &[f64], n: usize, stride: usize, k: usize) -> Option<usize> {
    let mut search = PivotSearch::new(k, a[k * stride + k]);
    for (i, row) in (k + 1..n).zip(a[(k + 1) * stride..n * stride].chunks_exact(stride)) {
        search.offer(i, row[k]);
    }
    search.pivot()
}

/// Partial pivoting's choice among the entries of a column offered in row order: the row of the
/// largest magnitude, the first of equals ([`pivot`], and the LU's second pivot of a pass).
struct PivotSearch {
    row: usize,
    best: f64,
}

impl PivotSearch {
    /// The search started at `row`, whose entry is `value`.
    #[inline(always)]
    fn new(row: usize, value: f64) -> Self {
        Self {
            row,
            best: value.abs(),
        }
    }

    /// The entry of the next row down.
    #[inline(always)]
    fn offer(&mut self, row: usize, value: f64) {
        let v = value.abs();
        if v > self.best {
            (self.row, self.best) = (row, v);
        }
    }

    /// The chosen row; `None` when its magnitude is zero or not finite (a singular matrix).
    #[inline(always)]
    fn pivot(&self) -> Option<usize> {
        (self.best.is_finite() && self.best > 0.0).then_some(self.row)
    }
}

/// Swap rows `k <= p` of the padded matrix `a` (row stride `stride`, a multiple of four), by
/// groups of four (a whole register each), not element by element.
#[inline(always)]
fn swap_padded_rows(a: &mut [f64], stride: usize, k: usize, p: usize) {
    if p == k {
        return;
    }
    let (upper, lower) = a.split_at_mut(p * stride);
    let (x, y) = (
        &mut upper[k * stride..(k + 1) * stride],
        &mut lower[..stride],
    );
    for (x4, y4) in x.chunks_exact_mut(4).zip(y.chunks_exact_mut(4)) {
        let t: [f64; 4] = (&*x4).try_into().expect("four");
        x4.copy_from_slice(y4);
        y4.copy_from_slice(&t);
    }
}

/// Solve `A x = b` in place with a factorization from [`lu_factor`].
pub fn lu_solve(lu: &[f64], n: usize, piv: &[usize], b: &mut [f64]) {
    for k in 0..n {
        b.swap(k, piv[k]);
    }
    for i in 0..n {
        let mut s = b[i];
        for j in 0..i {
            s -= lu[i * n + j] * b[j];
        }
        b[i] = s;
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for j in i + 1..n {
            s -= lu[i * n + j] * b[j];
        }
        b[i] = s / lu[i * n + i];
    }
}

/// Dot product with four accumulators (vectorizes; fixed summation order).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0_f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Whether every entry of `x` is finite: one pass without an early exit, so that it vectorizes
/// (a caller that needs the first bad entry looks for it only when there is one).
#[inline]
pub fn all_finite(x: &[f64]) -> bool {
    x.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// The index of the first entry of `x` that is not finite, if one is: [`all_finite`]'s pass,
/// and the search only when it fails.
#[inline]
pub fn first_non_finite(x: &[f64]) -> Option<usize> {
    if all_finite(x) {
        None
    } else {
        x.iter().position(|v| !v.is_finite())
    }
}

/// `y += alpha x`.
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// In-place Cholesky factorization `A = L Lᵀ` of the `k × k` column-major matrix `a`, reading
/// and overwriting its lower triangle. Returns `false` when a pivot is not positive (beyond
/// round-off relative to the original diagonal), i.e. `A` is not numerically positive definite.
pub fn cholesky_in_place(a: &mut [f64], k: usize) -> bool {
    let rel_floor = (k as f64).max(16.0) * f64::EPSILON;
    for j in 0..k {
        // Original diagonal = current pivot + squares already subtracted (row j of L).
        let subtracted: f64 = (0..j).map(|p| a[p * k + j] * a[p * k + j]).sum();
        let (left, right) = a.split_at_mut((j + 1) * k);
        let colj = &mut left[j * k..];
        let pivot = colj[j];
        if !(pivot.is_finite() && pivot > rel_floor * (pivot + subtracted)) {
            return false;
        }
        let ljj = pivot.sqrt();
        colj[j] = ljj;
        let inv = 1.0 / ljj;
        for v in &mut colj[j + 1..] {
            *v *= inv;
        }
        for c in (j + 1)..k {
            let f = colj[c];
            if f != 0.0 {
                let colc = &mut right[(c - j - 1) * k..(c - j) * k];
                for (x, &l) in colc[c..].iter_mut().zip(&colj[c..]) {
                    *x -= l * f;
                }
            }
        }
    }
    true
}

/// Solve `L Lᵀ x = b` in place with the factor from [`cholesky_in_place`].
pub fn cholesky_solve(l: &[f64], k: usize, x: &mut [f64]) {
    for j in 0..k {
        let col = &l[j * k..(j + 1) * k];
        let xj = x[j] / col[j];
        x[j] = xj;
        if xj != 0.0 {
            for (xi, &lij) in x[j + 1..].iter_mut().zip(&col[j + 1..]) {
                *xi -= lij * xj;
            }
        }
    }
    for j in (0..k).rev() {
        let col = &l[j * k..(j + 1) * k];
        let dot: f64 = x[j + 1..]
            .iter()
            .zip(&col[j + 1..])
            .map(|(a, b)| a * b)
            .sum();
        x[j] = (x[j] - dot) / col[j];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_pivoting_system() {
        let n = 3;
        let a0 = [0.0, 2.0, 1.0, 1.0, -1.0, 3.0, 4.0, 0.5, -2.0];
        let x = [1.5, -0.25, 2.0];
        let mut b = [0.0; 3];
        for i in 0..n {
            for j in 0..n {
                b[i] += a0[i * n + j] * x[j];
            }
        }
        let mut a = a0;
        let mut piv = [0; 3];
        assert!(lu_factor(&mut a, n, &mut piv));
        lu_solve(&a, n, &piv, &mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn padded_factorization_matches_the_plain_one() {
        // Sizes around multiples of four, dense pseudo-random entries with pivoting and zeros.
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for n in [1, 3, 4, 5, 7, 8, 9, 30, 32, 33] {
            let a0: Vec<f64> = (0..n * n)
                .map(|i| if i % 13 == 5 { 0.0 } else { next() })
                .collect();
            let b0: Vec<f64> = (0..n).map(|_| next()).collect();
            let (mut a, mut piv, mut b) = (a0.clone(), vec![0; n], b0.clone());
            assert!(lu_factor(&mut a, n, &mut piv));
            lu_solve(&a, n, &piv, &mut b);
            let stride = padded_stride(n);
            let mut ap = vec![0.0; n * stride];
            for r in 0..n {
                ap[r * stride..r * stride + n].copy_from_slice(&a0[r * n..(r + 1) * n]);
            }
            // The portable build (the same L and U, whatever the CPU), then the dispatched one
            // (the AVX build where the CPU has it).
            let (mut portable, mut pq) = (ap.clone(), vec![0; n]);
            let mut row = vec![0.0; 2 * stride];
            assert!(lu_factor_padded_portable(
                &mut portable,
                n,
                stride,
                &mut pq,
                &mut row
            ));
            let (mut pp, mut bp) = (vec![0; n], b0.clone());
            assert!(lu_factor_padded(&mut ap, n, stride, &mut pp, &mut row));
            assert_eq!(pq, pp, "n = {n}");
            for (x, y) in portable.iter().zip(&ap) {
                assert_eq!(x, y, "n = {n}: portable and dispatched builds");
            }
            lu_solve_padded(&ap, n, stride, &pp, &mut bp);
            assert_eq!(piv, pp, "n = {n}");
            for r in 0..n {
                for c in 0..n {
                    // Equal values; an exactly zero multiplier may differ in the sign of zero.
                    assert_eq!(a[r * n + c], ap[r * stride + c], "n = {n}");
                }
                for c in n..stride {
                    assert_eq!(ap[r * stride + c], 0.0, "padding stays zero");
                }
            }
            let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (x, y) in b.iter().zip(&bp) {
                assert!((x - y).abs() <= 1e-12 * scale, "n = {n}: {x} vs {y}");
            }
        }
        let mut singular = vec![1.0, 2.0, 0.0, 0.0, 2.0, 4.0, 0.0, 0.0];
        assert!(!lu_factor_padded(
            &mut singular,
            2,
            4,
            &mut [0; 2],
            &mut [0.0; 8]
        ));
    }

    #[test]
    fn reports_singular_matrix() {
        let mut a = [1.0, 2.0, 2.0, 4.0];
        let mut piv = [0; 2];
        assert!(!lu_factor(&mut a, 2, &mut piv));
        let mut nan = [f64::NAN, 0.0, 0.0, 1.0];
        assert!(!lu_factor(&mut nan, 2, &mut piv));
    }

    #[test]
    fn cholesky_solves_a_positive_definite_system() {
        // Column-major 3 x 3 SPD matrix; only the lower triangle is read.
        let k = 3;
        let a0 = [4.0, 2.0, -1.0, 2.0, 5.0, 0.5, -1.0, 0.5, 3.0];
        let x = [0.5, -1.25, 2.0];
        let mut b = [0.0; 3];
        for i in 0..k {
            for j in 0..k {
                b[i] += a0[j * k + i] * x[j];
            }
        }
        let mut l = a0;
        assert!(cholesky_in_place(&mut l, k));
        cholesky_solve(&l, k, &mut b);
        for i in 0..k {
            assert!((b[i] - x[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn cholesky_rejects_indefinite_and_singular() {
        let mut indefinite = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut indefinite, 2));
        let mut singular = [1.0, 1.0, 1.0, 1.0];
        assert!(!cholesky_in_place(&mut singular, 2));
        let mut nan = [f64::NAN, 0.0, 0.0, 1.0];
        assert!(!cholesky_in_place(&mut nan, 2));
    }

    #[test]
    fn dot_and_axpy() {
        let a: Vec<f64> = (1..=7).map(f64::from).collect();
        let b: Vec<f64> = (1..=7).map(|v| 0.5 * f64::from(v)).collect();
        let expect: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert_eq!(dot(&a, &b), expect);
        // Unequal lengths: the shorter one.
        assert_eq!(dot(&a[..3], &b), 7.0);
        let mut y = b.clone();
        axpy(-0.5, &a, &mut y);
        assert!(y.iter().all(|v| *v == 0.0));
    }
}
