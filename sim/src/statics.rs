//! Statics: can the muscles hold a posture at rest? (Biomechanics' "static optimization".)
//!
//! At rest the translational spring forces take whatever value balances the forces, so the
//! conditions that decide whether a posture can be held are the moments: for every frame spring,
//! the moment about its joint (the parent attachment point) of every force on the bodies above
//! that spring, plus the spring's own moment, must vanish. That is three equations per spring,
//! linear in the activations (muscle forces at zero speed are `a gain + passive`). [`hold`]
//! solves the box QP `min ||m0 + G a||^2` over `0 <= a <= 1` with the exact solver of
//! [`crate::qp`]; a residual above zero proves that no controller can keep the bodies in
//! that posture, whatever it does.
//!
//! The translational spring deflections are taken as zero ([`place_on_springs`]); at the spine's
//! stiffness (hundreds of N/mm) the real deflections are a fraction of a millimetre, which moves
//! the moment arms by far less than the residuals this module reports.

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};

use crate::kinematics::Pose;
use crate::model::file::TendonModel;
use crate::model::{BodyId, Model, SpringId};
use crate::passive::{add_gravity, add_loads, add_spring_elastic};
use crate::qp::{solve_dense, QpError, QpOptions};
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
    crate::forward(model, &mut data);
    data
}

/// For each spring, the moment about its joint of the generalized forces `q` acting on the
/// dynamic bodies above it (its child and everything carried by the child), `[3 * springs]`.
pub fn joint_moments(model: &Model, data: &Data, q: &[f64]) -> Vec<f64> {
    joint_moments_above(model, data, q, &bodies_above(model))
}

/// [`joint_moments`] with the bodies above each spring given (`bodies_above`, computed once by
/// callers that take many moments of one posture).
fn joint_moments_above(model: &Model, data: &Data, q: &[f64], above: &[Vec<usize>]) -> Vec<f64> {
    let sp = &model.springs;
    let mut out = Vec::with_capacity(3 * sp.name.len());
    for s in 0..sp.name.len() {
        let joint = data.poses[sp.parent[s].0].point(&sp.parent_offset[s]);
        let mut m = Vector3::zeros();
        for &k in &above[s] {
            let b = model.dynamic[k];
            let f = Vector3::new(q[6 * k], q[6 * k + 1], q[6 * k + 2]);
            let t = Vector3::new(q[6 * k + 3], q[6 * k + 4], q[6 * k + 5]);
            m += (data.com_position(model, b) - joint).cross(&f) + t;
        }
        out.extend(m.iter());
    }
    out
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

/// The activations in [0, 1] that best hold the posture of `data` at rest (its velocities are
/// ignored; muscle forces are taken at zero speed), and what is left unbalanced.
pub fn hold(model: &Model, data: &Data) -> Result<Hold, QpError> {
    match model.muscle_defaults.tendon {
        TendonModel::Rigid => hold_rigid(model, data, 1e-9),
        TendonModel::Compliant => hold_compliant(model, data, 1e-9),
    }
}

/// [`hold_with_tendon_forces`] with rigid tendons.
pub fn hold_rigid(model: &Model, data: &Data, effort: f64) -> Result<Hold, QpError> {
    let (gain, passive): (Vec<f64>, Vec<f64>) = (0..model.num_muscles())
        .map(|m| {
            let params = crate::forward::muscle_params(model, m);
            let parts = crate::muscle::tendon_parts(&params, data.muscle_length[m], 0.0);
            (parts.gain, parts.passive)
        })
        .unzip();
    hold_with_tendon_forces(model, data, &gain, &passive, effort)
}

/// [`hold_with_tendon_forces`] with compliant tendons (the static equilibrium of
/// `muscle::compliant_tendon_force`, not linear in the activation): from the rigid hold, each
/// muscle's force is replaced by its secant through activation 0 and the last hold's activation
/// and the hold re-solved, until no activation moves by more than 1e-6 (at most 30 rounds); at
/// that fixed point the forces are the compliant tendon's exactly.
pub fn hold_compliant(model: &Model, data: &Data, effort: f64) -> Result<Hold, QpError> {
    use crate::muscle::compliant_tendon_force;
    let nm = model.num_muscles();
    let params: Vec<_> = (0..nm)
        .map(|m| crate::forward::muscle_params(model, m))
        .collect();
    let lengths = &data.muscle_length;
    let passive: Vec<f64> = (0..nm)
        .map(|m| compliant_tendon_force(&params[m], lengths[m], 0.0).force)
        .collect();
    let mut h = hold_rigid(model, data, effort)?;
    let mut gain = vec![0.0; nm];
    for _ in 0..30 {
        for m in 0..nm {
            let a = h.activation[m].max(0.02);
            gain[m] = (compliant_tendon_force(&params[m], lengths[m], a).force - passive[m]) / a;
        }
        let next = hold_with_tendon_forces(model, data, &gain, &passive, effort)?;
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
    let mut g = DMatrix::zeros(3 * ns, nm);
    let mut qa = vec![0.0; nv];
    for m in 0..nm {
        let row = &data.length_jacobian[m * nv..(m + 1) * nv];
        // A muscle pulls its path shorter: Q = -T dl/dq.
        q0.iter_mut()
            .zip(row)
            .for_each(|(q, j)| *q -= passive[m] * j);
        qa.iter_mut().zip(row).for_each(|(q, j)| *q = -gain[m] * j);
        g.set_column(
            m,
            &DVector::from_vec(joint_moments_above(model, data, &qa, &above)),
        );
    }
    let m0 = DVector::from_vec(joint_moments_above(model, data, &q0, &above));
    // With `hold`'s whisper (1e-9) the regularization makes the Hessian definite without moving
    // a feasible optimum's residual above ~1e-7 N m.
    let eps = effort * (1.0 + g.norm_squared() / nm as f64);
    let h = (g.transpose() * &g + DMatrix::identity(nm, nm) * eps) * 2.0;
    let lin = g.transpose() * &m0 * 2.0;
    let sol = solve_dense(
        &h,
        &lin,
        &DVector::zeros(nm),
        &DVector::from_element(nm, 1.0),
        &QpOptions::default(),
        None,
    )?;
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
        // The model is left-right symmetric (REFERENCE.md's mirrored LTpT_T12_l), so bending to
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
