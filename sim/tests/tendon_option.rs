//! The compliant-tendon option (`muscle_defaults.tendon = "compliant"`) on the shipped
//! `lumbar-spine` model: the step runs and settles with it, and the muscle forces at rest are the
//! compliant equilibrium's.

use sim::model::builtin;
use sim::model::file::TendonModel;
use sim::{Data, Model, SimParams};

fn spine(tendon: TendonModel) -> Model {
    let mut model = (*builtin::load("lumbar-spine").expect("shipped model loads")).clone();
    model.muscle_defaults.tendon = tendon;
    model
}

#[test]
fn compliant_tendon_steps_and_its_forces_are_the_equilibriums() {
    let model = spine(TendonModel::Compliant);
    let params = SimParams::with_timestep(model.timestep);
    let mut data = Data::new(&model);
    let nm = model.num_muscles();
    let e: Vec<f64> = (0..nm).map(|m| 0.05 + 0.1 * ((m % 4) as f64)).collect();
    for _ in 0..300 {
        let info = sim::step(&model, &params, &mut data, &e).expect("step");
        assert!(info.divergence.is_none(), "diverged at t = {}", data.time);
    }
    // The forces the step used are the quasi-static equilibrium's; at the current speeds the
    // force-velocity factor enters, so compare at rest: zero the velocities and recompute.
    for k in 0..model.num_dynamic() {
        data.com_velocity[k] = nalgebra::Vector3::zeros();
        data.angular_velocity[k] = nalgebra::Vector3::zeros();
    }
    sim::forward::forward(&model, &mut data);
    let mut worst: f64 = 0.0;
    for m in 0..nm {
        let p = sim::forward::muscle_params(&model, m);
        let eq = sim::muscle::compliant_tendon_force(&p, data.muscle_length[m], data.activation[m]);
        worst = worst.max((data.muscle_force[m] - eq.force).abs() / p.max_force);
        assert!(
            data.muscle_parts[m].fiber_length
                <= sim::muscle::tendon_force(&p, data.muscle_length[m], 0.0).fiber_length + 1e-12
        );
    }
    assert!(worst < 1e-9, "forces off the equilibrium by {worst} Fmax");
}

#[test]
fn rigid_and_compliant_tendons_settle_alike_at_zero_excitation() {
    let mut rotation = Vec::new();
    for tendon in [TendonModel::Rigid, TendonModel::Compliant] {
        let model = spine(tendon);
        let params = SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let e = vec![0.0; model.num_muscles()];
        for _ in 0..500 {
            let info = sim::step(&model, &params, &mut data, &e).expect("step");
            assert!(
                info.divergence.is_none(),
                "{tendon:?} diverged at t = {}",
                data.time
            );
        }
        let l1 = model.body_id("L1").expect("L1");
        let rel = data.poses[l1.0].rotation * model.bodies.ref_orientation[l1.0].inverse();
        rotation.push(rel.scaled_axis().z.to_degrees());
    }
    println!(
        "L1 flexion-extension after 5 s at zero excitation: rigid {:.3} deg, compliant {:.3} deg",
        rotation[0], rotation[1]
    );
    // Passive fibers carry little force where the spine settles: the tendon barely stretches.
    assert!((rotation[0] - rotation[1]).abs() < 0.5, "{rotation:?}");
}
