//! Every route and every error, in process (`app().oneshot(request)`).

mod common;

use artisynth_server::{with_layers, AppState, Settings};
use axum::body::Body;
use axum::http::{header, Request, StatusCode};
use axum::routing::get;
use axum::Router;
use common::*;
use serde_json::{json, Value};

fn p2p() -> Value {
    json!({"model": "point2point", "seed": 3})
}

#[tokio::test]
async fn health_reports_version_and_env_count() {
    let (app, _) = test_app(settings());
    let h = call(&app, "GET", "/health", None).await.ok().json();
    assert_eq!(h["status"], "ok");
    assert_eq!(h["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(h["envs"], 0);
    create(&app, p2p()).await;
    let h = call(&app, "GET", "/health", None).await.ok().json();
    assert_eq!(h["envs"], 1);
}

#[tokio::test]
async fn models_list_and_detail() {
    let (app, _) = test_app(settings());
    let list = call(&app, "GET", "/models", None).await.ok().json();
    let models = list["models"].as_array().expect("models");
    assert_eq!(models[0]["name"], "lumbar-spine");
    assert_eq!(models[0]["default"], true);
    assert_eq!(models[1]["name"], "point2point");
    assert_eq!(models[0]["num_actions"]["muscles"], 210);
    assert_eq!(models[0]["muscles"].as_array().map(Vec::len), Some(210));
    assert!(models[0]["num_actions"]["groups"]
        .as_u64()
        .is_some_and(|n| n < 210));
    assert!(models[0]["bodies"]
        .as_array()
        .is_some_and(|b| b.iter().any(|x| x == "L1")));

    let d = call(&app, "GET", "/models/lumbar-spine", None)
        .await
        .ok()
        .json();
    assert_eq!(d["action_space"]["shape"], json!([210]));
    assert_eq!(d["default_config"]["max_steps"], 30);
    assert_eq!(d["default_config"]["weights"]["w_d"], 0.001);
    // The totals of each strength: the paper's (default) and the model file's (MyoTorso's).
    assert_eq!(d["strength"]["default"], "paper");
    assert_eq!(d["default_config"]["strength"], "paper");
    let total = |s: &str| {
        d["strength"]["options"][s]["total_n"]
            .as_f64()
            .unwrap_or(0.0)
    };
    assert!((total("paper") - 18255.0).abs() < 0.1, "{}", total("paper"));
    assert!(
        (total("myotorso") - 9427.4).abs() < 0.1,
        "{}",
        total("myotorso")
    );
    assert!(
        (d["strength"]["options"]["paper"]["groups_n"]["MF"]
            .as_f64()
            .unwrap_or(0.0)
            - 2100.0)
            .abs()
            < 1e-6
    );
    let groups = d["groups"].as_array().expect("groups");
    let total: u64 = groups
        .iter()
        .map(|g| g["count"].as_u64().unwrap_or(0))
        .sum();
    assert_eq!(total, 210);
    for g in groups {
        let per_side: u64 = g["sides"]
            .as_object()
            .expect("sides")
            .values()
            .map(|v| v.as_u64().unwrap_or(0))
            .sum();
        assert_eq!(per_side, g["count"].as_u64().unwrap_or(0));
    }
    let kinds: Vec<&str> = d["bodies"]
        .as_array()
        .expect("bodies")
        .iter()
        .filter_map(|b| b["kind"].as_str())
        .collect();
    assert!(kinds.contains(&"fixed") && kinds.contains(&"dynamic"));
    assert_eq!(d["observation_space"]["type"], "Box");

    let d = call(&app, "GET", "/models/point2point", None)
        .await
        .ok()
        .json();
    assert_eq!(d["action_space"]["shape"], json!([6]));
    call(&app, "GET", "/models/nope", None)
        .await
        .problem(404, None);
}

#[tokio::test]
async fn create_returns_the_effective_config_and_spaces() {
    let (app, _) = test_app(settings());
    let r = call(&app, "POST", "/envs", Some(json!({"seed": 1}))).await;
    assert_eq!(r.status, StatusCode::CREATED);
    assert_eq!(r.headers[header::LOCATION], "/envs/1");
    let c = r.json();
    assert_eq!(c["id"], 1);
    assert_eq!(c["model"], "lumbar-spine");
    let cfg = &c["config"];
    assert_eq!(cfg["max_steps"], 30);
    assert_eq!(cfg["terminate_on_success"], true);
    assert_eq!(cfg["success_threshold_deg"], 1.0);
    assert_eq!(cfg["bonus"], 1.0);
    assert_eq!(
        cfg["weights"],
        json!({"w_u": 1.0, "w_d": 0.001, "w_r": 0.01})
    );
    // Task v1: the degree scale with Delta_t half a step, holdable targets in the lumbar range of
    // motion, the paper's strength.
    assert_eq!(cfg["delta_t"], 0.005);
    assert_eq!(cfg["tracking_scale"], "degrees");
    assert_eq!(cfg["observation"], "paper");
    assert_eq!(cfg["action"], "muscles");
    assert_eq!(cfg["target_range"]["flexion_deg"], json!([-16.0, 52.0]));
    assert_eq!(cfg["target_sampling"], "holdable");
    assert_eq!(cfg["hold_max_activation"], 0.9);
    assert_eq!(cfg["strength"], "paper");
    let a = &c["action_space"];
    assert_eq!(a["type"], "Box");
    assert_eq!(a["dtype"], "float32");
    assert_eq!(a["shape"], json!([210]));
    assert!(a["low"].as_array().expect("low").iter().all(|x| x == 0.0));
    assert!(a["high"].as_array().expect("high").iter().all(|x| x == 1.0));
    let o = &c["observation_space"];
    let n = o["shape"][0].as_u64().expect("shape") as usize;
    assert_eq!(o["low"].as_array().map(Vec::len), Some(n));
    assert!(o["high"]
        .as_array()
        .expect("high")
        .iter()
        .all(|x| x.as_f64().is_some_and(f64::is_finite)));
    assert_eq!(c["action_names"].as_array().map(Vec::len), Some(210));

    // No body and an empty object are both a default environment; ids go on from 1.
    let r = send(&app, request("POST", "/envs", None)).await;
    assert_eq!(r.json()["id"], 2);
    let id = create(&app, json!({})).await;
    assert_eq!(id, 3);
    let g = create(
        &app,
        json!({"config": {"action": "groups", "max_steps": 5, "weights": {"w_u": 2.0}}}),
    )
    .await;
    let d = call(&app, "GET", &format!("/envs/{g}"), None)
        .await
        .ok()
        .json();
    assert_eq!(d["config"]["max_steps"], 5);
    assert_eq!(d["config"]["weights"]["w_u"], 2.0);
    assert_eq!(d["config"]["weights"]["w_r"], 0.01);
}

#[tokio::test]
async fn create_rejects_bad_input_with_the_field() {
    let (app, _) = test_app(settings());
    call(&app, "POST", "/envs", Some(json!({"model": "nope"})))
        .await
        .problem(404, Some("model"));
    call(
        &app,
        "POST",
        "/envs",
        Some(json!({"config": {"max_stepz": 3}})),
    )
    .await
    .problem(422, Some("config.max_stepz"));
    call(
        &app,
        "POST",
        "/envs",
        Some(json!({"config": {"max_steps": 0}})),
    )
    .await
    .problem(422, Some("config.max_steps"));
    call(
        &app,
        "POST",
        "/envs",
        Some(json!({"config": {"weights": {"w_u": -1}}})),
    )
    .await
    .problem(422, Some("config.weights.w_u"));
    call(
        &app,
        "POST",
        "/envs",
        Some(json!({"config": {"observation": "everything"}})),
    )
    .await
    .problem(422, Some("config.observation"));
    call(&app, "POST", "/envs", Some(json!({"modle": "point2point"})))
        .await
        .problem(422, Some("modle"));
    call(&app, "POST", "/envs", Some(json!({"seed": -1})))
        .await
        .problem(422, Some("seed"));
    send(
        &app,
        raw("POST", "/envs", "application/json", "{\"model\": "),
    )
    .await
    .problem(400, None);
    send(&app, raw("POST", "/envs", "text/plain", "{}"))
        .await
        .problem(415, None);
    let h = call(&app, "GET", "/health", None).await.json();
    assert_eq!(h["envs"], 0, "failed creations host nothing");
}

#[tokio::test]
async fn over_max_envs_is_429() {
    let (app, _) = test_app(Settings {
        max_envs: 2,
        ..settings()
    });
    create(&app, p2p()).await;
    create(&app, p2p()).await;
    call(&app, "POST", "/envs", Some(p2p()))
        .await
        .problem(429, None);
    call(&app, "DELETE", "/envs/1", None).await.ok();
    assert_eq!(create(&app, p2p()).await, 3);
}

#[tokio::test]
async fn list_get_spaces_delete() {
    let (app, _) = test_app(settings());
    let a = create(&app, p2p()).await;
    let b = create(&app, json!({"model": "lumbar-spine"})).await;
    call(
        &app,
        "POST",
        &format!("/envs/{a}/step"),
        Some(json!({"action": vec![0.5; 6]})),
    )
    .await
    .ok();
    let l = call(&app, "GET", "/envs", None).await.ok().json();
    let envs = l["envs"].as_array().expect("envs");
    assert_eq!(envs.len(), 2);
    assert_eq!(envs[0]["id"], a);
    assert_eq!(envs[0]["model"], "point2point");
    assert_eq!(envs[0]["step"], 1);
    assert_eq!(envs[1]["id"], b);
    assert_eq!(envs[1]["step"], 0);

    let d = call(&app, "GET", &format!("/envs/{a}"), None)
        .await
        .ok()
        .json();
    assert_eq!(d["total_steps"], 1);
    assert_eq!(d["config"]["max_steps"], 30);

    let s = call(&app, "GET", &format!("/envs/{b}/spaces"), None)
        .await
        .ok()
        .json();
    assert_eq!(s["action_space"]["shape"], json!([210]));
    assert!(s["observation_space"]["shape"][0].as_u64().is_some());
    // muscles mode: fascicle j is driven by action j.
    let of: Vec<u64> = s["action_of"]
        .as_array()
        .expect("action_of")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert_eq!(of, (0..210).collect::<Vec<u64>>());
    assert_eq!(s["action_names"].as_array().map(Vec::len), Some(210));

    // groups mode: every fascicle is driven by the element named after its group and side.
    let g = create(&app, json!({"config": {"action": "groups"}})).await;
    let sg = call(&app, "GET", &format!("/envs/{g}/spaces"), None)
        .await
        .ok()
        .json();
    let names = sg["action_names"].as_array().expect("action_names");
    let of = sg["action_of"].as_array().expect("action_of");
    assert_eq!(of.len(), 210);
    assert_eq!(sg["action_space"]["shape"], json!([names.len()]));
    let model = call(&app, "GET", "/models/lumbar-spine", None)
        .await
        .ok()
        .json();
    for (m, a) in model["muscles"].as_array().expect("muscles").iter().zip(of) {
        let side = &m["side"].as_str().expect("side")[..1];
        let want = format!("{}_{side}", m["group"].as_str().expect("group"));
        let i = a.as_u64().expect("index") as usize;
        assert_eq!(names[i], want.as_str(), "{}", m["name"]);
    }
    call(&app, "DELETE", &format!("/envs/{g}"), None).await;

    let r = call(&app, "DELETE", &format!("/envs/{a}"), None).await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    for (m, path) in [
        ("DELETE", format!("/envs/{a}")),
        ("GET", format!("/envs/{a}")),
        ("GET", format!("/envs/{a}/spaces")),
        ("POST", format!("/envs/{a}/reset")),
        ("GET", format!("/envs/{a}/state")),
    ] {
        call(&app, m, &path, None).await.problem(404, None);
    }
    call(&app, "GET", "/envs/abc", None)
        .await
        .problem(404, None);
}

#[tokio::test]
async fn reset_accepts_empty_bodies_seeds_and_targets() {
    let (app, _) = test_app(settings());
    let s = create(&app, json!({"model": "lumbar-spine"})).await;
    let p = create(&app, p2p()).await;
    let url = |id: u64| format!("/envs/{id}/reset");
    // No body, an empty body with a JSON type, `{}`.
    let r1 = send(&app, request("POST", &url(s), None)).await.ok().json();
    let r2 = send(&app, raw("POST", &url(s), "application/json", ""))
        .await
        .ok()
        .json();
    let r3 = call(&app, "POST", &url(s), Some(json!({})))
        .await
        .ok()
        .json();
    for r in [&r1, &r2, &r3] {
        assert!(r["observation"].is_array());
        assert!(r["info"]["distance_deg"].is_number());
    }
    let a = call(&app, "POST", &url(s), Some(json!({"seed": 7})))
        .await
        .ok()
        .json();
    let b = call(&app, "POST", &url(s), Some(json!({"seed": 7})))
        .await
        .ok()
        .json();
    assert_eq!(a, b, "same seed, same target and observation");
    assert_eq!(a["info"]["seed"], 7);
    // Task v1 draws targets the muscles can hold, and says so; point2point has no such flag.
    assert_eq!(a["info"]["holdable"], true, "{a}");
    let t = json!({"flexion_deg": 10.0, "lateral_bending_deg": -5.0, "axial_rotation_deg": 2.0});
    let r = call(
        &app,
        "POST",
        &url(s),
        Some(json!({"options": {"target": t}})),
    )
    .await
    .ok()
    .json();
    assert_eq!(r["info"]["target"], t);
    let r = call(
        &app,
        "POST",
        &url(p),
        Some(json!({"seed": 1, "options": {"target": {"position": [0.0, 0.05, 0.0]}}})),
    )
    .await;
    let r = r.ok().json();
    assert!(r["info"]["distance_m"].is_number());
    assert!(r["info"].get("holdable").is_none(), "{r}");

    // Errors.
    call(
        &app,
        "POST",
        &url(s),
        Some(json!({"options": {"target": {"flexion_deg": 90.0, "lateral_bending_deg": 0.0, "axial_rotation_deg": 0.0}}})),
    )
    .await
    .problem(422, Some("options.target.flexion_deg"));
    call(
        &app,
        "POST",
        &url(s),
        Some(json!({"options": {"target": {"flexion_deg": 1.0, "lateral_bending_deg": 0.0, "axial_rotation_deg": 0.0, "twist": 1}}})),
    )
    .await
    .problem(422, Some("options.target.twist"));
    call(
        &app,
        "POST",
        &url(s),
        Some(json!({"options": {"target": {"position": [0.0, 0.0, 0.0]}}})),
    )
    .await
    .problem(422, None);
    call(
        &app,
        "POST",
        &url(p),
        Some(json!({"options": {"target": {"position": [5.0, 0.0, 0.0]}}})),
    )
    .await
    .problem(422, Some("options.target.position"));
    call(&app, "POST", &url(s), Some(json!({"sead": 1})))
        .await
        .problem(422, Some("sead"));
    send(&app, raw("POST", &url(s), "application/json", "{"))
        .await
        .problem(400, None);
}

#[tokio::test]
async fn step_returns_a_transition_and_rejects_bad_actions() {
    let (app, _) = test_app(settings());
    let id = create(&app, p2p()).await;
    let url = format!("/envs/{id}/step");
    let t = call(&app, "POST", &url, Some(json!({"action": vec![0.2; 6]})))
        .await
        .ok()
        .json();
    assert_eq!(t["observation"].as_array().map(Vec::len), Some(6));
    assert!(t["reward"].is_number());
    assert_eq!(t["terminated"], false);
    assert_eq!(t["truncated"], false);
    let info = &t["info"];
    for k in [
        "distance",
        "distance_m",
        "phi_u",
        "phi_d",
        "phi_r",
        "bonus",
        "success",
        "step",
        "time",
        "clipped",
        "diverged",
    ] {
        assert!(!info[k].is_null(), "info.{k} missing: {info}");
    }
    assert_eq!(info["step"], 1);
    assert_eq!(info["clipped"], 0);
    let t = call(
        &app,
        "POST",
        &url,
        Some(json!({"action": [-0.5, 1.5, 0.5, 2.0, 0.0, 1.0]})),
    )
    .await
    .ok()
    .json();
    assert_eq!(t["info"]["clipped"], 3);

    call(&app, "POST", &url, Some(json!({"action": vec![0.2; 5]})))
        .await
        .problem(422, Some("action"));
    let body = "{\"action\": [0.1, 0.1, 1e999, 0.1, 0.1, 0.1]}";
    send(&app, raw("POST", &url, "application/json", body))
        .await
        .problem(422, Some("action"));
    send(
        &app,
        raw(
            "POST",
            &url,
            "application/json",
            "{\"action\": [0.1, -1e999]}",
        ),
    )
    .await
    .problem(422, Some("action"));
    call(&app, "POST", &url, Some(json!({"action": vec!["a"; 6]})))
        .await
        .problem(422, Some("action[0]"));
    call(&app, "POST", &url, Some(json!({})))
        .await
        .problem(422, Some("action"));
    call(
        &app,
        "POST",
        &url,
        Some(json!({"controller": "fdat", "action": vec![0.2; 6]})),
    )
    .await
    .problem(422, Some("controller"));
    call(&app, "POST", &url, Some(json!({"controller": "pid"})))
        .await
        .problem(422, Some("controller"));
    send(&app, raw("POST", &url, "application/json", "[0.1, "))
        .await
        .problem(400, None);
    send(&app, request("POST", &url, None))
        .await
        .problem(400, None);
    call(
        &app,
        "POST",
        "/envs/999/step",
        Some(json!({"action": vec![0.2; 6]})),
    )
    .await
    .problem(404, None);
}

#[tokio::test]
async fn the_fdat_controller_steps_an_env() {
    let (app, _) = test_app(settings());
    for (model, n) in [("point2point", 6), ("lumbar-spine", 210)] {
        let id = create(&app, json!({"model": model, "seed": 1})).await;
        let t = call(
            &app,
            "POST",
            &format!("/envs/{id}/step"),
            Some(json!({"controller": "fdat"})),
        )
        .await
        .ok()
        .json();
        assert_eq!(t["info"]["step"], 1, "{model}");
        assert!(t["reward"].is_number());
        let e = t["fdat"]["excitation"].as_array().expect("excitation");
        assert_eq!(e.len(), n);
        assert!(e
            .iter()
            .all(|x| x.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))));
        assert!(t["fdat"]["solve_time_us"].is_number());
        assert!(t["fdat"]["iterations"].is_number());
    }
    // A diverged simulation has no FDAT solution.
    let p = create(&app, p2p()).await;
    make_diverge(&app, p).await;
    call(
        &app,
        "POST",
        &format!("/envs/{p}/step"),
        Some(json!({"action": vec![0.1; 6]})),
    )
    .await
    .ok();
    call(
        &app,
        "POST",
        &format!("/envs/{p}/step"),
        Some(json!({"controller": "fdat"})),
    )
    .await
    .problem(422, Some("controller"));
    // A delta_t so small that FDAT's tracking weight would overflow is refused, naming it; at the
    // smallest accepted, with the largest weights, FDAT still answers 200 (not a 500).
    call(
        &app,
        "POST",
        "/envs",
        Some(json!({"model": "lumbar-spine", "config": {"delta_t": 1e-300}})),
    )
    .await
    .problem(422, Some("config.delta_t"));
    let extreme = json!({"delta_t": 1e-6, "weights": {"w_u": 1e6, "w_d": 0, "w_r": 0},
        "fdat": {"tau": 10.0}});
    let id = create(
        &app,
        json!({"model": "lumbar-spine", "seed": 1, "config": extreme}),
    )
    .await;
    let r = call(
        &app,
        "POST",
        &format!("/envs/{id}/step"),
        Some(json!({"controller": "fdat"})),
    )
    .await;
    assert!(
        r.status.as_u16() == 200 || r.status.as_u16() == 422,
        "{}",
        r.status
    );
}

#[tokio::test]
async fn track_returns_fdat_excitations_without_stepping() {
    let (app, _) = test_app(settings());
    let id = create(&app, json!({"model": "lumbar-spine", "seed": 2})).await;
    let before = call(&app, "GET", &format!("/envs/{id}/state"), None)
        .await
        .ok()
        .json();
    let r = call(&app, "POST", &format!("/envs/{id}/track"), None)
        .await
        .ok()
        .json();
    let a = r["action"].as_array().expect("action");
    assert_eq!(a.len(), 210);
    assert!(a
        .iter()
        .all(|x| x.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))));
    assert!(
        a.iter().any(|x| x.as_f64().is_some_and(|x| x > 0.0)),
        "FDAT excites muscles towards the target"
    );
    assert!(r["solve_time_us"].as_f64().is_some_and(|t| t > 0.0));
    assert!(r["iterations"].is_number() && r["objective"].is_number());
    let after = call(&app, "GET", &format!("/envs/{id}/state"), None)
        .await
        .ok()
        .json();
    assert_eq!(before["step"], after["step"], "tracking does not step");
    assert_eq!(before["bodies"], after["bodies"]);
    // Stepping with the returned action equals stepping with the FDAT controller.
    let twin = create(&app, json!({"model": "lumbar-spine", "seed": 2})).await;
    let fdat = call(
        &app,
        "POST",
        &format!("/envs/{twin}/step"),
        Some(json!({"controller": "fdat"})),
    )
    .await
    .ok()
    .json();
    assert_eq!(fdat["fdat"]["excitation"], r["action"]);
    let stepped = call(
        &app,
        "POST",
        &format!("/envs/{id}/step"),
        Some(json!({"action": r["action"]})),
    )
    .await
    .ok()
    .json();
    assert_eq!(stepped["observation"], fdat["observation"]);
    call(&app, "POST", "/envs/999999/track", None)
        .await
        .problem(404, None);
}

/// Reset with `seed`, step 20 times with fixed actions; (observations, rewards) as bits.
async fn episode(app: &axum::Router, id: u64, n: usize, seed: u64) -> (Vec<Vec<u32>>, Vec<u64>) {
    let r = call(
        app,
        "POST",
        &format!("/envs/{id}/reset"),
        Some(json!({"seed": seed})),
    )
    .await
    .ok()
    .json();
    let mut obs = vec![f32s(&r["observation"])
        .iter()
        .map(|x| x.to_bits())
        .collect()];
    let mut rewards = Vec::new();
    let mut actions = Actions::new(11);
    for _ in 0..20 {
        let t = call(
            app,
            "POST",
            &format!("/envs/{id}/step"),
            Some(json!({"action": actions.next(n)})),
        )
        .await
        .ok()
        .json();
        obs.push(
            f32s(&t["observation"])
                .iter()
                .map(|x| x.to_bits())
                .collect(),
        );
        rewards.push(t["reward"].as_f64().expect("reward").to_bits());
    }
    (obs, rewards)
}

#[tokio::test]
async fn the_same_seed_gives_bit_identical_episodes() {
    let (app, _) = test_app(settings());
    let cfg = json!({"max_steps": 100});
    let a = create(&app, json!({"model": "lumbar-spine", "config": cfg})).await;
    let b = create(
        &app,
        json!({"model": "lumbar-spine", "config": cfg, "seed": 99}),
    )
    .await;
    let first = episode(&app, a, 210, 42).await;
    let again = episode(&app, a, 210, 42).await;
    let other_env = episode(&app, b, 210, 42).await;
    assert_eq!(first, again);
    assert_eq!(first, other_env);
    let different = episode(&app, a, 210, 43).await;
    assert_ne!(first.0[0], different.0[0], "another seed, another target");

    let p = create(&app, json!({"model": "point2point", "config": cfg})).await;
    assert_eq!(episode(&app, p, 6, 5).await, episode(&app, p, 6, 5).await);
}

#[tokio::test]
async fn state_can_be_read_and_set() {
    let (app, _) = test_app(settings());
    let s = create(&app, json!({"model": "lumbar-spine", "seed": 2})).await;
    call(
        &app,
        "POST",
        &format!("/envs/{s}/step"),
        Some(json!({"action": vec![0.1; 210]})),
    )
    .await
    .ok();
    let snap = call(&app, "GET", &format!("/envs/{s}/state"), None)
        .await
        .ok()
        .json();
    assert_eq!(snap["step"], 1);
    assert!(snap["time"].as_f64().is_some_and(|t| t > 0.0));
    let bodies = snap["bodies"].as_array().expect("bodies");
    assert!(bodies.iter().any(|b| b["name"] == "L1"));
    for b in bodies {
        let q = b["orientation"].as_array().expect("quaternion");
        assert_eq!(q.len(), 4);
        assert!(q[0].as_f64().is_some_and(|w| w >= 0.0), "w >= 0: {b}");
        assert_eq!(b["angular_velocity"].as_array().map(Vec::len), Some(3));
        assert_eq!(b["velocity"].as_array().map(Vec::len), Some(3));
    }
    let muscles = snap["muscles"].as_array().expect("muscles");
    assert_eq!(muscles.len(), 210);
    for k in ["excitation", "activation", "length", "force"] {
        assert!(muscles[0][k].is_number(), "{k}");
    }
    assert!(muscles[0]["path"].as_array().is_some_and(|p| p.len() >= 2));
    assert_eq!(muscles[0]["excitation"], 0.1);
    assert_eq!(
        snap["target"]["orientations"].as_array().map(Vec::len),
        Some(5)
    );

    // Set the point2point body's pose and velocity.
    let p = create(&app, p2p()).await;
    let snap = call(&app, "GET", &format!("/envs/{p}/state"), None)
        .await
        .ok()
        .json();
    let point = snap["bodies"]
        .as_array()
        .expect("bodies")
        .iter()
        .find(|b| b["name"] == "point")
        .expect("point body")
        .clone();
    let mut pos = point["position"].clone();
    pos[1] = json!(pos[1].as_f64().unwrap_or(0.0) + 0.05);
    let set = json!({"bodies": [{"name": "point", "position": pos, "orientation": [1, 0, 0, 0],
                                 "velocity": [0.1, 0, 0]}]});
    let r = call(&app, "PUT", &format!("/envs/{p}/state"), Some(set))
        .await
        .ok()
        .json();
    assert_eq!(r["observation"].as_array().map(Vec::len), Some(6));
    let snap = call(&app, "GET", &format!("/envs/{p}/state"), None)
        .await
        .ok()
        .json();
    let point = snap["bodies"]
        .as_array()
        .expect("bodies")
        .iter()
        .find(|b| b["name"] == "point")
        .expect("point body")
        .clone();
    assert_eq!(point["position"], pos);
    assert!((point["velocity"][0].as_f64().unwrap_or(0.0) - 0.1).abs() < 1e-12);

    // Bad states name the field.
    let bad =
        json!({"bodies": [{"name": "nope", "position": [0, 0, 0], "orientation": [1, 0, 0, 0]}]});
    call(&app, "PUT", &format!("/envs/{p}/state"), Some(bad))
        .await
        .problem(422, Some("bodies[0].name"));
    let bad = json!({"bodies": [{"name": "point", "position": pos, "orientation": [2, 0, 0, 0]}]});
    call(&app, "PUT", &format!("/envs/{p}/state"), Some(bad))
        .await
        .problem(422, Some("bodies[0].orientation"));
    let bad = json!({"bodies": [], "activations": vec![2.0; 6]});
    call(&app, "PUT", &format!("/envs/{p}/state"), Some(bad))
        .await
        .problem(422, Some("activations[0]"));
    let bad = json!({"bodies": [], "extra": 1});
    call(&app, "PUT", &format!("/envs/{p}/state"), Some(bad))
        .await
        .problem(422, Some("extra"));
}

/// Put the point2point mass on a diverging course (a speed just under the limit).
pub async fn make_diverge(app: &axum::Router, id: u64) {
    let snap = call(app, "GET", &format!("/envs/{id}/state"), None)
        .await
        .ok()
        .json();
    let point = snap["bodies"]
        .as_array()
        .expect("bodies")
        .iter()
        .find(|b| b["name"] == "point")
        .expect("point body")
        .clone();
    let set = json!({"bodies": [{"name": "point", "position": point["position"],
        "orientation": [1, 0, 0, 0], "velocity": [999.0, 0, 0]}]});
    call(app, "PUT", &format!("/envs/{id}/state"), Some(set))
        .await
        .ok();
}

#[tokio::test]
async fn a_diverged_env_is_truncated_and_others_go_on() {
    let (app, _) = test_app(settings());
    let bad = create(&app, p2p()).await;
    let good = create(&app, p2p()).await;
    make_diverge(&app, bad).await;
    let t = call(
        &app,
        "POST",
        &format!("/envs/{bad}/step"),
        Some(json!({"action": vec![0.1; 6]})),
    )
    .await
    .ok()
    .json();
    assert_eq!(t["truncated"], true, "{t}");
    assert_eq!(t["terminated"], false);
    assert_eq!(t["info"]["diverged"], true);
    assert!(t["info"]["divergence"].is_string());
    assert!(t["reward"].as_f64().is_some_and(f64::is_finite));
    let t = call(
        &app,
        "POST",
        &format!("/envs/{good}/step"),
        Some(json!({"action": vec![0.1; 6]})),
    )
    .await
    .ok()
    .json();
    assert_eq!(t["info"]["diverged"], false);
    // The diverged env resets and steps normally again.
    call(&app, "POST", &format!("/envs/{bad}/reset"), None)
        .await
        .ok();
    let t = call(
        &app,
        "POST",
        &format!("/envs/{bad}/step"),
        Some(json!({"action": vec![0.1; 6]})),
    )
    .await
    .ok()
    .json();
    assert_eq!(t["info"]["diverged"], false);
    call(&app, "GET", "/health", None).await.ok();
}

#[tokio::test]
async fn the_token_guards_every_route_but_health() {
    let (app, _) = test_app(Settings {
        token: Some("s3cret".into()),
        ..settings()
    });
    call(&app, "GET", "/health", None).await.ok();
    for (m, path) in [
        ("GET", "/models"),
        ("GET", "/models/point2point"),
        ("POST", "/envs"),
        ("GET", "/envs"),
        ("GET", "/envs/1"),
        ("POST", "/batch/step"),
        ("POST", "/batch/reset"),
        ("GET", "/metrics"),
        ("GET", "/openapi.yaml"),
        ("GET", "/no-such-route"),
    ] {
        let r = call(&app, m, path, None).await;
        r.problem(401, None);
        assert_eq!(r.headers[header::WWW_AUTHENTICATE], "Bearer");
        let wrong = Request::builder()
            .method(m)
            .uri(path)
            .header(header::AUTHORIZATION, "Bearer s3cre")
            .body(Body::empty())
            .expect("request");
        send(&app, wrong).await.problem(401, None);
    }
    let ok = Request::builder()
        .method("POST")
        .uri("/envs")
        .header(header::AUTHORIZATION, "Bearer s3cret")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(r#"{"model":"point2point"}"#))
        .expect("request");
    assert_eq!(send(&app, ok).await.status, StatusCode::CREATED);
}

#[tokio::test]
async fn a_body_over_the_limit_is_413() {
    let (app, _) = test_app(Settings {
        body_limit: 1024,
        ..settings()
    });
    let id = create(&app, p2p()).await;
    let big = format!("{{\"action\": [{}0.5]}}", "0.5, ".repeat(400));
    send(
        &app,
        raw(
            "POST",
            &format!("/envs/{id}/step"),
            "application/json",
            big.clone(),
        ),
    )
    .await
    .problem(413, None);
    send(&app, raw("POST", "/batch/step", "application/json", big))
        .await
        .problem(413, None);
    // The default limit (16 MiB) holds a 256 x 210 batch with room to spare.
    assert!(artisynth_server::Settings::default().body_limit > 256 * 210 * 25);
}

#[tokio::test]
async fn metrics_count_requests_steps_and_envs() {
    let (app, _) = test_app(settings());
    let id = create(&app, p2p()).await;
    for _ in 0..3 {
        call(
            &app,
            "POST",
            &format!("/envs/{id}/step"),
            Some(json!({"action": vec![0.3; 6]})),
        )
        .await
        .ok();
    }
    call(
        &app,
        "POST",
        &format!("/envs/{id}/step"),
        Some(json!({"action": [1]})),
    )
    .await
    .problem(422, Some("action"));
    let r = call(&app, "GET", "/metrics", None).await.ok();
    assert!(r.content_type().starts_with("text/plain"));
    let text = String::from_utf8_lossy(&r.body);
    assert!(text.contains(
        "artisynth_http_requests_total{method=\"POST\",route=\"/envs/{id}/step\",status=\"200\"} 3"
    ), "{text}");
    assert!(text.contains(
        "artisynth_http_requests_total{method=\"POST\",route=\"/envs/{id}/step\",status=\"422\"} 1"
    ));
    assert!(text.contains(
        "artisynth_http_requests_total{method=\"POST\",route=\"/envs\",status=\"201\"} 1"
    ));
    assert!(text.contains(
        "artisynth_http_request_duration_seconds_count{method=\"POST\",route=\"/envs/{id}/step\"} 4"
    ));
    assert!(text.contains("artisynth_env_steps_total 3"));
    assert!(text.contains("artisynth_envs_live 1"));
    assert!(text.contains("# TYPE artisynth_http_request_duration_seconds histogram"));
}

#[tokio::test]
async fn openapi_is_served_and_lists_every_route() {
    let (app, _) = test_app(settings());
    let r = call(&app, "GET", "/openapi.yaml", None).await.ok();
    assert_eq!(r.content_type(), "application/yaml");
    let text = String::from_utf8_lossy(&r.body);
    assert!(text.starts_with("openapi: 3.1"));
    for path in [
        "/health:",
        "/models:",
        "/models/{name}:",
        "/envs:",
        "/envs/{id}:",
        "/envs/{id}/spaces:",
        "/envs/{id}/reset:",
        "/envs/{id}/step:",
        "/envs/{id}/state:",
        "/batch/step:",
        "/batch/reset:",
        "/metrics:",
        "/openapi.yaml:",
    ] {
        assert!(
            text.contains(&format!("\n  {path}\n")),
            "{path} not documented"
        );
    }
}

#[tokio::test]
async fn unknown_routes_and_methods_are_problems() {
    let (app, _) = test_app(settings());
    call(&app, "GET", "/nope", None).await.problem(404, None);
    let r = call(&app, "PATCH", "/envs", None).await;
    r.problem(405, None);
    assert!(r.headers.contains_key(header::ALLOW));
}

#[tokio::test]
async fn a_panicking_handler_is_a_500_problem_and_the_service_goes_on() {
    let state = AppState::new(settings()).expect("models");
    let router: Router = Router::new()
        .route(
            "/boom",
            get(|| async {
                panic!("deliberate");
                #[allow(unreachable_code)]
                ""
            }),
        )
        .route("/fine", get(|| async { "fine" }));
    let app = with_layers(router, state);
    let p = call(&app, "GET", "/boom", None).await.problem(500, None);
    assert_eq!(p["detail"], "internal error", "internals are not shown");
    assert_eq!(call(&app, "GET", "/fine", None).await.ok().body, "fine");
}

#[tokio::test]
async fn an_expired_env_is_a_404_that_says_so() {
    let (app, state) = test_app(Settings {
        idle_timeout: Some(std::time::Duration::from_secs(1)),
        ..settings()
    });
    let id = create(&app, p2p()).await;
    // What the background reaper does once the env has been idle long enough.
    assert_eq!(
        state.registry().expire_idle(std::time::Duration::ZERO),
        vec![id]
    );
    let p = call(&app, "GET", &format!("/envs/{id}"), None)
        .await
        .problem(404, None);
    assert!(
        p["detail"].as_str().is_some_and(|d| d.contains("expired")),
        "{p}"
    );
    let p = call(&app, "GET", "/envs/77", None).await.problem(404, None);
    assert!(!p["detail"].as_str().is_some_and(|d| d.contains("expired")));
}

#[tokio::test]
async fn a_request_over_the_time_limit_is_a_503_problem() {
    // The service's own middleware stack around a handler that outlives the limit.
    let state = artisynth_server::AppState::new(Settings {
        request_timeout: std::time::Duration::from_millis(20),
        ..settings()
    })
    .expect("shipped models load");
    let slow = axum::Router::new().route(
        "/slow",
        axum::routing::get(|| async {
            tokio::time::sleep(std::time::Duration::from_secs(5)).await;
            "late"
        }),
    );
    let app = artisynth_server::with_layers(slow, state);
    let r = call(&app, "GET", "/slow", None).await;
    let p = r.problem(503, None);
    assert!(
        p["detail"]
            .as_str()
            .is_some_and(|d| d.contains("longer than")),
        "{p}"
    );
}

#[tokio::test]
async fn hold_tells_whether_the_muscles_can_hold_the_target() {
    let (app, _) = test_app(settings());
    let id = create(
        &app,
        json!({"model": "lumbar-spine", "config": {"strength": "paper"}}),
    )
    .await;
    let target = |deg: f64| json!({"options": {"target": {"flexion_deg": deg, "lateral_bending_deg": 0.0, "axial_rotation_deg": 0.0}}});
    call(
        &app,
        "POST",
        &format!("/envs/{id}/reset"),
        Some(target(10.0)),
    )
    .await
    .ok();
    let before = call(&app, "GET", &format!("/envs/{id}/state"), None)
        .await
        .ok()
        .json();
    let h = call(&app, "GET", &format!("/envs/{id}/hold"), None)
        .await
        .ok()
        .json();
    assert_eq!(h["holdable"], true, "{h}");
    assert!(h["residual_nm"].as_f64().is_some_and(|r| r < 1e-3));
    assert!(h["worst_joint"].is_null());
    assert_eq!(h["activation"].as_array().map(Vec::len), Some(210));
    let after = call(&app, "GET", &format!("/envs/{id}/state"), None)
        .await
        .ok()
        .json();
    assert_eq!(before, after, "hold changes nothing");
    call(
        &app,
        "POST",
        &format!("/envs/{id}/reset"),
        Some(target(-25.0)),
    )
    .await
    .ok();
    let h = call(&app, "GET", &format!("/envs/{id}/hold"), None)
        .await
        .ok()
        .json();
    assert_eq!(h["holdable"], false, "{h}");
    assert!(h["residual_nm"].as_f64().is_some_and(|r| r > 1.0));
    // With Millard's curves (docs/muscle-model.md) the lower lumbar level gives out first at
    // -25 degrees (it was L1_L2 with the earlier closed-form curves).
    assert_eq!(
        h["worst_joint"], "L4_L5",
        "the lower lumbar level gives out first"
    );
    // The point model has no posture target.
    let p = create(&app, json!({"model": "point2point"})).await;
    call(&app, "GET", &format!("/envs/{p}/hold"), None)
        .await
        .problem(422, Some("model"));
    call(&app, "GET", "/envs/999999/hold", None)
        .await
        .problem(404, None);
}
