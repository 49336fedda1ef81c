//! Env-steps per second of N default `lumbar-spine` environments stepped in turn, as the server
//! steps a batch but without HTTP: on T threads (each taking a contiguous share of the
//! environments), random actions, an environment reset (its stream going on) when its episode
//! ends. Comparing N = 1 with N = 64 on one thread shows what stepping each environment out of
//! cache costs (docs/benchmarks-history.md).
//!
//! `cargo run --release -p artisynth-sim --example envs_in_turn -- N THREADS ROUNDS [deferred]`
//! (each environment is stepped ROUNDS times after three warm-up rounds). With `deferred` the
//! environments step as a server's batch does (`Env::step_deferred`, each step doing the one
//! before's muscle stage in the thread's scratch), without the server's work between batches.
use sim::env::{Env, EnvConfig};

/// Step every environment of `envs` once per round, `rounds` times; the env-steps taken.
fn step_in_turn(envs: &mut [Env], rounds: usize, stream: u64, deferred: bool) -> usize {
    let Some(first) = envs.first() else {
        return 0;
    };
    let mut action = vec![0.0; first.action_space().len()];
    // xorshift64: actions in [0, 1) that cost nothing to draw.
    let mut x = stream.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut steps = 0;
    for _ in 0..rounds {
        for env in envs.iter_mut() {
            for v in action.iter_mut() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                *v = (x >> 11) as f64 / (1u64 << 53) as f64;
            }
            let t = if deferred {
                env.step_deferred(&action)
            } else {
                env.step(&action)
            };
            let t = t.expect("step");
            if t.terminated || t.truncated {
                env.reset(None, None).expect("reset");
            }
            steps += 1;
        }
    }
    steps
}

fn arg(args: &[String], i: usize, name: &str) -> usize {
    args.get(i)
        .and_then(|v| v.parse().ok())
        .filter(|&v| v > 0)
        .unwrap_or_else(|| {
            eprintln!("usage: envs_in_turn N THREADS ROUNDS ({name}: a positive integer)");
            std::process::exit(2)
        })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n = arg(&args, 1, "N");
    let threads = arg(&args, 2, "THREADS");
    let rounds = arg(&args, 3, "ROUNDS");
    let deferred = match args.get(4).map(String::as_str) {
        None => false,
        Some("deferred") => true,
        Some(other) => {
            eprintln!("usage: envs_in_turn N THREADS ROUNDS [deferred] (not {other:?})");
            std::process::exit(2)
        }
    };
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut envs: Vec<Env> = (0..n)
        .map(|i| Env::new(model.clone(), EnvConfig::default(), Some(i as u64)).expect("env"))
        .collect();
    step_in_turn(&mut envs, 3, 1, deferred);
    let per_thread = n.div_ceil(threads);
    let start = std::time::Instant::now();
    let steps: usize = std::thread::scope(|s| {
        let handles: Vec<_> = envs
            .chunks_mut(per_thread)
            .enumerate()
            .map(|(i, share)| s.spawn(move || step_in_turn(share, rounds, 2 + i as u64, deferred)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("thread")).sum()
    });
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "N = {n}, {threads} thread(s){}: {:.0} env-steps/s, {:.1} us per env-step",
        if deferred { ", deferred" } else { "" },
        steps as f64 / seconds,
        seconds * 1e6 / steps as f64
    );
}
