//! `POST /batch/step` and `POST /batch/reset`: many environments per request, stepped in
//! parallel (rayon), in JSON or the binary format (`docs/batch-encoding.md`).

use axum::extract::{Request, State};
use axum::http::{header, HeaderMap};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};
use bytes::Bytes;
use serde::Deserialize;

use super::blocking;
use crate::auth::Caller;
use crate::codec::json::{self, BatchResetResponse, BatchStepResponse, Json as JsonBody};
use crate::codec::{accepts_binary, binary, sends_binary, Actions, BATCH_MEDIA_TYPE};
use crate::error::ApiError;
use crate::AppState;

/// The routes of this file.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/batch/step", post(step))
        .route("/batch/reset", post(reset))
}

/// `POST /batch/step` JSON body.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchStepRequest {
    /// Environment ids (unique).
    pub ids: Vec<u64>,
    /// One action per id.
    pub actions: Vec<Vec<f64>>,
    /// Reset environments whose episode ended, in the same call.
    #[serde(default)]
    pub autoreset: bool,
}

/// `POST /batch/reset` body (JSON only).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchResetRequest {
    /// Environment ids (unique).
    pub ids: Vec<u64>,
    /// One seed (or null) per id.
    #[serde(default)]
    pub seeds: Option<Vec<Option<u64>>>,
}

fn binary_response(body: Bytes) -> Response {
    ([(header::CONTENT_TYPE, BATCH_MEDIA_TYPE)], body).into_response()
}

/// Decode a `POST /batch/step` body: the binary format when `headers` say so
/// (`Content-Type: application/x-artisynth-batch`), else JSON (415 for any other media type).
/// Returns (ids, actions, autoreset). The handler's decoder, public for fuzzing and tests.
pub fn decode_step_body(
    headers: &HeaderMap,
    body: &[u8],
) -> Result<(Vec<u64>, Actions, bool), ApiError> {
    if sends_binary(headers) {
        let r = binary::decode_step(body)?;
        Ok((r.ids, r.actions, r.autoreset))
    } else if json::is_json_or_absent(headers) {
        let r: BatchStepRequest = json::parse(body)?;
        Ok((r.ids, Actions::Rows(r.actions), r.autoreset))
    } else {
        Err(unsupported())
    }
}

fn unsupported() -> ApiError {
    ApiError::UnsupportedMediaType {
        detail: format!("/batch/step reads application/json or {BATCH_MEDIA_TYPE}"),
    }
}

async fn step(
    State(state): State<AppState>,
    caller: Caller,
    req: Request,
) -> Result<Response, ApiError> {
    let headers = req.headers().clone();
    if !(sends_binary(&headers) || json::is_json_or_absent(&headers)) {
        // Refused before the body is read.
        return Err(unsupported());
    }
    let body = json::body_bytes(req, &()).await?;
    let (ids, actions, autoreset) = decode_step_body(&headers, &body)?;
    drop(body);
    let binary_out = accepts_binary(&headers);
    blocking(move || {
        let items = state
            .registry()
            .batch_step(caller, &ids, &actions, autoreset)?;
        let response = if binary_out {
            binary::encode_step_response(&items).map(binary_response)
        } else {
            Ok(Json(BatchStepResponse::new(&items, autoreset)).into_response())
        };
        // Work for the time while the answer goes out and the client works, one job on the
        // pool (so that the other cores stay free for the client beside it), neither changing
        // a result: the coming resets' draws (the same bits as drawing them at the reset),
        // then the muscles' forward stage of the steps just taken, until the next batch
        // begins (the next step does what is left).
        let registry = state.registry();
        let due = if autoreset {
            registry.resets_to_prepare(caller, &ids)
        } else {
            Vec::new()
        };
        let pending = registry.steps_to_complete(caller, &ids);
        let begun = registry.batches_begun();
        rayon::spawn(move || {
            let registry = state.registry();
            for slot in &due {
                registry.prepare_reset(slot);
            }
            for slot in &pending {
                if registry.batches_begun() != begun {
                    break;
                }
                registry.complete_step(slot);
            }
        });
        response
    })
    .await
}

async fn reset(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    JsonBody(req): JsonBody<BatchResetRequest>,
) -> Result<Response, ApiError> {
    let binary_out = accepts_binary(&headers);
    blocking(move || {
        let items = state
            .registry()
            .batch_reset(caller, &req.ids, req.seeds.as_deref())?;
        if binary_out {
            binary::encode_reset_response(&items).map(binary_response)
        } else {
            Ok(Json(BatchResetResponse::new(&items)).into_response())
        }
    })
    .await
}
