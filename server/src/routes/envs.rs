//! `/envs`: create, list, inspect, delete one environment; its spaces, reset, step and state.

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim::env::{BoxSpace, EnvConfig, ResetInfo, SetState, StateSnapshot, Transition};
use sim::fdat::TrackResult;
use sim::statics::Hold;

use super::{blocking, EnvId};
use crate::auth::Caller;
use crate::catalog::ShippedModel;
use crate::codec::json::{
    parse_config, parse_target, Json as JsonBody, OptionalJson, TransitionOut,
};
use crate::error::ApiError;
use crate::registry::{EnvSummary, Slot};
use crate::AppState;

/// The routes of this file.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/envs", post(create).get(list))
        .route("/envs/{id}", get(describe).delete(remove))
        .route("/envs/{id}/spaces", get(spaces))
        .route("/envs/{id}/reset", post(reset))
        .route("/envs/{id}/step", post(step))
        .route("/envs/{id}/track", post(track))
        .route("/envs/{id}/hold", get(hold))
        .route("/envs/{id}/state", get(snapshot).put(set_state))
}

/// `POST /envs` body.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateRequest {
    /// Shipped model name (default `lumbar-spine`).
    #[serde(default)]
    pub model: Option<String>,
    /// Seed of the environment's random stream.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Task configuration (absent keys take their defaults).
    #[serde(default)]
    pub config: Option<Value>,
}

/// `POST /envs` response.
#[derive(Debug, Serialize)]
pub struct Created<'a> {
    /// Id.
    pub id: u64,
    /// Model name.
    pub model: &'a str,
    /// Effective configuration, every default filled in.
    pub config: &'a EnvConfig,
    /// Observation space.
    pub observation_space: &'a BoxSpace,
    /// Action space.
    pub action_space: &'a BoxSpace,
    /// Names of the action elements.
    pub action_names: &'a [String],
    /// For each fascicle, the index of the action element that drives it.
    pub action_of: &'a [usize],
}

impl<'a> From<&'a Slot> for Created<'a> {
    fn from(s: &'a Slot) -> Self {
        Created {
            id: s.id,
            model: &s.model,
            config: &s.config,
            observation_space: &s.observation_space,
            action_space: &s.action_space,
            action_names: &s.action_names,
            action_of: &s.action_of,
        }
    }
}

/// `GET /envs/{id}/spaces` response.
#[derive(Debug, Serialize)]
pub struct Spaces<'a> {
    /// Observation space.
    pub observation_space: &'a BoxSpace,
    /// Action space.
    pub action_space: &'a BoxSpace,
    /// Names of the action elements.
    pub action_names: &'a [String],
    /// For each fascicle, the index of the action element that drives it.
    pub action_of: &'a [usize],
}

/// `GET /envs/{id}` response.
#[derive(Debug, Serialize)]
pub struct Described<'a> {
    /// Counters.
    #[serde(flatten)]
    pub summary: EnvSummary,
    /// Effective configuration.
    pub config: &'a EnvConfig,
}

/// `GET /envs` response.
#[derive(Debug, Serialize)]
pub struct EnvList {
    /// Every environment, by id.
    pub envs: Vec<EnvSummary>,
}

/// `POST /envs/{id}/reset` body (may be empty).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Re-seed the random stream (the same seed gives the same target and observation).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Options.
    #[serde(default)]
    pub options: Option<ResetOptions>,
}

/// Reset options.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetOptions {
    /// A fixed target instead of a drawn one (spine angles or point2point position).
    #[serde(default)]
    pub target: Option<Value>,
}

/// `POST /envs/{id}/reset` response.
#[derive(Debug, Serialize)]
pub struct ResetResponse {
    /// First observation.
    pub observation: Vec<f32>,
    /// Seed, target and initial distance.
    pub info: ResetInfo,
}

/// `POST /envs/{id}/step` body: an action, or a named controller.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// One value per action element.
    #[serde(default)]
    pub action: Option<Vec<f64>>,
    /// A server-side controller choosing the action (`fdat`).
    #[serde(default)]
    pub controller: Option<String>,
}

/// What a step request asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum StepCommand {
    /// Apply this action.
    Action(Vec<f64>),
    /// Let the FDAT controller choose the excitations.
    Fdat,
}

impl StepRequest {
    /// The command, or why the request names none.
    pub fn command(self) -> Result<StepCommand, ApiError> {
        match (self.action, self.controller) {
            (Some(_), Some(_)) => Err(ApiError::unprocessable(
                "controller",
                "give either `action` or `controller`, not both",
            )),
            (Some(a), None) => Ok(StepCommand::Action(a)),
            (None, Some(c)) if c == "fdat" => Ok(StepCommand::Fdat),
            (None, Some(c)) => Err(ApiError::unprocessable(
                "controller",
                format!("unknown controller `{c}` (known: fdat)"),
            )),
            (None, None) => Err(ApiError::unprocessable(
                "action",
                "missing `action` (or `controller`)",
            )),
        }
    }
}

/// `POST /envs/{id}/step` response: the transition, plus what the controller did.
#[derive(Debug)]
pub struct StepResponse {
    /// Observation, reward, terminated, truncated, info.
    pub transition: Transition,
    /// With `{"controller": "fdat"}`: the FDAT solution.
    pub fdat: Option<FdatReport>,
}

impl Serialize for StepResponse {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Out<'a> {
            #[serde(flatten)]
            transition: TransitionOut<'a>,
            #[serde(skip_serializing_if = "Option::is_none")]
            fdat: Option<&'a FdatReport>,
        }
        Out {
            transition: TransitionOut::new(&self.transition),
            fdat: self.fdat.as_ref(),
        }
        .serialize(s)
    }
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

impl From<TrackResult> for FdatReport {
    fn from(r: TrackResult) -> Self {
        FdatReport {
            excitation: r.excitation,
            solve_time_us: r.solve_time_us,
            qp_time_us: r.qp_time_us,
            iterations: r.iterations,
            objective: r.objective,
        }
    }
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

impl HoldReport {
    /// The report of `hold`, whose worst joint is `worst_joint` when not holdable (at
    /// [`sim::statics::HOLD_TOLERANCE`]).
    pub fn new(hold: Hold, worst_joint: Option<String>) -> Self {
        let tolerance = sim::statics::HOLD_TOLERANCE;
        HoldReport {
            holdable: hold.holdable(tolerance),
            residual_nm: hold.residual_norm,
            tolerance_nm: tolerance,
            worst_joint,
            passive_nm: hold.passive_norm,
            saturated: hold.saturated,
            activation: hold.activation,
        }
    }
}

/// `PUT /envs/{id}/state` response.
#[derive(Debug, Serialize)]
pub struct StateSet {
    /// The observation of the new state.
    pub observation: Vec<f32>,
}

async fn create(
    State(state): State<AppState>,
    caller: Caller,
    OptionalJson(req): OptionalJson<CreateRequest>,
) -> Result<impl IntoResponse, ApiError> {
    let st = state.clone();
    let slot = blocking(move || {
        let model = req
            .model
            .as_deref()
            .unwrap_or(sim::model::builtin::DEFAULT_MODEL);
        let model = ShippedModel::get(model)?;
        let config = parse_config(req.config.as_ref())?;
        let limit = st.tokens().limit(caller);
        st.registry()
            .create_for(caller, limit, model, req.seed, config)
    })
    .await?;
    let location = format!("/envs/{}", slot.id);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(Created::from(&*slot)),
    )
        .into_response())
}

async fn list(State(state): State<AppState>, caller: Caller) -> Json<EnvList> {
    Json(EnvList {
        envs: state.registry().list_for(caller),
    })
}

async fn describe(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
) -> Result<impl IntoResponse, ApiError> {
    let summary = state.registry().summary(&slot);
    Ok(Json(Described {
        summary,
        config: &slot.config,
    })
    .into_response())
}

async fn remove(State(state): State<AppState>, EnvId(slot): EnvId) -> Result<StatusCode, ApiError> {
    state.registry().remove(slot.id)?;
    Ok(StatusCode::NO_CONTENT)
}

async fn spaces(EnvId(slot): EnvId) -> Result<impl IntoResponse, ApiError> {
    Ok(Json(Spaces {
        observation_space: &slot.observation_space,
        action_space: &slot.action_space,
        action_names: &slot.action_names,
        action_of: &slot.action_of,
    })
    .into_response())
}

async fn reset(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
    OptionalJson(req): OptionalJson<ResetRequest>,
) -> Result<Json<ResetResponse>, ApiError> {
    let target = req.options.and_then(|o| o.target);
    let target = target.map(|t| parse_target(slot.kind, &t)).transpose()?;
    let (observation, info) =
        blocking(move || state.registry().reset(&slot, req.seed, target)).await?;
    Ok(Json(ResetResponse { observation, info }))
}

async fn step(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
    JsonBody(req): JsonBody<StepRequest>,
) -> Result<Json<StepResponse>, ApiError> {
    let command = req.command()?;
    blocking(move || match command {
        StepCommand::Action(a) => state
            .registry()
            .step(&slot, &a)
            .map(|transition| StepResponse {
                transition,
                fdat: None,
            }),
        StepCommand::Fdat => {
            state
                .registry()
                .step_fdat(&slot)
                .map(|(transition, fdat)| StepResponse {
                    transition,
                    fdat: fdat.map(FdatReport::from),
                })
        }
    })
    .await
    .map(Json)
}

/// `POST /envs/{id}/track` response: FDAT's excitations for the current state, not applied.
#[derive(Debug, Serialize)]
pub struct TrackResponse {
    /// One excitation per muscle fascicle, in [0, 1].
    pub action: Vec<f64>,
    /// Wall time of linearization and QP, microseconds.
    pub solve_time_us: f64,
    /// Wall time of the QP alone, microseconds.
    pub qp_time_us: f64,
    /// QP iterations.
    pub iterations: usize,
    /// QP objective at the solution.
    pub objective: f64,
}

async fn track(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
) -> Result<Json<TrackResponse>, ApiError> {
    blocking(move || state.registry().track(&slot))
        .await
        .map(|r| {
            Json(TrackResponse {
                action: r.excitation,
                solve_time_us: r.solve_time_us,
                qp_time_us: r.qp_time_us,
                iterations: r.iterations,
                objective: r.objective,
            })
        })
}

/// `GET /envs/{id}/hold`: can the muscles hold the current target at rest at all?
async fn hold(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
) -> Result<Json<HoldReport>, ApiError> {
    blocking(move || state.registry().hold(&slot))
        .await
        .map(|(hold, worst)| Json(HoldReport::new(hold, worst)))
}

async fn snapshot(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
) -> Result<Json<StateSnapshot>, ApiError> {
    blocking(move || state.registry().snapshot(&slot))
        .await
        .map(Json)
}

async fn set_state(
    State(state): State<AppState>,
    EnvId(slot): EnvId,
    JsonBody(req): JsonBody<SetState>,
) -> Result<Json<StateSet>, ApiError> {
    blocking(move || state.registry().set_state(&slot, &req))
        .await
        .map(|observation| Json(StateSet { observation }))
}
