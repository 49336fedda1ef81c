//! The structured Hessian `H = diag(d) + Aᵀ W A` (`m ≪ n`): its storage, products and
//! Woodbury free-set solves. Its own solver, [`LowRankHessian::solve`], is the dual Newton method
//! of [`super::dual_newton`].

use nalgebra::{DMatrix, DVector};

use super::dual_newton::DualWork;
use super::{BoxQpHessian, QpError, QpOptions, QpSolution, VarState};
use crate::linalg::{axpy, cholesky_in_place, cholesky_solve, dot, first_non_finite};

/// The weight `W` of a [`LowRankHessian`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LowRankWeight<'a> {
    /// `W = w I` with `w ≥ 0`.
    Scalar(f64),
    /// `W = diag(w)` with every `wᵢ ≥ 0` (length `m`).
    Diagonal(&'a DVector<f64>),
}

/// `H = diag(d) + Aᵀ W A` with `d > 0` (length `n`), `A` of size `m × n` and `W ≥ 0` diagonal.
/// Solves on a free set `F` with the Woodbury identity (an `m × m` Cholesky factor) when
/// `|F| > m`, directly otherwise; [`LowRankHessian::solve`] adds a dual Newton method in the `m`
/// dual variables. Duplicate or zero columns of `A` are fine. Reusing one value across calls
/// (see [`LowRankHessian::set`]) reuses its workspaces.
#[derive(Debug, Clone, Default)]
pub struct LowRankHessian {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) d: Vec<f64>,
    pub(super) inv_d: Vec<f64>,
    pub(super) inv_sqrt_d: Vec<f64>,
    /// `B = W^{1/2} A`, column-major `m × n` (column `j` is muscle `j`).
    pub(super) b: Vec<f64>,
    /// `Bᵀ`, column-major `n × m` (column `i` is row `i` of `B`).
    pub(super) bt: Vec<f64>,
    /// Gathered `Bᵀ[F, :] D_F^{-1/2}`, column-major `|F| × m`.
    pub(super) c: Vec<f64>,
    /// Cholesky factor workspace (`m × m`, or `|F| × |F|` for small free sets).
    pub(super) s: Vec<f64>,
    /// Workspaces of length `|F|`, `|F|` and `m`.
    pub(super) vk: Vec<f64>,
    pub(super) vk2: Vec<f64>,
    pub(super) vm: Vec<f64>,
    /// Diagonal of `H`.
    pub(super) diag: Vec<f64>,
    /// The free set whose capacitance factor is in `s`, if it is (a dual Newton iteration whose
    /// partition did not change asks for the same factor again).
    pub(super) factored: Option<Vec<usize>>,
    /// Whether `c` holds the gathered `C` of the free set in `factored` ([`Self::factor_dual`]
    /// factors without gathering it).
    pub(super) gathered: bool,
    /// The capacitance matrix `I + Σ_{j ∈ F} bⱼ bⱼᵀ / dⱼ` (lower triangle, column-major, as `s`)
    /// of the free set `sum_set`, unfactored: [`Self::factor_dual`] brings it to the next free
    /// set by the muscles that joined or left it.
    pub(super) sum: Vec<f64>,
    /// The ascending free set whose matrix is in `sum`, if it is.
    pub(super) sum_set: Option<Vec<usize>>,
    /// Dual Newton workspaces.
    pub(super) dual: DualWork,
}

impl LowRankHessian {
    /// Validate and store `diag(d) + Aᵀ W A` (this copies `W^{1/2} A` and its transpose).
    pub fn new(d: &DVector<f64>, a: &DMatrix<f64>, w: LowRankWeight<'_>) -> Result<Self, QpError> {
        let mut s = Self::default();
        s.set(d, a, w)?;
        Ok(s)
    }

    /// Replace the stored Hessian (same checks as [`LowRankHessian::new`]), keeping the
    /// workspaces: FDAT can keep one `LowRankHessian` and call `set` then `solve` every step.
    pub fn set(
        &mut self,
        d: &DVector<f64>,
        a: &DMatrix<f64>,
        w: LowRankWeight<'_>,
    ) -> Result<(), QpError> {
        let n = d.len();
        let m = a.nrows();
        if a.ncols() != n {
            return Err(QpError::DimensionMismatch {
                what: "A columns",
                expected: n,
                got: a.ncols(),
            });
        }
        // Slices, not nalgebra's iterators: these loops run once per solve (a reset, an FDAT
        // step) and vectorize as slices.
        let ds = d.as_slice();
        if let Some(index) = first_non_finite(ds) {
            return Err(QpError::NonFinite { what: "d", index });
        }
        if ds.iter().any(|&v| v <= 0.0) {
            return Err(QpError::NotPositiveDefinite);
        }
        if let Some(index) = first_non_finite(a.as_slice()) {
            return Err(QpError::NonFinite { what: "A", index });
        }
        let mut sqrt_w = std::mem::take(&mut self.vm);
        sqrt_w.clear();
        match w {
            LowRankWeight::Scalar(s) => {
                if !s.is_finite() {
                    return Err(QpError::NonFinite {
                        what: "W",
                        index: 0,
                    });
                }
                if s < 0.0 {
                    return Err(QpError::NotPositiveDefinite);
                }
                sqrt_w.resize(m, s.sqrt());
            }
            LowRankWeight::Diagonal(v) => {
                if v.len() != m {
                    return Err(QpError::DimensionMismatch {
                        what: "W",
                        expected: m,
                        got: v.len(),
                    });
                }
                if let Some(index) = first_non_finite(v.as_slice()) {
                    return Err(QpError::NonFinite { what: "W", index });
                }
                if v.as_slice().iter().any(|&x| x < 0.0) {
                    return Err(QpError::NotPositiveDefinite);
                }
                sqrt_w.extend(v.as_slice().iter().map(|x| x.sqrt()));
            }
        }
        self.n = n;
        self.m = m;
        self.factored = None;
        self.gathered = false;
        self.sum_set = None;
        self.d.clear();
        self.d.extend_from_slice(ds);
        self.inv_d.clear();
        self.inv_d.extend(ds.iter().map(|v| 1.0 / v));
        self.inv_sqrt_d.clear();
        self.inv_sqrt_d.extend(ds.iter().map(|v| 1.0 / v.sqrt()));
        self.b.clear();
        self.b.extend_from_slice(a.as_slice());
        self.bt.clear();
        self.bt.resize(m * n, 0.0);
        self.diag.clear();
        if m > 0 {
            for (col, &dj) in self.b.chunks_exact_mut(m).zip(&self.d) {
                for (v, &sw) in col.iter_mut().zip(&sqrt_w) {
                    *v *= sw;
                }
                self.diag.push(dj + dot(col, col));
            }
            for (i, row) in self.bt.chunks_exact_mut(n).enumerate() {
                for (x, col) in row.iter_mut().zip(self.b.chunks_exact(m)) {
                    *x = col[i];
                }
            }
        } else {
            self.diag.extend_from_slice(&self.d);
        }
        self.vm = sqrt_w;
        Ok(())
    }

    /// Column `j` of `B` (length `m`).
    pub(super) fn col(&self, j: usize) -> &[f64] {
        &self.b[j * self.m..(j + 1) * self.m]
    }

    /// Row `i` of `B` (length `n`).
    pub(super) fn row(&self, i: usize) -> &[f64] {
        &self.bt[i * self.n..(i + 1) * self.n]
    }

    /// Gather `C = Bᵀ[F, :] D_F^{-1/2}` for the index list `free` and factor the capacitance
    /// matrix `I + Cᵀ C` (`m × m`) into `self.s`.
    pub(super) fn factor_capacitance(&mut self, free: &[usize]) -> bool {
        if self.gathered && self.factored.as_deref() == Some(free) {
            return true;
        }
        self.gather_capacitance(free);
        self.factor_s(free, true)
    }

    /// Gather `C = Bᵀ[F, :] D_F^{-1/2}` for the index list `free` into `self.c` and put the
    /// capacitance matrix `I + Cᵀ C` (`m × m`, its lower triangle column-major) into `self.s`, unfactored.
    #[inline(always)]
    fn gather_capacitance(&mut self, free: &[usize]) {
        let (m, n, k) = (self.m, self.n, free.len());
        self.c.clear();
        self.c.resize(m * k, 0.0);
        for i in 0..m {
            let row = &self.bt[i * n..(i + 1) * n];
            let ci = &mut self.c[i * k..(i + 1) * k];
            for (cv, &j) in ci.iter_mut().zip(free) {
                *cv = row[j] * self.inv_sqrt_d[j];
            }
        }
        self.s.clear();
        self.s.resize(m * m, 0.0);
        for q in 0..m {
            let cq = &self.c[q * k..(q + 1) * k];
            for p in q..m {
                let cp = &self.c[p * k..(p + 1) * k];
                self.s[q * m + p] = dot(cp, cq) + if p == q { 1.0 } else { 0.0 };
            }
        }
    }

    /// Factor the capacitance matrix in `self.s` (of the free set `free`) in place and record
    /// it as factored; `gathered`: whether `self.c` holds that free set's `C`.
    #[inline(always)]
    fn factor_s(&mut self, free: &[usize], gathered: bool) -> bool {
        let mut factored = self.factored.take().unwrap_or_default();
        self.gathered = false;
        let ok = cholesky_in_place(&mut self.s, self.m);
        if ok {
            factored.clear();
            factored.extend_from_slice(free);
            self.factored = Some(factored);
            self.gathered = gathered;
        }
        ok
    }

    /// Factor the capacitance matrix `I + Σ_{j ∈ F} bⱼ bⱼᵀ / dⱼ` (`I + CᵀC`) of the ascending
    /// free set `free` into `self.s`, as the dual Newton method needs it. The unfactored matrix
    /// is kept in `self.sum`: when the free set differs from the last one by fewer muscles than
    /// it has (counting a muscle that left twice, since taking its term out again is the less
    /// exact update), the matrix is brought up to date by those muscles' rank-one terms (each
    /// `m (m + 1) / 2` multiply-adds, one muscle's share of the sum afresh), otherwise it is
    /// gathered and summed afresh ([`Self::gather_capacitance`]). The later iterations of a
    /// solve change the free set by a few muscles, so they cost little.
    #[inline(always)]
    pub(super) fn factor_dual(&mut self, free: &[usize]) -> bool {
        if self.factored.as_deref() == Some(free) {
            return true;
        }
        let m = self.m;
        let mut set = self.sum_set.take().unwrap_or_default();
        let (mut joined, mut left) = (0, usize::MAX / 4);
        if self.sum.len() == m * m && !set.is_empty() {
            left = 0;
            merge_walk(
                &set,
                free,
                |_, old| if old { left += 1 } else { joined += 1 },
            );
        }
        let gathered = if joined + 2 * left < free.len() {
            let (b, inv_d, sum) = (&self.b, &self.inv_d, &mut self.sum);
            merge_walk(&set, free, |j, old| {
                let w = if old { -inv_d[j] } else { inv_d[j] };
                add_outer(sum, m, w, &b[j * m..(j + 1) * m]);
            });
            self.s.clear();
            self.s.extend_from_slice(&self.sum);
            false
        } else {
            self.gather_capacitance(free);
            self.sum.clear();
            self.sum.extend_from_slice(&self.s);
            true
        };
        set.clear();
        set.extend_from_slice(free);
        self.sum_set = Some(set);
        self.factor_s(free, gathered)
    }

    /// Woodbury solve of `H_FF y = rhs` with the capacitance factor already in `self.s`:
    /// `y = D^{-1/2} (z - C (I + CᵀC)^{-1} Cᵀ z)`, `z = D^{-1/2} rhs`.
    pub(super) fn woodbury_apply(&mut self, free: &[usize], rhs: &[f64], out: &mut [f64]) {
        let (m, k) = (self.m, free.len());
        for ((o, &j), &r) in out.iter_mut().zip(free).zip(rhs) {
            *o = r * self.inv_sqrt_d[j];
        }
        self.vm.clear();
        for p in 0..m {
            self.vm.push(dot(&self.c[p * k..(p + 1) * k], out));
        }
        cholesky_solve(&self.s, m, &mut self.vm);
        for p in 0..m {
            axpy(-self.vm[p], &self.c[p * k..(p + 1) * k], out);
        }
        for (o, &j) in out.iter_mut().zip(free) {
            *o *= self.inv_sqrt_d[j];
        }
    }
}

/// Call `f(j, true)` for each `j` of the ascending list `old` not in the ascending list `new`,
/// and `f(j, false)` for each of `new` not in `old`, in ascending order of `j`.
#[inline(always)]
fn merge_walk(old: &[usize], new: &[usize], mut f: impl FnMut(usize, bool)) {
    let (mut i, mut k) = (0, 0);
    while i < old.len() || k < new.len() {
        match (old.get(i), new.get(k)) {
            (Some(&a), Some(&b)) if a == b => {
                i += 1;
                k += 1;
            }
            (Some(&a), Some(&b)) if a < b => {
                f(a, true);
                i += 1;
            }
            (Some(&a), None) => {
                f(a, true);
                i += 1;
            }
            (_, Some(&b)) => {
                f(b, false);
                k += 1;
            }
            (None, None) => unreachable!("the loop runs while one list has entries"),
        }
    }
}

/// `s += w x xᵀ` on the lower triangle of the column-major `m × m` matrix `s` (entry `(p, q)`,
/// `p ≥ q`, at `q m + p`, the layout of [`cholesky_in_place`]).
#[inline(always)]
fn add_outer(s: &mut [f64], m: usize, w: f64, x: &[f64]) {
    for (q, &xq) in x.iter().enumerate() {
        let f = w * xq;
        if f != 0.0 {
            axpy(f, &x[q..], &mut s[q * m + q..(q + 1) * m]);
        }
    }
}

impl BoxQpHessian for LowRankHessian {
    fn dim(&self) -> usize {
        self.n
    }

    fn diagonal(&self, i: usize) -> f64 {
        self.diag[i]
    }

    fn mul(&self, x: &[f64], out: &mut [f64]) {
        // out = d ∘ x + Bᵀ (B x)
        for ((o, &xj), &dj) in out.iter_mut().zip(x).zip(&self.d) {
            *o = dj * xj;
        }
        for i in 0..self.m {
            let row = self.row(i);
            let t = dot(row, x);
            if t != 0.0 {
                axpy(t, row, out);
            }
        }
    }

    fn solve_free(&mut self, free: &[usize], rhs: &[f64], out: &mut [f64]) -> Result<(), QpError> {
        let k = free.len();
        let m = self.m;
        if k <= m {
            // Direct: H_FF = D_F + B_Fᵀ B_F, k × k.
            self.factored = None;
            self.gathered = false;
            self.s.clear();
            self.s.resize(k * k, 0.0);
            for (cj, &j) in free.iter().enumerate() {
                for (ci, &i) in free.iter().enumerate().skip(cj) {
                    let v = dot(self.col(i), self.col(j));
                    self.s[cj * k + ci] = v + if i == j { self.d[i] } else { 0.0 };
                }
            }
            if !cholesky_in_place(&mut self.s, k) {
                return Err(QpError::NotPositiveDefinite);
            }
            out.copy_from_slice(rhs);
            cholesky_solve(&self.s, k, out);
            return Ok(());
        }
        // Woodbury: H_FF = D^{1/2} (I + C Cᵀ) D^{1/2} with C = D_F^{-1/2} B_Fᵀ (k × m), and
        // (I + C Cᵀ)^{-1} = I - C (I + CᵀC)^{-1} Cᵀ.
        if !self.factor_capacitance(free) {
            return Err(QpError::NotPositiveDefinite);
        }
        self.woodbury_apply(free, rhs, out);
        // One step of iterative refinement: r = rhs - H_FF out, out += H_FF^{-1} r.
        let mut u = std::mem::take(&mut self.vm);
        u.clear();
        u.resize(m, 0.0);
        for (&j, &o) in free.iter().zip(out.iter()) {
            axpy(o, self.col(j), &mut u);
        }
        let mut r = std::mem::take(&mut self.vk);
        r.clear();
        r.extend(
            free.iter()
                .zip(rhs)
                .zip(out.iter())
                .map(|((&j, &rh), &o)| rh - self.d[j] * o - dot(self.col(j), &u)),
        );
        self.vm = u;
        let mut e = std::mem::take(&mut self.vk2);
        e.clear();
        e.resize(k, 0.0);
        self.woodbury_apply(free, &r, &mut e);
        for (o, &ei) in out.iter_mut().zip(&e) {
            *o += ei;
        }
        self.vk = r;
        self.vk2 = e;
        Ok(())
    }
}

/// Solve the box QP with `H = diag(d) + Aᵀ W A` (`d > 0`, `A` of size `m × n`, `W ≥ 0`),
/// exploiting the structure: each iteration costs `O(m² |F| + m n)`. For FDAT,
/// `d = 2 (w_d / h + w_r)` (all entries), `A = Hv`, `W = Scalar(2 w_u)`,
/// `g = -2 w_u Hvᵀ (v* - v0) - 2 (w_d / h) a0`, `lo = 0`, `hi = 1`.
#[allow(clippy::too_many_arguments)]
pub fn solve_low_rank(
    d: &DVector<f64>,
    a: &DMatrix<f64>,
    w: LowRankWeight<'_>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    opts: &QpOptions,
    warm_start: Option<&[VarState]>,
) -> Result<QpSolution, QpError> {
    let mut hs = LowRankHessian::new(d, a, w)?;
    hs.solve(g.as_slice(), lo.as_slice(), hi.as_slice(), opts, warm_start)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::qp::solve_dense;
    use crate::qp::testing::*;

    #[test]
    fn low_rank_matches_dense_on_small_free_sets() {
        // |F| <= m takes the direct path, |F| > m the Woodbury path: both must agree with dense.
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        let opts = QpOptions::default();
        for &(m, n) in &[(0usize, 5usize), (1, 1), (3, 2), (4, 9), (8, 8), (15, 40)] {
            let a = fdat_matrix(&mut rng, m, n);
            let d = DVector::from_fn(n, |_, _| rng.random_range(0.01..1.0));
            let g = DVector::from_fn(n, |_, _| rng.random_range(-3.0..3.0));
            let (lo, hi) = random_box(&mut rng, n, 0.1);
            let sol = solve_low_rank(
                &d,
                &a,
                LowRankWeight::Scalar(1.5),
                &g,
                &lo,
                &hi,
                &opts,
                None,
            )
            .expect("solvable");
            let h = dense_low_rank(&d, &a, &(&a * 1.5));
            let dense = solve_dense(&h, &g, &lo, &hi, &opts, None).expect("solvable");
            assert!((&sol.x - &dense.x).amax() <= 1e-10, "m = {m}, n = {n}");
            assert_matches_clarabel(&h, &g, &lo, &hi, &sol, "low rank small");
        }
    }

    #[test]
    fn low_rank_diagonal_weight_and_varied_d() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let opts = QpOptions::default();
        for _ in 0..4 {
            let (m, n) = (15, 210);
            let a = fdat_matrix(&mut rng, m, n);
            let w = DVector::from_fn(m, |_, _| 10f64.powf(rng.random_range(-2.0..1.0)));
            let d = DVector::from_fn(n, |_, _| 10f64.powf(rng.random_range(-3.0..0.0)));
            let g = DVector::from_fn(n, |_, _| rng.random_range(-2.0..1.0));
            let (lo, hi) = random_box(&mut rng, n, 0.05);
            let sol = solve_low_rank(
                &d,
                &a,
                LowRankWeight::Diagonal(&w),
                &g,
                &lo,
                &hi,
                &opts,
                None,
            )
            .expect("solvable");
            let h = dense_low_rank(&d, &a, &(DMatrix::from_diagonal(&w) * &a));
            assert_matches_clarabel(&h, &g, &lo, &hi, &sol, "diagonal W");
        }
    }

    #[test]
    fn duplicate_and_zero_columns() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let p = fdat_problem(&mut rng);
        let mut a = p.a.clone();
        for j in 0..30 {
            let src = a.column(j + 100).clone_owned();
            a.set_column(j, &src); // duplicates of columns 100..130
        }
        for j in 30..45 {
            a.column_mut(j).fill(0.0); // muscles with no moment arm
        }
        let q = Fdat { a, ..p };
        let opts = QpOptions::default();
        let sol = solve_low_rank(
            &q.d,
            &q.a,
            LowRankWeight::Scalar(q.w),
            &q.g,
            &q.lo,
            &q.hi,
            &opts,
            None,
        )
        .expect("solvable");
        let h = q.dense();
        assert_matches_clarabel(&h, &q.g, &q.lo, &q.hi, &sol, "duplicate columns");
        // Duplicated columns with equal g and d get equal values.
        for j in 0..30 {
            if (q.g[j] - q.g[j + 100]).abs() == 0.0 {
                assert!((sol.x[j] - sol.x[j + 100]).abs() <= 1e-12);
            }
        }
    }

    #[test]
    fn tiny_diagonal() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &dval in &[1e-6, 1e-9] {
            let p = fdat_problem(&mut rng);
            let d = DVector::from_element(p.d.len(), dval);
            let q = Fdat { d, ..p };
            let opts = QpOptions::default();
            let sol = solve_low_rank(
                &q.d,
                &q.a,
                LowRankWeight::Scalar(q.w),
                &q.g,
                &q.lo,
                &q.hi,
                &opts,
                None,
            )
            .expect("solvable");
            let h = q.dense();
            let kkt = relative_kkt(&h, &q.g, &q.lo, &q.hi, &sol.x);
            assert!(kkt <= 1e-8, "d = {dval}: relative KKT {kkt}");
            let dense = solve_dense(&h, &q.g, &q.lo, &q.hi, &opts, None).expect("solvable");
            let (f, fd) = (objective(&h, &q.g, &sol.x), objective(&h, &q.g, &dense.x));
            let scale = objective_scale(&h, &q.g, &sol.x);
            assert!(
                (f - fd).abs() <= 1e-9 * scale,
                "d = {dval}: {f} vs dense {fd}"
            );
            assert_matches_clarabel(&h, &q.g, &q.lo, &q.hi, &sol, "tiny d");
        }
    }

    #[test]
    fn reused_low_rank_hessian_matches_fresh() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let opts = QpOptions::default();
        let mut reused = LowRankHessian::default();
        for _ in 0..3 {
            let p = fdat_problem(&mut rng);
            reused
                .set(&p.d, &p.a, LowRankWeight::Scalar(p.w))
                .expect("valid");
            let a = reused
                .solve(
                    p.g.as_slice(),
                    p.lo.as_slice(),
                    p.hi.as_slice(),
                    &opts,
                    None,
                )
                .expect("solvable");
            let b = solve_low_rank(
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
            assert_eq!(a, b);
        }
    }

    #[test]
    fn capacitance_brought_up_to_date_matches_one_summed_afresh() {
        // A sequence of free sets as a dual Newton solve makes them (all free, most leave, some
        // join, a few change): the kept capacitance matrix, updated by the changes or summed
        // afresh as `factor_dual` chooses, gives the factor of the matrix summed afresh.
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let (m, n) = (15, 210);
        let a = fdat_matrix(&mut rng, m, n);
        let d = DVector::from_fn(n, |_, _| rng.random_range(0.5..2.0));
        let mut kept = LowRankHessian::new(&d, &a, LowRankWeight::Scalar(40.0)).expect("valid");
        let mut free: Vec<usize> = (0..n).collect();
        let mut updated = 0;
        for step in 0..12 {
            let was = kept.sum_set.clone();
            assert!(kept.factor_dual(&free));
            let mut fresh = kept.clone();
            fresh.factored = None;
            assert!(fresh.factor_capacitance(&free));
            let scale = fresh.s.iter().fold(0.0_f64, |x, v| x.max(v.abs()));
            for (p, q) in kept.s.iter().zip(&fresh.s) {
                assert!((p - q).abs() <= 1e-12 * scale, "step {step}: {p} vs {q}");
            }
            if was.is_some() && !kept.gathered {
                updated += 1;
            }
            // The next free set: all but a few muscles stay; early on many leave or join.
            let change = if step < 2 { 0.6 } else { 0.05 };
            let mut next: Vec<usize> = (0..n)
                .filter(|j| free.contains(j) != rng.random_bool(change))
                .collect();
            if next.is_empty() {
                next.push(0);
            }
            free = next;
        }
        assert!(updated >= 5, "only {updated} of 12 free sets were updates");
        // The same free set again: the factor is reused as it is.
        assert!(kept.factor_dual(&free));
        let s = kept.s.clone();
        assert!(kept.factor_dual(&free));
        assert_eq!(kept.s, s);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn prop_low_rank_matches_dense(
            (n, m, a, d, g, lo, width, fixed) in (1usize..9, 0usize..5).prop_flat_map(|(n, m)| (
                Just(n),
                Just(m),
                prop::collection::vec(-3.0..3.0f64, n * m),
                prop::collection::vec(0.001..2.0f64, n),
                prop::collection::vec(-10.0..10.0f64, n),
                prop::collection::vec(-2.0..2.0f64, n),
                prop::collection::vec(0.0..3.0f64, n),
                prop::collection::vec(prop::bool::weighted(0.15), n),
            ))
        ) {
            let a = DMatrix::from_column_slice(m, n, &a);
            let d = DVector::from_vec(d);
            let g = DVector::from_vec(g);
            let lo = DVector::from_vec(lo);
            let hi = DVector::from_fn(n, |i, _| if fixed[i] { lo[i] } else { lo[i] + width[i] });
            let o = QpOptions::default();
            let sol = solve_low_rank(&d, &a, LowRankWeight::Scalar(0.7), &g, &lo, &hi, &o, None)
                .expect("solvable");
            let h = dense_low_rank(&d, &a, &(&a * 0.7));
            for i in 0..n {
                prop_assert!(lo[i] <= sol.x[i] && sol.x[i] <= hi[i]);
            }
            prop_assert!(relative_kkt(&h, &g, &lo, &hi, &sol.x) <= 1e-10);
            let dense = solve_dense(&h, &g, &lo, &hi, &o, None).expect("solvable");
            let scale = objective_scale(&h, &g, &dense.x).max(1e-12);
            prop_assert!((sol.objective - dense.objective).abs() <= 1e-10 * scale);
        }
    }
}
