//! Muscle path geometry: world path points (via points and wrap tangent points), path length, and
//! the generalized direction of the path (its length Jacobian) on the dynamic bodies.

use nalgebra::{UnitQuaternion, Vector3};

use crate::avx::avx_dispatch;
use crate::kinematics::Pose;
use crate::model::{BodyId, Model, PathElement, WrapKind, WrapSurface};
use crate::wrap::{wrap_cylinder, wrap_sphere, Wrapped};

/// How a path point connects to the next one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Link {
    /// A straight segment (the muscle pulls the two points together).
    Straight,
    /// Along a wrap surface; the value is the length on the surface, m. Both ends lie on the
    /// surface's body, so the segment exerts no net force between bodies.
    Arc(f64),
    /// The last point of the path.
    End,
}

/// One point of a muscle's current path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// World position, m.
    pub position: Vector3<f64>,
    /// Body the point is fixed to (for a tangent point: the wrap surface's body).
    pub body: BodyId,
    /// Connection to the next point.
    pub link: Link,
}

impl Default for PathPoint {
    fn default() -> Self {
        Self {
            position: Vector3::zeros(),
            body: BodyId(0),
            link: Link::End,
        }
    }
}

/// Reusable buffer for one muscle's path.
#[derive(Debug, Default, Clone)]
pub struct PathScratch {
    /// Points of the last computed path.
    pub points: Vec<PathPoint>,
}

/// Largest number of points a muscle's path can have (each wrap may add two tangent points).
pub fn max_points(model: &Model, m: usize) -> usize {
    model
        .muscles
        .path_of(m)
        .iter()
        .map(|e| match e {
            PathElement::Point { .. } => 1,
            PathElement::Wrap { .. } => 2,
        })
        .sum()
}

/// The dynamic bodies whose generalized forces muscle `m`'s path can ever act on, as a mask
/// (bit k: dynamic body k): the bodies of its points and wrap surfaces, and for a point on a
/// kinematic body, the bodies its motion follows. A superset of the touched blocks of any
/// posture's length Jacobian row.
pub fn reach_mask(model: &Model, m: usize) -> u64 {
    fn body_mask(model: &Model, body: BodyId) -> u64 {
        let b = &model.bodies;
        if let Some(k) = b.dof_index[body.0] {
            return 1 << k;
        }
        let Some(c) = model.couplings.iter().find(|c| c.body == body) else {
            return 0;
        };
        let sp = &model.springs;
        body_mask(model, c.parent)
            | body_mask(model, sp.child[c.spring.0])
            | body_mask(model, sp.parent[c.spring.0])
    }
    model
        .muscles
        .path_of(m)
        .iter()
        .map(|e| match e {
            PathElement::Point { body, .. } => body_mask(model, *body),
            PathElement::Wrap { surface, .. } => body_mask(model, model.wraps[surface.0].body),
        })
        .fold(0, |a, b| a | b)
}

avx_dispatch! {
    /// Compute muscle `m`'s world path into `out` (which must hold [`max_points`] entries). Returns
    /// the number of points written and the path length.
    ///
    /// Built for AVX when the CPU has it (detected at run time; the same operations, so the same
    /// bits), else the portable build.
    pub fn compute_path via compute_path_avx => compute_path_inline(
        model: &Model,
        poses: &[Pose],
        m: usize,
        out: &mut [PathPoint],
    ) -> (usize, f64)
}

#[inline(always)]
fn compute_path_inline(
    model: &Model,
    poses: &[Pose],
    m: usize,
    out: &mut [PathPoint],
) -> (usize, f64) {
    let elems = model.muscles.path_of(m);
    let mut n = 0usize;
    let mut length = 0.0;
    let mut k = 0usize;
    while k < elems.len() {
        match elems[k] {
            PathElement::Point { body, local } => {
                let position = poses[body.0].point(&local);
                if n > 0 {
                    length += (position - out[n - 1].position).norm();
                }
                out[n] = PathPoint {
                    position,
                    body,
                    link: Link::End,
                };
                if n > 0 && out[n - 1].link == Link::End {
                    out[n - 1].link = Link::Straight;
                }
                n += 1;
                k += 1;
            }
            PathElement::Wrap { surface, side } => {
                // Validation guarantees a point before and after.
                let next = match elems[k + 1] {
                    PathElement::Point { body, local } => poses[body.0].point(&local),
                    PathElement::Wrap { .. } => unreachable!("validated: no consecutive wraps"),
                };
                let prev = out[n - 1].position;
                let ws = &model.wraps[surface.0];
                let frame = SurfaceFrame::of(ws, poses);
                if let Some(w) = frame.wrap(ws, side.as_ref(), &prev, &next) {
                    length += (w.t1 - prev).norm() + w.arc_length;
                    out[n - 1].link = Link::Straight;
                    out[n] = PathPoint {
                        position: w.t1,
                        body: ws.body,
                        link: Link::Arc(w.arc_length),
                    };
                    out[n + 1] = PathPoint {
                        position: w.t2,
                        body: ws.body,
                        link: Link::End,
                    };
                    n += 2;
                }
                k += 1;
            }
        }
    }
    (n, length)
}

/// A wrap surface's world frame at some poses: its centre and its rotation (the surface's
/// own frame, cylinder axis = local z, in world coordinates).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SurfaceFrame {
    /// Centre, m.
    centre: Vector3<f64>,
    /// Rotation from the surface's frame to the world.
    rotation: UnitQuaternion<f64>,
}

impl Default for SurfaceFrame {
    fn default() -> Self {
        Self {
            centre: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }
}

impl SurfaceFrame {
    /// Surface `ws`'s frame at `poses`.
    #[inline(always)]
    pub(crate) fn of(ws: &WrapSurface, poses: &[Pose]) -> Self {
        let bp = &poses[ws.body.0];
        Self {
            centre: bp.point(&ws.position),
            rotation: bp.rotation * ws.rotation,
        }
    }

    /// The path from `prev` to `next` (world points) over surface `ws` in this frame: its tangent
    /// points in world coordinates and the length on the surface, or `None` where the straight
    /// line clears the surface.
    #[inline(always)]
    pub(crate) fn wrap(
        &self,
        ws: &WrapSurface,
        side: Option<&Vector3<f64>>,
        prev: &Vector3<f64>,
        next: &Vector3<f64>,
    ) -> Option<Wrapped> {
        let (centre, rot) = (self.centre, self.rotation);
        let (pl, ql) = (
            rot.inverse() * (prev - centre),
            rot.inverse() * (next - centre),
        );
        let w = match ws.kind {
            WrapKind::Cylinder => wrap_cylinder(&pl, &ql, side, ws.radius),
            WrapKind::Sphere => wrap_sphere(&pl, &ql, side, ws.radius),
        }?;
        Some(Wrapped {
            t1: centre + rot * w.t1,
            t2: centre + rot * w.t2,
            arc_length: w.arc_length,
        })
    }
}

/// Path length of muscle `m` at the given poses.
pub fn muscle_length(model: &Model, poses: &[Pose], m: usize, scratch: &mut PathScratch) -> f64 {
    let cap = max_points(model, m);
    if scratch.points.len() < cap {
        scratch.points.resize(cap, PathPoint::default());
    }
    compute_path(model, poses, m, &mut scratch.points).1
}
