//! The environments a server hosts: a map from id to a [`Slot`] holding one `Env` behind its
//! own mutex, so one environment is never stepped by two requests at once while different
//! environments step in parallel.
//!
//! - this file: the id map, ownership, limits, creation, lookup, removal, counters;
//! - `guard.rs`: fault containment, once for every operation (the guarded run and its
//!   step, reset and error policies);
//! - `ops.rs`: the operations on one environment (reset, step, FDAT, hold, state);
//! - `batch.rs`: batches of environments, in parallel;
//! - `expiry.rs`: idle expiry and the bounded memory of expired ids;
//! - `slot.rs`: one environment and what can be read without locking it.
//!
//! The registry takes typed inputs (targets, configs, actions); parsing JSON and building
//! responses is the route and codec layers' job.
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

mod batch;
mod expiry;
mod guard;
mod ops;
mod slot;

pub use batch::BatchItem;
pub use guard::is_fault;
pub use slot::{LastStep, Slot, TaskKind};

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use parking_lot::RwLock;
use serde::Serialize;
use sim::env::{Env, EnvConfig, Transition};

use crate::auth::Caller;
use crate::catalog::ShippedModel;
use crate::error::ApiError;
use expiry::Expired;
use guard::panic_message;

/// A row of `GET /envs`: an environment's counters.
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
    /// Reset draws made ahead, between requests ([`Registry::prepare_reset`]).
    pub prepared_draws: AtomicU64,
    /// Batch steps completed between requests ([`Registry::complete_step`]).
    pub completed_steps: AtomicU64,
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
    /// Batch steps begun: work done between requests stops when the next batch begins.
    batches: AtomicU64,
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
            batches: AtomicU64::new(0),
        }
    }

    /// How many batch steps have begun (see [`Registry::batch_step`]).
    pub fn batches_begun(&self) -> u64 {
        self.batches.load(std::sync::atomic::Ordering::Relaxed)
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

    /// Create an environment of the shipped model named `model` for the anonymous caller, with
    /// `config` (the defaults when `None`); see [`Registry::create_for`].
    pub fn create(
        &self,
        model: &str,
        seed: Option<u64>,
        config: Option<EnvConfig>,
    ) -> Result<Arc<Slot>, ApiError> {
        let model = ShippedModel::get(model)?;
        self.create_for(
            Caller::ANONYMOUS,
            None,
            model,
            seed,
            config.unwrap_or_default(),
        )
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

    /// Create an environment of `model` with `config`, owned by `caller`, which may hold at
    /// most `caller_max` environments (besides the global limit).
    pub fn create_for(
        &self,
        caller: Caller,
        caller_max: Option<usize>,
        model: ShippedModel,
        seed: Option<u64>,
        config: EnvConfig,
    ) -> Result<Arc<Slot>, ApiError> {
        let ShippedModel {
            name,
            model: shared,
        } = model;
        // Checked before the (costly) construction and again under the write lock.
        self.check_room(&self.envs.read(), caller, caller_max)?;
        let env =
            catch_unwind(AssertUnwindSafe(|| Env::new(shared, config, seed))).map_err(|p| {
                ApiError::internal(format!("creating `{name}` panicked: {}", panic_message(&p)))
            })??;
        let now = self.now_ms();
        let mut map = self.envs.write();
        self.check_room(&map, caller, caller_max)?;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let slot = Arc::new(Slot::new(id, &name, caller, env, now));
        map.insert(id, slot.clone());
        drop(map);
        self.stats.created.fetch_add(1, Ordering::Relaxed);
        tracing::info!(id, model = name, "environment created");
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

    /// The slot of `id` without marking it used: a watcher must not keep an environment from
    /// expiring.
    pub fn peek(&self, id: u64) -> Option<Arc<Slot>> {
        self.envs.read().get(&id).cloned()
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Actions;
    use axum::http::StatusCode;

    fn p2p() -> ShippedModel {
        ShippedModel::get("point2point").expect("shipped")
    }

    #[test]
    fn envs_belong_to_their_caller() {
        let reg = Registry::new(8, Some(Duration::from_secs(1)));
        let (alice, bob) = (Caller::token(0), Caller::token(1));
        let a = reg
            .create_for(alice, Some(2), p2p(), None, EnvConfig::default())
            .expect("alice 1");
        reg.create_for(alice, Some(2), p2p(), None, EnvConfig::default())
            .expect("alice 2");
        let e = reg
            .create_for(alice, Some(2), p2p(), None, EnvConfig::default())
            .expect_err("alice's limit");
        assert_eq!(e.status(), StatusCode::TOO_MANY_REQUESTS);
        let b = reg
            .create_for(bob, None, p2p(), None, EnvConfig::default())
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
}
