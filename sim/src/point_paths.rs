//! Muscles whose paths are points only and that share their bodies point by point (the left and
//! right fascicles of one muscle, mostly), done four at a time for the forward stage
//! ([`crate::forward::path_update`]): the multi-point paths and the two-point paths between two
//! dynamic bodies, that is, the point-only paths that [`crate::one_segment`] does not take and
//! that touch no kinematic body.
//!
//! The four lanes of a group share the bodies of each point, so the poses and centres of mass are
//! shared and only the attachment points differ: the points' body coordinates are kept lane by
//! lane. Each lane does the operations of the general pass (`forward::straight_path`) in the same
//! order: the points' world positions, then segment by segment the length and, for a segment
//! between two bodies, the force and moment of each end, the far end first, added to the end's
//! block of the length Jacobian row. The sums are kept per block in the lanes (from zero, in
//! the segments' order, as the row's entries take them) and written to each muscle's row at the
//! end, so the results are the same bits.

use nalgebra::Vector3;

use crate::coords::{ForceMap, Target};
use crate::forward::{row_speed, touched_blocks, StraightPoint};
use crate::kinematics::Pose;
use crate::lanes::{lanes, moment, norm, transform};
use crate::model::BodyId;

/// Muscles per group (one AVX register of lanes; groups of two in four lanes took less time
/// than in two, docs/benchmarks.md).
const LANES: usize = 4;

/// Most distinct dynamic bodies a grouped path may touch (a longer signature stays on the
/// general pass).
const MAX_BLOCKS: usize = 6;

/// A point of a group's paths: the body all `N` lanes' points are on.
#[derive(Debug, Clone)]
struct GroupPoint<const N: usize> {
    /// The body.
    body: BodyId,
    /// Which of the group's blocks a force on it goes to (`None`: the body absorbs it).
    block: Option<usize>,
    /// Body coordinates of each lane's point, by component.
    local: [[f64; N]; 3],
}

/// Up to `N` muscles whose paths are points only, on the same bodies point by point.
#[derive(Debug, Clone)]
struct Group<const N: usize> {
    /// The muscles (the first `len` entries).
    muscles: [usize; N],
    /// How many lanes hold a muscle (the others repeat lane 0 and are not written back).
    len: usize,
    /// The path points in order.
    points: Vec<GroupPoint<N>>,
    /// First generalized velocity of each block the paths reach, in order of first appearance.
    offsets: Vec<usize>,
}

/// The grouped point-only muscles of a model (built once per model).
#[derive(Debug, Clone, Default)]
pub(crate) struct PointPathGroups {
    groups: Vec<Group<LANES>>,
    /// Per muscle: true when a group handles it, `[n_muscles]`.
    pub(crate) member: Vec<bool>,
}

impl PointPathGroups {
    /// The groups of the muscles whose paths are points only (`points_only`, their points in
    /// `points[path_slot[m]..path_slot[m + 1]]`), that `taken` leaves and whose points are on
    /// dynamic or fixed bodies only, grouped by the bodies of their points. A path alone in its
    /// signature is grouped too (its lane arithmetic is still vector arithmetic).
    pub(crate) fn new(
        path_slot: &[usize],
        points_only: &[bool],
        points: &[StraightPoint],
        taken: &[bool],
    ) -> Self {
        let nm = points_only.len();
        let mut member = vec![false; nm];
        // The bodies and targets of a path's points, and its muscles, in order of first
        // appearance.
        let mut keys: Vec<Vec<(BodyId, Target)>> = Vec::new();
        let mut lists: Vec<Vec<usize>> = Vec::new();
        for m in (0..nm).filter(|&m| points_only[m] && !taken[m]) {
            let pts = &points[path_slot[m]..path_slot[m + 1]];
            if pts.len() < 2 || pts.iter().any(|p| p.target == Target::Kinematic) {
                continue;
            }
            let key: Vec<(BodyId, Target)> = pts.iter().map(|p| (p.body, p.target)).collect();
            if block_offsets(&key).len() > MAX_BLOCKS {
                continue;
            }
            member[m] = true;
            match keys.iter().position(|k| *k == key) {
                Some(i) => lists[i].push(m),
                None => {
                    keys.push(key);
                    lists.push(vec![m]);
                }
            }
        }
        let groups = (keys.iter().zip(&lists))
            .flat_map(|(key, list)| {
                list.chunks(LANES)
                    .map(|c| Group::new(key, c, path_slot, points))
            })
            .collect();
        Self { groups, member }
    }

    /// Lengths, length Jacobian rows (`nv` wide), touched masks and, with `speeds` (the
    /// generalized velocities and the muscles' speeds), lengthening speeds of the grouped
    /// muscles, from `poses` and the centres of mass of `force_map`. Each grouped muscle's row
    /// is written on its reach blocks (`reach`: the blocks of its points' dynamic bodies), so
    /// the caller zeroes nothing for it. (The path points are not kept:
    /// [`crate::Data::muscle_path`].)
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn update(
        &self,
        poses: &[Pose],
        force_map: &ForceMap,
        reach: &[u64],
        muscle_length: &mut [f64],
        touched: &mut [u64],
        jacobian: &mut [f64],
        nv: usize,
        mut speeds: Option<(&[f64], &mut [f64])>,
    ) {
        // The blocks' sums, zero between groups (each group zeroes the blocks it used).
        let mut acc = [[[0.0; LANES]; 6]; MAX_BLOCKS];
        for g in &self.groups {
            let length = lane_sums(g, poses, force_map, &mut acc);
            for l in 0..g.len {
                let m = g.muscles[l];
                muscle_length[m] = length[l];
                let row = &mut jacobian[m * nv..(m + 1) * nv];
                for (b, &o) in g.offsets.iter().enumerate() {
                    let dst: &mut [f64; 6] = (&mut row[o..o + 6]).try_into().expect("six");
                    for k in 0..6 {
                        dst[k] = acc[b][k][l];
                    }
                }
                touched[m] = touched_blocks(reach[m], row);
                if let Some((u, speed)) = speeds.as_mut() {
                    speed[m] = row_speed(row, touched[m], u);
                }
            }
            for sums in &mut acc[..g.offsets.len()] {
                *sums = [[0.0; LANES]; 6];
            }
        }
    }
}

impl<const N: usize> Group<N> {
    /// The group of `chunk` (at most `N` muscles of signature `key`; the lanes beyond repeat
    /// its first).
    fn new(
        key: &[(BodyId, Target)],
        chunk: &[usize],
        path_slot: &[usize],
        points: &[StraightPoint],
    ) -> Self {
        let offsets = block_offsets(key);
        let lane = |l: usize| chunk[if l < chunk.len() { l } else { 0 }];
        let group_points = key
            .iter()
            .enumerate()
            .map(|(k, &(body, target))| GroupPoint {
                body,
                block: match target {
                    Target::Dynamic(o) => offsets.iter().position(|x| *x == o),
                    _ => None,
                },
                local: std::array::from_fn(|i| {
                    std::array::from_fn(|l| points[path_slot[lane(l)] + k].local[i])
                }),
            })
            .collect();
        Group {
            muscles: std::array::from_fn(lane),
            len: chunk.len(),
            points: group_points,
            offsets,
        }
    }
}

/// The first generalized velocity of each dynamic body among a signature's points, in order of
/// first appearance.
fn block_offsets(key: &[(BodyId, Target)]) -> Vec<usize> {
    let mut offsets = Vec::new();
    for (_, t) in key {
        if let Target::Dynamic(o) = *t {
            if !offsets.contains(&o) {
                offsets.push(o);
            }
        }
    }
    offsets
}

/// The lane arithmetic of a group: the paths' lengths, and into `acc` each block's six sums of
/// the length Jacobian row (force, then moment), lane by lane.
#[inline(always)]
fn lane_sums<const N: usize>(
    g: &Group<N>,
    poses: &[Pose],
    force_map: &ForceMap,
    acc: &mut [[[f64; N]; 6]; MAX_BLOCKS],
) -> [f64; N] {
    let mut length = [0.0; N];
    let mut prev: Option<(&GroupPoint<N>, [[f64; N]; 3])> = None;
    for p in &g.points {
        let x = transform(&poses[p.body.0], &p.local);
        if let Some((a, xa)) = prev {
            let d: [[f64; N]; 3] = std::array::from_fn(|i| lanes(|l| x[i][l] - xa[i][l]));
            let n = norm(&d);
            length = lanes(|l| length[l] + n[l]);
            // A segment between two points of one body adds nothing; a zero-length one has no
            // direction and adds nothing either (lane by lane).
            if a.body != p.body {
                let inv: [f64; N] = lanes(|l| 1.0 / n[l]);
                let u: [[f64; N]; 3] = std::array::from_fn(|i| lanes(|l| d[i][l] * inv[l]));
                let tiny = n.map(|v| v < 1e-12);
                // The far end pulls along the segment, the near end the other way.
                if let Some(b) = p.block {
                    add_end(&mut acc[b], &x, &u, &force_map.com(p.body), tiny);
                }
                if let Some(b) = a.block {
                    let neg: [[f64; N]; 3] = u.map(|c| c.map(|v| -v));
                    add_end(&mut acc[b], &xa, &neg, &force_map.com(a.body), tiny);
                }
            }
        }
        prev = Some((p, x));
    }
    length
}

/// `sums += [f, (r - com) x f]` in the lanes not `tiny`, as `ForceMap::add_to` adds a force
/// and its moment to a dynamic body's block (nalgebra's cross product).
#[inline(always)]
fn add_end<const N: usize>(
    sums: &mut [[f64; N]; 6],
    r: &[[f64; N]; 3],
    f: &[[f64; N]; 3],
    com: &Vector3<f64>,
    tiny: [bool; N],
) {
    let t = moment(r, com, f);
    let parts = [&f[0], &f[1], &f[2], &t[0], &t[1], &t[2]];
    for (s, v) in sums.iter_mut().zip(parts) {
        *s = lanes(|l| if tiny[l] { s[l] } else { s[l] + v[l] });
    }
}

#[cfg(test)]
mod tests {
    use crate::data::Data;
    use crate::forward::straight_path;
    use crate::path::PathPoint;

    /// Muscle `m`'s length, Jacobian row and touched mask in `data` against the general pass
    /// over its path points, bit for bit.
    fn assert_general_pass(model: &crate::Model, data: &Data, m: usize) {
        let nv = model.nv();
        let (a, b) = (data.path_slots()[m], data.path_slots()[m + 1]);
        let mut out = vec![PathPoint::default(); b - a];
        let mut row = vec![0.0; nv];
        let length = straight_path(
            model,
            &data.poses,
            &data.force_map,
            &data.layout.straight_points[a..b],
            &mut out,
            &mut row,
        );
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
    }

    /// Every muscle of the point-path groups has the length, Jacobian row and touched mask,
    /// bit for bit, of the general pass over path points, at bent postures; and the groups take
    /// the multi-point muscles of the lumbar spine.
    #[test]
    fn groups_match_the_general_pass() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let params = crate::SimParams::with_timestep(model.timestep);
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        let member = data.layout.point_paths.member.clone();
        let grouped = member.iter().filter(|&&g| g).count();
        assert!(grouped >= 40, "only {grouped} point-path muscles");
        for m in (0..nm).filter(|&m| member[m]) {
            assert!(!data.layout.one_segment.member[m], "muscle {m} in both");
        }
        for s in 0..30 {
            let e: Vec<f64> = (0..nm)
                .map(|m| ((m * 31 + s * 7) % 19) as f64 / 18.0)
                .collect();
            crate::step(&model, &params, &mut data, &e).expect("step");
            assert!(data.divergence.is_none());
            for m in (0..nm).filter(|&m| member[m]) {
                assert_general_pass(&model, &data, m);
            }
        }
    }

    /// A grouped path whose segment between two bodies has no length (its second point moved
    /// onto its first, in the reference pose) adds nothing for that segment, in its own lane
    /// only, as the general pass does.
    #[test]
    fn a_zero_length_segment_adds_nothing_in_its_lane() {
        use crate::model::PathElement;
        let spine = crate::model::builtin::load("lumbar-spine").expect("model");
        let layout = Data::new(&spine).layout;
        // A grouped muscle whose first segment joins two bodies, and another of its group.
        let groups = &layout.point_paths.groups;
        let (g, m) = groups
            .iter()
            .filter(|g| g.len > 1 && g.points[0].body != g.points[1].body)
            .map(|g| (g, g.muscles[0]))
            .next()
            .expect("a group of two or more whose first segment joins two bodies");
        let mut model = (*spine).clone();
        let poses = crate::kinematics::reference_poses(&model);
        let start = model.muscles.path_start[m];
        let PathElement::Point {
            body: b0,
            local: l0,
        } = model.muscles.path[start]
        else {
            panic!("a point");
        };
        let PathElement::Point { body: b1, .. } = model.muscles.path[start + 1] else {
            panic!("a point");
        };
        let world = poses[b0.0].point(&l0);
        let local = poses[b1.0].matrix.transpose() * (world - poses[b1.0].position);
        model.muscles.path[start + 1] = PathElement::Point { body: b1, local };
        let model = std::sync::Arc::new(model);
        let mut data = Data::new(&model);
        crate::forward(&model, &mut data);
        let nv = model.nv();
        let d = data
            .layout
            .point_paths
            .groups
            .iter()
            .find(|x| x.muscles[0] == m);
        assert!(d.is_some_and(|x| x.len == g.len), "the same group");
        for &k in &g.muscles[..g.len] {
            assert_general_pass(&model, &data, k);
        }
        // The moved point's segment is shorter than the cut-off, so its row has only the
        // other segments' terms; the other lanes' rows are whole.
        let (a, b) = (data.path_slots()[m], data.path_slots()[m + 1]);
        let mut out = vec![PathPoint::default(); b - a];
        crate::path::compute_path(&model, &data.poses, m, &mut out);
        assert!((out[1].position - out[0].position).norm() < 1e-12);
        assert!(data.length_jacobian[m * nv..(m + 1) * nv]
            .iter()
            .all(|x| x.is_finite()));
    }
}
