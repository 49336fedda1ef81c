//! Batches: many environments of one caller per call, stepped or reset in parallel (rayon),
//! each through the same guarded run as a single request.

use std::collections::HashSet;
use std::sync::Arc;

use rayon::prelude::*;
use sim::env::{ResetInfo, Transition};

use super::guard::WhenFaulted;
use super::{Registry, Slot};
use crate::auth::Caller;
use crate::codec::Actions;
use crate::error::ApiError;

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

impl Registry {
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
        self.batches
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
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
                // The muscles' forward stage of the new state is left for the time between
                // requests (`Registry::complete_step`) or the next step.
                self.step_slot(slot, WhenFaulted::EndEpisode, autoreset, |env| {
                    Ok((env.step_deferred(actions.row(i))?, None::<()>))
                })
                .map(|(item, _)| item)
            })
            .collect();
        results.into_iter().collect()
    }

    /// The environments of `ids` (of `caller`) whose batch step to complete between requests
    /// ([`Registry::complete_step`]), last first: a batch's threads begin at the front of their
    /// shares of the request, so the environments at the back are stepped last. Unknown ids are
    /// left out.
    pub fn steps_to_complete(&self, caller: Caller, ids: &[u64]) -> Vec<Arc<Slot>> {
        ids.iter()
            .rev()
            .filter_map(|id| self.get_for(*id, caller).ok())
            .collect()
    }

    /// Which environments of `ids` (of `caller`) should draw their next reset ahead
    /// ([`Registry::prepare_reset`]) after a batch step: those not faulted whose draw is not made
    /// yet, the episodes nearest their step limit first, and as few per batch as still have
    /// every draw made a batch before its reset is due. The environment k-th nearest its limit
    /// (1-based), `r` steps from it, needs k draws within the `r - 1` gaps between batches
    /// left before the batch of its reset: the budget is the largest `ceil(k / (r - 1))`. So
    /// the draws spread evenly over the episode (the environments of a vector env end their
    /// episodes together) and each batch's share stays small enough to run while the client
    /// works between batches (docs/benchmarks-history.md). Unknown ids are left out.
    pub fn resets_to_prepare(&self, caller: Caller, ids: &[u64]) -> Vec<Arc<Slot>> {
        use std::sync::atomic::Ordering::Relaxed;
        let mut open: Vec<(u32, Arc<Slot>)> = ids
            .iter()
            .filter_map(|id| self.get_for(*id, caller).ok())
            .filter(|slot| !slot.reset_prepared.load(Relaxed) && slot.fault.lock().is_none())
            .map(|slot| {
                let left = slot
                    .config
                    .max_steps
                    .max(1)
                    .saturating_sub(slot.episode_step.load(Relaxed));
                (left, slot)
            })
            .collect();
        // Nearest the limit first (a stable sort: ties keep the request's order).
        open.sort_by_key(|(left, _)| *left);
        let budget = open
            .iter()
            .enumerate()
            .map(|(k, (left, _))| (k + 1).div_ceil(left.saturating_sub(1).max(1) as usize))
            .max()
            .unwrap_or(0);
        open.truncate(budget);
        open.into_iter().map(|(_, slot)| slot).collect()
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
            .map(|(i, slot)| self.reset_slot(slot, seeds.and_then(|s| s[i]), None))
            .collect();
        results.into_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::is_fault;
    use sim::env::EnvConfig;
    use std::sync::atomic::Ordering;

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

    /// A vector env's environments end their episodes together: their draws spread over the
    /// episode at the fewest per batch (here 64 in 29 gaps: 3, then 2), and every one is made
    /// by the batch before the one that resets them.
    #[test]
    fn draws_of_environments_that_end_together_spread_over_the_episode() {
        let reg = Registry::new(64, None);
        let config = EnvConfig {
            max_steps: 30,
            ..EnvConfig::default()
        };
        let ids: Vec<u64> = (0..64u64)
            .map(|seed| {
                reg.create("point2point", Some(seed), Some(config.clone()))
                    .expect("create")
                    .id
            })
            .collect();
        let slots: Vec<_> = ids
            .iter()
            .map(|id| reg.get_for(*id, Caller::ANONYMOUS).expect("slot"))
            .collect();
        let actions = Actions::Rows(vec![vec![0.0; 6]; 64]);
        let mut per_batch = Vec::new();
        for batch in 1..=60u32 {
            let step_of_batch = (batch - 1) % 30 + 1;
            if step_of_batch == 30 {
                // The batch that ends every episode: every draw is ready for it.
                assert!(
                    slots
                        .iter()
                        .all(|s| s.reset_prepared.load(Ordering::Relaxed)),
                    "batch {batch}: a draw is missing"
                );
            }
            let items = reg
                .batch_step(Caller::ANONYMOUS, &ids, &actions, true)
                .expect("step");
            assert_eq!(
                items[0].reset.is_some(),
                step_of_batch == 30,
                "batch {batch}"
            );
            let due = reg.resets_to_prepare(Caller::ANONYMOUS, &ids);
            for slot in &due {
                reg.prepare_reset(slot);
            }
            per_batch.push(due.len());
        }
        // After the first batch: 64 draws over the 29 gaps before the episode's last batch.
        let first_episode = &per_batch[..29];
        assert_eq!(first_episode.iter().sum::<usize>(), 64, "{per_batch:?}");
        assert_eq!(first_episode.iter().max(), Some(&3), "{per_batch:?}");
        assert_eq!(per_batch[29..58].iter().sum::<usize>(), 64, "{per_batch:?}");
    }

    /// Reset draws made ahead between batch steps (as the route does after each) leave every
    /// batch's transitions and autoresets the bits of a registry that draws at each reset; the
    /// environments nearest their step limit are drawn first, within the budget, and none twice.
    #[test]
    fn draws_prepared_between_batches_give_the_same_bits_and_are_spread() {
        let config = || {
            Some(EnvConfig {
                max_steps: 4,
                ..EnvConfig::default()
            })
        };
        let (plain, ahead) = (Registry::new(8, None), Registry::new(8, None));
        let mut ids = Vec::new();
        for seed in 0..5u64 {
            let a = plain
                .create("lumbar-spine", Some(seed), config())
                .expect("create");
            let b = ahead
                .create("lumbar-spine", Some(seed), config())
                .expect("create");
            assert_eq!(a.id, b.id);
            ids.push(a.id);
        }
        // Stagger the episodes: environment i starts i steps in (mod 4).
        for (i, id) in ids.iter().enumerate() {
            for _ in 0..i % 4 {
                for reg in [&plain, &ahead] {
                    let one = Actions::Rows(vec![vec![0.1; 210]]);
                    reg.batch_step(Caller::ANONYMOUS, &[*id], &one, true)
                        .expect("step");
                }
            }
        }
        let mut prepared = 0;
        for k in 0..10 {
            let rows = (0..ids.len())
                .map(|i| vec![((i + k) % 5) as f64 / 8.0; 210])
                .collect();
            let actions = Actions::Rows(rows);
            let a = plain
                .batch_step(Caller::ANONYMOUS, &ids, &actions, true)
                .expect("step");
            let b = ahead
                .batch_step(Caller::ANONYMOUS, &ids, &actions, true)
                .expect("step");
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.transition, y.transition, "batch {k}");
                assert_eq!(x.reset, y.reset, "batch {k}");
            }
            let due = ahead.resets_to_prepare(Caller::ANONYMOUS, &ids);
            // The nearest the limit first, none drawn already, at most 3: the k-th nearest
            // needs k draws in `left - 1` gaps (5 environments, at most 4 steps from the limit).
            assert!(due.len() <= 3, "batch {k}: {} due", due.len());
            let steps: Vec<u32> = due
                .iter()
                .map(|s| s.episode_step.load(Ordering::Relaxed))
                .collect();
            assert!(
                steps.windows(2).all(|w| w[0] >= w[1]),
                "batch {k}: {steps:?}"
            );
            for slot in &due {
                assert!(!slot.reset_prepared.load(Ordering::Relaxed));
                ahead.prepare_reset(slot);
                assert!(slot.reset_prepared.load(Ordering::Relaxed));
                prepared += 1;
            }
        }
        assert!(prepared >= 8, "only {prepared} draws made ahead");
        assert_eq!(
            ahead.stats().prepared_draws.load(Ordering::Relaxed),
            prepared
        );
        // A seeded reset after a draw made ahead draws afresh: still the same bits.
        let slot = ahead.get_for(ids[0], Caller::ANONYMOUS).expect("slot");
        ahead.prepare_reset(&slot);
        let a = plain
            .batch_reset(Caller::ANONYMOUS, &ids, Some(&[Some(9); 5]))
            .expect("reset");
        let b = ahead
            .batch_reset(Caller::ANONYMOUS, &ids, Some(&[Some(9); 5]))
            .expect("reset");
        assert_eq!(a, b);
    }

    /// Batch steps whose muscles' forward stage is completed between batches (as the route does
    /// after each), or left for the next step, give the transitions and states of steps taken
    /// one by one (which complete at once); each pending step is completed once.
    #[test]
    fn steps_completed_between_batches_give_the_bits_of_steps_taken_one_by_one() {
        let config = || {
            Some(EnvConfig {
                max_steps: 5,
                ..EnvConfig::default()
            })
        };
        let (left, between, single) = (
            Registry::new(8, None),
            Registry::new(8, None),
            Registry::new(8, None),
        );
        let mut ids = Vec::new();
        for seed in 0..3u64 {
            let mut id = 0;
            for reg in [&left, &between, &single] {
                id = reg
                    .create("lumbar-spine", Some(seed), config())
                    .expect("create")
                    .id;
            }
            ids.push(id);
        }
        let mut completed = 0;
        for k in 0..8 {
            let rows: Vec<Vec<f64>> = (0..ids.len())
                .map(|i| vec![((i + 2 * k) % 7) as f64 / 8.0; 210])
                .collect();
            let actions = Actions::Rows(rows.clone());
            let a = left
                .batch_step(Caller::ANONYMOUS, &ids, &actions, true)
                .expect("step");
            let b = between
                .batch_step(Caller::ANONYMOUS, &ids, &actions, true)
                .expect("step");
            for (i, id) in ids.iter().enumerate() {
                let slot = single.get_for(*id, Caller::ANONYMOUS).expect("slot");
                let t = single.step(&slot, &rows[i]).expect("step");
                assert_eq!(a[i].transition, t, "batch {k}, env {i}");
                assert_eq!(b[i].transition, t, "batch {k}, env {i}");
                if t.truncated {
                    single.reset(&slot, None, None).expect("reset");
                }
            }
            // Completed between batches: once each, the autoreset ones have nothing left.
            for slot in between.steps_to_complete(Caller::ANONYMOUS, &ids) {
                let reset = slot.episode_step.load(Ordering::Relaxed) == 0;
                assert_eq!(between.complete_step(&slot), !reset, "batch {k}");
                assert!(!between.complete_step(&slot), "batch {k}: completed twice");
                completed += usize::from(!reset);
            }
            // The state of a pending step (completed on a copy), of one completed, and of one
            // taken alone.
            for id in &ids {
                let snap = |reg: &Registry| {
                    let slot = reg.get_for(*id, Caller::ANONYMOUS).expect("slot");
                    // As JSON (every float written to round-trip): the same bits.
                    serde_json::to_string(&reg.snapshot(&slot).expect("snapshot")).expect("json")
                };
                let s = snap(&single);
                assert_eq!(snap(&left), s, "batch {k}");
                assert_eq!(snap(&between), s, "batch {k}");
            }
        }
        assert!(
            completed >= 15,
            "only {completed} steps completed between batches"
        );
        let stats = |reg: &Registry| reg.stats().completed_steps.load(Ordering::Relaxed);
        assert_eq!(stats(&between), completed as u64);
        assert_eq!(stats(&left), 0);
    }
}
