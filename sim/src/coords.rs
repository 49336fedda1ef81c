//! Generalized coordinates: six velocities per dynamic body, `[v_com (world), omega (world)]`,
//! in the order of [`Model::dynamic`]. This module maps a force at a world point on any body
//! into generalized forces (the transpose of the point's velocity Jacobian), including points on
//! kinematic bodies, whose motion follows the bodies they ride on.

use nalgebra::Vector3;

use crate::kinematics::{spring_frames, Pose};
use crate::model::{BodyId, BodyKind, Model};

/// Add the generalized force of a world force `f` applied at world point `r` on `body` to `q`
/// (length `nv`). Equivalently, add `J_r^T f`, where `J_r` maps generalized velocities to the
/// point's velocity. Fixed bodies absorb the force.
pub fn add_point_force(
    model: &Model,
    poses: &[Pose],
    body: BodyId,
    r: &Vector3<f64>,
    f: &Vector3<f64>,
    q: &mut [f64],
) {
    let com = |b: BodyId| poses[b.0].point(&model.bodies.com[b.0]);
    let frame = |i: usize| coupling_frame(model, poses, i);
    map_point_force(model, &com, &frame, body, r, f, q);
}

/// World frame of coupling `i` that its force map needs: (the extra rotation's axis, the
/// kinematic body's origin, the driving spring component's axis).
fn coupling_frame(model: &Model, poses: &[Pose], i: usize) -> CouplingFrame {
    let c = &model.couplings[i];
    let (_, rap, _, _) = spring_frames(model, poses, c.spring);
    (
        poses[c.parent.0].matrix * c.axis,
        poses[c.body.0].position,
        rap * Vector3::ith(c.component, 1.0),
    )
}

/// (world axis, body origin, world spring axis) of a kinematic coupling.
pub(crate) type CouplingFrame = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// The one point-force map, with the pose-derived quantities supplied by the caller: `com(b)` is
/// body `b`'s world centre of mass, `frame(i)` coupling `i`'s [`CouplingFrame`].
fn map_point_force(
    model: &Model,
    com: &impl Fn(BodyId) -> Vector3<f64>,
    frame: &impl Fn(usize) -> CouplingFrame,
    body: BodyId,
    r: &Vector3<f64>,
    f: &Vector3<f64>,
    q: &mut [f64],
) {
    match model.bodies.kind[body.0] {
        BodyKind::Fixed => {}
        BodyKind::Dynamic => {
            let Some(k) = model.bodies.dof_index[body.0] else {
                return;
            };
            add_force_and_moment(q, 6 * k, f, &(r - com(body)).cross(f));
        }
        BodyKind::Kinematic => {
            let Some(i) = model.couplings.iter().position(|c| c.body == body) else {
                return;
            };
            let c = &model.couplings[i];
            // Rigid part: the point moves with the parent.
            map_point_force(model, com, frame, c.parent, r, f, q);
            // Extra rotation: theta = ratio * phi_k, with phi the spring's rotation vector in its
            // parent attachment frame; d(phi)/dt ~ R_ap^T (omega_child - omega_parent) (exact at
            // small spring rotations, which the lumbar joints stay near).
            let (axis_w, origin, e) = frame(i);
            let s = c.ratio * axis_w.cross(&(r - origin)).dot(f);
            if s == 0.0 {
                return;
            }
            let sp = &model.springs;
            add_torque(model, sp.child[c.spring.0], &(e * s), q);
            add_torque(model, sp.parent[c.spring.0], &(-e * s), q);
        }
    }
}

/// [`add_point_force`] with what it derives from the poses computed once: each body's world
/// centre of mass and each kinematic coupling's frame. For the hot loop over muscle path
/// segments; same arithmetic, so the same bits. Refresh with [`ForceMap::update`] after the poses
/// change (no allocation after [`ForceMap::new`]).
#[derive(Debug, Clone)]
pub struct ForceMap {
    /// World centre of mass per body (used for dynamic bodies), `[n_bodies]`.
    com: Vec<Vector3<f64>>,
    /// Per coupling, its [`CouplingFrame`], `[n_couplings]`.
    coupling: Vec<CouplingFrame>,
    /// Per body, how a force on it maps (the direct paths of [`ForceMap::add`]), `[n_bodies]`.
    target: Vec<Target>,
}

/// Where [`ForceMap::add`] sends a force on a body ([`Target::of`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Target {
    /// A dynamic body, with its first generalized velocity.
    Dynamic(usize),
    /// A fixed body (absorbs the force), or a dynamic body without coordinates.
    Nothing,
    /// A kinematic body: through [`map_point_force`].
    Kinematic,
}

impl Target {
    /// The target of a force on `body` of `model`.
    pub(crate) fn of(model: &Model, body: BodyId) -> Self {
        match model.bodies.kind[body.0] {
            BodyKind::Dynamic => match model.bodies.dof_index[body.0] {
                Some(k) => Target::Dynamic(6 * k),
                None => Target::Nothing,
            },
            BodyKind::Fixed => Target::Nothing,
            BodyKind::Kinematic => Target::Kinematic,
        }
    }
}

impl ForceMap {
    /// A map for `model` (call [`ForceMap::update`] before use).
    pub fn new(model: &Model) -> Self {
        Self {
            com: vec![Vector3::zeros(); model.bodies.name.len()],
            coupling: vec![
                (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
                model.couplings.len()
            ],
            target: (0..model.bodies.name.len())
                .map(|b| Target::of(model, BodyId(b)))
                .collect(),
        }
    }

    /// World centre of mass of `body` at the poses of the last [`ForceMap::update`].
    #[inline]
    pub fn com(&self, body: BodyId) -> Vector3<f64> {
        self.com[body.0]
    }

    /// Coupling `i`'s frame at the poses of the last [`ForceMap::update`].
    #[inline]
    pub(crate) fn coupling(&self, i: usize) -> CouplingFrame {
        self.coupling[i]
    }

    /// Recompute from `poses`.
    pub fn update(&mut self, model: &Model, poses: &[Pose]) {
        for (b, c) in self.com.iter_mut().enumerate() {
            *c = poses[b].point(&model.bodies.com[b]);
        }
        for (i, slot) in self.coupling.iter_mut().enumerate() {
            *slot = coupling_frame(model, poses, i);
        }
    }

    /// Add the generalized force of a world force `f` at world point `r` on `body` to `q`, as
    /// [`add_point_force`] does.
    #[inline]
    pub fn add(
        &self,
        model: &Model,
        body: BodyId,
        r: &Vector3<f64>,
        f: &Vector3<f64>,
        q: &mut [f64],
    ) {
        self.add_to(self.target[body.0], model, body, r, f, q);
    }

    /// [`ForceMap::add`] with `body`'s target known (`Target::of(model, body)`), for callers
    /// that keep it beside the point.
    #[inline(always)]
    pub(crate) fn add_to(
        &self,
        target: Target,
        model: &Model,
        body: BodyId,
        r: &Vector3<f64>,
        f: &Vector3<f64>,
        q: &mut [f64],
    ) {
        match target {
            Target::Dynamic(o) => {
                // The dynamic-body case of `map_point_force`, without its look-ups.
                add_force_and_moment(q, o, f, &(r - self.com[body.0]).cross(f));
            }
            Target::Nothing => {}
            Target::Kinematic => {
                let com = |b: BodyId| self.com[b.0];
                let frame = |i: usize| self.coupling[i];
                map_point_force(model, &com, &frame, body, r, f, q);
            }
        }
    }
}

/// `q[o..o + 6] += [f, t]`: a force and a moment on the body whose generalized velocities start
/// at `o`.
#[inline(always)]
fn add_force_and_moment(q: &mut [f64], o: usize, f: &Vector3<f64>, t: &Vector3<f64>) {
    let qs: &mut [f64; 6] = (&mut q[o..o + 6]).try_into().expect("six");
    qs[0] += f.x;
    qs[1] += f.y;
    qs[2] += f.z;
    qs[3] += t.x;
    qs[4] += t.y;
    qs[5] += t.z;
}

/// Add a pure torque (world) on a dynamic body; ignored for other bodies.
pub fn add_torque(model: &Model, body: BodyId, t: &Vector3<f64>, q: &mut [f64]) {
    if let Some(k) = model.bodies.dof_index[body.0] {
        let o = 6 * k + 3;
        q[o] += t.x;
        q[o + 1] += t.y;
        q[o + 2] += t.z;
    }
}
