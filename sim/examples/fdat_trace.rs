//! FDAT on one seeded target: per-step distance, L1 angular velocity and excitation totals.
//!
//! `cargo run --release -p artisynth-sim --example fdat_trace -- [SEED [TAU [W_R [W_D [FORCE_SCALE]]]]]`
//! (defaults: seed 1, the environment's FDAT settings, force scale 1).
use sim::env::{Env, EnvConfig};
fn main() {
    let arg = |i: usize| std::env::args().nth(i).and_then(|s| s.parse::<f64>().ok());
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut cfg = EnvConfig {
        max_steps: 100,
        terminate_on_success: false,
        ..EnvConfig::default()
    };
    cfg.fdat.tau = arg(2).unwrap_or(cfg.fdat.tau);
    cfg.fdat.w_r = arg(3);
    cfg.fdat.w_d = arg(4);
    cfg.force_scale = arg(5).unwrap_or(1.0);
    let seed = arg(1).unwrap_or(1.0) as u64;
    let mut env = Env::new(model.clone(), cfg, Some(seed)).expect("env");
    env.reset(Some(seed), None).expect("reset");
    let l1 = model.body_id("L1").expect("L1");
    let mut prev = vec![0.0; model.num_muscles()];
    for k in 1..=100 {
        let (t, r) = env.step_fdat().expect("fdat");
        let de: f64 = r
            .excitation
            .iter()
            .zip(&prev)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        prev.clone_from(&r.excitation);
        let (_, w) = env.data().body_velocity(&model, l1);
        let sum_e: f64 = r.excitation.iter().sum();
        let sum_a: f64 = env.data().activation.iter().sum();
        let rot = env.data().poses[l1.0].rotation.scaled_axis().z.to_degrees();
        println!(
            "{k:3} d {:8.4} L1z {:8.3} wz {:8.4} sum_e {:7.3} sum_a {:7.3} |de| {de:6.3} it {}",
            t.info.distance, rot, w.z, sum_e, sum_a, r.iterations
        );
    }
    let d = env.data();
    let mut by_group: std::collections::BTreeMap<String, (usize, f64, f64, usize)> =
        Default::default();
    for m in 0..model.num_muscles() {
        let g = model.groups[model.muscles.group[m]].name.clone();
        let e = by_group.entry(g).or_default();
        e.0 += 1;
        e.1 += d.activation[m];
        e.2 += d.muscle_parts[m].fiber_length;
        if d.activation[m] > 0.95 {
            e.3 += 1;
        }
    }
    for (g, (n, a, l, sat)) in by_group {
        println!(
            "{g:5} n {n:2} mean activation {:.3} mean fiber length {:.3} saturated {sat}",
            a / n as f64,
            l / n as f64
        );
    }
    let t = env.snapshot();
    for b in t.bodies.iter().filter(|b| b.name.starts_with('L')) {
        println!("{} orientation {:?}", b.name, b.orientation);
    }
    println!("targets {:?}", t.target.orientations);
}
