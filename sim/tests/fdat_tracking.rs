//! FDAT driving the spine to 20 seeded random targets for 100 steps (`max_steps` 100,
//! `terminate_on_success` false). Prints each final error, the mean and standard deviation of
//! the distance over the second half of the trial (the paper's error_c and error_s, measured
//! after arrival: docs/results.md) and the paper's error_t = E||a_t - a_{t-1}|| and
//! error_e = E||a_t|| (docs/model.md).
//!
//! Each target is also checked statically (`sim::statics`): whether any activations in [0, 1]
//! balance the joint moments in the target posture at all. Targets that fail that test cannot be
//! reached and held by any controller; the 0.01 degree check applies to the others, and reaching
//! an unholdable one would prove the static analysis wrong.

use sim::env::spine::SpineTask;
use sim::env::{Env, EnvConfig, Strength, TargetRange, TargetSampling, TrackingScale};

struct Run {
    flexion_deg: f64,
    final_deg: f64,
    /// Mean and standard deviation of the distance over samples 51..=100, degrees.
    second_half: (f64, f64),
    /// Least static moment residual of the target posture, N m (0 = holdable).
    residual_nm: f64,
}

fn run(cfg: &EnvConfig, seeds: std::ops::Range<u64>) -> (Vec<Run>, (f64, f64), (f64, f64)) {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut env = Env::new(model, cfg.clone(), Some(0)).expect("env");
    let scaled = env.model().clone();
    let mut statics = SpineTask::new(&scaled).expect("spine task");
    let (mut dt, mut de) = (Vec::new(), Vec::new());
    let mut runs = Vec::new();
    for seed in seeds {
        let (_, info) = env.reset(Some(seed), None).expect("reset");
        let sim::env::Target::Spine(target) = info.target else {
            unreachable!("spine")
        };
        let mut prev = vec![0.0; 210];
        let mut last = f64::NAN;
        let mut half = Vec::with_capacity(50);
        for k in 1..=100 {
            let (t, r) = env.step_fdat().expect("FDAT solves");
            let a = &r.excitation;
            dt.push(
                a.iter()
                    .zip(&prev)
                    .map(|(x, y)| (x - y) * (x - y))
                    .sum::<f64>()
                    .sqrt(),
            );
            de.push(a.iter().map(|x| x * x).sum::<f64>().sqrt());
            prev.clone_from(a);
            last = t.info.distance;
            if k > 50 {
                half.push(last);
            }
        }
        let c = half.iter().sum::<f64>() / half.len() as f64;
        let sd = (half.iter().map(|d| (d - c) * (d - c)).sum::<f64>() / half.len() as f64).sqrt();
        statics.set_target(&scaled, target);
        let hold = sim::statics::hold(&scaled, &statics.target_posture(&scaled)).expect("QP");
        runs.push(Run {
            flexion_deg: target.flexion_deg,
            final_deg: last,
            second_half: (c, sd),
            residual_nm: hold.residual_norm,
        });
    }
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (
            m,
            (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt(),
        )
    };
    (runs, stats(&dt), stats(&de))
}

fn report(label: &str, runs: &[Run], et: (f64, f64), ee: (f64, f64)) -> f64 {
    let mut finals: Vec<f64> = runs.iter().map(|r| r.final_deg).collect();
    for r in runs {
        println!(
            "{label}: target flexion {:7.2} deg -> final distance {:.5} deg, second half {:.5} +- {:.5} deg (static residual {:.3} N m{})",
            r.flexion_deg,
            r.final_deg,
            r.second_half.0,
            r.second_half.1,
            r.residual_nm,
            if r.residual_nm <= sim::statics::HOLD_TOLERANCE { "" } else { ": cannot be held" }
        );
    }
    finals.sort_by(|a, b| a.total_cmp(b));
    let under = finals.iter().filter(|d| **d < 0.01).count();
    let holdable: Vec<&Run> = runs
        .iter()
        .filter(|r| r.residual_nm <= sim::statics::HOLD_TOLERANCE)
        .collect();
    let held = holdable.iter().filter(|r| r.final_deg < 0.01).count();
    println!(
        "{label}: holdable targets {}/{}, of which {held} end under 0.01 deg",
        holdable.len(),
        runs.len()
    );
    println!(
        "{label}: {under}/{} under 0.01 deg, median {:.5} deg, worst {:.4} deg; error_t {:.4} +- {:.4}, error_e {:.4} +- {:.4}",
        finals.len(),
        finals[finals.len() / 2],
        finals[finals.len() - 1],
        et.0,
        et.1,
        ee.0,
        ee.1
    );
    finals[finals.len() / 2]
}

#[test]
fn fdat_with_the_defaults_holds_every_drawn_target_within_a_thousandth_of_a_degree() {
    // Task v1's defaults: the paper's strength, holdable targets in the lumbar range of motion,
    // one set of weights for FDAT and the reward at the degree scale (Delta_t = one step).
    let cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        ..EnvConfig::default()
    };
    let (runs, et, ee) = run(&cfg, 0..20);
    report("fdat (task v1 defaults)", &runs, et, ee);
    for r in &runs {
        assert!(
            r.residual_nm <= sim::statics::HOLD_TOLERANCE,
            "drawn target {} deg cannot be held (residual {} N m)",
            r.flexion_deg,
            r.residual_nm
        );
        assert!(
            r.final_deg < 1e-3,
            "target {} deg ends {} deg away",
            r.flexion_deg,
            r.final_deg
        );
        // Table 1's FDAT row (0.0008 and 0.0001 deg in the paper), in every trial: arrived by
        // the second half and held there without swinging.
        assert!(
            r.second_half.0 <= 1e-3 && r.second_half.1 <= 5e-4,
            "target {} deg: second half {} +- {} deg",
            r.flexion_deg,
            r.second_half.0,
            r.second_half.1
        );
    }
}

#[test]
fn without_the_approach_fdat_overshoots_an_extension_target() {
    // What the approach is for (sim::fdat::approach): tracking the target from the first step,
    // FDAT loses the trunk into extension on its way to an extension target and is still
    // tenths of a degree away when the second half begins; with it, the same trial is held.
    let mut cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        ..EnvConfig::default()
    };
    let target = sim::env::Target::Spine(sim::env::spine::SpineTarget {
        flexion_deg: -7.9,
        lateral_bending_deg: 0.0,
        axial_rotation_deg: 0.0,
    });
    let mut worst = Vec::new();
    for approach_time in [0.0, 0.4] {
        cfg.fdat.approach_time = approach_time;
        let model = sim::model::builtin::load("lumbar-spine").expect("model");
        let mut env = Env::new(model, cfg.clone(), Some(0)).expect("env");
        env.reset(Some(0), Some(target)).expect("reset");
        // How far the distance climbs back after its lowest point so far: the overshoot.
        let (mut closest, mut rebound, mut at_51) = (f64::INFINITY, 0.0f64, f64::NAN);
        for k in 1..=100 {
            let (t, _) = env.step_fdat().expect("FDAT solves");
            let d = t.info.distance;
            closest = closest.min(d);
            rebound = rebound.max(d - closest);
            if k == 51 {
                at_51 = d;
            }
        }
        println!(
            "approach {approach_time} s: the distance climbs back by up to {rebound:.4} deg, {at_51:.5} deg at step 51"
        );
        worst.push((rebound, at_51));
    }
    assert!(worst[0].0 > 10.0 && worst[0].1 > 0.1, "{worst:?}");
    assert!(worst[1].0 < 0.1 && worst[1].1 < 1e-3, "{worst:?}");
}

#[test]
fn fdat_reaches_what_statics_can_hold_and_nothing_else() {
    // The original code's targets (uniform in +-30 degrees of flexion, holdable or not) at the
    // paper's strength and the default scale.
    let cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        target_range: TargetRange::ORIGINAL,
        target_sampling: TargetSampling::Uniform,
        ..EnvConfig::default()
    };
    let (runs, et, ee) = run(&cfg, 0..20);
    report("fdat (paper strength, +-30 degrees uniform)", &runs, et, ee);
    let holdable = runs
        .iter()
        .filter(|r| r.residual_nm <= sim::statics::HOLD_TOLERANCE)
        .count();
    assert!(holdable >= 10, "only {holdable} of 20 targets can be held");
    assert!(
        holdable < 20,
        "every target holdable: the check would not tell"
    );
    for r in &runs {
        if r.residual_nm <= sim::statics::HOLD_TOLERANCE {
            assert!(
                r.final_deg < 0.01,
                "holdable target {} deg ends {} deg away",
                r.flexion_deg,
                r.final_deg
            );
        } else if r.residual_nm > 0.1 {
            assert!(
                r.final_deg > 0.01,
                "target {} deg reached although no activation holds it (residual {} N m)",
                r.flexion_deg,
                r.residual_nm
            );
        }
    }
}

#[test]
fn the_literal_scale_reproduces_task_v0s_coarse_tracking() {
    // Task v0: MyoTorso's forces, +-30 degrees uniform, d in radians with Delta_t 1 s and
    // ArtiSynth's QP: effort outweighs tracking and FDAT stops tenths of a degree short.
    let cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        strength: Strength::Myotorso,
        target_range: TargetRange::ORIGINAL,
        target_sampling: TargetSampling::Uniform,
        tracking_scale: TrackingScale::Literal,
        delta_t: 1.0,
        ..EnvConfig::default()
    };
    let (runs, et, ee) = run(&cfg, 0..20);
    let median = report(
        "fdat (task v0: literal scale, MyoTorso strength)",
        &runs,
        et,
        ee,
    );
    assert!(median < 2.0, "median final error {median} deg");
    let held: Vec<f64> = runs
        .iter()
        .filter(|r| r.residual_nm <= sim::statics::HOLD_TOLERANCE)
        .map(|r| r.final_deg)
        .collect();
    assert!(
        held.iter().any(|d| *d > 0.05),
        "the literal scale leaves a visible steady error on some holdable target: {held:?}"
    );
}
