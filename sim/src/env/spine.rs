//! The paper's target-reaching task on the lumbar spine: targets for L1..L5, the distance d, and
//! the observation.

use std::sync::{Arc, OnceLock};

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::{
    ConfigError, EnvConfig, ObservationMode, TargetRange, TargetSampling, TrackingScale,
    MAX_TARGET_TRIES,
};
use super::hold_grid::HoldGrid;
use super::space::BoxSpace;
use super::task::{DistanceUnit, Target, TargetState, Task, TaskKind};
use crate::fdat::approach::Approach;
use crate::math::{angle_between, quat_to_wxyz};
use crate::model::derived::DerivedCache;
use crate::model::{BodyId, Model};
use crate::Data;

/// The tracked bodies, top to bottom.
pub const BODIES: [&str; 5] = ["L1", "L2", "L3", "L4", "L5"];
/// Fraction of L1's target rotation that L1..L5 take.
pub const SHARE: [f64; 5] = [1.0, 0.8, 0.6, 0.4, 0.2];
/// Observation bound on angular velocities, rad/s (values are clipped into the space).
pub const MAX_ANGULAR_VELOCITY: f32 = 50.0;
/// Observation bound on positions, m.
pub const MAX_POSITION: f32 = 2.0;

/// A target posture of L1, in degrees (see [`target_rotation`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpineTarget {
    /// Flexion, + bends forward.
    pub flexion_deg: f64,
    /// Lateral bending, + bends to the right.
    pub lateral_bending_deg: f64,
    /// Axial rotation, + turns the front to the left.
    pub axial_rotation_deg: f64,
}

/// L1's target rotation relative to its reference orientation, composed in the sacrum frame:
/// flexion about z (positive flexion = negative z rotation), then lateral bending about x, then
/// axial rotation about y.
pub fn target_rotation(t: &SpineTarget) -> UnitQuaternion<f64> {
    let flex = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -t.flexion_deg.to_radians());
    let lat =
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t.lateral_bending_deg.to_radians());
    let axial =
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), t.axial_rotation_deg.to_radians());
    axial * lat * flex
}

/// Task state for the spine.
#[derive(Debug, Clone)]
pub struct SpineTask {
    /// Ids of L1..L5.
    pub bodies: [BodyId; 5],
    /// Current target posture.
    pub target: SpineTarget,
    /// World target orientations of L1..L5.
    pub target_orientation: [UnitQuaternion<f64>; 5],
    /// The hold grid of the environment's target range, if it varies along one axis (found at
    /// the first holdable draw, with the key it was found for).
    hold_grid: OnceLock<(GridKey, Option<AxisGrid>)>,
}

/// What a hold grid is for: the target range's six ends, then the activation limit, as bits.
type GridKey = [u64; 7];

/// The one axis a target range varies along (0 flexion, 1 lateral bending, 2 axial rotation)
/// and the shared grid of its holdable answers.
type AxisGrid = (usize, Arc<HoldGrid>);

/// The hold grids of every model and range in use, shared by the tasks that draw from them.
static HOLD_GRIDS: DerivedCache<GridKey, HoldGrid> = DerivedCache::new();

/// The angles of `t` in axis order (flexion, lateral bending, axial rotation).
fn axes(t: &SpineTarget) -> [f64; 3] {
    [t.flexion_deg, t.lateral_bending_deg, t.axial_rotation_deg]
}

/// `t` with its angle on `axis` set to `x`.
fn with_axis(t: &SpineTarget, axis: usize, x: f64) -> SpineTarget {
    let mut a = axes(t);
    a[axis] = x;
    SpineTarget {
        flexion_deg: a[0],
        lateral_bending_deg: a[1],
        axial_rotation_deg: a[2],
    }
}

/// The ranges of `r` in axis order.
fn range_axes(r: &TargetRange) -> [[f64; 2]; 3] {
    [r.flexion_deg, r.lateral_bending_deg, r.axial_rotation_deg]
}

/// The axis and range of a target range that varies along exactly one axis.
fn one_axis(r: &TargetRange) -> Option<(usize, [f64; 2])> {
    let ranges = range_axes(r);
    let mut varying = (0..3).filter(|&i| ranges[i][1] > ranges[i][0]);
    match (varying.next(), varying.next()) {
        (Some(i), None) => Some((i, ranges[i])),
        _ => None,
    }
}

impl SpineTask {
    /// Task for a model that has bodies L1..L5.
    pub fn new(model: &Model) -> Option<SpineTask> {
        let mut bodies = [BodyId(0); 5];
        for (i, n) in BODIES.iter().enumerate() {
            bodies[i] = model.body_id(n)?;
        }
        let mut t = SpineTask {
            bodies,
            target: SpineTarget {
                flexion_deg: 0.0,
                lateral_bending_deg: 0.0,
                axial_rotation_deg: 0.0,
            },
            target_orientation: [UnitQuaternion::identity(); 5],
            hold_grid: OnceLock::new(),
        };
        t.set_target(model, t.target);
        Some(t)
    }

    /// The shared hold grid for draws from `cfg`'s target range, when it varies along one axis
    /// (`super::hold_grid`).
    fn hold_grid(&self, model: &Arc<Model>, cfg: &EnvConfig) -> Option<AxisGrid> {
        let r = &cfg.target_range;
        let mut key: GridKey = [cfg.hold_max_activation.to_bits(); 7];
        for (k, end) in key.iter_mut().zip(range_axes(r).as_flattened()) {
            *k = end.to_bits();
        }
        let find = || {
            let (axis, [lo, hi]) = one_axis(r)?;
            Some((
                axis,
                HOLD_GRIDS.get_or_make(model, key, || HoldGrid::new(lo, hi)),
            ))
        };
        // An environment's configuration is fixed, so its task finds its grid once.
        match self.hold_grid.get_or_init(|| (key, find())) {
            (k, found) if *k == key => found.clone(),
            _ => find(),
        }
    }

    /// Draw a target uniformly from the configured ranges.
    pub fn draw_uniform(cfg: &EnvConfig, rng: &mut impl Rng) -> SpineTarget {
        let mut u = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..=r[1])
            } else {
                r[0]
            }
        };
        SpineTarget {
            flexion_deg: u(cfg.target_range.flexion_deg),
            lateral_bending_deg: u(cfg.target_range.lateral_bending_deg),
            axial_rotation_deg: u(cfg.target_range.axial_rotation_deg),
        }
    }

    /// Set the target; L2..L5 take 4/5 .. 1/5 of L1's rotation vector.
    pub fn set_target(&mut self, model: &Model, target: SpineTarget) {
        self.target = target;
        self.target_orientation = self.orientations(model, &target);
    }

    /// World orientations of L1..L5 at `target`.
    fn orientations(&self, model: &Model, target: &SpineTarget) -> [UnitQuaternion<f64>; 5] {
        let rv = target_rotation(target).scaled_axis();
        std::array::from_fn(|i| {
            let r = UnitQuaternion::from_scaled_axis(rv * SHARE[i]);
            r * model.bodies.ref_orientation[self.bodies[i].0]
        })
    }

    /// A simulation at rest in the target posture: L1..L5 at their target orientations, every
    /// spring without translational deflection (see [`crate::statics`]).
    pub fn target_posture(&self, model: &Model) -> Data {
        let mut data = Data::new(model);
        self.place(model, &self.target_orientation, &mut data);
        data
    }

    /// [`SpineTask::target_posture`] of L1..L5 at `orientation`, into `data`.
    fn place(&self, model: &Model, orientation: &[UnitQuaternion<f64>; 5], data: &mut Data) {
        crate::statics::place_on_springs_in(model, data, |b| {
            match self.bodies.iter().position(|x| *x == b) {
                Some(i) => orientation[i],
                None => model.bodies.ref_orientation[b.0],
            }
        })
    }

    /// Distance d (radians): the root of the summed squared angles between each body and its
    /// target.
    pub fn distance_rad(&self, data: &Data) -> f64 {
        (0..5)
            .map(|i| {
                angle_between(
                    &data.poses[self.bodies[i].0].rotation,
                    &self.target_orientation[i],
                )
                .powi(2)
            })
            .sum::<f64>()
            .sqrt()
    }

    /// Observation space for a mode.
    pub fn space(mode: ObservationMode, n_muscles: usize) -> BoxSpace {
        let mut low = vec![-1.0f32; 40];
        let mut high = vec![1.0f32; 40];
        if mode == ObservationMode::Full {
            low.extend(std::iter::repeat_n(-MAX_ANGULAR_VELOCITY, 15));
            high.extend(std::iter::repeat_n(MAX_ANGULAR_VELOCITY, 15));
            low.extend(std::iter::repeat_n(-MAX_POSITION, 15));
            high.extend(std::iter::repeat_n(MAX_POSITION, 15));
            low.extend(std::iter::repeat_n(0.0, n_muscles));
            high.extend(std::iter::repeat_n(1.0, n_muscles));
        }
        BoxSpace::new(low, high)
    }

    /// Observation: L1..L5 quaternions (w, x, y, z; w >= 0), their targets, and in full mode
    /// the angular velocities, positions and activations.
    fn write_observation(
        &self,
        model: &Model,
        data: &Data,
        mode: ObservationMode,
        out: &mut Vec<f32>,
    ) {
        out.clear();
        for b in &self.bodies {
            out.extend(
                quat_to_wxyz(&data.poses[b.0].rotation)
                    .iter()
                    .map(|x| *x as f32),
            );
        }
        for q in &self.target_orientation {
            out.extend(quat_to_wxyz(q).iter().map(|x| *x as f32));
        }
        if mode == ObservationMode::Full {
            for b in &self.bodies {
                let (_, w) = data.body_velocity(model, *b);
                out.extend(w.iter().map(|x| *x as f32));
            }
            for b in &self.bodies {
                out.extend(data.poses[b.0].position.iter().map(|x| *x as f32));
            }
            out.extend(data.activation.iter().map(|x| *x as f32));
        }
    }
}

/// Reject spine targets outside what the model is built for (options.target).
fn check_spine_target(t: &SpineTarget) -> Result<(), ConfigError> {
    for (name, v, lim) in [
        ("flexion_deg", t.flexion_deg, 60.0),
        ("lateral_bending_deg", t.lateral_bending_deg, 40.0),
        ("axial_rotation_deg", t.axial_rotation_deg, 40.0),
    ] {
        if !(v.is_finite() && v.abs() <= lim) {
            return Err(ConfigError::new(
                format!("options.target.{name}"),
                format!("must be within +-{lim} degrees"),
            ));
        }
    }
    Ok(())
}

impl Task for SpineTask {
    fn kind(&self) -> TaskKind {
        TaskKind::Spine
    }

    fn observation_space(&self, mode: ObservationMode, n_muscles: usize) -> BoxSpace {
        SpineTask::space(mode, n_muscles)
    }

    fn observe(&self, model: &Model, data: &Data, mode: ObservationMode, out: &mut Vec<f32>) {
        self.write_observation(model, data, mode, out);
    }

    fn draw_target(
        &self,
        model: &Arc<Model>,
        cfg: &EnvConfig,
        rng: &mut ChaCha8Rng,
        probe: &mut Data,
    ) -> (Target, Option<bool>) {
        let grid = self.hold_grid(model, cfg);
        let limit = cfg.hold_max_activation;
        // Whether `s` can be held: along one axis the grid answers most draws without a check.
        let mut held = |s: &SpineTarget| {
            let mut check = |t: &SpineTarget| {
                self.holdable(model, &Target::Spine(*t), limit, probe) == Some(true)
            };
            match &grid {
                Some((axis, g)) => g.holdable(axes(s)[*axis], |x| check(&with_axis(s, *axis, x))),
                None => check(s),
            }
        };
        match cfg.target_sampling {
            // The reset checks a uniform draw itself when the grid cannot answer.
            TargetSampling::Uniform => {
                let s = SpineTask::draw_uniform(cfg, rng);
                let known = grid.is_some().then(|| held(&s));
                (Target::Spine(s), known)
            }
            TargetSampling::Holdable => {
                for _ in 0..MAX_TARGET_TRIES {
                    let s = SpineTask::draw_uniform(cfg, rng);
                    if held(&s) {
                        return (Target::Spine(s), Some(true));
                    }
                }
                (Target::Spine(SpineTarget::default()), None)
            }
        }
    }

    fn holdable(
        &self,
        model: &Model,
        target: &Target,
        max_activation: f64,
        probe: &mut Data,
    ) -> Option<bool> {
        let Target::Spine(s) = target else {
            return None;
        };
        self.place(model, &self.orientations(model, s), probe);
        let hold = crate::statics::hold_within(model, probe, max_activation).ok()?;
        Some(hold.holdable(crate::statics::HOLD_TOLERANCE))
    }

    fn check_target(&self, target: &Target) -> Result<(), ConfigError> {
        match target {
            Target::Spine(s) => check_spine_target(s),
            Target::Point { .. } => Err(ConfigError::new(
                "options.target",
                "the spine takes flexion_deg, lateral_bending_deg, axial_rotation_deg",
            )),
        }
    }

    fn set_target(&mut self, model: &Model, target: &Target) {
        if let Target::Spine(s) = target {
            SpineTask::set_target(self, model, *s);
        }
    }

    fn target(&self) -> Target {
        Target::Spine(self.target)
    }

    fn target_state(&self) -> TargetState {
        TargetState {
            target: Target::Spine(self.target),
            orientations: (0..5)
                .map(|i| {
                    (
                        BODIES[i].to_string(),
                        quat_to_wxyz(&self.target_orientation[i]),
                    )
                })
                .collect(),
            position: None,
        }
    }

    fn distance(&self, data: &Data) -> f64 {
        self.distance_rad(data).to_degrees()
    }

    fn unit(&self) -> DistanceUnit {
        DistanceUnit::Degrees
    }

    fn reward_distance(&self, data: &Data, cfg: &EnvConfig) -> f64 {
        match cfg.tracking_scale {
            TrackingScale::Degrees => self.distance_rad(data).to_degrees(),
            TrackingScale::Literal => self.distance_rad(data),
        }
    }

    fn success_threshold(&self, cfg: &EnvConfig) -> f64 {
        cfg.success_threshold_deg
    }

    fn fdat_rows(
        &self,
        model: &Model,
        data: &Data,
        tau: f64,
        approach: Option<&Approach>,
    ) -> (Vec<usize>, Vec<f64>) {
        let targets: Vec<_> = (0..5)
            .map(|i| (self.bodies[i], self.target_orientation[i]))
            .collect();
        crate::fdat::controller::orientation_targets(model, data, &targets, tau, approach)
    }

    fn hold(
        &self,
        model: &Model,
    ) -> Option<Result<crate::statics::Hold, crate::fdat::qp::QpError>> {
        Some(crate::statics::hold(model, &self.target_posture(model)))
    }

    fn box_clone(&self) -> Box<dyn Task> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_signs_follow_the_conventions() {
        let t = |f, l, a| {
            target_rotation(&SpineTarget {
                flexion_deg: f,
                lateral_bending_deg: l,
                axial_rotation_deg: a,
            })
        };
        // Flexion bends forward: the body's up axis tips towards +x (anterior).
        let up = t(20.0, 0.0, 0.0) * Vector3::y();
        assert!(up.x > 0.3);
        // Lateral bending to the right: up tips towards +z.
        let up = t(0.0, 20.0, 0.0) * Vector3::y();
        assert!(up.z > 0.3);
        // Axial rotation turns the front (+x) to the left (-z).
        let front = t(0.0, 0.0, 20.0) * Vector3::x();
        assert!(front.z < -0.3);
    }
}
