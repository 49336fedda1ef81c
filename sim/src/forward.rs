//! The forward stage: from the state (poses, velocities, activations) to everything derived from
//! it: kinematic-body poses, muscle paths, lengths, length Jacobians, speeds and forces.

use nalgebra::Vector3;

use crate::avx::avx_dispatch;
use crate::coords::Target;
use crate::data::Data;
use crate::model::file::TendonModel;
use crate::model::{BodyId, PathElement};
use crate::muscle::{compliant_tendon_parts, tendon_parts_batch, MuscleArrays, MuscleParams};
use crate::path::{Link, SurfaceFrame};
use crate::Model;

/// Parameters of muscle `m` for the force functions.
#[inline]
pub fn muscle_params(model: &Model, m: usize) -> MuscleParams {
    muscle_arrays(model).get(m)
}

/// Every muscle's parameters as arrays, for the force functions that take many muscles at once.
#[inline]
pub fn muscle_arrays(model: &Model) -> MuscleArrays<'_> {
    let mu = &model.muscles;
    MuscleArrays {
        max_force: &mu.max_force,
        optimal_fiber_length: &mu.optimal_fiber_length,
        tendon_slack_length: &mu.tendon_slack_length,
        fiber_height: &mu.fiber_height,
        vmax: model.muscle_defaults.max_contraction_velocity,
    }
}

avx_dispatch! {
    /// Recompute muscle paths, lengths, length Jacobians and touched-body masks from
    /// `data.poses`.
    pub fn path_update via path_update_avx => path_update_inline(model: &Model, data: &mut Data)
}

avx_dispatch! {
    /// [`path_update`] and the muscles' lengthening speeds (`J u`, from the state's velocities),
    /// each speed taken right after its muscle's Jacobian row, while the row is in cache.
    #[inline(never)]
    fn paths_and_speeds via paths_and_speeds_avx => paths_and_speeds_inline(model: &Model, data: &mut Data)
}

#[inline(always)]
fn path_update_inline(model: &Model, data: &mut Data) {
    path_stage::<false>(model, data);
}

#[inline(always)]
fn paths_and_speeds_inline(model: &Model, data: &mut Data) {
    path_stage::<true>(model, data);
}

/// The path stage: paths, lengths, length Jacobians and touched masks, and with `SPEEDS` the
/// lengthening speeds as well.
#[inline(always)]
fn path_stage<const SPEEDS: bool>(model: &Model, data: &mut Data) {
    let nv = model.nv();
    data.force_map.update(model, &data.poses);
    // The generalized velocities (`qdot`), for the speeds (in the step's scratch vector).
    let mut qdot = Vec::new();
    if SPEEDS {
        qdot = std::mem::take(&mut data.velocity);
        gather_velocity(model, data, &mut qdot);
    }
    // The arrays the three passes read and write (borrowed apart).
    let Data {
        poses,
        force_map,
        wrap_frames,
        path_scratch,
        layout,
        muscle_length,
        muscle_velocity,
        length_jacobian,
        touched,
        ..
    } = data;
    let crate::layout::Layout {
        path_slot,
        reach,
        points_only,
        straight_points,
        one_segment,
        point_paths,
        general_paths,
        ..
    } = &**layout;
    let (poses, force_map) = (&poses[..], &*force_map);
    one_segment.update(
        poses,
        force_map,
        muscle_length,
        touched,
        length_jacobian,
        nv,
        SPEEDS.then_some((&qdot[..], &mut muscle_velocity[..])),
    );
    point_paths.update(
        poses,
        force_map,
        reach,
        muscle_length,
        touched,
        length_jacobian,
        nv,
        SPEEDS.then_some((&qdot[..], &mut muscle_velocity[..])),
    );
    if !general_paths.is_empty() {
        for (frame, ws) in wrap_frames.iter_mut().zip(&model.wraps) {
            *frame = SurfaceFrame::of(ws, poses);
        }
    }
    for &m in general_paths {
        let (start, end) = (path_slot[m], path_slot[m + 1]);
        let reach = reach[m];
        let row = &mut length_jacobian[m * nv..(m + 1) * nv];
        // Outside its reach the row is zero for good (never written).
        for_blocks(reach, |b| row[b..b + 6].fill(0.0));
        muscle_length[m] = if points_only[m] {
            let out = &mut path_scratch[..end - start];
            straight_path(
                model,
                poses,
                force_map,
                &straight_points[start..end],
                out,
                row,
            )
        } else {
            wrapping_path(model, poses, force_map, wrap_frames, m, row)
        };
        touched[m] = touched_blocks(reach, row);
        if SPEEDS {
            muscle_velocity[m] = row_speed(row, touched[m], &qdot);
        }
    }
    if SPEEDS {
        data.velocity = qdot;
    }
}

/// A muscle's lengthening speed `row . u` over its touched blocks only (the row is zero
/// elsewhere), in index order.
#[inline(always)]
pub(crate) fn row_speed(row: &[f64], touched: u64, u: &[f64]) -> f64 {
    let mut ldot = 0.0;
    let mut mask = touched;
    while mask != 0 {
        let b = 6 * mask.trailing_zeros() as usize;
        let (r6, u6): (&[f64; 6], &[f64; 6]) = (
            row[b..b + 6].try_into().expect("six"),
            u[b..b + 6].try_into().expect("six"),
        );
        for k in 0..6 {
            ldot += r6[k] * u6[k];
        }
        mask &= mask - 1;
    }
    ldot
}

/// The blocks of `reach` where `row` is not zero, as a mask.
#[inline(always)]
pub(crate) fn touched_blocks(reach: u64, row: &[f64]) -> u64 {
    let mut mask = 0u64;
    for_blocks(reach, |b| {
        if row[b..b + 6].iter().any(|x| *x != 0.0) {
            mask |= 1 << (b / 6);
        }
    });
    mask
}

/// A point of a path of points only, unpacked for the forward stage (built once per model).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StraightPoint {
    /// The body it is fixed to.
    pub body: BodyId,
    /// Its position in body coordinates.
    pub local: Vector3<f64>,
    /// Where a force at it goes (`Target::of` its body).
    pub target: Target,
}

/// For a muscle whose path is points only (no wrap surface): its path points into `out`, its
/// length Jacobian added to `row` (zero on entry), and its length.
/// One pass over the points, with the same arithmetic as [`compute_path`] followed by the
/// segment loop of [`path_update`], so the same bits.
#[inline(always)]
pub(crate) fn straight_path(
    model: &Model,
    poses: &[crate::kinematics::Pose],
    force_map: &crate::coords::ForceMap,
    points: &[StraightPoint],
    out: &mut [crate::path::PathPoint],
    row: &mut [f64],
) -> f64 {
    let mut length = 0.0;
    let last = points.len() - 1;
    for (k, (p, slot)) in points.iter().zip(out.iter_mut()).enumerate() {
        *slot = crate::path::PathPoint {
            position: poses[p.body.0].point(&p.local),
            body: p.body,
            link: if k < last { Link::Straight } else { Link::End },
        };
    }
    let add = |p: &StraightPoint, r: &Vector3<f64>, f: &Vector3<f64>, row: &mut [f64]| {
        force_map.add_to(p.target, model, p.body, r, f, row);
    };
    for (pts, pair) in points.windows(2).zip(out.windows(2)) {
        let (a, b) = (&pair[0], &pair[1]);
        let d = b.position - a.position;
        let n = d.norm();
        length += n;
        if a.body == b.body || n < 1e-12 {
            continue;
        }
        let u: Vector3<f64> = d * (1.0 / n);
        add(&pts[1], &b.position, &u, row);
        add(&pts[0], &a.position, &(-u), row);
    }
    length
}

/// For a muscle whose path wraps: its length, and its length Jacobian added to `row` (zero on
/// entry), with the surfaces' frames `frames` at `poses`. One pass over the path, with the same
/// arithmetic as [`compute_path`] followed by a loop over its straight segments in order (each
/// segment between two bodies adding its far end's force, then its near end's), so the same
/// bits; each segment's length is taken once for both, and a wrap's next point once for the
/// wrap and the segment after it.
#[inline(always)]
fn wrapping_path(
    model: &Model,
    poses: &[crate::kinematics::Pose],
    force_map: &crate::coords::ForceMap,
    frames: &[SurfaceFrame],
    m: usize,
    row: &mut [f64],
) -> f64 {
    // A straight segment from (a, on body ab) to (b, on bb): its length, and its forces.
    #[inline(always)]
    fn segment(
        (model, force_map): (&Model, &crate::coords::ForceMap),
        row: &mut [f64],
        (a, ab): (&Vector3<f64>, BodyId),
        (b, bb): (&Vector3<f64>, BodyId),
    ) -> f64 {
        let d = b - a;
        let n = d.norm();
        // A segment between two points of one rigid body pulls that body against itself: its
        // force and moment cancel exactly, so it adds nothing to the Jacobian.
        if ab == bb || n < 1e-12 {
            return n;
        }
        let u: Vector3<f64> = d * (1.0 / n);
        force_map.add(model, bb, b, &u, row);
        force_map.add(model, ab, a, &(-u), row);
        n
    }
    let maps = (model, force_map);
    let elems = model.muscles.path_of(m);
    let mut length = 0.0;
    // The last point so far (the first point of the next straight segment), and the world
    // position of the point after a wrap, taken for the wrap.
    let mut last: Option<(Vector3<f64>, BodyId)> = None;
    let mut ahead: Option<Vector3<f64>> = None;
    let mut k = 0usize;
    while k < elems.len() {
        match elems[k] {
            PathElement::Point { body, local } => {
                let position = ahead.take().unwrap_or_else(|| poses[body.0].point(&local));
                if let Some((a, ab)) = last {
                    length += segment(maps, row, (&a, ab), (&position, body));
                }
                last = Some((position, body));
            }
            PathElement::Wrap { surface, side } => {
                // Validation guarantees a point before and after.
                let (PathElement::Point { body, local }, Some((prev, pb))) = (elems[k + 1], last)
                else {
                    unreachable!("validated: a point before and after every wrap");
                };
                let next = poses[body.0].point(&local);
                ahead = Some(next);
                let ws = &model.wraps[surface.0];
                if let Some(w) = frames[surface.0].wrap(ws, side.as_ref(), &prev, &next) {
                    length += segment(maps, row, (&prev, pb), (&w.t1, ws.body)) + w.arc_length;
                    last = Some((w.t2, ws.body));
                }
            }
        }
        k += 1;
    }
    length
}

/// `f(6 k)` for each set bit k of `mask`, lowest first.
#[inline(always)]
fn for_blocks(mask: u64, mut f: impl FnMut(usize)) {
    let mut mi = mask;
    while mi != 0 {
        f(6 * mi.trailing_zeros() as usize);
        mi &= mi - 1;
    }
}

/// Generalized velocity vector of the current state into `out` (`nv` long).
pub fn gather_velocity(model: &Model, data: &Data, out: &mut [f64]) {
    for k in 0..model.num_dynamic() {
        let (v, w) = (data.com_velocity[k], data.angular_velocity[k]);
        out[6 * k..6 * k + 3].copy_from_slice(v.as_slice());
        out[6 * k + 3..6 * k + 6].copy_from_slice(w.as_slice());
    }
}

/// Bring every derived quantity up to date with the state (MuJoCo's `mj_forward`).
pub fn forward(model: &Model, data: &mut Data) {
    data.update_kinematic_bodies(model);
    forward_muscles(model, data);
}

/// The muscles' part of [`forward`], with the kinematic bodies already placed: paths, lengths,
/// speeds, length Jacobians and forces (most of a step's time; a step can leave it for later,
/// `integrator::step_in_range_deferred`).
pub fn forward_muscles(model: &Model, data: &mut Data) {
    paths_and_speeds(model, data);
    muscle_forces(model, data);
}

avx_dispatch! {
    /// Muscle forces with their derivatives, from the lengths and speeds of
    /// [`paths_and_speeds`] and the state's activations.
    #[inline(never)]
    fn muscle_forces via muscle_forces_avx => muscle_forces_inline(model: &Model, data: &mut Data)
}

#[inline(always)]
fn muscle_forces_inline(model: &Model, data: &mut Data) {
    match model.muscle_defaults.tendon {
        TendonModel::Rigid => tendon_parts_batch(
            &muscle_arrays(model),
            &data.layout.muscle_scales,
            &data.muscle_length,
            &data.muscle_velocity,
            &mut data.muscle_parts,
        ),
        TendonModel::Compliant => {
            for m in 0..model.num_muscles() {
                data.muscle_parts[m] = compliant_tendon_parts(
                    &muscle_params(model, m),
                    data.muscle_length[m],
                    data.muscle_velocity[m],
                    data.activation[m],
                );
            }
        }
    }
    let forces = data.muscle_force.iter_mut();
    for (force, (parts, &act)) in forces.zip(data.muscle_parts.iter().zip(&data.activation)) {
        *force = parts.force(act);
    }
}

/// Test helper: muscle `m`'s path points, length, Jacobian row, touched mask and lengthening
/// speed in `data` equal, bit for bit, what the general pass over its path points
/// ([`straight_path`], [`row_speed`]) gives (for the grouped passes' tests).
#[cfg(test)]
pub(crate) fn assert_matches_straight_path(model: &Model, data: &Data, m: usize) {
    let nv = model.nv();
    let (a, b) = (data.path_slots()[m], data.path_slots()[m + 1]);
    let mut out = vec![crate::path::PathPoint::default(); b - a];
    let mut row = vec![0.0; nv];
    let length = straight_path(
        model,
        &data.poses,
        &data.force_map,
        &data.layout.straight_points[a..b],
        &mut out,
        &mut row,
    );
    assert_eq!(data.muscle_path(model, m), out, "muscle {m}");
    assert_eq!(
        data.muscle_length[m].to_bits(),
        length.to_bits(),
        "muscle {m}"
    );
    let mine = &data.length_jacobian[m * nv..(m + 1) * nv];
    let bits = |r: &[f64]| r.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(mine), bits(&row), "muscle {m}");
    let nonzero = (0..nv / 6).filter(|&k| row[6 * k..6 * k + 6].iter().any(|x| *x != 0.0));
    let mask = nonzero.fold(0u64, |acc, k| acc | 1 << k);
    assert_eq!(data.touched[m], mask, "muscle {m}");
    // The lengthening speed: the row times the state's velocities over the touched blocks, in
    // order, as the general pass sums it.
    let mut u = vec![0.0; nv];
    gather_velocity(model, data, &mut u);
    let speed = row_speed(&row, mask, &u);
    assert_eq!(
        data.muscle_velocity[m].to_bits(),
        speed.to_bits(),
        "muscle {m}: speed"
    );
}

/// Test helper: thirty steps of `data` at excitations that bend the spine into varied postures,
/// `check` called after each (for the grouped passes' tests against the general pass).
#[cfg(test)]
pub(crate) fn at_bent_postures(model: &Model, data: &mut Data, mut check: impl FnMut(&Data)) {
    let params = crate::SimParams::with_timestep(model.timestep);
    let nm = model.num_muscles();
    for s in 0..30 {
        let e: Vec<f64> = (0..nm)
            .map(|m| ((m * 31 + s * 7) % 19) as f64 / 18.0)
            .collect();
        crate::step(model, &params, data, &e).expect("step");
        assert!(data.divergence.is_none());
        check(data);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The muscle forces built for AVX give the bits of their portable build (the same source).
    #[test]
    fn avx_build_of_the_muscle_forces_is_bit_identical_to_the_portable_one() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = crate::SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        for s in 0..20 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 13 + s * 5) % 17) as f64 / 16.0)
                .collect();
            crate::step(&model, &params, &mut data, &e).expect("step");
            if s % 5 != 4 {
                continue;
            }
            let mut portable = data.clone();
            muscle_forces(&model, &mut data);
            muscle_forces_inline(&model, &mut portable);
            let bits = |d: &Data| {
                (d.muscle_velocity
                    .iter()
                    .chain(&d.muscle_force)
                    .chain(d.muscle_parts.iter().map(|p| &p.fiber_length)))
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
            };
            assert_eq!(bits(&data), bits(&portable), "step {s}");
            assert!(data.muscle_force.iter().any(|f| *f > 0.0));
        }
    }

    /// The path points a snapshot computes again ([`Data::muscle_path`]) are the ones the step
    /// took its lengths from: along every muscle of points only (one-segment groups included),
    /// their segments add up to the step's length bit for bit, and every muscle's path runs
    /// from its first to its last point.
    #[test]
    fn paths_computed_again_give_the_steps_lengths() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = crate::SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        for s in 0..15 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 5 + s * 11) % 13) as f64 / 12.0)
                .collect();
            crate::step(&model, &params, &mut data, &e).expect("step");
        }
        let mut points_only = 0;
        for m in 0..nm {
            let path = data.muscle_path(&model, m);
            let slots = data.path_slots()[m + 1] - data.path_slots()[m];
            assert!(path.len() >= 2 && path.len() <= slots, "muscle {m}");
            assert_eq!(path.last().map(|p| p.link), Some(Link::End), "muscle {m}");
            if !data.layout.points_only[m] {
                continue;
            }
            points_only += 1;
            assert_eq!(path.len(), slots, "muscle {m}");
            let mut length = 0.0;
            for pair in path.windows(2) {
                length += (pair[1].position - pair[0].position).norm();
            }
            assert_eq!(
                length.to_bits(),
                data.muscle_length[m].to_bits(),
                "muscle {m}"
            );
        }
        assert!(points_only > 150, "{points_only} muscles of points only");
    }

    /// The wrapping paths' single pass ([`wrapping_path`]) gives each wrapping muscle the length
    /// of [`compute_path`] bit for bit, and a length Jacobian row whose product with a velocity
    /// is the rate of change of that length: central differences of `compute_path`'s length
    /// along the motion, the kinematic bodies following, to 1e-7 of the rate's scale.
    #[test]
    fn wrapping_rows_are_the_derivative_of_their_lengths() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let nv = model.nv();
        let mut data = Data::new(&model);
        let mut checked = 0;
        at_bent_postures(&model, &mut data, |data| {
            if data.steps % 10 != 0 {
                return;
            }
            // A velocity of every dynamic body (m/s and rad/s), the poses moved by +-eps of it.
            let u: Vec<f64> = (0..nv).map(|i| ((i * 7 % 11) as f64 - 5.0) / 5.0).collect();
            let eps = 1e-6;
            let moved = |sign: f64| {
                let mut d = data.clone();
                let params = crate::SimParams::with_timestep(sign * eps);
                crate::integrator::integrate(&model, &params, &mut d, &u);
                d.update_kinematic_bodies(&model);
                d.poses
            };
            let (plus, minus) = (moved(1.0), moved(-1.0));
            for &m in &data.layout.general_paths {
                if data.layout.points_only[m] {
                    continue;
                }
                let mut out = vec![crate::path::PathPoint::default(); 64];
                let length = |poses: &[crate::kinematics::Pose], out: &mut [_]| {
                    crate::path::compute_path(&model, poses, m, out).1
                };
                assert_eq!(
                    length(&data.poses, &mut out).to_bits(),
                    data.muscle_length[m].to_bits(),
                    "muscle {m}"
                );
                let row = &data.length_jacobian[m * nv..(m + 1) * nv];
                let rate: f64 = row.iter().zip(&u).map(|(j, v)| j * v).sum();
                let fd = (length(&plus, &mut out) - length(&minus, &mut out)) / (2.0 * eps);
                let scale: f64 = row.iter().zip(&u).map(|(j, v)| (j * v).abs()).sum();
                assert!(
                    (rate - fd).abs() <= 1e-7 * scale.max(1e-3),
                    "muscle {m}: J u = {rate}, finite differences {fd}"
                );
                checked += 1;
            }
        });
        assert!(checked >= 3 * 28, "{checked} wrapping rows checked");
    }

    /// The speeds taken beside the paths (`paths_and_speeds`, AVX and portable builds) are the
    /// bits of `J u` over each muscle's touched blocks taken after the whole path stage, and the
    /// paths and rows are the bits of [`path_update`]'s.
    #[test]
    fn speeds_beside_the_paths_are_the_bits_of_j_u_after_them() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = crate::SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let (nm, nv) = (model.num_muscles(), model.nv());
        let mut u = vec![0.0; nv];
        for s in 0..12 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 7 + s * 3) % 11) as f64 / 10.0)
                .collect();
            crate::step(&model, &params, &mut data, &e).expect("step");
            let mut portable = data.clone();
            paths_and_speeds_inline(&model, &mut portable);
            let mut paths_only = data.clone();
            paths_only.muscle_velocity.fill(f64::NAN);
            path_update(&model, &mut paths_only);
            gather_velocity(&model, &data, &mut u);
            for m in 0..nm {
                let row = &data.length_jacobian[m * nv..(m + 1) * nv];
                let want = row_speed(row, data.touched[m], &u);
                assert_eq!(
                    data.muscle_velocity[m].to_bits(),
                    want.to_bits(),
                    "muscle {m}"
                );
                assert_eq!(
                    portable.muscle_velocity[m].to_bits(),
                    want.to_bits(),
                    "muscle {m}"
                );
                assert!(
                    paths_only.muscle_velocity[m].is_nan(),
                    "path_update leaves speeds"
                );
            }
            let bits = |d: &[f64]| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&paths_only.length_jacobian),
                bits(&data.length_jacobian)
            );
            assert_eq!(bits(&paths_only.muscle_length), bits(&data.muscle_length));
            assert!(data.muscle_velocity.iter().any(|v| *v != 0.0), "step {s}");
        }
    }
}
