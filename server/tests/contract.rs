//! The contract, both ways: the routes the app serves (read from the axum `Router` itself) and
//! their methods (the `Allow` header of its 405 answers) are exactly the paths and operations of
//! `openapi.yaml`; and for every operation, the errors the server gives to probes (401 without
//! the token, 413 over the body limit, 503 past the request timeout, 404 for a missing path
//! parameter, 400 for malformed JSON, 415 for an unknown media type, 429 over `--max-envs`)
//! are the ones the document lists for it, and the request media types it documents are read.
//! Error responses are problem+json throughout. (Response bodies and success media types are
//! checked against the document by the schemathesis run of `tests/test_contract.py`.)

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use artisynth_server::{app, AppState, Settings, OPENAPI_YAML};
use axum::body::Body;
use axum::http::{header, Request, StatusCode};
use axum::Router;
use bytes::Bytes;
use common::*;
use serde_yaml::Value as Yaml;
use tower::ServiceExt;

const METHODS: &[&str] = &[
    "get", "put", "post", "delete", "patch", "head", "options", "trace",
];
const TOKEN: &str = "contract-token";

/// One operation of the document: its statuses and its request media types.
#[derive(Debug, Clone)]
struct Operation {
    statuses: BTreeSet<String>,
    request_types: BTreeSet<String>,
    query: Vec<String>,
}

type Doc = BTreeMap<(String, String), Operation>;

fn doc() -> (Yaml, Doc) {
    let root: Yaml = serde_yaml::from_str(OPENAPI_YAML).expect("openapi.yaml is YAML");
    let mut ops = Doc::new();
    let paths = root["paths"].as_mapping().expect("paths");
    for (path, item) in paths {
        let path = path.as_str().expect("path is a string");
        for (key, op) in item.as_mapping().expect("path item") {
            let method = key.as_str().expect("key");
            if !METHODS.contains(&method) {
                continue;
            }
            let statuses = op["responses"]
                .as_mapping()
                .unwrap_or_else(|| panic!("{method} {path}: responses"))
                .keys()
                .map(|k| k.as_str().expect("status is a string").to_string())
                .collect();
            let request_types = op["requestBody"]["content"]
                .as_mapping()
                .map(|m| {
                    m.keys()
                        .map(|k| k.as_str().expect("type").to_string())
                        .collect()
                })
                .unwrap_or_default();
            // Query parameters of the operation and of its path item.
            let query = [&op["parameters"], &item["parameters"]]
                .into_iter()
                .filter_map(|ps| ps.as_sequence())
                .flatten()
                .filter(|p| p["in"].as_str() == Some("query"))
                .filter_map(|p| p["name"].as_str().map(str::to_string))
                .collect();
            ops.insert(
                (method.to_ascii_uppercase(), path.to_string()),
                Operation {
                    statuses,
                    request_types,
                    query,
                },
            );
        }
    }
    (root, ops)
}

/// The paths of the router, from its `Debug` output (axum prints its path table as
/// `RouteId(N): "/path"`; the fallback router's table, after `fallback_router`, is left out).
fn served_paths(router: &Router) -> BTreeSet<String> {
    let debug = format!("{router:?}");
    let main = debug.split("fallback_router").next().unwrap_or("");
    let mut out = BTreeSet::new();
    let mut rest = main;
    while let Some(i) = rest.find("RouteId(") {
        rest = &rest[i + "RouteId(".len()..];
        let Some(close) = rest.find(')') else { break };
        if rest[close..].starts_with("): \"") {
            let tail = &rest[close + 4..];
            if let Some(end) = tail.find('"') {
                out.insert(tail[..end].to_string());
            }
        }
    }
    assert!(
        out.contains("/health") && out.len() > 10,
        "could not read the router's paths from its Debug output: {out:?}"
    );
    out
}

fn concrete(template: &str, id: u64) -> String {
    template
        .replace("{id}", &id.to_string())
        .replace("{name}", "lumbar-spine")
        .replace("{file}", "app.js")
}

fn missing(template: &str) -> String {
    template
        .replace("{id}", "987654321")
        .replace("{name}", "no-such-model")
        .replace("{file}", "no-such-file.js")
}

/// The status and headers only: an event stream's body never ends.
async fn status_of(app: &Router, req: Request<Body>) -> (StatusCode, axum::http::HeaderMap) {
    let resp = app.clone().oneshot(req).await.expect("infallible");
    (resp.status(), resp.headers().clone())
}

fn req(method: &str, uri: &str, content_type: Option<&str>, body: Body) -> Request<Body> {
    let mut b = Request::builder().method(method).uri(uri);
    if let Some(t) = content_type {
        b = b.header(header::CONTENT_TYPE, t);
    }
    b.body(body).expect("request")
}

async fn app_with(settings: Settings) -> (Router, u64) {
    let state = AppState::new(settings).expect("models");
    let router = app(state.clone());
    let r = send(&router, authed(request("POST", "/envs", None))).await;
    assert_eq!(r.status, StatusCode::CREATED, "{:?}", r.body);
    let id = r.json()["id"].as_u64().expect("id");
    (router, id)
}

fn authed(mut r: Request<Body>) -> Request<Body> {
    r.headers_mut().insert(
        header::AUTHORIZATION,
        format!("Bearer {TOKEN}").parse().expect("header"),
    );
    r
}

fn check(
    wrong: &mut Vec<String>,
    what: &str,
    method: &str,
    path: &str,
    served: bool,
    documented: bool,
) {
    if served != documented {
        wrong.push(format!(
            "{method} {path}: {what}: the server {} it, openapi.yaml {} it",
            if served { "gives" } else { "does not give" },
            if documented { "lists" } else { "does not list" },
        ));
    }
}

fn has(op: &Operation, status: u16) -> bool {
    op.statuses.contains(&status.to_string())
}

#[tokio::test]
async fn served_routes_and_methods_are_the_documented_ones() {
    let (_, ops) = doc();
    let (router, _) = app_with(settings()).await;
    let served = served_paths(&router);
    let documented: BTreeSet<String> = ops.keys().map(|(_, p)| p.clone()).collect();
    let undocumented: Vec<_> = served.difference(&documented).collect();
    let unserved: Vec<_> = documented.difference(&served).collect();
    assert!(
        undocumented.is_empty() && unserved.is_empty(),
        "served but not in openapi.yaml: {undocumented:?}; in openapi.yaml but not served: {unserved:?}"
    );
    for path in &served {
        let (status, headers) = status_of(
            &router,
            req("TRACE", &concrete(path, 1), None, Body::empty()),
        )
        .await;
        assert_eq!(status, StatusCode::METHOD_NOT_ALLOWED, "TRACE {path}");
        let allow: BTreeSet<String> = headers
            .get(header::ALLOW)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_else(|| panic!("{path}: 405 without Allow"))
            .split(',')
            .map(|m| m.trim().to_string())
            .filter(|m| m != "HEAD") // axum answers HEAD wherever it answers GET
            .collect();
        let doc_methods: BTreeSet<String> = ops
            .keys()
            .filter(|(_, p)| p == path)
            .map(|(m, _)| m.clone())
            .collect();
        assert_eq!(
            allow, doc_methods,
            "methods of {path}: served (Allow) vs openapi.yaml"
        );
    }
}

#[tokio::test]
async fn every_operation_lists_the_errors_it_gives() {
    let (_, ops) = doc();
    let mut wrong: Vec<String> = Vec::new();

    // 401: the token is needed (except for the open routes).
    let (tokened, tid) = app_with(Settings {
        token: Some(TOKEN.into()),
        ..settings()
    })
    .await;
    // 413: a body over the limit, on every route (every body is read before the handler).
    let (small, sid) = app_with(Settings {
        body_limit: 64,
        ..settings()
    })
    .await;
    // 503: a body that never ends, past the request timeout.
    let (slow, wid) = app_with(Settings {
        request_timeout: Duration::from_millis(20),
        ..settings()
    })
    .await;
    // 429: over --max-envs (one live environment of one allowed).
    let (full, fid) = app_with(Settings {
        max_envs: 1,
        ..settings()
    })
    .await;
    let (plain, pid) = app_with(settings()).await;

    // DELETE last: it removes the environment the other probes use.
    let mut order: Vec<_> = ops.iter().collect();
    order.sort_by_key(|((m, _), _)| m == "DELETE");
    for ((method, path), op) in order {
        let (s, _) = status_of(
            &tokened,
            req(method, &concrete(path, tid), None, Body::empty()),
        )
        .await;
        check(
            &mut wrong,
            "401 without the token",
            method,
            path,
            s == StatusCode::UNAUTHORIZED,
            has(op, 401),
        );

        let big = Body::from(vec![b' '; 1000]);
        let (s, h) = status_of(
            &small,
            authed(req(
                method,
                &concrete(path, sid),
                Some("application/json"),
                big,
            )),
        )
        .await;
        check(
            &mut wrong,
            "413 over the body limit",
            method,
            path,
            s == StatusCode::PAYLOAD_TOO_LARGE,
            has(op, 413),
        );
        if s == StatusCode::PAYLOAD_TOO_LARGE {
            assert_eq!(
                h.get(header::CONNECTION).map(|v| v.as_bytes()),
                Some(&b"close"[..]),
                "{method} {path}"
            );
        }

        let never =
            Body::from_stream(futures_util::stream::pending::<Result<Bytes, std::io::Error>>());
        let (s, _) = status_of(
            &slow,
            req(
                method,
                &concrete(path, wid),
                Some("application/json"),
                never,
            ),
        )
        .await;
        check(
            &mut wrong,
            "503 past the request timeout",
            method,
            path,
            s == StatusCode::SERVICE_UNAVAILABLE,
            has(op, 503),
        );

        let (s, _) = status_of(
            &full,
            req(
                method,
                &concrete(path, fid),
                Some("application/json"),
                Body::from("{}"),
            ),
        )
        .await;
        check(
            &mut wrong,
            "429 over --max-envs",
            method,
            path,
            s == StatusCode::TOO_MANY_REQUESTS,
            has(op, 429),
        );

        if path.contains('{') {
            let (s, _) = status_of(&plain, req(method, &missing(path), None, Body::empty())).await;
            check(
                &mut wrong,
                "404 for a missing path parameter",
                method,
                path,
                s == StatusCode::NOT_FOUND,
                has(op, 404),
            );
        } else if has(op, 404) && op.request_types.is_empty() {
            wrong.push(format!(
                "{method} {path}: lists 404 but has neither a path parameter nor a body"
            ));
        }

        let (s, _) = status_of(
            &plain,
            req(
                method,
                &concrete(path, pid),
                Some("application/json"),
                Body::from("{"),
            ),
        )
        .await;
        let reads_json = s == StatusCode::BAD_REQUEST;
        // (A route with query parameters may be 400 for those.)
        if reads_json || op.query.is_empty() {
            check(
                &mut wrong,
                "400 for malformed JSON",
                method,
                path,
                reads_json,
                has(op, 400),
            );
        }
        check(
            &mut wrong,
            "a JSON request body",
            method,
            path,
            reads_json,
            op.request_types.contains("application/json"),
        );

        let (s, _) = status_of(
            &plain,
            req(
                method,
                &concrete(path, pid),
                Some("text/plain"),
                Body::from("x"),
            ),
        )
        .await;
        check(
            &mut wrong,
            "415 for text/plain",
            method,
            path,
            s == StatusCode::UNSUPPORTED_MEDIA_TYPE,
            has(op, 415),
        );

        for t in &op.request_types {
            let (s, _) = status_of(
                &plain,
                req(method, &concrete(path, pid), Some(t), Body::from("\u{1}")),
            )
            .await;
            if s == StatusCode::UNSUPPORTED_MEDIA_TYPE {
                wrong.push(format!(
                    "{method} {path}: documents a {t} body but answers it 415"
                ));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "openapi.yaml and the server disagree:\n  {}",
        wrong.join("\n  ")
    );
}

#[test]
fn every_error_response_is_problem_json() {
    let (root, _) = doc();
    let responses = &root["components"]["responses"];
    let mut wrong = Vec::new();
    for (path, item) in root["paths"].as_mapping().expect("paths") {
        for (method, op) in item.as_mapping().expect("item") {
            let Some(rs) = op["responses"].as_mapping() else {
                continue;
            };
            for (status, r) in rs {
                let status = status.as_str().unwrap_or("");
                if status.starts_with('2') {
                    continue;
                }
                let r = match r["$ref"].as_str() {
                    Some(name) => &responses[name.rsplit('/').next().unwrap_or("")],
                    None => r,
                };
                let types: Vec<_> = r["content"]
                    .as_mapping()
                    .map(|m| m.keys().filter_map(|k| k.as_str()).collect())
                    .unwrap_or_default();
                if types != ["application/problem+json"] {
                    wrong.push(format!("{method:?} {path:?} {status}: {types:?}"));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "error responses that are not problem+json: {wrong:?}"
    );
}
