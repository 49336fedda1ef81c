//! The RL task: seeding, reward terms, termination, spaces, action modes.

use sim::env::spine::SpineTarget;
use sim::env::{ActionMode, Env, EnvConfig, ObservationMode, Target, TrackingPenalty};
use sim::model::builtin;

fn spine_env(cfg: EnvConfig) -> Env {
    Env::new(builtin::load("lumbar-spine").expect("model"), cfg, Some(7)).expect("env")
}

#[test]
fn same_seed_gives_the_same_target_and_trajectory_bit_for_bit() {
    let mut a = spine_env(EnvConfig::default());
    let mut b = spine_env(EnvConfig::default());
    let (oa, ia) = a.reset(Some(42), None).expect("reset");
    let (ob, ib) = b.reset(Some(42), None).expect("reset");
    assert_eq!(oa, ob);
    assert_eq!(ia, ib);
    let (oc, _) = b.reset(Some(43), None).expect("reset");
    assert_ne!(oa, oc, "another seed draws another target");
    let mut b = spine_env(EnvConfig::default());
    b.reset(Some(42), None).expect("reset");
    for k in 0..20 {
        let act: Vec<f64> = (0..210)
            .map(|m| ((m * 31 + k * 7) % 10) as f64 / 40.0)
            .collect();
        let ta = a.step(&act).expect("step");
        let tb = b.step(&act).expect("step");
        assert_eq!(ta, tb);
    }
}

/// Steps that leave their muscles' forward stage pending (`Env::step_deferred`) give the bits of
/// steps that do it at once, whether `Env::complete_step` runs between them or the next step,
/// FDAT or a snapshot completes them; a snapshot leaves the step pending, a reset drops it.
#[test]
fn deferred_steps_give_the_bits_of_steps_completed_at_once() {
    let mut eager = spine_env(EnvConfig::default());
    let mut deferred = spine_env(EnvConfig::default());
    eager.reset(Some(5), None).expect("reset");
    deferred.reset(Some(5), None).expect("reset");
    for k in 0..24 {
        let act: Vec<f64> = (0..210)
            .map(|m| ((m * 17 + k * 5) % 11) as f64 / 30.0)
            .collect();
        let te = eager.step(&act).expect("step");
        let td = deferred.step_deferred(&act).expect("step");
        assert_eq!(te, td, "step {k}");
        assert!(deferred.forward_pending() && !eager.forward_pending());
        let json = |env: &Env| serde_json::to_string(&env.snapshot()).expect("json");
        assert_eq!(json(&deferred), json(&eager), "step {k}");
        assert!(deferred.forward_pending(), "a snapshot changes nothing");
        match k % 4 {
            0 => deferred.complete_step(),
            1 => {
                let (a, b) = (
                    eager.track().expect("fdat"),
                    deferred.track().expect("fdat"),
                );
                assert_eq!(a.excitation, b.excitation, "step {k}");
                assert!(!deferred.forward_pending());
            }
            _ => {} // the next step completes it
        }
        if k % 4 == 0 {
            let (e, d) = (eager.data(), deferred.data());
            assert_eq!(e.muscle_force, d.muscle_force, "step {k}");
            assert_eq!(e.length_jacobian, d.length_jacobian, "step {k}");
        }
    }
    deferred.step_deferred(&[0.2; 210]).expect("step");
    deferred.reset(None, None).expect("reset");
    assert!(!deferred.forward_pending(), "a reset drops a pending step");
}

/// A reset whose draw was made ahead (`Env::prepare_reset`, between steps, any number of times)
/// gives the bits of one that draws itself, and a seeded reset after a prepared draw ignores it.
#[test]
fn a_prepared_reset_draw_gives_the_bits_of_a_reset_that_draws() {
    let mut plain = spine_env(EnvConfig::default());
    let mut ahead = spine_env(EnvConfig::default());
    let act: Vec<f64> = (0..210).map(|m| (m % 7) as f64 / 20.0).collect();
    for episode in 0..6u64 {
        for k in 0..3 {
            if k == 1 || episode % 2 == 0 {
                ahead.prepare_reset();
                assert!(ahead.reset_prepared());
            }
            assert_eq!(
                plain.step(&act).expect("step"),
                ahead.step(&act).expect("step")
            );
        }
        let seed = (episode == 3).then_some(100 + episode);
        let (po, pi) = plain.reset(seed, None).expect("reset");
        let (ao, ai) = ahead.reset(seed, None).expect("reset");
        assert!(!ahead.reset_prepared(), "a reset takes the draw");
        let bits = |o: &[f32]| o.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&po), bits(&ao), "episode {episode}");
        assert_eq!(pi, ai, "episode {episode}");
    }
    // An explicit target still takes (and advances past) the draw, prepared or not.
    ahead.prepare_reset();
    let target = Some(Target::Spine(SpineTarget {
        flexion_deg: 10.0,
        lateral_bending_deg: 0.0,
        axial_rotation_deg: 0.0,
    }));
    assert_eq!(
        plain.reset(None, target).expect("reset"),
        ahead.reset(None, target).expect("reset")
    );
    assert_eq!(
        plain.reset(None, None).expect("reset"),
        ahead.reset(None, None).expect("reset")
    );
}

#[test]
fn reward_is_the_papers_formula_on_the_reported_terms() {
    let cfg = EnvConfig {
        terminate_on_success: false,
        max_steps: 5,
        ..EnvConfig::default()
    };
    let mut env = spine_env(cfg.clone());
    let target = SpineTarget {
        flexion_deg: 10.0,
        lateral_bending_deg: 0.0,
        axial_rotation_deg: 0.0,
    };
    let (_, info) = env
        .reset(Some(1), Some(Target::Spine(target)))
        .expect("reset");
    // d = 10 deg * sqrt(1 + 0.64 + 0.36 + 0.16 + 0.04) at the reference pose.
    assert!(
        (info.distance - 10.0 * 2.2f64.sqrt()).abs() < 1e-9,
        "{}",
        info.distance
    );
    let mut prev = vec![0.0; 210];
    for k in 0..5 {
        let act: Vec<f64> = (0..210)
            .map(|m| if (m + k) % 3 == 0 { 0.3 } else { -0.2 })
            .collect();
        let t = env.step(&act).expect("step");
        let e: Vec<f64> = act.iter().map(|a| a.clamp(0.0, 1.0)).collect();
        let phi_d: f64 = e
            .iter()
            .zip(&prev)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / 2.0;
        let phi_r: f64 = e.iter().map(|a| a * a).sum::<f64>() / 2.0;
        // Task v1's scale: d in degrees, Delta_t = cfg.delta_t (0.005 s).
        let d = t.info.distance;
        let phi_u = d * d / (2.0 * cfg.delta_t);
        assert!(
            (t.info.phi_u - phi_u).abs() < 1e-12 * phi_u,
            "{} vs {phi_u}",
            t.info.phi_u
        );
        assert!((t.info.phi_d - phi_d).abs() < 1e-12);
        assert!((t.info.phi_r - phi_r).abs() < 1e-12);
        assert_eq!(t.info.clipped, act.iter().filter(|a| **a < 0.0).count());
        let w = cfg.weights;
        let expected = t.info.bonus - w.w_u * t.info.phi_u - w.w_d * phi_d - w.w_r * phi_r;
        assert!((t.reward - expected).abs() < 1e-12 * expected.abs().max(1.0));
        assert_eq!(t.truncated, k == 4, "truncated exactly at max_steps");
        assert!(!t.terminated);
        prev = e;
    }
}

#[test]
fn the_linear_and_log_penalties_change_phi_u_and_nothing_else() {
    let run = |penalty| {
        let cfg = EnvConfig {
            terminate_on_success: false,
            tracking_penalty: penalty,
            ..EnvConfig::default()
        };
        let mut env = spine_env(cfg);
        env.reset(Some(3), None).expect("reset");
        (0..5)
            .map(|k| {
                let act: Vec<f64> = (0..210).map(|m| ((m + k) % 4) as f64 / 8.0).collect();
                env.step(&act).expect("step")
            })
            .collect::<Vec<_>>()
    };
    let sq = run(TrackingPenalty::Squared);
    let w = EnvConfig::default().weights;
    for (penalty, phi) in [
        (TrackingPenalty::Linear, (|d: f64| d) as fn(f64) -> f64),
        (TrackingPenalty::Log, |d: f64| d.ln_1p()),
    ] {
        for (a, b) in sq.iter().zip(&run(penalty)) {
            // The same physics and target: only the distance term's form differs.
            assert_eq!(a.observation, b.observation);
            assert_eq!(a.info.distance, b.info.distance);
            assert_eq!(b.info.phi_u, phi(b.info.distance), "{penalty:?}");
            assert!(
                a.info.phi_u > b.info.phi_u,
                "d > 0.02 degrees: d^2/0.02 > d >= ln(1 + d)"
            );
            let expected =
                b.info.bonus - w.w_u * b.info.phi_u - w.w_d * b.info.phi_d - w.w_r * b.info.phi_r;
            assert!((b.reward - expected).abs() < 1e-12 * expected.abs().max(1.0));
        }
    }
}

#[test]
fn success_terminates_and_pays_the_bonus() {
    // A zero target at the reference pose is reached at once.
    let mut env = spine_env(EnvConfig {
        success_threshold_deg: 5.0,
        ..EnvConfig::default()
    });
    let zero = SpineTarget {
        flexion_deg: 0.0,
        lateral_bending_deg: 0.0,
        axial_rotation_deg: 0.0,
    };
    env.reset(None, Some(Target::Spine(zero))).expect("reset");
    let t = env.step(&[0.0; 210]).expect("step");
    assert!(t.terminated && !t.truncated && t.info.success);
    assert_eq!(t.info.bonus, 1.0);
}

#[test]
fn spaces_and_observations_follow_the_modes() {
    let env = spine_env(EnvConfig::default());
    assert_eq!(env.observation_space().shape, vec![40]);
    assert_eq!(env.action_space().shape, vec![210]);
    let full = spine_env(EnvConfig {
        observation: ObservationMode::Full,
        action: ActionMode::Groups,
        ..EnvConfig::default()
    });
    assert_eq!(full.observation_space().shape, vec![40 + 15 + 15 + 210]);
    assert_eq!(full.action_space().shape, vec![20]);
    assert_eq!(full.observation().len(), 280);
    let obs = full.observation();
    let sp = full.observation_space();
    assert!(obs
        .iter()
        .zip(&sp.low)
        .zip(&sp.high)
        .all(|((o, l), h)| l <= o && o <= h));
    // Quaternions are unit with w >= 0.
    for q in obs[..40].chunks(4) {
        assert!(q[0] >= 0.0);
        assert!((q.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn group_actions_spread_to_every_fascicle_of_the_group_and_side() {
    let mut env = spine_env(EnvConfig {
        action: ActionMode::Groups,
        ..EnvConfig::default()
    });
    let names = env.action_names().to_vec();
    let k = names.iter().position(|n| n == "MF_r").expect("MF_r action");
    let mut act = vec![0.0; names.len()];
    act[k] = 0.5;
    env.step(&act).expect("step");
    let model = env.model().clone();
    for m in 0..model.num_muscles() {
        let on = model.groups[model.muscles.group[m]].name == "MF"
            && model.muscles.side[m] == sim::model::Side::Right;
        assert_eq!(
            env.excitation()[m],
            if on { 0.5 } else { 0.0 },
            "{}",
            model.muscles.name[m]
        );
    }
}

#[test]
fn span_actions_tie_the_fascicles_of_a_group_that_cross_the_same_joints() {
    let env = spine_env(EnvConfig {
        action: ActionMode::Spans,
        ..EnvConfig::default()
    });
    let model = env.model().clone();
    let names = env.action_names().to_vec();
    assert_eq!(names.len(), 44);
    let span = |m: usize| {
        let bodies: Vec<usize> = model
            .muscles
            .path_of(m)
            .iter()
            .filter_map(|e| match e {
                sim::model::PathElement::Point { body, .. } => Some(body.0),
                sim::model::PathElement::Wrap { .. } => None,
            })
            .collect();
        (
            model.muscles.group[m],
            *bodies.iter().min().expect("points"),
            *bodies.iter().max().expect("points"),
        )
    };
    let of = env.action_of();
    for a in 0..model.num_muscles() {
        for b in 0..model.num_muscles() {
            assert_eq!(
                of[a] == of[b],
                span(a) == span(b),
                "{} and {}",
                model.muscles.name[a],
                model.muscles.name[b]
            );
        }
    }
    // Both sides of a multifidus fascicle from L1 share one action.
    let index = |name: &str| {
        let i = model.muscles.name.iter().position(|n| n == name);
        i.unwrap_or_else(|| panic!("{name}"))
    };
    let (l, r) = (index("MF_m1s_l"), index("MF_m1s_r"));
    assert_eq!(of[l], of[r]);
    assert!(names[of[l]].starts_with("MF_"), "{}", names[of[l]]);
}

#[test]
fn spans_can_hold_a_sagittal_target_that_groups_cannot() {
    // docs/model.md, "Action modes": the least moment residual of a target posture at rest when
    // the fascicles are tied as the mode ties them (box QP over the mode's actions).
    let residual = |action: ActionMode| {
        let env = spine_env(EnvConfig {
            action,
            ..EnvConfig::default()
        });
        let model = env.model().clone();
        let mut task = sim::env::spine::SpineTask::new(&model).expect("spine");
        task.set_target(
            &model,
            SpineTarget {
                flexion_deg: 20.0,
                lateral_bending_deg: 0.0,
                axial_rotation_deg: 0.0,
            },
        );
        let (m0, g) = sim::statics::moment_balance(&model, &task.target_posture(&model));
        sim::statics::tied_residual(&m0, &g, env.action_of(), env.action_space().len())
            .expect("box QP")
    };
    let (groups, spans) = (residual(ActionMode::Groups), residual(ActionMode::Spans));
    println!("20 degrees of flexion: residual {groups:.3} N m with groups, {spans:.2e} with spans");
    assert!(groups > 1.0, "{groups}");
    assert!(spans < sim::statics::HOLD_TOLERANCE, "{spans}");
}

#[test]
fn bad_actions_are_rejected_without_changing_the_state() {
    let mut env = spine_env(EnvConfig::default());
    let before = env.snapshot().time;
    assert!(matches!(
        env.step(&[0.1; 3]),
        Err(sim::env::EnvError::ActionLength {
            expected: 210,
            got: 3
        })
    ));
    let mut act = vec![0.1; 210];
    act[17] = f64::NAN;
    assert!(matches!(
        env.step(&act),
        Err(sim::env::EnvError::NonFinite { index: 17 })
    ));
    assert_eq!(env.snapshot().time, before);
}

#[test]
fn a_diverged_simulation_truncates_and_recovers_on_reset() {
    let mut env = Env::new(
        builtin::load("point2point").expect("model"),
        EnvConfig::default(),
        Some(1),
    )
    .expect("env");
    let snap = env.snapshot();
    let mut bodies = snap.bodies.clone();
    bodies.retain(|b| b.name == "point");
    bodies[0].velocity = [900.0, 0.0, 0.0];
    env.set_state(&sim::env::SetState {
        bodies,
        activations: None,
    })
    .expect("allowed state");
    let mut diverged = false;
    for _ in 0..10 {
        let t = env.step(&[0.0; 6]).expect("step");
        if t.info.diverged() {
            assert!(t.truncated && t.reward == 0.0);
            assert!(t.observation.iter().all(|x| x.is_finite()));
            diverged = true;
            break;
        }
    }
    assert!(
        diverged,
        "a point at 900 m/s leaves the 1 m divergence radius"
    );
    let (obs, _) = env.reset(Some(3), None).expect("reset");
    assert!(obs.iter().all(|x| x.is_finite()));
    let t = env.step(&[0.0; 6]).expect("step");
    assert!(!t.info.diverged());
}

#[test]
fn hold_target_tells_holdable_targets_from_the_rest() {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    // The paper's strength (the default).
    let mut env = Env::new(model, EnvConfig::default(), Some(0)).expect("env");
    let target = |flexion_deg: f64| {
        Some(Target::Spine(SpineTarget {
            flexion_deg,
            ..Default::default()
        }))
    };
    env.reset(None, target(10.0)).expect("reset");
    let h = env.hold_target().expect("spine").expect("QP");
    assert!(
        h.holdable(sim::statics::HOLD_TOLERANCE),
        "{}",
        h.residual_norm
    );
    env.reset(None, target(-25.0)).expect("reset");
    let h = env.hold_target().expect("spine").expect("QP");
    assert!(h.residual_norm > 1.0, "{}", h.residual_norm);
    let p2p = sim::model::builtin::load("point2point").expect("model");
    let env = Env::new(p2p, EnvConfig::default(), Some(0)).expect("env");
    assert!(env.hold_target().is_none());
}
