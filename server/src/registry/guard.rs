//! Fault containment, written once: every operation on an environment runs through
//! [`Registry::guarded`], which locks the environment, catches a panic while the lock is held
//! (so the lock is never poisoned by our own code), and marks the environment *faulted*.
//!
//! On top of it, one policy per kind of operation:
//! - [`Registry::run`] (reads, FDAT solves, state changes): a panic is a 500;
//! - [`Registry::step_slot`] (every step: single, FDAT, batch): a faulted environment reports
//!   the fault transition (the episode ends like a divergence), or refuses with a given error;
//!   a panic while stepping reports the fault transition too (and, with autoreset, tries the
//!   reset that recovers it);
//! - [`Registry::reset_slot`] (single and batch resets): a reset recovers a faulted
//!   environment; one that cannot be recovered is dropped.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};

use sim::env::{Env, ResetInfo, StepInfo, Target, Transition};

use super::{BatchItem, Registry, Slot};
use crate::error::ApiError;

/// The transition reported for a step of a faulted environment: the episode ends (`truncated`,
/// `info.diverged` without a `divergence` reason), reward 0, the last observation kept (zeros
/// clipped into the space when it is unusable).
pub(super) fn fault_transition(slot: &Slot, env: &Env) -> Transition {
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

/// The message of a caught panic.
pub(super) fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".into()
    }
}

/// What [`Registry::step_slot`] does with an environment that is faulted before the step.
pub(super) enum WhenFaulted {
    /// Report the fault transition (the episode ends; counted as a step).
    EndEpisode,
    /// Refuse with this error (nothing is stepped or counted).
    Refuse(ApiError),
}

impl Registry {
    /// The guarded run: `f` on the environment of `slot` under its lock, told whether the
    /// environment is faulted. A panic in `f` is caught with the lock still held (so the lock is
    /// not poisoned), faults the environment and is returned as `Err(message)`. Marks the slot
    /// used.
    pub(super) fn guarded<T>(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Env, bool) -> T,
    ) -> Result<T, String> {
        // Our own panics never poison the lock (they are caught below while it is held); take
        // the environment anyway if something else did, and fault it.
        let env = slot.env.lock().unwrap_or_else(|poisoned| {
            slot.env.clear_poison();
            *slot.fault.lock() = Some("its lock was poisoned".into());
            poisoned.into_inner()
        });
        let result = self.guarded_locked(slot, env, f);
        slot.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
        result
    }

    /// [`Registry::guarded`] on an environment whose lock is held already (`env`), released at
    /// the end; does not mark the slot used.
    fn guarded_locked<T>(
        &self,
        slot: &Slot,
        mut env: std::sync::MutexGuard<'_, Env>,
        f: impl FnOnce(&mut Env, bool) -> T,
    ) -> Result<T, String> {
        let faulted = slot.fault.lock().is_some();
        let caught = catch_unwind(AssertUnwindSafe(|| f(&mut env, faulted)));
        slot.episode_step
            .store(env.episode_steps(), Ordering::Relaxed);
        slot.reset_prepared
            .store(env.reset_prepared(), Ordering::Relaxed);
        caught.map_err(|p| {
            let why = panic_message(&p);
            *slot.fault.lock() = Some(why.clone());
            self.stats.faults.fetch_add(1, Ordering::Relaxed);
            tracing::error!(
                id = slot.id,
                why,
                "environment code panicked: the episode is over; a reset recovers it"
            );
            why
        })
    }

    /// Make the next reset's target draw of `slot`'s environment now ([`Env::prepare_reset`]),
    /// between requests ([`Registry::between_requests`]), so that the reset that ends its
    /// episode (an autoreset, or a reset without a seed) takes the draw instead of making it.
    pub fn prepare_reset(&self, slot: &Slot) {
        self.between_requests(
            slot,
            &self.stats.prepared_draws,
            |env| !env.reset_prepared(),
            Env::prepare_reset,
        );
    }

    /// Complete a step that a batch left pending on `slot`'s environment
    /// ([`Env::complete_step`]: the muscles' forward stage of its new state), between requests
    /// ([`Registry::between_requests`]); otherwise its next step completes it. True when it
    /// completed one.
    pub fn complete_step(&self, slot: &Slot) -> bool {
        self.between_requests(
            slot,
            &self.stats.completed_steps,
            Env::forward_pending,
            Env::complete_step,
        )
    }

    /// Work for the time between requests on `slot`'s environment, done only if nothing else
    /// holds it (it waits for nothing), `due` says there is some, and it is not faulted; counted
    /// in `done` and true when it ran. It does not mark the slot used and must change no
    /// result; a panic faults the environment as any other would.
    fn between_requests(
        &self,
        slot: &Slot,
        done: &AtomicU64,
        due: impl FnOnce(&Env) -> bool,
        work: impl FnOnce(&mut Env),
    ) -> bool {
        let Ok(env) = slot.env.try_lock() else {
            return false;
        };
        if !due(&env) {
            return false;
        }
        let ran = self.guarded_locked(slot, env, |env, faulted| {
            if !faulted {
                work(env);
            }
            !faulted
        });
        if ran == Ok(true) {
            done.fetch_add(1, Ordering::Relaxed);
            return true;
        }
        false
    }

    /// [`Registry::guarded`] for an operation that answers an error when it panics: a panic in
    /// `f` faults the environment (a reset recovers it) and is a 500.
    pub(super) fn run<T>(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Env, bool) -> Result<T, ApiError>,
    ) -> Result<T, ApiError> {
        self.guarded(slot, f).unwrap_or_else(|why| {
            Err(ApiError::internal(format!(
                "environment {} panicked ({why}); reset it to go on",
                slot.id
            )))
        })
    }

    /// Run `f` on the environment of `slot` under its lock (faulted or not). A panic in `f`
    /// faults the environment (a reset recovers it) and is a 500.
    pub fn with_env<T>(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Env) -> Result<T, ApiError>,
    ) -> Result<T, ApiError> {
        self.run(slot, |env, _| f(env))
    }

    /// One step of `slot` with `f`, which returns the transition and what else the step
    /// reports; with `autoreset`, an ended episode is reset in the same lock. A faulted
    /// environment is handled as `when_faulted` says. When `f` (or the autoreset) panics, the
    /// fault transition is reported without the extra report (and with `autoreset` a reset is
    /// tried); an environment that cannot even report that is dropped (500). Counts the step
    /// and the reset.
    pub(super) fn step_slot<R>(
        &self,
        slot: &Slot,
        when_faulted: WhenFaulted,
        autoreset: bool,
        f: impl FnOnce(&mut Env) -> Result<(Transition, Option<R>), ApiError>,
    ) -> Result<(BatchItem, Option<R>), ApiError> {
        let ended = |t: &Transition| autoreset && (t.terminated || t.truncated);
        let first = self.guarded(slot, |env, faulted| {
            let (transition, report) = if faulted {
                match when_faulted {
                    WhenFaulted::EndEpisode => (fault_transition(slot, env), None),
                    WhenFaulted::Refuse(e) => return Err(e),
                }
            } else {
                f(env)?
            };
            let reset = if ended(&transition) {
                reset_locked(slot, env, None, None)?
            } else {
                None
            };
            Ok((BatchItem { transition, reset }, report))
        });
        let (item, report) = match first {
            Ok(r) => r?,
            // The step (or its autoreset) panicked: report the fault; with autoreset, try one
            // reset, and without it if that panics too.
            Err(_) => {
                let fallback = self.guarded(slot, |env, _| {
                    let transition = fault_transition(slot, env);
                    let reset = if autoreset {
                        reset_locked(slot, env, None, None).ok().flatten()
                    } else {
                        None
                    };
                    BatchItem { transition, reset }
                });
                let item = match fallback {
                    Ok(item) => item,
                    Err(why) if !autoreset => return Err(self.drop_broken(slot.id, &why)),
                    Err(_) => self
                        .guarded(slot, |env, _| BatchItem {
                            transition: fault_transition(slot, env),
                            reset: None,
                        })
                        .map_err(|why| self.drop_broken(slot.id, &why))?,
                };
                (item, None)
            }
        };
        self.count_step(slot, &item.transition);
        if item.reset.is_some() {
            self.count_reset(slot);
        }
        Ok((item, report))
    }

    /// Reset `slot` (recovering it when faulted); an environment a reset cannot recover, or
    /// whose reset panics, is dropped (500). Counts the reset.
    pub(super) fn reset_slot(
        &self,
        slot: &Slot,
        seed: Option<u64>,
        target: Option<Target>,
    ) -> Result<(Vec<f32>, ResetInfo), ApiError> {
        let r = match self.guarded(slot, |env, _| reset_locked(slot, env, seed, target)) {
            Ok(Ok(Some(r))) => r,
            Ok(Err(e)) => return Err(e),
            Ok(Ok(None)) => return Err(self.drop_broken(slot.id, "unusable after a panic")),
            Err(why) => {
                return Err(self.drop_broken(slot.id, &format!("its reset panicked: {why}")))
            }
        };
        self.count_reset(slot);
        Ok(r)
    }

    /// Remove an environment that a reset could not recover.
    fn drop_broken(&self, id: u64, why: &str) -> ApiError {
        if self.envs.write().remove(&id).is_some() {
            self.stats.panics.fetch_add(1, Ordering::Relaxed);
        }
        tracing::error!(id, why, "environment dropped: a reset could not recover it");
        ApiError::internal(format!("environment {id} was dropped: {why}"))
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

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::StatusCode;
    use sim::env::SetState;

    #[test]
    fn a_panic_in_env_code_faults_only_that_env_until_a_reset() {
        let reg = Registry::new(8, None);
        let a = reg.create("point2point", Some(1), None).expect("create");
        let b = reg.create("point2point", Some(2), None).expect("create");
        reg.step(&a, &[0.1; 6]).expect("a steps");
        let e = reg
            .with_env(&a, |_| -> Result<(), ApiError> { panic!("boom") })
            .expect_err("panic");
        assert_eq!(e.status(), StatusCode::INTERNAL_SERVER_ERROR);
        assert_eq!(a.fault().as_deref(), Some("boom"));
        assert!(a.env.lock().is_ok(), "the lock is not poisoned");
        // Steps of the faulted env end the episode like a divergence, without stepping.
        let t = reg.step(&a, &[0.1; 6]).expect("a fault transition");
        assert!(t.truncated && !t.terminated && t.info.diverged() && is_fault(&t));
        assert_eq!(t.observation.len(), a.observation_space.len());
        assert_eq!(t.info.step, 1, "not stepped");
        assert_eq!(t.reward, 0.0);
        reg.set_state(
            &a,
            &SetState {
                bodies: vec![],
                activations: None,
            },
        )
        .expect_err("reset first");
        reg.snapshot(&a).expect("a snapshot is still possible");
        // The other env goes on; a reset recovers the faulted one.
        let t = reg.step(&b, &[0.1; 6]).expect("b steps");
        assert!(!t.info.diverged());
        reg.reset(&a, Some(3), None).expect("reset recovers");
        assert!(a.fault().is_none());
        let t = reg.step(&a, &[0.1; 6]).expect("a steps again");
        assert!(!t.info.diverged() && t.info.step == 1);
        assert_eq!(reg.stats().faults.load(Ordering::Relaxed), 1);
        assert_eq!(reg.stats().panics.load(Ordering::Relaxed), 0);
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
        let t = reg.step(&a, &[0.1; 6]).expect("fault transition");
        assert!(is_fault(&t));
        reg.reset(&a, None, None).expect("recovers");
        assert!(!reg.step(&a, &[0.1; 6]).expect("steps").info.diverged());
    }
}
