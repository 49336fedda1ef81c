//! The primal feasible active-set method, block pivoting's fallback: from a feasible point,
//! solve the free subspace, step to the first blocking bound or release the bound with the most
//! negative multiplier. The objective decreases monotonically and every step after a release
//! is strictly positive, so it terminates.

use super::pivoting::Driver;
use super::{BoxQpHessian, QpError, QpSolution, VarState};

impl<Hs: BoxQpHessian + ?Sized> Driver<'_, Hs> {
    /// Primal feasible active-set method from the feasible point `x`: the objective decreases
    /// monotonically and every step after a constraint is released is strictly positive, so it
    /// terminates.
    pub(super) fn primal_active_set(&mut self, mut x: Vec<f64>) -> Result<QpSolution, QpError> {
        let n = self.n;
        let mut state: Vec<VarState> = (0..n)
            .map(|i| {
                let s = if x[i] <= self.lo[i] {
                    VarState::AtLower
                } else if x[i] >= self.hi[i] {
                    VarState::AtUpper
                } else {
                    VarState::Free
                };
                self.admissible(i, s)
            })
            .collect();
        for i in 0..n {
            match state[i] {
                VarState::AtLower | VarState::Fixed => x[i] = self.lo[i],
                VarState::AtUpper => x[i] = self.hi[i],
                VarState::Free => {}
            }
        }
        // Variables released with no room to move (round-off): not released again until the
        // iterate moves.
        let mut locked = vec![false; n];
        let mut released: Option<usize> = None;
        loop {
            self.subspace(&state)?;
            // Ratio test along p = y - x over the free variables.
            let mut alpha = 1.0_f64;
            let mut within_tol = true;
            for i in 0..n {
                if state[i] == VarState::Free {
                    let t = self.ratio(i, x[i]);
                    if t.is_finite() {
                        alpha = alpha.min(t);
                        let yi = self.y[i];
                        within_tol &=
                            yi >= self.lo[i] - self.tol_x && yi <= self.hi[i] + self.tol_x;
                    }
                }
            }
            let mut moved = false;
            if within_tol {
                // The subspace minimizer is feasible (to tolerance): move there, snap to bounds.
                for i in 0..n {
                    if state[i] == VarState::Free {
                        let yi = self.y[i];
                        let nx = if yi <= self.lo[i] {
                            state[i] = VarState::AtLower;
                            self.lo[i]
                        } else if yi >= self.hi[i] {
                            state[i] = VarState::AtUpper;
                            self.hi[i]
                        } else {
                            yi
                        };
                        moved |= nx != x[i];
                        x[i] = nx;
                    }
                }
                if moved {
                    locked.iter_mut().for_each(|l| *l = false);
                }
                self.gradient(&x);
                // Release the bound with the most negative multiplier.
                let mut worst: Option<(usize, f64)> = None;
                for i in 0..n {
                    let lambda = match state[i] {
                        VarState::AtLower => self.w[i],
                        VarState::AtUpper => -self.w[i],
                        _ => continue,
                    };
                    let better = match worst {
                        None => true,
                        Some((_, l)) => lambda < l,
                    };
                    if lambda < -self.tol_g && !locked[i] && better {
                        worst = Some((i, lambda));
                    }
                }
                match worst {
                    None => return Ok(self.finish(x, state, true)),
                    Some((i, _)) => {
                        state[i] = VarState::Free;
                        released = Some(i);
                    }
                }
                continue;
            }
            // Partial step to the first blocking bound(s).
            for i in 0..n {
                if state[i] != VarState::Free {
                    continue;
                }
                let (yi, xi) = (self.y[i], x[i]);
                if self.ratio(i, xi) <= alpha {
                    let (bound, s) = if yi < self.lo[i] {
                        (self.lo[i], VarState::AtLower)
                    } else {
                        (self.hi[i], VarState::AtUpper)
                    };
                    moved |= bound != xi;
                    x[i] = bound;
                    state[i] = s;
                    if alpha <= 0.0 && released == Some(i) {
                        locked[i] = true;
                    }
                } else {
                    let nx = (xi + alpha * (yi - xi)).clamp(self.lo[i], self.hi[i]);
                    moved |= nx != xi;
                    x[i] = nx;
                }
            }
            if moved {
                locked.iter_mut().for_each(|l| *l = false);
            }
            released = None;
        }
    }

    /// Step fraction at which free variable `i` moving from `xi` towards `self.y[i]` reaches the
    /// bound it would cross (`∞` when `y[i]` is within bounds, `0` when already there).
    fn ratio(&self, i: usize, xi: f64) -> f64 {
        let yi = self.y[i];
        if yi < self.lo[i] {
            ((xi - self.lo[i]) / (xi - yi)).max(0.0)
        } else if yi > self.hi[i] {
            ((self.hi[i] - xi) / (yi - xi)).max(0.0)
        } else {
            f64::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::qp::testing::*;
    use crate::qp::{DenseHessian, LowRankHessian, LowRankWeight, QpOptions};

    #[test]
    fn fallback_primal_active_set_is_exact() {
        // Exercise the monotone fallback on its own (block pivoting rarely needs it).
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let opts = QpOptions::default();
        for n in [1, 2, 5, 17, 40] {
            for _ in 0..3 {
                let h = random_spd(&mut rng, n);
                let g = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
                let (lo, hi) = random_box(&mut rng, n, 0.1);
                let mut hs = DenseHessian::new(&h).expect("SPD");
                let mut driver =
                    Driver::new(&mut hs, g.as_slice(), lo.as_slice(), hi.as_slice(), &opts)
                        .expect("valid");
                let x0: Vec<f64> = (0..n).map(|i| 0.0_f64.clamp(lo[i], hi[i])).collect();
                let sol = driver.primal_active_set(x0).expect("solvable");
                assert!(sol.fallback);
                assert_matches_clarabel(&h, &g, &lo, &hi, &sol, &format!("primal n = {n}"));
            }
        }
        let p = fdat_problem(&mut rng);
        let mut hs = LowRankHessian::new(&p.d, &p.a, LowRankWeight::Scalar(p.w)).expect("valid");
        let mut driver = Driver::new(
            &mut hs,
            p.g.as_slice(),
            p.lo.as_slice(),
            p.hi.as_slice(),
            &opts,
        )
        .expect("valid");
        let sol = driver.primal_active_set(vec![0.5; 210]).expect("solvable");
        eprintln!("primal fallback on FDAT: {} iterations", sol.iterations);
        assert_matches_clarabel(&p.dense(), &p.g, &p.lo, &p.hi, &sol, "primal fdat");
    }
}
