//! The reinforcement-learning environment: a simulation plus the task (targets, reward,
//! termination, observation and action modes). The server, FDAT evaluation and benchmarks all use
//! this type, so the task is defined once.

pub mod config;
pub mod hold_grid;
pub mod point2point;
pub mod reward;
pub mod space;
pub mod spine;
pub mod task;

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};

pub use config::{
    ActionMode, ConfigError, EnvConfig, ObservationMode, Strength, TargetRange, TargetSampling,
    TrackingPenalty, TrackingScale,
};
use point2point::PointTask;
pub use reward::{reward, RewardTerms};
pub use space::BoxSpace;
use spine::SpineTask;
pub use task::{DistanceUnit, Target, TargetState, Task, TaskKind};

use crate::math::{quat_from_wxyz, quat_to_wxyz};
use crate::model::{BodyKind, Model, Side};
use crate::{Data, Divergence, SimParams};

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

/// Why an episode was cut short by something other than its step limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The simulation diverged (reset to go on).
    Diverged(Divergence),
    /// Environment code failed (the server contains a panic this way); reset to go on.
    Internal,
}

/// Per-step report, the `info` of a step.
///
/// On the wire (JSON) the distance appears as `distance` and again as `distance_deg` (spine) or
/// `distance_m` (point2point), and the fault as `diverged` (true for either kind of fault) with
/// `divergence` (the simulation's reason, for a divergence).
#[derive(Debug, Clone, PartialEq)]
pub struct StepInfo {
    /// Distance to the target in the task's unit (`unit`).
    pub distance: f64,
    /// The unit of `distance`.
    pub unit: DistanceUnit,
    /// Unweighted distance term d^2 / (2 delta_t) (d in the reward's unit).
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
    /// Set when the episode was cut by a fault (it is truncated; reset to go on).
    pub fault: Option<Fault>,
}

impl StepInfo {
    /// The info of a step that a fault of environment code ended: no distance, no reward terms.
    pub fn internal_fault(unit: DistanceUnit, step: u32, time: f64) -> StepInfo {
        StepInfo {
            distance: 0.0,
            unit,
            phi_u: 0.0,
            phi_d: 0.0,
            phi_r: 0.0,
            bonus: 0.0,
            success: false,
            step,
            time: if time.is_finite() { time } else { 0.0 },
            clipped: 0,
            fault: Some(Fault::Internal),
        }
    }

    /// True when a fault (a divergence or an internal one) ended the episode.
    pub fn diverged(&self) -> bool {
        self.fault.is_some()
    }

    /// The simulation's reason, when it diverged.
    pub fn divergence(&self) -> Option<Divergence> {
        match self.fault {
            Some(Fault::Diverged(d)) => Some(d),
            _ => None,
        }
    }

    /// True for a fault of environment code (not a divergence of the simulation).
    pub fn is_internal_fault(&self) -> bool {
        self.fault == Some(Fault::Internal)
    }
}

/// The name of the distance's duplicate field on the wire.
fn unit_field(unit: DistanceUnit) -> &'static str {
    match unit {
        DistanceUnit::Degrees => "distance_deg",
        DistanceUnit::Metres => "distance_m",
    }
}

impl Serialize for StepInfo {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let divergence = self.divergence();
        let mut st = s.serialize_struct("StepInfo", 12 + usize::from(divergence.is_some()))?;
        st.serialize_field("distance", &self.distance)?;
        st.serialize_field(unit_field(self.unit), &self.distance)?;
        st.serialize_field("phi_u", &self.phi_u)?;
        st.serialize_field("phi_d", &self.phi_d)?;
        st.serialize_field("phi_r", &self.phi_r)?;
        st.serialize_field("bonus", &self.bonus)?;
        st.serialize_field("success", &self.success)?;
        st.serialize_field("step", &self.step)?;
        st.serialize_field("time", &self.time)?;
        st.serialize_field("clipped", &self.clipped)?;
        st.serialize_field("diverged", &self.diverged())?;
        if let Some(d) = divergence {
            st.serialize_field("divergence", &d)?;
        }
        st.end()
    }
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
    /// Episode cut by the step limit or a fault.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// The `info` of a reset.
///
/// On the wire the distance appears as `distance` and again as `distance_deg` or `distance_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct ResetInfo {
    /// Seed used, if the reset was seeded.
    pub seed: Option<u64>,
    /// The episode's target.
    pub target: Target,
    /// Initial distance (task unit).
    pub distance: f64,
    /// The unit of `distance`.
    pub unit: DistanceUnit,
    /// Spine: whether the muscles can hold the target at rest with every activation at most
    /// `config.hold_max_activation` (`sim::statics`); absent for point2point.
    pub holdable: Option<bool>,
}

impl Serialize for ResetInfo {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("ResetInfo", 5)?;
        if let Some(seed) = self.seed {
            st.serialize_field("seed", &seed)?;
        }
        st.serialize_field("target", &self.target)?;
        st.serialize_field("distance", &self.distance)?;
        st.serialize_field(unit_field(self.unit), &self.distance)?;
        if let Some(h) = self.holdable {
            st.serialize_field("holdable", &h)?;
        }
        st.end()
    }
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
    task: Box<dyn Task>,
    rng: ChaCha8Rng,
    last_seed: Option<u64>,
    /// The excitations of the action being stepped; after the step, those of the step before
    /// (the last step's are in `data.excitation`: the two swap at each step).
    excitation: Vec<f64>,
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
    /// Scratch: the simulation that a reset places target postures in to check that they can
    /// be held (made at the first reset that checks one).
    probe: Option<Box<Data>>,
    /// The next reset's draw, made ahead by [`Env::prepare_reset`].
    prepared: Option<PreparedDraw>,
    /// True after [`Env::step_deferred`] until [`Env::complete_step`]: the muscles' paths,
    /// lengths, speeds and forces in `data` are still those of an earlier state.
    forward_pending: bool,
}

/// A reset's target draw made ahead of the reset ([`Env::prepare_reset`]): valid for the reset
/// that finds the random stream where the draw started.
#[derive(Debug, Clone)]
struct PreparedDraw {
    /// The stream before the draw.
    from: ChaCha8Rng,
    /// The stream after it.
    to: ChaCha8Rng,
    /// What [`Task::draw_target`] gave.
    drawn: (Target, Option<bool>),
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
        let model = crate::model::strength::shared_with_strength(
            &model,
            config.strength,
            config.force_scale,
        );
        let nm = model.num_muscles();
        let task: Box<dyn Task> = if let Some(t) = SpineTask::new(&model) {
            Box::new(t)
        } else if let Some(t) = PointTask::new(&model) {
            Box::new(t)
        } else {
            return Err(ConfigError::new(
                "model",
                format!(
                    "model `{}` has no task (needs L1..L5 or `point`)",
                    model.name
                ),
            ));
        };
        let observation_space = task.observation_space(config.observation, nm);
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
            ActionMode::Spans => {
                let (of, names) = span_actions(&model);
                if names.len() == nm {
                    return Err(ConfigError::new(
                        "config.action",
                        "`spans` needs a model whose groups hold several fascicles with the same span",
                    ));
                }
                (of, names)
            }
        };
        let action_space = BoxSpace::uniform(action_names.len(), 0.0, 1.0);
        let params = SimParams::with_timestep(model.timestep);
        let data = Data::new_shared(&model);
        let mut env = Env {
            params,
            config,
            data,
            task,
            rng: ChaCha8Rng::seed_from_u64(seed.unwrap_or(0)),
            last_seed: seed,
            excitation: vec![0.0; nm],
            episode_steps: 0,
            observation: Vec::new(),
            observation_space,
            action_space,
            action_of,
            action_names,
            tracker: crate::fdat::Tracker::default(),
            probe: None,
            prepared: None,
            forward_pending: false,
            model,
        };
        env.reset(seed, None)?;
        Ok(env)
    }

    /// The model (with the config's strength and force scale applied).
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }
    /// The effective configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    /// The simulation state.
    ///
    /// After [`Env::step_deferred`], until [`Env::complete_step`] (which every other method that
    /// reads them runs first), the muscle arrays (paths, lengths, speeds, forces) are those of
    /// an earlier state; [`Env::forward_pending`] tells.
    pub fn data(&self) -> &Data {
        &self.data
    }
    /// Simulation parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }
    /// The task.
    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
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
        &self.data.excitation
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
        self.forward_pending = false;
        self.excitation.iter_mut().for_each(|e| *e = 0.0);
        self.episode_steps = 0;
        self.tracker.reset();
        let (drawn, known) = match self.prepared.take() {
            Some(p) if p.from == self.rng => {
                self.rng = p.to;
                p.drawn
            }
            _ => self.draw_target(),
        };
        let model = &self.model;
        let probe = (self.probe).get_or_insert_with(|| Box::new(Data::new_shared(model)));
        let (chosen, holdable) = match target {
            None => (drawn, known),
            Some(t) => {
                self.task.check_target(&t)?;
                (t, None)
            }
        };
        let holdable = holdable.or_else(|| {
            self.task
                .holdable(model, &chosen, self.config.hold_max_activation, probe)
        });
        self.task.set_target(&self.model, &chosen);
        self.observe();
        Ok((
            self.observation.clone(),
            ResetInfo {
                seed,
                target: chosen,
                distance: self.task.distance(&self.data),
                unit: self.task.unit(),
                holdable,
            },
        ))
    }

    /// The task's target draw from the random stream (advancing it), with the probe.
    fn draw_target(&mut self) -> (Target, Option<bool>) {
        let model = &self.model;
        let probe = (self.probe).get_or_insert_with(|| Box::new(Data::new_shared(model)));
        self.task
            .draw_target(model, &self.config, &mut self.rng, probe)
    }

    /// Make the next reset's target draw now (for the spine, the draw of a posture and the
    /// check that the muscles can hold it, most of a reset's time), so that a reset that follows
    /// without a seed takes it instead of drawing: a server does this in the time between
    /// requests, for the environments nearest the end of their episode. The reset gives the
    /// same bits either way: the draw depends only on the random stream, which steps do not
    /// use, and it is taken only when the stream is where the draw started (a seeded reset
    /// draws afresh). Nothing else changes.
    pub fn prepare_reset(&mut self) {
        if self.reset_prepared() {
            return;
        }
        let from = self.rng.clone();
        let drawn = self.draw_target();
        let to = std::mem::replace(&mut self.rng, from.clone());
        self.prepared = Some(PreparedDraw { from, to, drawn });
    }

    /// True when the next reset without a seed will take a draw made by
    /// [`Env::prepare_reset`].
    pub fn reset_prepared(&self) -> bool {
        self.prepared.as_ref().is_some_and(|p| p.from == self.rng)
    }

    fn observe(&mut self) {
        let mode = self.config.observation;
        let mut obs = std::mem::take(&mut self.observation);
        self.task.observe(&self.model, &self.data, mode, &mut obs);
        // Observations stay inside the declared space.
        for v in obs.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        self.observation_space.clip(&mut obs);
        self.observation = obs;
    }

    /// Current distance in the reward's unit (the unit of `phi_u`).
    pub fn distance_reward_unit(&self) -> f64 {
        self.task.reward_distance(&self.data, &self.config)
    }

    /// Map an action to fascicle excitations clipped to [0, 1] (the one place actions are
    /// clipped); returns the number of action values that were outside.
    pub fn excitations_from_action(
        &self,
        action: &[f64],
        out: &mut [f64],
    ) -> Result<usize, EnvError> {
        let clipped = check_values(action, self.action_space.len())?;
        if self.config.action == ActionMode::Muscles {
            // One action per fascicle, in order (`action_of` is 0, 1, ...): a pass that
            // vectorizes, the same values.
            for (e, a) in out.iter_mut().zip(action) {
                *e = a.clamp(0.0, 1.0);
            }
        } else {
            for (m, e) in out.iter_mut().enumerate() {
                *e = action[self.action_of[m]].clamp(0.0, 1.0);
            }
        }
        Ok(clipped)
    }

    /// Step with an action (in the action space; values outside are clipped and counted).
    pub fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        let mut e = std::mem::take(&mut self.excitation);
        let clipped = self.excitations_from_action(action, &mut e);
        self.excitation = e;
        Ok(self.step_excitations(clipped?, false))
    }

    /// [`Env::step`], leaving the muscles' forward stage of the new state (their paths, lengths,
    /// speeds, length Jacobians and forces: about half of a step's time, and nothing the
    /// transition needs) for [`Env::complete_step`]. A server steps a batch so and completes
    /// the steps between requests, while the client works, on a core that would wait otherwise.
    /// The trajectory is the same bits: the next step, [`Env::snapshot`], FDAT and
    /// [`Env::parts_mut`] complete a pending step first (a deferred next step in the stepping
    /// thread's scratch, `integrator::step_in_range_fused`, leaving its own pending), and a reset
    /// or a new state drops it.
    /// One thing comes a step later: non-finite muscle forces with a finite state (a degenerate
    /// path), which [`Env::step`] reports at once as a divergence, are found when the step is
    /// completed and reported by the next step (which then does not step).
    pub fn step_deferred(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        let mut e = std::mem::take(&mut self.excitation);
        let clipped = self.excitations_from_action(action, &mut e);
        self.excitation = e;
        Ok(self.step_excitations(clipped?, true))
    }

    /// Complete a step left by [`Env::step_deferred`] (nothing when none is pending): the
    /// muscles' forward stage of the current state and the check of their forces.
    pub fn complete_step(&mut self) {
        if std::mem::take(&mut self.forward_pending) {
            crate::integrator::finish_step(&self.model, &mut self.data);
        }
    }

    /// True after [`Env::step_deferred`] until the step is completed ([`Env::complete_step`]).
    pub fn forward_pending(&self) -> bool {
        self.forward_pending
    }

    /// Step with fascicle excitations (one per muscle; values outside [0, 1] are clipped and
    /// counted).
    pub fn step_with_excitations(&mut self, excitation: &[f64]) -> Result<Transition, EnvError> {
        let clipped = check_values(excitation, self.model.num_muscles())?;
        for (d, s) in self.excitation.iter_mut().zip(excitation) {
            *d = s.clamp(0.0, 1.0);
        }
        Ok(self.step_excitations(clipped, false))
    }

    /// One step with `self.excitation` (checked and in [0, 1]) and the task's report; with
    /// `defer`, the muscles' forward stage is left pending ([`Env::step_deferred`]).
    fn step_excitations(&mut self, clipped: usize, defer: bool) -> Transition {
        // A deferred step after a deferred step does the one left pending in the stepping
        // thread's scratch, and leaves its own pending (`integrator::step_in_range_fused`).
        // Otherwise a step left pending is completed first: this one assembles from its arrays.
        let fused = defer && self.forward_pending && self.data.divergence.is_none();
        if !fused {
            self.complete_step();
        }
        // The new excitations become the simulation's (also when it has diverged and does not
        // step: they are the last action's), the last step's stay for the reward's change term.
        std::mem::swap(&mut self.excitation, &mut self.data.excitation);
        if fused {
            let (model, params) = (&self.model, &self.params);
            if crate::integrator::step_in_range_fused(model, params, &mut self.data) {
                self.episode_steps += 1;
            }
        } else if self.data.divergence.is_none() {
            let (model, params) = (&self.model, &self.params);
            if defer {
                crate::integrator::step_in_range_deferred(model, params, &mut self.data);
                self.forward_pending = true;
            } else {
                crate::integrator::step_in_range(model, params, &mut self.data);
            }
            self.episode_steps += 1;
        }
        let fault = self.data.divergence.map(Fault::Diverged);
        let cfg = &self.config;
        let distance = self.task.distance(&self.data);
        let success = fault.is_none() && distance < self.task.success_threshold(cfg);
        let terms = RewardTerms::with_penalty(
            cfg.tracking_penalty,
            self.task.reward_distance(&self.data, cfg),
            cfg.delta_t,
            &self.data.excitation,
            &self.excitation,
            if success { cfg.bonus } else { 0.0 },
        );
        let mut reward = reward(&terms, &cfg.weights);
        if fault.is_some() || !reward.is_finite() {
            reward = 0.0;
        }
        let terminated = success && cfg.terminate_on_success;
        let truncated = !terminated && (self.episode_steps >= cfg.max_steps || fault.is_some());
        if fault.is_none() {
            self.observe();
        }
        let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
        Transition {
            observation: self.observation.clone(),
            reward,
            terminated,
            truncated,
            info: StepInfo {
                distance: fin(distance),
                unit: self.task.unit(),
                phi_u: fin(terms.phi_u),
                phi_d: terms.phi_d,
                phi_r: terms.phi_r,
                bonus: terms.bonus,
                success,
                step: self.episode_steps,
                time: self.data.time,
                clipped,
                fault,
            },
        }
    }

    /// The current target.
    pub fn target(&self) -> Target {
        self.task.target()
    }

    /// Full state snapshot (of a step left pending, completed on a copy: the environment is
    /// not changed).
    pub fn snapshot(&self) -> StateSnapshot {
        let model = &self.model;
        let completed;
        let data = if self.forward_pending {
            let mut d = self.data.clone();
            crate::integrator::finish_step(model, &mut d);
            completed = d;
            &completed
        } else {
            &self.data
        };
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
        let target = self.task.target_state();
        let muscles = (0..model.num_muscles())
            .map(|m| MuscleState {
                name: model.muscles.name[m].clone(),
                group: model.groups[model.muscles.group[m]].name.clone(),
                side: model.muscles.side[m],
                excitation: data.excitation[m],
                activation: data.activation[m],
                length: data.muscle_length[m],
                velocity: data.muscle_velocity[m],
                force: data.muscle_force[m],
                path: data
                    .muscle_path(model, m)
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
        self.forward_pending = false;
        // FDAT starts a new approach from the pose just set.
        self.tracker.reset();
        self.observe();
        Ok(())
    }

    /// FDAT settings: the reward's weights (or the config's `fdat` overrides) turned into the
    /// QP's coefficients by the tracking scale. With `degrees` FDAT minimizes the reward's own
    /// per-step cost with the pose predicted `tau` ahead at the next step's velocities,
    /// `w_u k^2 |e - tau (v - v_ref)|^2 / (2 Delta_t) + w_d ||a - a0||^2 / 2 + w_r ||a||^2 / 2` (k = 180 / pi
    /// degrees per radian), which is
    /// `c_u = w_u k^2 tau^2 / (2 Delta_t)`, `c_d = w_d / 2`, `c_r = w_r / 2`. With `literal` it is
    /// ArtiSynth's QP: `c_u = w_u`, `c_d = w_d / h`, `c_r = w_r` (point2point's at either scale).
    pub fn fdat_settings(&self) -> crate::fdat::FdatSettings {
        let cfg = &self.config;
        let f = &cfg.fdat;
        let w = &cfg.weights;
        let (w_u, w_d, w_r) = (
            f.w_u.unwrap_or(w.w_u),
            f.w_d.unwrap_or(w.w_d),
            f.w_r.unwrap_or(w.w_r),
        );
        // Point2point's distance is in metres at either scale; its FDAT keeps ArtiSynth's QP.
        let literal = cfg.tracking_scale == TrackingScale::Literal
            || self.task.unit() == DistanceUnit::Metres;
        if literal {
            crate::fdat::FdatSettings {
                tau: f.tau,
                approach_time: f.approach_time,
                tracking: w_u,
                change: w_d / self.params.timestep,
                effort: w_r,
            }
        } else {
            let k = 180.0 / std::f64::consts::PI;
            crate::fdat::FdatSettings {
                tau: f.tau,
                approach_time: f.approach_time,
                tracking: w_u * k * k * f.tau * f.tau / (2.0 * cfg.delta_t),
                change: w_d / 2.0,
                effort: w_r / 2.0,
            }
        }
    }

    /// FDAT excitations (one per fascicle) for the current state and target, without stepping.
    pub fn track(&mut self) -> Result<crate::fdat::TrackResult, crate::fdat::FdatError> {
        self.complete_step();
        if self.data.divergence.is_some() {
            return Err(crate::fdat::FdatError::Singular);
        }
        let settings = self.fdat_settings();
        let approach = self
            .tracker
            .approach(&self.data, &settings, self.params.timestep);
        let (rows, vstar) =
            self.task
                .fdat_rows(&self.model, &self.data, settings.tau, approach.as_ref());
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
        self.task.hold(&self.model)
    }

    /// Step with FDAT's excitations; returns the transition and the FDAT solution.
    pub fn step_fdat(
        &mut self,
    ) -> Result<(Transition, crate::fdat::TrackResult), crate::fdat::FdatError> {
        let r = self.track()?;
        self.excitation.copy_from_slice(&r.excitation);
        Ok((self.step_excitations(0, false), r))
    }

    /// Mutable access to the simulation data and model together, for controllers (FDAT).
    pub fn parts_mut(&mut self) -> (&Arc<Model>, &SimParams, &mut Data) {
        self.complete_step();
        (&self.model, &self.params, &mut self.data)
    }
}

/// The `spans` action mode: for each fascicle, its action index, and the action names
/// (`GROUP_LOWEST-HIGHEST`, body names), in the order of first appearance.
fn span_actions(model: &Model) -> (Vec<usize>, Vec<String>) {
    let mut keys: Vec<(usize, usize, usize)> = Vec::new();
    let mut of = Vec::with_capacity(model.num_muscles());
    for m in 0..model.num_muscles() {
        let bodies = model.muscles.path_of(m).iter().filter_map(|e| match e {
            crate::model::PathElement::Point { body, .. } => Some(body.0),
            crate::model::PathElement::Wrap { .. } => None,
        });
        let (lo, hi) = bodies.fold((usize::MAX, 0), |(lo, hi), b| (lo.min(b), hi.max(b)));
        let key = (model.muscles.group[m], lo, hi);
        let idx = keys.iter().position(|k| *k == key).unwrap_or_else(|| {
            keys.push(key);
            keys.len() - 1
        });
        of.push(idx);
    }
    let names = keys
        .iter()
        .map(|(g, lo, hi)| {
            let body = |b: usize| model.bodies.name.get(b).map_or("?", String::as_str);
            format!("{}_{}-{}", model.groups[*g].name, body(*lo), body(*hi))
        })
        .collect();
    (of, names)
}

/// Check an action or excitation vector ([`crate::integrator::check_excitation`]); returns how
/// many values lie outside [0, 1] (they are clipped).
fn check_values(values: &[f64], expected: usize) -> Result<usize, EnvError> {
    use crate::StepError;
    crate::integrator::check_excitation(values, expected).map_err(|e| match e {
        StepError::ExcitationLength { expected, got } => EnvError::ActionLength { expected, got },
        StepError::NonFinite { index } => EnvError::NonFinite { index },
    })
}
