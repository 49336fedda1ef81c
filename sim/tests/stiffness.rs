//! The analytic frame-spring and load stiffness (`sim::passive::spring_stiffness`,
//! `load_stiffness`) against finite differences of the elastic forces they differentiate, at
//! postures away from the reference (spring rotations of several degrees), and the determinism of
//! the step that uses them.

use nalgebra::{UnitQuaternion, Vector3};
use sim::kinematics::Pose;
use sim::model::{BodyId, SpringId};
use sim::passive::{add_loads, add_spring_elastic, load_stiffness, spring_stiffness};
use sim::{Data, Model, SimParams};

/// The generalized elastic force of one spring (or, with `spring = None`, all loads).
fn elastic(model: &Model, poses: &[Pose], spring: Option<usize>) -> Vec<f64> {
    let mut q = vec![0.0; model.nv()];
    match spring {
        Some(s) => add_spring_elastic(model, poses, SpringId(s), &mut q),
        None => add_loads(model, poses, None, &mut q),
    }
    q
}

/// Poses with dynamic body `body` moved along generalized direction `j` by `eps` (translation of
/// the centre of mass, or world rotation about it).
fn moved(model: &Model, poses: &[Pose], body: BodyId, j: usize, eps: f64) -> Vec<Pose> {
    let mut out = poses.to_vec();
    let saved = poses[body.0];
    let com = saved.point(&model.bodies.com[body.0]);
    let e = Vector3::ith(j % 3, eps);
    out[body.0] = if j < 3 {
        Pose::new(saved.position + e, saved.rotation)
    } else {
        let r = UnitQuaternion::from_scaled_axis(e);
        Pose::new(com + r * (saved.position - com), r * saved.rotation)
    };
    out
}

/// Full `nv x nv` analytic stiffness of one spring (or all loads), row-major.
fn analytic(model: &Model, poses: &[Pose], spring: Option<usize>) -> Vec<f64> {
    let nv = model.nv();
    let mut k = vec![0.0; nv * nv];
    let mut add = |rb: BodyId, cb: BodyId, blk: &nalgebra::Matrix6<f64>| {
        let (Some(r), Some(c)) = (model.bodies.dof_index[rb.0], model.bodies.dof_index[cb.0])
        else {
            return;
        };
        for i in 0..6 {
            for j in 0..6 {
                k[(6 * r + i) * nv + 6 * c + j] += blk[(i, j)];
            }
        }
    };
    match spring {
        Some(s) => {
            let b = spring_stiffness(model, poses, SpringId(s));
            let ends = [model.springs.child[s], model.springs.parent[s]];
            for (ri, rb) in ends.iter().enumerate() {
                for (ci, cb) in ends.iter().enumerate() {
                    add(*rb, *cb, &b[ri][ci]);
                }
            }
        }
        None => {
            for (l, load) in model.loads.iter().enumerate() {
                add(load.body, load.body, &load_stiffness(model, poses, l));
            }
        }
    }
    k
}

/// Column `6 k + j` of the stiffness by a difference quotient (forward, or central).
fn difference(
    model: &Model,
    poses: &[Pose],
    spring: Option<usize>,
    k: usize,
    j: usize,
    eps: f64,
    central: bool,
) -> Vec<f64> {
    let body = model.dynamic[k];
    let plus = elastic(model, &moved(model, poses, body, j, eps), spring);
    let (minus, span) = if central {
        (
            elastic(model, &moved(model, poses, body, j, -eps), spring),
            2.0 * eps,
        )
    } else {
        (elastic(model, poses, spring), eps)
    };
    plus.iter()
        .zip(&minus)
        .map(|(p, m)| (p - m) / span)
        .collect()
}

/// A posture well away from the reference: each vertebra turned by a few degrees about a skew
/// axis and moved by a millimetre or two.
fn bent_poses(model: &Model, seed: usize) -> Vec<Pose> {
    let mut data = Data::new(model);
    for (k, b) in model.dynamic.iter().enumerate() {
        let p = data.poses[b.0];
        let t = (seed * 7 + k) as f64;
        let axis = Vector3::new(
            (1.3 * t).sin(),
            (0.7 * t).cos(),
            0.5 + 0.3 * (2.1 * t).sin(),
        );
        let angle = (3.0 + 2.0 * (1.7 * t).sin()).to_radians() * (k + 1) as f64;
        let r = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
        let shift = Vector3::new(0.001 * (0.9 * t).cos(), 0.0015 * (1.1 * t).sin(), 0.0008);
        data.poses[b.0] = Pose::new(p.position + shift, r * p.rotation);
    }
    data.update_kinematic_bodies(model);
    data.poses
}

#[test]
fn analytic_stiffness_matches_finite_differences_within_truncation_error() {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    assert!(sim::passive::analytic_stiffness_applies(&model));
    let nv = model.nv();
    let eps = 1e-6; // the step's old forward-difference step (SimParams::fd_step)
    for seed in 0..4 {
        let poses = bent_poses(&model, seed);
        let springs = (0..model.springs.name.len()).map(Some).chain([None]);
        for spring in springs {
            let ka = analytic(&model, &poses, spring);
            let scale = ka.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(scale > 0.0);
            let mut worst_fwd = 0.0f64;
            let mut worst_central = 0.0f64;
            for col in 0..nv {
                let (k, j) = (col / 6, col % 6);
                // Forward differences at eps and 2 eps: their difference estimates the forward
                // quotient's truncation error (first order in the step).
                let f1 = difference(&model, &poses, spring, k, j, eps, false);
                let f2 = difference(&model, &poses, spring, k, j, 2.0 * eps, false);
                let c = difference(&model, &poses, spring, k, j, 1e-5, true);
                for r in 0..nv {
                    let a = ka[r * nv + col];
                    let truncation = (f2[r] - f1[r]).abs();
                    // Rounding of the quotient: a few ulps of forces of order `scale * 0.1 m`.
                    let rounding = 1e-9 * scale;
                    let err = (a - f1[r]).abs();
                    assert!(
                        err <= 2.0 * truncation + rounding,
                        "seed {seed} spring {spring:?} K[{r}][{col}]: analytic {a:e}, \
                         forward difference {:e} (truncation ~{truncation:e})",
                        f1[r]
                    );
                    worst_fwd = worst_fwd.max(err / scale);
                    worst_central = worst_central.max((a - c[r]).abs() / scale);
                }
            }
            // Central differences (error second order in the step) agree far more closely.
            assert!(
                worst_central < 1e-8,
                "seed {seed} spring {spring:?}: central {worst_central:e}"
            );
            assert!(
                worst_fwd < 1e-5,
                "seed {seed} spring {spring:?}: {worst_fwd:e}"
            );
        }
    }
}

#[test]
fn steps_with_analytic_stiffness_are_deterministic() {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let params = SimParams::with_timestep(model.timestep);
    let run = || {
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        for n in 0..300 {
            let e: Vec<f64> = (0..nm)
                .map(|m| 0.1 + 0.1 * ((0.05 * n as f64 + 0.37 * m as f64).sin()))
                .collect();
            sim::step(&model, &params, &mut data, &e).expect("step");
        }
        assert!(data.divergence.is_none());
        data
    };
    let (a, b) = (run(), run());
    assert_eq!(a.poses, b.poses);
    assert_eq!(a.com_velocity, b.com_velocity);
    assert_eq!(a.angular_velocity, b.angular_velocity);
    assert_eq!(a.muscle_force, b.muscle_force);
}
