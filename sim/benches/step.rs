//! One 10 ms `lumbar-spine` step (and its stages), at rest and in motion.

use criterion::{criterion_group, criterion_main, Criterion};
use sim::{Data, SimParams};

fn bench_step(c: &mut Criterion) {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let params = SimParams::with_timestep(model.timestep);
    let e: Vec<f64> = (0..model.num_muscles())
        .map(|m| 0.02 + 0.01 * ((m % 5) as f64))
        .collect();
    let mut data = Data::new(&model);
    c.bench_function("lumbar_spine_step_10ms", |b| {
        b.iter(|| {
            if data.steps >= 200 {
                data.reset(&model);
            }
            sim::step(&model, &params, &mut data, &e).expect("step")
        })
    });
    let mut data = Data::new(&model);
    c.bench_function("lumbar_spine_forward", |b| {
        b.iter(|| sim::forward(&model, &mut data))
    });
    let p2p = sim::model::builtin::load("point2point").expect("model");
    let p2p_params = SimParams::with_timestep(p2p.timestep);
    let mut d2 = Data::new(&p2p);
    let e2 = vec![0.1; p2p.num_muscles()];
    c.bench_function("point2point_step_10ms", |b| {
        b.iter(|| {
            if d2.steps >= 200 {
                d2.reset(&p2p);
            }
            sim::step(&p2p, &p2p_params, &mut d2, &e2).expect("step")
        })
    });
}

/// One FDAT solve (linearization and QP) for the spine, from states along an FDAT trajectory.
fn bench_fdat(c: &mut Criterion) {
    use sim::env::{Env, EnvConfig};
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        ..EnvConfig::default()
    };
    // States along FDAT trajectories to three targets, each with its warm start from the
    // previous step, as in a real run.
    let mut states = Vec::new();
    for seed in 0..3 {
        let mut env = Env::new(model.clone(), cfg.clone(), Some(seed)).expect("env");
        env.reset(Some(seed), None).expect("reset");
        for k in 0..60 {
            env.step_fdat().expect("fdat");
            if k % 3 == 0 {
                states.push(env.clone());
            }
        }
    }
    let mut i = 0;
    c.bench_function("lumbar_spine_fdat_track", |b| {
        b.iter_batched(
            || {
                i = (i + 1) % states.len();
                states[i].clone()
            },
            |mut env| env.track().expect("fdat"),
            criterion::BatchSize::SmallInput,
        )
    });
}

/// One environment reset with the server's defaults (a holdable target drawn: every draw is
/// checked with a hold of the target posture, `sim::statics`), and the same with the original
/// code's uniform draw, whose reset still reports whether the target can be held.
fn bench_reset(c: &mut Criterion) {
    use sim::env::{Env, EnvConfig, TargetSampling};
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    for (name, sampling) in [
        ("lumbar_spine_env_reset_holdable", TargetSampling::Holdable),
        ("lumbar_spine_env_reset_uniform", TargetSampling::Uniform),
    ] {
        let cfg = EnvConfig {
            target_sampling: sampling,
            ..EnvConfig::default()
        };
        let mut env = Env::new(model.clone(), cfg, Some(0)).expect("env");
        let mut seed = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                seed += 1;
                env.reset(Some(seed), None).expect("reset")
            })
        });
    }
    // The default draw again, as a server makes it: the draw made ahead (`Env::prepare_reset`,
    // between requests) and the reset that takes it, timed apart (the stream going on).
    let mut env = Env::new(model.clone(), EnvConfig::default(), Some(0)).expect("env");
    c.bench_function("lumbar_spine_env_prepare_reset", |b| {
        b.iter_batched_ref(
            || env.clone(),
            |env| env.prepare_reset(),
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("lumbar_spine_env_reset_prepared", |b| {
        b.iter_batched_ref(
            || {
                env.reset(None, None).expect("reset");
                let mut ahead = env.clone();
                ahead.prepare_reset();
                ahead
            },
            |ahead| ahead.reset(None, None).expect("reset"),
            criterion::BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench_step, bench_fdat, bench_reset);
criterion_main!(benches);
