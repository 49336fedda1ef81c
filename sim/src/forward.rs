//! The forward stage: from the state (poses, velocities, activations) to everything derived from
//! it: kinematic-body poses, muscle paths, lengths, length Jacobians, speeds and forces.

use nalgebra::Vector3;

use crate::data::Data;
use crate::model::file::TendonModel;
use crate::model::BodyId;
use crate::muscle::{compliant_tendon_parts, tendon_parts_batch, MuscleArrays, MuscleParams};
use crate::path::{compute_path, Link};
use crate::Model;

/// Parameters of muscle `m` for the force functions.
#[inline]
pub fn muscle_params(model: &Model, m: usize) -> MuscleParams {
    let mu = &model.muscles;
    let lopt = mu.optimal_fiber_length[m];
    MuscleParams {
        max_force: mu.max_force[m],
        optimal_fiber_length: lopt,
        tendon_slack_length: mu.tendon_slack_length[m],
        fiber_height: mu.fiber_height[m],
        vmax: model.muscle_defaults.max_contraction_velocity,
    }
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

/// Recompute muscle paths, lengths, length Jacobians and touched-body masks from `data.poses`.
pub fn path_update(model: &Model, data: &mut Data) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        unsafe { path_update_avx(model, data) };
        return;
    }
    path_update_inline(model, data);
}

/// [`path_update`] built for AVX (the same operations; wider registers and three-operand
/// instructions, so fewer of them).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn path_update_avx(model: &Model, data: &mut Data) {
    path_update_inline(model, data);
}

#[inline(always)]
fn path_update_inline(model: &Model, data: &mut Data) {
    let nv = model.nv();
    data.force_map.update(model, &data.poses);
    for m in 0..model.num_muscles() {
        let (start, end) = (data.path_slot[m], data.path_slot[m + 1]);
        let row = &mut data.length_jacobian[m * nv..(m + 1) * nv];
        // Outside its reach the row is zero for good (never written).
        let reach = data.reach[m];
        for_blocks(reach, |b| row[b..b + 6].fill(0.0));
        let out = &mut data.path_points[start..end];
        if data.points_only[m] {
            let points = &data.straight_points[start..end];
            let length = straight_path(model, &data.poses, &data.force_map, points, out, row);
            data.path_count[m] = end - start;
            data.muscle_length[m] = length;
            data.touched[m] = touched_blocks(reach, row);
            continue;
        }
        let (count, length) = compute_path(model, &data.poses, m, out);
        data.path_count[m] = count;
        data.muscle_length[m] = length;
        for i in start..start + count.saturating_sub(1) {
            let (a, b) = (&data.path_points[i], &data.path_points[i + 1]);
            // A segment between two points of one rigid body pulls that body against itself:
            // its force and moment cancel exactly, so it adds nothing to the Jacobian.
            if a.link != Link::Straight || a.body == b.body {
                continue;
            }
            let d = b.position - a.position;
            let n = d.norm();
            if n < 1e-12 {
                continue;
            }
            let u: Vector3<f64> = d * (1.0 / n);
            data.force_map.add(model, b.body, &b.position, &u, row);
            data.force_map.add(model, a.body, &a.position, &(-u), row);
        }
        data.touched[m] = touched_blocks(reach, row);
    }
}

/// The blocks of `reach` where `row` is not zero, as a mask.
#[inline(always)]
fn touched_blocks(reach: u64, row: &[f64]) -> u64 {
    let mut mask = 0u64;
    for_blocks(reach, |b| {
        if row[b..b + 6].iter().any(|x| *x != 0.0) {
            mask |= 1 << (b / 6);
        }
    });
    mask
}

/// For a muscle whose path is points only (no wrap surface): its path points into `out`, its
/// length Jacobian added to `row` (zero on entry), and its length.
/// One pass over the points, with the same arithmetic as [`compute_path`] followed by the
/// segment loop of [`path_update`], so the same bits.
#[inline(always)]
fn straight_path(
    model: &Model,
    poses: &[crate::kinematics::Pose],
    force_map: &crate::coords::ForceMap,
    points: &[(BodyId, Vector3<f64>)],
    out: &mut [crate::path::PathPoint],
    row: &mut [f64],
) -> f64 {
    let mut length = 0.0;
    let last = points.len() - 1;
    for (k, (&(body, local), slot)) in points.iter().zip(out.iter_mut()).enumerate() {
        *slot = crate::path::PathPoint {
            position: poses[body.0].point(&local),
            body,
            link: if k < last { Link::Straight } else { Link::End },
        };
    }
    for k in 1..points.len() {
        let (a, b) = (&out[k - 1], &out[k]);
        let d = b.position - a.position;
        let n = d.norm();
        length += n;
        if a.body == b.body || n < 1e-12 {
            continue;
        }
        let u: Vector3<f64> = d * (1.0 / n);
        force_map.add(model, b.body, &b.position, &u, row);
        force_map.add(model, a.body, &a.position, &(-u), row);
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
    path_update(model, data);
    muscle_forces(model, data);
}

/// Muscle lengthening speeds (`J u`) and forces with their derivatives, from the lengths and
/// length Jacobians of [`path_update`] and the state's velocities and activations.
#[inline(never)]
fn muscle_forces(model: &Model, data: &mut Data) {
    let nv = model.nv();
    let mut u = std::mem::take(&mut data.velocity);
    gather_velocity(model, data, &mut u);
    for m in 0..model.num_muscles() {
        let row = &data.length_jacobian[m * nv..(m + 1) * nv];
        // J u over the touched blocks only (the row is zero elsewhere), in index order.
        let mut ldot = 0.0;
        let mut mask = data.touched[m];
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
        data.muscle_velocity[m] = ldot;
    }
    data.velocity = u;
    match model.muscle_defaults.tendon {
        TendonModel::Rigid => tendon_parts_batch(
            &muscle_arrays(model),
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
    for m in 0..model.num_muscles() {
        let parts = &data.muscle_parts[m];
        data.muscle_active_gain[m] = parts.gain;
        data.muscle_passive_force[m] = parts.passive;
        data.muscle_force[m] = parts.force(data.activation[m]);
        data.fiber_length[m] = parts.fiber_length;
    }
}
