//! Every request's body is read to its end before any other layer or handler sees the request.
//!
//! hyper keeps an HTTP/1.1 connection alive after a response only if the request's body was read
//! to its end; a handler that ignores its body (`GET /health` sent with one, an error answered
//! before the body was looked at, ...) would otherwise leave the connection to be dropped after
//! the response, without `connection: close`, and the client's next request on it fails.
//! [`read_whole_body`] reads the body first (bounded by the body limit) and hands the handler
//! the bytes; a body it cannot read, or one over the limit, is answered with
//! `connection: close` so that the client knows not to reuse the connection.

use axum::body::{Body, Bytes, HttpBody};
use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, Version};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;

use crate::codec::json::BodyLimit;
use crate::error::ApiError;

/// Middleware: read the whole request body (at most `limit` bytes) before the inner layers run.
///
/// A body over the limit (by its `content-length` or by what arrived) is 413, a body that could
/// not be read (the client went away, bad chunked encoding) is 400; both announce
/// `connection: close` on HTTP/1.
pub async fn read_whole_body(
    State(BodyLimit(limit)): State<BodyLimit>,
    req: Request,
    next: Next,
) -> Response {
    if req.body().is_end_stream() {
        return next.run(req).await;
    }
    let version = req.version();
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|s| s.trim().parse::<u64>().ok());
    if declared.is_some_and(|n| n > limit as u64) {
        return closing(ApiError::PayloadTooLarge { limit }, version);
    }
    let (parts, body) = req.into_parts();
    let bytes = match collect(body, limit).await {
        Ok(b) => b,
        Err(e) => return closing(e, version),
    };
    next.run(Request::from_parts(parts, Body::from(bytes)))
        .await
}

/// The body's bytes, at most `limit` of them (a single chunk is passed on without a copy).
async fn collect(body: Body, limit: usize) -> Result<Bytes, ApiError> {
    let mut stream = body.into_data_stream();
    let mut first: Option<Bytes> = None;
    let mut rest: Vec<u8> = Vec::new();
    let mut len = 0usize;
    while let Some(chunk) = stream.next().await {
        let chunk =
            chunk.map_err(|e| ApiError::bad_request(format!("body: could not be read: {e}")))?;
        len = len.saturating_add(chunk.len());
        if len > limit {
            return Err(ApiError::PayloadTooLarge { limit });
        }
        match &first {
            None => first = Some(chunk),
            Some(f) => {
                if rest.is_empty() {
                    rest.extend_from_slice(f);
                }
                rest.extend_from_slice(&chunk);
            }
        }
    }
    Ok(if rest.is_empty() {
        first.unwrap_or_default()
    } else {
        Bytes::from(rest)
    })
}

/// `error` as a response that tells an HTTP/1 client the connection closes after it.
fn closing(error: ApiError, version: Version) -> Response {
    let mut response = error.into_response();
    if version < Version::HTTP_2 {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}
