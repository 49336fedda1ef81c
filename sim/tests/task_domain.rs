//! Task v1's target domain and tracking scale: every drawn target can be held at rest with a
//! reserve, deterministically; the reward's own optimum lies at the target.

use sim::env::spine::{SpineTarget, SpineTask};
use sim::env::{Env, EnvConfig, Target, TargetRange, TargetSampling, TrackingScale};
use sim::model::builtin;

fn spine(cfg: EnvConfig) -> Env {
    Env::new(builtin::load("lumbar-spine").expect("model"), cfg, Some(0)).expect("env")
}

fn targets_of(env: &Env) -> Vec<nalgebra::UnitQuaternion<f64>> {
    let model = env.model();
    let Target::Spine(t) = env.target() else {
        unreachable!("spine")
    };
    let mut task = SpineTask::new(model).expect("spine");
    task.set_target(model, t);
    model
        .dynamic
        .iter()
        .map(|b| {
            let i = task.bodies.iter().position(|x| x == b).expect("L1..L5");
            task.target_orientation[i]
        })
        .collect()
}

#[test]
fn every_drawn_target_can_be_held_with_a_reserve_and_the_draw_is_seeded() {
    let cfg = EnvConfig::default();
    let mut env = spine(cfg.clone());
    let model = env.model().clone();
    let mut task = SpineTask::new(&model).expect("spine");
    let [lo, hi] = cfg.target_range.flexion_deg;
    for seed in 0..40 {
        let (_, info) = env.reset(Some(seed), None).expect("reset");
        let Target::Spine(t) = info.target else {
            unreachable!("spine")
        };
        assert!(t.flexion_deg >= lo && t.flexion_deg <= hi, "{t:?}");
        assert_eq!(info.holdable, Some(true), "seed {seed}: {t:?}");
        // Checked independently: a hold with every activation at most 0.9 balances the moments.
        task.set_target(&model, t);
        let h = sim::statics::hold_within(&model, &task.target_posture(&model), 0.9).expect("QP");
        assert!(
            h.residual_norm <= sim::statics::HOLD_TOLERANCE,
            "{}",
            h.residual_norm
        );
        assert!(h.activation.iter().all(|a| *a <= 0.9 + 1e-12));
        let (_, again) = env.reset(Some(seed), None).expect("reset");
        assert_eq!(info, again, "same seed, same target");
    }
}

#[test]
fn the_original_range_draws_targets_that_cannot_be_held_and_says_so() {
    let cfg = EnvConfig {
        target_range: TargetRange::ORIGINAL,
        target_sampling: TargetSampling::Uniform,
        ..EnvConfig::default()
    };
    let mut env = spine(cfg);
    let mut unheld = 0;
    for seed in 0..40 {
        let (_, info) = env.reset(Some(seed), None).expect("reset");
        let Target::Spine(t) = info.target else {
            unreachable!("spine")
        };
        if info.holdable == Some(false) {
            unheld += 1;
            assert!(
                t.flexion_deg < 0.0,
                "only deep extension is out of reach: {t:?}"
            );
        }
    }
    assert!(
        unheld > 0,
        "+-30 degrees includes extension the muscles cannot hold"
    );
    // A target given in the reset options is checked too.
    let deep = Target::Spine(SpineTarget {
        flexion_deg: -25.0,
        ..Default::default()
    });
    let (_, info) = env.reset(None, Some(deep)).expect("reset");
    assert_eq!(info.holdable, Some(false));
}

#[test]
fn the_rewards_optimum_is_at_every_drawn_target() {
    let cfg = EnvConfig::default();
    let mut env = spine(cfg.clone());
    let k = 180.0 / std::f64::consts::PI;
    for seed in 0..8 {
        env.reset(Some(seed), None).expect("reset");
        let w = cfg.weights;
        // Per step at rest: -w_u (k d)^2 / (2 Delta_t) - w_r ||a||^2 / 2 (phi_d = 0).
        let tracking = w.w_u * k * k / (2.0 * cfg.delta_t);
        let (_, d) =
            sim::statics::best_static_hold(env.model(), &targets_of(&env), tracking, w.w_r / 2.0)
                .expect("QP");
        assert!(
            d.to_degrees() < 0.05,
            "seed {seed}: optimum {} deg away",
            d.to_degrees()
        );
    }
    // At the literal scale (radians, Delta_t 1 s) the optimum sits degrees away: the check can
    // tell.
    let literal = EnvConfig {
        tracking_scale: TrackingScale::Literal,
        delta_t: 1.0,
        ..EnvConfig::default()
    };
    let mut env = spine(literal);
    let mut worst = 0.0f64;
    for seed in 0..4 {
        env.reset(Some(seed), None).expect("reset");
        let (_, d) =
            sim::statics::best_static_hold(env.model(), &targets_of(&env), 0.5, 0.005).expect("QP");
        worst = worst.max(d.to_degrees());
    }
    assert!(worst > 0.5, "literal optimum only {worst} deg away");
}

#[test]
fn the_hold_is_at_least_as_good_as_the_dense_qp_over_the_whole_range() {
    // `statics::hold_within` solves its QP with the low-rank solver. The same problem solved
    // densely (`qp::solve_dense` on `2 (G^T G + eps I)`, condition number about 1 / eps) gives the
    // same residual and verdict at every flexion from the original range's -30 to beyond v1's
    // 52 degrees, and an objective that is never lower: the effort term is a whisper (eps about
    // 1e-9), so the optimum is flat along G's null space and the dense solve stops short in it
    // (its activations differ by up to about 0.25, its sum of squares is up to 15 % higher).
    use nalgebra::{DMatrix, DVector};
    let model = builtin::load("lumbar-spine").expect("model");
    let mut task = SpineTask::new(&model).expect("spine");
    let nm = model.num_muscles();
    for k in 0..=24 {
        let flexion_deg = -30.0 + 3.5 * k as f64;
        task.set_target(
            &model,
            SpineTarget {
                flexion_deg,
                ..SpineTarget::default()
            },
        );
        let data = task.target_posture(&model);
        let hold = sim::statics::hold_within(&model, &data, 0.9).expect("QP");
        let (m0, g) = sim::statics::moment_balance(&model, &data);
        let eps = 1e-9 * (1.0 + g.norm_squared() / nm as f64);
        let h = (g.transpose() * &g + DMatrix::identity(nm, nm) * eps) * 2.0;
        let dense = sim::qp::solve_dense(
            &h,
            &(g.transpose() * &m0 * 2.0),
            &DVector::zeros(nm),
            &DVector::from_element(nm, 0.9),
            &sim::qp::QpOptions::default(),
            None,
        )
        .expect("dense QP");
        let residual = (&m0 + &g * &dense.x).norm();
        assert!(
            (hold.residual_norm - residual).abs() < 1e-6,
            "{flexion_deg} deg: residual {} against {residual}",
            hold.residual_norm
        );
        assert_eq!(
            hold.holdable(sim::statics::HOLD_TOLERANCE),
            residual <= sim::statics::HOLD_TOLERANCE,
            "{flexion_deg} deg"
        );
        let sumsq = hold.activation.iter().map(|a| a * a).sum::<f64>();
        let objective = |r: f64, s: f64| r * r + eps * s;
        assert!(
            objective(hold.residual_norm, sumsq)
                <= objective(residual, dense.x.norm_squared()) * (1.0 + 1e-9) + 1e-15,
            "{flexion_deg} deg"
        );
        assert!(hold.activation.iter().all(|a| (0.0..=0.9).contains(a)));
    }
}

#[test]
fn the_least_effort_hold_balances_a_holdable_posture_at_its_optimum() {
    // The same QP routine as `hold`, with eps = sigma^2: at a holdable flexion the residual is
    // about sigma, and its objective `||r||^2 / sigma^2 + ||a||^2` is no higher at its optimum
    // than at `hold`'s activations.
    let model = builtin::load("lumbar-spine").expect("model");
    let mut task = SpineTask::new(&model).expect("spine");
    task.set_target(
        &model,
        SpineTarget {
            flexion_deg: 20.0,
            ..SpineTarget::default()
        },
    );
    let data = task.target_posture(&model);
    let (a, residual) = sim::statics::least_effort_hold(&model, &data, 1e-4).expect("QP");
    assert!(residual < 1e-3, "{residual}");
    assert!(a.iter().all(|x| (0.0..=1.0).contains(x)));
    let hold = sim::statics::hold(&model, &data).expect("QP");
    let objective = |r: f64, v: &[f64]| r * r / 1e-8 + v.iter().map(|x| x * x).sum::<f64>();
    let at_hold = objective(hold.residual_norm, &hold.activation);
    assert!(
        objective(residual, &a) <= at_hold * (1.0 + 1e-9),
        "{at_hold}"
    );
}

/// The targets an environment draws are those of rejection sampling with the hold check at
/// every draw, bit for bit, and a uniform draw's `holdable` is the check's: for the default range
/// (one axis, so the shared hold grid answers most draws without the check,
/// `sim::env::hold_grid`), the original one, and a range over two axes (every draw checked).
#[test]
fn holdable_draws_are_those_of_the_hold_check_at_every_draw() {
    use rand::SeedableRng;
    use sim::env::Task;
    let two_axes = TargetRange {
        lateral_bending_deg: [-10.0, 10.0],
        ..TargetRange::default()
    };
    for (range, seeds) in [
        (TargetRange::default(), 1500),
        (TargetRange::ORIGINAL, 300),
        (two_axes, 100),
    ] {
        let cfg = EnvConfig {
            target_range: range,
            ..EnvConfig::default()
        };
        let reserve = cfg.hold_max_activation;
        let mut env = spine(cfg.clone());
        let model = env.model().clone();
        let task = SpineTask::new(&model).expect("spine");
        let mut probe = sim::Data::new(&model);
        let (mut rejected, mut near_the_end) = (0, 0);
        for seed in 0..seeds {
            let (_, info) = env.reset(Some(seed), None).expect("reset");
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let expected = loop {
                let t = SpineTask::draw_uniform(&cfg, &mut rng);
                let held = task.holdable(&model, &Target::Spine(t), reserve, &mut probe);
                if held == Some(true) {
                    break t;
                }
                rejected += 1;
            };
            let Target::Spine(got) = info.target else {
                unreachable!("spine")
            };
            let bits = |t: &SpineTarget| {
                [t.flexion_deg, t.lateral_bending_deg, t.axial_rotation_deg].map(f64::to_bits)
            };
            assert_eq!(bits(&got), bits(&expected), "seed {seed}: {got:?}");
            assert_eq!(info.holdable, Some(true));
            // The default range's holdable stretch starts near -10.9 degrees.
            if (got.flexion_deg + 10.9).abs() < 0.5 {
                near_the_end += 1;
            }
        }
        assert!(rejected > 0, "{range:?}: some draws cannot be held");
        if range == TargetRange::default() {
            assert!(near_the_end > 0, "draws near the end of the stretch");
        }
        // Uniform draws report what the check at the drawn target says.
        let uniform = EnvConfig {
            target_sampling: TargetSampling::Uniform,
            ..cfg
        };
        let mut env = spine(uniform);
        let mut unheld = 0;
        for seed in 0..seeds {
            let (_, info) = env.reset(Some(seed), None).expect("reset");
            let held = task.holdable(&model, &info.target, reserve, &mut probe);
            assert_eq!(info.holdable, held, "seed {seed}: {:?}", info.target);
            unheld += usize::from(held == Some(false));
        }
        assert!(
            unheld > 0,
            "{range:?}: uniform draws include targets that cannot be held"
        );
    }
}
