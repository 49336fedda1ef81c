//! Block principal pivoting (Júdice–Pires, Kim–Park) for a box QP with any [`BoxQpHessian`]:
//! solve a partition's equations, move every variable that violates its condition to the other
//! side; when the violation count stalls, hand over to the primal active-set method of
//! [`super::active_set`].

use nalgebra::DVector;

use super::{validate_problem, BoxQpHessian, QpError, QpOptions, QpSolution, VarState};

/// Solve the box QP for any [`BoxQpHessian`]. Validates `g`, `lo`, `hi`, `opts` and the warm
/// start; the Hessian is trusted to be positive definite (its constructor checks that).
pub fn solve_with<Hs: BoxQpHessian + ?Sized>(
    hs: &mut Hs,
    g: &[f64],
    lo: &[f64],
    hi: &[f64],
    opts: &QpOptions,
    warm_start: Option<&[VarState]>,
) -> Result<QpSolution, QpError> {
    let n = hs.dim();
    let driver = Driver::new(hs, g, lo, hi, opts)?;
    let state = driver.initial_state(warm_start)?;
    debug_assert_eq!(state.len(), n);
    driver.run(state)
}

/// Backup counter of the Kim–Park rule: block exchanges allowed without progress.
const BLOCK_TRIES: usize = 3;

/// The solver's working state for one problem.
pub(super) struct Driver<'p, Hs: ?Sized> {
    pub(super) hs: &'p mut Hs,
    pub(super) g: &'p [f64],
    pub(super) lo: &'p [f64],
    pub(super) hi: &'p [f64],
    pub(super) n: usize,
    pub(super) max_iterations: usize,
    pub(super) tol_x: f64,
    pub(super) tol_g: f64,
    pub(super) iterations: usize,
    /// Subspace solution of the latest partition.
    pub(super) y: Vec<f64>,
    /// Gradient workspace.
    pub(super) w: Vec<f64>,
    /// Scratch of length n.
    pub(super) tmp: Vec<f64>,
    pub(super) free: Vec<usize>,
    pub(super) rhs: Vec<f64>,
    pub(super) sol: Vec<f64>,
}

impl<'p, Hs: BoxQpHessian + ?Sized> Driver<'p, Hs> {
    pub(super) fn new(
        hs: &'p mut Hs,
        g: &'p [f64],
        lo: &'p [f64],
        hi: &'p [f64],
        opts: &QpOptions,
    ) -> Result<Self, QpError> {
        let n = hs.dim();
        validate_problem(n, g, lo, hi, opts)?;
        let hmax = (0..n).map(|i| hs.diagonal(i)).fold(0.0_f64, f64::max);
        let gmax = g.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let bmax = lo
            .iter()
            .chain(hi)
            .filter(|v| v.is_finite())
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let mut sx = if hmax > 0.0 {
            bmax.max(gmax / hmax)
        } else {
            bmax
        };
        if !(sx > 0.0 && sx.is_finite()) {
            sx = 1.0;
        }
        let mut sg = gmax.max(hmax * sx);
        if !(sg > 0.0 && sg.is_finite()) {
            sg = 1.0;
        }
        Ok(Self {
            hs,
            g,
            lo,
            hi,
            n,
            max_iterations: opts.max_iterations,
            tol_x: opts.tolerance * sx,
            tol_g: opts.tolerance * sg,
            iterations: 0,
            y: vec![0.0; n],
            w: vec![0.0; n],
            tmp: vec![0.0; n],
            free: Vec::with_capacity(n),
            rhs: Vec::with_capacity(n),
            sol: Vec::with_capacity(n),
        })
    }

    /// The starting partition: the warm start (corrected for fixed and infinite bounds) or,
    /// cold, every variable free.
    pub(super) fn initial_state(
        &self,
        warm_start: Option<&[VarState]>,
    ) -> Result<Vec<VarState>, QpError> {
        if let Some(ws) = warm_start {
            if ws.len() != self.n {
                return Err(QpError::DimensionMismatch {
                    what: "warm start",
                    expected: self.n,
                    got: ws.len(),
                });
            }
        }
        Ok((0..self.n)
            .map(|i| {
                let guess = warm_start.map_or(VarState::Free, |ws| ws[i]);
                self.admissible(i, guess)
            })
            .collect())
    }

    /// `s` corrected to a state variable `i` can take: `Fixed` iff `lo == hi`, no infinite bound.
    pub(super) fn admissible(&self, i: usize, s: VarState) -> VarState {
        let (l, u) = (self.lo[i], self.hi[i]);
        if l == u {
            return VarState::Fixed;
        }
        match s {
            VarState::AtLower if l.is_finite() => VarState::AtLower,
            VarState::AtUpper if u.is_finite() => VarState::AtUpper,
            _ => VarState::Free,
        }
    }

    /// Solve the partition's equations into `self.y`: bound variables at their bounds, free ones
    /// from `H_FF y_F = -(g_F + H_FB y_B)`.
    pub(super) fn subspace(&mut self, state: &[VarState]) -> Result<(), QpError> {
        if self.iterations >= self.max_iterations {
            return Err(QpError::MaxIterations {
                iterations: self.iterations,
            });
        }
        self.iterations += 1;
        self.free.clear();
        let mut any_bound_nonzero = false;
        for (i, s) in state.iter().enumerate() {
            let v = match s {
                VarState::Free => {
                    self.free.push(i);
                    0.0
                }
                VarState::AtLower | VarState::Fixed => self.lo[i],
                VarState::AtUpper => self.hi[i],
            };
            self.y[i] = v;
            self.tmp[i] = v;
            any_bound_nonzero |= v != 0.0;
        }
        let k = self.free.len();
        if k == 0 {
            return Ok(());
        }
        if any_bound_nonzero {
            self.hs.mul(&self.tmp, &mut self.w);
        } else {
            self.w.iter_mut().for_each(|v| *v = 0.0);
        }
        self.rhs.clear();
        self.rhs
            .extend(self.free.iter().map(|&i| -(self.g[i] + self.w[i])));
        self.sol.clear();
        self.sol.resize(k, 0.0);
        self.hs.solve_free(&self.free, &self.rhs, &mut self.sol)?;
        if self.sol.iter().any(|v| !v.is_finite()) {
            return Err(QpError::NotPositiveDefinite);
        }
        for (&i, &v) in self.free.iter().zip(&self.sol) {
            self.y[i] = v;
        }
        Ok(())
    }

    /// `self.w = H x + g`.
    pub(super) fn gradient(&mut self, x: &[f64]) {
        self.hs.mul(x, &mut self.w);
        for (w, &g) in self.w.iter_mut().zip(self.g) {
            *w += g;
        }
    }

    /// Whether variable `i` violates its partition's condition at `(self.y, self.w)`.
    pub(super) fn violates(&self, i: usize, s: VarState) -> bool {
        match s {
            VarState::Free => {
                self.y[i] < self.lo[i] - self.tol_x || self.y[i] > self.hi[i] + self.tol_x
            }
            VarState::AtLower => self.w[i] < -self.tol_g,
            VarState::AtUpper => self.w[i] > self.tol_g,
            VarState::Fixed => false,
        }
    }

    /// The exchange of a violating variable.
    pub(super) fn exchanged(&self, i: usize, s: VarState) -> VarState {
        match s {
            VarState::Free if self.y[i] < self.lo[i] => VarState::AtLower,
            VarState::Free => VarState::AtUpper,
            VarState::AtLower | VarState::AtUpper => VarState::Free,
            VarState::Fixed => VarState::Fixed,
        }
    }

    /// Block principal pivoting from `state`; when the number of violations has not decreased
    /// for [`BLOCK_TRIES`] exchanges, the primal active-set method from the projection of the
    /// iterate with the fewest violations. Block pivoting is finite: the best count can decrease
    /// at most `n` times.
    pub(super) fn run(mut self, mut state: Vec<VarState>) -> Result<QpSolution, QpError> {
        let mut best = usize::MAX;
        let mut best_y: Vec<f64> = Vec::new();
        let mut tries = BLOCK_TRIES;
        let mut violating: Vec<usize> = Vec::with_capacity(self.n);
        loop {
            self.subspace(&state)?;
            let y = std::mem::take(&mut self.y);
            self.gradient(&y);
            self.y = y;
            violating.clear();
            violating.extend((0..self.n).filter(|&i| self.violates(i, state[i])));
            if violating.is_empty() {
                let x = std::mem::take(&mut self.y);
                return Ok(self.finish(x, state, false));
            }
            if violating.len() < best {
                best = violating.len();
                best_y.clone_from(&self.y);
                tries = BLOCK_TRIES;
            } else if tries > 0 {
                tries -= 1;
            } else {
                break;
            }
            for &i in &violating {
                state[i] = self.exchanged(i, state[i]);
            }
        }
        for (i, v) in best_y.iter_mut().enumerate() {
            *v = v.clamp(self.lo[i], self.hi[i]);
        }
        self.primal_active_set(best_y)
    }

    /// Clamp `x` to its partition, evaluate the objective, package the result.
    /// `self.w` must hold the gradient at the `x` passed in; it is recomputed only if the
    /// clamping moves `x`.
    pub(super) fn finish(
        &mut self,
        mut x: Vec<f64>,
        state: Vec<VarState>,
        fallback: bool,
    ) -> QpSolution {
        let mut moved = false;
        for (i, s) in state.iter().enumerate() {
            let v = match s {
                VarState::Free => x[i].clamp(self.lo[i], self.hi[i]),
                VarState::AtLower | VarState::Fixed => self.lo[i],
                VarState::AtUpper => self.hi[i],
            };
            moved |= v != x[i];
            x[i] = v;
        }
        if moved {
            self.gradient(&x);
        }
        let objective = x
            .iter()
            .zip(&self.w)
            .zip(self.g)
            .map(|((&xi, &wi), &gi)| 0.5 * xi * (wi + gi))
            .sum();
        QpSolution {
            x: DVector::from_vec(x),
            gradient: DVector::from_column_slice(&self.w),
            active: state,
            iterations: self.iterations,
            objective,
            fallback,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use crate::qp::testing::*;
    use crate::qp::{LowRankHessian, LowRankWeight};

    #[test]
    fn generic_pivoting_on_low_rank_hessian() {
        // The Woodbury free-set solves with refinement, driven by block pivoting and the
        // primal fallback instead of the dual Newton method.
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let opts = QpOptions::default();
        for k in 0..3 {
            let p = fdat_problem(&mut rng);
            let mut hs =
                LowRankHessian::new(&p.d, &p.a, LowRankWeight::Scalar(p.w)).expect("valid");
            let sol = solve_with(
                &mut hs,
                p.g.as_slice(),
                p.lo.as_slice(),
                p.hi.as_slice(),
                &opts,
                None,
            )
            .expect("solvable");
            assert_matches_clarabel(
                &p.dense(),
                &p.g,
                &p.lo,
                &p.hi,
                &sol,
                &format!("generic {k}"),
            );
            let fast = hs
                .solve(
                    p.g.as_slice(),
                    p.lo.as_slice(),
                    p.hi.as_slice(),
                    &opts,
                    None,
                )
                .expect("solvable");
            assert!((&fast.x - &sol.x).amax() <= 1e-9);
            assert_eq!(fast.active, sol.active);
        }
    }
}
