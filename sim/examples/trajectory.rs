//! Record a 1,000-step `lumbar-spine` trajectory (poses, velocities, muscle lengths and forces at
//! every step, excitations varying in time and over muscles) and compare it with a recording.
//!
//! `cargo run --release -p artisynth-sim --example trajectory -- record FILE` writes one line of
//! numbers per step; `... -- compare FILE` steps the same trajectory and prints the largest
//! relative difference per quantity (each relative to that quantity's largest magnitude over the
//! whole trajectory), failing when one is over 1e-6. Used to check that a change of the step's
//! arithmetic (e.g. analytic Jacobians for finite differences) does not change the trajectory.
//! `SIM_FD_STEP=X` sets `SimParams::fd_step` (used only by models on the finite-difference
//! stiffness path).
use std::io::{BufRead, Write};

use sim::{Data, SimParams};

/// Quantities per step, in line order.
const NAMES: [&str; 5] = [
    "position",
    "orientation",
    "velocity",
    "muscle_length",
    "muscle_force",
];

fn trajectory(steps: usize) -> Vec<[Vec<f64>; 5]> {
    let model = sim::model::builtin::load("lumbar-spine").expect("model");
    let mut params = SimParams::with_timestep(model.timestep);
    if let Some(v) = std::env::var("SIM_FD_STEP")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        params.fd_step = v;
    }
    let mut data = Data::new(&model);
    let nm = model.num_muscles();
    let mut out = Vec::with_capacity(steps);
    let mut e = vec![0.0; nm];
    for n in 0..steps {
        let t = n as f64 * model.timestep;
        for (m, x) in e.iter_mut().enumerate() {
            let phase = 0.37 * m as f64;
            *x = 0.15 + 0.15 * (2.0 * t + phase).sin() * ((m % 3) as f64 / 2.0);
        }
        let info = sim::step(&model, &params, &mut data, &e).expect("step");
        assert!(info.divergence.is_none(), "diverged at step {n}");
        let mut pos = Vec::new();
        let mut rot = Vec::new();
        let mut vel = Vec::new();
        for (k, b) in model.dynamic.iter().enumerate() {
            let p = &data.poses[b.0];
            pos.extend_from_slice(p.position.as_slice());
            rot.extend_from_slice(&sim::math::quat_to_wxyz(&p.rotation));
            vel.extend_from_slice(data.com_velocity[k].as_slice());
            vel.extend_from_slice(data.angular_velocity[k].as_slice());
        }
        out.push([
            pos,
            rot,
            vel,
            data.muscle_length.clone(),
            data.muscle_force.clone(),
        ]);
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(cmd), Some(file)) = (args.first(), args.get(1)) else {
        eprintln!("usage: trajectory (record|compare) FILE");
        std::process::exit(2);
    };
    let traj = trajectory(1000);
    match cmd.as_str() {
        "record" => {
            let mut w = std::io::BufWriter::new(std::fs::File::create(file).expect("create"));
            for step in &traj {
                let line: Vec<String> = step
                    .iter()
                    .map(|q| {
                        q.iter()
                            .map(|x| format!("{x:e}"))
                            .collect::<Vec<_>>()
                            .join(",")
                    })
                    .collect();
                writeln!(w, "{}", line.join(";")).expect("write");
            }
        }
        "compare" => {
            let r = std::io::BufReader::new(std::fs::File::open(file).expect("open"));
            let old: Vec<Vec<Vec<f64>>> = r
                .lines()
                .map(|l| {
                    l.expect("read")
                        .split(';')
                        .map(|q| q.split(',').map(|x| x.parse().expect("number")).collect())
                        .collect()
                })
                .collect();
            assert_eq!(old.len(), traj.len(), "step count");
            let mut worst = 0.0f64;
            for (qi, name) in NAMES.iter().enumerate() {
                let scale = old
                    .iter()
                    .flat_map(|s| s[qi].iter())
                    .fold(0.0f64, |a, x| a.max(x.abs()));
                let mut diff = 0.0f64;
                let mut bits_equal = true;
                for (o, n) in old.iter().zip(&traj) {
                    for (a, b) in o[qi].iter().zip(&n[qi]) {
                        diff = diff.max((a - b).abs());
                        bits_equal &= a == b;
                    }
                }
                let rel = diff / scale.max(f64::MIN_POSITIVE);
                worst = worst.max(rel);
                println!(
                    "{name:14} max |new - old| = {diff:.3e}  relative to max |old| {scale:.3e}: {rel:.3e}{}",
                    if bits_equal { " (bit-identical)" } else { "" }
                );
            }
            // How the difference grows along the trajectory (all quantities, each relative to
            // its largest magnitude).
            let scales: Vec<f64> = (0..NAMES.len())
                .map(|qi| {
                    old.iter()
                        .flat_map(|s| s[qi].iter())
                        .fold(f64::MIN_POSITIVE, |a, x| a.max(x.abs()))
                })
                .collect();
            let at = |n: usize| {
                (0..NAMES.len())
                    .map(|qi| {
                        old[n][qi]
                            .iter()
                            .zip(&traj[n][qi])
                            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()))
                            / scales[qi]
                    })
                    .fold(0.0f64, f64::max)
            };
            let growth: Vec<String> = [0, 9, 99, 299, 599, 999]
                .iter()
                .map(|&n| format!("step {}: {:.2e}", n + 1, at(n)))
                .collect();
            println!("largest relative difference after {}", growth.join(", "));
            if worst > 1e-6 {
                println!("FAIL: {worst:.3e} > 1e-6");
                std::process::exit(1);
            }
            println!("ok: largest relative difference {worst:.3e} <= 1e-6");
        }
        _ => {
            eprintln!("usage: trajectory (record|compare) FILE");
            std::process::exit(2);
        }
    }
}
