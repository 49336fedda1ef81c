//! One hosted environment: the [`Env`] behind its own mutex, with what can be read without
//! locking it (spaces, counters, the fault state, the last step).

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64};
use std::sync::Mutex;

use serde::Serialize;
use sim::env::{BoxSpace, Env, EnvConfig, StepInfo};

use crate::auth::Caller;

/// Which task an environment runs (decides how reset targets are read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// Lumbar spine: targets in degrees.
    Spine,
    /// Point2point: target positions.
    Point,
}

/// One hosted environment and what can be read without locking it.
#[derive(Debug)]
pub struct Slot {
    /// Id.
    pub id: u64,
    /// Model name.
    pub model: String,
    /// Task kind.
    pub kind: TaskKind,
    /// The effective configuration.
    pub config: EnvConfig,
    /// Observation space.
    pub observation_space: BoxSpace,
    /// Action space.
    pub action_space: BoxSpace,
    /// Names of the action elements (muscles, or `GROUP_side`).
    pub action_names: Vec<String>,
    /// For each fascicle, the action element that drives it ([`sim::env::Env::action_of`]).
    pub action_of: Vec<usize>,
    /// Who created it (and alone may use it).
    pub owner: Caller,
    /// The environment; locked only by [`super::Registry`]'s guarded run (and by watchers).
    pub(super) env: Mutex<Env>,
    /// Why the environment is faulted (a panic in its code), until a reset recovers it. Written
    /// only under the `env` lock.
    pub(super) fault: parking_lot::Mutex<Option<String>>,
    pub(super) created_ms: u64,
    pub(super) last_used_ms: AtomicU64,
    pub(super) episode_step: AtomicU32,
    pub(super) steps: AtomicU64,
    pub(super) episodes: AtomicU64,
    pub(super) last_step: parking_lot::Mutex<Option<LastStep>>,
    /// Whether the next reset's draw is made ([`sim::env::Env::reset_prepared`]), as of the
    /// last guarded run.
    pub(super) reset_prepared: AtomicBool,
}

/// What the last step of an environment reported, kept for watchers (the viewer's event
/// stream) that did not make the step.
#[derive(Debug, Clone, Serialize)]
pub struct LastStep {
    /// Reward.
    pub reward: f64,
    /// Episode ended by success.
    pub terminated: bool,
    /// Episode cut by the step limit or a divergence.
    pub truncated: bool,
    /// The step's info.
    pub info: StepInfo,
}

impl Slot {
    /// A slot for `env`, created at `now_ms` (registry time), not faulted, one episode begun.
    pub(super) fn new(id: u64, model: &str, owner: Caller, env: Env, now_ms: u64) -> Slot {
        let kind = match env.task().kind() {
            sim::env::TaskKind::Spine => TaskKind::Spine,
            sim::env::TaskKind::Point => TaskKind::Point,
        };
        Slot {
            id,
            model: model.to_string(),
            kind,
            config: env.config().clone(),
            observation_space: env.observation_space().clone(),
            action_space: env.action_space().clone(),
            action_names: env.action_names().to_vec(),
            action_of: env.action_of().to_vec(),
            owner,
            env: Mutex::new(env),
            fault: parking_lot::Mutex::new(None),
            created_ms: now_ms,
            last_used_ms: AtomicU64::new(now_ms),
            episode_step: AtomicU32::new(0),
            steps: AtomicU64::new(0),
            episodes: AtomicU64::new(1),
            last_step: parking_lot::Mutex::new(None),
            reset_prepared: AtomicBool::new(false),
        }
    }

    /// True when `caller` may use this environment (it created it).
    pub fn visible_to(&self, caller: Caller) -> bool {
        self.owner == caller
    }

    /// Why the environment is faulted (it panicked and was not reset since), if it is.
    pub fn fault(&self) -> Option<String> {
        self.fault.lock().clone()
    }

    /// What the last step reported (`None` before the first step).
    pub fn last_step(&self) -> Option<LastStep> {
        self.last_step.lock().clone()
    }
}
