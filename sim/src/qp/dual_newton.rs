//! The dual semismooth Newton method of [`LowRankHessian::solve`]: maximize the strongly
//! concave, piecewise quadratic dual of a box QP with `H = diag(d) + Aᵀ W A` in its `m`
//! variables, certify the primal point against the KKT conditions, and hand over to block
//! pivoting ([`super::pivoting`]) when that fails.

use super::low_rank::LowRankHessian;
use super::pivoting::Driver;
use super::{validate_problem, QpError, QpOptions, QpSolution, VarState};
use crate::linalg::{axpy, cholesky_solve, dot};

/// Most dual Newton iterations of [`LowRankHessian::solve`] before handing over to pivoting.
const MAX_DUAL_NEWTON: usize = 100;

/// Kinks of the line search sorted at a time ([`LowRankHessian::ray_maximizer`]).
const SWEEP_CHUNK: usize = 32;

/// Workspaces of the dual Newton method.
#[derive(Debug, Clone, Default)]
pub(super) struct DualWork {
    u: Vec<f64>,
    u_t: Vec<f64>,
    v: Vec<f64>,
    events: Vec<RayEvent>,
}

impl LowRankHessian {
    /// Solve the box QP with this Hessian: a dual semismooth Newton method in the `m` dual
    /// variables finds the partition and its point `a(λ)`, which is certified against the KKT
    /// conditions; if that fails, the partition's primal equations are solved and block pivoting
    /// (with the primal active-set fallback) continues from there.
    pub fn solve(
        &mut self,
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        opts: &QpOptions,
        warm_start: Option<&[VarState]>,
    ) -> Result<QpSolution, QpError> {
        let n = self.n;
        validate_problem(n, g, lo, hi, opts)?;
        if let Some(ws) = warm_start {
            if ws.len() != n {
                return Err(QpError::DimensionMismatch {
                    what: "warm start",
                    expected: n,
                    got: ws.len(),
                });
            }
        }
        let budget = opts.max_iterations.clamp(1, MAX_DUAL_NEWTON);
        let dual = self.dual_newton(g, lo, hi, warm_start, budget);
        let mut driver = Driver::new(self, g, lo, hi, opts)?;
        driver.iterations = dual.iterations;
        let state = driver.initial_state(Some(&dual.state))?;
        // Certify a(λ) directly (bounds, stationarity of the free variables, multiplier signs);
        // otherwise solve the partition's primal equations and pivot from there.
        driver.gradient(&dual.x);
        let certified = (0..n).all(|i| match state[i] {
            VarState::Free => {
                driver.w[i].abs() <= driver.tol_g && dual.x[i] >= lo[i] && dual.x[i] <= hi[i]
            }
            s => {
                driver.y[i] = dual.x[i];
                !driver.violates(i, s)
            }
        });
        if certified {
            return Ok(driver.finish(dual.x, state, false));
        }
        driver.run(state)
    }

    /// Evaluate the dual function at `lam`: `a = clamp(-(g + Bᵀλ) / d)`, its partition `st`,
    /// `grad = B a - λ`; returns `φ(λ) = Σ ½ dⱼ aⱼ² + (gⱼ + bⱼᵀλ) aⱼ - ½ ‖λ‖²`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn dual_eval(
        &mut self,
        lam: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        a: &mut [f64],
        st: &mut [VarState],
        grad: &mut [f64],
    ) -> f64 {
        let n = self.n;
        let mut u = std::mem::take(&mut self.dual.u);
        u.clear();
        u.resize(n, 0.0);
        for (i, &l) in lam.iter().enumerate() {
            if l != 0.0 {
                axpy(l, self.row(i), &mut u);
            }
        }
        let mut phi = 0.0;
        for j in 0..n {
            let gu = g[j] + u[j];
            let (aj, sj) = if lo[j] == hi[j] {
                (lo[j], VarState::Fixed)
            } else {
                let t = -gu * self.inv_d[j];
                if t <= lo[j] {
                    (lo[j], VarState::AtLower)
                } else if t >= hi[j] {
                    (hi[j], VarState::AtUpper)
                } else {
                    (t, VarState::Free)
                }
            };
            a[j] = aj;
            st[j] = sj;
            phi += aj * (0.5 * self.d[j] * aj + gu);
        }
        for (i, (gr, &l)) in grad.iter_mut().zip(lam).enumerate() {
            *gr = dot(self.row(i), a) - l;
            phi -= 0.5 * l * l;
        }
        self.dual.u = u;
        phi
    }

    /// The maximizer `t > 0` of the concave piecewise quadratic `ψ(t) = φ(λ + tΔ)`: its
    /// derivative `ψ'(t) = Σⱼ vⱼ aⱼ(t) - Δᵀλ - t ‖Δ‖²` (`v = BᵀΔ`) is piecewise linear and
    /// decreasing, with a kink where some `aⱼ(t)` reaches or leaves a bound; sweep the kinks in
    /// order until the derivative changes sign. `self.dual.u` must hold `Bᵀλ`. Returns `t` and
    /// whether no kink lies in `(0, 1)` (then `λ + Δ` stays in the current piece).
    #[inline(always)]
    fn ray_maximizer(
        &mut self,
        lam: &[f64],
        delta: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
    ) -> (f64, bool) {
        let n = self.n;
        let mut v = std::mem::take(&mut self.dual.v);
        v.clear();
        v.resize(n, 0.0);
        for (i, &dl) in delta.iter().enumerate() {
            if dl != 0.0 {
                axpy(dl, self.row(i), &mut v);
            }
        }
        let mut events = std::mem::take(&mut self.dual.events);
        events.clear();
        // ψ'(t) = alpha - beta t between kinks. A variable contributes vⱼ·bound when at a bound
        // and vⱼ (cⱼ + sⱼ t) = vⱼ cⱼ - (vⱼ² / dⱼ) t when free, with cⱼ = -(gⱼ + uⱼ) / dⱼ and
        // sⱼ = -vⱼ / dⱼ; an event adds the change of contribution at its kink.
        let dd: f64 = delta.iter().map(|x| x * x).sum();
        let dl: f64 = delta.iter().zip(lam).map(|(a, b)| a * b).sum();
        let mut alpha = -dl;
        let mut beta = dd;
        // ψ'(1), to know whether the maximizer lies beyond the full step.
        let mut slope1 = -dl - dd;
        for j in 0..n {
            let vj = v[j];
            if lo[j] == hi[j] {
                alpha += vj * lo[j];
                slope1 += vj * lo[j];
                continue;
            }
            let c = -(g[j] + self.dual.u[j]) * self.inv_d[j];
            let sl = -vj * self.inv_d[j];
            slope1 += vj * (c + sl).clamp(lo[j], hi[j]);
            // Along the ray aⱼ moves from bound `first` towards bound `last`.
            let (first, last) = if sl > 0.0 {
                (lo[j], hi[j])
            } else if sl < 0.0 {
                (hi[j], lo[j])
            } else {
                alpha += vj * c.clamp(lo[j], hi[j]);
                continue;
            };
            let fb = vj * vj * self.inv_d[j];
            let (before_first, past_last) = if sl > 0.0 {
                (c < first, c >= last)
            } else {
                (c > first, c <= last)
            };
            if past_last {
                alpha += vj * last;
                continue;
            }
            if before_first {
                alpha += vj * first;
                events.push(RayEvent {
                    t: (first - c) / sl,
                    alpha: vj * (c - first),
                    beta: fb,
                });
            } else {
                alpha += vj * c;
                beta += fb;
            }
            if last.is_finite() {
                events.push(RayEvent {
                    t: (last - c) / sl,
                    alpha: vj * (last - c),
                    beta: -fb,
                });
            }
        }
        let stays = !events.iter().any(|e| e.t < 1.0);
        if slope1 <= 0.0 {
            // The maximizer is at most 1: kinks beyond do not matter.
            events.retain(|e| e.t < 1.0);
        }
        // Sweep the kinks in order of t, sorting them a chunk at a time (the smallest first):
        // the sweep usually stops after a few dozen of a hundred or more.
        let by_t = |a: &RayEvent, b: &RayEvent| a.t.total_cmp(&b.t);
        let mut start = 0;
        'sweep: while start < events.len() {
            let rest = &mut events[start..];
            let k = SWEEP_CHUNK.min(rest.len());
            if k < rest.len() {
                rest.select_nth_unstable_by(k - 1, by_t);
            }
            rest[..k].sort_unstable_by(by_t);
            for e in rest[..k].iter() {
                if alpha - beta * e.t <= 0.0 {
                    break 'sweep;
                }
                alpha += e.alpha;
                beta = (beta + e.beta).max(dd);
            }
            start += k;
        }
        self.dual.v = v;
        self.dual.events = events;
        let t = if beta > 0.0 {
            (alpha / beta).max(0.0)
        } else {
            0.0
        };
        (t, stays)
    }

    crate::avx::avx_dispatch! {
        /// [`Self::dual_newton_inline`], built for AVX where the CPU has it (its sums are written
        /// with fixed accumulators and never fused, so both builds give the same bits).
        fn dual_newton via dual_newton_avx => dual_newton_inline(
            &mut self,
            g: &[f64],
            lo: &[f64],
            hi: &[f64],
            warm_start: Option<&[VarState]>,
            budget: usize,
        ) -> DualResult
    }

    /// Dual semismooth Newton with exact line search on the strongly concave, piecewise
    /// quadratic dual `φ(λ)`; its generalized Hessian on the free set `F` is `-(I + B_F D_F⁻¹
    /// B_Fᵀ)`. Starts from the better (higher `φ`) of `λ = 0` and the maximizer of the warm
    /// partition's piece (cold: all variables free). Stops when the Newton step stays in its
    /// piece (then it solved that piece's equations, so `λ` is optimal), the gradient vanishes,
    /// or the budget or line search gives out.
    #[inline(always)]
    fn dual_newton_inline(
        &mut self,
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        warm_start: Option<&[VarState]>,
        budget: usize,
    ) -> DualResult {
        let (n, m) = (self.n, self.m);
        let mut iterations = 0;
        let mut lam = vec![0.0; m];
        let mut a = vec![0.0; n];
        let mut st = vec![VarState::Free; n];
        let mut grad = vec![0.0; m];
        let mut phi = self.dual_eval(&lam, g, lo, hi, &mut a, &mut st, &mut grad);
        let mut free: Vec<usize> = Vec::with_capacity(n);
        let mut trial = vec![0.0; m];
        let mut a_t = vec![0.0; n];
        let mut st_t = vec![VarState::Free; n];
        let mut grad_t = vec![0.0; m];
        let all_free;
        let guess = match warm_start {
            Some(ws) => Some(ws),
            None if n > m => {
                all_free = vec![VarState::Free; n];
                Some(&all_free[..])
            }
            None => None,
        };
        if let Some(ws) = guess {
            // λ maximizing the guessed partition's piece: (I + B_F D_F⁻¹ B_Fᵀ) λ =
            // Σ_F bⱼ(-gⱼ/dⱼ) + Σ_bound bⱼ xⱼ.
            let mut xg = std::mem::take(&mut self.vk);
            xg.clear();
            free.clear();
            for j in 0..n {
                let (xj, sj) = if lo[j] == hi[j] {
                    (lo[j], VarState::Fixed)
                } else {
                    match ws[j] {
                        VarState::AtLower if lo[j].is_finite() => (lo[j], VarState::AtLower),
                        VarState::AtUpper if hi[j].is_finite() => (hi[j], VarState::AtUpper),
                        _ => {
                            free.push(j);
                            (-g[j] * self.inv_d[j], VarState::Free)
                        }
                    }
                };
                xg.push(xj);
                st_t[j] = sj;
            }
            for (i, r) in trial.iter_mut().enumerate() {
                *r = dot(self.row(i), &xg);
            }
            self.vk = xg;
            iterations += 1;
            if self.factor_dual(&free) {
                cholesky_solve(&self.s, m, &mut trial);
                let st_guess = st_t.clone();
                let phi_t = self.dual_eval(&trial, g, lo, hi, &mut a_t, &mut st_t, &mut grad_t);
                if st_t == st_guess {
                    // The guess is consistent with its own piece maximizer: optimal.
                    return DualResult {
                        state: st_t,
                        x: a_t,
                        iterations,
                    };
                }
                if phi_t.is_finite() && phi_t >= phi {
                    std::mem::swap(&mut lam, &mut trial);
                    std::mem::swap(&mut a, &mut a_t);
                    std::mem::swap(&mut st, &mut st_t);
                    std::mem::swap(&mut grad, &mut grad_t);
                    phi = phi_t;
                } else {
                    // Restore Bᵀλ for the current λ.
                    phi = self.dual_eval(&lam, g, lo, hi, &mut a, &mut st, &mut grad);
                }
            } else {
                phi = self.dual_eval(&lam, g, lo, hi, &mut a, &mut st, &mut grad);
            }
        }
        let mut delta = vec![0.0; m];
        while iterations < budget {
            let gnorm = grad.iter().fold(0.0_f64, |x, v| x.max(v.abs()));
            let lnorm = lam.iter().fold(0.0_f64, |x, v| x.max(v.abs()));
            if gnorm <= 1e-15 * lnorm || gnorm == 0.0 {
                break;
            }
            free.clear();
            free.extend((0..n).filter(|&j| st[j] == VarState::Free));
            iterations += 1;
            if !self.factor_dual(&free) {
                break;
            }
            delta.copy_from_slice(&grad);
            cholesky_solve(&self.s, m, &mut delta);
            let slope: f64 = grad.iter().zip(&delta).map(|(x, y)| x * y).sum();
            if !(slope > 0.0 && slope.is_finite()) {
                break;
            }
            let (t, stays) = self.ray_maximizer(&lam, &delta, g, lo, hi);
            let t = if stays { 1.0 } else { t };
            for ((tr, &l), &dl) in trial.iter_mut().zip(&lam).zip(&delta) {
                *tr = l + t * dl;
            }
            let phi_t = self.dual_step_eval(
                &trial,
                t,
                g,
                lo,
                hi,
                &a,
                &grad,
                &lam,
                &mut a_t,
                &mut st_t,
                &mut grad_t,
            );
            if stays && st_t == st {
                // The Newton step solved this piece's equations and stayed in it: optimal.
                return self.dual_finish(trial, g, lo, hi, iterations);
            }
            if !(t > 0.0 && phi_t.is_finite()) || phi_t < phi {
                break; // no progress possible in floating point
            }
            std::mem::swap(&mut lam, &mut trial);
            std::mem::swap(&mut a, &mut a_t);
            std::mem::swap(&mut st, &mut st_t);
            std::mem::swap(&mut grad, &mut grad_t);
            std::mem::swap(&mut self.dual.u, &mut self.dual.u_t);
            phi = phi_t;
        }
        self.dual_finish(lam, g, lo, hi, iterations)
    }

    /// Exact re-evaluation of `a(λ)` at the final `λ` (the iteration updates `Bᵀλ` and `B a`
    /// incrementally).
    #[inline(always)]
    fn dual_finish(
        &mut self,
        lam: Vec<f64>,
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        iterations: usize,
    ) -> DualResult {
        let (n, m) = (self.n, self.m);
        let mut x = vec![0.0; n];
        let mut state = vec![VarState::Free; n];
        let mut grad = vec![0.0; m];
        self.dual_eval(&lam, g, lo, hi, &mut x, &mut state, &mut grad);
        DualResult {
            state,
            x,
            iterations,
        }
    }

    /// [`LowRankHessian::dual_eval`] at `λ_t = λ + tΔ` from the current point's data:
    /// `Bᵀλ_t = Bᵀλ + t BᵀΔ` (`self.dual.u`, `self.dual.v` from the ray search; result in
    /// `self.dual.u_t`) and `B a_t = B a + Σ_changed bⱼ (a_tⱼ - aⱼ)`, so only the variables that
    /// move cost `O(m)`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn dual_step_eval(
        &mut self,
        lam_t: &[f64],
        t: f64,
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        a: &[f64],
        grad: &[f64],
        lam: &[f64],
        a_t: &mut [f64],
        st_t: &mut [VarState],
        grad_t: &mut [f64],
    ) -> f64 {
        let n = self.n;
        let mut u_t = std::mem::take(&mut self.dual.u_t);
        u_t.clear();
        u_t.extend(self.dual.u.iter().zip(&self.dual.v).map(|(u, v)| u + t * v));
        // grad_t starts as B a (= grad + λ) and is updated, then λ_t is subtracted.
        for ((gt, &gr), &l) in grad_t.iter_mut().zip(grad).zip(lam) {
            *gt = gr + l;
        }
        let mut phi = 0.0;
        for j in 0..n {
            let gu = g[j] + u_t[j];
            let (aj, sj) = if lo[j] == hi[j] {
                (lo[j], VarState::Fixed)
            } else {
                let c = -gu * self.inv_d[j];
                if c <= lo[j] {
                    (lo[j], VarState::AtLower)
                } else if c >= hi[j] {
                    (hi[j], VarState::AtUpper)
                } else {
                    (c, VarState::Free)
                }
            };
            let da = aj - a[j];
            if da != 0.0 {
                axpy(da, &self.b[j * self.m..(j + 1) * self.m], grad_t);
            }
            a_t[j] = aj;
            st_t[j] = sj;
            phi += aj * (0.5 * self.d[j] * aj + gu);
        }
        for (gt, &l) in grad_t.iter_mut().zip(lam_t) {
            *gt -= l;
            phi -= 0.5 * l * l;
        }
        self.dual.u_t = u_t;
        phi
    }
}

/// A kink of the dual along a ray: from step `t` on, `ψ'` gains `alpha - beta t`.
#[derive(Debug, Clone, Copy, Default)]
struct RayEvent {
    t: f64,
    alpha: f64,
    beta: f64,
}

/// Outcome of [`LowRankHessian::dual_newton`]: the primal point `a(λ)`, its partition, and the
/// Newton solves used.
struct DualResult {
    state: Vec<VarState>,
    x: Vec<f64>,
    iterations: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::qp::testing::*;
    use crate::qp::{solve_dense, solve_low_rank, LowRankWeight};

    #[test]
    fn low_rank_fdat_against_clarabel() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let opts = QpOptions::default();
        let mut totals = (0, 0);
        for k in 0..12 {
            let p = fdat_problem(&mut rng);
            let sol = solve_low_rank(
                &p.d,
                &p.a,
                LowRankWeight::Scalar(p.w),
                &p.g,
                &p.lo,
                &p.hi,
                &opts,
                None,
            )
            .expect("solvable");
            let (free, lower, upper) = count_states(&sol.active);
            eprintln!(
                "fdat {k}: {} iterations, free {free}, lower {lower}, upper {upper}",
                sol.iterations
            );
            totals.0 += lower;
            totals.1 += upper;
            assert!(!sol.fallback);
            let kkt = relative_kkt(&p.dense(), &p.g, &p.lo, &p.hi, &sol.x);
            eprintln!("    relative KKT {kkt:.2e}");
            let h = p.dense();
            assert_matches_clarabel(&h, &p.g, &p.lo, &p.hi, &sol, &format!("fdat {k}"));
            let dense = solve_dense(&h, &p.g, &p.lo, &p.hi, &opts, None).expect("solvable");
            assert!(
                (&dense.x - &sol.x).amax() <= 1e-9,
                "dense and low-rank disagree"
            );
        }
        // A good fraction of the variables at each bound.
        assert!(totals.0 >= 12 * 40 && totals.1 >= 12 * 40, "{totals:?}");
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx_build_of_the_dual_newton_method_is_bit_identical_to_the_portable_one() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        for _ in 0..6 {
            let p = fdat_problem(&mut rng);
            let (g, lo, hi) = (p.g.as_slice(), p.lo.as_slice(), p.hi.as_slice());
            let mut portable =
                LowRankHessian::new(&p.d, &p.a, LowRankWeight::Scalar(p.w)).expect("valid");
            let mut avx = portable.clone();
            let a = portable.dual_newton_inline(g, lo, hi, None, MAX_DUAL_NEWTON);
            // SAFETY: the CPU has AVX (checked above).
            let b = unsafe { avx.dual_newton_avx(g, lo, hi, None, MAX_DUAL_NEWTON) };
            assert!(a.iterations > 1);
            assert_eq!((a.state, a.iterations), (b.state, b.iterations));
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.x), bits(&b.x));
        }
    }

    #[test]
    fn warm_start_same_answer_no_more_iterations() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let opts = QpOptions::default();
        let p = fdat_problem(&mut rng);
        let solve = |q: &Fdat, warm: Option<&[VarState]>| {
            solve_low_rank(
                &q.d,
                &q.a,
                LowRankWeight::Scalar(q.w),
                &q.g,
                &q.lo,
                &q.hi,
                &opts,
                warm,
            )
            .expect("solvable")
        };
        let cold = solve(&p, None);
        let again = solve(&p, Some(&cold.active));
        assert_eq!(again.iterations, 1);
        // Same partition; x agrees to round-off amplified by the conditioning (‖b‖²/d ~ 1e4).
        assert!((&again.x - &cold.x).amax() <= 1e-9);
        assert!(relative_kkt(&p.dense(), &p.g, &p.lo, &p.hi, &again.x) <= 1e-12);
        // A drifting sequence, like consecutive FDAT steps.
        let mut q = p;
        let mut prev = cold;
        let (mut cold_total, mut warm_total) = (0, 0);
        for step in 0..30 {
            let da = fdat_matrix(&mut rng, 15, 210) * 0.02;
            q.a += da.component_mul(&q.a.map(|v| if v != 0.0 { 1.0 } else { 0.0 }));
            let dg = DVector::from_fn(210, |_, _| rng.random_range(-0.02..0.02));
            q.g += dg * q.g.amax();
            let cold = solve(&q, None);
            let warm = solve(&q, Some(&prev.active));
            let scale = objective_scale(&q.dense(), &q.g, &cold.x);
            assert!(
                (warm.objective - cold.objective).abs() <= 1e-12 * scale,
                "step {step}"
            );
            assert!((&warm.x - &cold.x).amax() <= 1e-9, "step {step}");
            eprintln!(
                "step {step}: cold {}, warm {}",
                cold.iterations, warm.iterations
            );
            cold_total += cold.iterations;
            warm_total += warm.iterations;
            prev = warm;
        }
        eprintln!("drift: cold {cold_total}, warm {warm_total} iterations over 30 steps");
        assert!(warm_total <= cold_total);
    }

    #[test]
    fn low_rank_with_infinite_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(18);
        let opts = QpOptions::default();
        for &(m, n) in &[(3usize, 10usize), (15, 60)] {
            let a = fdat_matrix(&mut rng, m, n);
            let d = DVector::from_fn(n, |_, _| rng.random_range(0.01..1.0));
            let g = DVector::from_fn(n, |_, _| rng.random_range(-3.0..3.0));
            let (mut lo, mut hi) = random_box(&mut rng, n, 0.1);
            for i in 0..n {
                match i % 4 {
                    0 => lo[i] = f64::NEG_INFINITY,
                    1 => hi[i] = f64::INFINITY,
                    2 if lo[i] < hi[i] => {
                        lo[i] = f64::NEG_INFINITY;
                        hi[i] = f64::INFINITY;
                    }
                    _ => {}
                }
            }
            let sol = solve_low_rank(
                &d,
                &a,
                LowRankWeight::Scalar(2.0),
                &g,
                &lo,
                &hi,
                &opts,
                None,
            )
            .expect("solvable");
            let h = dense_low_rank(&d, &a, &(&a * 2.0));
            assert!(relative_kkt(&h, &g, &lo, &hi, &sol.x) <= 1e-12);
            let dense = solve_dense(&h, &g, &lo, &hi, &opts, None).expect("solvable");
            assert!((&sol.x - &dense.x).amax() <= 1e-9 * (1.0 + dense.x.amax()));
        }
    }
}
