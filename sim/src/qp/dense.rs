//! A dense symmetric positive definite Hessian, solved by block principal pivoting
//! ([`super::pivoting`]).

use nalgebra::{DMatrix, DVector};

use super::{solve_with, BoxQpHessian, QpError, QpOptions, QpSolution, VarState};
use crate::linalg::{cholesky_in_place, cholesky_solve};

/// A dense symmetric positive definite Hessian, validated on construction.
#[derive(Debug, Clone)]
pub struct DenseHessian<'a> {
    h: &'a DMatrix<f64>,
    work: Vec<f64>,
}

impl<'a> DenseHessian<'a> {
    /// Check that `h` is square, finite, symmetric (to `1e-12` relative) and positive definite
    /// (one full Cholesky factorization).
    pub fn new(h: &'a DMatrix<f64>) -> Result<Self, QpError> {
        let n = h.nrows();
        if h.ncols() != n {
            return Err(QpError::DimensionMismatch {
                what: "H columns",
                expected: n,
                got: h.ncols(),
            });
        }
        if let Some(index) = h.as_slice().iter().position(|v| !v.is_finite()) {
            return Err(QpError::NonFinite { what: "H", index });
        }
        for j in 0..n {
            for i in (j + 1)..n {
                let (a, b) = (h[(i, j)], h[(j, i)]);
                let scale = (h[(i, i)].abs() * h[(j, j)].abs()).sqrt();
                if (a - b).abs() > 1e-12 * scale.max(a.abs()).max(b.abs()) {
                    return Err(QpError::NotSymmetric { row: i, col: j });
                }
            }
        }
        let mut work = h.as_slice().to_vec();
        if !cholesky_in_place(&mut work, n) {
            return Err(QpError::NotPositiveDefinite);
        }
        Ok(Self { h, work })
    }
}

impl BoxQpHessian for DenseHessian<'_> {
    fn dim(&self) -> usize {
        self.h.nrows()
    }

    fn diagonal(&self, i: usize) -> f64 {
        self.h[(i, i)]
    }

    fn mul(&self, x: &[f64], out: &mut [f64]) {
        let n = self.h.nrows();
        out.iter_mut().for_each(|o| *o = 0.0);
        let data = self.h.as_slice();
        for (j, &xj) in x.iter().enumerate() {
            if xj != 0.0 {
                let col = &data[j * n..(j + 1) * n];
                for (o, &hij) in out.iter_mut().zip(col) {
                    *o += hij * xj;
                }
            }
        }
    }

    fn solve_free(&mut self, free: &[usize], rhs: &[f64], out: &mut [f64]) -> Result<(), QpError> {
        let k = free.len();
        self.work.resize(k * k, 0.0);
        for (cj, &j) in free.iter().enumerate() {
            for (ci, &i) in free.iter().enumerate() {
                self.work[cj * k + ci] = self.h[(i, j)];
            }
        }
        if !cholesky_in_place(&mut self.work, k) {
            return Err(QpError::NotPositiveDefinite);
        }
        out.copy_from_slice(rhs);
        cholesky_solve(&self.work, k, out);
        Ok(())
    }
}

/// Solve the box QP with a dense Hessian `h`. `warm_start`, if given, is a partition guess of
/// length `n` (typically the previous solution's [`QpSolution::active`]).
pub fn solve_dense(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    opts: &QpOptions,
    warm_start: Option<&[VarState]>,
) -> Result<QpSolution, QpError> {
    let mut hs = DenseHessian::new(h)?;
    solve_with(
        &mut hs,
        g.as_slice(),
        lo.as_slice(),
        hi.as_slice(),
        opts,
        warm_start,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::qp::testing::*;

    #[test]
    fn dense_random_against_clarabel() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let opts = QpOptions::default();
        let (mut total_iterations, mut fallbacks) = (0, 0);
        for n in 1..=60 {
            for rep in 0..2 {
                let h = random_spd(&mut rng, n);
                let g = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
                let (lo, hi) = random_box(&mut rng, n, if rep == 0 { 0.0 } else { 0.15 });
                let sol = solve_dense(&h, &g, &lo, &hi, &opts, None).expect("solvable");
                fallbacks += usize::from(sol.fallback);
                total_iterations += sol.iterations;
                assert_matches_clarabel(&h, &g, &lo, &hi, &sol, &format!("dense n = {n}"));
            }
        }
        eprintln!("dense: {total_iterations} iterations, {fallbacks} fallbacks over 120 problems");
    }

    #[test]
    fn fixed_variables_are_held() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 12;
        let h = random_spd(&mut rng, n);
        let g = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
        let (lo, hi) = random_box(&mut rng, n, 0.5);
        let sol = solve_dense(&h, &g, &lo, &hi, &QpOptions::default(), None).expect("solvable");
        for i in 0..n {
            if lo[i] == hi[i] {
                assert_eq!(sol.x[i], lo[i]);
                assert_eq!(sol.active[i], VarState::Fixed);
            }
        }
        assert_matches_clarabel(&h, &g, &lo, &hi, &sol, "fixed");
        // All fixed: no solve needed beyond the trivial one.
        let sol = solve_dense(&h, &g, &lo, &lo, &QpOptions::default(), None).expect("solvable");
        assert_eq!(sol.x, lo);
    }

    #[test]
    fn all_variables_at_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 20;
        let h = DMatrix::identity(n, n) * 2.0 + DMatrix::from_element(n, n, 0.01);
        let g = DVector::from_fn(n, |i, _| if i % 2 == 0 { 100.0 } else { -100.0 });
        let (lo, hi) = random_box(&mut rng, n, 0.0);
        let sol = solve_dense(&h, &g, &lo, &hi, &QpOptions::default(), None).expect("solvable");
        for i in 0..n {
            let expect = if i % 2 == 0 {
                VarState::AtLower
            } else {
                VarState::AtUpper
            };
            assert_eq!(sol.active[i], expect);
        }
        assert_matches_clarabel(&h, &g, &lo, &hi, &sol, "vertex");
    }

    #[test]
    fn interior_optimum_is_the_unconstrained_solution() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 30;
        let h = random_spd(&mut rng, n);
        let g = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
        let chol = h.clone().cholesky().expect("SPD");
        let xu = chol.solve(&(-&g));
        let lo = xu.map(|v| v - 1.0);
        let hi = xu.map(|v| v + 1.0);
        let sol = solve_dense(&h, &g, &lo, &hi, &QpOptions::default(), None).expect("solvable");
        assert_eq!(sol.iterations, 1);
        assert!(sol.active.iter().all(|s| *s == VarState::Free));
        assert!((&sol.x - &xu).amax() <= 1e-10 * xu.amax().max(1.0));
        // Infinite bounds, both sides and one side.
        let inf = DVector::from_element(n, f64::INFINITY);
        let sol = solve_dense(&h, &g, &(-&inf), &inf, &QpOptions::default(), None)
            .expect("unbounded box");
        assert!((&sol.x - &xu).amax() <= 1e-10 * xu.amax().max(1.0));
        let zero = DVector::zeros(n);
        let sol = solve_dense(&h, &g, &zero, &inf, &QpOptions::default(), None).expect("nonneg");
        assert!(sol.x.iter().all(|v| *v >= 0.0));
        assert!(relative_kkt(&h, &g, &zero, &inf, &sol.x) <= 1e-12);
    }

    #[test]
    fn zero_gradient_and_exactly_degenerate_bounds() {
        let n = 8;
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let h = random_spd(&mut rng, n);
        // g = 0 with 0 inside the box: x = 0.
        let lo = DVector::from_element(n, -1.0);
        let hi = DVector::from_element(n, 1.0);
        let sol = solve_dense(
            &h,
            &DVector::zeros(n),
            &lo,
            &hi,
            &QpOptions::default(),
            None,
        )
        .expect("solvable");
        assert!(sol.x.amax() == 0.0);
        // g = 0 with 0 at the lower bound of every variable (degenerate: x = lo and w = 0).
        let zero = DVector::zeros(n);
        let sol =
            solve_dense(&h, &zero, &zero, &hi, &QpOptions::default(), None).expect("solvable");
        assert!(sol.x.amax() == 0.0);
        assert_eq!(sol.objective, 0.0);
        // Unconstrained optimum exactly on some bounds (degenerate), others inside/outside.
        let xu = DVector::from_fn(n, |i, _| [0.0, 1.0, 0.5, -0.5, 2.0, 1.0, 0.0, 0.25][i]);
        let g = -(&h * &xu);
        let lo01 = DVector::zeros(n);
        let hi01 = DVector::from_element(n, 1.0);
        let sol = solve_dense(&h, &g, &lo01, &hi01, &QpOptions::default(), None).expect("solvable");
        assert_matches_clarabel(&h, &g, &lo01, &hi01, &sol, "degenerate bounds");
        // Starting from a warm start that has every variable at a bound.
        let warm = vec![VarState::AtLower; n];
        let sol2 = solve_dense(&h, &g, &lo01, &hi01, &QpOptions::default(), Some(&warm))
            .expect("solvable");
        assert!((&sol2.x - &sol.x).amax() <= 1e-12);
    }

    /// `(n, M entries, g, lo, widths, fixed)` of a small dense problem with `H = MᵀM + 0.05 I`.
    type SmallProblem = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<bool>);

    fn small_problem() -> impl Strategy<Value = SmallProblem> {
        (1usize..8).prop_flat_map(|n| {
            (
                Just(n),
                prop::collection::vec(-3.0..3.0f64, n * n),
                prop::collection::vec(-10.0..10.0f64, n),
                prop::collection::vec(-2.0..2.0f64, n),
                prop::collection::vec(0.0..3.0f64, n),
                prop::collection::vec(prop::bool::weighted(0.15), n),
            )
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn prop_feasible_and_kkt((n, mm, g, lo, width, fixed) in small_problem()) {
            let m = DMatrix::from_column_slice(n, n, &mm);
            let h = m.transpose() * &m + DMatrix::identity(n, n) * 0.05;
            let h = (&h + h.transpose()) * 0.5;
            let g = DVector::from_vec(g);
            let lo = DVector::from_vec(lo);
            let hi = DVector::from_fn(n, |i, _| if fixed[i] { lo[i] } else { lo[i] + width[i] });
            let sol = solve_dense(&h, &g, &lo, &hi, &QpOptions::default(), None).expect("solvable");
            for i in 0..n {
                prop_assert!(lo[i] <= sol.x[i] && sol.x[i] <= hi[i]);
            }
            prop_assert!(relative_kkt(&h, &g, &lo, &hi, &sol.x) <= 1e-10);
            // Cold and warm from a wrong guess agree.
            let guess = vec![VarState::AtUpper; n];
            let warm = solve_dense(&h, &g, &lo, &hi, &QpOptions::default(), Some(&guess))
                .expect("solvable");
            prop_assert!((&warm.x - &sol.x).amax() <= 1e-9 * (1.0 + sol.x.amax()));
        }
    }
}
