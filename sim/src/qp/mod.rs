//! Exact solver for box-constrained strictly convex quadratic programs, used by FDAT
//! ([`crate::fdat`]) and statics ([`crate::statics`]).
//!
//! Solves
//!
//! ```text
//! minimize  ½ xᵀ H x + gᵀ x   subject to  lo ≤ x ≤ hi
//! ```
//!
//! with `H` symmetric positive definite. `lo[i] == hi[i]` fixes a variable; infinite bounds
//! (`lo[i] = -∞`, `hi[i] = +∞`) are allowed, NaN never is.
//!
//! # Method
//!
//! With the gradient `w = H x + g`, the optimality conditions say that every variable is either
//! *free* (`lo ≤ xᵢ ≤ hi`, `wᵢ = 0`), *at its lower bound* (`xᵢ = lo`, `wᵢ ≥ 0`) or *at its upper
//! bound* (`xᵢ = hi`, `wᵢ ≤ 0`) — a box-constrained linear complementarity problem. A guess of
//! this partition determines `x` through one linear solve with the free block `H_FF`, and the
//! returned `x` is always the solution of its partition's equations (or, for the low-rank path,
//! the equivalent dual equations), checked against the KKT conditions: the optimum to round-off,
//! not an approximation.
//!
//! - General Hessians ([`solve_dense`], [`solve_with`]): block principal pivoting (Júdice–Pires,
//!   Kim–Park): solve the partition, move every variable that violates its condition to the
//!   other side. It is finite because the best violation count must drop within three
//!   exchanges; when it does not (cycling is possible for matrices that are not M-matrices),
//!   the solver hands over to a primal feasible active-set method started from the projection
//!   of the best iterate. That method decreases the objective monotonically, every step after
//!   a bound is released is strictly positive, so it terminates (a round-off guard locks a
//!   released variable that cannot move).
//! - `H = diag(d) + Aᵀ W A` with `A` of size `m × n`, `m ≪ n` ([`solve_low_rank`],
//!   [`LowRankHessian::solve`]; FDAT's `H = 2 w_u AᵀA + 2 (w_d / h + w_r) I`): the dual
//!   `φ(λ) = min_{lo ≤ a ≤ hi} ½ aᵀ D a + (g + Bᵀλ)ᵀ a - ½ ‖λ‖²`, `B = W^{1/2} A`, is a strongly
//!   concave piecewise quadratic function of only `m` variables whose inner minimizer is an
//!   explicit clamp. A semismooth Newton method (Hessian `-(I + B_F D_F⁻¹ B_Fᵀ)`, an `m × m`
//!   Cholesky factor) with an exact line search over the kinks maximizes it and stops when a
//!   Newton step stays in its piece, i.e. has solved that piece's equations exactly. One
//!   iteration costs `O(m n + m² |F|)`. The point `a(λ)` is then certified against the primal
//!   KKT conditions; if that fails (e.g. severe ill-conditioning), the partition's primal
//!   equations are solved by the Woodbury identity with one step of iterative refinement and
//!   block pivoting continues from there.
//!
//! # Warm start
//!
//! Consecutive FDAT problems have similar solutions: pass the previous [`QpSolution::active`] as
//! the `warm_start` of the next call. A still-correct partition is confirmed by one solve; a
//! nearly correct one saves part of the iterations (the dual Newton method starts from the
//! warm partition's piece maximizer when that beats the cold start).
//!
//! # Layout
//!
//! - `mod.rs`: the problem's types ([`VarState`], [`QpOptions`], [`QpError`], [`QpSolution`]),
//!   the [`BoxQpHessian`] interface, input validation and [`kkt_residual`];
//! - `pivoting.rs`: block principal pivoting for any [`BoxQpHessian`] ([`solve_with`]);
//! - `active_set.rs`: the primal feasible active-set fallback of block pivoting;
//! - `dense.rs`: [`DenseHessian`] and [`solve_dense`];
//! - `low_rank.rs`: [`LowRankHessian`] (`diag(d) + Aᵀ W A`, Woodbury solves) and
//!   [`solve_low_rank`];
//! - `dual_newton.rs`: the dual semismooth Newton method of [`LowRankHessian::solve`].
//!
//! The dense kernels (Cholesky, dot, axpy) are in [`crate::linalg`].

mod active_set;
mod dense;
mod dual_newton;
mod low_rank;
mod pivoting;
#[cfg(test)]
mod testing;

pub use dense::{solve_dense, DenseHessian};
pub use low_rank::{solve_low_rank, LowRankHessian, LowRankWeight};
pub use pivoting::solve_with;

use nalgebra::DVector;
use thiserror::Error;

/// The role of one variable in a partition (and in the reported solution).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VarState {
    /// Between its bounds; its gradient component is zero at the solution.
    Free,
    /// Held at its lower bound; its gradient component is `≥ 0` at the solution.
    AtLower,
    /// Held at its upper bound; its gradient component is `≤ 0` at the solution.
    AtUpper,
    /// `lo == hi`: held at that value whatever its gradient. The solver assigns this state
    /// itself; in a warm start it is read as `Free` for a variable with `lo < hi`.
    Fixed,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpOptions {
    /// Most linear solves (iterations, counting each Newton step of the low-rank dual method)
    /// before giving up with [`QpError::MaxIterations`]. Block pivoting is finite by itself;
    /// this caps the monotone fallback. Default 5000 (an FDAT-shaped problem, n = 210, needs
    /// 15–30 cold, fewer warm).
    pub max_iterations: usize,
    /// Relative tolerance of the sign tests: a free variable counts as within its bounds when it
    /// is outside by at most `tolerance · sx`, a bound variable's gradient has the right sign
    /// when it is wrong by at most `tolerance · sg`, where `sx` is the largest finite bound
    /// magnitude (or `‖g‖∞ / max Hᵢᵢ` if larger) and `sg = max(‖g‖∞, max Hᵢᵢ · sx)`. It only
    /// decides degenerate variables (at a bound with a near-zero gradient); the returned `x`
    /// solves its partition's equations exactly. Default `1e-11`.
    pub tolerance: f64,
}

impl Default for QpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 5000,
            tolerance: 1e-11,
        }
    }
}

/// Why a problem was not solved.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum QpError {
    /// An input has the wrong length or shape.
    #[error("dimension mismatch: {what} has size {got}, expected {expected}")]
    DimensionMismatch {
        /// Which input.
        what: &'static str,
        /// Size implied by the other inputs.
        expected: usize,
        /// Size given.
        got: usize,
    },
    /// `lo[index] > hi[index]`, `lo = +∞` or `hi = -∞`.
    #[error("invalid bounds at index {index}: lo = {lo}, hi = {hi}")]
    InvalidBounds {
        /// Variable index.
        index: usize,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
    /// A NaN (or an infinity where only finite values are allowed) in an input.
    #[error("non-finite value in {what} at index {index}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Flat (column-major for matrices) index of the offending entry.
        index: usize,
    },
    /// The dense Hessian is not symmetric (beyond round-off).
    #[error("Hessian is not symmetric at ({row}, {col})")]
    NotSymmetric {
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
    },
    /// The Hessian is not (numerically) positive definite: a Cholesky pivot was not positive,
    /// or a low-rank problem has `d[i] ≤ 0` or a negative weight.
    #[error("Hessian is not positive definite")]
    NotPositiveDefinite,
    /// The options are unusable (`tolerance` negative or not finite, `max_iterations == 0`).
    #[error("invalid options: {0}")]
    InvalidOptions(&'static str),
    /// The iteration budget ran out (see [`QpOptions::max_iterations`]).
    #[error("no solution within {iterations} iterations")]
    MaxIterations {
        /// Iterations spent.
        iterations: usize,
    },
}

/// The optimum of a box QP.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// The minimizer; always within `[lo, hi]` exactly.
    pub x: DVector<f64>,
    /// The gradient `H x + g` at `x`. On a bound it is the bound's multiplier (`≥ 0` at the lower
    /// bound, `≤ 0` at the upper bound); it is zero (to round-off) for free variables.
    pub gradient: DVector<f64>,
    /// The final partition; pass it as the next call's `warm_start`. In degenerate cases a
    /// `Free` variable can sit exactly on a bound.
    pub active: Vec<VarState>,
    /// Linear solves (iterations) used.
    pub iterations: usize,
    /// `½ xᵀ H x + gᵀ x`.
    pub objective: f64,
    /// Whether block pivoting stalled and the monotone primal active-set method produced the
    /// result (informational; the result is exact either way).
    pub fallback: bool,
}

impl QpSolution {
    /// The KKT residual of this solution for the bounds it was solved with; see [`kkt_residual`].
    pub fn kkt_residual(&self, lo: &DVector<f64>, hi: &DVector<f64>) -> f64 {
        kkt_residual(
            self.x.as_slice(),
            self.gradient.as_slice(),
            lo.as_slice(),
            hi.as_slice(),
        )
    }
}

/// KKT residual of `x` for a box QP whose gradient at `x` is `gradient` (`H x + g`): the largest
/// violation of stationarity with the bound multipliers' sign conditions (`|wᵢ|` for `lo < xᵢ <
/// hi`, `max(-wᵢ, 0)` for `xᵢ ≤ lo`, `max(wᵢ, 0)` for `xᵢ ≥ hi`, 0 for `lo == hi`) plus the largest
/// bound violation. An absolute number: compare it with `‖g‖∞ + ‖H‖∞ ‖x‖∞`. Slices of unequal
/// length are compared over the shortest.
pub fn kkt_residual(x: &[f64], gradient: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    let mut stationarity = 0.0_f64;
    let mut infeasibility = 0.0_f64;
    for (((&xi, &wi), &l), &u) in x.iter().zip(gradient).zip(lo).zip(hi) {
        infeasibility = infeasibility.max(l - xi).max(xi - u);
        let v = if l == u {
            0.0
        } else if xi <= l {
            (-wi).max(0.0)
        } else if xi >= u {
            wi.max(0.0)
        } else {
            wi.abs()
        };
        stationarity = stationarity.max(v);
    }
    stationarity + infeasibility
}

/// The operations the solver needs from a symmetric positive definite Hessian. Implemented by
/// [`DenseHessian`] and [`LowRankHessian`]; implement it to plug in another structure.
pub trait BoxQpHessian {
    /// Number of variables `n`.
    fn dim(&self) -> usize;
    /// Diagonal entry `H[i, i]` (used only for tolerance scaling).
    fn diagonal(&self, i: usize) -> f64;
    /// `out = H x` (`x` and `out` have length `n`).
    fn mul(&self, x: &[f64], out: &mut [f64]);
    /// Solve `H[F, F] y = rhs` for the index set `free` (strictly increasing), writing `y` into
    /// `out` (`rhs` and `out` have length `free.len() ≥ 1`).
    fn solve_free(&mut self, free: &[usize], rhs: &[f64], out: &mut [f64]) -> Result<(), QpError>;
}

/// Check the lengths and values of `g`, `lo`, `hi` and the options.
fn validate_problem(
    n: usize,
    g: &[f64],
    lo: &[f64],
    hi: &[f64],
    opts: &QpOptions,
) -> Result<(), QpError> {
    for (what, v) in [("g", g), ("lo", lo), ("hi", hi)] {
        if v.len() != n {
            return Err(QpError::DimensionMismatch {
                what,
                expected: n,
                got: v.len(),
            });
        }
    }
    if let Some(index) = g.iter().position(|v| !v.is_finite()) {
        return Err(QpError::NonFinite { what: "g", index });
    }
    if let Some(index) = lo.iter().position(|v| v.is_nan()) {
        return Err(QpError::NonFinite { what: "lo", index });
    }
    if let Some(index) = hi.iter().position(|v| v.is_nan()) {
        return Err(QpError::NonFinite { what: "hi", index });
    }
    for (index, (&l, &u)) in lo.iter().zip(hi).enumerate() {
        if l > u || l == f64::INFINITY || u == f64::NEG_INFINITY {
            return Err(QpError::InvalidBounds {
                index,
                lo: l,
                hi: u,
            });
        }
    }
    if !(opts.tolerance.is_finite() && opts.tolerance >= 0.0) {
        return Err(QpError::InvalidOptions("tolerance must be finite and >= 0"));
    }
    if opts.max_iterations == 0 {
        return Err(QpError::InvalidOptions("max_iterations must be >= 1"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::testing::fdat_problem;

    #[test]
    fn invalid_inputs_are_errors() {
        let n = 3;
        let h = DMatrix::identity(n, n);
        let g = DVector::zeros(n);
        let lo = DVector::zeros(n);
        let hi = DVector::from_element(n, 1.0);
        let o = QpOptions::default();
        // Not positive definite: indefinite, and singular PSD.
        let mut bad = h.clone();
        bad[(1, 1)] = -1.0;
        assert_eq!(
            solve_dense(&bad, &g, &lo, &hi, &o, None),
            Err(QpError::NotPositiveDefinite)
        );
        let v = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        let psd = &v * v.transpose();
        assert_eq!(
            solve_dense(&psd, &g, &lo, &hi, &o, None),
            Err(QpError::NotPositiveDefinite)
        );
        let a = DMatrix::from_element(1, n, 1.0);
        for d in [DVector::zeros(n), DVector::from_element(n, -1.0)] {
            assert_eq!(
                solve_low_rank(&d, &a, LowRankWeight::Scalar(1.0), &g, &lo, &hi, &o, None),
                Err(QpError::NotPositiveDefinite)
            );
        }
        let d1 = DVector::from_element(n, 1.0);
        assert_eq!(
            solve_low_rank(&d1, &a, LowRankWeight::Scalar(-1.0), &g, &lo, &hi, &o, None),
            Err(QpError::NotPositiveDefinite)
        );
        // Not symmetric.
        let mut asym = h.clone();
        asym[(0, 1)] = 0.5;
        assert!(matches!(
            solve_dense(&asym, &g, &lo, &hi, &o, None),
            Err(QpError::NotSymmetric { .. })
        ));
        // NaN anywhere.
        let mut hn = h.clone();
        hn[(2, 2)] = f64::NAN;
        assert!(matches!(
            solve_dense(&hn, &g, &lo, &hi, &o, None),
            Err(QpError::NonFinite { what: "H", .. })
        ));
        let mut gn = g.clone();
        gn[1] = f64::NAN;
        assert!(matches!(
            solve_dense(&h, &gn, &lo, &hi, &o, None),
            Err(QpError::NonFinite {
                what: "g",
                index: 1
            })
        ));
        gn[1] = f64::INFINITY;
        assert!(matches!(
            solve_dense(&h, &gn, &lo, &hi, &o, None),
            Err(QpError::NonFinite {
                what: "g",
                index: 1
            })
        ));
        let mut ln = lo.clone();
        ln[0] = f64::NAN;
        assert!(matches!(
            solve_dense(&h, &g, &ln, &hi, &o, None),
            Err(QpError::NonFinite { what: "lo", .. })
        ));
        let mut an = a.clone();
        an[(0, 2)] = f64::NAN;
        assert!(matches!(
            solve_low_rank(&d1, &an, LowRankWeight::Scalar(1.0), &g, &lo, &hi, &o, None),
            Err(QpError::NonFinite { what: "A", .. })
        ));
        // Bounds.
        let mut lbad = lo.clone();
        lbad[2] = 2.0;
        assert!(matches!(
            solve_dense(&h, &g, &lbad, &hi, &o, None),
            Err(QpError::InvalidBounds { index: 2, .. })
        ));
        lbad[2] = f64::INFINITY;
        let hinf = DVector::from_element(n, f64::INFINITY);
        assert!(matches!(
            solve_dense(&h, &g, &lbad, &hinf, &o, None),
            Err(QpError::InvalidBounds { index: 2, .. })
        ));
        // Sizes.
        let g4 = DVector::zeros(4);
        assert!(matches!(
            solve_dense(&h, &g4, &lo, &hi, &o, None),
            Err(QpError::DimensionMismatch { what: "g", .. })
        ));
        let hr = DMatrix::identity(3, 4);
        assert!(matches!(
            solve_dense(&hr, &g, &lo, &hi, &o, None),
            Err(QpError::DimensionMismatch { .. })
        ));
        let a4 = DMatrix::from_element(1, 4, 1.0);
        assert!(matches!(
            solve_low_rank(&d1, &a4, LowRankWeight::Scalar(1.0), &g, &lo, &hi, &o, None),
            Err(QpError::DimensionMismatch {
                what: "A columns",
                ..
            })
        ));
        let w2 = DVector::from_element(2, 1.0);
        assert!(matches!(
            solve_low_rank(
                &d1,
                &a,
                LowRankWeight::Diagonal(&w2),
                &g,
                &lo,
                &hi,
                &o,
                None
            ),
            Err(QpError::DimensionMismatch { what: "W", .. })
        ));
        let warm = vec![VarState::Free; 2];
        assert!(matches!(
            solve_dense(&h, &g, &lo, &hi, &o, Some(&warm)),
            Err(QpError::DimensionMismatch {
                what: "warm start",
                ..
            })
        ));
        // Options.
        let bad_opts = QpOptions {
            tolerance: f64::NAN,
            ..o
        };
        assert!(matches!(
            solve_dense(&h, &g, &lo, &hi, &bad_opts, None),
            Err(QpError::InvalidOptions(_))
        ));
        // Iteration budget.
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let p = fdat_problem(&mut rng);
        let tight = QpOptions {
            max_iterations: 1,
            ..o
        };
        assert_eq!(
            solve_low_rank(
                &p.d,
                &p.a,
                LowRankWeight::Scalar(p.w),
                &p.g,
                &p.lo,
                &p.hi,
                &tight,
                None
            ),
            Err(QpError::MaxIterations { iterations: 1 })
        );
        // Empty problem.
        let e = DMatrix::<f64>::zeros(0, 0);
        let ev = DVector::<f64>::zeros(0);
        let sol = solve_dense(&e, &ev, &ev, &ev, &o, None).expect("empty");
        assert_eq!(sol.x.len(), 0);
        assert_eq!(sol.objective, 0.0);
    }
}
