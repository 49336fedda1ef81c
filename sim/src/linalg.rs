//! In-place dense LU factorization with partial pivoting for the small (6 to 30 unknowns)
//! linear systems of the implicit step; no allocation, so `step` allocates nothing.

/// Factor the row-major `n x n` matrix `a` in place (L unit-lower, U upper) and record the row
/// pivots. Returns false when the matrix is singular or not finite. Always inlined, so that a
/// caller built for wider vectors (the step's AVX build) gets the row updates that wide.
#[inline(always)]
pub fn lu_factor(a: &mut [f64], n: usize, piv: &mut [usize]) -> bool {
    for k in 0..n {
        let mut p = k;
        let mut best = a[k * n + k].abs();
        for i in k + 1..n {
            let v = a[i * n + k].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if !(best.is_finite() && best > 0.0) {
            return false;
        }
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
    fn reports_singular_matrix() {
        let mut a = [1.0, 2.0, 2.0, 4.0];
        let mut piv = [0; 2];
        assert!(!lu_factor(&mut a, 2, &mut piv));
        let mut nan = [f64::NAN, 0.0, 0.0, 1.0];
        assert!(!lu_factor(&mut nan, 2, &mut piv));
    }
}
