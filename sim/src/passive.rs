//! Passive forces: frame springs (elastic and damping), gravity, constant loads, and the
//! gyroscopic term; plus their Jacobians for the implicit step.

use nalgebra::{Matrix3, Matrix6, Vector3};

use crate::coords::{add_point_force, add_torque};
use crate::kinematics::{spring_frames, Pose, SpringState};
use crate::math::{mul_diagonal, mul_skew, skew, skew_mul};
use crate::model::{file::CubicMoment, BodyId, BodyKind, LoadFrame, Model, SpringId};

/// Moment (N m) of an asymmetric cubic curve at angle `theta` (rad); the curve takes degrees.
#[inline]
pub fn cubic_moment(c: &CubicMoment, theta: f64) -> f64 {
    let d = theta.to_degrees();
    let p = if d >= 0.0 { &c.positive } else { &c.negative };
    (p[0] * d * d + p[1] * d.abs() + p[2]) * d
}

/// Derivative of [`cubic_moment`] with respect to `theta` (N m / rad), on the branch that
/// [`cubic_moment`] takes at `theta` (the positive one at exactly zero).
#[inline]
pub fn cubic_moment_slope(c: &CubicMoment, theta: f64) -> f64 {
    let d = theta.to_degrees();
    let p = if d >= 0.0 { &c.positive } else { &c.negative };
    (3.0 * p[0] * d * d + 2.0 * p[1] * d.abs() + p[2]) * (180.0 / std::f64::consts::PI)
}

/// Inverse of the left Jacobian of SO(3) at rotation vector `phi`: for a small world-side
/// rotation `delta`, `log(exp(delta) exp(phi)) = phi + J_l^{-1}(phi) delta + O(|delta|^2)`.
pub fn so3_left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    // 1/t^2 - (1 + cos t) / (2 t sin t), with its series below 1e-4 rad (next term t^4/30240).
    let c = if t2 < 1e-8 {
        1.0 / 12.0 + t2 / 720.0
    } else {
        let t = t2.sqrt();
        1.0 / t2 - (1.0 + t.cos()) / (2.0 * t * t.sin())
    };
    let s = skew(phi);
    Matrix3::identity() - s * 0.5 + skew_mul(phi, &s) * c
}

/// Elastic wrench of spring `s` on its child, in world coordinates, applied at the child's
/// attachment origin: (point, force, moment). The parent receives the opposite wrench there.
pub fn spring_elastic_wrench(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    spring_elastic_wrench_at(model, s, &SpringState::new(model, poses, s))
}

/// [`spring_elastic_wrench`] at the spring's state `st` ([`SpringState::new`]).
#[inline]
pub fn spring_elastic_wrench_at(
    model: &Model,
    s: SpringId,
    st: &SpringState,
) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let sp = &model.springs;
    let (d, phi) = (st.displacement, st.rotation);
    let (rp, oc) = (st.parent_rotation, st.child_origin);
    let k = &sp.stiffness[s.0];
    let f_local = -k.component_mul(&d);
    let m = &sp.moment[s.0];
    let m_local = -Vector3::new(
        cubic_moment(&m[0], phi.x),
        cubic_moment(&m[1], phi.y),
        cubic_moment(&m[2], phi.z),
    );
    (oc, rp * f_local, rp * m_local)
}

/// Add the elastic generalized force of spring `s` to `q`.
pub fn add_spring_elastic(model: &Model, poses: &[Pose], s: SpringId, q: &mut [f64]) {
    add_spring_elastic_at(model, poses, s, &SpringState::new(model, poses, s), q);
}

/// [`add_spring_elastic`] with the spring's state `st` at `poses` ([`SpringState::new`]).
#[inline]
pub fn add_spring_elastic_at(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
    st: &SpringState,
    q: &mut [f64],
) {
    let (o, f, m) = spring_elastic_wrench_at(model, s, st);
    let sp = &model.springs;
    let (p, c) = (sp.parent[s.0], sp.child[s.0]);
    add_point_force(model, poses, c, &o, &f, q);
    add_torque(model, c, &m, q);
    add_point_force(model, poses, p, &o, &(-f), q);
    add_torque(model, p, &(-m), q);
}

/// Stiffness of spring `s`: `k[i][j]` is the derivative of the generalized force on body i
/// (0: child, 1: parent; six rows, [force; moment about its centre of mass]) with respect to a
/// small motion of body j (six columns: translation, then a world rotation about its centre of
/// mass), all other poses fixed. Analytic: the derivative [`add_spring_elastic`] takes for
/// dynamic bodies (a kinematic end's coupling is not differentiated; see
/// [`analytic_stiffness_applies`]).
pub fn spring_stiffness(model: &Model, poses: &[Pose], s: SpringId) -> [[Matrix6<f64>; 2]; 2] {
    spring_stiffness_at(model, poses, s, &SpringState::new(model, poses, s))
}

/// [`spring_stiffness`] with the spring's state `st` at `poses` ([`SpringState::new`]).
#[inline]
pub fn spring_stiffness_at(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
    st: &SpringState,
) -> [[Matrix6<f64>; 2]; 2] {
    spring_stiffness_rows_at(model, poses, s, st)
        .map(|col| col.map(|k| Matrix6::from_fn(|i, j| k[i][j])))
}

/// A 6 x 6 block by rows.
pub(crate) type Rows6 = [[f64; 6]; 6];

/// [`spring_stiffness_at`] with each block by rows (what the step's assembly adds row by row).
/// Always inlined: the step's assembly, built for AVX where the CPU has it, then builds this
/// for AVX too.
#[inline(always)]
pub(crate) fn spring_stiffness_rows_at(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
    st: &SpringState,
) -> [[Rows6; 2]; 2] {
    let sp = &model.springs;
    let (p, c) = (sp.parent[s.0], sp.child[s.0]);
    let oc = st.child_origin;
    let (d, phi) = (st.displacement, st.rotation);
    let rp = st.parent_matrix;
    let kd = &sp.stiffness[s.0];
    let mc = &sp.moment[s.0];
    let f = rp * (-kd.component_mul(&d));
    let m = rp
        * -Vector3::new(
            cubic_moment(&mc[0], phi.x),
            cubic_moment(&mc[1], phi.y),
            cubic_moment(&mc[2], phi.z),
        );
    let slope = Vector3::new(
        cubic_moment_slope(&mc[0], phi.x),
        cubic_moment_slope(&mc[1], phi.y),
        cubic_moment_slope(&mc[2], phi.z),
    );
    let st = mul_diagonal(&rp, kd) * rp.transpose();
    let tt = mul_diagonal(&rp, &slope) * so3_left_jacobian_inv(&phi) * rp.transpose();
    let com = |b: BodyId| poses[b.0].point(&model.bodies.com[b.0]);
    // The attachment's arms from the two centres of mass; `x` a skew (cross-product) matrix,
    // its products with others formed as cross products (`skew_mul`, `mul_skew`: the same
    // values as the products with the skew matrices).
    let (arm_c, arm_p) = (oc - com(c), oc - com(p));
    let (xrc, xf, xm) = (skew(&arm_c), skew(&f), skew(&m));
    let block = |lv: Matrix3<f64>, lw: Matrix3<f64>, av: Matrix3<f64>, aw: Matrix3<f64>| {
        let mut b = [[0.0; 6]; 6];
        for i in 0..3 {
            for j in 0..3 {
                b[i][j] = lv[(i, j)];
                b[i][3 + j] = lw[(i, j)];
                b[3 + i][j] = av[(i, j)];
                b[3 + i][3 + j] = aw[(i, j)];
            }
        }
        b
    };
    // Child motion (v, w) moves the child attachment by v + w x r_c and turns the relative
    // rotation by R_p^T w; parent motion moves the parent's material point there by
    // v + w x r_p and also turns R_p (so the world force and moment turn with it).
    let s_rc = mul_skew(&st, &arm_c);
    let s_rp = mul_skew(&st, &arm_p);
    let (xf_xrc, xrc_st, xrp_st) = (
        skew_mul(&f, &xrc),
        skew_mul(&arm_c, &st),
        skew_mul(&arm_p, &st),
    );
    let child_col = [
        block(-st, s_rc, -xrc_st, xf_xrc + skew_mul(&arm_c, &s_rc) - tt),
        block(
            st,
            -s_rc,
            xf + xrp_st,
            -xf_xrc - skew_mul(&arm_p, &s_rc) + tt,
        ),
    ];
    let lw = -xf - s_rp;
    let parent_col = [
        block(st, lw, xrc_st, skew_mul(&arm_c, &lw) - xm + tt),
        block(
            -st,
            -lw,
            -xf - xrp_st,
            skew_mul(&arm_p, &xf) + skew_mul(&arm_p, &s_rp) + xm - tt,
        ),
    ];
    [[child_col[0], parent_col[0]], [child_col[1], parent_col[1]]]
}

/// Stiffness of load `l` on its own body (six rows and columns as in [`spring_stiffness`]); only
/// the rotation columns are non-zero.
pub fn load_stiffness(model: &Model, poses: &[Pose], l: usize) -> Matrix6<f64> {
    let load = &model.loads[l];
    let pose = &poses[load.body.0];
    let arm = pose.point(&load.point) - pose.point(&model.bodies.com[load.body.0]);
    let rho = skew(&arm);
    let mut k = Matrix6::zeros();
    match load.frame {
        LoadFrame::World => {
            k.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&skew_mul(&load.force, &rho));
        }
        LoadFrame::Body => {
            let f = pose.matrix * load.force;
            let xf = skew(&f);
            k.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-xf));
            k.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(skew_mul(&f, &rho) - skew_mul(&arm, &xf)));
        }
    }
    k
}

/// True when [`spring_stiffness`] and [`load_stiffness`] give the model's whole elastic stiffness:
/// no spring or load acts on a kinematic body (whose coupling they do not differentiate).
pub fn analytic_stiffness_applies(model: &Model) -> bool {
    let kinematic = |b: BodyId| model.bodies.kind[b.0] == BodyKind::Kinematic;
    let sp = &model.springs;
    (0..sp.name.len()).all(|s| !kinematic(sp.parent[s]) && !kinematic(sp.child[s]))
        && model.loads.iter().all(|l| !kinematic(l.body))
}

/// Add the loads acting on `body` (all bodies when `None`) to `q`.
pub fn add_loads(model: &Model, poses: &[Pose], body: Option<BodyId>, q: &mut [f64]) {
    for l in &model.loads {
        if body.is_some_and(|b| b != l.body) {
            continue;
        }
        let pose = &poses[l.body.0];
        let r = pose.point(&l.point);
        let f = match l.frame {
            LoadFrame::World => l.force,
            LoadFrame::Body => pose.matrix * l.force,
        };
        add_point_force(model, poses, l.body, &r, &f, q);
    }
}

/// Add gravity (at each dynamic body's centre of mass) to `q`.
pub fn add_gravity(model: &Model, q: &mut [f64]) {
    for (k, b) in model.dynamic.iter().enumerate() {
        let f = model.gravity * model.bodies.mass[b.0];
        q[6 * k] += f.x;
        q[6 * k + 1] += f.y;
        q[6 * k + 2] += f.z;
    }
}

/// World inertia about the centre of mass of a dynamic body.
#[inline]
pub fn world_inertia(model: &Model, poses: &[Pose], body: BodyId) -> Matrix3<f64> {
    let r = &poses[body.0].matrix;
    r * model.bodies.inertia[body.0] * r.transpose()
}

/// Add the gyroscopic torque `-omega x (I omega)` of every dynamic body to `q`.
pub fn add_gyroscopic(model: &Model, poses: &[Pose], omega: &[Vector3<f64>], q: &mut [f64]) {
    for (k, b) in model.dynamic.iter().enumerate() {
        let w = omega[k];
        let t = -w.cross(&(world_inertia(model, poses, *b) * w));
        q[6 * k + 3] += t.x;
        q[6 * k + 4] += t.y;
        q[6 * k + 5] += t.z;
    }
}

/// Relative-twist rows of spring `s`: `rows[j]` (each `nv` long) maps generalized velocities to
/// component j of the child attachment's velocity relative to the parent's material point there
/// (j < 3, world), or of the relative angular velocity (j >= 3, world).
pub fn spring_twist_rows(model: &Model, poses: &[Pose], s: SpringId, rows: &mut [Vec<f64>; 6]) {
    let sp = &model.springs;
    let (p, c) = (sp.parent[s.0], sp.child[s.0]);
    let (_, _, oc, _) = spring_frames(model, poses, s);
    for (j, row) in rows.iter_mut().enumerate() {
        row.iter_mut().for_each(|x| *x = 0.0);
        let e = Vector3::ith(j % 3, 1.0);
        if j < 3 {
            add_point_force(model, poses, c, &oc, &e, row);
            add_point_force(model, poses, p, &oc, &(-e), row);
        } else {
            add_torque(model, c, &e, row);
            add_torque(model, p, &(-e), row);
        }
    }
}

/// World damping matrix (6 x 6 block diagonal, returned as its two 3 x 3 blocks) of spring `s`.
pub fn spring_damping_world(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
) -> (Matrix3<f64>, Matrix3<f64>) {
    spring_damping_world_at(model, s, &SpringState::new(model, poses, s))
}

/// [`spring_damping_world`] at the spring's state `st` ([`SpringState::new`]).
#[inline]
pub fn spring_damping_world_at(
    model: &Model,
    s: SpringId,
    st: &SpringState,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let sp = &model.springs;
    let r = st.parent_matrix;
    let ct = mul_diagonal(&r, &sp.damping[s.0]) * r.transpose();
    let cr = mul_diagonal(&r, &sp.rot_damping[s.0]) * r.transpose();
    (ct, cr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_moment_uses_degrees_and_sign() {
        let c = CubicMoment {
            positive: [0.0288, 0.0192, 1.248],
            negative: [0.0312, -0.1818, 1.1181],
        };
        let m = cubic_moment(&c, 2f64.to_radians());
        assert!((m - (0.0288 * 4.0 + 0.0192 * 2.0 + 1.248) * 2.0).abs() < 1e-12);
        let n = cubic_moment(&c, -2f64.to_radians());
        assert!((n - (0.0312 * 4.0 - 0.1818 * 2.0 + 1.1181) * -2.0).abs() < 1e-12);
    }
}
