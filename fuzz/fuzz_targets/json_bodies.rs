//! The JSON request bodies, through the decoders the handlers use, and then the validation the
//! registry does with what decodes (on point2point environments of a small registry, reset
//! before each input so a crash reproduces). The first byte picks the route; the rest is the
//! body. Any panic (even one the registry would catch) is a crash here.
#![no_main]

use std::sync::{Arc, OnceLock};

use artisynth_server::auth::Caller;
use artisynth_server::codec::json;
use artisynth_server::registry::{Registry, Slot, TaskKind};
use artisynth_server::routes::batch::{decode_step_body, BatchResetRequest};
use artisynth_server::routes::envs::{CreateRequest, ResetRequest, StepCommand, StepRequest};
use http::{header, HeaderMap, HeaderValue};
use libfuzzer_sys::fuzz_target;
use sim::env::{EnvConfig, SetState};

/// Ids 1..=3: point2point environments.
fn registry() -> &'static Registry {
    static REG: OnceLock<Registry> = OnceLock::new();
    REG.get_or_init(|| {
        let reg = Registry::new(8, None);
        for seed in 0..3 {
            reg.create("point2point", Some(seed), None).expect("create");
        }
        reg
    })
}

/// The slot of a live id.
fn slot(id: u64) -> Arc<Slot> {
    registry().get(id).expect("live")
}

fn status_ok(e: &artisynth_server::ApiError) {
    assert!(
        matches!(e.status().as_u16(), 400 | 404 | 415 | 422),
        "unexpected {e:?}"
    );
}

fuzz_target!(|data: &[u8]| {
    let Some((&route, body)) = data.split_first() else {
        return;
    };
    let reg = registry();
    for id in 1..=3 {
        reg.reset(&slot(id), Some(0), None).expect("reset");
    }
    match route % 6 {
        0 => match json::parse::<CreateRequest>(body) {
            Ok(c) => {
                if let Some(cfg) = &c.config {
                    if let Err(e) = EnvConfig::from_json(cfg) {
                        assert!(e.field.starts_with("config"));
                    }
                }
            }
            Err(e) => status_ok(&e),
        },
        1 => match json::parse::<ResetRequest>(body) {
            Ok(r) => {
                let target = r.options.and_then(|o| o.target);
                if let Some(t) = &target {
                    for kind in [TaskKind::Spine, TaskKind::Point] {
                        if let Err(e) = json::parse_target(kind, t) {
                            status_ok(&e);
                        }
                    }
                }
                let s = slot(1);
                let parsed = target.map(|t| json::parse_target(s.kind, &t)).transpose();
                if let Err(e) = parsed.and_then(|t| reg.reset(&s, r.seed, t)) {
                    status_ok(&e);
                }
            }
            Err(e) => status_ok(&e),
        },
        2 => match json::parse::<StepRequest>(body).and_then(|r| r.command()) {
            Ok(StepCommand::Action(a)) => {
                if let Err(e) = reg.step(&slot(2), &a) {
                    status_ok(&e);
                }
            }
            Ok(StepCommand::Fdat) => {}
            Err(e) => status_ok(&e),
        },
        3 => match json::parse::<SetState>(body) {
            Ok(s) => {
                if let Err(e) = reg.set_state(&slot(3), &s) {
                    status_ok(&e);
                }
                reg.step(&slot(3), &[0.5; 6]).expect("a valid state steps");
            }
            Err(e) => status_ok(&e),
        },
        4 => {
            let mut headers = HeaderMap::new();
            headers.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            );
            match decode_step_body(&headers, body) {
                Ok((ids, actions, autoreset)) => {
                    if let Err(e) = reg.batch_step(Caller::ANONYMOUS, &ids, &actions, autoreset) {
                        status_ok(&e);
                    }
                }
                Err(e) => status_ok(&e),
            }
        }
        _ => match json::parse::<BatchResetRequest>(body) {
            Ok(r) => {
                if let Err(e) = reg.batch_reset(Caller::ANONYMOUS, &r.ids, r.seeds.as_deref()) {
                    status_ok(&e);
                }
            }
            Err(e) => status_ok(&e),
        },
    }
});
