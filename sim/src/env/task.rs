//! What a task is: the part of an environment that knows the model's purpose (its targets, the
//! distance to them, what the agent observes, when it has succeeded, and which velocities FDAT
//! tracks). [`Env`](super::Env) holds one task and asks it; the spine and point2point tasks
//! implement it.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::{ConfigError, EnvConfig, ObservationMode};
use super::space::BoxSpace;
use super::spine::SpineTarget;
use crate::fdat::approach::Approach;
use crate::model::Model;
use crate::Data;

/// Which task a model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// Target reaching with L1..L5 orientations.
    Spine,
    /// Target reaching with a point mass.
    Point,
}

/// The unit a task reports its distance in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceUnit {
    /// Degrees (the spine).
    Degrees,
    /// Metres (point2point).
    Metres,
}

/// A target given in reset options: spine angles or a point2point position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Target {
    /// Spine target posture (degrees).
    Spine(SpineTarget),
    /// Point2point target position (world, m).
    Point {
        /// Target position.
        position: [f64; 3],
    },
}

/// Target in a snapshot.
#[derive(Debug, Clone, Serialize)]
pub struct TargetState {
    /// The target as given to reset.
    pub target: Target,
    /// Target orientations (spine: L1..L5) by body name.
    pub orientations: Vec<(String, [f64; 4])>,
    /// Target position (point2point).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
}

/// A task: targets, distance, observation, success and FDAT's tracked rows for one model.
pub trait Task: std::fmt::Debug + Send + Sync {
    /// Which task this is.
    fn kind(&self) -> TaskKind;

    /// The observation space of `mode` with `n_muscles` muscles.
    fn observation_space(&self, mode: ObservationMode, n_muscles: usize) -> BoxSpace;

    /// Write the observation of `data` in `mode` into `out` (cleared first).
    fn observe(&self, model: &Model, data: &Data, mode: ObservationMode, out: &mut Vec<f32>);

    /// Draw a target for a reset from the configured domain; with it, whether it can be held
    /// when the draw already knows ([`Task::holdable`], with `probe`). `model` is shared so that
    /// what a task learns about it can be shared with the other tasks of the same model.
    fn draw_target(
        &self,
        model: &Arc<Model>,
        cfg: &EnvConfig,
        rng: &mut ChaCha8Rng,
        probe: &mut Data,
    ) -> (Target, Option<bool>);

    /// Check a target given in reset options (`options.target`).
    fn check_target(&self, target: &Target) -> Result<(), ConfigError>;

    /// Make `target` (checked, or drawn) the current one.
    fn set_target(&mut self, model: &Model, target: &Target);

    /// The current target.
    fn target(&self) -> Target;

    /// The current target as a snapshot shows it.
    fn target_state(&self) -> TargetState;

    /// The distance of `data` to the target in the task's unit ([`Task::unit`]).
    fn distance(&self, data: &Data) -> f64;

    /// The unit of [`Task::distance`].
    fn unit(&self) -> DistanceUnit;

    /// The distance in the unit the reward's `phi_u` measures it in (`cfg.tracking_scale`).
    fn reward_distance(&self, data: &Data, cfg: &EnvConfig) -> f64;

    /// The success threshold in the task's unit.
    fn success_threshold(&self, cfg: &EnvConfig) -> f64;

    /// FDAT's tracked generalized-velocity rows and their target velocities, which close the
    /// error to the reference (`approach` while it is under way, the target after) in `tau`
    /// seconds.
    fn fdat_rows(
        &self,
        model: &Model,
        data: &Data,
        tau: f64,
        approach: Option<&Approach>,
    ) -> (Vec<usize>, Vec<f64>);

    /// Whether the muscles of `model` can hold the current target at rest (`crate::statics`);
    /// `None` where the target is not a posture (point2point).
    fn hold(&self, model: &Model)
        -> Option<Result<crate::statics::Hold, crate::fdat::qp::QpError>>;

    /// Whether the muscles of `model` can hold `target` at rest with every activation at most
    /// `max_activation` (the moment residual under [`crate::statics::HOLD_TOLERANCE`]); `None`
    /// where the target is not a posture (point2point) or the check fails.
    /// `probe` is a simulation of `model` to place the target posture in (scratch: its state is
    /// overwritten).
    fn holdable(
        &self,
        model: &Model,
        target: &Target,
        max_activation: f64,
        probe: &mut Data,
    ) -> Option<bool>;

    /// A boxed copy.
    fn box_clone(&self) -> Box<dyn Task>;
}

impl Clone for Box<dyn Task> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}
