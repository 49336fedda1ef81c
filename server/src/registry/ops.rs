//! The operations on one environment, each through the guarded run of [`super::guard`]. They
//! take the slot (the `EnvId` extractor looked it up and checked its owner) and typed inputs
//! (the route and codec layers parse JSON).

use std::panic::{catch_unwind, AssertUnwindSafe};

use sim::env::{ResetInfo, SetState, StateSnapshot, Target, Transition};
use sim::fdat::{FdatError, TrackResult};
use sim::statics::Hold;

use super::guard::{panic_message, WhenFaulted};
use super::{LastStep, Registry, Slot};
use crate::error::ApiError;

/// The answer to an FDAT error: a 422 naming what to change (a diverged simulation, coefficients
/// that overflow, a QP without a solution).
fn fdat_error(id: u64, e: FdatError) -> ApiError {
    match e {
        FdatError::Singular => ApiError::unprocessable(
            "controller",
            "fdat: the simulation is diverged (its linear system is singular); reset first",
        ),
        e @ FdatError::NonFinite(_) => ApiError::unprocessable(
            "config.delta_t",
            format!("fdat: {e} (a larger delta_t, or smaller fdat weights, keep them finite)"),
        ),
        // The QP's inputs come from the config's weights and the state: one it cannot solve is
        // an answer about them, not a server fault.
        e @ FdatError::Qp(_) => {
            tracing::warn!("fdat on env {id}: {e}");
            ApiError::unprocessable(
                "controller",
                format!("fdat: no solution at this state and config ({e})"),
            )
        }
    }
}

impl Registry {
    /// Reset `slot`, with an optional seed and target.
    pub fn reset(
        &self,
        slot: &Slot,
        seed: Option<u64>,
        target: Option<Target>,
    ) -> Result<(Vec<f32>, ResetInfo), ApiError> {
        self.reset_slot(slot, seed, target)
    }

    /// Step `slot` with an action.
    pub fn step(&self, slot: &Slot, action: &[f64]) -> Result<Transition, ApiError> {
        self.step_slot(slot, WhenFaulted::EndEpisode, false, |env| {
            Ok((env.step(action)?, None::<()>))
        })
        .map(|(item, _)| item.transition)
    }

    /// Step `slot` with the FDAT controller's excitations (`sim::env::Env::step_fdat`). A
    /// faulted environment has no FDAT solution (422, like a diverged one); a panic while
    /// solving or stepping faults it and reports the fault transition without a solution.
    pub fn step_fdat(&self, slot: &Slot) -> Result<(Transition, Option<TrackResult>), ApiError> {
        let id = slot.id;
        let refuse = ApiError::unprocessable(
            "controller",
            "fdat: the environment faulted (an internal error ended its episode); reset first",
        );
        self.step_slot(slot, WhenFaulted::Refuse(refuse), false, |env| {
            let (t, r) = env.step_fdat().map_err(|e| fdat_error(id, e))?;
            Ok((t, Some(r)))
        })
        .map(|(item, report)| (item.transition, report))
    }

    /// FDAT excitations for `slot`'s current state and target, without stepping
    /// (`sim::env::Env::track`).
    pub fn track(&self, slot: &Slot) -> Result<TrackResult, ApiError> {
        let id = slot.id;
        self.run(slot, |env, _| env.track().map_err(|e| fdat_error(id, e)))
    }

    /// Whether the muscles can hold `slot`'s current target at rest at all, whatever the
    /// controller (`sim::env::Env::hold_target`), with the name of the joint (spring) of the
    /// largest residual when the posture is not holdable at [`sim::statics::HOLD_TOLERANCE`].
    /// Nothing is stepped.
    pub fn hold(&self, slot: &Slot) -> Result<(Hold, Option<String>), ApiError> {
        let id = slot.id;
        self.run(slot, |env, _| match env.hold_target() {
            None => Err(ApiError::unprocessable(
                "model",
                "hold: this model's task has no posture target (the spine models have one)",
            )),
            Some(Ok(h)) => {
                let worst = (!h.holdable(sim::statics::HOLD_TOLERANCE))
                    .then(|| env.model().springs.name[h.worst_spring.0].clone());
                Ok((h, worst))
            }
            Some(Err(e)) => Err(ApiError::internal(format!("hold on env {id}: {e}"))),
        })
    }

    /// Full state of `slot`.
    pub fn snapshot(&self, slot: &Slot) -> Result<StateSnapshot, ApiError> {
        self.run(slot, |env, _| Ok(env.snapshot()))
    }

    /// Set body poses and velocities (and optionally activations) of `slot`; returns the new
    /// observation. A faulted environment must be reset first (422).
    pub fn set_state(&self, slot: &Slot, state: &SetState) -> Result<Vec<f32>, ApiError> {
        let id = slot.id;
        self.run(slot, |env, faulted| {
            if faulted {
                return Err(ApiError::unprocessable(
                    "state",
                    format!("environment {id} faulted (an internal error ended its episode); reset it first"),
                ));
            }
            env.set_state(state)?;
            Ok(env.observation().to_vec())
        })
    }

    /// The state of `slot` and its last step, read under its lock without marking it used
    /// (for watchers). Not an operation on the environment: it only reads it (`&Env`), so a
    /// panic here is an error for the watcher and faults nothing; a lock poisoned by a panic is
    /// an error too, and the next request that uses the environment recovers or drops it.
    pub fn watch(&self, slot: &Slot) -> Result<(StateSnapshot, Option<LastStep>), ApiError> {
        let env = slot
            .env
            .lock()
            .map_err(|_| ApiError::internal(format!("environment {} is broken", slot.id)))?;
        let snapshot = catch_unwind(AssertUnwindSafe(|| env.snapshot())).map_err(|p| {
            ApiError::internal(format!(
                "snapshot of {} panicked: {}",
                slot.id,
                panic_message(&p)
            ))
        })?;
        Ok((snapshot, slot.last_step()))
    }
}
