//! Can an action mode hold the targets? For seeded targets (by default the evaluation's 60), the
//! least joint-moment residual of the target posture at rest over activations in [0, 1] when the
//! fascicles are tied as the mode ties them: `muscles` (210, free), `groups` (every fascicle of a
//! group and side at one activation) and `spans` (every fascicle of a group with the same span,
//! both sides). Then the same for k linear synergies: the leading singular vectors of the
//! least-effort holds over a grid of flexion targets (activations `W s`, clipped to [0, 1]).
//! docs/model.md, "Action modes", has the numbers.
//!
//! `SEED0=1000000 SEEDS=60 cargo run --release -p artisynth-sim --example action_holds`
use nalgebra::{DMatrix, DVector};
use sim::env::spine::{SpineTarget, SpineTask};
use sim::env::{ActionMode, Env, EnvConfig, Target};

fn main() {
    let var = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (seed0, n) = (var("SEED0", 1_000_000), var("SEEDS", 60));
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut env = Env::new(model.clone(), EnvConfig::default(), Some(0)).expect("env");
    let scaled = env.model().clone();
    let mut task = SpineTask::new(&scaled).expect("spine");
    // The targets' postures and their moment balances.
    let mut balances = Vec::new();
    for seed in seed0..seed0 + n {
        let (_, info) = env.reset(Some(seed), None).expect("reset");
        let Target::Spine(t) = info.target else {
            unreachable!("the spine model")
        };
        task.set_target(&scaled, t);
        balances.push(sim::statics::moment_balance(
            &scaled,
            &task.target_posture(&scaled),
        ));
    }
    for action in [ActionMode::Muscles, ActionMode::Groups, ActionMode::Spans] {
        let cfg = EnvConfig {
            action,
            ..EnvConfig::default()
        };
        let e = Env::new(model.clone(), cfg, Some(0)).expect("env");
        let k = e.action_space().len();
        let residuals: Vec<f64> = balances
            .iter()
            .map(|(m0, g)| sim::statics::tied_residual(m0, g, e.action_of(), k).expect("box QP"))
            .collect();
        summary(&format!("{action:?} ({k} actions)"), residuals);
    }
    // Linear synergies from the least-effort holds of a 1-degree grid over the range.
    let mut cols = Vec::new();
    for f in -16..=52 {
        task.set_target(
            &scaled,
            SpineTarget {
                flexion_deg: f as f64,
                lateral_bending_deg: 0.0,
                axial_rotation_deg: 0.0,
            },
        );
        let data = task.target_posture(&scaled);
        if let Ok((a, r)) = sim::statics::least_effort_hold(&scaled, &data, 1e-4) {
            if r < sim::statics::HOLD_TOLERANCE {
                cols.push(DVector::from_vec(a));
            }
        }
    }
    let svd = DMatrix::from_columns(&cols).svd(true, false);
    let u = svd.u.expect("left singular vectors");
    for k in [2usize, 4, 8, 12] {
        let w = u.columns(0, k).into_owned();
        let residuals = balances
            .iter()
            .map(|(m0, g)| {
                let gw = g * &w;
                let s = (gw.transpose() * &gw + DMatrix::identity(k, k) * 1e-9)
                    .lu()
                    .solve(&(-(gw.transpose() * m0)))
                    .expect("least squares");
                let a = (&w * &s).map(|x| x.clamp(0.0, 1.0));
                (m0 + g * &a).norm()
            })
            .collect();
        summary(
            &format!("{k} synergies from {} holds", cols.len()),
            residuals,
        );
    }
}

fn summary(label: &str, mut r: Vec<f64>) {
    r.sort_by(|a, b| a.total_cmp(b));
    let held = r
        .iter()
        .filter(|x| **x <= sim::statics::HOLD_TOLERANCE)
        .count();
    println!(
        "{label}: residual median {:.3} N m, worst {:.3} N m; {held} of {} targets held (residual <= {} N m)",
        r[r.len() / 2],
        r[r.len() - 1],
        r.len(),
        sim::statics::HOLD_TOLERANCE
    );
}
