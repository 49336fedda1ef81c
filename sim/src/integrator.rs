//! The linearly implicit (backward Euler) step, as ArtiSynth's ConstrainedBackwardEuler.
//!
//! With generalized velocities u (six per dynamic body: centre-of-mass velocity and angular
//! velocity, world frame), mass matrix M, forces Q(x, u), stiffness K = dQ/dx and damping
//! D = dQ/du, one step of length h solves
//!
//! ```text
//! (M - h D - h^2 K) du = h Q(x0, u0) + h^2 K u0,   u1 = u0 + du,   x1 = x0 (+) h u1
//! ```
//!
//! K holds the frame-spring and load stiffness (analytic derivatives of the elastic forces) and
//! the muscles' `-dT/dl J^T J`; D holds the spring damping `-S^T W S` and the muscles'
//! `-dT/dv J^T J`. The geometric stiffness of the muscle paths (dJ/dx) and of the gyroscopic
//! term are left out of the matrix (they are evaluated exactly in Q). Activation advances first,
//! with the exact first-order update, so the excitation acts through the new activation.

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};

use crate::avx::avx_dispatch;
use crate::data::{Data, Divergence};
use crate::forward::gather_velocity;
use crate::kinematics::{Pose, SpringState};
use crate::layout::Layout;
use crate::linalg::{lu_factor_padded, lu_solve_padded, padded_stride};
use crate::math::{mul_skew, skew_mul};
use crate::model::{BodyId, Model, SpringId};
use crate::muscle::activation_decay;
use crate::passive::{
    add_gravity, add_gyroscopic, add_loads, add_spring_elastic, add_spring_elastic_at,
    analytic_stiffness_applies, load_stiffness, spring_damping_world_at, spring_stiffness_rows_at,
    spring_twist_rows, world_inertia, Rows6,
};
use crate::SimParams;

/// What one step did (the environment's per-step report is `crate::env::StepInfo`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// How many excitations were outside [0, 1] and were clipped.
    pub clipped: usize,
    /// Set when the simulation is (now or already) diverged.
    pub divergence: Option<Divergence>,
}

/// A step that cannot be taken because of its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// The excitation vector has the wrong length.
    #[error("expected {expected} excitations, got {got}")]
    ExcitationLength {
        /// Number of muscles.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An excitation is NaN or infinite.
    #[error("excitation {index} is not a finite number")]
    NonFinite {
        /// Index of the first bad value.
        index: usize,
    },
}

/// Check that `values` holds `expected` finite excitations; returns how many lie outside
/// [0, 1] (the step clips them). The one check of excitations and actions: [`step`] and the
/// environment (`crate::env::Env`) both use it.
pub fn check_excitation(values: &[f64], expected: usize) -> Result<usize, StepError> {
    if values.len() != expected {
        return Err(StepError::ExcitationLength {
            expected,
            got: values.len(),
        });
    }
    if let Some(index) = crate::linalg::first_non_finite(values) {
        return Err(StepError::NonFinite { index });
    }
    Ok(values.iter().filter(|e| !(0.0..=1.0).contains(*e)).count())
}

/// Advance activations from the excitations in `data.excitation` (each in [0, 1]) with the exact
/// first-order update.
pub fn advance_activation(model: &Model, params: &SimParams, data: &mut Data) {
    let md = &model.muscle_defaults;
    // Every muscle shares the two time constants: the two decays once per step (the same `exp`
    // of the same argument as `activation_decay`, so the same bits).
    let h = params.timestep;
    let rising = activation_decay(0.0, 1.0, h, md.activation_time, md.deactivation_time);
    let falling = activation_decay(1.0, 0.0, h, md.activation_time, md.deactivation_time);
    for m in 0..model.num_muscles() {
        let e = data.excitation[m];
        debug_assert!((0.0..=1.0).contains(&e), "excitation {m} = {e}");
        let a0 = data.activation[m];
        let c = if e > a0 { rising } else { falling };
        data.activation[m] = e + (a0 - e) * c;
    }
}

/// The step's linear system while it is assembled, factored and solved: scratch of the thread
/// that steps, not of the simulation. The matrix is assembled afresh at every step, so a copy
/// per simulation would only cost, among many simulations stepped in turn, its 120 cache lines
/// fetched for the zero fill and written back later; one per thread stays in the cache
/// (docs/benchmarks-history.md).
#[derive(Debug, Default)]
struct StepSystem {
    /// `A`, rows [`system_stride`] apart, the padding columns zero (what [`lu_factor_padded`]
    /// factors), then its factors.
    a: Vec<f64>,
    /// The factorization's row pivots, `[nv]`.
    pivots: Vec<usize>,
    /// The factorization's copy of its pivot rows, `[2 stride]`.
    pivot_row: Vec<f64>,
    /// Each muscle's Jacobian row times its weight `w = h dT/dv + h^2 dT/dl` in `J^T W J`,
    /// `[n_muscles * nv]` as the rows: written only within each muscle's reach, where the pair
    /// blocks read it. The products `w J[m][k]` are those the blocks' sums take; formed once per
    /// muscle instead of once per pair of blocks that the muscle is in.
    weighted_rows: Vec<f64>,
}

impl StepSystem {
    /// Sized for a model with `nv` velocities and `nm` muscles.
    fn fit(&mut self, nv: usize, nm: usize) {
        let stride = system_stride(nv);
        self.a.resize(nv * stride, 0.0);
        self.pivots.resize(nv, 0);
        self.pivot_row.resize(2 * stride, 0.0);
        self.weighted_rows.resize(nm * nv, 0.0);
    }
}

thread_local! {
    /// This thread's [`StepSystem`] (each step borrows it for its assembly and solve).
    static STEP_SYSTEM: std::cell::RefCell<StepSystem> = std::cell::RefCell::new(StepSystem::default());
}

/// Assemble the step's linear system `A du = b` into `data.system` (`nv x nv`, row-major) and
/// `data.rhs` (the activations must already be advanced), as the step assembles it (FDAT's
/// linearization). `data.velocity` holds u0 afterwards.
pub fn assemble(model: &Model, params: &SimParams, data: &mut Data) {
    let nv = model.nv();
    let stride = system_stride(nv);
    STEP_SYSTEM.with_borrow_mut(|sys| {
        sys.fit(nv, model.num_muscles());
        assemble_system(model, params, data, sys);
        for (dst, src) in data
            .system
            .chunks_exact_mut(nv)
            .zip(sys.a.chunks_exact(stride))
        {
            dst.copy_from_slice(&src[..nv]);
        }
    });
}

/// [`assemble`] into `sys` (the matrix padded, [`system_stride`]).
#[inline(never)]
fn assemble_system(model: &Model, params: &SimParams, data: &mut Data, sys: &mut StepSystem) {
    let h = params.timestep;
    let mut u0 = std::mem::take(&mut data.velocity);
    gather_velocity(model, data, &mut u0);
    let a = &mut sys.a;
    let mut q = std::mem::take(&mut data.force);
    let mut rhs = std::mem::take(&mut data.rhs);
    a.iter_mut().for_each(|x| *x = 0.0);
    q.iter_mut().for_each(|x| *x = 0.0);
    rhs.iter_mut().for_each(|x| *x = 0.0);
    // Each spring's frames and deflection once, for its force, damping and stiffness.
    for (s, st) in data.spring_states.iter_mut().enumerate() {
        *st = SpringState::new(model, &data.poses, SpringId(s));
    }

    assemble_mass(model, data, a);
    add_explicit_forces(model, data, &mut q);
    assemble_spring_damping(model, h, data, &u0, a, &mut q);
    assemble_elastic_stiffness(model, params, data, &u0, a, &mut rhs);
    assemble_muscles(model, h, data, &mut sys.weighted_rows, a, &mut q, &mut rhs);

    for (r, qv) in rhs.iter_mut().zip(q.iter()) {
        *r += h * qv;
    }
    data.force = q;
    data.rhs = rhs;
    data.velocity = u0;
}

/// Row stride of the step's system matrix (`nv` rounded up to a multiple of four, for the LU's
/// aligned row updates): every assembly function indexes `A` with it.
#[inline(always)]
pub(crate) fn system_stride(nv: usize) -> usize {
    padded_stride(nv)
}

/// Mass matrix: `A += M` (mass on the linear block, world inertia on the angular block).
#[inline(never)]
fn assemble_mass(model: &Model, data: &Data, a: &mut [f64]) {
    let sa = system_stride(model.nv());
    for (k, b) in model.dynamic.iter().enumerate() {
        let m = model.bodies.mass[b.0];
        let iw = world_inertia(model, &data.poses, *b);
        for i in 0..3 {
            a[(6 * k + i) * sa + 6 * k + i] = m;
            for j in 0..3 {
                a[(6 * k + 3 + i) * sa + 6 * k + 3 + j] = iw[(i, j)];
            }
        }
    }
}

/// Explicit forces: gravity, loads, gyroscopic, spring elasticity.
#[inline(never)]
fn add_explicit_forces(model: &Model, data: &Data, q: &mut [f64]) {
    add_gravity(model, q);
    add_loads(model, &data.poses, None, q);
    add_gyroscopic(model, &data.poses, &data.angular_velocity, q);
    for (s, st) in data.spring_states.iter().enumerate() {
        add_spring_elastic_at(model, &data.poses, SpringId(s), st, q);
    }
}

avx_dispatch! {
    /// Spring damping: Q += -S^T W S u0, A += h S^T W S. The twist rows are non-zero only on the
    /// blocks of the spring's two bodies.
    ///
    /// For springs between dynamic (or fixed) bodies, S is `sign [I, -[r]x; 0, I]` on each end's
    /// block (r from the end's centre of mass to the child attachment; sign + for the child, - for
    /// the parent), so the products are formed by 3 x 3 blocks; springs on a kinematic body take
    /// the general twist rows of [`spring_twist_rows`].
    #[inline(never)]
    fn assemble_spring_damping via assemble_spring_damping_avx => assemble_spring_damping_inline(
        model: &Model,
        h: f64,
        data: &Data,
        u0: &[f64],
        a: &mut [f64],
        q: &mut [f64],
    )
}

#[inline(always)]
fn assemble_spring_damping_inline(
    model: &Model,
    h: f64,
    data: &Data,
    u0: &[f64],
    a: &mut [f64],
    q: &mut [f64],
) {
    if !analytic_stiffness_applies(model) {
        return assemble_spring_damping_rows(model, h, data, u0, a, q);
    }
    let sa = system_stride(model.nv());
    let sp = &model.springs;
    for s in 0..sp.name.len() {
        let (sid, st) = (SpringId(s), &data.spring_states[s]);
        let oc = st.child_origin;
        let (ct, cr) = spring_damping_world_at(model, sid, st);
        // (dof offset, sign, r) of each dynamic end.
        let mut ends = [(0usize, 0.0f64, Vector3::zeros()); 2];
        let mut ne = 0;
        for (b, sign) in [(sp.child[s], 1.0), (sp.parent[s], -1.0)] {
            if let Some(k) = model.bodies.dof_index[b.0] {
                ends[ne] = (
                    6 * k,
                    sign,
                    oc - data.poses[b.0].point(&model.bodies.com[b.0]),
                );
                ne += 1;
            }
        }
        let ends = &ends[..ne];
        // Relative twist at the attachment, then W times it.
        let mut lin = Vector3::zeros();
        let mut ang = Vector3::zeros();
        for &(o, sign, r) in ends {
            let v = Vector3::new(u0[o], u0[o + 1], u0[o + 2]);
            let w = Vector3::new(u0[o + 3], u0[o + 4], u0[o + 5]);
            lin += (v + w.cross(&r)) * sign;
            ang += w * sign;
        }
        let (wl, wa) = (ct * lin, cr * ang);
        for &(o, sign, r) in ends {
            let ql = wl * sign;
            let qa = (r.cross(&wl) + wa) * sign;
            for i in 0..3 {
                q[o + i] -= ql[i];
                q[o + 3 + i] -= qa[i];
            }
        }
        // Products with the ends' skew matrices as cross products (`skew_mul`, `mul_skew`: the
        // same values).
        for &(o1, s1, r1) in ends {
            for &(o2, s2, r2) in ends {
                let g = h * s1 * s2;
                let ct_x2 = mul_skew(&ct, &r2);
                let blocks = [
                    (0, 0, ct),
                    (0, 3, -ct_x2),
                    (3, 0, skew_mul(&r1, &ct)),
                    (3, 3, cr - skew_mul(&r1, &ct_x2)),
                ];
                for (bi, bj, m) in blocks {
                    for i in 0..3 {
                        let start = (o1 + bi + i) * sa + o2 + bj;
                        let row: &mut [f64; 3] =
                            (&mut a[start..start + 3]).try_into().expect("three");
                        for j in 0..3 {
                            row[j] += g * m[(i, j)];
                        }
                    }
                }
            }
        }
    }
}

/// [`assemble_spring_damping`] through the general twist rows (springs on kinematic bodies).
fn assemble_spring_damping_rows(
    model: &Model,
    h: f64,
    data: &Data,
    u0: &[f64],
    a: &mut [f64],
    q: &mut [f64],
) {
    let nv = model.nv();
    let sa = system_stride(nv);
    let mut rows: [Vec<f64>; 6] = std::array::from_fn(|_| vec![0.0; nv]);
    let mut dofs = [0usize; 12];
    for s in 0..model.springs.name.len() {
        let sid = SpringId(s);
        spring_twist_rows(model, &data.poses, sid, &mut rows);
        let (ct, cr) = spring_damping_world_at(model, sid, &data.spring_states[s]);
        let mut nd_s = 0;
        for b in [model.springs.parent[s], model.springs.child[s]] {
            if let Some(k) = model.bodies.dof_index[b.0] {
                for j in 0..6 {
                    dofs[nd_s] = 6 * k + j;
                    nd_s += 1;
                }
            }
        }
        let dofs = &dofs[..nd_s];
        let twist: [f64; 6] =
            std::array::from_fn(|j| dofs.iter().map(|&c| rows[j][c] * u0[c]).sum());
        // W S for the six twist components, on the spring's dofs.
        let mut ws = [[0.0f64; 12]; 6];
        let mut wt = [0.0f64; 6];
        for (blk, c) in [(0usize, &ct), (3usize, &cr)] {
            for i in 0..3 {
                for j in 0..3 {
                    let w = c[(i, j)];
                    wt[blk + i] += w * twist[blk + j];
                    for (n, &col) in dofs.iter().enumerate() {
                        ws[blk + i][n] += w * rows[blk + j][col];
                    }
                }
            }
        }
        for &r in dofs.iter() {
            let mut qr = 0.0;
            for i in 0..6 {
                qr += rows[i][r] * wt[i];
            }
            q[r] -= qr;
            for (n2, &col) in dofs.iter().enumerate() {
                let mut acc = 0.0;
                for i in 0..6 {
                    acc += rows[i][r] * ws[i][n2];
                }
                a[r * sa + col] += h * acc;
            }
        }
    }
}

avx_dispatch! {
    /// Position stiffness K of springs and body-fixed loads: A -= h^2 K, rhs += h^2 K u0. Analytic
    /// ([`spring_stiffness`], [`load_stiffness`]) unless a spring or load acts on a kinematic body;
    /// then by forward differences of the elastic forces.
    #[inline(never)]
    fn assemble_elastic_stiffness via assemble_elastic_stiffness_avx => assemble_elastic_stiffness_inline(
        model: &Model,
        params: &SimParams,
        data: &mut Data,
        u0: &[f64],
        a: &mut [f64],
        rhs: &mut [f64],
    )
}

#[inline(always)]
fn assemble_elastic_stiffness_inline(
    model: &Model,
    params: &SimParams,
    data: &mut Data,
    u0: &[f64],
    a: &mut [f64],
    rhs: &mut [f64],
) {
    if !analytic_stiffness_applies(model) {
        return assemble_elastic_stiffness_fd(model, params, data, u0, a, rhs);
    }
    let h2 = params.timestep * params.timestep;
    let sa = system_stride(model.nv());
    let mut add_block = |rk: usize, ck: usize, k: &Rows6| {
        let uc: &[f64; 6] = u0[6 * ck..6 * ck + 6].try_into().expect("six");
        for (i, krow) in k.iter().enumerate() {
            let r = 6 * rk + i;
            let hk: [f64; 6] = std::array::from_fn(|j| h2 * krow[j]);
            let arow: &mut [f64; 6] = (&mut a[r * sa + 6 * ck..r * sa + 6 * ck + 6])
                .try_into()
                .expect("six");
            let mut acc = 0.0;
            for j in 0..6 {
                arow[j] -= hk[j];
                acc += hk[j] * uc[j];
            }
            rhs[r] += acc;
        }
    };
    let sp = &model.springs;
    for s in 0..sp.name.len() {
        let k = spring_stiffness_rows_at(model, &data.poses, SpringId(s), &data.spring_states[s]);
        let ends = [sp.child[s], sp.parent[s]].map(|b| model.bodies.dof_index[b.0]);
        for (ri, rk) in ends.iter().enumerate() {
            for (ci, ck) in ends.iter().enumerate() {
                if let (Some(rk), Some(ck)) = (rk, ck) {
                    add_block(*rk, *ck, &k[ri][ci]);
                }
            }
        }
    }
    for l in 0..model.loads.len() {
        if let Some(kb) = model.bodies.dof_index[model.loads[l].body.0] {
            let k = load_stiffness(model, &data.poses, l);
            add_block(
                kb,
                kb,
                &std::array::from_fn(|i| std::array::from_fn(|j| k[(i, j)])),
            );
        }
    }
}

/// [`assemble_elastic_stiffness`] by forward differences (step [`SimParams::fd_step`]) of the
/// elastic forces, for models whose springs or loads act on kinematic bodies.
fn assemble_elastic_stiffness_fd(
    model: &Model,
    params: &SimParams,
    data: &mut Data,
    u0: &[f64],
    a: &mut [f64],
    rhs: &mut [f64],
) {
    let h = params.timestep;
    let nv = model.nv();
    let sa = system_stride(nv);
    let delta = params.fd_step;
    let mut base = vec![0.0; nv];
    let mut plus = vec![0.0; nv];
    data.fd_poses.copy_from_slice(&data.poses);
    for k in 0..model.num_dynamic() {
        let body = model.dynamic[k];
        elastic_forces_on(model, &data.fd_poses, body, &mut base);
        let saved = data.fd_poses[body.0];
        let com = saved.point(&model.bodies.com[body.0]);
        for j in 0..6 {
            let e = Vector3::ith(j % 3, delta);
            data.fd_poses[body.0] = if j < 3 {
                Pose::new(saved.position + e, saved.rotation)
            } else {
                let r = UnitQuaternion::from_scaled_axis(e);
                Pose::new(com + r * (saved.position - com), r * saved.rotation)
            };
            elastic_forces_on(model, &data.fd_poses, body, &mut plus);
            let col = 6 * k + j;
            let uc = u0[col];
            for r in 0..nv {
                let kij = (plus[r] - base[r]) / delta;
                if kij != 0.0 {
                    a[r * sa + col] -= h * h * kij;
                    rhs[r] += h * h * kij * uc;
                }
            }
        }
        data.fd_poses[body.0] = saved;
    }
}

/// Muscles: Q += -T J^T; A += (h dT/dv + h^2 dT/dl) J^T J; rhs += -h^2 dT/dl ldot0 J^T.
///
/// Each muscle's row is non-zero only on the blocks of the bodies its path touches (one for most
/// muscles: the sacrum is fixed). `J^T W J` is formed by 6 x 6 blocks: for each pair of blocks
/// (bi <= bj), the sum over the muscles that can reach both ([`MusclePairs`]) of `w ri rj^T`, accumulated in
/// registers in muscle order and added to A once (above the diagonal, and mirrored below it).
#[inline(never)]
fn assemble_muscles(
    model: &Model,
    h: f64,
    data: &Data,
    weighted_rows: &mut [f64],
    a: &mut [f64],
    q: &mut [f64],
    rhs: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        unsafe { assemble_muscles_avx(model, h, data, weighted_rows, a, q, rhs) };
        return;
    }
    assemble_muscles_inline(model, h, data, weighted_rows, a, q, rhs, pair_block);
}

/// [`assemble_muscles`] built for AVX: the same separate multiplies and adds, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn assemble_muscles_avx(
    model: &Model,
    h: f64,
    data: &Data,
    weighted_rows: &mut [f64],
    a: &mut [f64],
    q: &mut [f64],
    rhs: &mut [f64],
) {
    // SAFETY (of the closure): this function only runs where the CPU has AVX.
    let kernel = |j: &[f64], wj: &[f64], nv, list: &[usize], oi, oj| unsafe {
        pair_block_avx(j, wj, nv, list, oi, oj)
    };
    assemble_muscles_inline(model, h, data, weighted_rows, a, q, rhs, kernel);
}

/// The muscles of each pair of blocks their rows can touch ([`crate::path::reach_mask`]), for
/// [`assemble_muscles`]; built once per model. A block a muscle can reach but does not touch at
/// the current posture is zero in its row and adds nothing.
#[derive(Debug, Clone, Default)]
pub(crate) struct MusclePairs {
    /// Dynamic bodies.
    nd: usize,
    /// Pair (bi, bj), bi <= bj, has its muscles in `muscles[start[bi nd + bj]..start[bi nd + bj + 1]]`.
    start: Vec<usize>,
    /// Muscle indices, ascending within each pair.
    muscles: Vec<usize>,
}

impl MusclePairs {
    /// The lists for `model`, whose muscles reach the blocks `masks` ([`crate::path::reach_mask`]).
    pub(crate) fn new(model: &Model, masks: &[u64]) -> Self {
        let nd = model.num_dynamic();
        let mut start = vec![0; nd * nd + 1];
        let mut muscles = Vec::new();
        for bi in 0..nd {
            for bj in 0..nd {
                if bj >= bi {
                    let both = (1u64 << bi) | (1u64 << bj);
                    muscles.extend((0..masks.len()).filter(|&m| masks[m] & both == both));
                }
                start[bi * nd + bj + 1] = muscles.len();
            }
        }
        Self { nd, start, muscles }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn assemble_muscles_inline(
    model: &Model,
    h: f64,
    data: &Data,
    weighted_rows: &mut [f64],
    a: &mut [f64],
    q: &mut [f64],
    rhs: &mut [f64],
    pair_block: impl Fn(&[f64], &[f64], usize, &[usize], usize, usize) -> [[f64; 6]; 6],
) {
    let nv = model.nv();
    let pairs = &data.layout.muscle_pairs;
    // The per-muscle arrays walked in step (no index checks in the loop).
    let muscles = (data.muscle_velocity.iter())
        .zip(&data.activation)
        .zip(&data.muscle_parts)
        .zip(&data.touched)
        .zip(data.length_jacobian.chunks_exact(nv))
        .zip(weighted_rows.chunks_exact_mut(nv))
        .zip(data.layout.reach.iter());
    let row_lines = &data.layout.row_lines;
    for (m, ((((((&v, &act), parts), &mask), row), weighted), &reach)) in muscles.enumerate() {
        // The rows come from the last step's forward stage: among many simulations stepped in
        // turn they have left the caches since (crate::warm).
        if let Some(at) = row_lines.get(m + crate::warm::AHEAD) {
            let start = (m + crate::warm::AHEAD) * nv;
            crate::warm::row_lines(&data.length_jacobian, start, at);
        }
        let (t, t_l, t_v) = (parts.force(act), parts.force_dl(act), parts.force_dv(act));
        let weight = h * t_v + h * h * t_l;
        let extra = -h * h * t_l * v;
        // Each block the muscle can reach: its weighted row there, and where the row touches
        // the block, its force and the right-hand side's term.
        let mut mr = reach;
        while mr != 0 {
            let bit = mr & mr.wrapping_neg();
            let b = 6 * mr.trailing_zeros() as usize;
            let ri = block6(row, b);
            let dst: &mut [f64; 6] = (&mut weighted[b..b + 6]).try_into().expect("six");
            for k in 0..6 {
                dst[k] = weight * ri[k];
            }
            if mask & bit != 0 {
                let qs: &mut [f64; 6] = (&mut q[b..b + 6]).try_into().expect("six");
                let rs: &mut [f64; 6] = (&mut rhs[b..b + 6]).try_into().expect("six");
                for k in 0..6 {
                    qs[k] -= t * ri[k];
                    rs[k] += extra * ri[k];
                }
            }
            mr &= mr - 1;
        }
    }
    let nd = pairs.nd;
    let sa = system_stride(nv);
    for bi in 0..nd {
        for bj in bi..nd {
            let p = bi * nd + bj;
            let list = &pairs.muscles[pairs.start[p]..pairs.start[p + 1]];
            if list.is_empty() {
                continue;
            }
            let (oi, oj) = (6 * bi, 6 * bj);
            let acc = pair_block(&data.length_jacobian, weighted_rows, nv, list, oi, oj);
            if bi == bj {
                // The upper triangle, mirrored: the block stays exactly symmetric.
                for k in 0..6 {
                    let row = row6(a, sa, oi + k, oi);
                    for l in 0..6 {
                        row[l] += if l >= k { acc[k][l] } else { acc[l][k] };
                    }
                }
            } else {
                for k in 0..6 {
                    let row = row6(a, sa, oi + k, oj);
                    for l in 0..6 {
                        row[l] += acc[k][l];
                    }
                }
                for l in 0..6 {
                    let row = row6(a, sa, oj + l, oi);
                    for k in 0..6 {
                        row[k] += acc[k][l];
                    }
                }
            }
        }
    }
}

/// Entries `c..c + 6` of row `r` of the row-major matrix `a` whose rows are `stride` apart.
#[inline(always)]
fn row6(a: &mut [f64], stride: usize, r: usize, c: usize) -> &mut [f64; 6] {
    (&mut a[r * stride + c..r * stride + c + 6])
        .try_into()
        .expect("six")
}

/// The 6 x 6 block `sum over m in list of (w_m ri) rj^T` of the muscles' `J^T W J`, with `ri`
/// and `rj` the entries `oi..oi + 6` and `oj..oj + 6` of muscle m's row of the `nv`-column
/// Jacobian `jac`, in list order, and `w_m ri` those of its weighted row in `wjac` (rows laid out
/// as `jac`'s). A diagonal block (`oi == oj`) is symmetric: only its upper triangle (`l >= k`)
/// is formed, the rest is left zero.
fn pair_block(
    jac: &[f64],
    wjac: &[f64],
    nv: usize,
    list: &[usize],
    oi: usize,
    oj: usize,
) -> [[f64; 6]; 6] {
    let mut acc = [[0.0f64; 6]; 6];
    for &m in list {
        let row = &jac[m * nv..(m + 1) * nv];
        let wri: &[f64; 6] = wjac[m * nv + oi..m * nv + oi + 6].try_into().expect("six");
        let rj: &[f64; 6] = row[oj..oj + 6].try_into().expect("six");
        for k in 0..6 {
            let wk = wri[k];
            let first = if oi == oj { k } else { 0 };
            for l in first..6 {
                acc[k][l] += wk * rj[l];
            }
        }
    }
    acc
}

/// [`pair_block`] with AVX registers holding the block (four and two columns per row): the same
/// multiplies and adds in the same order, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn pair_block_avx(
    jac: &[f64],
    wjac: &[f64],
    nv: usize,
    list: &[usize],
    oi: usize,
    oj: usize,
) -> [[f64; 6]; 6] {
    use std::arch::x86_64::*;
    let rows = jac.len().min(wjac.len()) / nv;
    assert!(oi + 6 <= nv && oj + 6 <= nv);
    if oi == oj {
        return diagonal_block_avx(jac, wjac, nv, list, oi);
    }
    let mut lo = [_mm256_setzero_pd(); 6];
    let mut hi = [_mm_setzero_pd(); 6];
    for &m in list {
        assert!(m < rows);
        // SAFETY: m < rows, so entries m nv + oi .. m nv + oi + 6 (and oj) lie within jac and
        // wjac.
        let wri = wjac.as_ptr().add(m * nv + oi);
        let rj = jac.as_ptr().add(m * nv + oj);
        let (rl, rh) = (_mm256_loadu_pd(rj), _mm_loadu_pd(rj.add(4)));
        for k in 0..6 {
            let b = _mm256_broadcast_sd(&*wri.add(k));
            lo[k] = _mm256_add_pd(lo[k], _mm256_mul_pd(b, rl));
            hi[k] = _mm_add_pd(hi[k], _mm_mul_pd(_mm256_castpd256_pd128(b), rh));
        }
    }
    let mut acc = [[0.0f64; 6]; 6];
    for k in 0..6 {
        // SAFETY: each row of acc has six slots.
        _mm256_storeu_pd(acc[k].as_mut_ptr(), lo[k]);
        _mm_storeu_pd(acc[k][4..].as_mut_ptr(), hi[k]);
    }
    acc
}

/// The upper triangle of a diagonal block of [`pair_block_avx`] (`oi == oj`): rows 0 and 1 by
/// columns 0..4 and 4..6, rows 2 and 3 by columns 2..6, rows 4 and 5 by columns 4..6; each entry
/// is the same sum as [`pair_block`]'s, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn diagonal_block_avx(
    jac: &[f64],
    wjac: &[f64],
    nv: usize,
    list: &[usize],
    o: usize,
) -> [[f64; 6]; 6] {
    use std::arch::x86_64::*;
    let rows = jac.len().min(wjac.len()) / nv;
    assert!(o + 6 <= nv);
    let mut full = [_mm256_setzero_pd(); 2];
    let mut tail = [_mm_setzero_pd(); 2];
    let mut mid = [_mm256_setzero_pd(); 2];
    let mut end = [_mm_setzero_pd(); 2];
    for &m in list {
        assert!(m < rows);
        // SAFETY: m < rows, so entries m nv + o .. m nv + o + 6 lie within jac and wjac.
        let r = jac.as_ptr().add(m * nv + o);
        let wr = wjac.as_ptr().add(m * nv + o);
        let (c03, c25, c45) = (
            _mm256_loadu_pd(r),
            _mm256_loadu_pd(r.add(2)),
            _mm_loadu_pd(r.add(4)),
        );
        for k in 0..2 {
            let b = _mm256_broadcast_sd(&*wr.add(k));
            full[k] = _mm256_add_pd(full[k], _mm256_mul_pd(b, c03));
            tail[k] = _mm_add_pd(tail[k], _mm_mul_pd(_mm256_castpd256_pd128(b), c45));
        }
        for k in 0..2 {
            let b = _mm256_broadcast_sd(&*wr.add(2 + k));
            mid[k] = _mm256_add_pd(mid[k], _mm256_mul_pd(b, c25));
        }
        for k in 0..2 {
            let b = _mm_loaddup_pd(wr.add(4 + k));
            end[k] = _mm_add_pd(end[k], _mm_mul_pd(b, c45));
        }
    }
    let mut acc = [[0.0f64; 6]; 6];
    for k in 0..2 {
        // SAFETY: each row of acc has six slots; the stores cover 0..4 and 4..6 (rows 0, 1),
        // 2..6 (rows 2, 3) and 4..6 (rows 4, 5).
        _mm256_storeu_pd(acc[k].as_mut_ptr(), full[k]);
        _mm_storeu_pd(acc[k][4..].as_mut_ptr(), tail[k]);
        _mm256_storeu_pd(acc[2 + k][2..].as_mut_ptr(), mid[k]);
        _mm_storeu_pd(acc[4 + k][4..].as_mut_ptr(), end[k]);
    }
    acc
}

/// Entries `b..b + 6` of `row`.
#[inline(always)]
pub(crate) fn block6(row: &[f64], b: usize) -> [f64; 6] {
    let mut out = [0.0; 6];
    out.copy_from_slice(&row[b..b + 6]);
    out
}

/// Position-dependent forces that involve `body`: the springs attached to it and the loads on it.
fn elastic_forces_on(model: &Model, poses: &[Pose], body: BodyId, q: &mut [f64]) {
    q.iter_mut().for_each(|x| *x = 0.0);
    let sp = &model.springs;
    for s in 0..sp.name.len() {
        if sp.parent[s] == body || sp.child[s] == body {
            add_spring_elastic(model, poses, SpringId(s), q);
        }
    }
    add_loads(model, poses, Some(body), q);
}

/// Apply new generalized velocities `u1` and advance the poses by one step.
pub fn integrate(model: &Model, params: &SimParams, data: &mut Data, u1: &[f64]) {
    let h = params.timestep;
    for (k, b) in model.dynamic.iter().enumerate() {
        let v = Vector3::new(u1[6 * k], u1[6 * k + 1], u1[6 * k + 2]);
        let w = Vector3::new(u1[6 * k + 3], u1[6 * k + 4], u1[6 * k + 5]);
        let pose = data.poses[b.0];
        let com = pose.point(&model.bodies.com[b.0]) + v * h;
        let mut rot = UnitQuaternion::from_scaled_axis(w * h) * pose.rotation;
        rot.renormalize();
        let origin = com - rot * model.bodies.com[b.0];
        data.poses[b.0] = Pose::new(origin, rot);
        data.com_velocity[k] = v;
        data.angular_velocity[k] = w;
    }
}

/// Check the state for divergence: the bodies' state ([`check_state`]), then the muscle forces.
pub fn check_divergence(model: &Model, params: &SimParams, data: &Data) -> Option<Divergence> {
    check_state(model, params, data).or_else(|| check_muscle_forces(data))
}

/// Non-finite muscle forces (from [`crate::forward`]) as a divergence.
pub fn check_muscle_forces(data: &Data) -> Option<Divergence> {
    (!crate::linalg::all_finite(&data.muscle_force)).then_some(Divergence::NonFinite)
}

/// Check the bodies' poses and velocities for divergence: non-finite values, a speed over
/// `params.divergence_speed`, or a body further than `params.divergence_distance` from its
/// reference position.
pub fn check_state(model: &Model, params: &SimParams, data: &Data) -> Option<Divergence> {
    for (k, b) in model.dynamic.iter().enumerate() {
        let p = &data.poses[b.0];
        let (v, w) = (data.com_velocity[k], data.angular_velocity[k]);
        let finite = p
            .position
            .iter()
            .chain(p.rotation.coords.iter())
            .chain(v.iter())
            .chain(w.iter())
            .all(|x| x.is_finite());
        if !finite {
            return Some(Divergence::NonFinite);
        }
        if v.norm() > params.divergence_speed || w.norm() > params.divergence_speed {
            return Some(Divergence::Speed);
        }
        if (p.position - model.bodies.ref_position[b.0]).norm() > params.divergence_distance {
            return Some(Divergence::Distance);
        }
    }
    None
}

/// Advance the simulation by one step with the given excitations (one per muscle, clipped to
/// [0, 1]). A diverged simulation is left as it is and reported; reset it to go on.
pub fn step(
    model: &Model,
    params: &SimParams,
    data: &mut Data,
    excitation: &[f64],
) -> Result<StepReport, StepError> {
    let clipped = check_excitation(excitation, model.num_muscles())?;
    if data.divergence.is_some() {
        return Ok(StepReport {
            clipped: 0,
            divergence: data.divergence,
        });
    }
    for (d, e) in data.excitation.iter_mut().zip(excitation) {
        *d = e.clamp(0.0, 1.0);
    }
    Ok(StepReport {
        clipped,
        divergence: step_in_range(model, params, data),
    })
}

/// One step with the excitations already in `data.excitation`, checked and in [0, 1] (what
/// [`step`] does after its check; the environment checks and clips actions itself and calls
/// this). Returns the divergence, if the simulation is now diverged; a diverged simulation is
/// left as it is.
pub fn step_in_range(model: &Model, params: &SimParams, data: &mut Data) -> Option<Divergence> {
    if data.divergence.is_some() {
        return data.divergence;
    }
    if step_dynamics(model, params, data) {
        finish_step(model, data);
    }
    data.divergence
}

/// [`step_in_range`] less the muscles' forward stage of the new state
/// ([`crate::forward::forward_muscles`]: their paths, lengths, speeds, length Jacobians and forces,
/// most of a step's time), which [`finish_step`] does. Until then those arrays hold the state
/// before the step, and the returned divergence is that of the bodies' state alone
/// ([`check_state`]); [`finish_step`] adds the muscle forces' check. It must run before anything
/// reads those arrays, and before the next step (which assembles from them): the two together
/// give the bits of [`step_in_range`]. A server does the second part between requests, while the
/// client works (`sim::env::Env::step_deferred`).
pub fn step_in_range_deferred(
    model: &Model,
    params: &SimParams,
    data: &mut Data,
) -> Option<Divergence> {
    if data.divergence.is_some() {
        return data.divergence;
    }
    step_dynamics(model, params, data);
    data.divergence
}

/// The second part of a step begun by [`step_in_range_deferred`]: the muscles' forward stage of
/// the new state, then the muscle forces' divergence check (when the state had none).
pub fn finish_step(model: &Model, data: &mut Data) -> Option<Divergence> {
    crate::forward::forward_muscles(model, data);
    if data.divergence.is_none() {
        data.divergence = check_muscle_forces(data);
    }
    data.divergence
}

/// A step begun with the muscles' forward stage of the state before it still to do: that stage
/// ([`finish_step`]'s work) and then [`step_in_range_deferred`]'s, with the stage's arrays
/// (lengths, speeds, forces and their parts, length Jacobian rows, touched masks) in scratch of
/// the stepping thread instead of in `data`. Among many simulations stepped in turn (a server's
/// batch), `data`'s own copy of those arrays (67 kB for the spine) would be out of the cache:
/// each line fetched before the stage writes it, and again when the assembly reads it. The
/// thread's copy stays in cache from one simulation to the next (docs/benchmarks.md).
///
/// `data`'s own muscle arrays are left as they were: of an earlier state, and the stage of the
/// new one is still to do, as after [`step_in_range_deferred`] (the caller keeps track, as
/// `sim::env::Env` does; [`finish_step`] brings them up to date). The state is the bits of
/// [`finish_step`] then [`step_in_range_deferred`]. Returns false when the step was not taken:
/// the simulation had diverged, or the stage's muscle forces are not finite (the divergence is
/// then set).
pub fn step_in_range_fused(model: &Model, params: &SimParams, data: &mut Data) -> bool {
    if data.divergence.is_some() {
        return false;
    }
    // Out of the thread-local while it is lent to `data`: a panic in between leaves `data` with
    // arrays laid out for it, and the thread makes new ones at its next step.
    let mut scratch = STEP_MUSCLES.take().unwrap_or_default();
    scratch.fit(data);
    scratch.exchange(data);
    finish_step(model, data);
    let stepped = data.divergence.is_none();
    if stepped {
        step_dynamics(model, params, data);
    }
    scratch.exchange(data);
    STEP_MUSCLES.set(Some(scratch));
    stepped
}

/// The muscles' forward-stage arrays of [`step_in_range_fused`], scratch of the stepping thread,
/// laid out for the simulations of one [`crate::layout::Layout`] (the last it served).
#[derive(Debug, Default)]
struct StepMuscles {
    /// The layout the arrays are sized and zeroed for.
    layout: Option<Arc<Layout>>,
    length: Vec<f64>,
    velocity: Vec<f64>,
    force: Vec<f64>,
    parts: Vec<crate::muscle::TendonParts>,
    length_jacobian: Vec<f64>,
    touched: Vec<u64>,
}

impl StepMuscles {
    /// Ready for `data`'s layout. The stage writes each Jacobian row only within the muscle's
    /// reach (the rest stays zero), so for another layout the rows start from zero.
    fn fit(&mut self, data: &Data) {
        if self
            .layout
            .as_ref()
            .is_some_and(|l| Arc::ptr_eq(l, &data.layout))
        {
            return;
        }
        fn zeroed<T: Clone + Default>(v: &mut Vec<T>, n: usize) {
            v.clear();
            v.resize(n, T::default());
        }
        zeroed(&mut self.length, data.muscle_length.len());
        zeroed(&mut self.velocity, data.muscle_velocity.len());
        zeroed(&mut self.force, data.muscle_force.len());
        zeroed(&mut self.parts, data.muscle_parts.len());
        zeroed(&mut self.length_jacobian, data.length_jacobian.len());
        zeroed(&mut self.touched, data.touched.len());
        self.layout = Some(Arc::clone(&data.layout));
    }

    /// These arrays for `data`'s (which takes these, this takes its own), each a swap of two
    /// vectors.
    fn exchange(&mut self, data: &mut Data) {
        std::mem::swap(&mut self.length, &mut data.muscle_length);
        std::mem::swap(&mut self.velocity, &mut data.muscle_velocity);
        std::mem::swap(&mut self.force, &mut data.muscle_force);
        std::mem::swap(&mut self.parts, &mut data.muscle_parts);
        std::mem::swap(&mut self.length_jacobian, &mut data.length_jacobian);
        std::mem::swap(&mut self.touched, &mut data.touched);
    }
}

thread_local! {
    /// This thread's [`StepMuscles`] (taken by [`step_in_range_fused`] while it runs).
    static STEP_MUSCLES: std::cell::Cell<Option<StepMuscles>> = const { std::cell::Cell::new(None) };
}

/// The step up to the muscles' forward stage: activation, the linear system and its solve, the
/// new state, the kinematic bodies placed, the clock, and the state's divergence check. False
/// when the system was singular (the state is then unchanged and the simulation diverged).
fn step_dynamics(model: &Model, params: &SimParams, data: &mut Data) -> bool {
    advance_activation(model, params, data);
    let nv = model.nv();
    let solved = STEP_SYSTEM.with_borrow_mut(|sys| {
        sys.fit(nv, model.num_muscles());
        assemble_system(model, params, data, sys);
        let stride = system_stride(nv);
        let StepSystem {
            a,
            pivots,
            pivot_row,
            ..
        } = sys;
        let ok = lu_factor_padded(a, nv, stride, pivots, pivot_row);
        if ok {
            lu_solve_padded(a, nv, stride, pivots, &mut data.rhs);
        }
        ok
    });
    if !solved {
        data.divergence = Some(Divergence::Singular);
        return false;
    }
    let mut u1 = std::mem::take(&mut data.rhs);
    for (x, u) in u1.iter_mut().zip(data.velocity.iter()) {
        *x += u;
    }
    integrate(model, params, data, &u1);
    data.rhs = u1;
    data.update_kinematic_bodies(model);
    data.time += params.timestep;
    data.steps += 1;
    data.divergence = check_state(model, params, data);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stages built for AVX give the bits of their portable builds (the same source), at
    /// bent postures: the springs' damping and stiffness, and the solve of the factored system.
    #[test]
    fn avx_builds_of_the_stages_are_bit_identical_to_the_portable_ones() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let (nm, nv, h) = (model.num_muscles(), model.nv(), params.timestep);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for s in 0..30 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 31 + s * 7) % 19) as f64 / 18.0)
                .collect();
            step(&model, &params, &mut data, &e).expect("step");
            if s % 10 != 9 {
                continue;
            }
            for st in data.spring_states.iter_mut().enumerate() {
                *st.1 = SpringState::new(&model, &data.poses, SpringId(st.0));
            }
            let mut u0 = vec![0.0; nv];
            gather_velocity(&model, &data, &mut u0);
            let zeros = || (vec![0.0; nv * system_stride(nv)], vec![0.0; nv]);
            let ((mut a1, mut q1), (mut a2, mut q2)) = (zeros(), zeros());
            assemble_spring_damping(&model, h, &data, &u0, &mut a1, &mut q1);
            assemble_spring_damping_inline(&model, h, &data, &u0, &mut a2, &mut q2);
            assert_eq!((bits(&a1), bits(&q1)), (bits(&a2), bits(&q2)), "damping");
            let ((mut a1, mut r1), (mut a2, mut r2)) = (zeros(), zeros());
            assemble_elastic_stiffness(&model, &params, &mut data, &u0, &mut a1, &mut r1);
            assemble_elastic_stiffness_inline(&model, &params, &mut data, &u0, &mut a2, &mut r2);
            assert_eq!((bits(&a1), bits(&r1)), (bits(&a2), bits(&r2)), "stiffness");
            assert!(a1.iter().any(|x| *x != 0.0) && r1.iter().any(|x| *x != 0.0));
            // The solve of this step's factored system.
            let stride = system_stride(nv);
            let mut b1: Vec<f64> = (0..nv).map(|i| (i as f64 * 0.37).sin()).collect();
            let mut b2 = b1.clone();
            // (The thread's system holds the factors of the step just taken.)
            STEP_SYSTEM.with_borrow(|sys| {
                crate::linalg::lu_solve_padded(&sys.a, nv, stride, &sys.pivots, &mut b1);
                crate::linalg::lu_solve_padded_portable(&sys.a, nv, stride, &sys.pivots, &mut b2);
            });
            assert_eq!(bits(&b1), bits(&b2), "solve");
            assert!(b1.iter().all(|x| x.is_finite()));
        }
    }

    /// The muscles' part of the system, by pairs of reachable blocks, against the dense sum
    /// `sum_m w_m j_m j_m^T` over whole rows, at bent postures with varied activations; and every
    /// touched block within its muscle's reach.
    #[test]
    fn muscle_blocks_match_the_dense_sum() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let (nm, nv, h) = (model.num_muscles(), model.nv(), params.timestep);
        for s in 0..40 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 37 + s * 11) % 23) as f64 / 22.0)
                .collect();
            step(&model, &params, &mut data, &e).expect("step");
            assert!(data.divergence.is_none());
            for m in 0..nm {
                assert_eq!(data.touched[m] & !data.layout.reach[m], 0, "muscle {m}");
            }
            if s % 10 != 9 {
                continue;
            }
            let sa = system_stride(nv);
            let (mut a, mut q, mut rhs) = (vec![0.0; nv * sa], vec![0.0; nv], vec![0.0; nv]);
            let mut weighted = vec![0.0; nm * nv];
            assemble_muscles(&model, h, &data, &mut weighted, &mut a, &mut q, &mut rhs);
            let mut dense = vec![0.0; nv * nv];
            let mut scale = 0.0f64;
            for m in 0..nm {
                let act = data.activation[m];
                let parts = &data.muscle_parts[m];
                let w = h * parts.force_dv(act) + h * h * parts.force_dl(act);
                let row = &data.length_jacobian[m * nv..(m + 1) * nv];
                for r in 0..nv {
                    for c in 0..nv {
                        dense[r * nv + c] += w * row[r] * row[c];
                        scale = scale.max(dense[r * nv + c].abs());
                    }
                }
            }
            for r in 0..nv {
                for c in 0..nv {
                    let (x, d) = (a[r * sa + c], dense[r * nv + c]);
                    assert!((x - d).abs() <= 1e-12 * scale, "entry ({r}, {c})");
                    assert_eq!(x, a[c * sa + r], "symmetric");
                }
                assert!(
                    a[r * sa + nv..(r + 1) * sa].iter().all(|x| *x == 0.0),
                    "padding"
                );
            }
        }
    }

    /// A fused step ([`step_in_range_fused`]) gives the bits of a whole step ([`step_in_range`])
    /// and leaves the simulation's own muscle arrays as they were; two models stepped in turn on
    /// one thread (the scratch laid out afresh at each switch) each keep their bits.
    #[test]
    fn fused_steps_give_the_bits_of_whole_steps() {
        let spine = crate::model::builtin::load("lumbar-spine").expect("model");
        let p2p = crate::model::builtin::load("point2point").expect("model");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let state = |d: &Data| {
            let mut s = d.activation.clone();
            for p in &d.poses {
                s.extend(p.position.iter().chain(p.rotation.coords.iter()));
            }
            for (v, w) in d.com_velocity.iter().zip(&d.angular_velocity) {
                s.extend(v.iter().chain(w.iter()));
            }
            bits(&s)
        };
        let mut runs: Vec<_> = [&spine, &p2p]
            .into_iter()
            .map(|model| {
                let eager = Data::new_shared(model);
                let own = bits(&eager.length_jacobian);
                let params = SimParams::with_timestep(model.timestep);
                (model, params, eager.clone(), eager, own)
            })
            .collect();
        for s in 0..12 {
            for (model, params, eager, fused, own) in runs.iter_mut() {
                for (m, e) in eager.excitation.iter_mut().enumerate() {
                    *e = ((m * 7 + s * 5) % 13) as f64 / 12.0;
                }
                fused.excitation.clone_from(&eager.excitation);
                step_in_range(model, params, eager);
                assert!(step_in_range_fused(model, params, fused), "step {s}");
                assert_eq!(state(eager), state(fused), "step {s}");
                assert_eq!(*own, bits(&fused.length_jacobian), "step {s}: its own rows");
            }
        }
        for (model, _, eager, fused, own) in runs.iter_mut() {
            finish_step(model, fused);
            assert_ne!(*own, bits(&fused.length_jacobian), "the posture moved");
            assert_eq!(bits(&eager.length_jacobian), bits(&fused.length_jacobian));
            assert_eq!(bits(&eager.muscle_force), bits(&fused.muscle_force));
            assert!(eager.muscle_force.iter().any(|f| *f > 0.0));
        }
    }
}
