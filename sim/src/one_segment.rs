//! Muscles whose path is one straight segment between a fixed body and a dynamic one (106 of the
//! lumbar spine's 210), done four at a time for the forward stage
//! ([`crate::forward::path_update`]).
//!
//! The muscles are grouped by their two bodies and by which end is fixed, so that the four lanes
//! of a group share the poses and differ only in their attachment points: the points' body
//! coordinates are kept lane by lane, and the square roots and divisions of four segments run as
//! one vector instruction. Every lane does the operations of the general pass over path points
//! (`forward::straight_path`), in the same order, so the results are the same bits.

use nalgebra::Vector3;

use crate::coords::{ForceMap, Target};
use crate::forward::StraightPoint;
use crate::kinematics::Pose;
use crate::lanes::{lanes, moment, norm, transform};
use crate::model::BodyId;

/// Muscles per group.
const LANES: usize = 4;

/// One value per lane.
type Lanes = [f64; LANES];

/// Up to four one-segment muscles that share their fixed body, their dynamic body and the order
/// of the two.
#[derive(Debug, Clone)]
struct Group {
    /// The muscles (the first `len` entries).
    muscles: [usize; LANES],
    /// How many lanes hold a muscle (the others repeat lane 0 and are not written back).
    len: usize,
    /// The body that does not move with the dynamics (its force is absorbed).
    fixed: BodyId,
    /// The dynamic body.
    moving: BodyId,
    /// First generalized velocity of `moving`.
    offset: usize,
    /// True when the path starts on `moving`.
    moving_first: bool,
    /// Body coordinates of each lane's fixed and moving point, by component.
    fixed_local: [Lanes; 3],
    moving_local: [Lanes; 3],
}

/// The one-segment muscles of a model in groups of four (built once per model).
#[derive(Debug, Clone, Default)]
pub(crate) struct OneSegmentMuscles {
    groups: Vec<Group>,
    /// Per muscle: true when a group handles it, `[n_muscles]`.
    pub(crate) member: Vec<bool>,
}

impl OneSegmentMuscles {
    /// The groups of the muscles whose paths are points only (`points_only`, their points in
    /// `points[path_slot[m]..path_slot[m + 1]]`), have two points, and join a body whose force is
    /// absorbed (`Target::Nothing`) to a dynamic body.
    pub(crate) fn new(path_slot: &[usize], points_only: &[bool], points: &[StraightPoint]) -> Self {
        let nm = points_only.len();
        let mut member = vec![false; nm];
        // (fixed, moving, offset, moving_first) and its muscles, in order of first appearance.
        let mut keys: Vec<(BodyId, BodyId, usize, bool)> = Vec::new();
        let mut lists: Vec<Vec<usize>> = Vec::new();
        for m in (0..nm).filter(|&m| points_only[m]) {
            let (s, e) = (path_slot[m], path_slot[m + 1]);
            if e - s != 2 {
                continue;
            }
            let (a, b) = (&points[s], &points[s + 1]);
            let key = match (a.target, b.target) {
                (Target::Dynamic(o), Target::Nothing) => (b.body, a.body, o, true),
                (Target::Nothing, Target::Dynamic(o)) => (a.body, b.body, o, false),
                _ => continue,
            };
            member[m] = true;
            match keys.iter().position(|k| *k == key) {
                Some(i) => lists[i].push(m),
                None => {
                    keys.push(key);
                    lists.push(vec![m]);
                }
            }
        }
        let mut groups = Vec::new();
        for (&(fixed, moving, offset, moving_first), list) in keys.iter().zip(&lists) {
            for chunk in list.chunks(LANES) {
                let lane = |l: usize| chunk[if l < chunk.len() { l } else { 0 }];
                let local = |l: usize, moving_end: bool| {
                    let s = path_slot[lane(l)];
                    let first_is = moving_end == moving_first;
                    points[if first_is { s } else { s + 1 }].local
                };
                let by_component = |moving_end: bool| -> [Lanes; 3] {
                    std::array::from_fn(|i| std::array::from_fn(|l| local(l, moving_end)[i]))
                };
                groups.push(Group {
                    muscles: std::array::from_fn(lane),
                    len: chunk.len(),
                    fixed,
                    moving,
                    offset,
                    moving_first,
                    fixed_local: by_component(false),
                    moving_local: by_component(true),
                });
            }
        }
        Self { groups, member }
    }

    /// Lengths, touched masks and length Jacobian rows (`nv` wide; each muscle's row is zero
    /// outside its moving body's block) of the grouped muscles, from `poses` and the centres of
    /// mass of `force_map` (the path points are not kept: [`crate::Data::muscle_path`]).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn update(
        &self,
        poses: &[Pose],
        force_map: &ForceMap,
        muscle_length: &mut [f64],
        touched: &mut [u64],
        jacobian: &mut [f64],
        nv: usize,
        mut speeds: Option<(&[f64], &mut [f64])>,
    ) {
        for g in &self.groups {
            let com = force_map.com(g.moving);
            let (fixed, moving) = (&poses[g.fixed.0], &poses[g.moving.0]);
            #[cfg(target_arch = "x86_64")]
            let lane_math = if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU supports AVX (checked just above).
                unsafe { segment_avx(g, fixed, moving, &com) }
            } else {
                segment(g, fixed, moving, &com)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let lane_math = segment(g, fixed, moving, &com);
            let Segment { n, f, t } = lane_math;
            let block = g.offset / 6;
            for l in 0..g.len {
                let m = g.muscles[l];
                muscle_length[m] = 0.0 + n[l];
                let row: &mut [f64; 6] = (&mut jacobian[m * nv + g.offset..m * nv + g.offset + 6])
                    .try_into()
                    .expect("six");
                // A zero-length segment has no direction and adds nothing.
                *row = if n[l] < 1e-12 {
                    [0.0; 6]
                } else {
                    let v = [f[0][l], f[1][l], f[2][l], t[0][l], t[1][l], t[2][l]];
                    v.map(|x| 0.0 + x)
                };
                let moves = row.iter().any(|x| *x != 0.0);
                touched[m] = if moves { 1 << block } else { 0 };
                if let Some((u, speed)) = speeds.as_mut() {
                    // `J u` over the touched block, as `forward::row_speed` takes it.
                    let mut ldot = 0.0;
                    if moves {
                        let u6 = &u[g.offset..g.offset + 6];
                        for k in 0..6 {
                            ldot += row[k] * u6[k];
                        }
                    }
                    speed[m] = ldot;
                }
            }
        }
    }
}

/// What a group's lanes compute: the length, and the moving end's row of the length Jacobian
/// (force `f` along the segment and its moment `t` about the centre of mass).
struct Segment {
    n: Lanes,
    f: [Lanes; 3],
    t: [Lanes; 3],
}

/// The lane arithmetic of a group, one lane at a time (the portable build).
#[inline(always)]
fn segment(g: &Group, fixed: &Pose, moving: &Pose, com: &Vector3<f64>) -> Segment {
    let fixed = transform(fixed, &g.fixed_local);
    let moving = transform(moving, &g.moving_local);
    let (x0, x1) = if g.moving_first {
        (moving, fixed)
    } else {
        (fixed, moving)
    };
    let d: [Lanes; 3] = std::array::from_fn(|i| lanes(|l| x1[i][l] - x0[i][l]));
    let n = norm(&d);
    let inv: Lanes = lanes(|l| 1.0 / n[l]);
    let u: [Lanes; 3] = std::array::from_fn(|i| lanes(|l| d[i][l] * inv[l]));
    // The force on the moving end: along the segment towards the other end.
    let (f, r) = if g.moving_first {
        (std::array::from_fn(|i| lanes(|l| -u[i][l])), x0)
    } else {
        (u, x1)
    };
    let t = moment(&r, com, &f);
    Segment { n, f, t }
}

/// [`segment`] with the four lanes in one AVX register: the same operations per lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn segment_avx(g: &Group, fixed: &Pose, moving: &Pose, com: &Vector3<f64>) -> Segment {
    use std::arch::x86_64::*;
    let load = |x: &Lanes| _mm256_loadu_pd(x.as_ptr());
    let transform = |pose: &Pose, local: &[Lanes; 3]| -> [__m256d; 3] {
        let (m, p) = (&pose.matrix, &pose.position);
        let l = [load(&local[0]), load(&local[1]), load(&local[2])];
        std::array::from_fn(|i| {
            let c = |j: usize| _mm256_mul_pd(_mm256_set1_pd(m[(i, j)]), l[j]);
            let y = _mm256_add_pd(_mm256_add_pd(c(0), c(1)), c(2));
            _mm256_add_pd(_mm256_set1_pd(p[i]), y)
        })
    };
    let fixed = transform(fixed, &g.fixed_local);
    let moving = transform(moving, &g.moving_local);
    let (x0, x1) = if g.moving_first {
        (moving, fixed)
    } else {
        (fixed, moving)
    };
    let d: [__m256d; 3] = std::array::from_fn(|i| _mm256_sub_pd(x1[i], x0[i]));
    let sq = |v: __m256d| _mm256_mul_pd(v, v);
    let n = _mm256_sqrt_pd(_mm256_add_pd(_mm256_add_pd(sq(d[0]), sq(d[1])), sq(d[2])));
    let inv = _mm256_div_pd(_mm256_set1_pd(1.0), n);
    let u: [__m256d; 3] = std::array::from_fn(|i| _mm256_mul_pd(d[i], inv));
    let (f, r) = if g.moving_first {
        let neg = _mm256_set1_pd(-0.0);
        (u.map(|v| _mm256_xor_pd(v, neg)), x0)
    } else {
        (u, x1)
    };
    let rc: [__m256d; 3] = std::array::from_fn(|i| _mm256_sub_pd(r[i], _mm256_set1_pd(com[i])));
    let cross =
        |a: usize, b: usize| _mm256_sub_pd(_mm256_mul_pd(rc[a], f[b]), _mm256_mul_pd(rc[b], f[a]));
    let t = [cross(1, 2), cross(2, 0), cross(0, 1)];
    let store = |v: __m256d| {
        let mut out = [0.0; LANES];
        // SAFETY: `out` holds four values.
        _mm256_storeu_pd(out.as_mut_ptr(), v);
        out
    };
    Segment {
        n: store(n),
        f: f.map(store),
        t: t.map(store),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Data;
    use crate::forward::{assert_matches_straight_path, at_bent_postures};

    /// Every grouped muscle's path points, length, Jacobian row, touched mask and speed equal,
    /// bit for bit, what the general pass over path points gives, at bent postures (and the portable
    /// lane arithmetic equals the AVX build's).
    #[test]
    fn groups_match_the_general_pass() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let mut data = Data::new(&model);
        let nm = model.num_muscles();
        let grouped = data
            .layout
            .one_segment
            .member
            .iter()
            .filter(|&&g| g)
            .count();
        assert!(grouped >= 100, "only {grouped} one-segment muscles");
        at_bent_postures(&model, &mut data, |data| {
            for m in (0..nm).filter(|&m| data.layout.one_segment.member[m]) {
                assert_matches_straight_path(&model, data, m);
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                for g in &data.layout.one_segment.groups {
                    let (fixed, moving) = (&data.poses[g.fixed.0], &data.poses[g.moving.0]);
                    let com = data.force_map.com(g.moving);
                    let p = segment(g, fixed, moving, &com);
                    // SAFETY: the CPU supports AVX (checked just above).
                    let v = unsafe { segment_avx(g, fixed, moving, &com) };
                    let bits = |x: &[Lanes; 3]| x.map(|l| l.map(f64::to_bits));
                    assert_eq!((bits(&p.f), bits(&p.t)), (bits(&v.f), bits(&v.t)));
                    assert_eq!(p.n.map(f64::to_bits), v.n.map(f64::to_bits));
                }
            }
        });
    }
}
