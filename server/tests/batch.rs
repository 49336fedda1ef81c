//! `/batch/step` and `/batch/reset`, JSON and binary: equal to one-by-one results, autoreset,
//! and every input error.

mod common;

use artisynth_server::codec::binary::{decode_response, encode_step_request, INFO_FIELDS};
use axum::body::Body;
use axum::http::{header, Request};
use axum::Router;
use common::*;
use serde_json::{json, Value};

const BIN: &str = "application/x-artisynth-batch";

fn binary_request(uri: &str, body: bytes::Bytes, accept_binary: bool) -> Request<Body> {
    let mut b = Request::builder()
        .method("POST")
        .uri(uri)
        .header(header::CONTENT_TYPE, BIN);
    if accept_binary {
        b = b.header(header::ACCEPT, BIN);
    }
    b.body(Body::from(body)).expect("request")
}

fn json_accept_binary(uri: &str, body: Value) -> Request<Body> {
    Request::builder()
        .method("POST")
        .uri(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .header(header::ACCEPT, BIN)
        .body(Body::from(body.to_string()))
        .expect("request")
}

async fn make(app: &Router, model: &str, n: usize, seed0: u64, max_steps: u32) -> Vec<u64> {
    let mut ids = Vec::new();
    for i in 0..n {
        ids.push(
            create(
                app,
                json!({"model": model, "seed": seed0 + i as u64,
                       "config": {"max_steps": max_steps}}),
            )
            .await,
        );
    }
    ids
}

#[tokio::test]
async fn batch_results_equal_one_by_one_results_json_and_binary() {
    let (app, _) = test_app(settings());
    let n = 5;
    // Three identical sets of environments (same seeds): one stepped one by one, one by JSON
    // batches, one by binary batches.
    for (model, dim) in [("point2point", 6usize), ("lumbar-spine", 210)] {
        let single = make(&app, model, n, 10, 100).await;
        let batch = make(&app, model, n, 10, 100).await;
        let binary = make(&app, model, n, 10, 100).await;
        let mut gen = Actions::new(5);
        for _ in 0..4 {
            let actions: Vec<Vec<f64>> = (0..n).map(|_| gen.next(dim)).collect();
            let mut expect = Vec::new();
            for (id, a) in single.iter().zip(&actions) {
                let t = call(
                    &app,
                    "POST",
                    &format!("/envs/{id}/step"),
                    Some(json!({"action": a})),
                )
                .await
                .ok()
                .json();
                expect.push(t);
            }
            let b = call(
                &app,
                "POST",
                "/batch/step",
                Some(json!({"ids": batch, "actions": actions})),
            )
            .await
            .ok()
            .json();
            assert!(b.get("final_observations").is_none(), "only with autoreset");
            for (i, t) in expect.iter().enumerate() {
                assert_eq!(f32s(&b["observations"][i]), f32s(&t["observation"]));
                assert_eq!(b["rewards"][i], t["reward"]);
                assert_eq!(b["terminated"][i], t["terminated"]);
                assert_eq!(b["truncated"][i], t["truncated"]);
                assert_eq!(b["infos"][i], t["info"]);
            }
            let flat: Vec<f32> = actions.iter().flatten().map(|x| *x as f32).collect();
            let r = send(
                &app,
                binary_request(
                    "/batch/step",
                    encode_step_request(&binary, &flat, dim, false),
                    true,
                ),
            )
            .await
            .ok();
            assert_eq!(r.content_type(), BIN);
            let d = decode_response(&r.body).expect("well-formed response");
            assert_eq!(d.n, n);
            assert_eq!(d.info_fields, INFO_FIELDS.map(String::from).to_vec());
            assert!(d.finals.is_empty());
            let k = d.obs_dim;
            for (i, t) in expect.iter().enumerate() {
                let obs: Vec<u32> = d.observations[i * k..(i + 1) * k]
                    .iter()
                    .map(|x| x.to_bits())
                    .collect();
                let want: Vec<u32> = f32s(&t["observation"])
                    .iter()
                    .map(|x| x.to_bits())
                    .collect();
                assert_eq!(obs, want, "binary observation bits");
                assert_eq!(
                    d.rewards[i].to_bits(),
                    t["reward"].as_f64().expect("reward").to_bits()
                );
                assert_eq!(d.terminated[i], t["terminated"] == true);
                assert_eq!(d.truncated[i], t["truncated"] == true);
                let info = &d.infos[i * 10..(i + 1) * 10];
                assert_eq!(info[0], t["info"]["distance"].as_f64().expect("distance"));
                assert_eq!(info[6], t["info"]["step"].as_f64().expect("step"));
                assert_eq!(info[8], t["info"]["clipped"].as_f64().expect("clipped"));
            }
        }
    }
}

/// `artisynth_env_steps_completed_between_total` from `/metrics`.
async fn completed_between(app: &Router) -> u64 {
    let m = call(app, "GET", "/metrics", None).await.ok();
    let text = String::from_utf8(m.body.to_vec()).expect("utf-8");
    text.lines()
        .find_map(|l| l.strip_prefix("artisynth_env_steps_completed_between_total "))
        .and_then(|v| v.parse().ok())
        .expect("the counter")
}

/// The steps a batch leaves pending are completed by the job after its answer (the counter
/// reaches every step of the batch while the client waits), and the environments' full states
/// (muscle lengths, speeds and forces included) are then those of environments stepped one by
/// one.
#[tokio::test]
async fn steps_a_batch_leaves_are_completed_between_requests() {
    let (app, _) = test_app(settings());
    let n = 4;
    let single = make(&app, "lumbar-spine", n, 3, 100).await;
    let batch = make(&app, "lumbar-spine", n, 3, 100).await;
    let mut gen = Actions::new(9);
    for round in 1..=3u64 {
        let actions: Vec<Vec<f64>> = (0..n).map(|_| gen.next(210)).collect();
        for (id, a) in single.iter().zip(&actions) {
            let path = format!("/envs/{id}/step");
            call(&app, "POST", &path, Some(json!({"action": a})))
                .await
                .ok();
        }
        let body = json!({"ids": batch, "actions": actions});
        call(&app, "POST", "/batch/step", Some(body)).await.ok();
        let want = n as u64 * round;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
        while completed_between(&app).await < want {
            assert!(
                std::time::Instant::now() < deadline,
                "round {round}: the steps were not completed"
            );
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
        assert_eq!(completed_between(&app).await, want, "round {round}");
        for (a, b) in single.iter().zip(&batch) {
            let (pa, pb) = (format!("/envs/{a}/state"), format!("/envs/{b}/state"));
            let sa = call(&app, "GET", &pa, None).await.ok().json();
            let sb = call(&app, "GET", &pb, None).await.ok().json();
            assert_eq!(sa["muscles"], sb["muscles"], "round {round}");
            assert_eq!(sa["bodies"], sb["bodies"], "round {round}");
        }
    }
}

#[tokio::test]
async fn batch_reset_equals_single_resets() {
    let (app, _) = test_app(settings());
    let ids = make(&app, "lumbar-spine", 3, 0, 30).await;
    let b = call(
        &app,
        "POST",
        "/batch/reset",
        Some(json!({"ids": ids, "seeds": [7, null, 9]})),
    )
    .await
    .ok()
    .json();
    let other = make(&app, "lumbar-spine", 3, 0, 30).await;
    for (i, (id, seed)) in other
        .iter()
        .zip([json!(7), Value::Null, json!(9)])
        .enumerate()
    {
        let body = if seed.is_null() {
            json!({})
        } else {
            json!({"seed": seed})
        };
        let r = call(&app, "POST", &format!("/envs/{id}/reset"), Some(body))
            .await
            .ok()
            .json();
        assert_eq!(b["observations"][i], r["observation"]);
        assert_eq!(b["infos"][i], r["info"]);
    }
    // Binary response, JSON request.
    let r = send(
        &app,
        json_accept_binary("/batch/reset", json!({"ids": ids, "seeds": [7, 8, 9]})),
    )
    .await
    .ok();
    assert_eq!(r.content_type(), BIN);
    let d = decode_response(&r.body).expect("decodes");
    let j = call(
        &app,
        "POST",
        "/batch/reset",
        Some(json!({"ids": other, "seeds": [7, 8, 9]})),
    )
    .await
    .ok()
    .json();
    let k = d.obs_dim;
    for i in 0..3 {
        assert_eq!(
            d.observations[i * k..(i + 1) * k],
            f32s(&j["observations"][i])[..]
        );
        assert_eq!(
            d.infos[i * 10],
            j["infos"][i]["distance"].as_f64().expect("d")
        );
        assert_eq!(d.rewards[i], 0.0);
    }
    // No seeds at all is allowed.
    call(&app, "POST", "/batch/reset", Some(json!({"ids": ids})))
        .await
        .ok();
}

#[tokio::test]
async fn autoreset_returns_final_observations_exactly_when_an_episode_ended() {
    let (app, _) = test_app(settings());
    // Envs created at different times so their episodes end at different steps.
    let ids = make(&app, "point2point", 3, 1, 3).await;
    let twins = make(&app, "point2point", 3, 1, 3).await;
    let mut gen = Actions::new(8);
    for id in &ids[1..] {
        call(
            &app,
            "POST",
            &format!("/envs/{id}/step"),
            Some(json!({"action": gen.next(6)})),
        )
        .await
        .ok();
    }
    let mut gen2 = Actions::new(8);
    for id in &twins[1..] {
        call(
            &app,
            "POST",
            &format!("/envs/{id}/step"),
            Some(json!({"action": gen2.next(6)})),
        )
        .await
        .ok();
    }
    let mut ended = 0;
    for round in 0..6 {
        let actions: Vec<Vec<f64>> = (0..3).map(|_| gen.next(6)).collect();
        let b = call(
            &app,
            "POST",
            "/batch/step",
            Some(json!({"ids": ids, "actions": actions, "autoreset": true})),
        )
        .await
        .ok()
        .json();
        let finals = b["final_observations"].as_array().expect("present");
        let final_infos = b["final_infos"].as_array().expect("present");
        assert_eq!(finals.len(), 3);
        for i in 0..3 {
            // The twin, stepped one by one and reset by hand (without a seed).
            let t = call(
                &app,
                "POST",
                &format!("/envs/{}/step", twins[i]),
                Some(json!({"action": actions[i]})),
            )
            .await
            .ok()
            .json();
            let over = t["terminated"] == true || t["truncated"] == true;
            assert_eq!(!finals[i].is_null(), over, "round {round} env {i}");
            assert_eq!(!final_infos[i].is_null(), over);
            assert_eq!(b["terminated"][i], t["terminated"]);
            assert_eq!(b["truncated"][i], t["truncated"]);
            assert_eq!(b["rewards"][i], t["reward"]);
            if over {
                ended += 1;
                assert_eq!(f32s(&finals[i]), f32s(&t["observation"]));
                assert_eq!(final_infos[i], t["info"]);
                let r = call(&app, "POST", &format!("/envs/{}/reset", twins[i]), None)
                    .await
                    .ok()
                    .json();
                assert_eq!(f32s(&b["observations"][i]), f32s(&r["observation"]));
                assert_eq!(b["infos"][i], r["info"], "the reset's info");
            } else {
                assert_eq!(f32s(&b["observations"][i]), f32s(&t["observation"]));
                assert_eq!(b["infos"][i], t["info"]);
            }
        }
    }
    assert!(
        ended >= 5,
        "max_steps 3 over 6 rounds ends episodes: {ended}"
    );

    // The binary format lists the ended positions in `final`.
    let s = make(&app, "point2point", 2, 50, 3).await;
    call(
        &app,
        "POST",
        &format!("/envs/{}/step", s[1]),
        Some(json!({"action": vec![0.1; 6]})),
    )
    .await
    .ok();
    for round in 0..3 {
        let body = encode_step_request(&s, &[0.2; 12], 6, true);
        let r = send(&app, binary_request("/batch/step", body, true))
            .await
            .ok();
        let d = decode_response(&r.body).expect("decodes");
        let want: Vec<usize> = match round {
            1 => vec![1],
            2 => vec![0],
            _ => vec![],
        };
        assert_eq!(d.finals, want, "round {round}");
        assert_eq!(d.final_observations.len(), want.len() * d.obs_dim);
        assert_eq!(d.final_infos.len(), want.len() * 10);
        for (j, _) in want.iter().enumerate() {
            assert_eq!(d.final_infos[j * 10 + 6], 3.0, "ended at step 3");
        }
    }
}

#[tokio::test]
async fn batch_input_errors() {
    let (app, _) = test_app(settings());
    let ids = make(&app, "point2point", 2, 0, 30).await;
    let spine = create(&app, json!({"model": "lumbar-spine"})).await;
    let a = vec![vec![0.5; 6], vec![0.5; 6]];
    call(
        &app,
        "POST",
        "/batch/step",
        Some(json!({"ids": [ids[0], ids[0]], "actions": a})),
    )
    .await
    .problem(422, Some("ids"));
    let p = call(
        &app,
        "POST",
        "/batch/step",
        Some(json!({"ids": [ids[0], 4242], "actions": a})),
    )
    .await
    .problem(404, Some("ids"));
    assert!(
        p["detail"].as_str().is_some_and(|d| d.contains("4242")),
        "{p}"
    );
    call(
        &app,
        "POST",
        "/batch/step",
        Some(json!({"ids": ids, "actions": [a[0]]})),
    )
    .await
    .problem(422, Some("actions"));
    call(
        &app,
        "POST",
        "/batch/step",
        Some(json!({"ids": ids, "actions": [vec![0.5; 6], vec![0.5; 5]]})),
    )
    .await
    .problem(422, Some("actions"));
    let text = format!(
        "{{\"ids\": [{}], \"actions\": [[0.1, 0.1, 0.1, 0.1, 0.1, 1e999]]}}",
        ids[0]
    );
    send(&app, raw("POST", "/batch/step", "application/json", text))
        .await
        .problem(422, Some("actions"));
    send(
        &app,
        raw("POST", "/batch/step", "application/json", "{\"ids\": [1"),
    )
    .await
    .problem(400, None);
    call(&app, "POST", "/batch/step", Some(json!({"ids": ids})))
        .await
        .problem(422, Some("actions"));
    send(&app, raw("POST", "/batch/step", "text/csv", "1,2"))
        .await
        .problem(415, None);
    call(
        &app,
        "POST",
        "/batch/reset",
        Some(json!({"ids": ids, "seeds": [1]})),
    )
    .await
    .problem(422, Some("seeds"));
    call(
        &app,
        "POST",
        "/batch/reset",
        Some(json!({"ids": [ids[1], ids[1]]})),
    )
    .await
    .problem(422, Some("ids"));
    call(&app, "POST", "/batch/reset", Some(json!({"ids": [999]})))
        .await
        .problem(404, Some("ids"));

    // Binary: wrong magic, short body, length mismatch, reserved flags, NaN, wrong d.
    let good = encode_step_request(&ids, &[0.5; 12], 6, false).to_vec();
    let mut bad = good.clone();
    bad[..4].copy_from_slice(b"NOPE");
    send(&app, binary_request("/batch/step", bad.into(), false))
        .await
        .problem(400, None);
    send(
        &app,
        binary_request("/batch/step", good[..9].to_vec().into(), false),
    )
    .await
    .problem(400, None);
    send(
        &app,
        binary_request("/batch/step", good[..good.len() - 4].to_vec().into(), false),
    )
    .await
    .problem(400, None);
    let mut bad = good.clone();
    bad[12] = 0b110;
    send(&app, binary_request("/batch/step", bad.into(), false))
        .await
        .problem(422, Some("flags"));
    let mut nan = [0.5f32; 12];
    nan[7] = f32::NAN;
    send(
        &app,
        binary_request(
            "/batch/step",
            encode_step_request(&ids, &nan, 6, false),
            false,
        ),
    )
    .await
    .problem(422, Some("actions"));
    let mut inf = [0.5f32; 12];
    inf[0] = f32::INFINITY;
    send(
        &app,
        binary_request(
            "/batch/step",
            encode_step_request(&ids, &inf, 6, false),
            true,
        ),
    )
    .await
    .problem(422, Some("actions"));
    send(
        &app,
        binary_request(
            "/batch/step",
            encode_step_request(&ids, &[0.5; 10], 5, false),
            false,
        ),
    )
    .await
    .problem(422, Some("actions"));
    send(
        &app,
        binary_request(
            "/batch/step",
            encode_step_request(&[ids[0], ids[0]], &[0.5; 12], 6, false),
            false,
        ),
    )
    .await
    .problem(422, Some("ids"));
    // A binary response needs one observation size; JSON does not.
    let mixed = json!({"ids": [ids[0], spine], "actions": [vec![0.5; 6], vec![0.5; 210]]});
    send(&app, json_accept_binary("/batch/step", mixed.clone()))
        .await
        .problem(422, Some("ids"));
    call(&app, "POST", "/batch/step", Some(mixed)).await.ok();
    // An empty batch is fine in both formats.
    let e = call(
        &app,
        "POST",
        "/batch/step",
        Some(json!({"ids": [], "actions": []})),
    )
    .await
    .ok()
    .json();
    assert_eq!(e["observations"], json!([]));
    let r = send(
        &app,
        binary_request("/batch/step", encode_step_request(&[], &[], 0, false), true),
    )
    .await
    .ok();
    assert_eq!(decode_response(&r.body).map(|d| d.n), Some(0));
}
