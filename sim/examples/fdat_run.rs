//! FDAT driving the spine to seeded random targets for 100 steps; prints, per target, the distance
//! over time and whether the target can be held at all (`sim::statics`), then a summary: final
//! errors on the holdable targets, error_t = E||e_t - e_{t-1}|| and error_e = E||e_t||.
//!
//! `cargo run --release -p artisynth-sim --example fdat_run -- [TAU [W_D [W_R [FORCE_SCALE]]]]`
//! (defaults: the config's; `SEEDS=N` targets, default 20, from seed `SEED0` (default 0; the
//! evaluation's 60 trials are `SEED0=1000000 SEEDS=60`); `APPROACH=T` sets `fdat.approach_time`
//! (0: none); `DELTA_T=S` the reward's (and FDAT's) Delta_t; `QUIET=1` for the summary only). The
//! summary also gives the worst trial's second-half mean and standard deviation of the distance
//! (samples 51-100: the paper's error_c and error_s, docs/results.md).
use sim::env::spine::SpineTask;
use sim::env::{Env, EnvConfig, Target};

fn main() {
    let arg = |i: usize| {
        std::env::args()
            .nth(i)
            .map(|s| s.parse::<f64>().expect("arguments are numbers"))
    };
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        ..EnvConfig::default()
    };
    if let Some(tau) = arg(1) {
        cfg.fdat.tau = tau;
    }
    cfg.fdat.w_d = arg(2);
    cfg.fdat.w_r = arg(3);
    if let Some(fs) = arg(4) {
        cfg.force_scale = fs;
    }
    if let Some(t) = std::env::var("APPROACH").ok().and_then(|s| s.parse().ok()) {
        cfg.fdat.approach_time = t;
    }
    if let Some(t) = std::env::var("DELTA_T").ok().and_then(|s| s.parse().ok()) {
        cfg.delta_t = t;
    }
    let nseeds: u64 = std::env::var("SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let seed0: u64 = std::env::var("SEED0")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let quiet = std::env::var("QUIET").is_ok();
    let (mut worst_c, mut worst_s, mut sum_c) = ((0.0f64, 0u64), (0.0f64, 0u64), 0.0);
    let mut env = Env::new(model, cfg, Some(0)).expect("env");
    let scaled = env.model().clone();
    let mut statics = SpineTask::new(&scaled).expect("spine");
    let (mut held_finals, mut dt, mut de, mut times) = (vec![], vec![], vec![], vec![]);
    for seed in seed0..seed0 + nseeds {
        let (_, info) = env.reset(Some(seed), None).expect("reset");
        let Target::Spine(target) = info.target else {
            unreachable!("spine model")
        };
        statics.set_target(&scaled, target);
        let residual = sim::statics::hold(&scaled, &statics.target_posture(&scaled))
            .expect("QP")
            .residual_norm;
        let mut line = format!("seed {seed:2} flexion {:7.2}: ", target.flexion_deg);
        let mut prev = vec![0.0; scaled.num_muscles()];
        let mut last = f64::NAN;
        let mut half = Vec::with_capacity(50);
        for k in 1..=100 {
            let (t, r) = env.step_fdat().expect("fdat");
            times.push(r.solve_time_us);
            let e = &r.excitation;
            dt.push(
                e.iter()
                    .zip(&prev)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt(),
            );
            de.push(e.iter().map(|a| a * a).sum::<f64>().sqrt());
            prev.clone_from(e);
            last = t.info.distance;
            if k > 50 {
                half.push(last);
            }
            if [1, 5, 10, 20, 50, 100].contains(&k) {
                line += &format!("{k}:{last:.4} ");
            }
        }
        let c = half.iter().sum::<f64>() / half.len() as f64;
        let sd = (half.iter().map(|d| (d - c) * (d - c)).sum::<f64>() / half.len() as f64).sqrt();
        sum_c += c;
        if c > worst_c.0 {
            worst_c = (c, seed);
        }
        if sd > worst_s.0 {
            worst_s = (sd, seed);
        }
        line += &format!("| half {c:.5} sd {sd:.5} ");
        let held = residual <= sim::statics::HOLD_TOLERANCE;
        if held {
            held_finals.push(last);
        }
        if !quiet {
            println!(
                "{line}| {}",
                if held {
                    "holdable".to_string()
                } else {
                    format!("cannot be held (residual {residual:.2} N m)")
                }
            );
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    held_finals.sort_by(|a, b| a.total_cmp(b));
    times.sort_by(|a, b| a.total_cmp(b));
    let n = held_finals.len();
    println!(
        "holdable {n}/{nseeds}: {} under 0.01 deg, median {:.5}, worst {:.5} deg | error_t {:.3} error_e {:.3} | median solve {:.0} us",
        held_finals.iter().filter(|d| **d < 0.01).count(),
        held_finals.get(n / 2).copied().unwrap_or(f64::NAN),
        held_finals.last().copied().unwrap_or(f64::NAN),
        mean(&dt),
        mean(&de),
        times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
    );
    println!(
        "second half: mean error_c {:.5}, worst {:.5} (seed {}), worst error_s {:.5} (seed {}) deg",
        sum_c / nseeds.max(1) as f64,
        worst_c.0,
        worst_c.1,
        worst_s.0,
        worst_s.1
    );
}
