//! Release the spine from the reference pose with zero excitation and print its posture.
//!
//! `cargo run --release -p artisynth-sim --example settle -- [MODEL [EXCITATION]]` (defaults:
//! `lumbar-spine`, 0: every muscle held at that excitation).
use sim::{Data, SimParams};
fn main() {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "lumbar-spine".into());
    let exc: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().expect("number"))
        .unwrap_or(0.0);
    let model = sim::model::builtin::load(&name).expect("model");
    let params = SimParams::with_timestep(model.timestep);
    let mut data = Data::new(&model);
    let e = vec![exc; model.num_muscles()];
    let t0 = std::time::Instant::now();
    for i in 0..1000 {
        let info = sim::step(&model, &params, &mut data, &e).expect("step");
        if info.divergence.is_some() {
            println!("diverged at {i}: {:?}", info.divergence);
            break;
        }
        if i % 100 == 99 || i < 5 {
            let l1 = model.body_id("L1").or(model.body_id("point")).unwrap();
            let (v, w) = data.body_velocity(&model, l1);
            let rv = data.poses[l1.0].rotation.scaled_axis();
            println!(
                "t={:.2} L1 rotvec(deg)={:.3?} pos={:.4?} |v|={:.2e} |w|={:.2e}",
                data.time,
                rv.map(|x| x.to_degrees()).as_slice(),
                data.poses[l1.0].position.as_slice(),
                v.norm(),
                w.norm()
            );
        }
    }
    println!(
        "{:.1} us/step",
        t0.elapsed().as_secs_f64() * 1e6 / data.steps as f64
    );
}
