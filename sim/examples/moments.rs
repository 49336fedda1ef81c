//! Net moment about each joint centre (z, + = extension) of gravity, each load and the passive
//! muscle forces, on everything above that joint, in the reference pose.
//!
//! `cargo run --release -p artisynth-sim --example moments`

use nalgebra::Vector3;
use sim::{Data, Model};

/// z moment about `joint` of the generalized forces `q` acting on the dynamic bodies from `from`.
fn moment_above(model: &Model, data: &Data, q: &[f64], joint: &Vector3<f64>, from: usize) -> f64 {
    model
        .dynamic
        .iter()
        .enumerate()
        .skip(from)
        .map(|(k, b)| {
            let f = Vector3::new(q[6 * k], q[6 * k + 1], q[6 * k + 2]);
            let t = Vector3::new(q[6 * k + 3], q[6 * k + 4], q[6 * k + 5]);
            ((data.com_position(model, *b) - joint).cross(&f) + t).z
        })
        .sum()
}

fn main() {
    let model = sim::model::builtin::load("lumbar-spine").expect("shipped model");
    let data = Data::new(&model);
    let nv = model.nv();
    let mut gravity = vec![0.0; nv];
    sim::passive::add_gravity(&model, &mut gravity);
    let mut muscles = vec![0.0; nv];
    for m in 0..model.num_muscles() {
        let t = data.muscle_parts[m].passive;
        for (q, j) in muscles
            .iter_mut()
            .zip(&data.length_jacobian[m * nv..(m + 1) * nv])
        {
            *q -= t * j;
        }
    }
    let loads: Vec<(String, Vec<f64>)> = model
        .loads
        .iter()
        .map(|l| {
            let one = Model {
                loads: vec![l.clone()],
                ..(*model).clone()
            };
            let mut q = vec![0.0; nv];
            sim::passive::add_loads(&one, &data.poses, None, &mut q);
            (l.name.clone(), q)
        })
        .collect();
    println!("moment about each joint of everything above it, N m (+ = extension)");
    for (s, name) in model.springs.name.iter().enumerate() {
        let child = model.springs.child[s];
        let Some(from) = model.bodies.dof_index[child.0] else {
            continue;
        };
        let joint = model.bodies.ref_position[child.0];
        print!(
            "{name:6} gravity {:7.3}",
            moment_above(&model, &data, &gravity, &joint, from)
        );
        for (n, q) in &loads {
            print!("  {n} {:7.3}", moment_above(&model, &data, q, &joint, from));
        }
        println!(
            "  passive muscles {:7.3}",
            moment_above(&model, &data, &muscles, &joint, from)
        );
    }
}
