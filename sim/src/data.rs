//! Per-simulation state and preallocated scratch (MuJoCo's `mjData`): everything that changes
//! while a simulation runs. One `Data` per environment; the [`Model`] is shared.

use nalgebra::{UnitQuaternion, Vector3};

use crate::kinematics::{reference_poses, update_kinematic_bodies, Pose};
use crate::model::{BodyId, BodyKind, Model};
use crate::path::PathPoint;

/// Why a simulation was declared diverged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Divergence {
    /// A state value became NaN or infinite.
    NonFinite,
    /// A body moved faster than [`crate::SimParams::divergence_speed`].
    Speed,
    /// A body moved further than [`crate::SimParams::divergence_distance`] from its reference.
    Distance,
    /// The implicit step's linear system was singular.
    Singular,
}

/// State and scratch of one simulation.
///
/// Invariant: after [`Data::new`], [`Data::reset`], [`crate::forward`] and [`crate::step`], the
/// derived arrays (kinematic-body poses, paths, muscle lengths, velocities and forces) match the
/// state arrays.
#[derive(Debug, Clone)]
pub struct Data {
    /// Simulated time, s.
    pub time: f64,
    /// Steps taken since the last reset.
    pub steps: u64,
    /// World pose of every body, `[n_bodies]` (state for dynamic bodies; derived for kinematic).
    pub poses: Vec<Pose>,
    /// Linear velocity of each dynamic body's centre of mass, world, m/s, `[n_dynamic]`.
    pub com_velocity: Vec<Vector3<f64>>,
    /// Angular velocity of each dynamic body, world, rad/s, `[n_dynamic]`.
    pub angular_velocity: Vec<Vector3<f64>>,
    /// Muscle activations in [0, 1], `[n_muscles]`.
    pub activation: Vec<f64>,
    /// Excitations applied in the last step (after clipping), `[n_muscles]`.
    pub excitation: Vec<f64>,
    /// Set when the simulation diverged; `step` then does nothing until a reset.
    pub divergence: Option<Divergence>,

    /// Muscle path length, m, `[n_muscles]` (written by `forward`).
    pub muscle_length: Vec<f64>,
    /// Muscle lengthening speed, m/s, `[n_muscles]` (written by `forward`).
    pub muscle_velocity: Vec<f64>,
    /// Tendon force, N, `[n_muscles]` (written by `forward`).
    pub muscle_force: Vec<f64>,
    /// Force parts and derivatives at the current length and speed, `[n_muscles]` (written by
    /// `forward`): each muscle's tendon force per unit activation (`gain`), passive force
    /// (`passive`), normalized fiber length (`fiber_length`) and their derivatives.
    pub muscle_parts: Vec<crate::muscle::TendonParts>,
    /// Room for one muscle's path points while the path stage takes its length and Jacobian
    /// row (as many as the widest path slot). The points are not kept: written for every
    /// muscle at every step and read back only by a state snapshot, they would be some 30 kB of
    /// stores per step, out of the cache among many simulations stepped in turn
    /// (docs/benchmarks-history.md); [`Data::muscle_path`] computes them again.
    pub(crate) path_scratch: Vec<PathPoint>,
    /// The model's layout (path slots, reach masks, unpacked paths, pair lists), shared by the
    /// simulations of one model.
    pub(crate) layout: std::sync::Arc<crate::layout::Layout>,
    /// Length Jacobian rows (d length / d generalized velocity), `[n_muscles * nv]` row-major.
    pub length_jacobian: Vec<f64>,
    /// Bit k set when muscle m's path touches dynamic body k, `[n_muscles]`.
    pub touched: Vec<u64>,
    /// Scratch: each spring's frames and deflection at the poses of the step being assembled,
    /// `[n_springs]`.
    pub(crate) spring_states: Vec<crate::kinematics::SpringState>,

    /// Scratch: FDAT's copy of the step's system, `[nv * nv]`, factored in place by its
    /// linearization (`fdat::linearize`). A step assembles and factors its own system in the
    /// stepping thread's scratch (`integrator`), not here.
    pub(crate) system: Vec<f64>,
    /// Scratch: the LU pivots of `system`, `[nv]`.
    pub(crate) pivots: Vec<usize>,
    /// Scratch: right-hand side / solution, `[nv]`.
    pub(crate) rhs: Vec<f64>,
    /// Scratch: generalized forces, `[nv]`.
    pub(crate) force: Vec<f64>,
    /// Scratch: generalized velocities at the start of the step, `[nv]`.
    pub(crate) velocity: Vec<f64>,
    /// Scratch: poses for finite differences, `[n_bodies]`.
    pub(crate) fd_poses: Vec<Pose>,
    /// Scratch: the point-force map of the current poses (refreshed by `path_update`).
    pub(crate) force_map: crate::coords::ForceMap,
    /// Scratch: each wrap surface's world frame at the current poses (refreshed by
    /// `path_update` for the wrapping paths), `[n_wraps]`.
    pub(crate) wrap_frames: Vec<crate::path::SurfaceFrame>,
}

impl Data {
    /// A simulation of `model` in its reference pose, at rest, with zero activation.
    pub fn new(model: &Model) -> Data {
        Data::with_layout(
            model,
            std::sync::Arc::new(crate::layout::Layout::new(model)),
        )
    }

    /// [`Data::new`] sharing the layout of every other simulation of `model`: environments
    /// (`crate::env::Env`) use this, so a server holds one layout per model.
    pub fn new_shared(model: &std::sync::Arc<Model>) -> Data {
        Data::with_layout(model, crate::layout::Layout::shared(model))
    }

    /// [`Data::new`] with `layout` (`Layout::new(model)`, or a shared copy of it).
    fn with_layout(model: &Model, layout: std::sync::Arc<crate::layout::Layout>) -> Data {
        let nm = model.num_muscles();
        let nd = model.num_dynamic();
        let nv = model.nv();
        let widest = (layout.path_slot.windows(2).map(|w| w[1] - w[0]).max()).unwrap_or(0);
        let poses = reference_poses(model);
        let spring_states = (0..model.springs.name.len())
            .map(|s| crate::kinematics::SpringState::new(model, &poses, crate::model::SpringId(s)))
            .collect();
        let mut data = Data {
            time: 0.0,
            steps: 0,
            fd_poses: poses.clone(),
            force_map: crate::coords::ForceMap::new(model),
            wrap_frames: vec![crate::path::SurfaceFrame::default(); model.wraps.len()],
            poses,
            com_velocity: vec![Vector3::zeros(); nd],
            angular_velocity: vec![Vector3::zeros(); nd],
            activation: vec![0.0; nm],
            excitation: vec![0.0; nm],
            divergence: None,
            muscle_length: vec![0.0; nm],
            muscle_velocity: vec![0.0; nm],
            muscle_force: vec![0.0; nm],
            muscle_parts: vec![crate::muscle::TendonParts::default(); nm],
            path_scratch: vec![PathPoint::default(); widest],
            layout,
            length_jacobian: vec![0.0; nm * nv],
            touched: vec![0; nm],
            spring_states,
            system: vec![0.0; nv * nv],
            pivots: vec![0; nv],
            rhs: vec![0.0; nv],
            force: vec![0.0; nv],
            velocity: vec![0.0; nv],
        };
        crate::forward(model, &mut data);
        data
    }

    /// Back to the reference pose, at rest, zero activation and excitation, time 0.
    pub fn reset(&mut self, model: &Model) {
        self.reset_state(model);
        crate::forward(model, self);
    }

    /// [`Data::reset`] without bringing the derived arrays up to date (call
    /// [`crate::forward`] after changing the state further).
    pub(crate) fn reset_state(&mut self, model: &Model) {
        let fresh = reference_poses(model);
        self.poses.copy_from_slice(&fresh);
        self.com_velocity
            .iter_mut()
            .for_each(|v| *v = Vector3::zeros());
        self.angular_velocity
            .iter_mut()
            .for_each(|v| *v = Vector3::zeros());
        self.activation.iter_mut().for_each(|a| *a = 0.0);
        self.excitation.iter_mut().for_each(|a| *a = 0.0);
        self.time = 0.0;
        self.steps = 0;
        self.divergence = None;
    }

    /// World position of a body's centre of mass.
    pub fn com_position(&self, model: &Model, body: BodyId) -> Vector3<f64> {
        self.poses[body.0].point(&model.bodies.com[body.0])
    }

    /// Linear velocity of a body's origin and its angular velocity (world), zero for fixed
    /// bodies. Kinematic bodies report zero as well (their motion is derived).
    pub fn body_velocity(&self, model: &Model, body: BodyId) -> (Vector3<f64>, Vector3<f64>) {
        match model.bodies.dof_index[body.0] {
            Some(k) => {
                let w = self.angular_velocity[k];
                let r = self.poses[body.0].position - self.com_position(model, body);
                (self.com_velocity[k] + w.cross(&r), w)
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        }
    }

    /// Set a dynamic body's pose and velocity (of its origin, world) and refresh nothing else;
    /// call [`crate::forward`] after setting all bodies. Fixed and kinematic bodies cannot be set.
    pub fn set_body_state(
        &mut self,
        model: &Model,
        body: BodyId,
        position: Vector3<f64>,
        orientation: UnitQuaternion<f64>,
        velocity: Vector3<f64>,
        angular_velocity: Vector3<f64>,
    ) -> Result<(), &'static str> {
        let Some(k) = model.bodies.dof_index[body.0] else {
            return Err("only dynamic bodies can be set");
        };
        self.poses[body.0] = Pose::new(position, orientation);
        let r = self.poses[body.0].position - self.com_position(model, body);
        self.com_velocity[k] = velocity - angular_velocity.cross(&r);
        self.angular_velocity[k] = angular_velocity;
        Ok(())
    }

    /// Set every body's pose directly (kinematic bodies included, as a geometry probe: the
    /// kinematic rules are not applied) and recompute the muscle paths. Used to compare path
    /// geometry against another simulator.
    pub fn set_poses_for_geometry(&mut self, model: &Model, poses: &[(BodyId, Pose)]) {
        for (b, p) in poses {
            self.poses[b.0] = *p;
        }
        crate::path_update(model, self);
    }

    /// Recompute kinematic-body poses from the dynamic bodies.
    pub fn update_kinematic_bodies(&mut self, model: &Model) {
        update_kinematic_bodies(model, &mut self.poses);
    }

    /// First path slot of each muscle, `[n_muscles + 1]`: muscle m has at most
    /// `path_slots()[m + 1] - path_slots()[m]` path points at any posture.
    pub fn path_slots(&self) -> &[usize] {
        &self.layout.path_slot
    }

    /// Current world path points of muscle `m` at the poses in `self.poses` (with the kinematic
    /// bodies where the last forward stage put them): the points the path stage took its length
    /// and Jacobian row from, computed again by the same function, so the same bits.
    pub fn muscle_path(&self, model: &Model, m: usize) -> Vec<PathPoint> {
        let (a, b) = (self.layout.path_slot[m], self.layout.path_slot[m + 1]);
        let mut out = vec![PathPoint::default(); b - a];
        let (n, _) = crate::path::compute_path(model, &self.poses, m, &mut out);
        out.truncate(n);
        out
    }

    /// True for a body kind that the dynamics moves.
    pub fn is_dynamic(model: &Model, body: BodyId) -> bool {
        model.bodies.kind[body.0] == BodyKind::Dynamic
    }
}
