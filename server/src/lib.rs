//! # artisynth-server: the HTTP environment service
//!
//! Hosts many independent `sim::env::Env` simulations and exposes them as reinforcement-learning
//! environments (create, reset, step, state, batches in JSON or a raw binary format). The task
//! logic lives in the sim crate; this crate only knows HTTP: routes, the registry of environments,
//! codecs, authentication and metrics. The contract is `openapi.yaml` (served at
//! `GET /openapi.yaml`).
//!
//! A request travels one way: handler -> [`registry::Registry`] (find the env, lock it) ->
//! `sim::env::Env` -> back. Stepping runs off the async executor threads (`spawn_blocking` for
//! one environment, rayon for batches).
#![warn(missing_docs)]

pub mod auth;
pub mod body;
pub mod catalog;
pub mod codec;
pub mod config;
pub mod error;
pub mod memory;
pub mod metrics;
pub mod registry;
pub mod routes;
pub mod state;

use std::future::Future;
use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::serve::ListenerExt;
use axum::{Extension, Router};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

pub use config::{Cli, Settings};
pub use error::ApiError;
pub use state::AppState;

use codec::json::BodyLimit;

/// The HTTP contract, served at `GET /openapi.yaml`.
pub const OPENAPI_YAML: &str = include_str!("../../openapi.yaml");

/// Every route of the service, with its middleware.
pub fn app(state: AppState) -> Router {
    let routes = Router::new()
        .merge(routes::health::router())
        .merge(routes::models::router())
        .merge(routes::envs::router())
        .merge(routes::batch::router())
        .merge(routes::metrics::router())
        .merge(routes::viewer::router())
        .merge(routes::events::router())
        .fallback(routes::not_found)
        .with_state(state.clone());
    with_layers(routes, state)
}

/// The middleware stack (outermost first): tracing, metrics, problem+json for every error,
/// panic catching, the request timeout, reading the whole body ([`body::read_whole_body`], so
/// that no answer leaves a body unread and the connection stays usable), authentication, the
/// body limit.
pub fn with_layers(router: Router, state: AppState) -> Router {
    let limit = state.settings().body_limit;
    router
        .layer(axum::extract::DefaultBodyLimit::max(limit))
        .layer(RequestBodyLimitLayer::new(limit))
        .layer(Extension(BodyLimit(limit)))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(middleware::from_fn_with_state(
            BodyLimit(limit),
            body::read_whole_body,
        ))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            state.settings().request_timeout,
        ))
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(middleware::from_fn_with_state(state.clone(), as_problem))
        .layer(middleware::from_fn_with_state(state, metrics::track))
        .layer(TraceLayer::new_for_http().make_span_with(request_span))
}

/// The request span of tower-http's default (method, URI, version at DEBUG, same target), with
/// the event stream's `token` query parameter redacted.
fn request_span(req: &Request) -> tracing::Span {
    tracing::debug_span!(
        target: "tower_http::trace::make_span",
        "request",
        method = %req.method(),
        uri = %auth::redacted_uri(req.uri()),
        version = ?req.version(),
    )
}

fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let what = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "non-string panic payload".into());
    ApiError::internal(format!("handler panicked: {what}")).into_response()
}

/// Middleware: an error response that a layer or axum itself produced in another format (413
/// from the body limit, 405, 503 from the timeout, ...) is rewritten as problem+json.
async fn as_problem(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let version = req.version();
    let response = next.run(req).await;
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let is_problem = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes() == error::PROBLEM_JSON.as_bytes());
    if is_problem {
        return response;
    }
    let error = match status {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge {
            limit: state.settings().body_limit,
        },
        StatusCode::SERVICE_UNAVAILABLE => ApiError::Status {
            status,
            detail: format!(
                "the request took longer than {} s",
                state.settings().request_timeout.as_secs_f64()
            ),
        },
        StatusCode::METHOD_NOT_ALLOWED => ApiError::Status {
            status,
            detail: "this route does not take that method".into(),
        },
        other => ApiError::Status {
            status: other,
            detail: other.canonical_reason().unwrap_or("error").to_string(),
        },
    };
    let mut rewritten = error.into_response();
    if status == StatusCode::SERVICE_UNAVAILABLE && version < axum::http::Version::HTTP_2 {
        // The timeout may have cut the request off before its body was read: the connection
        // cannot be reused, and the client is told so.
        rewritten.headers_mut().insert(
            header::CONNECTION,
            axum::http::HeaderValue::from_static("close"),
        );
    }
    if let Some(allow) = response.headers().get(header::ALLOW) {
        rewritten.headers_mut().insert(header::ALLOW, allow.clone());
    }
    rewritten
}

/// Serve `app(state)` on `listener` until `shutdown` completes (then finish the requests in
/// flight): TCP_NODELAY on every accepted socket, and the idle-environment reaper running.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let reaper = state
        .settings()
        .idle_timeout
        .map(|t| tokio::spawn(reap_idle(state.clone(), t)));
    let trimmer = tokio::spawn(memory::trim_after_removals(state.clone()));
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!("could not set TCP_NODELAY: {e}");
        }
    });
    // End the viewer's event streams at shutdown: the graceful shutdown waits for them.
    let streams = routes::events::StreamStop::default();
    let stop = streams.clone();
    let shutdown = async move {
        shutdown.await;
        stop.stop();
    };
    let result = axum::serve(listener, app(state).layer(Extension(streams)))
        .with_graceful_shutdown(shutdown)
        .await;
    if let Some(r) = reaper {
        r.abort();
    }
    trimmer.abort();
    result
}

/// Remove environments idle for longer than `timeout`, checking a few times per timeout.
pub async fn reap_idle(state: AppState, timeout: Duration) {
    let period = (timeout / 4).clamp(Duration::from_millis(50), Duration::from_secs(60));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let removed = state.registry().expire_idle(timeout);
        if !removed.is_empty() {
            tracing::info!(
                count = removed.len(),
                ids = ?removed,
                "expired idle environments"
            );
        }
    }
}
