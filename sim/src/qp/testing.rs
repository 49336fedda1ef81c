//! Test support shared by the solver files: a reference solver (clarabel), KKT and objective
//! checks, and random dense and FDAT-shaped problems.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{kkt_residual, QpSolution, VarState};

/// The dense, exactly symmetric form of the low-rank Hessian `diag(d) + A^T W A` (`w_a` = `W A`,
/// e.g. `&a * 2.0` or `DMatrix::from_diagonal(&w) * &a`).
pub(super) fn dense_low_rank(
    d: &DVector<f64>,
    a: &DMatrix<f64>,
    w_a: &DMatrix<f64>,
) -> DMatrix<f64> {
    let mut h = a.transpose() * w_a;
    for i in 0..d.len() {
        h[(i, i)] += d[i];
    }
    (&h + h.transpose()) * 0.5
}

/// Reference solution by clarabel (interior point): box as `[I; -I] x <= [hi; -lo]` rows in
/// the nonnegative cone, `lo == hi` as zero-cone rows.
pub(super) fn clarabel_box(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
) -> DVector<f64> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    let n = h.nrows();
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            if h[(i, j)] != 0.0 {
                rowval.push(i);
                nzval.push(h[(i, j)]);
            }
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(n, n, colptr, rowval, nzval);
    let (mut ri, mut ci, mut vals, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let fixed: Vec<usize> = (0..n).filter(|&i| lo[i] == hi[i]).collect();
    for &i in &fixed {
        ri.push(b.len());
        ci.push(i);
        vals.push(1.0);
        b.push(lo[i]);
    }
    let nfixed = b.len();
    for i in (0..n).filter(|&i| lo[i] < hi[i]) {
        ri.push(b.len());
        ci.push(i);
        vals.push(1.0);
        b.push(hi[i]);
        ri.push(b.len());
        ci.push(i);
        vals.push(-1.0);
        b.push(-lo[i]);
    }
    let a = CscMatrix::new_from_triplets(b.len(), n, ri, ci, vals);
    let mut cones = Vec::new();
    if nfixed > 0 {
        cones.push(SupportedConeT::ZeroConeT(nfixed));
    }
    if b.len() > nfixed {
        cones.push(SupportedConeT::NonnegativeConeT(b.len() - nfixed));
    }
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(500)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .tol_ktratio(1e-9)
        .build()
        .expect("valid settings");
    let q: Vec<f64> = g.iter().copied().collect();
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).expect("valid problem");
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "clarabel: {:?}",
        solver.solution.status
    );
    DVector::from_vec(solver.solution.x.clone())
}

pub(super) fn objective(h: &DMatrix<f64>, g: &DVector<f64>, x: &DVector<f64>) -> f64 {
    0.5 * x.dot(&(h * x)) + g.dot(x)
}

/// Sum of the magnitudes of the objective's terms (scale for relative comparisons).
pub(super) fn objective_scale(h: &DMatrix<f64>, g: &DVector<f64>, x: &DVector<f64>) -> f64 {
    0.5 * x.dot(&(h * x)).abs()
        + g.iter()
            .zip(x.iter())
            .map(|(a, b)| (a * b).abs())
            .sum::<f64>()
}

/// KKT residual recomputed from scratch, divided by `‖g‖∞ + ‖H‖∞ ‖x‖∞`.
pub(super) fn relative_kkt(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    x: &DVector<f64>,
) -> f64 {
    let grad = h * x + g;
    let hnorm = (0..h.nrows())
        .map(|i| h.row(i).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let scale = g.amax() + hnorm * x.amax();
    let r = kkt_residual(x.as_slice(), grad.as_slice(), lo.as_slice(), hi.as_slice());
    if scale > 0.0 {
        r / scale
    } else {
        r
    }
}

pub(super) fn assert_matches_clarabel(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    sol: &QpSolution,
    label: &str,
) {
    let xr = clarabel_box(h, g, lo, hi);
    let fr = objective(h, g, &xr);
    let f = objective(h, g, &sol.x);
    assert!((f - sol.objective).abs() <= 1e-12 * objective_scale(h, g, &sol.x).max(1e-300));
    let scale = objective_scale(h, g, &sol.x).max(objective_scale(h, g, &xr));
    assert!(
        (f - fr).abs() <= 1e-8 * scale.max(1e-300),
        "{label}: objective {f} vs clarabel {fr} (scale {scale})"
    );
    let kkt = relative_kkt(h, g, lo, hi, &sol.x);
    assert!(kkt <= 1e-8, "{label}: relative KKT residual {kkt}");
    for i in 0..sol.x.len() {
        assert!(
            lo[i] <= sol.x[i] && sol.x[i] <= hi[i],
            "{label}: infeasible x[{i}]"
        );
    }
}

/// Random SPD matrix `Mᵀ M / n + δ I` with a random condition.
pub(super) fn random_spd(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
    let k = rng.random_range(1..=n + 2);
    let m = DMatrix::from_fn(k, n, |_, _| rng.random_range(-1.0..1.0));
    let delta = 10f64.powf(rng.random_range(-3.0..0.5));
    let mut h = m.transpose() * &m + DMatrix::identity(n, n) * delta;
    let hs = (&h + h.transpose()) * 0.5;
    h.copy_from(&hs);
    h
}

pub(super) fn random_box(
    rng: &mut ChaCha8Rng,
    n: usize,
    fixed_fraction: f64,
) -> (DVector<f64>, DVector<f64>) {
    let mut lo = DVector::zeros(n);
    let mut hi = DVector::zeros(n);
    for i in 0..n {
        let l = rng.random_range(-2.0..1.0);
        lo[i] = l;
        hi[i] = if rng.random::<f64>() < fixed_fraction {
            l
        } else {
            l + rng.random_range(0.01..3.0)
        };
    }
    (lo, hi)
}

/// An FDAT-shaped problem: `H = 2 w_u AᵀA + 2 (w_d/h + w_r) I`, `A` 15 × 210 with mixed signs
/// and magnitudes, `g = -2 w_u Aᵀ b - 2 (w_d/h) a_prev`, `0 <= a <= 1`.
pub(super) struct Fdat {
    pub(super) d: DVector<f64>,
    pub(super) a: DMatrix<f64>,
    pub(super) w: f64,
    pub(super) g: DVector<f64>,
    pub(super) lo: DVector<f64>,
    pub(super) hi: DVector<f64>,
}

impl Fdat {
    pub(super) fn dense(&self) -> DMatrix<f64> {
        let mut h = self.a.transpose() * &self.a * self.w;
        for i in 0..h.nrows() {
            h[(i, i)] += self.d[i];
        }
        (&h + h.transpose()) * 0.5
    }
}

pub(super) fn fdat_matrix(rng: &mut ChaCha8Rng, m: usize, n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(m, n, |_, _| {
        if rng.random::<f64>() < 0.4 {
            0.0
        } else {
            let s = if rng.random::<bool>() { 1.0 } else { -1.0 };
            s * 10f64.powf(rng.random_range(-2.5..0.5))
        }
    })
}

pub(super) fn fdat_rhs(
    rng: &mut ChaCha8Rng,
    a: &DMatrix<f64>,
    a_prev: &DVector<f64>,
) -> DVector<f64> {
    let (w_u, w_d, h) = (1.0, 1e-4, 0.01);
    let n = a.ncols();
    let target = DVector::from_fn(n, |_, _| rng.random_range(-1.0..2.0));
    let b = a * target * rng.random_range(0.5..2.0);
    -(a.transpose() * b) * (2.0 * w_u) - a_prev * (2.0 * w_d / h)
}

pub(super) fn fdat_problem(rng: &mut ChaCha8Rng) -> Fdat {
    let (m, n) = (15, 210);
    let (w_u, w_r, w_d, h) = (1.0, 0.01, 1e-4, 0.01);
    let a = fdat_matrix(rng, m, n);
    let a_prev = DVector::from_fn(n, |_, _| {
        if rng.random::<f64>() < 0.4 {
            0.0
        } else {
            rng.random::<f64>()
        }
    });
    let g = fdat_rhs(rng, &a, &a_prev);
    Fdat {
        d: DVector::from_element(n, 2.0 * (w_d / h + w_r)),
        a,
        w: 2.0 * w_u,
        g,
        lo: DVector::zeros(n),
        hi: DVector::from_element(n, 1.0),
    }
}

pub(super) fn count_states(active: &[VarState]) -> (usize, usize, usize) {
    let free = active.iter().filter(|s| **s == VarState::Free).count();
    let lower = active.iter().filter(|s| **s == VarState::AtLower).count();
    let upper = active.iter().filter(|s| **s == VarState::AtUpper).count();
    (free, lower, upper)
}
