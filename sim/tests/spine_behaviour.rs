//! Behaviour of the shipped `lumbar-spine` model: passive settling, the direction each muscle
//! group moves the spine, symmetry, force ceilings and determinism.

use sim::model::{builtin, Side};
use sim::{Data, Model, SimParams};

fn spine() -> std::sync::Arc<Model> {
    builtin::load("lumbar-spine").expect("shipped model loads")
}

/// L1 rotation vector relative to its reference orientation, degrees (sacrum frame):
/// x = lateral bending (+ right), y = axial rotation, z = extension (+) / flexion (-).
fn l1_rotation_deg(model: &Model, data: &Data) -> [f64; 3] {
    let l1 = model.body_id("L1").expect("L1");
    let rel = data.poses[l1.0].rotation * model.bodies.ref_orientation[l1.0].inverse();
    let v = rel.scaled_axis();
    [v.x.to_degrees(), v.y.to_degrees(), v.z.to_degrees()]
}

fn excite(model: &Model, groups: &[&str], side: Option<Side>, level: f64) -> Vec<f64> {
    (0..model.num_muscles())
        .map(|m| {
            let g = &model.groups[model.muscles.group[m]].name;
            let on =
                groups.contains(&g.as_str()) && side.is_none_or(|s| model.muscles.side[m] == s);
            if on {
                level
            } else {
                0.0
            }
        })
        .collect()
}

/// Run for `seconds` from the reference pose at constant excitation; returns the L1 rotation and
/// checks the active-force ceiling at every step.
fn run(model: &Model, e: &[f64], seconds: f64) -> [f64; 3] {
    let params = SimParams::with_timestep(model.timestep);
    let mut data = Data::new(model);
    let steps = (seconds / params.timestep).round() as usize;
    for _ in 0..steps {
        let info = sim::step(model, &params, &mut data, e).expect("valid excitation");
        assert!(info.divergence.is_none(), "diverged: {:?}", info.divergence);
        for m in 0..model.num_muscles() {
            let active = data.muscle_force[m] - data.muscle_parts[m].passive;
            let ceiling = model.muscles.max_force[m] * sim::muscle::FV_CEILING;
            assert!(
                active <= ceiling * (1.0 + 1e-12),
                "{} active force {active} over {ceiling}",
                model.muscles.name[m]
            );
        }
    }
    l1_rotation_deg(model, &data)
}

#[test]
fn zero_excitation_settles_without_diverging() {
    let model = spine();
    let params = SimParams::with_timestep(model.timestep);
    let mut data = Data::new(&model);
    let e = vec![0.0; model.num_muscles()];
    for _ in 0..1000 {
        let info = sim::step(&model, &params, &mut data, &e).expect("step");
        assert!(info.divergence.is_none(), "diverged at t = {}", data.time);
    }
    let rot = l1_rotation_deg(&model, &data);
    let l1 = model.body_id("L1").expect("L1");
    let (_, w) = data.body_velocity(&model, l1);
    println!(
        "after 10 s at zero excitation: L1 lateral bending {:.2} deg, axial rotation {:.2} deg, \
         flexion-extension {:.2} deg (+ = extension), |omega| {:.3} rad/s",
        rot[0],
        rot[1],
        rot[2],
        w.norm()
    );
    assert!(
        rot[0].abs() < 0.1 && rot[1].abs() < 0.1,
        "passive motion must stay in the sagittal plane"
    );
    assert!(
        rot[2].abs() < 60.0,
        "settles inside the physiological range"
    );
    assert!(w.norm() < 0.5, "has come (nearly) to rest");
}

#[test]
fn bilateral_symmetric_excitation_stays_in_the_sagittal_plane() {
    let model = spine();
    for level in [0.05, 0.2] {
        let e = vec![level; model.num_muscles()];
        let rot = run(&model, &e, 0.5);
        println!("all muscles at {level}: L1 rotation {rot:.4?} deg");
        assert!(rot[0].abs() < 0.1, "lateral bending {} deg", rot[0]);
        assert!(rot[1].abs() < 0.1, "axial rotation {} deg", rot[1]);
    }
}

#[test]
fn abdominal_muscles_flex_and_back_muscles_extend() {
    let model = spine();
    let rest = run(&model, &vec![0.0; model.num_muscles()], 0.5)[2];
    // A low level keeps the motion inside the range where the springs are not yet stiffening:
    // the unloaded spine is an inverted pendulum and any group moves it tens of degrees in 0.5 s.
    let flex = run(
        &model,
        &excite(&model, &["RA", "IO", "EO"], None, 0.05),
        0.5,
    )[2];
    let ext = run(
        &model,
        &excite(&model, &["MF", "LTpL", "LTpT", "ILpL", "ILpT"], None, 0.05),
        0.5,
    )[2];
    println!("flexion-extension after 0.5 s: rest {rest:.2}, abdominals {flex:.2}, back muscles {ext:.2} deg");
    assert!(
        flex < rest - 1.0,
        "abdominals must flex (more negative z rotation)"
    );
    assert!(ext > rest + 1.0, "back muscles must extend");
}

#[test]
fn one_sided_quadratus_and_iliocostalis_bend_to_their_side() {
    let model = spine();
    for (side, sign) in [(Side::Right, 1.0), (Side::Left, -1.0)] {
        let rot = run(
            &model,
            &excite(&model, &["QL", "ILpL", "ILpT"], Some(side), 0.1),
            0.5,
        );
        println!("{side:?} QL + IL: L1 rotation {rot:.3?} deg");
        assert!(
            sign * rot[0] > 0.5,
            "{side:?} side muscles must bend towards their side"
        );
    }
}

#[test]
fn same_state_and_excitation_give_bit_identical_trajectories() {
    let model = spine();
    let params = SimParams::with_timestep(model.timestep);
    let mut a = Data::new(&model);
    let mut b = Data::new(&model);
    for k in 0..50 {
        let e: Vec<f64> = (0..model.num_muscles())
            .map(|m| (((m * 7 + k * 13) % 17) as f64) / 20.0)
            .collect();
        sim::step(&model, &params, &mut a, &e).expect("step");
        sim::step(&model, &params, &mut b, &e).expect("step");
    }
    for (pa, pb) in a.poses.iter().zip(&b.poses) {
        assert_eq!(pa.position, pb.position);
        assert_eq!(pa.rotation, pb.rotation);
    }
    assert_eq!(a.muscle_force, b.muscle_force);
    // Reset brings back the reference state exactly.
    a.reset(&model);
    let fresh = Data::new(&model);
    assert_eq!(a.poses, fresh.poses);
    assert_eq!(a.muscle_length, fresh.muscle_length);
}
