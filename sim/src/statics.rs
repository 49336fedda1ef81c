//! Statics: can the muscles hold a posture at rest? (Biomechanics' "static optimization".)
//!
//! At rest the translational spring forces take whatever value balances the forces, so the
//! conditions that decide whether a posture can be held are the moments: for every frame spring,
//! the moment about its joint (the parent attachment point) of every force on the bodies above
//! that spring, plus the spring's own moment, must vanish. That is three equations per spring,
//! linear in the activations (muscle forces at zero speed are `a gain + passive`). [`hold`]
//! solves the box QP `min ||m0 + G a||^2` over `0 <= a <= 1` (with a whisper of effort that
//! makes the optimum unique) with the exact low-rank solver of [`crate::qp`]; a residual above
//! zero proves that no controller can keep the bodies in that posture, whatever it does.
//!
//! The translational spring deflections are taken as zero ([`place_on_springs`]); at the spine's
//! stiffness (hundreds of N/mm) the real deflections are a fraction of a millimetre, which moves
//! the moment arms by far less than the residuals this module reports.

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};

use crate::kinematics::Pose;
use crate::model::file::TendonModel;
use crate::model::{BodyId, Model, SpringId};
use crate::passive::{add_gravity, add_loads, add_spring_elastic};
use crate::qp::{solve_dense, solve_low_rank, LowRankWeight, QpError, QpOptions, QpSolution};
use crate::Data;

/// The best static balance of a posture.
#[derive(Debug, Clone, PartialEq)]
pub struct Hold {
    /// The activations that minimize the moment residual, one per muscle.
    pub activation: Vec<f64>,
    /// Residual moment about each spring's joint, world, N m, `[3 * springs]` (spring order).
    pub residual: Vec<f64>,
    /// Euclidean norm of `residual`, N m.
    pub residual_norm: f64,
    /// Norm of the moments with zero activation (gravity, loads, springs, passive muscle), N m.
    pub passive_norm: f64,
    /// The spring with the largest residual.
    pub worst_spring: SpringId,
    /// Muscles at an activation above 0.99.
    pub saturated: usize,
}

impl Hold {
    /// True when the residual is below `tolerance` N m.
    pub fn holdable(&self, tolerance: f64) -> bool {
        self.residual_norm <= tolerance
    }
}

/// Residual (N m) under which [`Hold::holdable`] counts a posture as held, for callers that need a
/// default: the QP's own error is below 1e-6 N m, the smallest infeasible residuals of the spine
/// are tenths of a N m.
pub const HOLD_TOLERANCE: f64 = 1e-3;

/// A simulation at rest (zero velocity and activation) with every dynamic body given by
/// `orientation(body)` (world) and placed so that the spring that carries it has no translational
/// deflection. Bodies are placed parent before child along the springs.
pub fn place_on_springs(
    model: &Model,
    orientation: impl Fn(BodyId) -> UnitQuaternion<f64>,
) -> Data {
    let mut data = Data::new(model);
    place_on_springs_in(model, &mut data, orientation);
    data
}

/// [`place_on_springs`] into an existing simulation of `model` (reset first; for callers that
/// place many postures).
pub fn place_on_springs_in(
    model: &Model,
    data: &mut Data,
    orientation: impl Fn(BodyId) -> UnitQuaternion<f64>,
) {
    data.reset_state(model);
    let sp = &model.springs;
    let mut placed: Vec<bool> = (0..model.bodies.name.len())
        .map(|b| model.bodies.dof_index[b].is_none())
        .collect();
    // Each pass places the children of placed parents; a tree needs at most depth passes.
    for _ in 0..sp.name.len() {
        for s in 0..sp.name.len() {
            let (p, c) = (sp.parent[s], sp.child[s]);
            if placed[c.0] || !placed[p.0] {
                continue;
            }
            let rot = orientation(c);
            let anchor = data.poses[p.0].point(&sp.parent_offset[s]);
            data.poses[c.0] = Pose::new(anchor - rot * sp.child_offset[s], rot);
            placed[c.0] = true;
        }
    }
    crate::forward(model, data);
}

/// For each spring, the moment about its joint of the generalized forces `q` acting on the
/// dynamic bodies above it (its child and everything carried by the child), `[3 * springs]`.
pub fn joint_moments(model: &Model, data: &Data, q: &[f64]) -> Vec<f64> {
    joint_moments_above(model, data, q, &bodies_above(model))
}

/// [`joint_moments`] with the bodies above each spring given (`bodies_above`, computed once by
/// callers that take many moments of one posture).
fn joint_moments_above(model: &Model, data: &Data, q: &[f64], above: &[Vec<usize>]) -> Vec<f64> {
    let arms = MomentArms::new(model, data, above);
    let mut out = vec![0.0; 3 * model.springs.name.len()];
    arms.moments(q, &mut out);
    out
}

/// What [`joint_moments_above`] takes from the posture, computed once for the moments of many
/// force vectors: each spring's joint and, per spring, the arms from it to the centres of mass
/// of the dynamic bodies above it.
struct MomentArms<'a> {
    above: &'a [Vec<usize>],
    /// Per spring, `com(body k) - joint` for each k of `above[s]`, in that order.
    arms: Vec<Vec<Vector3<f64>>>,
    /// Per dynamic body k, the springs `s` it is above, ascending, with the place of k in
    /// `above[s]` (so `arms[s][i]` is its arm).
    below: Vec<Vec<(usize, usize)>>,
}

impl<'a> MomentArms<'a> {
    fn new(model: &Model, data: &Data, above: &'a [Vec<usize>]) -> Self {
        let sp = &model.springs;
        let arms = (0..sp.name.len())
            .map(|s| {
                let joint = data.poses[sp.parent[s].0].point(&sp.parent_offset[s]);
                (above[s].iter())
                    .map(|&k| data.com_position(model, model.dynamic[k]) - joint)
                    .collect()
            })
            .collect();
        let mut below = vec![Vec::new(); model.num_dynamic()];
        for (s, ks) in above.iter().enumerate() {
            for (i, &k) in ks.iter().enumerate() {
                below[k].push((s, i));
            }
        }
        Self { above, arms, below }
    }

    /// The joint moments of `q` into `out` (`[3 * springs]`).
    fn moments(&self, q: &[f64], out: &mut [f64]) {
        for ((ks, arms), o) in self
            .above
            .iter()
            .zip(&self.arms)
            .zip(out.chunks_exact_mut(3))
        {
            let mut m = Vector3::zeros();
            for (&k, arm) in ks.iter().zip(arms) {
                let f = Vector3::new(q[6 * k], q[6 * k + 1], q[6 * k + 2]);
                let t = Vector3::new(q[6 * k + 3], q[6 * k + 4], q[6 * k + 5]);
                m += arm.cross(&f) + t;
            }
            o.copy_from_slice(m.as_slice());
        }
    }

    /// [`Self::moments`] of a `q` that is zero outside the dynamic bodies in `mask` (bit k for
    /// body k), body by body over those only. The same bits: each spring's sum takes the same
    /// terms in the same order (bodies ascending, as in `above`) less the zero ones, and a sum
    /// that starts at +0 is never -0, so adding a zero (of either sign) leaves it as it is.
    fn moments_of(&self, q: &[f64], mask: u64, out: &mut [f64]) {
        out.fill(0.0);
        let mut bits = mask;
        while bits != 0 {
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let Some(springs) = self.below.get(k) else {
                break;
            };
            let f = Vector3::new(q[6 * k], q[6 * k + 1], q[6 * k + 2]);
            let t = Vector3::new(q[6 * k + 3], q[6 * k + 4], q[6 * k + 5]);
            for &(s, i) in springs {
                let term = self.arms[s][i].cross(&f) + t;
                for (o, v) in out[3 * s..3 * s + 3].iter_mut().zip(term.iter()) {
                    *o += v;
                }
            }
        }
    }
}

/// Dynamic-body indices carried by each spring's child (the child included).
fn bodies_above(model: &Model) -> Vec<Vec<usize>> {
    let sp = &model.springs;
    let carrier = |b: BodyId| (0..sp.name.len()).find(|s| sp.child[*s] == b);
    (0..sp.name.len())
        .map(|s| {
            (0..model.num_dynamic())
                .filter(|&k| {
                    // Walk down from body k towards the fixed base; is spring s on the way?
                    let mut b = model.dynamic[k];
                    for _ in 0..=sp.name.len() {
                        match carrier(b) {
                            Some(t) if t == s => return true,
                            Some(t) => b = sp.parent[t],
                            None => return false,
                        }
                    }
                    false
                })
                .collect()
        })
        .collect()
}

/// The rigid-tendon forces of every muscle at the posture's lengths and zero speed, as
/// `passive[m] + a gain[m]` (N).
fn rigid_tendon_forces(model: &Model, data: &Data) -> (Vec<f64>, Vec<f64>) {
    let nm = model.num_muscles();
    let mut parts = vec![crate::muscle::TendonParts::default(); nm];
    // All muscles at once (the same bits as `tendon_parts` one at a time).
    crate::muscle::tendon_parts_batch(
        &crate::forward::muscle_arrays(model),
        &data.layout.muscle_scales,
        &data.muscle_length,
        &vec![0.0; nm],
        &mut parts,
    );
    parts.iter().map(|p| (p.gain, p.passive)).unzip()
}

/// The moment balance of the posture of `data` at rest with rigid tendons: `m0` (gravity, loads,
/// springs and passive muscle force, `[3 * springs]`) and `G` (`[3 * springs] x muscles`, the
/// moment of each muscle's active force per unit activation at zero speed), so that the residual
/// of activations `a` is `m0 + G a`. (A compliant tendon's balance is not linear in the
/// activations: [`hold_compliant`] linearizes it about a hold.)
pub fn moment_balance(model: &Model, data: &Data) -> (DVector<f64>, DMatrix<f64>) {
    let (gain, passive) = rigid_tendon_forces(model, data);
    moment_balance_with(model, data, &gain, &passive)
}

/// [`moment_balance`] with the muscles' tendon forces given as `passive[m] + a gain[m]` (N).
pub fn moment_balance_with(
    model: &Model,
    data: &Data,
    gain: &[f64],
    passive: &[f64],
) -> (DVector<f64>, DMatrix<f64>) {
    let nv = model.nv();
    let nm = model.num_muscles();
    let ns = model.springs.name.len();
    let mut q0 = vec![0.0; nv];
    add_gravity(model, &mut q0);
    add_loads(model, &data.poses, None, &mut q0);
    for s in 0..ns {
        add_spring_elastic(model, &data.poses, SpringId(s), &mut q0);
    }
    let above = bodies_above(model);
    let arms = MomentArms::new(model, data, &above);
    let mut g = DMatrix::zeros(3 * ns, nm);
    let mut qa = vec![0.0; nv];
    for m in 0..nm {
        let row = &data.length_jacobian[m * nv..(m + 1) * nv];
        // A muscle pulls its path shorter: Q = -T dl/dq.
        q0.iter_mut()
            .zip(row)
            .for_each(|(q, j)| *q -= passive[m] * j);
        // The row is zero outside the bodies the muscle's path touches (`Data::touched`): only
        // those blocks of `qa` are set and read (the others keep an earlier muscle's values).
        let touched = data.touched[m];
        for k in 0..model.num_dynamic() {
            if touched & (1 << k) != 0 {
                let (q, j) = (&mut qa[6 * k..6 * k + 6], &row[6 * k..6 * k + 6]);
                q.iter_mut().zip(j).for_each(|(q, j)| *q = -gain[m] * j);
            }
        }
        arms.moments_of(&qa, touched, g.column_mut(m).as_mut_slice());
    }
    let mut m0 = DVector::zeros(3 * ns);
    arms.moments(&q0, m0.as_mut_slice());
    (m0, g)
}

/// The least moment residual `|m0 + G S x|` over actions `x` in [0, 1] when muscle `m` is driven
/// by action `action_of[m]` (`S` spreads each of the `num_actions` actions over its muscles): how
/// close an action mode (`crate::env::ActionMode`) can come to holding the balance `(m0, G)` of
/// [`moment_balance`] (docs/model.md, "Action modes"). A dense box QP with a 1e-9 ridge.
pub fn tied_residual(
    m0: &DVector<f64>,
    g: &DMatrix<f64>,
    action_of: &[usize],
    num_actions: usize,
) -> Result<f64, QpError> {
    let mut spread = DMatrix::zeros(action_of.len(), num_actions);
    for (m, a) in action_of.iter().enumerate() {
        spread[(m, *a)] = 1.0;
    }
    let gs = g * &spread;
    let k = num_actions;
    let h = (gs.transpose() * &gs + DMatrix::identity(k, k) * 1e-9) * 2.0;
    let sol = solve_dense(
        &h,
        &(gs.transpose() * m0 * 2.0),
        &DVector::zeros(k),
        &DVector::from_element(k, 1.0),
        &QpOptions::default(),
        None,
    )?;
    Ok((m0 + &gs * &sol.x).norm())
}

/// The activations in [0, 1] that best hold the posture of `data` at rest (its velocities are
/// ignored; muscle forces are taken at zero speed), and what is left unbalanced, with the
/// model's tendon (`muscle_defaults.tendon`).
pub fn hold(model: &Model, data: &Data) -> Result<Hold, QpError> {
    hold_within(model, data, 1.0)
}

/// [`hold`] with every activation at most `max_activation` (a reserve: 0.9 leaves a tenth of
/// every muscle's force unused).
pub fn hold_within(model: &Model, data: &Data, max_activation: f64) -> Result<Hold, QpError> {
    match model.muscle_defaults.tendon {
        TendonModel::Rigid => {
            let (gain, passive) = rigid_tendon_forces(model, data);
            solve_hold(model, data, &gain, &passive, 1e-9, max_activation)
        }
        TendonModel::Compliant => compliant_hold(model, data, 1e-9, max_activation),
    }
}

/// [`hold_with_tendon_forces`] with rigid tendons.
pub fn hold_rigid(model: &Model, data: &Data, effort: f64) -> Result<Hold, QpError> {
    let (gain, passive) = rigid_tendon_forces(model, data);
    hold_with_tendon_forces(model, data, &gain, &passive, effort)
}

/// [`hold_with_tendon_forces`] with compliant tendons (the static equilibrium of
/// `muscle::compliant_tendon_force`, not linear in the activation): from the rigid hold, each
/// muscle's force is replaced by its secant through activation 0 and the last hold's activation
/// and the hold re-solved, until no activation moves by more than 1e-6 (at most 30 rounds); at
/// that fixed point the forces are the compliant tendon's exactly.
pub fn hold_compliant(model: &Model, data: &Data, effort: f64) -> Result<Hold, QpError> {
    compliant_hold(model, data, effort, 1.0)
}

fn compliant_hold(
    model: &Model,
    data: &Data,
    effort: f64,
    max_activation: f64,
) -> Result<Hold, QpError> {
    use crate::muscle::compliant_tendon_force;
    let nm = model.num_muscles();
    let params: Vec<_> = (0..nm)
        .map(|m| crate::forward::muscle_params(model, m))
        .collect();
    let lengths = &data.muscle_length;
    let passive: Vec<f64> = (0..nm)
        .map(|m| compliant_tendon_force(&params[m], lengths[m], 0.0).force)
        .collect();
    let (rigid_gain, rigid_passive) = rigid_tendon_forces(model, data);
    let mut h = solve_hold(
        model,
        data,
        &rigid_gain,
        &rigid_passive,
        effort,
        max_activation,
    )?;
    let mut gain = vec![0.0; nm];
    for _ in 0..30 {
        for m in 0..nm {
            let a = h.activation[m].max(0.02);
            gain[m] = (compliant_tendon_force(&params[m], lengths[m], a).force - passive[m]) / a;
        }
        let next = solve_hold(model, data, &gain, &passive, effort, max_activation)?;
        let change = next
            .activation
            .iter()
            .zip(&h.activation)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        h = next;
        if change < 1e-6 {
            break;
        }
    }
    Ok(h)
}

/// [`hold`] with the muscles' tendon forces given as `passive[m] + a gain[m]` (N) instead of the
/// rigid-tendon forces at the posture's lengths (e.g. a compliant tendon linearized about a
/// hold), and `effort` the weight of the sum of squared activations against the squared
/// residual, relative to the mean squared column of the moment map (`hold` uses 1e-9, a
/// whisper; 1e-7 gives the least-effort hold while moving the residual by ~1e-4 N m).
pub fn hold_with_tendon_forces(
    model: &Model,
    data: &Data,
    gain: &[f64],
    passive: &[f64],
    effort: f64,
) -> Result<Hold, QpError> {
    solve_hold(model, data, gain, passive, effort, 1.0)
}

fn solve_hold(
    model: &Model,
    data: &Data,
    gain: &[f64],
    passive: &[f64],
    effort: f64,
    max_activation: f64,
) -> Result<Hold, QpError> {
    let (m0, g) = moment_balance_with(model, data, gain, passive);
    let ns = model.springs.name.len();
    let nm = model.num_muscles();
    // With `hold`'s whisper (1e-9) the regularization makes the Hessian definite without moving
    // a feasible optimum's residual above ~1e-7 N m.
    let eps = effort * (1.0 + g.norm_squared() / nm as f64);
    let sol = solve_balance_qp(&m0, &g, eps, max_activation)?;
    let r = &m0 + &g * &sol.x;
    let worst = (0..ns)
        .max_by(|a, b| r.rows(3 * a, 3).norm().total_cmp(&r.rows(3 * b, 3).norm()))
        .unwrap_or(0);
    Ok(Hold {
        saturated: sol.x.iter().filter(|a| **a > 0.99).count(),
        activation: sol.x.as_slice().to_vec(),
        residual_norm: r.norm(),
        residual: r.as_slice().to_vec(),
        passive_norm: m0.norm(),
        worst_spring: SpringId(worst),
    })
}

/// The activations in `[0, max_activation]` that minimize `||m0 + G a||^2 + eps ||a||^2`.
/// Divided by eps the objective is `||a||^2 + ||m0 + G a||^2 / eps`, a Hessian
/// `2 I + G^T (2 / eps) G`: the identity plus rank 3 x springs, which the low-rank solver handles
/// in that many dual variables. An environment reset (one hold) fell from 1.8 to 0.3 ms with it,
/// and the dense 210 x 210 Hessian, whose condition number is about 1 / eps, stopped short of
/// this optimum (sim/tests/task_domain.rs). The dense solve stays as the fallback.
fn solve_balance_qp(
    m0: &DVector<f64>,
    g: &DMatrix<f64>,
    eps: f64,
    max_activation: f64,
) -> Result<QpSolution, QpError> {
    let nm = g.ncols();
    let (lo, hi) = (
        DVector::zeros(nm),
        DVector::from_element(nm, max_activation),
    );
    let opts = QpOptions::default();
    if eps > 0.0 {
        let low_rank = solve_low_rank(
            &DVector::from_element(nm, 2.0),
            g,
            LowRankWeight::Scalar(2.0 / eps),
            &(g.transpose() * m0 * (2.0 / eps)),
            &lo,
            &hi,
            &opts,
            None,
        );
        if let Ok(sol) = low_rank {
            return Ok(sol);
        }
    }
    let h = (g.transpose() * g + DMatrix::identity(nm, nm) * eps) * 2.0;
    solve_dense(&h, &(g.transpose() * m0 * 2.0), &lo, &hi, &opts, None)
}

/// The least-effort hold of the posture of `data`: the activations in [0, 1] that minimize
/// `||m0 + G a||^2 / sigma^2 + ||a||^2`, i.e. the smallest activations that balance the moments to
/// within about `sigma` N m (the balance is a penalty, so `sigma` small: 1e-4). Returns the
/// activations and the residual norm, N m.
pub fn least_effort_hold(
    model: &Model,
    data: &Data,
    sigma: f64,
) -> Result<(Vec<f64>, f64), QpError> {
    let (m0, g) = moment_balance(model, data);
    // `||m0 + G a||^2 / sigma^2 + ||a||^2` is `hold`'s objective with eps = sigma^2, over eps.
    let sol = solve_balance_qp(&m0, &g, sigma * sigma, 1.0)?;
    let r = (&m0 + &g * &sol.x).norm();
    Ok((sol.x.as_slice().to_vec(), r))
}

/// The static hold that maximizes a per-step reward of the form
/// `-tracking * sum_k angle_k^2 - effort * ||a||^2`, over every posture of the dynamic bodies
/// (three rotations each, `targets[k]` the world target orientation of dynamic body k; the
/// translations follow the springs, [`place_on_springs`]) and the activations in [0, 1] that hold
/// it at rest. At a static hold the excitation-change term is zero and the bonus is constant near
/// the target, so this is the reward's own optimum.
///
/// Solved as a sequence of convex QPs in the posture offsets `delta` (rotation vectors, rad) and
/// the activations: the moment balance is linearized about the current posture,
/// `r = m0 + G a + J delta` (`J` by central differences of the passive moments and of the
/// muscles' moment arms at the current hold), and enforced as a penalty `||r||^2 / sigma^2` with
/// `sigma` = [`HOLD_TOLERANCE`]; three relinearizations. Returns the offsets per dynamic
/// body and the distance `sqrt(sum angle^2)`, rad.
pub fn best_static_hold(
    model: &Model,
    targets: &[UnitQuaternion<f64>],
    tracking: f64,
    effort: f64,
) -> Result<(Vec<Vector3<f64>>, f64), QpError> {
    let nd = model.num_dynamic();
    let nm = model.num_muscles();
    let nx = 3 * nd;
    let place = |delta: &[f64]| {
        place_on_springs(model, |b| match model.bodies.dof_index[b.0] {
            Some(k) => {
                let v = Vector3::new(delta[3 * k], delta[3 * k + 1], delta[3 * k + 2]);
                UnitQuaternion::from_scaled_axis(v) * targets[k]
            }
            None => model.bodies.ref_orientation[b.0],
        })
    };
    let sigma = HOLD_TOLERANCE;
    let p = 1.0 / (sigma * sigma);
    let mut delta = vec![0.0; nx];
    let mut a = hold(model, &place(&delta))?.activation;
    for _ in 0..3 {
        let (m0, g) = moment_balance(model, &place(&delta));
        let av = DVector::from_column_slice(&a);
        let r0 = &m0 + &g * &av;
        // J: the change of the balance at the current activations per unit posture offset.
        let step = 1e-6;
        let mut j = DMatrix::zeros(r0.len(), nx);
        for i in 0..nx {
            let mut d = delta.clone();
            d[i] += step;
            let (mp, gp) = moment_balance(model, &place(&d));
            d[i] -= 2.0 * step;
            let (mm, gm) = moment_balance(model, &place(&d));
            let col = ((&mp + &gp * &av) - (&mm + &gm * &av)) / (2.0 * step);
            j.set_column(i, &col);
        }
        // Variables z = (delta' = delta + dx, a'); r = r0 + J dx + G (a' - a).
        let n = nx + nm;
        let mut m = DMatrix::zeros(r0.len(), n);
        m.columns_mut(0, nx).copy_from(&j);
        m.columns_mut(nx, nm).copy_from(&g);
        let dv = DVector::from_column_slice(&delta);
        // r = c + M z with c = r0 - J delta - G a.
        let c = &r0 - &j * &dv - &g * &av;
        // H = 2 diag(tracking, effort) + M^T (2 p) M: the structured solver keeps the penalty's
        // conditioning out of a dense factorization.
        let mut dvec = DVector::from_element(n, 2.0 * effort);
        for i in 0..nx {
            dvec[i] = 2.0 * tracking;
        }
        let lin = m.transpose() * &c * (2.0 * p);
        let mut lo = DVector::from_element(n, 0.0);
        let mut hi = DVector::from_element(n, 1.0);
        for i in 0..nx {
            lo[i] = -0.5;
            hi[i] = 0.5;
        }
        let sol = solve_low_rank(
            &dvec,
            &m,
            LowRankWeight::Scalar(2.0 * p),
            &lin,
            &lo,
            &hi,
            &QpOptions::default(),
            None,
        )?;
        delta = sol.x.rows(0, nx).iter().copied().collect();
        a = sol.x.rows(nx, nm).iter().copied().collect();
    }
    let offsets: Vec<Vector3<f64>> = (0..nd)
        .map(|k| Vector3::new(delta[3 * k], delta[3 * k + 1], delta[3 * k + 2]))
        .collect();
    let d = offsets.iter().map(|v| v.norm_squared()).sum::<f64>().sqrt();
    Ok((offsets, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placing_on_springs_leaves_no_translational_deflection() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05);
        let data = place_on_springs(&model, |b| tilt * model.bodies.ref_orientation[b.0]);
        for s in 0..model.springs.name.len() {
            let (d, phi) = crate::kinematics::spring_deflection(&model, &data.poses, SpringId(s));
            assert!(d.norm() < 1e-12, "spring {s} deflected {d}");
            // Every body turned by the same world rotation: no relative rotation except at the
            // spring on the fixed sacrum.
            let base = model.bodies.dof_index[model.springs.parent[s].0].is_none();
            let expect = if base { 0.05 } else { 0.0 };
            assert!((phi.z - expect).abs() < 1e-12, "spring {s}: {phi}");
        }
    }

    #[test]
    fn joint_moments_of_a_pure_torque_show_on_every_spring_below_it() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let data = Data::new(&model);
        let l1 = model.body_id("L1").expect("L1");
        let k = model.bodies.dof_index[l1.0].expect("dynamic");
        let mut q = vec![0.0; model.nv()];
        q[6 * k + 5] = 2.0;
        let m = joint_moments(&model, &data, &q);
        for s in 0..model.springs.name.len() {
            assert!(
                (m[3 * s + 2] - 2.0).abs() < 1e-12,
                "spring {s}: {}",
                m[3 * s + 2]
            );
        }
    }

    #[test]
    fn the_reference_pose_is_held_and_an_overloaded_one_is_not() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let data = place_on_springs(&model, |b| model.bodies.ref_orientation[b.0]);
        let h = hold(&model, &data).expect("QP");
        assert!(h.holdable(HOLD_TOLERANCE), "residual {}", h.residual_norm);
        // Check the balance itself: the returned activations cancel the moments.
        assert!(h.residual.iter().all(|r| r.abs() < 1e-4));
        // Ten times the head load cannot be held by muscles at a tenth of their strength.
        let mut weak = (*model).clone();
        weak.muscles.max_force.iter_mut().for_each(|f| *f *= 0.1);
        weak.loads.iter_mut().for_each(|l| l.force *= 10.0);
        let data = place_on_springs(&weak, |b| weak.bodies.ref_orientation[b.0]);
        let h = hold(&weak, &data).expect("QP");
        assert!(h.residual_norm > 1.0, "residual {}", h.residual_norm);
        assert!(h.saturated > 0);
    }

    #[test]
    fn mirrored_targets_need_mirrored_effort() {
        // The model is left-right symmetric (its LTpT_T12_l mirrored: docs/model.md, Muscles), so bending to
        // either side is equally hard.
        use crate::env::spine::{SpineTarget, SpineTask};
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let mut task = SpineTask::new(&model).expect("spine");
        let mut residual = |deg: f64| {
            task.set_target(
                &model,
                SpineTarget {
                    lateral_bending_deg: deg,
                    ..SpineTarget::default()
                },
            );
            hold(&model, &task.target_posture(&model))
                .expect("QP")
                .residual_norm
        };
        for deg in [8.0, 16.0] {
            let (l, r) = (residual(-deg), residual(deg));
            // Pairs mirror to within about a millimetre in the source data.
            assert!((l - r).abs() <= 1e-3 * (1.0 + l), "{deg}: {l} vs {r}");
        }
        assert!(
            residual(16.0) > 1.0,
            "16 degrees of bending is beyond the muscles"
        );
        assert!(residual(4.0) < HOLD_TOLERANCE);
    }
}
