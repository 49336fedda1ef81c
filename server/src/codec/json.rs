//! JSON request bodies: an extractor whose rejection is [`ApiError`], with the failing field's
//! path, and 400 (malformed) kept apart from 422 (well-formed but unacceptable).

use axum::extract::{FromRequest, Request};
use axum::http::{header, HeaderMap, StatusCode};
use bytes::Bytes;
use serde::de::DeserializeOwned;
use serde::Serialize;

use serde_json::Value;
use sim::env::spine::SpineTarget;
use sim::env::{EnvConfig, ResetInfo, StepInfo, Target, Transition};

use crate::error::ApiError;
use crate::registry::{is_fault, BatchItem, TaskKind};

/// A JSON body parsed into `T`. Accepts `Content-Type: application/json` (or any `+json` type)
/// or no content type at all; anything else is 415.
#[derive(Debug, Clone)]
pub struct Json<T>(pub T);

/// Like [`Json`], but an empty body (or no body) yields `T::default()`.
#[derive(Debug, Clone)]
pub struct OptionalJson<T>(pub T);

/// True when the header names a JSON media type (or is absent).
pub fn is_json_or_absent(headers: &HeaderMap) -> bool {
    match headers.get(header::CONTENT_TYPE) {
        None => true,
        Some(v) => v
            .to_str()
            .map(|s| {
                let essence = s
                    .split(';')
                    .next()
                    .unwrap_or("")
                    .trim()
                    .to_ascii_lowercase();
                essence == "application/json" || essence.ends_with("+json")
            })
            .unwrap_or(false),
    }
}

/// The body as bytes; a body over the limit is 413.
pub async fn body_bytes<S: Send + Sync>(req: Request, state: &S) -> Result<Bytes, ApiError> {
    let limit = req
        .extensions()
        .get::<BodyLimit>()
        .map(|l| l.0)
        .unwrap_or(0);
    Bytes::from_request(req, state).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge { limit }
        } else {
            ApiError::bad_request(format!("could not read the body: {e}"))
        }
    })
}

/// The configured body limit, put in request extensions by the app so rejections can name it.
#[derive(Debug, Clone, Copy)]
pub struct BodyLimit(pub usize);

fn unsupported(headers: &HeaderMap) -> ApiError {
    let got = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("?");
    ApiError::UnsupportedMediaType {
        detail: format!("this route reads application/json, not `{got}`"),
    }
}

impl<S, T> FromRequest<S> for Json<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_json_or_absent(req.headers()) {
            return Err(unsupported(req.headers()));
        }
        let bytes = body_bytes(req, state).await?;
        parse(&bytes).map(Json)
    }
}

impl<S, T> FromRequest<S> for OptionalJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned + Default,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_json_or_absent(req.headers()) {
            return Err(unsupported(req.headers()));
        }
        let bytes = body_bytes(req, state).await?;
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Ok(OptionalJson(T::default()));
        }
        parse(&bytes).map(OptionalJson)
    }
}

/// Parse JSON text into `T`. Malformed JSON is 400; a well-formed document of the wrong shape,
/// an unknown key, or a number too large for a float (`1e999`, JSON's only way to spell an
/// infinity) is 422 naming the field.
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value = match serde_path_to_error::deserialize::<_, T>(&mut de) {
        Ok(v) => v,
        Err(e) => return Err(classify(e, bytes)),
    };
    de.end()
        .map_err(|e| ApiError::bad_request(format!("malformed JSON: {e}")))?;
    Ok(value)
}

/// True when `bytes` is one well-formed JSON document (numbers out of float range allowed).
fn well_formed(bytes: &[u8]) -> bool {
    match serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
        Ok(_) => true,
        Err(e) => e.to_string().starts_with("number out of range"),
    }
}

fn classify(e: serde_path_to_error::Error<serde_json::Error>, bytes: &[u8]) -> ApiError {
    let path = e.path().to_string();
    let inner = e.into_inner();
    let message = inner.to_string();
    if message.starts_with("number out of range") {
        let field = top_field(&path);
        return ApiError::Unprocessable {
            detail: format!("{path}: not a finite number ({message})"),
            field: Some(field),
        };
    }
    match inner.classify() {
        // A shape error found before the end of a malformed document is still malformed.
        serde_json::error::Category::Data if !well_formed(bytes) => {
            ApiError::bad_request(format!("malformed JSON: {message}"))
        }
        serde_json::error::Category::Data => {
            let field = match unknown_field(&message).or_else(|| missing_field(&message)) {
                Some(k) => join_unknown(&path, k),
                None if path == "." || path.is_empty() => "body".to_string(),
                None => path.clone(),
            };
            ApiError::Unprocessable {
                detail: format!("{field}: {message}"),
                field: Some(field),
            }
        }
        _ => ApiError::bad_request(format!("malformed JSON: {message}")),
    }
}

/// `action[3]` -> `action`; `config.weights.w_u` stays.
fn top_field(path: &str) -> String {
    match path.find('[') {
        Some(0) | None => path.to_string(),
        Some(i) => path[..i].to_string(),
    }
}

/// The path of an unknown key: serde_path_to_error points at the key itself when reading text
/// and at its parent when reading a `Value`.
fn join_unknown(path: &str, key: &str) -> String {
    if path == "." || path.is_empty() {
        key.to_string()
    } else if path == key || path.ends_with(&format!(".{key}")) {
        path.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn missing_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|r| r.split('`').next())
}

fn unknown_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("unknown field `")
        .and_then(|r| r.split('`').next())
}

/// An environment configuration from the JSON object of `POST /envs` (`None`: every default).
/// Errors name `config...`.
pub fn parse_config(value: Option<&Value>) -> Result<EnvConfig, ApiError> {
    let empty = Value::Object(Default::default());
    Ok(EnvConfig::from_json(value.unwrap_or(&empty))?)
}

/// A reset target from JSON, in the form of the environment's task: the spine takes
/// `{"flexion_deg", "lateral_bending_deg", "axial_rotation_deg"}`, point2point
/// `{"position": [x, y, z]}`. Errors name `options.target...`.
pub fn parse_target(kind: TaskKind, value: &Value) -> Result<Target, ApiError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Point {
        position: [f64; 3],
    }
    let named = |e: serde_path_to_error::Error<serde_json::Error>| {
        let path = e.path().to_string();
        let message = e.into_inner().to_string();
        let field = match unknown_field(&message) {
            Some(k) => format!("options.target.{}", join_unknown(&path, k)),
            None if path == "." => "options.target".to_string(),
            None => format!("options.target.{path}"),
        };
        ApiError::Unprocessable {
            detail: format!("{field}: {message}"),
            field: Some(field),
        }
    };
    match kind {
        TaskKind::Spine => serde_path_to_error::deserialize::<_, SpineTarget>(value)
            .map(Target::Spine)
            .map_err(named),
        TaskKind::Point => serde_path_to_error::deserialize::<_, Point>(value)
            .map(|p| Target::Point {
                position: p.position,
            })
            .map_err(named),
    }
}

/// A step's `info` as sent: the simulation's, with `"divergence": "internal_error"` where a
/// panic in environment code ended the episode (`diverged` without a simulation reason).
#[derive(Debug, Serialize)]
pub struct InfoOut<'a> {
    /// The step's info.
    #[serde(flatten)]
    pub info: &'a StepInfo,
    /// `internal_error` for a fault (the simulation's own reasons are in `info`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub divergence: Option<&'static str>,
}

impl<'a> InfoOut<'a> {
    /// The info of `t` as sent.
    pub fn new(t: &'a Transition) -> Self {
        InfoOut {
            info: &t.info,
            divergence: is_fault(t).then_some("internal_error"),
        }
    }
}

/// A transition as sent (`POST /envs/{id}/step`).
#[derive(Debug, Serialize)]
pub struct TransitionOut<'a> {
    /// Observation after the step.
    pub observation: &'a [f32],
    /// Reward.
    pub reward: f64,
    /// Episode ended by success.
    pub terminated: bool,
    /// Episode cut by the step limit, a divergence or a fault.
    pub truncated: bool,
    /// Details.
    pub info: InfoOut<'a>,
}

impl<'a> TransitionOut<'a> {
    /// `t` as sent.
    pub fn new(t: &'a Transition) -> Self {
        TransitionOut {
            observation: &t.observation,
            reward: t.reward,
            terminated: t.terminated,
            truncated: t.truncated,
            info: InfoOut::new(t),
        }
    }
}

/// An `infos` entry of a batch: a step's info, or (after an autoreset) the new episode's
/// reset info.
#[derive(Debug, Serialize)]
#[serde(untagged)]
pub enum BatchInfo<'a> {
    /// A step's info.
    Step(InfoOut<'a>),
    /// A reset's info.
    Reset(&'a ResetInfo),
}

/// `POST /batch/step` JSON response, arrays in request order.
#[derive(Debug, Serialize)]
pub struct BatchStepResponse<'a> {
    /// Observations (the new episode's first where an episode ended and was reset).
    pub observations: Vec<&'a [f32]>,
    /// Rewards of the step.
    pub rewards: Vec<f64>,
    /// Episode ended by success.
    pub terminated: Vec<bool>,
    /// Episode cut by the step limit or a divergence.
    pub truncated: Vec<bool>,
    /// Step infos (reset infos where an episode ended and was reset).
    pub infos: Vec<BatchInfo<'a>>,
    /// With autoreset: the ended episode's last observation, null where none ended.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_observations: Option<Vec<Option<&'a [f32]>>>,
    /// With autoreset: the ended episode's last info, null where none ended.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_infos: Option<Vec<Option<InfoOut<'a>>>>,
}

impl<'a> BatchStepResponse<'a> {
    /// The response for `items`; the `final_*` arrays are present when `autoreset` was asked.
    pub fn new(items: &'a [BatchItem], autoreset: bool) -> Self {
        BatchStepResponse {
            observations: items.iter().map(|i| i.observation()).collect(),
            rewards: items.iter().map(|i| i.transition.reward).collect(),
            terminated: items.iter().map(|i| i.transition.terminated).collect(),
            truncated: items.iter().map(|i| i.transition.truncated).collect(),
            infos: items
                .iter()
                .map(|i| match &i.reset {
                    Some((_, info)) => BatchInfo::Reset(info),
                    None => BatchInfo::Step(InfoOut::new(&i.transition)),
                })
                .collect(),
            final_observations: autoreset.then(|| {
                items
                    .iter()
                    .map(|i| i.reset.as_ref().map(|_| &i.transition.observation[..]))
                    .collect()
            }),
            final_infos: autoreset.then(|| {
                items
                    .iter()
                    .map(|i| i.reset.as_ref().map(|_| InfoOut::new(&i.transition)))
                    .collect()
            }),
        }
    }
}

/// `POST /batch/reset` JSON response.
#[derive(Debug, Serialize)]
pub struct BatchResetResponse<'a> {
    /// First observations.
    pub observations: Vec<&'a [f32]>,
    /// Reset infos.
    pub infos: Vec<&'a ResetInfo>,
}

impl<'a> BatchResetResponse<'a> {
    /// The response for `items`.
    pub fn new(items: &'a [(Vec<f32>, ResetInfo)]) -> Self {
        BatchResetResponse {
            observations: items.iter().map(|(o, _)| &o[..]).collect(),
            infos: items.iter().map(|(_, i)| i).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, Default)]
    #[serde(deny_unknown_fields)]
    struct Step {
        #[serde(default)]
        #[allow(dead_code)]
        action: Vec<f64>,
    }

    #[test]
    fn malformed_json_is_400() {
        let e = parse::<Step>(b"{\"action\": [1,").expect_err("truncated");
        assert_eq!(e.status(), StatusCode::BAD_REQUEST);
        let e = parse::<Step>(b"{} trailing").expect_err("trailing");
        assert_eq!(e.status(), StatusCode::BAD_REQUEST);
    }

    #[test]
    fn infinite_number_is_422_naming_the_field() {
        let e = parse::<Step>(b"{\"action\": [0.5, 1e999]}").expect_err("inf");
        assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.field(), Some("action"));
    }

    #[test]
    fn wrong_type_and_unknown_key_are_422() {
        let e = parse::<Step>(b"{\"action\": \"x\"}").expect_err("type");
        assert_eq!(e.field(), Some("action"));
        let e = parse::<Step>(b"{\"actoin\": []}").expect_err("unknown");
        assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.field(), Some("actoin"));
    }
}
