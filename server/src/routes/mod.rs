//! Per-resource routers; [`crate::app`] merges them. Handlers are thin: extract, call one
//! registry (or catalog) method off the executor threads, return.

pub mod batch;
pub mod envs;
pub mod events;
pub mod health;
pub mod metrics;
pub mod models;
pub mod viewer;

use std::sync::Arc;

use axum::extract::{FromRequestParts, Path};
use axum::http::request::Parts;
use axum::http::Uri;

use crate::auth::Caller;
use crate::error::ApiError;
use crate::registry::Slot;
use crate::AppState;

/// Fallback for routes that do not exist.
pub async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound {
        detail: format!("no route {}", uri.path()),
        field: None,
    }
}

/// Run blocking work (stepping, resetting, snapshots) on the blocking thread pool.
///
/// Measured against `tokio::task::block_in_place` (run in place, the executor core handed to
/// another thread): in place halves a lone client's server-side time for a point2point step
/// (118 -> 55 us), but under the 32-client load test (`examples/loadtest`) it served 16-22 %
/// fewer requests with twice the p99 latency, also when used only while nothing else was in
/// flight. A server with many trainers attached is the case to serve, so the pool it is.
pub async fn blocking<T, F>(f: F) -> Result<T, ApiError>
where
    F: FnOnce() -> Result<T, ApiError> + Send + 'static,
    T: Send + 'static,
{
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("blocking task failed: {e}")))?
}

/// The environment an `{id}` route names, looked up once (and marked used) for the handler: an
/// environment the request's [`Caller`] owns. An id that is not a u64, that names no live
/// environment, or that names another caller's environment is 404 (the same answer in each
/// case, so ids of others do not show).
#[derive(Debug, Clone)]
pub struct EnvId(pub Arc<Slot>);

impl FromRequestParts<AppState> for EnvId {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let Path(raw) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| ApiError::bad_request(format!("path: {e}")))?;
        let id: u64 = raw.parse().map_err(|_| ApiError::NotFound {
            detail: format!("no environment `{raw}` (ids are integers)"),
            field: None,
        })?;
        let caller = Caller::from_request_parts(parts, state).await?;
        state.registry().get_for(id, caller).map(EnvId)
    }
}
