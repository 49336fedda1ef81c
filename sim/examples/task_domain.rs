//! The spine task's target domain, its cost and the tracking scale, measured:
//!
//! 1. the holdable flexion-extension set (every activation at most `hold_max_activation`, moment
//!    residual under `sim::statics::HOLD_TOLERANCE`) on a grid of `GRID` degrees (default 0.5)
//!    over the model's +-60 degrees, and how much of it the default range covers;
//! 2. the cost of a reset that draws a holdable target (mean over `RESETS` seeded resets);
//! 3. FDAT with the defaults on `SEEDS` drawn targets for 100 steps: the final distance, the worst
//!    distance over the second half;
//! 4. the reward's own optimum (the best static hold, `sim::statics::best_static_hold`) for those
//!    targets: its distance from the target.
//!
//! `cargo run --release -p artisynth-sim --example task_domain -- [STRENGTH [SCALE [DELTA_T]]]`
//! with STRENGTH `paper` (default) or `myotorso`, SCALE `degrees` (default) or `literal`; env
//! `SEEDS` (default 20), `RESETS` (default 200), `TAU` (FDAT's tau), `GRID` (part 1's spacing,
//! degrees), `MAX_ACTIVATION` (`hold_max_activation`), `SKIP` = comma list of parts (1-4) to skip.
use std::time::Instant;

use sim::env::spine::{SpineTarget, SpineTask, SHARE};
use sim::env::task::Task;
use sim::env::{Env, EnvConfig, Target};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut cfg = EnvConfig::default();
    if let Some(s) = args.get(1) {
        cfg.strength = serde_json::from_value(serde_json::json!(s)).expect("strength name");
    }
    if let Some(s) = args.get(2) {
        cfg.tracking_scale = serde_json::from_value(serde_json::json!(s)).expect("scale name");
    }
    if let Some(s) = args.get(3) {
        cfg.delta_t = s.parse().expect("delta_t");
    }
    if let Some(a) = std::env::var("MAX_ACTIVATION")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        cfg.hold_max_activation = a;
    }
    if let Some(tau) = std::env::var("TAU").ok().and_then(|s| s.parse().ok()) {
        cfg.fdat.tau = tau;
    }
    let env_n = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let skip = std::env::var("SKIP").unwrap_or_default();
    let skip = |p: &str| skip.split(',').any(|x| x == p);
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let env = Env::new(model.clone(), cfg.clone(), Some(0)).expect("env");
    let scaled = env.model().clone();
    let task = SpineTask::new(&scaled).expect("spine");
    let mut probe = sim::Data::new(&scaled);
    println!(
        "config: strength {:?}, scale {:?}, delta_t {}, range {:?}",
        cfg.strength, cfg.tracking_scale, cfg.delta_t, cfg.target_range.flexion_deg
    );

    if !skip("1") {
        let step: f64 = std::env::var("GRID")
            .ok()
            .and_then(|s| s.parse().ok())
            .filter(|s: &f64| *s > 0.0)
            .unwrap_or(0.5);
        let n = (120.0 / step).round() as i64;
        let grid: Vec<f64> = (0..=n)
            .map(|i| -60.0 + 120.0 * i as f64 / n as f64)
            .collect();
        let t0 = Instant::now();
        let held: Vec<bool> = grid
            .iter()
            .map(|f| {
                let t = Target::Spine(SpineTarget {
                    flexion_deg: *f,
                    ..Default::default()
                });
                task.holdable(&scaled, &t, cfg.hold_max_activation, &mut probe) == Some(true)
            })
            .collect();
        let per = t0.elapsed().as_secs_f64() * 1e3 / grid.len() as f64;
        let mut runs = Vec::new();
        let mut start = None;
        for (i, h) in held.iter().enumerate() {
            match (h, start) {
                (true, None) => start = Some(grid[i]),
                (false, Some(s)) => {
                    runs.push((s, grid[i - 1]));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            runs.push((s, grid[grid.len() - 1]));
        }
        let [lo, hi] = cfg.target_range.flexion_deg;
        let all = held.iter().filter(|h| **h).count();
        let inside = grid
            .iter()
            .zip(&held)
            .filter(|(f, h)| **h && **f >= lo && **f <= hi)
            .count();
        let range_pts = grid.iter().filter(|f| **f >= lo && **f <= hi).count();
        println!(
            "1. holdable flexion ({step} deg grid, max activation {}): {:?}; {inside} of {all} holdable grid points lie in the range [{lo}, {hi}] ({:.0} %), {inside} of its {range_pts} points are holdable ({:.0} %); {per:.2} ms per check",
            cfg.hold_max_activation,
            runs,
            100.0 * inside as f64 / all.max(1) as f64,
            100.0 * inside as f64 / range_pts.max(1) as f64,
        );
    }

    if !skip("2") {
        let n = env_n("RESETS", 200);
        let mut e = env.clone();
        let t0 = Instant::now();
        let mut unheld = 0;
        for seed in 0..n {
            let (_, info) = e.reset(Some(seed), None).expect("reset");
            if info.holdable != Some(true) {
                unheld += 1;
            }
        }
        println!(
            "2. reset: {:.2} ms per reset over {n} seeded resets ({unheld} not holdable)",
            t0.elapsed().as_secs_f64() * 1e3 / n as f64
        );
    }

    let seeds = env_n("SEEDS", 20);
    if !skip("3") {
        let mut e = Env::new(
            model.clone(),
            EnvConfig {
                max_steps: 100,
                terminate_on_success: false,
                ..cfg.clone()
            },
            Some(0),
        )
        .expect("env");
        let (mut worst_final, mut worst_half, mut worst_mean) = (0.0f64, 0.0f64, 0.0f64);
        for seed in 0..seeds {
            let (_, info) = e.reset(Some(seed), None).expect("reset");
            let mut d = Vec::new();
            for _ in 0..100 {
                let (t, _) = e.step_fdat().expect("FDAT");
                d.push(t.info.distance);
            }
            let half = d[50..].iter().cloned().fold(0.0, f64::max);
            let mean = d[50..].iter().sum::<f64>() / 50.0;
            worst_mean = worst_mean.max(mean);
            let Target::Spine(t) = info.target else {
                unreachable!()
            };
            println!(
                "3. seed {seed:2} flexion {:7.2} holdable {:?}: final {:.6} deg, worst second half {:.6} deg",
                t.flexion_deg, info.holdable, d[99], half
            );
            worst_final = worst_final.max(d[99]);
            worst_half = worst_half.max(half);
        }
        println!("3. FDAT: worst final {worst_final:.6} deg, worst second half {worst_half:.6} deg, worst second-half mean {worst_mean:.6} deg");
    }

    if !skip("4") {
        let mut e = env.clone();
        let w = cfg.weights;
        let k = match cfg.tracking_scale {
            sim::env::TrackingScale::Degrees => 180.0 / std::f64::consts::PI,
            sim::env::TrackingScale::Literal => 1.0,
        };
        let tracking = w.w_u * k * k / (2.0 * cfg.delta_t);
        let mut worst = 0.0f64;
        for seed in 0..seeds {
            let (_, info) = e.reset(Some(seed), None).expect("reset");
            let Target::Spine(t) = info.target else {
                unreachable!()
            };
            let mut probe = task.clone();
            probe.set_target(&scaled, t);
            let targets: Vec<_> = scaled
                .dynamic
                .iter()
                .map(|b| {
                    let i = probe.bodies.iter().position(|x| x == b).expect("L1..L5");
                    probe.target_orientation[i]
                })
                .collect();
            let t0 = Instant::now();
            let (_, d) = sim::statics::best_static_hold(&scaled, &targets, tracking, w.w_r / 2.0)
                .expect("QP");
            println!(
                "4. seed {seed:2} flexion {:7.2}: reward optimum {:.5} deg from the target ({:.0} ms)",
                t.flexion_deg,
                d.to_degrees(),
                t0.elapsed().as_secs_f64() * 1e3
            );
            worst = worst.max(d.to_degrees());
        }
        let _ = SHARE;
        println!("4. reward optimum: worst {worst:.5} deg");
    }
}
