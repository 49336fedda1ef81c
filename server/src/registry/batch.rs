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
                self.step_slot(slot, WhenFaulted::EndEpisode, autoreset, |env| {
                    Ok((env.step(actions.row(i))?, None::<()>))
                })
                .map(|(item, _)| item)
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
            .map(|(i, slot)| self.reset_slot(slot, seeds.and_then(|s| s[i]), None))
            .collect();
        results.into_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::is_fault;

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
}
