//! The reinforcement-learning environment: a simulation plus the task (targets, reward,
//! termination, observation and action modes). The server, FDAT evaluation and benchmarks all use
//! this type, so the task is defined once.

pub mod config;
pub mod point2point;
pub mod space;
pub mod spine;

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use config::{ActionMode, ConfigError, EnvConfig, ObservationMode};
use point2point::PointTask;
pub use space::BoxSpace;
use spine::{SpineTarget, SpineTask};

use crate::math::{quat_from_wxyz, quat_to_wxyz};
use crate::model::{BodyKind, Model, Side};
use crate::{Data, Divergence, SimParams};

/// The task a model runs.
#[derive(Debug, Clone)]
pub enum Task {
    /// Target reaching with L1..L5 orientations.
    Spine(SpineTask),
    /// Target reaching with a point mass.
    Point(PointTask),
}

/// Input an environment cannot accept.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// Wrong number of action values.
    #[error("action: expected {expected} values, got {got}")]
    ActionLength {
        /// Action-space size.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// An action value is NaN or infinite.
    #[error("action[{index}]: not a finite number")]
    NonFinite {
        /// First bad index.
        index: usize,
    },
    /// A bad configuration, reset option or state.
    #[error(transparent)]
    Invalid(#[from] ConfigError),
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

/// Per-step report, the `info` of a step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepInfo {
    /// Distance to the target in the task's unit (spine: degrees; point2point: metres).
    pub distance: f64,
    /// Spine: distance d in degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_deg: Option<f64>,
    /// Point2point: distance in metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// Unweighted distance term d^2 / (2 delta_t) (d in radians or metres).
    pub phi_u: f64,
    /// Unweighted excitation-change term ||a_t - a_{t-1}||^2 / 2.
    pub phi_d: f64,
    /// Unweighted excitation term ||a_t||^2 / 2.
    pub phi_r: f64,
    /// Bonus paid this step.
    pub bonus: f64,
    /// Distance under the success threshold.
    pub success: bool,
    /// Steps in this episode.
    pub step: u32,
    /// Simulated time since reset, s.
    pub time: f64,
    /// Number of action values clipped into the action space.
    pub clipped: usize,
    /// The simulation diverged (the episode is truncated; reset to go on).
    pub diverged: bool,
    /// Why, when diverged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub divergence: Option<Divergence>,
}

/// Result of one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    /// Observation after the step.
    pub observation: Vec<f32>,
    /// Reward.
    pub reward: f64,
    /// Episode ended by success.
    pub terminated: bool,
    /// Episode cut by the step limit or a divergence.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// The `info` of a reset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResetInfo {
    /// Seed used, if the reset was seeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The episode's target.
    pub target: Target,
    /// Initial distance (task unit).
    pub distance: f64,
    /// Spine: initial distance in degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_deg: Option<f64>,
    /// Point2point: initial distance in metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
}

/// Full state snapshot (`GET /envs/{id}/state`).
#[derive(Debug, Clone, Serialize)]
pub struct StateSnapshot {
    /// Simulated time, s.
    pub time: f64,
    /// Steps in this episode.
    pub step: u32,
    /// Model name.
    pub model: String,
    /// Every body.
    pub bodies: Vec<BodyState>,
    /// The target (spine angles or point position) and each tracked body's target orientation.
    pub target: TargetState,
    /// Every muscle.
    pub muscles: Vec<MuscleState>,
    /// Set when the simulation diverged.
    pub diverged: bool,
}

/// One body in a snapshot.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BodyState {
    /// Name.
    pub name: String,
    /// `fixed`, `dynamic` or `kinematic` (in snapshots; ignored when setting).
    #[serde(default, skip_deserializing)]
    pub kind: Option<BodyKind>,
    /// Origin position, world, m.
    pub position: [f64; 3],
    /// Orientation (w, x, y, z), w >= 0.
    pub orientation: [f64; 4],
    /// Origin velocity, world, m/s.
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Angular velocity, world, rad/s.
    #[serde(default)]
    pub angular_velocity: [f64; 3],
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

/// One muscle in a snapshot.
#[derive(Debug, Clone, Serialize)]
pub struct MuscleState {
    /// Name.
    pub name: String,
    /// Group.
    pub group: String,
    /// Side.
    pub side: Side,
    /// Excitation of the last step.
    pub excitation: f64,
    /// Activation.
    pub activation: f64,
    /// Path length, m.
    pub length: f64,
    /// Lengthening speed, m/s.
    pub velocity: f64,
    /// Tendon force, N.
    pub force: f64,
    /// World path points, m.
    pub path: Vec<[f64; 3]>,
}

/// A state to set (`PUT /envs/{id}/state`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetState {
    /// Dynamic bodies to set, by name; others keep their state.
    pub bodies: Vec<BodyState>,
    /// Optional activations, one per muscle, in [0, 1].
    #[serde(default)]
    pub activations: Option<Vec<f64>>,
}

/// An environment: one simulation, its task, and its random stream.
#[derive(Debug, Clone)]
pub struct Env {
    model: Arc<Model>,
    params: SimParams,
    config: EnvConfig,
    data: Data,
    task: Task,
    rng: ChaCha8Rng,
    last_seed: Option<u64>,
    excitation: Vec<f64>,
    prev_excitation: Vec<f64>,
    episode_steps: u32,
    observation: Vec<f32>,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    /// For each fascicle, the action index that drives it.
    action_of: Vec<usize>,
    /// Names of the actions.
    action_names: Vec<String>,
    /// FDAT warm start and scratch.
    tracker: crate::fdat::Tracker,
}

impl Env {
    /// An environment on `model` with `config`, its random stream seeded with `seed` (or from
    /// 0 when absent). It starts reset.
    pub fn new(
        model: Arc<Model>,
        config: EnvConfig,
        seed: Option<u64>,
    ) -> Result<Env, ConfigError> {
        config.validate()?;
        let model = if config.force_scale != 1.0 {
            let mut m = (*model).clone();
            m.muscles
                .max_force
                .iter_mut()
                .for_each(|f| *f *= config.force_scale);
            Arc::new(m)
        } else {
            model
        };
        let nm = model.num_muscles();
        let task = if let Some(t) = SpineTask::new(&model) {
            Task::Spine(t)
        } else if let Some(t) = PointTask::new(&model) {
            Task::Point(t)
        } else {
            return Err(ConfigError::new(
                "model",
                format!(
                    "model `{}` has no task (needs L1..L5 or `point`)",
                    model.name
                ),
            ));
        };
        let observation_space = match task {
            Task::Spine(_) => SpineTask::observation_space(config.observation, nm),
            Task::Point(_) => PointTask::observation_space(config.observation, nm),
        };
        let (action_of, action_names) = match config.action {
            ActionMode::Muscles => ((0..nm).collect(), model.muscles.name.clone()),
            ActionMode::Groups => {
                let mut names = Vec::new();
                let mut of = Vec::with_capacity(nm);
                for m in 0..nm {
                    let side = match model.muscles.side[m] {
                        Side::Left => "l",
                        Side::Right => "r",
                        Side::Center => "c",
                    };
                    let name = format!("{}_{}", model.groups[model.muscles.group[m]].name, side);
                    let idx = match names.iter().position(|n| *n == name) {
                        Some(i) => i,
                        None => {
                            names.push(name);
                            names.len() - 1
                        }
                    };
                    of.push(idx);
                }
                if names.len() == nm {
                    return Err(ConfigError::new(
                        "config.action",
                        "`groups` needs a model whose groups hold several fascicles",
                    ));
                }
                (of, names)
            }
        };
        let action_space = BoxSpace::uniform(action_names.len(), 0.0, 1.0);
        let params = SimParams::with_timestep(model.timestep);
        let data = Data::new(&model);
        let mut env = Env {
            params,
            config,
            data,
            task,
            rng: ChaCha8Rng::seed_from_u64(seed.unwrap_or(0)),
            last_seed: seed,
            excitation: vec![0.0; nm],
            prev_excitation: vec![0.0; nm],
            episode_steps: 0,
            observation: Vec::new(),
            observation_space,
            action_space,
            action_of,
            action_names,
            tracker: crate::fdat::Tracker::default(),
            model,
        };
        env.reset(seed, None)?;
        Ok(env)
    }

    /// The model (with the config's force scale applied).
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }
    /// The effective configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    /// The simulation state.
    pub fn data(&self) -> &Data {
        &self.data
    }
    /// Simulation parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }
    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }
    /// Observation space.
    pub fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    /// Action space.
    pub fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    /// Names of the action elements (muscles, or `GROUP_side`).
    pub fn action_names(&self) -> &[String] {
        &self.action_names
    }
    /// For each fascicle (in model order), the index of the action element that drives it:
    /// the identity in `muscles` mode, the fascicle's `GROUP_side` element in `groups` mode.
    pub fn action_of(&self) -> &[usize] {
        &self.action_of
    }
    /// Steps taken in the current episode.
    pub fn episode_steps(&self) -> u32 {
        self.episode_steps
    }
    /// Fascicle excitations of the last step.
    pub fn excitation(&self) -> &[f64] {
        &self.excitation
    }
    /// The current observation.
    pub fn observation(&self) -> &[f32] {
        &self.observation
    }

    /// Start an episode: reference pose, zero velocity, activation and previous excitation. A
    /// seed re-seeds the random stream (the same seed gives the same target); without one the
    /// stream goes on. A target in `target` overrides the drawn one (a value is still drawn so
    /// the stream advances the same way).
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        target: Option<Target>,
    ) -> Result<(Vec<f32>, ResetInfo), ConfigError> {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        self.last_seed = seed;
        self.data.reset(&self.model);
        self.excitation.iter_mut().for_each(|e| *e = 0.0);
        self.prev_excitation.iter_mut().for_each(|e| *e = 0.0);
        self.episode_steps = 0;
        self.tracker.reset();
        let model = &self.model;
        let set_target = match &mut self.task {
            Task::Spine(t) => {
                let drawn = SpineTask::draw_target(&self.config, &mut self.rng);
                let chosen = match target {
                    None => drawn,
                    Some(Target::Spine(s)) => {
                        check_spine_target(&s)?;
                        s
                    }
                    Some(Target::Point { .. }) => {
                        return Err(ConfigError::new(
                            "options.target",
                            "the spine takes flexion_deg, lateral_bending_deg, axial_rotation_deg",
                        ));
                    }
                };
                t.set_target(model, chosen);
                Target::Spine(chosen)
            }
            Task::Point(t) => {
                let drawn = t.draw_target(&self.config, &mut self.rng);
                let chosen = match target {
                    None => drawn,
                    Some(Target::Point { position }) => {
                        let p = Vector3::from(position);
                        if !p.iter().all(|x| x.is_finite()) || (p - t.rest).amax() > 0.3 {
                            return Err(ConfigError::new(
                                "options.target.position",
                                "must be finite and within 0.3 m of the rest position",
                            ));
                        }
                        p
                    }
                    Some(Target::Spine(_)) => {
                        return Err(ConfigError::new(
                            "options.target",
                            "point2point takes {\"position\": [x, y, z]}",
                        ));
                    }
                };
                t.target = chosen;
                Target::Point {
                    position: [chosen.x, chosen.y, chosen.z],
                }
            }
        };
        self.observe();
        let (distance, deg, m) = self.distance_report();
        Ok((
            self.observation.clone(),
            ResetInfo {
                seed,
                target: set_target,
                distance,
                distance_deg: deg,
                distance_m: m,
            },
        ))
    }

    fn observe(&mut self) {
        let mode = self.config.observation;
        let mut obs = std::mem::take(&mut self.observation);
        match &self.task {
            Task::Spine(t) => t.observe(&self.model, &self.data, mode, &mut obs),
            Task::Point(t) => t.observe(&self.model, &self.data, mode, &mut obs),
        }
        // Observations stay inside the declared space.
        for v in obs.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        self.observation_space.clip(&mut obs);
        self.observation = obs;
    }

    /// (distance in the task unit, degrees for the spine, metres for point2point); for the spine
    /// the reward uses radians.
    fn distance_report(&self) -> (f64, Option<f64>, Option<f64>) {
        match &self.task {
            Task::Spine(t) => {
                let d = t.distance(&self.data).to_degrees();
                (d, Some(d), None)
            }
            Task::Point(t) => {
                let d = t.distance(&self.data);
                (d, None, Some(d))
            }
        }
    }

    /// Current distance in the reward's unit (radians or metres).
    pub fn distance_reward_unit(&self) -> f64 {
        match &self.task {
            Task::Spine(t) => t.distance(&self.data),
            Task::Point(t) => t.distance(&self.data),
        }
    }

    /// Map an action to fascicle excitations (clipped to [0, 1]); returns the number clipped.
    pub fn excitations_from_action(
        &self,
        action: &[f64],
        out: &mut [f64],
    ) -> Result<usize, EnvError> {
        let clipped = check_values(action, self.action_space.len())?;
        for (m, e) in out.iter_mut().enumerate() {
            *e = action[self.action_of[m]].clamp(0.0, 1.0);
        }
        Ok(clipped)
    }

    /// Step with an action (in the action space; values outside are clipped and counted).
    pub fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        let mut e = std::mem::take(&mut self.excitation);
        let clipped = match self.excitations_from_action(action, &mut e) {
            Ok(c) => c,
            Err(err) => {
                self.excitation = e;
                return Err(err);
            }
        };
        self.excitation = e;
        Ok(self.step_excitations(clipped))
    }

    /// Step with fascicle excitations already in `self.excitation` form (used by FDAT).
    pub fn step_with_excitations(&mut self, excitation: &[f64]) -> Result<Transition, EnvError> {
        let clipped = check_values(excitation, self.model.num_muscles())?;
        for (d, s) in self.excitation.iter_mut().zip(excitation) {
            *d = s.clamp(0.0, 1.0);
        }
        Ok(self.step_excitations(clipped))
    }

    fn step_excitations(&mut self, clipped: usize) -> Transition {
        let was_diverged = self.data.divergence.is_some();
        if !was_diverged {
            // Excitations are finite and in range: the step cannot fail.
            let _ = crate::step(&self.model, &self.params, &mut self.data, &self.excitation);
            self.episode_steps += 1;
        }
        let divergence = self.data.divergence;
        let cfg = &self.config;
        let d = self.distance_reward_unit();
        let (distance, distance_deg, distance_m) = self.distance_report();
        let phi_u = d * d / (2.0 * cfg.delta_t);
        let phi_d = self
            .excitation
            .iter()
            .zip(&self.prev_excitation)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / 2.0;
        let phi_r = self.excitation.iter().map(|a| a * a).sum::<f64>() / 2.0;
        let threshold = match self.task {
            Task::Spine(_) => cfg.success_threshold_deg,
            Task::Point(_) => cfg.success_threshold_m,
        };
        let success = divergence.is_none() && distance < threshold;
        let bonus = if success { cfg.bonus } else { 0.0 };
        let mut reward =
            bonus - cfg.weights.w_u * phi_u - cfg.weights.w_d * phi_d - cfg.weights.w_r * phi_r;
        if divergence.is_some() || !reward.is_finite() {
            reward = 0.0;
        }
        let terminated = success && cfg.terminate_on_success;
        let truncated =
            !terminated && (self.episode_steps >= cfg.max_steps || divergence.is_some());
        if divergence.is_none() {
            self.observe();
        }
        self.prev_excitation.copy_from_slice(&self.excitation);
        let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
        Transition {
            observation: self.observation.clone(),
            reward,
            terminated,
            truncated,
            info: StepInfo {
                distance: fin(distance),
                distance_deg: distance_deg.map(fin),
                distance_m: distance_m.map(fin),
                phi_u: fin(phi_u),
                phi_d,
                phi_r,
                bonus,
                success,
                step: self.episode_steps,
                time: self.data.time,
                clipped,
                diverged: divergence.is_some(),
                divergence,
            },
        }
    }

    /// The current target.
    pub fn target(&self) -> Target {
        match &self.task {
            Task::Spine(t) => Target::Spine(t.target),
            Task::Point(t) => Target::Point {
                position: [t.target.x, t.target.y, t.target.z],
            },
        }
    }

    /// Full state snapshot.
    pub fn snapshot(&self) -> StateSnapshot {
        let model = &self.model;
        let data = &self.data;
        let bodies = (0..model.bodies.name.len())
            .map(|b| {
                let (v, w) = data.body_velocity(model, crate::BodyId(b));
                let p = data.poses[b].position;
                BodyState {
                    name: model.bodies.name[b].clone(),
                    kind: Some(model.bodies.kind[b]),
                    position: [p.x, p.y, p.z],
                    orientation: quat_to_wxyz(&data.poses[b].rotation),
                    velocity: [v.x, v.y, v.z],
                    angular_velocity: [w.x, w.y, w.z],
                }
            })
            .collect();
        let target = match &self.task {
            Task::Spine(t) => TargetState {
                target: Target::Spine(t.target),
                orientations: (0..5)
                    .map(|i| {
                        (
                            spine::BODIES[i].to_string(),
                            quat_to_wxyz(&t.target_orientation[i]),
                        )
                    })
                    .collect(),
                position: None,
            },
            Task::Point(t) => TargetState {
                target: self.target(),
                orientations: Vec::new(),
                position: Some([t.target.x, t.target.y, t.target.z]),
            },
        };
        let muscles = (0..model.num_muscles())
            .map(|m| MuscleState {
                name: model.muscles.name[m].clone(),
                group: model.groups[model.muscles.group[m]].name.clone(),
                side: model.muscles.side[m],
                excitation: self.excitation[m],
                activation: data.activation[m],
                length: data.muscle_length[m],
                velocity: data.muscle_velocity[m],
                force: data.muscle_force[m],
                path: data
                    .muscle_path(m)
                    .iter()
                    .map(|p| [p.position.x, p.position.y, p.position.z])
                    .collect(),
            })
            .collect();
        StateSnapshot {
            time: data.time,
            step: self.episode_steps,
            model: model.name.clone(),
            bodies,
            target,
            muscles,
            diverged: data.divergence.is_some(),
        }
    }

    /// Set body poses and velocities (and optionally activations). Everything is checked before
    /// anything changes.
    pub fn set_state(&mut self, s: &SetState) -> Result<(), ConfigError> {
        let model = self.model.clone();
        let mut updates = Vec::with_capacity(s.bodies.len());
        for (i, b) in s.bodies.iter().enumerate() {
            let f = |x: &str| format!("bodies[{i}].{x}");
            let id = model
                .body_id(&b.name)
                .ok_or_else(|| ConfigError::new(f("name"), format!("no body `{}`", b.name)))?;
            if model.bodies.kind[id.0] != BodyKind::Dynamic {
                return Err(ConfigError::new(
                    f("name"),
                    format!("`{}` is not a dynamic body", b.name),
                ));
            }
            let all = b
                .position
                .iter()
                .chain(&b.velocity)
                .chain(&b.angular_velocity);
            if !all.clone().all(|x| x.is_finite()) {
                return Err(ConfigError::new(f("position"), "values must be finite"));
            }
            let p = Vector3::from(b.position);
            if (p - model.bodies.ref_position[id.0]).norm() > self.params.divergence_distance {
                return Err(ConfigError::new(
                    f("position"),
                    "too far from the reference pose",
                ));
            }
            let n = b.orientation.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
                return Err(ConfigError::new(
                    f("orientation"),
                    "must be a unit quaternion (w, x, y, z)",
                ));
            }
            let q: UnitQuaternion<f64> = quat_from_wxyz(b.orientation).ok_or_else(|| {
                ConfigError::new(f("orientation"), "must be a unit quaternion (w, x, y, z)")
            })?;
            let v = Vector3::from(b.velocity);
            let w = Vector3::from(b.angular_velocity);
            if v.norm() > self.params.divergence_speed || w.norm() > self.params.divergence_speed {
                return Err(ConfigError::new(
                    f("velocity"),
                    "speed is over the divergence limit",
                ));
            }
            updates.push((id, p, q, v, w));
        }
        if let Some(a) = &s.activations {
            if a.len() != model.num_muscles() {
                return Err(ConfigError::new(
                    "activations",
                    format!("expected {} values", model.num_muscles()),
                ));
            }
            if let Some(i) = a
                .iter()
                .position(|x| !(x.is_finite() && (0.0..=1.0).contains(x)))
            {
                return Err(ConfigError::new(
                    format!("activations[{i}]"),
                    "must be in [0, 1]",
                ));
            }
        }
        for (id, p, q, v, w) in updates {
            // Only dynamic bodies reach here.
            let _ = self.data.set_body_state(&model, id, p, q, v, w);
        }
        if let Some(a) = &s.activations {
            self.data.activation.copy_from_slice(a);
        }
        self.data.divergence = None;
        crate::forward(&model, &mut self.data);
        self.observe();
        Ok(())
    }

    /// FDAT settings: the config's `fdat` section with the reward weights as defaults.
    pub fn fdat_settings(&self) -> crate::fdat::FdatSettings {
        let f = &self.config.fdat;
        let w = &self.config.weights;
        crate::fdat::FdatSettings {
            tau: f.tau,
            w_u: f.w_u.unwrap_or(w.w_u),
            w_d: f.w_d.unwrap_or(w.w_d),
            w_r: f.w_r.unwrap_or(w.w_r),
        }
    }

    /// FDAT excitations (one per fascicle) for the current state and target, without stepping.
    pub fn track(&mut self) -> Result<crate::fdat::TrackResult, crate::fdat::FdatError> {
        if self.data.divergence.is_some() {
            return Err(crate::fdat::FdatError::Singular);
        }
        let settings = self.fdat_settings();
        let (rows, vstar) = match &self.task {
            Task::Spine(t) => {
                let targets: Vec<_> = (0..5)
                    .map(|i| (t.bodies[i], t.target_orientation[i]))
                    .collect();
                crate::fdat::controller::orientation_targets(
                    &self.model,
                    &self.data,
                    &targets,
                    settings.tau,
                )
            }
            Task::Point(t) => crate::fdat::controller::position_target(
                &self.model,
                &self.data,
                t.body,
                &t.target,
                settings.tau,
            ),
        };
        self.tracker.track(
            &self.model,
            &self.params,
            &mut self.data,
            &rows,
            &vstar,
            &settings,
        )
    }

    /// Whether the muscles can hold the current target at rest at all, whatever the controller
    /// (`crate::statics`): the target posture's least joint-moment residual over all activations
    /// in [0, 1]. `None` for a task whose target is not a posture of L1..L5 (point2point).
    pub fn hold_target(&self) -> Option<Result<crate::statics::Hold, crate::fdat::qp::QpError>> {
        match &self.task {
            Task::Spine(t) => Some(crate::statics::hold(
                &self.model,
                &t.target_posture(&self.model),
            )),
            Task::Point(_) => None,
        }
    }

    /// Step with FDAT's excitations; returns the transition and the FDAT solution.
    pub fn step_fdat(
        &mut self,
    ) -> Result<(Transition, crate::fdat::TrackResult), crate::fdat::FdatError> {
        let r = self.track()?;
        self.excitation.copy_from_slice(&r.excitation);
        Ok((self.step_excitations(0), r))
    }

    /// Mutable access to the simulation data and model together, for controllers (FDAT).
    pub fn parts_mut(&mut self) -> (&Arc<Model>, &SimParams, &mut Data) {
        (&self.model, &self.params, &mut self.data)
    }
}

/// Check that `values` has `expected` finite entries; returns how many lie outside [0, 1] (they
/// are clipped).
fn check_values(values: &[f64], expected: usize) -> Result<usize, EnvError> {
    if values.len() != expected {
        return Err(EnvError::ActionLength {
            expected,
            got: values.len(),
        });
    }
    if let Some(index) = values.iter().position(|a| !a.is_finite()) {
        return Err(EnvError::NonFinite { index });
    }
    Ok(values.iter().filter(|a| !(0.0..=1.0).contains(*a)).count())
}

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
