//! Property tests of the request decoders and the batch validation: round trips of the binary
//! format, no panic on arbitrary input, and the batch errors (lengths, duplicates, unknown ids)
//! exactly as specified.

use std::collections::HashSet;

use artisynth_server::auth::Caller;
use artisynth_server::codec::binary::{
    decode_response, decode_step, encode_reset_response, encode_step_request, encode_step_response,
    INFO_FIELDS,
};
use artisynth_server::codec::json;
use artisynth_server::codec::Actions;
use artisynth_server::registry::{BatchItem, Registry};
use artisynth_server::routes::batch::{decode_step_body, BatchResetRequest, BatchStepRequest};
use artisynth_server::routes::envs::{CreateRequest, ResetRequest, StepRequest};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use proptest::prelude::*;
use sim::env::{DistanceUnit, Fault, ResetInfo, SetState, StepInfo, Target, Transition};

fn headers(content_type: Option<&'static str>) -> HeaderMap {
    let mut h = HeaderMap::new();
    if let Some(ct) = content_type {
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ct));
    }
    h
}

fn step_info(v: &[f64], flags: (bool, bool), step: u32, clipped: usize) -> StepInfo {
    StepInfo {
        distance: v[0],
        unit: DistanceUnit::Metres,
        phi_u: v[1],
        phi_d: v[2],
        phi_r: v[3],
        bonus: v[4],
        success: flags.0,
        step,
        time: v[5],
        clipped,
        fault: flags.1.then_some(Fault::Internal),
    }
}

fn reset_info(d: f64) -> ResetInfo {
    ResetInfo {
        seed: Some(1),
        target: Target::Point {
            position: [0.0, 0.1, 0.2],
        },
        distance: d,
        unit: DistanceUnit::Metres,
        holdable: None,
    }
}

fn finite() -> impl Strategy<Value = f64> {
    -1e6f64..1e6
}

/// One batch row: observation, reward, flags, info values, autoreset data.
type RowSpec = (
    Vec<f32>,
    f64,
    (bool, bool),
    Vec<f64>,
    (bool, bool),
    u32,
    u8,
    Option<(Vec<f32>, f64)>,
);

fn row(k: usize) -> impl Strategy<Value = RowSpec> {
    (
        prop::collection::vec(any::<f32>().prop_filter("finite", |x| x.is_finite()), k),
        finite(),
        (any::<bool>(), any::<bool>()),
        prop::collection::vec(finite(), 6),
        (any::<bool>(), any::<bool>()),
        0u32..1000,
        0u8..7,
        prop::option::of((
            prop::collection::vec(any::<f32>().prop_filter("finite", |x| x.is_finite()), k),
            finite(),
        )),
    )
}

fn item(r: &RowSpec) -> BatchItem {
    let (obs, reward, (term, trunc), info, flags, step, clipped, reset) = r;
    BatchItem {
        transition: Transition {
            observation: obs.clone(),
            reward: *reward,
            terminated: *term,
            truncated: *trunc,
            info: step_info(info, *flags, *step, *clipped as usize),
        },
        reset: reset.as_ref().map(|(o, d)| (o.clone(), reset_info(*d))),
    }
}

fn info_row(i: &StepInfo) -> Vec<f64> {
    let b = |x: bool| if x { 1.0 } else { 0.0 };
    vec![
        i.distance,
        i.phi_u,
        i.phi_d,
        i.phi_r,
        i.bonus,
        b(i.success),
        i.step as f64,
        i.time,
        i.clipped as f64,
        b(i.diverged()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn binary_step_requests_round_trip(
        ids in prop::collection::vec(any::<u64>(), 0..40),
        dim in 0usize..12,
        seed in any::<u64>(),
        autoreset in any::<bool>(),
    ) {
        // Any f32 bit pattern travels unchanged (the server rejects non-finite ones later).
        let mut x = seed;
        let actions: Vec<f32> = (0..ids.len() * dim)
            .map(|_| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                f32::from_bits((x >> 32) as u32)
            })
            .collect();
        let body = encode_step_request(&ids, &actions, dim, autoreset);
        prop_assert_eq!(body.len(), 16 + 8 * ids.len() + 4 * actions.len());
        let r = decode_step(&body).expect("a valid encoding decodes");
        prop_assert_eq!(&r.ids, &ids);
        prop_assert_eq!(r.autoreset, autoreset);
        prop_assert_eq!(r.actions.len(), ids.len());
        for i in 0..ids.len() {
            for (got, want) in r.actions.row(i).iter().zip(&actions[i * dim..(i + 1) * dim]) {
                // Exact, except that a NaN's payload may change (it is rejected later anyway).
                if want.is_nan() {
                    prop_assert!(got.is_nan());
                } else {
                    prop_assert_eq!((*got as f32).to_bits(), want.to_bits());
                }
            }
        }
        // The same bytes through the handler's decoder.
        let (ids2, actions2, autoreset2) =
            decode_step_body(&headers(Some("application/x-artisynth-batch")), &body).expect("decodes");
        prop_assert_eq!(actions2.len(), ids.len());
        prop_assert_eq!(ids2, ids);
        prop_assert_eq!(autoreset2, autoreset);
    }

    #[test]
    fn binary_step_decoding_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let _ = decode_step(&bytes);
        let _ = decode_response(&bytes);
    }

    #[test]
    fn mutated_valid_requests_are_errors_or_well_formed(
        n in 0usize..6,
        dim in 0usize..6,
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
        cut in any::<prop::sample::Index>(),
    ) {
        let ids: Vec<u64> = (1..=n as u64).collect();
        let body = encode_step_request(&ids, &vec![0.5; n * dim], dim, false).to_vec();
        let mut m = body.clone();
        let i = at.index(m.len());
        m[i] = byte;
        if let Ok(r) = decode_step(&m) {
            // A mutation decoded: the header must describe exactly this body.
            let Actions::Flat { data, .. } = &r.actions else {
                return Err(TestCaseError::fail("binary actions are flat"));
            };
            prop_assert_eq!(16 + 8 * r.ids.len() + 4 * data.len(), m.len());
        }
        let c = cut.index(body.len());
        prop_assert!(decode_step(&body[..c]).is_err(), "every strict prefix is an error");
    }

    #[test]
    fn binary_responses_round_trip(
        (k, specs) in (0usize..8).prop_flat_map(|k| (Just(k), prop::collection::vec(row(k), 0..12))),
    ) {
        let rows = specs.len();
        let items: Vec<BatchItem> = specs.iter().map(item).collect();
        let body = encode_step_response(&items).expect("one observation size");
        let h = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
        prop_assert_eq!((8 + h) % 8, 0, "the arrays start 8-byte aligned");
        let d = decode_response(&body).expect("decodes");
        prop_assert_eq!(d.n, rows);
        prop_assert_eq!(d.obs_dim, if rows == 0 { 0 } else { k });
        prop_assert_eq!(&d.info_fields, &INFO_FIELDS.map(String::from).to_vec());
        let finals: Vec<usize> = (0..rows).filter(|i| items[*i].reset.is_some()).collect();
        prop_assert_eq!(&d.finals, &finals);
        let f = INFO_FIELDS.len();
        for (i, it) in items.iter().enumerate() {
            let t = &it.transition;
            prop_assert_eq!(&d.observations[i * k..(i + 1) * k], it.observation());
            prop_assert_eq!(d.rewards[i].to_bits(), t.reward.to_bits());
            prop_assert_eq!(d.terminated[i], t.terminated);
            prop_assert_eq!(d.truncated[i], t.truncated);
            let want = match &it.reset {
                None => info_row(&t.info),
                Some((_, ri)) => {
                    let mut r = vec![0.0; f];
                    r[0] = ri.distance;
                    r
                }
            };
            prop_assert_eq!(&d.infos[i * f..(i + 1) * f], &want[..]);
        }
        for (j, i) in finals.iter().enumerate() {
            let t = &items[*i].transition;
            prop_assert_eq!(&d.final_observations[j * k..(j + 1) * k], &t.observation[..]);
            prop_assert_eq!(&d.final_infos[j * f..(j + 1) * f], &info_row(&t.info)[..]);
        }
        // Reset responses too.
        let resets: Vec<(Vec<f32>, ResetInfo)> =
            items.iter().map(|it| (it.observation().to_vec(), reset_info(1.5))).collect();
        let d = decode_response(&encode_reset_response(&resets).expect("encodes")).expect("decodes");
        prop_assert_eq!(d.n, rows);
        prop_assert!(d.finals.is_empty());
    }

    #[test]
    fn json_request_decoders_never_panic(text in "\\PC{0,80}", bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        for input in [text.as_bytes(), &bytes[..]] {
            check_json_decoders(input)?;
        }
    }

    #[test]
    fn json_request_decoders_never_panic_on_near_valid_documents(
        doc in json_document(),
    ) {
        check_json_decoders(doc.as_bytes())?;
    }
}

/// Every JSON body decoder a handler uses: an error is always 400, 415 or 422.
fn check_json_decoders(input: &[u8]) -> Result<(), TestCaseError> {
    let ok = |s: StatusCode| {
        matches!(
            s,
            StatusCode::BAD_REQUEST
                | StatusCode::UNPROCESSABLE_ENTITY
                | StatusCode::UNSUPPORTED_MEDIA_TYPE
        )
    };
    macro_rules! check {
        ($t:ty) => {
            if let Err(e) = json::parse::<$t>(input) {
                prop_assert!(ok(e.status()), "{}: {:?}", stringify!($t), e);
            }
        };
    }
    check!(CreateRequest);
    check!(ResetRequest);
    check!(SetState);
    check!(BatchStepRequest);
    check!(BatchResetRequest);
    if let Ok(r) = json::parse::<StepRequest>(input) {
        if let Err(e) = r.command() {
            prop_assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
        }
    }
    for ct in [
        None,
        Some("application/json"),
        Some("application/x-artisynth-batch"),
        Some("text/plain"),
    ] {
        if let Err(e) = decode_step_body(&headers(ct), input) {
            prop_assert!(ok(e.status()), "{:?}", e);
        }
    }
    if let Ok(c) = json::parse::<CreateRequest>(input) {
        if let Some(cfg) = &c.config {
            let _ = sim::env::EnvConfig::from_json(cfg);
        }
    }
    if let Ok(r) = json::parse::<ResetRequest>(input) {
        if let Some(t) = r.options.and_then(|o| o.target) {
            for kind in [
                artisynth_server::registry::TaskKind::Spine,
                artisynth_server::registry::TaskKind::Point,
            ] {
                if let Err(e) = json::parse_target(kind, &t) {
                    prop_assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
                }
            }
        }
    }
    Ok(())
}

/// JSON documents built from the request vocabulary (keys, nested arrays, odd numbers), so the
/// decoders see many well-formed but wrong bodies.
fn json_document() -> impl Strategy<Value = String> {
    let key = prop::sample::select(vec![
        "model",
        "seed",
        "config",
        "options",
        "target",
        "action",
        "controller",
        "ids",
        "actions",
        "autoreset",
        "seeds",
        "bodies",
        "activations",
        "name",
        "position",
        "orientation",
        "velocity",
        "angular_velocity",
        "max_steps",
        "weights",
        "w_u",
        "flexion_deg",
        "lateral_bending_deg",
        "axial_rotation_deg",
        "fdat",
        "extra",
    ]);
    let leaf = prop_oneof![
        Just("null".to_string()),
        Just("true".to_string()),
        Just("1e999".to_string()),
        Just("-1".to_string()),
        Just("18446744073709551616".to_string()),
        Just("\"fdat\"".to_string()),
        Just("\"point\"".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| v.to_string()),
    ];
    leaf.prop_recursive(4, 48, 6, move |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(|v| format!("[{}]", v.join(","))),
            prop::collection::vec((key.clone(), inner), 0..6).prop_map(|kv| {
                let body: Vec<String> = kv.iter().map(|(k, v)| format!("\"{k}\":{v}")).collect();
                format!("{{{}}}", body.join(","))
            }),
        ]
    })
}

/// What `batch_step` must answer for a request, in the order the checks are specified.
#[derive(Debug, PartialEq)]
enum Expect {
    Ok,
    LengthMismatch,
    Duplicate,
    Unknown,
    BadRow,
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn batch_validation_finds_every_input_error_before_stepping(
        picks in prop::collection::vec(0usize..6, 0..8),
        extra_rows in -1isize..2,
        bad_row in prop::option::of((any::<prop::sample::Index>(), 0usize..9)),
        binary in any::<bool>(),
    ) {
        let reg = Registry::new(16, None);
        // Ids 1..=4 exist; 5 and 6 never do.
        let live: Vec<u64> = (0..4)
            .map(|i| reg.create("point2point", Some(i), None).expect("create").id)
            .collect();
        let ids: Vec<u64> = picks.iter().map(|p| *p as u64 + 1).collect();
        let n_rows = (ids.len() as isize + extra_rows).max(0) as usize;
        let mut rows = vec![vec![0.25; 6]; n_rows];
        if let Some((at, len)) = &bad_row {
            if !rows.is_empty() {
                let i = at.index(rows.len());
                rows[i] = vec![0.25; *len];
            }
        }
        let expect = if n_rows != ids.len() {
            Expect::LengthMismatch
        } else if ids.len() != ids.iter().collect::<HashSet<_>>().len() {
            Expect::Duplicate
        } else if ids.iter().any(|id| !live.contains(id)) {
            Expect::Unknown
        } else if rows.iter().any(|r| r.len() != 6) {
            Expect::BadRow
        } else {
            Expect::Ok
        };
        // Binary batches have one row length: only the JSON form can mix lengths.
        let actions = if binary && rows.iter().all(|r| r.len() == 6) {
            Actions::Flat { data: rows.concat(), dim: 6, rows: n_rows }
        } else {
            Actions::Rows(rows)
        };
        let before: u64 = live.iter().map(|id| reg.summary(&reg.get(*id).expect("live")).total_steps).sum();
        let got = reg.batch_step(Caller::ANONYMOUS, &ids, &actions, false);
        match (&expect, &got) {
            (Expect::Ok, Ok(items)) => prop_assert_eq!(items.len(), ids.len()),
            (Expect::LengthMismatch | Expect::BadRow, Err(e)) => {
                prop_assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
                prop_assert_eq!(e.field(), Some("actions"));
            }
            (Expect::Duplicate, Err(e)) => {
                prop_assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
                prop_assert_eq!(e.field(), Some("ids"));
            }
            (Expect::Unknown, Err(e)) => {
                prop_assert_eq!(e.status(), StatusCode::NOT_FOUND);
                prop_assert_eq!(e.field(), Some("ids"));
            }
            (want, got) => prop_assert!(false, "expected {:?}, got {:?}", want, got.as_ref().map(|v| v.len())),
        }
        let after: u64 = live.iter().map(|id| reg.summary(&reg.get(*id).expect("live")).total_steps).sum();
        if expect != Expect::Ok {
            prop_assert_eq!(before, after, "nothing is stepped when the input is wrong");
        }
        // Batch resets: one seed per id, or 422 naming `seeds`.
        let seeds: Vec<Option<u64>> = vec![Some(1); n_rows];
        if let Err(e) = reg.batch_reset(Caller::ANONYMOUS, &ids, Some(&seeds)) {
            prop_assert!(matches!(e.status(), StatusCode::UNPROCESSABLE_ENTITY | StatusCode::NOT_FOUND));
            if n_rows != ids.len() {
                prop_assert_eq!(e.field(), Some("seeds"));
            }
        } else {
            prop_assert!(n_rows == ids.len() && !matches!(expect, Expect::Duplicate | Expect::Unknown));
        }
    }
}
