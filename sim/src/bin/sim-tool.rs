//! Command-line probes of the simulation core, for validation scripts.
//!
//! `sim-tool path-lengths --model NAME` reads `{"postures": [{"BODY": {"position": [x, y, z],
//! "orientation": [w, x, y, z]}, ...}, ...]}` on stdin, sets those body poses (kinematic bodies
//! included, as given), and writes `{"muscles": [...], "lengths": [[...], ...]}` (metres).
//!
//! `sim-tool muscles --model NAME` writes each muscle's derived parameters as JSON.
//!
//! `sim-tool bench-step --model NAME --steps N [--threads T]` times N steps with varied
//! excitations (resetting every 200 steps) and writes `{"steps": N, "threads": T, "us_per_step":
//! ...}`. With T threads, each steps a simulation of its own (of the one model, as a server's
//! batch does) through the same N steps, all starting together once every simulation is made;
//! `us_per_step` is then the wall time from the first start to the last finish over the T N
//! steps.
//!
//! `--tendon rigid|compliant` (any command) overrides the model's `muscle_defaults.tendon`.
//!
//! `sim-tool reach [--force-scale S] [--axis flexion|lateral|axial] [--from A --to B --step D]`
//! prints, for spine targets along one axis (degrees, L2..L5 taking their shares), whether the
//! muscles can hold the target posture at rest at all (`sim::statics`): the least moment
//! residual over all activations in [0, 1], the joint where it is largest, and how many muscles
//! that best effort saturates. Default: flexion from -30 to 30 in steps of 2.5, strength 1.
//!
//! `sim-tool curves` reads `{"active": [x, ...], "passive": [...], "velocity": [...],
//! "tendon": [...]}` (any subset) on stdin and writes, per curve, `{"value": [...], "slope":
//! [...]}` of the muscle's curves (`sim::muscle`) at those arguments.
//!
//! `sim-tool muscle-force` reads `{"muscle": {"max_force": N, "optimal_fiber_length": m,
//! "tendon_slack_length": m, "pennation_deg": deg, "vmax": Lopt/s}, "samples": [[l_mt, v_mt, a],
//! ...]}` and writes `{"rigid": [...], "fiber_length": [...], "compliant": [...],
//! "compliant_fiber_length": [...]}`: the rigid-tendon force (N) at path length l_mt (m),
//! lengthening speed v_mt (m/s) and activation a, and the compliant-tendon static equilibrium
//! force at l_mt and a (speed ignored).
//!
//! `sim-tool tendon-effect [--force-scale S]` holds a set of spine targets with rigid tendons
//! at least effort (`sim::statics`, sum of squared activations), then with compliant tendons (Millard's tendon curve, the hold re-solved
//! until the activations settle), and prints per muscle group how the tendon changes the force
//! at the rigid hold's activations and the activations of the hold.

use std::collections::BTreeMap;
use std::io::Read;
use std::process::ExitCode;

use serde::Deserialize;
use sim::kinematics::Pose;
use sim::math::quat_from_wxyz;
use sim::Data;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BodyPose {
    position: [f64; 3],
    orientation: [f64; 4],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Postures {
    postures: Vec<BTreeMap<String, BodyPose>>,
}

fn usage() -> ExitCode {
    eprintln!(
        "usage: sim-tool (path-lengths | muscles | bench-step | reach | curves | muscle-force | \
         tendon-effect) [--model NAME] [--steps N] [--threads T] [--tendon rigid|compliant]\n\
         \x20      reach: [--force-scale S] [--axis flexion|lateral|axial] [--from A] [--to B] [--step D]"
    );
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else {
        return usage();
    };
    let mut model_name = sim::model::builtin::DEFAULT_MODEL.to_string();
    let mut steps: u64 = 2000;
    let mut threads: usize = 1;
    let mut reach = Reach {
        force_scale: 1.0,
        axis: "flexion".into(),
        from: -30.0,
        to: 30.0,
        step: 2.5,
    };
    let mut tendon = None;
    let mut i = 1;
    while i < args.len() {
        let number = |k: usize| args.get(k + 1).and_then(|v| v.parse::<f64>().ok());
        match args[i].as_str() {
            "--force-scale" | "--from" | "--to" | "--step" => {
                let Some(v) = number(i) else {
                    return usage();
                };
                match args[i].as_str() {
                    "--force-scale" => reach.force_scale = v,
                    "--from" => reach.from = v,
                    "--to" => reach.to = v,
                    _ => reach.step = v,
                }
                i += 2;
            }
            "--tendon" if i + 1 < args.len() => {
                tendon = match args[i + 1].as_str() {
                    "rigid" => Some(sim::model::file::TendonModel::Rigid),
                    "compliant" => Some(sim::model::file::TendonModel::Compliant),
                    _ => return usage(),
                };
                i += 2;
            }
            "--axis" if i + 1 < args.len() => {
                reach.axis = args[i + 1].clone();
                i += 2;
            }
            "--model" if i + 1 < args.len() => {
                model_name = args[i + 1].clone();
                i += 2;
            }
            "--steps" if i + 1 < args.len() => {
                let Ok(n) = args[i + 1].parse() else {
                    return usage();
                };
                steps = n;
                i += 2;
            }
            "--threads" if i + 1 < args.len() => {
                match args[i + 1].parse() {
                    Ok(n) if n > 0 => threads = n,
                    _ => return usage(),
                }
                i += 2;
            }
            _ => return usage(),
        }
    }
    let mut model = match sim::model::builtin::load(&model_name) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("sim-tool: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(t) = tendon {
        std::sync::Arc::make_mut(&mut model).muscle_defaults.tendon = t;
    }
    match cmd.as_str() {
        "path-lengths" => path_lengths(&model),
        "muscles" => muscles(&model),
        "bench-step" => bench_step(&model, steps, threads),
        "reach" => reach_table(&model, &reach),
        "curves" => curves(),
        "muscle-force" => muscle_force(),
        "tendon-effect" => tendon_effect(&model, reach.force_scale),
        _ => usage(),
    }
}

fn path_lengths(model: &sim::Model) -> ExitCode {
    let mut text = String::new();
    if let Err(e) = std::io::stdin().read_to_string(&mut text) {
        eprintln!("sim-tool: cannot read stdin: {e}");
        return ExitCode::FAILURE;
    }
    let input: Postures = match serde_json::from_str(&text) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("sim-tool: bad input: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut data = Data::new(model);
    let mut lengths = Vec::with_capacity(input.postures.len());
    for (k, posture) in input.postures.iter().enumerate() {
        data.reset(model);
        let mut poses = Vec::new();
        for (name, bp) in posture {
            let Some(b) = model.body_id(name) else {
                eprintln!("sim-tool: postures[{k}]: no body `{name}`");
                return ExitCode::FAILURE;
            };
            let Some(q) = quat_from_wxyz(bp.orientation) else {
                eprintln!("sim-tool: postures[{k}].{name}.orientation is not a quaternion");
                return ExitCode::FAILURE;
            };
            let p = nalgebra::Vector3::from(bp.position);
            poses.push((b, Pose::new(p, q)));
        }
        data.set_poses_for_geometry(model, &poses);
        lengths.push(data.muscle_length.clone());
    }
    let out = serde_json::json!({ "muscles": model.muscles.name, "lengths": lengths });
    println!("{out}");
    ExitCode::SUCCESS
}

fn muscles(model: &sim::Model) -> ExitCode {
    let mu = &model.muscles;
    let rows: Vec<_> = (0..mu.len())
        .map(|m| {
            serde_json::json!({
                "name": mu.name[m],
                "group": model.groups[mu.group[m]].name,
                "max_force": mu.max_force[m],
                "optimal_fiber_length": mu.optimal_fiber_length[m],
                "tendon_slack_length": mu.tendon_slack_length[m],
                "pennation_deg": mu.pennation[m].to_degrees(),
                "reference_length": mu.ref_length[m],
            })
        })
        .collect();
    println!("{}", serde_json::Value::Array(rows));
    ExitCode::SUCCESS
}

fn bench_step(model: &std::sync::Arc<sim::Model>, steps: u64, threads: usize) -> ExitCode {
    use std::time::Instant;
    let params = sim::SimParams::with_timestep(model.timestep);
    let nm = model.num_muscles();
    let e: Vec<Vec<f64>> = (0..10)
        .map(|k| {
            (0..nm)
                .map(|m| 0.02 + 0.01 * (((m + k) % 5) as f64))
                .collect()
        })
        .collect();
    let ready = std::sync::Barrier::new(threads);
    // One simulation's steps, timed from when every thread has made its simulation.
    let run = || -> Option<(Instant, Instant)> {
        let mut data = Data::new_shared(model);
        ready.wait();
        let start = Instant::now();
        for n in 0..steps {
            if n % 200 == 0 {
                data.reset(model);
            }
            sim::step(model, &params, &mut data, &e[(n % 10) as usize]).ok()?;
        }
        Some((start, Instant::now()))
    };
    let spans: Option<Vec<(Instant, Instant)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(run)).collect();
        handles
            .into_iter()
            .map(|h| h.join().ok().flatten())
            .collect()
    });
    let Some(spans) = spans else {
        return ExitCode::FAILURE;
    };
    let (Some(first), Some(last)) = (
        spans.iter().map(|s| s.0).min(),
        spans.iter().map(|s| s.1).max(),
    ) else {
        return ExitCode::FAILURE;
    };
    let total = steps.max(1) as f64 * threads as f64;
    let us = (last - first).as_secs_f64() * 1e6 / total;
    println!(
        "{}",
        serde_json::json!({ "steps": steps, "threads": threads, "us_per_step": us })
    );
    ExitCode::SUCCESS
}

/// Options of `sim-tool reach`.
struct Reach {
    force_scale: f64,
    axis: String,
    from: f64,
    to: f64,
    step: f64,
}

fn reach_table(model: &sim::Model, r: &Reach) -> ExitCode {
    use sim::env::spine::{SpineTarget, SpineTask};
    let positive = |x: f64| x.is_finite() && x > 0.0;
    let ordered = r.from.is_finite() && r.to.is_finite() && r.from <= r.to;
    if !positive(r.force_scale)
        || !positive(r.step)
        || !ordered
        || !["flexion", "lateral", "axial"].contains(&r.axis.as_str())
    {
        return usage();
    }
    let mut scaled = model.clone();
    scaled
        .muscles
        .max_force
        .iter_mut()
        .for_each(|f| *f *= r.force_scale);
    let Some(mut task) = SpineTask::new(&scaled) else {
        eprintln!("sim-tool: reach needs a model with bodies L1..L5");
        return ExitCode::FAILURE;
    };
    println!(
        "{} targets, muscle strength x{}: least moment residual over activations in [0, 1]",
        r.axis, r.force_scale
    );
    println!();
    println!(
        "| {} deg | residual N m | worst joint | passive N m | saturated | holdable |",
        r.axis
    );
    println!("|---:|---:|---|---:|---:|---|");
    let n = ((r.to - r.from) / r.step + 1e-9).floor() as usize;
    for k in 0..=n {
        let deg = r.from + k as f64 * r.step;
        let mut t = SpineTarget::default();
        match r.axis.as_str() {
            "flexion" => t.flexion_deg = deg,
            "lateral" => t.lateral_bending_deg = deg,
            _ => t.axial_rotation_deg = deg,
        }
        task.set_target(&scaled, t);
        let data = task.target_posture(&scaled);
        let h = match sim::statics::hold(&scaled, &data) {
            Ok(h) => h,
            Err(e) => {
                eprintln!("sim-tool: {deg} deg: {e}");
                return ExitCode::FAILURE;
            }
        };
        let held = h.holdable(sim::statics::HOLD_TOLERANCE);
        println!(
            "| {deg:.2} | {:.3} | {} | {:.1} | {} | {} |",
            h.residual_norm,
            if held {
                "-"
            } else {
                &scaled.springs.name[h.worst_spring.0]
            },
            h.passive_norm,
            h.saturated,
            if held { "yes" } else { "no" }
        );
    }
    ExitCode::SUCCESS
}

/// The JSON on stdin as a `T`; on failure the error is printed (`sim-tool: ...`) and `None`
/// returned.
fn read_stdin<T: serde::de::DeserializeOwned>() -> Option<T> {
    let mut text = String::new();
    let parsed = std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read stdin: {e}"))
        .and_then(|_| serde_json::from_str(&text).map_err(|e| format!("bad input: {e}")));
    parsed.map_err(|e| eprintln!("sim-tool: {e}")).ok()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CurveGrid {
    #[serde(default)]
    active: Vec<f64>,
    #[serde(default)]
    passive: Vec<f64>,
    #[serde(default)]
    velocity: Vec<f64>,
    #[serde(default)]
    tendon: Vec<f64>,
}

fn curves() -> ExitCode {
    use sim::muscle as mu;
    let Some(grid) = read_stdin::<CurveGrid>() else {
        return ExitCode::FAILURE;
    };
    let eval = |xs: &[f64], f: fn(f64) -> (f64, f64)| {
        let (v, d): (Vec<f64>, Vec<f64>) = xs.iter().map(|&x| f(x)).unzip();
        serde_json::json!({ "value": v, "slope": d })
    };
    let out = serde_json::json!({
        "active": eval(&grid.active, mu::active_force_length_and_slope),
        "passive": eval(&grid.passive, mu::passive_force_length_and_slope),
        "velocity": eval(&grid.velocity, mu::force_velocity_and_slope),
        "tendon": eval(&grid.tendon, mu::tendon_force_length_and_slope),
    });
    println!("{out}");
    ExitCode::SUCCESS
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MuscleSpec {
    max_force: f64,
    optimal_fiber_length: f64,
    tendon_slack_length: f64,
    pennation_deg: f64,
    vmax: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MuscleForceInput {
    muscle: MuscleSpec,
    samples: Vec<[f64; 3]>,
}

fn muscle_force() -> ExitCode {
    let Some(input) = read_stdin::<MuscleForceInput>() else {
        return ExitCode::FAILURE;
    };
    let m = &input.muscle;
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if !(positive(m.max_force)
        && positive(m.optimal_fiber_length)
        && positive(m.vmax)
        && m.tendon_slack_length.is_finite()
        && m.tendon_slack_length >= 0.0
        && (0.0..90.0).contains(&m.pennation_deg))
        || input.samples.iter().flatten().any(|x| !x.is_finite())
    {
        eprintln!("sim-tool: bad input: muscle parameters or samples out of range");
        return ExitCode::FAILURE;
    }
    let p = sim::muscle::MuscleParams {
        max_force: m.max_force,
        optimal_fiber_length: m.optimal_fiber_length,
        tendon_slack_length: m.tendon_slack_length,
        fiber_height: m.optimal_fiber_length * m.pennation_deg.to_radians().sin(),
        vmax: m.vmax,
    };
    let (mut rigid, mut lf, mut compliant, mut clf) = (vec![], vec![], vec![], vec![]);
    for &[l_mt, v_mt, a] in &input.samples {
        let t = sim::muscle::tendon_force(&p, l_mt, v_mt);
        rigid.push(t.total(a));
        lf.push(t.fiber_length);
        let eq = sim::muscle::compliant_tendon_force(&p, l_mt, a);
        compliant.push(eq.force);
        clf.push(eq.fiber_length);
    }
    let out = serde_json::json!({
        "rigid": rigid, "fiber_length": lf, "compliant": compliant, "compliant_fiber_length": clf,
    });
    println!("{out}");
    ExitCode::SUCCESS
}

/// Per-group sums of `tendon-effect`.
#[derive(Default, Clone)]
struct GroupSums {
    /// Rigid-hold active + passive force, N.
    rigid: f64,
    /// Compliant-tendon force at the rigid hold's activations, N.
    compliant: f64,
    /// Largest relative force change of one muscle carrying at least 1 % of its Fmax.
    worst_force: f64,
    /// Sum of activation x Fmax of the rigid hold and of the compliant hold, N.
    effort_rigid: f64,
    effort_compliant: f64,
    /// Largest activation change of one muscle between the holds.
    worst_activation: f64,
    /// Largest fiber shortening by the tendon, optimal lengths.
    worst_fiber_shift: f64,
}

/// Weight of the activations' squares in `tendon-effect`'s holds (least-effort holds; see
/// `sim::statics::hold_with_tendon_forces`).
const EFFORT: f64 = 1e-7;

fn tendon_effect(model: &sim::Model, force_scale: f64) -> ExitCode {
    use sim::env::spine::{SpineTarget, SpineTask};
    use sim::muscle::{compliant_tendon_force, tendon_force};
    if !(force_scale.is_finite() && force_scale > 0.0) {
        return usage();
    }
    let mut scaled = model.clone();
    scaled
        .muscles
        .max_force
        .iter_mut()
        .for_each(|f| *f *= force_scale);
    let model = &scaled;
    let Some(mut task) = SpineTask::new(model) else {
        eprintln!("sim-tool: tendon-effect needs a model with bodies L1..L5");
        return ExitCode::FAILURE;
    };
    let nm = model.num_muscles();
    let mut targets = Vec::new();
    for deg in [-30.0, -20.0, -10.0, -5.0, 5.0, 10.0, 20.0, 30.0] {
        targets.push(SpineTarget {
            flexion_deg: deg,
            ..SpineTarget::default()
        });
    }
    for deg in [-20.0, -10.0, 10.0, 20.0] {
        targets.push(SpineTarget {
            lateral_bending_deg: deg,
            ..SpineTarget::default()
        });
    }
    for deg in [-10.0, -5.0, 5.0, 10.0] {
        targets.push(SpineTarget {
            axial_rotation_deg: deg,
            ..SpineTarget::default()
        });
    }
    let mut sums = vec![GroupSums::default(); model.groups.len()];
    println!(
        "tendon-effect: muscle strength x{force_scale}; targets (flexion, lateral, axial deg)"
    );
    println!();
    println!(
        "| target | rigid residual N m | compliant residual N m | max activation rigid | \
         max activation compliant |"
    );
    println!("|---|---:|---:|---:|---:|");
    let mut held = 0;
    for t in &targets {
        task.set_target(model, *t);
        let data = task.target_posture(model);
        let solved = sim::statics::hold_rigid(model, &data, EFFORT)
            .and_then(|r| Ok((r, sim::statics::hold_compliant(model, &data, EFFORT)?)));
        let (rigid, compliant) = match solved {
            Ok(h) => h,
            Err(e) => {
                eprintln!("sim-tool: {e}");
                return ExitCode::FAILURE;
            }
        };
        let params: Vec<_> = (0..nm)
            .map(|m| sim::forward::muscle_params(model, m))
            .collect();
        let lengths = &data.muscle_length;
        let max_of = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        println!(
            "| {:.0}, {:.0}, {:.0} | {:.2e} | {:.2e} | {:.3} | {:.3} |",
            t.flexion_deg,
            t.lateral_bending_deg,
            t.axial_rotation_deg,
            rigid.residual_norm,
            compliant.residual_norm,
            max_of(&rigid.activation),
            max_of(&compliant.activation)
        );
        if !rigid.holdable(sim::statics::HOLD_TOLERANCE) {
            continue;
        }
        held += 1;
        for m in 0..nm {
            let p = &params[m];
            let g = &mut sums[model.muscles.group[m]];
            let ar = rigid.activation[m];
            let fr = tendon_force(p, lengths[m], 0.0);
            let eq = compliant_tendon_force(p, lengths[m], ar);
            let f_r = fr.total(ar);
            g.rigid += f_r;
            g.compliant += eq.force;
            if f_r > 0.01 * p.max_force {
                g.worst_force = g.worst_force.max((eq.force - f_r).abs() / f_r);
            }
            g.worst_fiber_shift = g.worst_fiber_shift.max(fr.fiber_length - eq.fiber_length);
            g.effort_rigid += ar * p.max_force;
            g.effort_compliant += compliant.activation[m] * p.max_force;
            g.worst_activation = g.worst_activation.max((compliant.activation[m] - ar).abs());
        }
    }
    println!();
    println!(
        "{held} of {} targets held with rigid tendons; per group over those holds:",
        targets.len()
    );
    println!();
    println!(
        "| group | Ls/Lopt (median) | rigid force N | compliant force at the same activations | \
         change | worst muscle | fiber shift Lopt (max) | effort rigid N | effort compliant | \
         change | max activation change |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (gi, g) in sums.iter().enumerate() {
        let mut rho: Vec<f64> = (0..nm)
            .filter(|&m| model.muscles.group[m] == gi)
            .map(|m| model.muscles.tendon_slack_length[m] / model.muscles.optimal_fiber_length[m])
            .collect();
        rho.sort_by(f64::total_cmp);
        let median = rho.get(rho.len() / 2).copied().unwrap_or(f64::NAN);
        let pct = |x: f64, y: f64| {
            if y > 0.0 {
                format!("{:+.1} %", 100.0 * (x - y) / y)
            } else {
                "-".into()
            }
        };
        println!(
            "| {} | {median:.2} | {:.0} | {:.0} | {} | {:.1} % | {:.3} | {:.0} | {:.0} | {} | {:.3} |",
            model.groups[gi].name,
            g.rigid,
            g.compliant,
            pct(g.compliant, g.rigid),
            100.0 * g.worst_force,
            g.worst_fiber_shift,
            g.effort_rigid,
            g.effort_compliant,
            pct(g.effort_compliant, g.effort_rigid),
            g.worst_activation
        );
    }
    ExitCode::SUCCESS
}
