//! The point2point task: move a point mass, pulled by six muscles, to a target point.

use std::sync::Arc;

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::{ConfigError, EnvConfig, ObservationMode};
use super::space::BoxSpace;
use super::task::{DistanceUnit, Target, TargetState, Task, TaskKind};
use crate::fdat::approach::Approach;
use crate::model::{BodyId, Model};
use crate::Data;

/// Observation bound on positions (relative to the rest position), m.
pub const MAX_OFFSET: f32 = 1.0;
/// Observation bound on velocities, m/s.
pub const MAX_VELOCITY: f32 = 20.0;

/// Task state for point2point.
#[derive(Debug, Clone)]
pub struct PointTask {
    /// The moving body.
    pub body: BodyId,
    /// Rest position of the body origin (world).
    pub rest: Vector3<f64>,
    /// Target position (world).
    pub target: Vector3<f64>,
}

impl PointTask {
    /// Task for a model with a body named `point`.
    pub fn new(model: &Model) -> Option<PointTask> {
        let body = model.body_id("point")?;
        let rest = model.bodies.ref_position[body.0];
        Some(PointTask {
            body,
            rest,
            target: rest,
        })
    }

    /// Draw a target uniformly in the cube of half edge `target_half_extent_m` about the rest
    /// position.
    pub fn draw_position(&self, cfg: &EnvConfig, rng: &mut impl Rng) -> Vector3<f64> {
        let h = cfg.target_half_extent_m;
        let mut u = || {
            if h > 0.0 {
                rng.random_range(-h..=h)
            } else {
                0.0
            }
        };
        self.rest + Vector3::new(u(), u(), u())
    }

    /// Distance to the target, m.
    pub fn distance_m(&self, data: &Data) -> f64 {
        (data.poses[self.body.0].position - self.target).norm()
    }

    /// Observation space: position and target relative to rest (6); full mode adds velocity (3)
    /// and activations.
    pub fn space(mode: ObservationMode, n_muscles: usize) -> BoxSpace {
        let mut low = vec![-MAX_OFFSET; 6];
        let mut high = vec![MAX_OFFSET; 6];
        if mode == ObservationMode::Full {
            low.extend(std::iter::repeat_n(-MAX_VELOCITY, 3));
            high.extend(std::iter::repeat_n(MAX_VELOCITY, 3));
            low.extend(std::iter::repeat_n(0.0, n_muscles));
            high.extend(std::iter::repeat_n(1.0, n_muscles));
        }
        BoxSpace::new(low, high)
    }

    /// Observation (see [`PointTask::space`]).
    fn write_observation(
        &self,
        model: &Model,
        data: &Data,
        mode: ObservationMode,
        out: &mut Vec<f32>,
    ) {
        out.clear();
        let p = data.poses[self.body.0].position - self.rest;
        out.extend(p.iter().map(|x| *x as f32));
        out.extend((self.target - self.rest).iter().map(|x| *x as f32));
        if mode == ObservationMode::Full {
            let (v, _) = data.body_velocity(model, self.body);
            out.extend(v.iter().map(|x| *x as f32));
            out.extend(data.activation.iter().map(|x| *x as f32));
        }
    }
}

impl Task for PointTask {
    fn kind(&self) -> TaskKind {
        TaskKind::Point
    }

    fn observation_space(&self, mode: ObservationMode, n_muscles: usize) -> BoxSpace {
        PointTask::space(mode, n_muscles)
    }

    fn observe(&self, model: &Model, data: &Data, mode: ObservationMode, out: &mut Vec<f32>) {
        self.write_observation(model, data, mode, out);
    }

    fn draw_target(
        &self,
        _model: &Arc<Model>,
        cfg: &EnvConfig,
        rng: &mut ChaCha8Rng,
        _probe: &mut Data,
    ) -> (Target, Option<bool>) {
        let p = self.draw_position(cfg, rng);
        (
            Target::Point {
                position: [p.x, p.y, p.z],
            },
            None,
        )
    }

    fn holdable(
        &self,
        _model: &Model,
        _target: &Target,
        _max_activation: f64,
        _probe: &mut Data,
    ) -> Option<bool> {
        None
    }

    fn check_target(&self, target: &Target) -> Result<(), ConfigError> {
        match target {
            Target::Point { position } => {
                let p = Vector3::from(*position);
                if !p.iter().all(|x| x.is_finite()) || (p - self.rest).amax() > 0.3 {
                    return Err(ConfigError::new(
                        "options.target.position",
                        "must be finite and within 0.3 m of the rest position",
                    ));
                }
                Ok(())
            }
            Target::Spine(_) => Err(ConfigError::new(
                "options.target",
                "point2point takes {\"position\": [x, y, z]}",
            )),
        }
    }

    fn set_target(&mut self, _model: &Model, target: &Target) {
        if let Target::Point { position } = target {
            self.target = Vector3::from(*position);
        }
    }

    fn target(&self) -> Target {
        Target::Point {
            position: [self.target.x, self.target.y, self.target.z],
        }
    }

    fn target_state(&self) -> TargetState {
        TargetState {
            target: self.target(),
            orientations: Vec::new(),
            position: Some([self.target.x, self.target.y, self.target.z]),
        }
    }

    fn distance(&self, data: &Data) -> f64 {
        self.distance_m(data)
    }

    fn unit(&self) -> DistanceUnit {
        DistanceUnit::Metres
    }

    fn reward_distance(&self, data: &Data, _cfg: &EnvConfig) -> f64 {
        self.distance_m(data)
    }

    fn success_threshold(&self, cfg: &EnvConfig) -> f64 {
        cfg.success_threshold_m
    }

    fn fdat_rows(
        &self,
        model: &Model,
        data: &Data,
        tau: f64,
        approach: Option<&Approach>,
    ) -> (Vec<usize>, Vec<f64>) {
        crate::fdat::controller::position_target(
            model,
            data,
            self.body,
            &self.target,
            tau,
            approach,
        )
    }

    fn hold(
        &self,
        _model: &Model,
    ) -> Option<Result<crate::statics::Hold, crate::fdat::qp::QpError>> {
        None
    }

    fn box_clone(&self) -> Box<dyn Task> {
        Box::new(self.clone())
    }
}
