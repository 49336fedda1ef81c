//! Muscles whose paths are points only and that share their bodies point by point (the left and
//! right fascicles of one muscle, mostly), done four at a time for the forward stage
//! ([`crate::forward::path_update`]): the point-only paths that [`crate::one_segment`] does not
//! take, that is the multi-point paths, the two-point paths between two vertebrae and those on
//! the rib cage (a kinematic body riding on a vertebra).
//!
//! The four lanes of a group share the bodies of each point, so the poses, centres of mass and
//! coupling frames are shared and only the attachment points differ: the points' body
//! coordinates are kept lane by lane. Each lane does the operations of the general pass
//! (`forward::straight_path`, with `coords::map_point_force` for a point on a kinematic body) in
//! the same order: the points' world positions, then segment by segment the length and, for a
//! segment between two bodies, the force and moment of each end, the far end first, added to the
//! blocks of the length Jacobian row it reaches. The sums are kept per block in the lanes (from
//! zero, in the segments' order, as the row's entries take them) and written to each muscle's
//! row at the end, so the results are the same bits.

use nalgebra::Vector3;

use crate::coords::{ForceMap, Target};
use crate::forward::{row_speed, touched_blocks, StraightPoint};
use crate::kinematics::Pose;
use crate::lanes::{lanes, moment, norm, transform};
use crate::model::{BodyId, BodyKind};
use crate::Model;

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
    /// Where a force on it goes.
    end: End,
    /// Body coordinates of each lane's point, by component.
    local: [[f64; N]; 3],
}

/// Where a force at a group's point goes, as `coords::map_point_force` sends it; blocks are
/// indices into the group's `offsets`.
#[derive(Debug, Clone, Copy)]
enum End {
    /// Nowhere: a fixed body, or a dynamic one without coordinates.
    Absorbed,
    /// A dynamic body's block.
    Block(usize),
    /// A kinematic body: the force and its moment to the block of the body it rides on, and the
    /// torque of its extra rotation to the blocks of the driving spring's child and parent.
    Riding {
        /// Its coupling.
        coupling: usize,
        /// The body it rides on (dynamic or fixed).
        parent: BodyId,
        parent_block: Option<usize>,
        child_block: Option<usize>,
        spring_parent_block: Option<usize>,
        /// Extra rotation per unit of the spring's rotation component.
        ratio: f64,
    },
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
    /// The indices of `offsets` in ascending order of offset (the order of a row's blocks).
    ascending: Vec<usize>,
    /// The blocks of `offsets`, as a mask (bit k for the block at offset 6 k).
    blocks: u64,
}

/// The grouped point-only muscles of a model (built once per model).
#[derive(Debug, Clone, Default)]
pub(crate) struct PointPathGroups {
    groups: Vec<Group<LANES>>,
    /// Per muscle: true when a group handles it, `[n_muscles]`.
    pub(crate) member: Vec<bool>,
}

impl PointPathGroups {
    /// The groups of `model`'s muscles whose paths are points only (`points_only`, their points
    /// in `points[path_slot[m]..path_slot[m + 1]]`) and that `taken` leaves, grouped by the
    /// bodies of their points. Left out: paths with a point on a kinematic body that rides on
    /// another kinematic body, and paths that reach more than [`MAX_BLOCKS`] blocks. A path
    /// alone in its signature is grouped too (its lane arithmetic is still vector arithmetic).
    pub(crate) fn new(
        model: &Model,
        path_slot: &[usize],
        points_only: &[bool],
        points: &[StraightPoint],
        taken: &[bool],
    ) -> Self {
        let nm = points_only.len();
        let mut member = vec![false; nm];
        // The bodies of a path's points (with where their forces go and the blocks they
        // reach), and its muscles, in order of first appearance.
        let mut keys: Vec<(Vec<BodyId>, Vec<End>, Vec<usize>)> = Vec::new();
        let mut lists: Vec<Vec<usize>> = Vec::new();
        for m in (0..nm).filter(|&m| points_only[m] && !taken[m]) {
            let pts = &points[path_slot[m]..path_slot[m + 1]];
            if pts.len() < 2 {
                continue;
            }
            let bodies: Vec<BodyId> = pts.iter().map(|p| p.body).collect();
            let Some((ends, offsets)) = ends_of(model, pts) else {
                continue;
            };
            member[m] = true;
            match keys.iter().position(|k| k.0 == bodies) {
                Some(i) => lists[i].push(m),
                None => {
                    keys.push((bodies, ends, offsets));
                    lists.push(vec![m]);
                }
            }
        }
        let groups = (keys.iter().zip(&lists))
            .flat_map(|((_, ends, offsets), list)| {
                list.chunks(LANES)
                    .map(|c| Group::new(ends, offsets, c, path_slot, points))
            })
            .collect();
        Self { groups, member }
    }

    /// Lengths, length Jacobian rows (`nv` wide), touched masks and, with `speeds` (the
    /// generalized velocities and the muscles' speeds), lengthening speeds of the grouped
    /// muscles, from `poses` and the centres of mass of `force_map`. Each grouped muscle's row
    /// is written on its reach blocks (`reach`: the blocks its points' forces can reach), so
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
            let mut every_block = true;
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
                every_block &= touched[m] == g.blocks;
            }
            if let Some((u, speed)) = speeds.as_mut() {
                if every_block {
                    // Every lane's row touches every block: the lanes' sums are its terms.
                    let s = lane_speeds(g, &acc, u);
                    for l in 0..g.len {
                        speed[g.muscles[l]] = s[l];
                    }
                } else {
                    // A lane leaves a block untouched (a zero-length segment, a spring's zero
                    // factor): each muscle over its own touched blocks.
                    for &m in &g.muscles[..g.len] {
                        speed[m] = row_speed(&jacobian[m * nv..(m + 1) * nv], touched[m], u);
                    }
                }
            }
            for sums in &mut acc[..g.offsets.len()] {
                *sums = [[0.0; LANES]; 6];
            }
        }
    }
}

/// Each lane's lengthening speed `row . u` from the block sums `acc` (its row's entries), as
/// [`crate::forward::row_speed`] sums it over a row that touches every block of the group:
/// block by block in ascending order, entry by entry, one lane per muscle at once.
#[inline(always)]
fn lane_speeds(g: &Group<LANES>, acc: &[[[f64; LANES]; 6]; MAX_BLOCKS], u: &[f64]) -> [f64; LANES] {
    let mut s = [0.0; LANES];
    for &b in &g.ascending {
        let o = g.offsets[b];
        let u6: &[f64; 6] = u[o..o + 6].try_into().expect("six");
        for k in 0..6 {
            s = lanes(|l| s[l] + acc[b][k][l] * u6[k]);
        }
    }
    s
}

impl<const N: usize> Group<N> {
    /// The group of `chunk` (at most `N` muscles whose points go to `ends`, reaching the blocks
    /// `offsets`; the lanes beyond repeat its first).
    fn new(
        ends: &[End],
        offsets: &[usize],
        chunk: &[usize],
        path_slot: &[usize],
        points: &[StraightPoint],
    ) -> Self {
        let lane = |l: usize| chunk[if l < chunk.len() { l } else { 0 }];
        let group_points = ends
            .iter()
            .enumerate()
            .map(|(k, &end)| GroupPoint {
                body: points[path_slot[chunk[0]] + k].body,
                end,
                local: std::array::from_fn(|i| {
                    std::array::from_fn(|l| points[path_slot[lane(l)] + k].local[i])
                }),
            })
            .collect();
        let mut ascending: Vec<usize> = (0..offsets.len()).collect();
        ascending.sort_by_key(|&b| offsets[b]);
        Group {
            muscles: std::array::from_fn(lane),
            len: chunk.len(),
            points: group_points,
            offsets: offsets.to_vec(),
            ascending,
            blocks: offsets.iter().fold(0, |mask, &o| mask | 1 << (o / 6)),
        }
    }
}

/// Where the forces at `points` go, and the first generalized velocity of each block they
/// reach, in order of first appearance; `None` when a point's body rides on a kinematic body
/// or the blocks are more than [`MAX_BLOCKS`].
fn ends_of(model: &Model, points: &[StraightPoint]) -> Option<(Vec<End>, Vec<usize>)> {
    let mut offsets: Vec<usize> = Vec::new();
    let mut block = |body: BodyId| -> Option<usize> {
        let o = 6 * model.bodies.dof_index[body.0]?;
        Some(match offsets.iter().position(|x| *x == o) {
            Some(i) => i,
            None => {
                offsets.push(o);
                offsets.len() - 1
            }
        })
    };
    let mut ends = Vec::with_capacity(points.len());
    for p in points {
        ends.push(match p.target {
            Target::Nothing => End::Absorbed,
            Target::Dynamic(_) => End::Block(block(p.body)?),
            Target::Kinematic => match model.couplings.iter().position(|c| c.body == p.body) {
                None => End::Absorbed,
                Some(i) => {
                    let c = &model.couplings[i];
                    if model.bodies.kind[c.parent.0] == BodyKind::Kinematic {
                        return None;
                    }
                    let sp = &model.springs;
                    End::Riding {
                        coupling: i,
                        parent: c.parent,
                        parent_block: block(c.parent),
                        child_block: block(sp.child[c.spring.0]),
                        spring_parent_block: block(sp.parent[c.spring.0]),
                        ratio: c.ratio,
                    }
                }
            },
        });
    }
    (offsets.len() <= MAX_BLOCKS).then_some((ends, offsets))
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
                add_end(acc, &p.end, p.body, &x, &u, force_map, tiny);
                let neg: [[f64; N]; 3] = u.map(|c| c.map(|v| -v));
                add_end(acc, &a.end, a.body, &xa, &neg, force_map, tiny);
            }
        }
        prev = Some((p, x));
    }
    length
}

/// A force `f` at world point `r` on `body` (going to `end`) added to the block sums in the
/// lanes not `tiny`, as `ForceMap::add_to` adds it to a row.
#[inline(always)]
fn add_end<const N: usize>(
    acc: &mut [[[f64; N]; 6]; MAX_BLOCKS],
    end: &End,
    body: BodyId,
    r: &[[f64; N]; 3],
    f: &[[f64; N]; 3],
    force_map: &ForceMap,
    tiny: [bool; N],
) {
    match *end {
        End::Absorbed => {}
        End::Block(b) => add_force(&mut acc[b], r, f, &force_map.com(body), tiny),
        End::Riding {
            coupling,
            parent,
            parent_block,
            child_block,
            spring_parent_block,
            ratio,
        } => {
            // The rigid part: the point moves with the parent.
            if let Some(b) = parent_block {
                add_force(&mut acc[b], r, f, &force_map.com(parent), tiny);
            }
            // The extra rotation's torque, `e s` on the spring's child and `-e s` on its
            // parent, with `s = ratio (axis x (r - origin)) . f` (none where s is zero).
            let (axis, origin, e) = force_map.coupling(coupling);
            let ro: [[f64; N]; 3] = std::array::from_fn(|i| lanes(|l| r[i][l] - origin[i]));
            let c: [[f64; N]; 3] = [
                lanes(|l| axis[1] * ro[2][l] - axis[2] * ro[1][l]),
                lanes(|l| axis[2] * ro[0][l] - axis[0] * ro[2][l]),
                lanes(|l| axis[0] * ro[1][l] - axis[1] * ro[0][l]),
            ];
            let s: [f64; N] =
                lanes(|l| ratio * (c[0][l] * f[0][l] + c[1][l] * f[1][l] + c[2][l] * f[2][l]));
            let skip: [bool; N] = std::array::from_fn(|l| tiny[l] || s[l] == 0.0);
            if let Some(b) = child_block {
                for j in 0..3 {
                    let t: [f64; N] = lanes(|l| e[j] * s[l]);
                    add_lanes(&mut acc[b][3 + j], &t, skip);
                }
            }
            if let Some(b) = spring_parent_block {
                for j in 0..3 {
                    let t: [f64; N] = lanes(|l| -e[j] * s[l]);
                    add_lanes(&mut acc[b][3 + j], &t, skip);
                }
            }
        }
    }
}

/// `sums += [f, (r - com) x f]` in the lanes not `tiny`: a force and its moment on a dynamic
/// body's block.
#[inline(always)]
fn add_force<const N: usize>(
    sums: &mut [[f64; N]; 6],
    r: &[[f64; N]; 3],
    f: &[[f64; N]; 3],
    com: &Vector3<f64>,
    tiny: [bool; N],
) {
    let t = moment(r, com, f);
    let parts = [&f[0], &f[1], &f[2], &t[0], &t[1], &t[2]];
    for (s, v) in sums.iter_mut().zip(parts) {
        add_lanes(s, v, tiny);
    }
}

/// `s += v` in the lanes not `skip`.
#[inline(always)]
fn add_lanes<const N: usize>(s: &mut [f64; N], v: &[f64; N], skip: [bool; N]) {
    *s = lanes(|l| if skip[l] { s[l] } else { s[l] + v[l] });
}

#[cfg(test)]
mod tests {
    use super::End;
    use crate::data::Data;
    use crate::forward::{assert_matches_straight_path, at_bent_postures};
    use crate::path::PathPoint;

    /// Every muscle of the point-path groups has the length, Jacobian row, touched mask and
    /// speed, bit for bit, of the general pass over path points, at bent postures; and the groups take
    /// the lumbar spine's multi-point muscles and those on the rib cage (a kinematic body).
    #[test]
    fn groups_match_the_general_pass() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        let member = data.layout.point_paths.member.clone();
        let grouped = member.iter().filter(|&&g| g).count();
        assert!(grouped >= 70, "only {grouped} point-path muscles");
        let groups = &data.layout.point_paths.groups;
        let riding = (groups.iter().flat_map(|g| &g.points))
            .filter(|p| matches!(p.end, End::Riding { .. }))
            .count();
        assert!(riding > 0, "no group has a point on the rib cage");
        for m in (0..nm).filter(|&m| member[m]) {
            assert!(!data.layout.one_segment.member[m], "muscle {m} in both");
        }
        at_bent_postures(&model, &mut data, |data| {
            for m in (0..nm).filter(|&m| member[m]) {
                assert_matches_straight_path(&model, data, m);
            }
        });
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
            assert_matches_straight_path(&model, &data, k);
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
