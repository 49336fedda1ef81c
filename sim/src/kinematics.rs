//! Kinematics: body poses (dynamic bodies from the state, kinematic bodies from their rules) and
//! the relative frames of the frame springs.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::model::{BodyKind, Model, SpringId};

/// World pose of a body frame, with its rotation matrix cached for fast point transforms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position of the body origin, m.
    pub position: Vector3<f64>,
    /// Orientation.
    pub rotation: UnitQuaternion<f64>,
    /// `rotation` as a matrix.
    pub matrix: Matrix3<f64>,
}

impl Pose {
    /// Pose from position and orientation.
    pub fn new(position: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self {
            position,
            rotation,
            matrix: rotation.to_rotation_matrix().into_inner(),
        }
    }

    /// World coordinates of a point given in body coordinates.
    #[inline]
    pub fn point(&self, local: &Vector3<f64>) -> Vector3<f64> {
        self.position + self.matrix * local
    }
}

/// Poses of every body in the reference pose (kinematic bodies included).
pub fn reference_poses(model: &Model) -> Vec<Pose> {
    let b = &model.bodies;
    let mut poses: Vec<Pose> = (0..b.name.len())
        .map(|i| Pose::new(b.ref_position[i], b.ref_orientation[i]))
        .collect();
    update_kinematic_bodies(model, &mut poses);
    poses
}

/// World frames of a spring's two attachments: (parent origin, parent rotation, child origin,
/// child rotation).
#[inline]
pub fn spring_frames(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
) -> (
    Vector3<f64>,
    UnitQuaternion<f64>,
    Vector3<f64>,
    UnitQuaternion<f64>,
) {
    let sp = &model.springs;
    let (p, c) = (&poses[sp.parent[s.0].0], &poses[sp.child[s.0].0]);
    (
        p.point(&sp.parent_offset[s.0]),
        p.rotation * sp.parent_rotation[s.0],
        c.point(&sp.child_offset[s.0]),
        c.rotation * sp.child_rotation[s.0],
    )
}

/// Displacement (m) and rotation vector (rad) of a spring's child attachment relative to its
/// parent attachment, both in the parent attachment's frame.
#[inline]
pub fn spring_deflection(
    model: &Model,
    poses: &[Pose],
    s: SpringId,
) -> (Vector3<f64>, Vector3<f64>) {
    let (op, rp, oc, rc) = spring_frames(model, poses, s);
    deflection_of(op, rp, oc, rc)
}

/// Everything about a spring's two attachments that its forces and their derivatives use,
/// computed once from the poses ([`SpringState::new`]): [`spring_frames`], the rotation matrix of
/// the parent attachment, and [`spring_deflection`] (the same operations, so the same bits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringState {
    /// Parent attachment origin (world).
    pub parent_origin: Vector3<f64>,
    /// Parent attachment orientation.
    pub parent_rotation: UnitQuaternion<f64>,
    /// `parent_rotation` as a matrix.
    pub parent_matrix: Matrix3<f64>,
    /// Child attachment origin (world).
    pub child_origin: Vector3<f64>,
    /// Child attachment orientation.
    pub child_rotation: UnitQuaternion<f64>,
    /// Displacement of the child attachment in the parent attachment's frame, m.
    pub displacement: Vector3<f64>,
    /// Rotation vector of the child attachment relative to the parent's, rad.
    pub rotation: Vector3<f64>,
}

impl SpringState {
    /// The state of spring `s` at `poses`.
    #[inline]
    pub fn new(model: &Model, poses: &[Pose], s: SpringId) -> Self {
        let (op, rp, oc, rc) = spring_frames(model, poses, s);
        let (displacement, rotation) = deflection_of(op, rp, oc, rc);
        Self {
            parent_origin: op,
            parent_rotation: rp,
            parent_matrix: rp.to_rotation_matrix().into_inner(),
            child_origin: oc,
            child_rotation: rc,
            displacement,
            rotation,
        }
    }
}

/// [`spring_deflection`] from the attachment frames.
#[inline(always)]
fn deflection_of(
    op: Vector3<f64>,
    rp: UnitQuaternion<f64>,
    oc: Vector3<f64>,
    rc: UnitQuaternion<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let rel = rp.inverse() * rc;
    (rp.inverse() * (oc - op), rel.scaled_axis())
}

/// Recompute the poses of the kinematic bodies from the bodies they ride on.
pub fn update_kinematic_bodies(model: &Model, poses: &mut [Pose]) {
    for c in &model.couplings {
        let (_, phi) = spring_deflection(model, poses, c.spring);
        let theta = c.ratio * phi[c.component];
        let parent = poses[c.parent.0];
        let extra = UnitQuaternion::from_scaled_axis(c.axis * theta);
        poses[c.body.0] = Pose::new(parent.point(&c.offset), parent.rotation * extra);
    }
}

/// True when the body moves with the dynamics or rides on a body that does.
pub fn is_moving(model: &Model, body: usize) -> bool {
    model.bodies.kind[body] != BodyKind::Fixed
}
