//! The environments a server hosts: a map from id to a slot holding one [`Env`] behind its own
//! mutex, so one environment is never stepped by two requests at once while different
//! environments step in parallel.
//!
//! Invariants:
//! - ids are allocated sequentially from 1 and never reused within a process;
//! - a thread holds at most one environment lock at a time (batches lock each of their unique
//!   environments once, one after the other on each worker), so locking cannot deadlock;
//! - the map lock is never held while an environment runs;
//! - a panic in environment code is caught while its lock is held (so the lock is never
//!   poisoned): the environment is marked *faulted*, a step that panicked (and every step after
//!   it) ends the episode like a divergence (`truncated`, `info.diverged`), and a reset recovers
//!   it; only when a reset itself panics is the environment dropped. The other environments and
//!   the process go on;
//! - an environment belongs to the [`Caller`] that created it; lookups on behalf of another
//!   caller answer 404, as for an id that never existed.
//!
//! Every method here is blocking CPU work: call it off the async executor threads.

use std::collections::{HashMap, HashSet, VecDeque};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, TryLockError};
use std::time::{Duration, Instant};

use parking_lot::RwLock;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;
use sim::env::{
    BoxSpace, Env, EnvConfig, ResetInfo, SetState, StateSnapshot, StepInfo, Target, Transition,
};

use sim::fdat::FdatError;

use crate::auth::Caller;
use crate::codec::json::parse_target;
use crate::error::ApiError;

/// How many expired ids are remembered (to answer "expired" rather than "no such").
const EXPIRED_MEMORY: usize = 65_536;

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
    /// Who created it (and alone may use it).
    pub owner: Caller,
    env: Mutex<Env>,
    /// Why the environment is faulted (a panic in its code), until a reset recovers it. Written
    /// only under the `env` lock.
    fault: parking_lot::Mutex<Option<String>>,
    created_ms: u64,
    last_used_ms: AtomicU64,
    episode_step: AtomicU32,
    steps: AtomicU64,
    episodes: AtomicU64,
    last_step: parking_lot::Mutex<Option<LastStep>>,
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

/// A row of `GET /envs`.
#[derive(Debug, Clone, Serialize)]
pub struct EnvSummary {
    /// Id.
    pub id: u64,
    /// Model name.
    pub model: String,
    /// Steps in the current episode.
    pub step: u32,
    /// Steps since creation.
    pub total_steps: u64,
    /// Episodes started (resets, including the one at creation).
    pub episodes: u64,
    /// Seconds since creation.
    pub age_s: f64,
    /// Seconds since last use.
    pub idle_s: f64,
}

/// What the FDAT controller did in a step (`fdat` in the step response).
#[derive(Debug, Clone, Serialize)]
pub struct FdatReport {
    /// The excitations it applied, one per fascicle.
    pub excitation: Vec<f64>,
    /// Wall time of linearization and QP, microseconds.
    pub solve_time_us: f64,
    /// Wall time of the QP alone, microseconds.
    pub qp_time_us: f64,
    /// QP iterations.
    pub iterations: usize,
    /// QP objective at the solution.
    pub objective: f64,
}

/// Whether the muscles can hold an environment's target at rest (`GET /envs/{id}/hold`).
#[derive(Debug, Clone, Serialize)]
pub struct HoldReport {
    /// True when the least residual is within `tolerance_nm`.
    pub holdable: bool,
    /// Least joint-moment residual over all activations in [0, 1], N m.
    pub residual_nm: f64,
    /// The tolerance `holdable` uses, N m.
    pub tolerance_nm: f64,
    /// The joint (spring) with the largest residual; `None` when holdable.
    pub worst_joint: Option<String>,
    /// Joint-moment norm with zero activation, N m.
    pub passive_nm: f64,
    /// Muscles above 0.99 in the best activations.
    pub saturated: usize,
    /// The best activations, one per muscle fascicle.
    pub activation: Vec<f64>,
}

/// Counters for `/metrics`.
#[derive(Debug, Default)]
pub struct Stats {
    /// Environment steps taken.
    pub steps: AtomicU64,
    /// Resets (explicit, batch and autoreset).
    pub resets: AtomicU64,
    /// Environments created.
    pub created: AtomicU64,
    /// Environments deleted by clients.
    pub deleted: AtomicU64,
    /// Environments removed by the idle timeout.
    pub expired: AtomicU64,
    /// Steps that reported a diverged simulation.
    pub diverged_steps: AtomicU64,
    /// Panics caught in environment code (each faults its environment until a reset).
    pub faults: AtomicU64,
    /// Environments dropped because a reset could not recover them from a fault.
    pub panics: AtomicU64,
}

/// Actions of a batch: JSON rows, or one flat row-major block from the binary format.
#[derive(Debug, Clone)]
pub enum Actions {
    /// One row per environment.
    Rows(Vec<Vec<f64>>),
    /// `n * dim` values, row-major.
    Flat {
        /// Values.
        data: Vec<f64>,
        /// Row length.
        dim: usize,
        /// Number of rows.
        rows: usize,
    },
}

impl Actions {
    /// Number of rows.
    pub fn len(&self) -> usize {
        match self {
            Actions::Rows(r) => r.len(),
            Actions::Flat { rows, .. } => *rows,
        }
    }
    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        match self {
            Actions::Rows(r) => &r[i],
            Actions::Flat { data, dim, .. } => &data[i * dim..(i + 1) * dim],
        }
    }
}

/// One environment's result in a batch step.
#[derive(Debug, Clone)]
pub struct BatchItem {
    /// The step (its observation and info are the ended episode's last when `reset` is set).
    pub transition: Transition,
    /// Autoreset: the new episode's first observation and reset info.
    pub reset: Option<(Vec<f32>, ResetInfo)>,
}

impl BatchItem {
    /// The observation to return in `observations`.
    pub fn observation(&self) -> &[f32] {
        match &self.reset {
            Some((obs, _)) => obs,
            None => &self.transition.observation,
        }
    }
}

/// Remembered expired ids (with their owners), oldest first, bounded.
#[derive(Debug, Default)]
struct Expired {
    order: VecDeque<u64>,
    owners: HashMap<u64, Caller>,
}

impl Expired {
    fn insert(&mut self, id: u64, owner: Caller) {
        if self.owners.insert(id, owner).is_none() {
            self.order.push_back(id);
            while self.order.len() > EXPIRED_MEMORY {
                if let Some(old) = self.order.pop_front() {
                    self.owners.remove(&old);
                }
            }
        }
    }
}

/// The transition reported for a step of a faulted environment: the episode ends (`truncated`,
/// `info.diverged` without a `divergence` reason), reward 0, the last observation kept (zeros
/// clipped into the space when it is unusable).
fn fault_transition(slot: &Slot, env: &Env) -> Transition {
    let space = &slot.observation_space;
    let mut observation = env.observation().to_vec();
    if observation.len() != space.len() || !observation.iter().all(|x| x.is_finite()) {
        observation = vec![0.0; space.len()];
        space.clip(&mut observation);
    }
    let time = env.data().time;
    Transition {
        observation,
        reward: 0.0,
        terminated: false,
        truncated: true,
        info: StepInfo::internal_fault(env.task().unit(), env.episode_steps(), time),
    }
}

/// True when `t` reports a fault (diverged without a simulation reason), not a divergence.
pub fn is_fault(t: &Transition) -> bool {
    t.info.is_internal_fault()
}

/// All hosted environments.
#[derive(Debug)]
pub struct Registry {
    envs: RwLock<HashMap<u64, Arc<Slot>>>,
    next_id: AtomicU64,
    max_envs: usize,
    idle_timeout: Option<Duration>,
    expired: parking_lot::Mutex<Expired>,
    epoch: Instant,
    stats: Stats,
}

impl Registry {
    /// An empty registry holding at most `max_envs` environments; `idle_timeout` is only used
    /// to word the 404 of an expired id.
    pub fn new(max_envs: usize, idle_timeout: Option<Duration>) -> Self {
        Registry {
            envs: RwLock::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            max_envs,
            idle_timeout,
            expired: parking_lot::Mutex::new(Expired::default()),
            epoch: Instant::now(),
            stats: Stats::default(),
        }
    }

    fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }

    /// Counters.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Number of live environments.
    pub fn len(&self) -> usize {
        self.envs.read().len()
    }

    /// True when no environment is hosted.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Create an environment of a shipped model for the anonymous caller (see
    /// [`Registry::create_for`]).
    pub fn create(
        &self,
        model: &str,
        seed: Option<u64>,
        config: Option<&Value>,
    ) -> Result<Arc<Slot>, ApiError> {
        self.create_for(Caller::ANONYMOUS, None, model, seed, config)
    }

    /// Live environments owned by `caller`.
    pub fn count_owned(&self, caller: Caller) -> usize {
        self.envs
            .read()
            .values()
            .filter(|s| s.owner == caller)
            .count()
    }

    fn check_room(
        &self,
        map: &HashMap<u64, Arc<Slot>>,
        caller: Caller,
        caller_max: Option<usize>,
    ) -> Result<(), ApiError> {
        if map.len() >= self.max_envs {
            return Err(ApiError::TooManyEnvs { max: self.max_envs });
        }
        if let Some(max) = caller_max {
            if map.values().filter(|s| s.owner == caller).count() >= max {
                return Err(ApiError::TooManyEnvsForToken { max });
            }
        }
        Ok(())
    }

    /// Create an environment of a shipped model, owned by `caller`, which may hold at most
    /// `caller_max` environments (besides the global limit). `config` is the client's JSON
    /// object (absent keys take their defaults).
    pub fn create_for(
        &self,
        caller: Caller,
        caller_max: Option<usize>,
        model: &str,
        seed: Option<u64>,
        config: Option<&Value>,
    ) -> Result<Arc<Slot>, ApiError> {
        let shared = match sim::model::builtin::get(model) {
            None => {
                return Err(ApiError::NotFound {
                    detail: format!(
                        "no model `{model}` (shipped: {})",
                        sim::model::builtin::names().collect::<Vec<_>>().join(", ")
                    ),
                    field: Some("model".into()),
                })
            }
            Some(Err(e)) => return Err(ApiError::internal(format!("model `{model}`: {e}"))),
            Some(Ok(m)) => m,
        };
        let empty = Value::Object(Default::default());
        let config = EnvConfig::from_json(config.unwrap_or(&empty))?;
        // Checked before the (costly) construction and again under the write lock.
        self.check_room(&self.envs.read(), caller, caller_max)?;
        let env =
            catch_unwind(AssertUnwindSafe(|| Env::new(shared, config, seed))).map_err(|p| {
                ApiError::internal(format!("creating `{model}` panicked: {}", msg(&p)))
            })??;
        let kind = match env.task().kind() {
            sim::env::TaskKind::Spine => TaskKind::Spine,
            sim::env::TaskKind::Point => TaskKind::Point,
        };
        let now = self.now_ms();
        let mut map = self.envs.write();
        self.check_room(&map, caller, caller_max)?;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let slot = Arc::new(Slot {
            id,
            model: model.to_string(),
            kind,
            config: env.config().clone(),
            observation_space: env.observation_space().clone(),
            action_space: env.action_space().clone(),
            action_names: env.action_names().to_vec(),
            owner: caller,
            env: Mutex::new(env),
            fault: parking_lot::Mutex::new(None),
            created_ms: now,
            last_used_ms: AtomicU64::new(now),
            episode_step: AtomicU32::new(0),
            steps: AtomicU64::new(0),
            episodes: AtomicU64::new(1),
            last_step: parking_lot::Mutex::new(None),
        });
        map.insert(id, slot.clone());
        drop(map);
        self.stats.created.fetch_add(1, Ordering::Relaxed);
        tracing::info!(id, model, "environment created");
        Ok(slot)
    }

    /// The slot of `id`, marked as used; 404 (saying so when it expired) otherwise. Whoever
    /// owns it: handlers check the caller first ([`Registry::get_for`], the `EnvId` extractor).
    pub fn get(&self, id: u64) -> Result<Arc<Slot>, ApiError> {
        let slot = self.envs.read().get(&id).cloned();
        match slot {
            Some(s) => {
                s.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
                Ok(s)
            }
            None => Err(self.missing(id, None)),
        }
    }

    /// The slot of `id` if `caller` owns it, marked as used; otherwise the same 404 as for an id
    /// that never existed (saying "expired" only to the owner of an expired id).
    pub fn get_for(&self, id: u64, caller: Caller) -> Result<Arc<Slot>, ApiError> {
        let slot = self.envs.read().get(&id).cloned();
        match slot {
            Some(s) if s.visible_to(caller) => {
                s.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
                Ok(s)
            }
            Some(_) => Err(ApiError::no_env(id)),
            None => Err(self.missing(id, Some(caller))),
        }
    }

    fn missing(&self, id: u64, caller: Option<Caller>) -> ApiError {
        let expired_owner = self.expired.lock().owners.get(&id).copied();
        let says_expired = match (expired_owner, caller) {
            (Some(owner), Some(c)) => owner == c,
            (Some(_), None) => true,
            (None, _) => false,
        };
        if says_expired {
            let after = self
                .idle_timeout
                .map(|t| format!(" after {} s without use", t.as_secs_f64()))
                .unwrap_or_default();
            ApiError::NotFound {
                detail: format!("environment {id} expired{after}"),
                field: None,
            }
        } else {
            ApiError::no_env(id)
        }
    }

    /// Remove `id` (404 if absent). A request already running on it finishes first.
    pub fn remove(&self, id: u64) -> Result<(), ApiError> {
        match self.envs.write().remove(&id) {
            Some(_) => {
                self.stats.deleted.fetch_add(1, Ordering::Relaxed);
                tracing::info!(id, "environment deleted");
                Ok(())
            }
            None => Err(self.missing(id, None)),
        }
    }

    /// Every environment, by id.
    pub fn list(&self) -> Vec<EnvSummary> {
        let mut slots: Vec<Arc<Slot>> = self.envs.read().values().cloned().collect();
        slots.sort_by_key(|s| s.id);
        slots.iter().map(|s| self.summary(s)).collect()
    }

    /// The environments `caller` owns, by id.
    pub fn list_for(&self, caller: Caller) -> Vec<EnvSummary> {
        let mut slots: Vec<Arc<Slot>> = self
            .envs
            .read()
            .values()
            .filter(|s| s.visible_to(caller))
            .cloned()
            .collect();
        slots.sort_by_key(|s| s.id);
        slots.iter().map(|s| self.summary(s)).collect()
    }

    /// One environment's summary.
    pub fn summary(&self, s: &Slot) -> EnvSummary {
        let now = self.now_ms();
        EnvSummary {
            id: s.id,
            model: s.model.clone(),
            step: s.episode_step.load(Ordering::Relaxed),
            total_steps: s.steps.load(Ordering::Relaxed),
            episodes: s.episodes.load(Ordering::Relaxed),
            age_s: now.saturating_sub(s.created_ms) as f64 / 1e3,
            idle_s: now.saturating_sub(s.last_used_ms.load(Ordering::Relaxed)) as f64 / 1e3,
        }
    }

    /// Run `f` on the environment of `slot` under its lock, telling it whether the environment
    /// is faulted. A panic in `f` is caught with the lock still held (so the lock is not
    /// poisoned), faults the environment and is returned as `Err(message)`.
    fn locked<T>(&self, slot: &Slot, f: impl FnOnce(&mut Env, bool) -> T) -> Result<T, String> {
        // Our own panics never poison the lock (they are caught below while it is held); take
        // the environment anyway if something else did, and fault it.
        let mut env = slot.env.lock().unwrap_or_else(|poisoned| {
            slot.env.clear_poison();
            *slot.fault.lock() = Some("its lock was poisoned".into());
            poisoned.into_inner()
        });
        let faulted = slot.fault.lock().is_some();
        let caught = catch_unwind(AssertUnwindSafe(|| f(&mut env, faulted)));
        slot.episode_step
            .store(env.episode_steps(), Ordering::Relaxed);
        let result = caught.map_err(|p| {
            let why = msg(&p);
            *slot.fault.lock() = Some(why.clone());
            self.stats.faults.fetch_add(1, Ordering::Relaxed);
            tracing::error!(
                id = slot.id,
                why,
                "environment code panicked: the episode is over; a reset recovers it"
            );
            why
        });
        drop(env);
        slot.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
        result
    }

    /// Run `f` on the environment of `slot` under its lock (faulted or not). A panic in `f`
    /// faults the environment (a reset recovers it) and is a 500.
    pub fn with_env<T>(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Env) -> Result<T, ApiError>,
    ) -> Result<T, ApiError> {
        match self.locked(slot, |env, _| f(env)) {
            Ok(r) => r,
            Err(why) => Err(ApiError::internal(format!(
                "environment {} panicked ({why}); reset it to go on",
                slot.id
            ))),
        }
    }

    /// Step `slot` with `f`, or, when it is faulted (or `f` panics), report the fault
    /// transition (the episode ends; a reset recovers it).
    fn step_guarded(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Env) -> Result<Transition, ApiError>,
    ) -> Result<Transition, ApiError> {
        let first = self.locked(slot, |env, faulted| {
            if faulted {
                Ok(fault_transition(slot, env))
            } else {
                f(env)
            }
        });
        match first {
            Ok(r) => r,
            Err(_) => self
                .locked(slot, |env, _| fault_transition(slot, env))
                .map_err(|why| self.drop_broken(slot.id, &why)),
        }
    }

    /// Reset `env` (of `slot`, under its lock); clears a fault when the environment is usable
    /// afterwards. Returns `None` when it is not (it stays faulted).
    fn reset_locked(
        slot: &Slot,
        env: &mut Env,
        seed: Option<u64>,
        target: Option<Target>,
    ) -> Result<Option<(Vec<f32>, ResetInfo)>, ApiError> {
        let r = env.reset(seed, target)?;
        let mut fault = slot.fault.lock();
        if fault.is_some() {
            let usable = r.0.len() == slot.observation_space.len()
                && env.excitation().len() == env.model().num_muscles();
            if !usable {
                return Ok(None);
            }
            tracing::info!(id = slot.id, "faulted environment recovered by a reset");
            *fault = None;
        }
        Ok(Some(r))
    }

    fn drop_broken(&self, id: u64, why: &str) -> ApiError {
        if self.envs.write().remove(&id).is_some() {
            self.stats.panics.fetch_add(1, Ordering::Relaxed);
        }
        tracing::error!(id, why, "environment dropped: a reset could not recover it");
        ApiError::internal(format!("environment {id} was dropped: {why}"))
    }

    fn count_step(&self, slot: &Slot, t: &Transition) {
        // Before the counter, so a watcher that sees the new count also finds this step.
        *slot.last_step.lock() = Some(LastStep {
            reward: t.reward,
            terminated: t.terminated,
            truncated: t.truncated,
            info: t.info.clone(),
        });
        slot.steps.fetch_add(1, Ordering::Relaxed);
        self.stats.steps.fetch_add(1, Ordering::Relaxed);
        if t.info.diverged() {
            self.stats.diverged_steps.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn count_reset(&self, slot: &Slot) {
        slot.episodes.fetch_add(1, Ordering::Relaxed);
        self.stats.resets.fetch_add(1, Ordering::Relaxed);
    }

    /// Reset environment `id`, with an optional seed and a target (JSON, in the task's form).
    pub fn reset(
        &self,
        id: u64,
        seed: Option<u64>,
        target: Option<&Value>,
    ) -> Result<(Vec<f32>, ResetInfo), ApiError> {
        let slot = self.get(id)?;
        let target: Option<Target> = target.map(|t| parse_target(slot.kind, t)).transpose()?;
        let r = match self.locked(&slot, |env, _| Self::reset_locked(&slot, env, seed, target)) {
            Ok(Ok(Some(r))) => r,
            Ok(Err(e)) => return Err(e),
            Ok(Ok(None)) => return Err(self.drop_broken(id, "unusable after a panic")),
            Err(why) => return Err(self.drop_broken(id, &format!("its reset panicked: {why}"))),
        };
        self.count_reset(&slot);
        Ok(r)
    }

    /// Step environment `id` with an action.
    pub fn step(&self, id: u64, action: &[f64]) -> Result<Transition, ApiError> {
        let slot = self.get(id)?;
        let t = self.step_guarded(&slot, |env| Ok(env.step(action)?))?;
        self.count_step(&slot, &t);
        Ok(t)
    }

    /// Step environment `id` with the FDAT controller's excitations (`sim::env::Env::step_fdat`).
    /// A faulted environment has no FDAT solution (422, like a diverged one); a panic while
    /// solving or stepping faults it and reports the fault transition without a report.
    pub fn step_fdat(&self, id: u64) -> Result<(Transition, Option<FdatReport>), ApiError> {
        let slot = self.get(id)?;
        let run = self.locked(&slot, |env, faulted| {
            if faulted {
                return Err(ApiError::unprocessable(
                    "controller",
                    "fdat: the environment faulted (an internal error ended its episode); reset first",
                ));
            }
            match env.step_fdat() {
            Ok(ok) => Ok(ok),
            Err(FdatError::Singular) => Err(ApiError::unprocessable(
                "controller",
                "fdat: the simulation is diverged (its linear system is singular); reset first",
            )),
            Err(e @ FdatError::Qp(_)) => Err(ApiError::internal(format!("fdat on env {id}: {e}"))),
        }
        });
        let (t, report) = match run {
            Ok(r) => {
                let (t, r) = r?;
                let report = FdatReport {
                    excitation: r.excitation,
                    solve_time_us: r.solve_time_us,
                    qp_time_us: r.qp_time_us,
                    iterations: r.iterations,
                    objective: r.objective,
                };
                (t, Some(report))
            }
            Err(_) => {
                let t = self
                    .locked(&slot, |env, _| fault_transition(&slot, env))
                    .map_err(|why| self.drop_broken(id, &why))?;
                (t, None)
            }
        };
        self.count_step(&slot, &t);
        Ok((t, report))
    }

    /// FDAT excitations for environment `id`'s current state and target, without stepping
    /// (`sim::env::Env::track`).
    pub fn track(&self, id: u64) -> Result<FdatReport, ApiError> {
        let slot = self.get(id)?;
        self.with_env(&slot, |env| match env.track() {
            Ok(r) => Ok(FdatReport {
                excitation: r.excitation,
                solve_time_us: r.solve_time_us,
                qp_time_us: r.qp_time_us,
                iterations: r.iterations,
                objective: r.objective,
            }),
            Err(FdatError::Singular) => Err(ApiError::unprocessable(
                "controller",
                "fdat: the simulation is diverged (its linear system is singular); reset first",
            )),
            Err(e @ FdatError::Qp(_)) => Err(ApiError::internal(format!("fdat on env {id}: {e}"))),
        })
    }

    /// Whether the muscles can hold environment `id`'s current target at rest at all, whatever
    /// the controller (`sim::env::Env::hold_target`). Nothing is stepped.
    pub fn hold(&self, id: u64) -> Result<HoldReport, ApiError> {
        let slot = self.get(id)?;
        self.with_env(&slot, |env| match env.hold_target() {
            None => Err(ApiError::unprocessable(
                "model",
                "hold: this model's task has no posture target (the spine models have one)",
            )),
            Some(Ok(h)) => {
                let tolerance = sim::statics::HOLD_TOLERANCE;
                let holdable = h.holdable(tolerance);
                Ok(HoldReport {
                    holdable,
                    residual_nm: h.residual_norm,
                    tolerance_nm: tolerance,
                    worst_joint: (!holdable)
                        .then(|| env.model().springs.name[h.worst_spring.0].clone()),
                    passive_nm: h.passive_norm,
                    saturated: h.saturated,
                    activation: h.activation,
                })
            }
            Some(Err(e)) => Err(ApiError::internal(format!("hold on env {id}: {e}"))),
        })
    }

    /// The slot of `id` without marking it used: a watcher must not keep an environment from
    /// expiring.
    pub fn peek(&self, id: u64) -> Option<Arc<Slot>> {
        self.envs.read().get(&id).cloned()
    }

    /// The state of `slot` and its last step, read under its lock without marking it used
    /// (for watchers). A lock poisoned by a panic is an error here; the next request that uses
    /// the environment drops it.
    pub fn watch(&self, slot: &Slot) -> Result<(StateSnapshot, Option<LastStep>), ApiError> {
        let env = slot
            .env
            .lock()
            .map_err(|_| ApiError::internal(format!("environment {} is broken", slot.id)))?;
        let snapshot = catch_unwind(AssertUnwindSafe(|| env.snapshot())).map_err(|p| {
            ApiError::internal(format!("snapshot of {} panicked: {}", slot.id, msg(&p)))
        })?;
        Ok((snapshot, slot.last_step()))
    }

    /// Full state of environment `id`.
    pub fn snapshot(&self, id: u64) -> Result<StateSnapshot, ApiError> {
        let slot = self.get(id)?;
        self.with_env(&slot, |env| Ok(env.snapshot()))
    }

    /// Set body poses and velocities (and optionally activations) of `id`; returns the new
    /// observation. A faulted environment must be reset first (422).
    pub fn set_state(&self, id: u64, state: &SetState) -> Result<Vec<f32>, ApiError> {
        let slot = self.get(id)?;
        let r = self.locked(&slot, |env, faulted| {
            if faulted {
                return Err(ApiError::unprocessable(
                    "state",
                    format!("environment {id} faulted (an internal error ended its episode); reset it first"),
                ));
            }
            env.set_state(state)?;
            Ok(env.observation().to_vec())
        });
        r.unwrap_or_else(|why| {
            Err(ApiError::internal(format!(
                "environment {id} panicked ({why}); reset it to go on"
            )))
        })
    }

    /// Look up every id of a batch for `caller`: duplicates are 422, an unknown id (or one of
    /// another caller) is 404 naming it.
    fn batch_slots(&self, ids: &[u64], caller: Caller) -> Result<Vec<Arc<Slot>>, ApiError> {
        let mut seen = HashSet::with_capacity(ids.len());
        for (i, id) in ids.iter().enumerate() {
            if !seen.insert(*id) {
                return Err(ApiError::unprocessable(
                    "ids",
                    format!("ids[{i}]: environment {id} appears more than once in the batch"),
                ));
            }
        }
        ids.iter()
            .map(|id| {
                self.get_for(*id, caller).map_err(|e| match e {
                    ApiError::NotFound { detail, .. } => ApiError::NotFound {
                        detail,
                        field: Some("ids".into()),
                    },
                    other => other,
                })
            })
            .collect()
    }

    /// Step many environments of `caller` in parallel (rayon). Results are in request order.
    /// Input errors (lengths, duplicates, unknown ids, bad actions) are found before anything is
    /// stepped. With `autoreset`, an environment whose episode ended is reset (its random stream
    /// going on) in the same call. A faulted environment (or one that panics now) reports the
    /// fault transition, and with `autoreset` is reset (recovered) too; the batch goes on.
    pub fn batch_step(
        &self,
        caller: Caller,
        ids: &[u64],
        actions: &Actions,
        autoreset: bool,
    ) -> Result<Vec<BatchItem>, ApiError> {
        if actions.len() != ids.len() {
            return Err(ApiError::unprocessable(
                "actions",
                format!(
                    "{} action rows for {} ids: give one row per id",
                    actions.len(),
                    ids.len()
                ),
            ));
        }
        let slots = self.batch_slots(ids, caller)?;
        for (i, slot) in slots.iter().enumerate() {
            let row = actions.row(i);
            let n = slot.action_space.len();
            if row.len() != n {
                return Err(ApiError::unprocessable(
                    "actions",
                    format!(
                        "actions[{i}] (environment {}): expected {n} values, got {}",
                        slot.id,
                        row.len()
                    ),
                ));
            }
            if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                return Err(ApiError::unprocessable(
                    "actions",
                    format!(
                        "actions[{i}][{j}] (environment {}): not a finite number",
                        slot.id
                    ),
                ));
            }
        }
        let results: Vec<Result<BatchItem, ApiError>> = slots
            .par_iter()
            .enumerate()
            .map(|(i, slot)| {
                let ended = |t: &Transition| autoreset && (t.terminated || t.truncated);
                let run = self.locked(slot, |env, faulted| {
                    let transition = if faulted {
                        fault_transition(slot, env)
                    } else {
                        env.step(actions.row(i))?
                    };
                    let reset = if ended(&transition) {
                        Self::reset_locked(slot, env, None, None)?
                    } else {
                        None
                    };
                    Ok::<_, ApiError>(BatchItem { transition, reset })
                });
                let item = match run {
                    Ok(r) => r?,
                    // The step (or its autoreset) panicked: report the fault; try one reset.
                    Err(_) => self
                        .locked(slot, |env, _| {
                            let transition = fault_transition(slot, env);
                            let reset = if autoreset {
                                Self::reset_locked(slot, env, None, None).ok().flatten()
                            } else {
                                None
                            };
                            BatchItem { transition, reset }
                        })
                        .or_else(|_| {
                            self.locked(slot, |env, _| BatchItem {
                                transition: fault_transition(slot, env),
                                reset: None,
                            })
                        })
                        .map_err(|why| self.drop_broken(slot.id, &why))?,
                };
                self.count_step(slot, &item.transition);
                if item.reset.is_some() {
                    self.count_reset(slot);
                }
                Ok(item)
            })
            .collect();
        results.into_iter().collect()
    }

    /// Reset many environments of `caller` in parallel; `seeds`, when given, has one entry (or
    /// null) per id.
    pub fn batch_reset(
        &self,
        caller: Caller,
        ids: &[u64],
        seeds: Option<&[Option<u64>]>,
    ) -> Result<Vec<(Vec<f32>, ResetInfo)>, ApiError> {
        if let Some(s) = seeds {
            if s.len() != ids.len() {
                return Err(ApiError::unprocessable(
                    "seeds",
                    format!("{} seeds for {} ids", s.len(), ids.len()),
                ));
            }
        }
        let slots = self.batch_slots(ids, caller)?;
        let results: Vec<Result<(Vec<f32>, ResetInfo), ApiError>> = slots
            .par_iter()
            .enumerate()
            .map(|(i, slot)| {
                let seed = seeds.and_then(|s| s[i]);
                let r = match self.locked(slot, |env, _| Self::reset_locked(slot, env, seed, None))
                {
                    Ok(Ok(Some(r))) => r,
                    Ok(Err(e)) => return Err(e),
                    Ok(Ok(None)) => return Err(self.drop_broken(slot.id, "unusable after a panic")),
                    Err(why) => {
                        return Err(self.drop_broken(slot.id, &format!("its reset panicked: {why}")))
                    }
                };
                self.count_reset(slot);
                Ok(r)
            })
            .collect();
        results.into_iter().collect()
    }

    /// Remove every environment unused for longer than `timeout` (busy ones are kept); returns
    /// their ids, which are remembered so a later call says "expired".
    pub fn expire_idle(&self, timeout: Duration) -> Vec<u64> {
        let limit = timeout.as_millis() as u64;
        let idle = |s: &Slot, now: u64| {
            now.saturating_sub(s.last_used_ms.load(Ordering::Relaxed)) >= limit
        };
        let now = self.now_ms();
        let candidates: Vec<u64> = self
            .envs
            .read()
            .values()
            .filter(|s| idle(s, now))
            .map(|s| s.id)
            .collect();
        if candidates.is_empty() {
            return candidates;
        }
        let mut removed = Vec::new();
        let mut map = self.envs.write();
        let now = self.now_ms();
        for id in candidates {
            let Some(slot) = map.get(&id) else { continue };
            let busy = matches!(slot.env.try_lock(), Err(TryLockError::WouldBlock));
            if idle(slot, now) && !busy {
                removed.push((id, slot.owner));
                map.remove(&id);
            }
        }
        drop(map);
        let mut expired = self.expired.lock();
        let removed: Vec<u64> = removed
            .into_iter()
            .map(|(id, owner)| {
                expired.insert(id, owner);
                id
            })
            .collect();
        for id in &removed {
            self.stats.expired.fetch_add(1, Ordering::Relaxed);
            tracing::info!(id, "environment expired (idle timeout)");
        }
        removed
    }
}

fn msg(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::StatusCode;

    #[test]
    fn a_panic_in_env_code_faults_only_that_env_until_a_reset() {
        let reg = Registry::new(8, None);
        let a = reg.create("point2point", Some(1), None).expect("create");
        let b = reg.create("point2point", Some(2), None).expect("create");
        reg.step(a.id, &[0.1; 6]).expect("a steps");
        let e = reg
            .with_env(&a, |_| -> Result<(), ApiError> { panic!("boom") })
            .expect_err("panic");
        assert_eq!(e.status(), StatusCode::INTERNAL_SERVER_ERROR);
        assert_eq!(a.fault().as_deref(), Some("boom"));
        assert!(a.env.lock().is_ok(), "the lock is not poisoned");
        // Steps of the faulted env end the episode like a divergence, without stepping.
        let t = reg.step(a.id, &[0.1; 6]).expect("a fault transition");
        assert!(t.truncated && !t.terminated && t.info.diverged() && is_fault(&t));
        assert_eq!(t.observation.len(), a.observation_space.len());
        assert_eq!(t.info.step, 1, "not stepped");
        assert_eq!(t.reward, 0.0);
        reg.set_state(
            a.id,
            &SetState {
                bodies: vec![],
                activations: None,
            },
        )
        .expect_err("reset first");
        reg.snapshot(a.id).expect("a snapshot is still possible");
        // The other env goes on; a reset recovers the faulted one.
        let t = reg.step(b.id, &[0.1; 6]).expect("b steps");
        assert!(!t.info.diverged());
        reg.reset(a.id, Some(3), None).expect("reset recovers");
        assert!(a.fault().is_none());
        let t = reg.step(a.id, &[0.1; 6]).expect("a steps again");
        assert!(!t.info.diverged() && t.info.step == 1);
        assert_eq!(reg.stats().faults.load(Ordering::Relaxed), 1);
        assert_eq!(reg.stats().panics.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn a_panicking_step_in_a_batch_is_a_fault_transition_and_autoreset_recovers() {
        let reg = Registry::new(8, None);
        let a = reg.create("point2point", Some(1), None).expect("create");
        let b = reg.create("point2point", Some(2), None).expect("create");
        reg.with_env(&a, |_| -> Result<(), ApiError> { panic!("boom") })
            .expect_err("panic");
        let actions = Actions::Rows(vec![vec![0.1; 6], vec![0.2; 6]]);
        let items = reg
            .batch_step(Caller::ANONYMOUS, &[a.id, b.id], &actions, false)
            .expect("the batch goes on");
        assert!(is_fault(&items[0].transition) && items[0].transition.truncated);
        assert!(!items[1].transition.info.diverged());
        assert!(a.fault().is_some(), "no autoreset: still faulted");
        let items = reg
            .batch_step(Caller::ANONYMOUS, &[a.id, b.id], &actions, true)
            .expect("the batch goes on");
        assert!(is_fault(&items[0].transition));
        assert!(items[0].reset.is_some(), "autoreset recovers it");
        assert!(a.fault().is_none());
    }

    #[test]
    fn a_poisoned_lock_faults_the_env_and_a_reset_recovers_it() {
        let reg = Registry::new(8, None);
        let a = reg.create("point2point", None, None).expect("create");
        let a2 = a.clone();
        // Poison the mutex the way a panicking holder outside the registry would.
        let _ = std::thread::spawn(move || {
            let _g = a2.env.lock();
            panic!("poison");
        })
        .join();
        let t = reg.step(a.id, &[0.1; 6]).expect("fault transition");
        assert!(is_fault(&t));
        reg.reset(a.id, None, None).expect("recovers");
        assert!(!reg.step(a.id, &[0.1; 6]).expect("steps").info.diverged());
    }

    #[test]
    fn envs_belong_to_their_caller() {
        let reg = Registry::new(8, Some(Duration::from_secs(1)));
        let (alice, bob) = (Caller::token(0), Caller::token(1));
        let a = reg
            .create_for(alice, Some(2), "point2point", None, None)
            .expect("alice 1");
        reg.create_for(alice, Some(2), "point2point", None, None)
            .expect("alice 2");
        let e = reg
            .create_for(alice, Some(2), "point2point", None, None)
            .expect_err("alice's limit");
        assert_eq!(e.status(), StatusCode::TOO_MANY_REQUESTS);
        let b = reg
            .create_for(bob, None, "point2point", None, None)
            .expect("bob is not limited by alice's quota");
        assert_eq!(reg.count_owned(alice), 2);
        assert!(reg.get_for(a.id, alice).is_ok());
        let e = reg.get_for(a.id, bob).expect_err("not bob's");
        assert_eq!(e, ApiError::no_env(a.id), "the same 404 as a missing id");
        assert_eq!(reg.list_for(bob).len(), 1);
        assert_eq!(reg.list_for(alice).len(), 2);
        let actions = Actions::Rows(vec![vec![0.1; 6]]);
        let e = reg
            .batch_step(bob, &[a.id], &actions, false)
            .expect_err("not bob's");
        assert_eq!(e.status(), StatusCode::NOT_FOUND);
        assert_eq!(e.field(), Some("ids"));
        reg.batch_step(bob, &[b.id], &actions, false)
            .expect("bob's");
        // Only the owner is told that an id expired.
        reg.expire_idle(Duration::ZERO);
        let e = reg.get_for(a.id, alice).expect_err("expired");
        assert!(e.to_string().contains("expired"), "{e}");
        let e = reg.get_for(a.id, bob).expect_err("expired");
        assert!(!e.to_string().contains("expired"), "{e}");
    }

    #[test]
    fn ids_are_sequential_and_never_reused() {
        let reg = Registry::new(2, None);
        let a = reg.create("point2point", None, None).expect("1");
        let b = reg.create("point2point", None, None).expect("2");
        assert_eq!((a.id, b.id), (1, 2));
        let e = reg.create("point2point", None, None).expect_err("full");
        assert_eq!(e.status(), StatusCode::TOO_MANY_REQUESTS);
        reg.remove(1).expect("remove");
        let c = reg.create("point2point", None, None).expect("3");
        assert_eq!(c.id, 3);
    }

    #[test]
    fn idle_envs_expire_and_say_so() {
        let reg = Registry::new(8, Some(Duration::from_secs(5)));
        let a = reg.create("point2point", None, None).expect("create");
        assert!(reg.expire_idle(Duration::from_secs(3600)).is_empty());
        assert_eq!(reg.expire_idle(Duration::ZERO), vec![a.id]);
        let e = reg.get(a.id).expect_err("expired");
        assert!(e.to_string().contains("expired"), "{e}");
        let e = reg.get(99).expect_err("never existed");
        assert!(!e.to_string().contains("expired"), "{e}");
    }

    #[test]
    fn expired_memory_is_bounded() {
        let mut e = Expired::default();
        for id in 0..(EXPIRED_MEMORY as u64 + 10) {
            e.insert(id, Caller::ANONYMOUS);
        }
        assert_eq!(e.order.len(), EXPIRED_MEMORY);
        assert_eq!(e.owners.len(), EXPIRED_MEMORY);
        assert!(!e.owners.contains_key(&0));
        assert!(e.owners.contains_key(&(EXPIRED_MEMORY as u64 + 9)));
    }
}
