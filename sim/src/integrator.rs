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
//! K holds the frame-spring and load stiffness (finite differences of the elastic forces) and
//! the muscles' `-dT/dl J^T J`; D holds the spring damping `-S^T W S` and the muscles'
//! `-dT/dv J^T J`. The geometric stiffness of the muscle paths (dJ/dx) and of the gyroscopic
//! term are left out of the matrix (they are evaluated exactly in Q). Activation advances first,
//! with the exact first-order update, so the excitation acts through the new activation.

use nalgebra::{UnitQuaternion, Vector3};

use crate::data::{Data, Divergence};
use crate::forward::{forward, gather_velocity};
use crate::kinematics::Pose;
use crate::linalg::{lu_factor, lu_solve};
use crate::model::{BodyId, Model, SpringId};
use crate::muscle::activation_decay;
use crate::passive::{
    add_gravity, add_gyroscopic, add_loads, add_spring_elastic, spring_damping_world,
    spring_twist_rows, world_inertia,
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
    if let Some(index) = values.iter().position(|e| !e.is_finite()) {
        return Err(StepError::NonFinite { index });
    }
    Ok(values.iter().filter(|e| !(0.0..=1.0).contains(*e)).count())
}

/// Advance activations from the excitations in `data.excitation` (each in [0, 1]) with the exact
/// first-order update.
pub fn advance_activation(model: &Model, params: &SimParams, data: &mut Data) {
    let md = &model.muscle_defaults;
    for m in 0..model.num_muscles() {
        let e = data.excitation[m];
        debug_assert!((0.0..=1.0).contains(&e), "excitation {m} = {e}");
        let a0 = data.activation[m];
        let c = activation_decay(
            a0,
            e,
            params.timestep,
            md.activation_time,
            md.deactivation_time,
        );
        data.activation_prev[m] = a0;
        data.activation_decay[m] = c;
        data.activation[m] = e + (a0 - e) * c;
    }
}

/// Assemble the step's linear system `A du = b` into `data.system` and `data.rhs` (the
/// activations must already be advanced). `data.velocity` holds u0 afterwards.
pub fn assemble(model: &Model, params: &SimParams, data: &mut Data) {
    let h = params.timestep;
    let nv = model.nv();
    let nd = model.num_dynamic();
    let mut u0 = std::mem::take(&mut data.velocity);
    gather_velocity(model, data, &mut u0);
    let mut a = std::mem::take(&mut data.system);
    let mut q = std::mem::take(&mut data.force);
    let mut rhs = std::mem::take(&mut data.rhs);
    a.iter_mut().for_each(|x| *x = 0.0);
    q.iter_mut().for_each(|x| *x = 0.0);
    rhs.iter_mut().for_each(|x| *x = 0.0);

    // Mass matrix.
    for (k, b) in model.dynamic.iter().enumerate() {
        let m = model.bodies.mass[b.0];
        let iw = world_inertia(model, &data.poses, *b);
        for i in 0..3 {
            a[(6 * k + i) * nv + 6 * k + i] = m;
            for j in 0..3 {
                a[(6 * k + 3 + i) * nv + 6 * k + 3 + j] = iw[(i, j)];
            }
        }
    }

    // Explicit forces: gravity, loads, gyroscopic, spring elasticity.
    add_gravity(model, &mut q);
    add_loads(model, &data.poses, None, &mut q);
    add_gyroscopic(model, &data.poses, &data.angular_velocity, &mut q);
    for s in 0..model.springs.name.len() {
        add_spring_elastic(model, &data.poses, SpringId(s), &mut q);
    }

    // Spring damping: Q += -S^T W S u0, A += h S^T W S. The twist rows are non-zero only on
    // the blocks of the spring's two bodies.
    let mut rows: [Vec<f64>; 6] = std::array::from_fn(|_| vec![0.0; nv]);
    let mut dofs = [0usize; 12];
    for s in 0..model.springs.name.len() {
        let sid = SpringId(s);
        spring_twist_rows(model, &data.poses, sid, &mut rows);
        let (ct, cr) = spring_damping_world(model, &data.poses, sid);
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
                a[r * nv + col] += h * acc;
            }
        }
    }

    // Position stiffness of springs and body-fixed loads by forward differences:
    // A -= h^2 K, rhs += h^2 K u0.
    let delta = params.fd_step;
    let mut base = vec![0.0; nv];
    let mut plus = vec![0.0; nv];
    data.fd_poses.copy_from_slice(&data.poses);
    for k in 0..nd {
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
                    a[r * nv + col] -= h * h * kij;
                    rhs[r] += h * h * kij * uc;
                }
            }
        }
        data.fd_poses[body.0] = saved;
    }

    // Muscles: Q += -T J^T; A += (h dT/dv + h^2 dT/dl) J^T J; rhs += -h^2 dT/dl ldot0 J^T.
    for m in 0..model.num_muscles() {
        let v = data.muscle_velocity[m];
        let act = data.activation[m];
        let parts = &data.muscle_parts[m];
        let (t, t_l, t_v) = (parts.force(act), parts.force_dl(act), parts.force_dv(act));
        data.muscle_stiffness[m] = t_l;
        data.muscle_damping[m] = t_v;
        let row = &data.length_jacobian[m * nv..(m + 1) * nv];
        let w = h * t_v + h * h * t_l;
        let extra = -h * h * t_l * v;
        // The touched blocks, gathered once (a path touches at most a few bodies).
        let mut blocks = [0usize; 64];
        let mut nb = 0;
        let mut mask = data.touched[m];
        while mask != 0 {
            blocks[nb] = 6 * mask.trailing_zeros() as usize;
            nb += 1;
            mask &= mask - 1;
        }
        let blocks = &blocks[..nb];
        for &bi in blocks {
            let ri: [f64; 6] = std::array::from_fn(|k| row[bi + k]);
            for (k, ji) in ri.iter().enumerate() {
                q[bi + k] -= t * ji;
                rhs[bi + k] += extra * ji;
            }
            for &bj in blocks {
                let rj: [f64; 6] = std::array::from_fn(|k| row[bj + k]);
                for (k, ji) in ri.iter().enumerate() {
                    let wji = w * ji;
                    let arow = &mut a[(bi + k) * nv + bj..(bi + k) * nv + bj + 6];
                    for (x, y) in arow.iter_mut().zip(&rj) {
                        *x += wji * y;
                    }
                }
            }
        }
    }

    for (r, qv) in rhs.iter_mut().zip(q.iter()) {
        *r += h * qv;
    }
    data.system = a;
    data.force = q;
    data.rhs = rhs;
    data.velocity = u0;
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

/// Check the state for divergence.
pub fn check_divergence(model: &Model, params: &SimParams, data: &Data) -> Option<Divergence> {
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
    if data.muscle_force.iter().any(|f| !f.is_finite()) {
        return Some(Divergence::NonFinite);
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
    advance_activation(model, params, data);
    assemble(model, params, data);
    let nv = model.nv();
    let ok = lu_factor(&mut data.system, nv, &mut data.pivots);
    if !ok {
        data.divergence = Some(Divergence::Singular);
        return data.divergence;
    }
    lu_solve(&data.system, nv, &data.pivots, &mut data.rhs);
    let mut u1 = std::mem::take(&mut data.rhs);
    for (x, u) in u1.iter_mut().zip(data.velocity.iter()) {
        *x += u;
    }
    integrate(model, params, data, &u1);
    data.rhs = u1;
    forward(model, data);
    data.time += params.timestep;
    data.steps += 1;
    data.divergence = check_divergence(model, params, data);
    data.divergence
}
