//! Arithmetic over lanes, `[f64; N]` (one value per muscle of a group), for the forward stage's
//! grouped passes over muscle paths (`one_segment.rs`, `point_paths.rs`). Each helper does per
//! lane the operations of the general pass over path points in the same order (nalgebra's for
//! `Pose::point`, `norm` and `cross`), so a lane's results are the same bits as that pass's.

use nalgebra::Vector3;

use crate::kinematics::Pose;

/// `f(l)` for each lane.
#[inline(always)]
pub(crate) fn lanes<const N: usize>(f: impl Fn(usize) -> f64) -> [f64; N] {
    std::array::from_fn(f)
}

/// World coordinates of `N` points of one body (`local` by component), as `Pose::point`
/// computes them: the position plus nalgebra's matrix-vector product, column by column.
#[inline(always)]
pub(crate) fn transform<const N: usize>(pose: &Pose, local: &[[f64; N]; 3]) -> [[f64; N]; 3] {
    let (m, p) = (&pose.matrix, &pose.position);
    std::array::from_fn(|i| {
        lanes(|l| {
            let y = m[(i, 0)] * local[0][l] + m[(i, 1)] * local[1][l] + m[(i, 2)] * local[2][l];
            p[i] + y
        })
    })
}

/// Each lane's length of `d`: `(x^2 + y^2) + z^2` under the root, as nalgebra's `norm`.
#[inline(always)]
pub(crate) fn norm<const N: usize>(d: &[[f64; N]; 3]) -> [f64; N] {
    lanes(|l| (d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]).sqrt())
}

/// Each lane's `(r - c) x f`, as nalgebra's `cross` of the difference.
#[inline(always)]
pub(crate) fn moment<const N: usize>(
    r: &[[f64; N]; 3],
    c: &Vector3<f64>,
    f: &[[f64; N]; 3],
) -> [[f64; N]; 3] {
    let rc: [[f64; N]; 3] = std::array::from_fn(|i| lanes(|l| r[i][l] - c[i]));
    [
        lanes(|l| rc[1][l] * f[2][l] - rc[2][l] * f[1][l]),
        lanes(|l| rc[2][l] * f[0][l] - rc[0][l] * f[2][l]),
        lanes(|l| rc[0][l] * f[1][l] - rc[1][l] * f[0][l]),
    ]
}
