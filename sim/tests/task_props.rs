//! Property tests of the task logic: `EnvConfig::from_json` never panics and accepts exactly the
//! documented ranges; the reward is the formula on the reported terms; observations stay inside
//! the observation space whatever the actions.

use proptest::prelude::*;
use serde_json::{json, Map, Value};
use sim::env::{Env, EnvConfig, ObservationMode};
use sim::model::builtin;

/// A number that is sometimes in a field's range, sometimes just outside, sometimes far off.
fn number(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    let span = (hi - lo).max(1.0);
    prop_oneof![
        lo..=hi,
        (lo - span)..(hi + span),
        Just(lo),
        Just(hi),
        Just(0.0),
        Just(-0.0),
        Just(f64::MAX),
        Just(-1e-300),
    ]
}

/// A JSON value for a numeric field, and whether its type is right (numbers only; `null` and
/// strings never are).
fn num_field(lo: f64, hi: f64) -> impl Strategy<Value = Value> {
    prop_oneof![
        8 => number(lo, hi).prop_map(|x| json!(x)),
        1 => Just(Value::Null),
        1 => Just(json!("1")),
    ]
}

/// True when `v` is absent or satisfies `ok` (`Option::is_none_or` needs Rust 1.82).
fn absent_or<T>(v: Option<T>, ok: impl FnOnce(T) -> bool) -> bool {
    match v {
        None => true,
        Some(x) => ok(x),
    }
}

fn in_range(v: &Value, ok: impl Fn(f64) -> bool) -> bool {
    v.as_f64().is_some_and(|x| x.is_finite() && ok(x))
}

fn pair(limit: f64) -> impl Strategy<Value = Value> {
    prop_oneof![
        4 => (number(-limit, limit), number(-limit, limit)).prop_map(|(a, b)| json!([a, b])),
        1 => Just(json!([1.0])),
        1 => Just(json!([1.0, 2.0, 3.0])),
    ]
}

fn pair_ok(v: &Value, limit: f64) -> bool {
    match v.as_array().map(|a| a.as_slice()) {
        Some([a, b]) => {
            let (Some(a), Some(b)) = (a.as_f64(), b.as_f64()) else {
                return false;
            };
            a.abs() <= limit && b.abs() <= limit && a <= b
        }
        _ => false,
    }
}

/// An optional entry of a JSON object.
fn entry<S: Strategy<Value = Value> + 'static>(
    key: &'static str,
    s: S,
) -> impl Strategy<Value = Option<(&'static str, Value)>> {
    prop::option::of(s.prop_map(move |v| (key, v)))
}

fn object(entries: Vec<Option<(&'static str, Value)>>) -> Value {
    Value::Object(
        entries
            .into_iter()
            .flatten()
            .map(|(k, v)| (k.to_string(), v))
            .collect::<Map<_, _>>(),
    )
}

fn config_json() -> impl Strategy<Value = Value> {
    let weights = (
        entry("w_u", num_field(0.0, 1e6)),
        entry("w_d", num_field(0.0, 1e6)),
        entry("w_r", num_field(0.0, 1e6)),
    )
        .prop_map(|(a, b, c)| object(vec![a, b, c]));
    let ranges = (
        entry("flexion_deg", pair(60.0)),
        entry("lateral_bending_deg", pair(40.0)),
        entry("axial_rotation_deg", pair(40.0)),
    )
        .prop_map(|(a, b, c)| object(vec![a, b, c]));
    let fdat = (
        entry("tau", num_field(0.0, 10.0)),
        entry("w_u", num_field(0.0, 1e6)),
        entry("w_r", num_field(0.0, 1e6)),
    )
        .prop_map(|(a, b, c)| object(vec![a, b, c]));
    let max_steps = prop_oneof![
        (0i64..200_000).prop_map(|n| json!(n)),
        Just(json!(-1)),
        Just(json!(1.5)),
        Just(json!(u64::MAX)),
    ];
    (
        (
            entry("max_steps", max_steps),
            entry(
                "terminate_on_success",
                prop_oneof![Just(json!(true)), Just(json!(1))],
            ),
            entry("success_threshold_deg", num_field(0.0, 180.0)),
            entry("success_threshold_m", num_field(0.0, 1.0)),
            entry("bonus", num_field(-1e6, 1e6)),
            entry("weights", weights),
            entry("delta_t", num_field(0.0, 1000.0)),
        ),
        (
            entry("target_range", ranges),
            entry("target_half_extent_m", num_field(0.0, 0.3)),
            entry(
                "observation",
                prop::sample::select(vec![json!("paper"), json!("full"), json!("all")]),
            ),
            entry(
                "action",
                prop::sample::select(vec![json!("muscles"), json!("groups"), json!(0)]),
            ),
            entry("force_scale", num_field(0.0, 10.0)),
            entry("fdat", fdat),
            entry("unknown_key", Just(json!(1))),
        ),
        (
            entry(
                "strength",
                prop::sample::select(vec![json!("paper"), json!("myotorso"), json!("half")]),
            ),
            entry(
                "target_sampling",
                prop::sample::select(vec![json!("holdable"), json!("uniform"), json!(true)]),
            ),
            entry("hold_max_activation", num_field(0.0, 1.0)),
            entry(
                "tracking_scale",
                prop::sample::select(vec![json!("degrees"), json!("literal"), json!("rad")]),
            ),
            entry(
                "tracking_penalty",
                prop::sample::select(vec![
                    json!("squared"),
                    json!("linear"),
                    json!("log"),
                    json!("abs"),
                ]),
            ),
        ),
    )
        .prop_map(|(a, b, c)| {
            object(vec![
                a.0, a.1, a.2, a.3, a.4, a.5, a.6, b.0, b.1, b.2, b.3, b.4, b.5, b.6, c.0, c.1,
                c.2, c.3, c.4,
            ])
        })
}

/// The documented ranges (openapi.yaml `EnvConfig`), written independently of `validate`.
fn expected_valid(c: &Value) -> bool {
    let get = |k: &str| c.get(k);
    let num = |k: &str, ok: &dyn Fn(f64) -> bool| absent_or(get(k), |v| in_range(v, ok));
    let sub_num = |o: &str, k: &str, ok: &dyn Fn(f64) -> bool| {
        absent_or(get(o).and_then(|o| o.get(k)), |v| in_range(v, ok))
    };
    let weight = |x: f64| (0.0..=1e6).contains(&x);
    get("unknown_key").is_none()
        && absent_or(get("max_steps"), |v| {
            v.as_u64().is_some_and(|n| (1..=100_000).contains(&n))
        })
        && absent_or(get("terminate_on_success"), Value::is_boolean)
        && num("success_threshold_deg", &|x| (0.0..=180.0).contains(&x))
        && num("success_threshold_m", &|x| (0.0..=1.0).contains(&x))
        && num("bonus", &|x| x.abs() <= 1e6)
        && sub_num("weights", "w_u", &weight)
        && sub_num("weights", "w_d", &weight)
        && sub_num("weights", "w_r", &weight)
        && num("delta_t", &|x| x > 0.0 && x <= 1000.0)
        && absent_or(get("target_range"), |r| {
            absent_or(r.get("flexion_deg"), |v| pair_ok(v, 60.0))
                && absent_or(r.get("lateral_bending_deg"), |v| pair_ok(v, 40.0))
                && absent_or(r.get("axial_rotation_deg"), |v| pair_ok(v, 40.0))
        })
        && num("target_half_extent_m", &|x| (0.0..=0.3).contains(&x))
        && absent_or(get("observation"), |v| v == "paper" || v == "full")
        && absent_or(get("action"), |v| v == "muscles" || v == "groups")
        && num("force_scale", &|x| x > 0.0 && x <= 10.0)
        && absent_or(get("strength"), |v| v == "paper" || v == "myotorso")
        && absent_or(get("target_sampling"), |v| {
            v == "holdable" || v == "uniform"
        })
        && num("hold_max_activation", &|x| x > 0.0 && x <= 1.0)
        && absent_or(get("tracking_scale"), |v| v == "degrees" || v == "literal")
        && absent_or(get("tracking_penalty"), |v| {
            v == "squared" || v == "linear" || v == "log"
        })
        && sub_num("fdat", "tau", &|x| x > 0.0 && x <= 10.0)
        && absent_or(get("fdat"), |f| {
            ["w_u", "w_r"]
                .iter()
                .all(|k| absent_or(f.get(*k), |v| v.is_null() || in_range(v, weight)))
        })
}

/// Deterministic actions in [-0.2, 1.2] (some clipped).
fn actions(seed: u64, n: usize, steps: usize) -> Vec<Vec<f64>> {
    let mut x = seed | 1;
    (0..steps)
        .map(|_| {
            (0..n)
                .map(|_| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (x >> 11) as f64 / (1u64 << 53) as f64 * 1.4 - 0.2
                })
                .collect()
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn config_accepts_exactly_the_documented_ranges(c in config_json()) {
        let got = EnvConfig::from_json(&c);
        let want = expected_valid(&c);
        prop_assert_eq!(got.is_ok(), want, "{} -> {:?}", c, got);
        if let Err(e) = got {
            prop_assert!(e.field.starts_with("config"), "{}", e.field);
        }
    }

    #[test]
    fn config_decoding_never_panics_on_any_json(text in "\\PC{0,64}") {
        if let Ok(v) = serde_json::from_str::<Value>(&text) {
            let _ = EnvConfig::from_json(&v);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn reward_is_the_formula_on_the_reported_terms(
        seed in any::<u64>(),
        w_u in 0.0f64..10.0,
        w_d in 0.0f64..1.0,
        w_r in 0.0f64..1.0,
        bonus in -5.0f64..5.0,
        delta_t in 0.01f64..10.0,
        threshold in 0.0f64..0.2,
    ) {
        let cfg = EnvConfig::from_json(&json!({
            "max_steps": 40, "terminate_on_success": false, "bonus": bonus,
            "weights": {"w_u": w_u, "w_d": w_d, "w_r": w_r}, "delta_t": delta_t,
            "success_threshold_m": threshold,
        }))
        .expect("valid");
        let model = builtin::load("point2point").expect("model");
        let mut env = Env::new(model, cfg, Some(seed)).expect("env");
        let mut prev = vec![0.0; env.action_space().len()];
        for a in actions(seed, env.action_space().len(), 20) {
            let t = env.step(&a).expect("step");
            let i = &t.info;
            let clipped: Vec<f64> = a.iter().map(|x| x.clamp(0.0, 1.0)).collect();
            prop_assert_eq!(i.clipped, a.iter().filter(|x| !(0.0..=1.0).contains(*x)).count());
            let phi_r = clipped.iter().map(|x| x * x).sum::<f64>() / 2.0;
            let phi_d = clipped.iter().zip(&prev).map(|(x, p)| (x - p) * (x - p)).sum::<f64>() / 2.0;
            prop_assert!((i.phi_r - phi_r).abs() <= 1e-12 * phi_r.max(1.0));
            prop_assert!((i.phi_d - phi_d).abs() <= 1e-12 * phi_d.max(1.0));
            prop_assert_eq!(i.unit, sim::env::DistanceUnit::Metres, "point2point reports metres");
            let d = i.distance;
            prop_assert!((i.phi_u - d * d / (2.0 * delta_t)).abs() <= 1e-12 * i.phi_u.max(1e-12));
            prop_assert_eq!(i.success, !i.diverged() && d < threshold);
            prop_assert_eq!(i.bonus, if i.success { bonus } else { 0.0 });
            let want = if i.diverged() {
                0.0
            } else {
                i.bonus - w_u * i.phi_u - w_d * i.phi_d - w_r * i.phi_r
            };
            prop_assert_eq!(t.reward.to_bits(), want.to_bits(), "reward {} vs {}", t.reward, want);
            prev = clipped;
        }
    }

    #[test]
    fn observations_stay_inside_the_space_for_any_actions(
        seed in any::<u64>(),
        full in any::<bool>(),
        scale in prop_oneof![Just(1.0), Just(1e3), Just(1e300)],
    ) {
        let mode = if full { "full" } else { "paper" };
        let cfg = EnvConfig::from_json(&json!({"observation": mode, "max_steps": 30})).expect("valid");
        prop_assert_eq!(cfg.observation, if full { ObservationMode::Full } else { ObservationMode::Paper });
        let model = builtin::load("point2point").expect("model");
        let mut env = Env::new(model, cfg, Some(seed)).expect("env");
        let space = env.observation_space().clone();
        let inside = |o: &[f32]| {
            o.len() == space.len()
                && o.iter()
                    .zip(space.low.iter().zip(&space.high))
                    .all(|(x, (lo, hi))| x.is_finite() && lo <= x && x <= hi)
        };
        let (o, _) = env.reset(Some(seed), None).expect("reset");
        prop_assert!(inside(&o), "{:?}", o);
        for a in actions(seed, env.action_space().len(), 60) {
            let a: Vec<f64> = a.iter().map(|x| x * scale).collect();
            let t = env.step(&a).expect("finite actions are accepted");
            prop_assert!(inside(&t.observation), "{:?}", t.observation);
            prop_assert!(t.reward.is_finite());
            if t.terminated || t.truncated {
                let (o, _) = env.reset(None, None).expect("reset");
                prop_assert!(inside(&o));
            }
        }
    }
}
