//! How the passive spine moves after release: from the reference pose at rest, zero excitation
//! (the muscles' passive force only), `SECONDS` (default 3) of simulated time. Prints L1's flexion
//! angle (degrees, + forward) over time, where it comes to rest, how far it swings past that,
//! the period of the swing and its damping ratio (from the logarithmic decrement of successive
//! swings about the rest angle).
//!
//! `cargo run --release -p artisynth-sim --example passive_release [-- MODEL]`
use sim::{Data, SimParams};

fn main() {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "lumbar-spine".into());
    let seconds: f64 = std::env::var("SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let model = sim::model::builtin::load(&name).expect("model");
    let params = SimParams::with_timestep(model.timestep);
    let mut data = Data::new(&model);
    let zero = vec![0.0; model.num_muscles()];
    let l1 = model.body_id("L1").expect("a spine model");
    let steps = (seconds / model.timestep).round() as usize;
    let mut angle = Vec::with_capacity(steps + 1);
    let flexion = |d: &Data| -d.poses[l1.0].rotation.scaled_axis().z.to_degrees();
    angle.push(flexion(&data));
    for _ in 0..steps {
        let r = sim::step(&model, &params, &mut data, &zero).expect("step");
        assert!(r.divergence.is_none(), "diverged");
        angle.push(flexion(&data));
    }
    let rest = angle[angle.len() - 1];
    for (i, a) in angle.iter().enumerate() {
        if i % 10 == 0 && (i as f64) * model.timestep <= 1.0 {
            println!(
                "t {:.2} s: L1 flexion {a:8.3} deg",
                i as f64 * model.timestep
            );
        }
    }
    // Extremes of the deviation from the rest angle (sign changes of the slope).
    let dev: Vec<f64> = angle.iter().map(|a| a - rest).collect();
    let mut peaks = Vec::new();
    for i in 1..dev.len() - 1 {
        if (dev[i] - dev[i - 1]) * (dev[i + 1] - dev[i]) < 0.0 && dev[i].abs() > 1e-6 {
            peaks.push((i as f64 * model.timestep, dev[i]));
        }
    }
    println!(
        "rest: L1 flexion {rest:.3} deg after {seconds} s (last step moved {:.2e} deg)",
        angle[angle.len() - 1] - angle[angle.len() - 2]
    );
    println!(
        "extremes of (angle - rest), deg: {:?}",
        peaks
            .iter()
            .take(8)
            .map(|(t, d)| (format!("{t:.2} s"), format!("{d:.4}")))
            .collect::<Vec<_>>()
    );
    for tol in [1.0, 0.1] {
        let settled = dev
            .iter()
            .rposition(|d| d.abs() > tol)
            .map_or(0.0, |i| (i + 1) as f64 * model.timestep);
        let swings = peaks.iter().filter(|(t, _)| *t <= settled).count();
        println!("within {tol} deg of rest from {settled:.2} s on, after {swings} swings");
    }
    let max_travel = angle
        .iter()
        .fold(0.0f64, |m, a| m.max((a - angle[0]).abs()));
    println!("largest excursion from the reference pose: {max_travel:.3} deg");
    if peaks.len() >= 4 {
        // Same-sign extremes one period apart (the swing is asymmetric: the springs are cubic).
        let period = peaks[3].0 - peaks[1].0;
        let decrement = (peaks[1].1.abs() / peaks[3].1.abs()).ln();
        // Full-period decrement: ln(x_n / x_{n+2}) = 2 pi zeta / sqrt(1 - zeta^2).
        let zeta = decrement / (4.0 * std::f64::consts::PI.powi(2) + decrement.powi(2)).sqrt();
        println!(
            "swing: period {period:.3} s ({:.2} Hz), first swing past rest {:.1} % of the fall, damping ratio {zeta:.3}",
            1.0 / period,
            100.0 * peaks[1].1.abs() / peaks[0].1.abs(),
        );
    } else {
        println!("no swing: {} extremes (overdamped)", peaks.len());
    }
}
