//! Small rigid-body math helpers on top of nalgebra.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Skew-symmetric cross-product matrix: `skew(a) * b == a.cross(b)`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// `skew(a) * m` without the products by `skew(a)`'s zeros: column j is `a x m_j`. nalgebra's
/// product sums each entry's three products in order, one of them by a zero, so each entry here
/// is the same two products in the same sum: the same values (a zero's sign aside) at 18
/// multiplications instead of 27.
#[inline]
pub fn skew_mul(a: &Vector3<f64>, m: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_columns(&[
        a.cross(&m.column(0)),
        a.cross(&m.column(1)),
        a.cross(&m.column(2)),
    ])
}

/// `m * Matrix3::from_diagonal(d)` as `m`'s columns scaled: the same values (a zero's sign
/// aside), each entry one product instead of three products and two sums.
#[inline]
pub fn mul_diagonal(m: &Matrix3<f64>, d: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[(i, j)] * d[j])
}

/// `m * skew(a)` in the same way as [`skew_mul`]: row i is `m_i x a` (`m_i` row i of `m`).
#[inline]
pub fn mul_skew(m: &Matrix3<f64>, a: &Vector3<f64>) -> Matrix3<f64> {
    let a = a.transpose();
    Matrix3::from_rows(&[m.row(0).cross(&a), m.row(1).cross(&a), m.row(2).cross(&a)])
}

/// Quaternion from (w, x, y, z), normalized. Returns `None` for a zero or non-finite quaternion.
pub fn quat_from_wxyz(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    if q.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
    let n = raw.norm();
    if n < 1e-12 {
        return None;
    }
    Some(UnitQuaternion::new_unchecked(raw / n))
}

/// (w, x, y, z) of a unit quaternion, with the sign chosen so that w >= 0.
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.as_ref().coords; // (x, y, z, w)
    let s = if c.w < 0.0 { -1.0 } else { 1.0 };
    [s * c.w, s * c.x, s * c.y, s * c.z]
}

/// Rotation vector (axis times angle, angle in [0, pi]) of a rotation.
#[inline]
pub fn rotation_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// Rotation from a rotation vector.
#[inline]
pub fn from_rotation_vector(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// Angle of the rotation between two orientations, radians in [0, pi], treating q and -q as the
/// same orientation: `2 acos(min(1, |<q1, q2>|))`.
pub fn angle_between(q1: &UnitQuaternion<f64>, q2: &UnitQuaternion<f64>) -> f64 {
    let d = q1.as_ref().coords.dot(&q2.as_ref().coords).abs().min(1.0);
    2.0 * d.acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skew_is_cross_product() {
        let a = Vector3::new(0.3, -1.2, 2.0);
        let b = Vector3::new(-0.7, 0.1, 0.4);
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }

    /// The products with a skew or diagonal matrix give the values of nalgebra's products, bit
    /// for bit (signed zeros compare equal), also when `m` is itself a skew matrix.
    #[test]
    fn skew_products_are_the_general_products() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
        let mut draw = || rng.random_range(-1.0..1.0);
        for trial in 0..2000 {
            let a = Vector3::new(draw(), draw() * 1e-3, draw() * 50.0);
            let m = if trial % 4 == 0 {
                skew(&Vector3::new(draw(), draw(), draw()))
            } else {
                Matrix3::from_fn(|_, _| draw() * 10f64.powi(trial % 7 - 3))
            };
            assert_eq!(skew_mul(&a, &m), skew(&a) * m, "skew(a) m, trial {trial}");
            assert_eq!(mul_skew(&m, &a), m * skew(&a), "m skew(a), trial {trial}");
            let d = Matrix3::from_diagonal(&a);
            assert_eq!(mul_diagonal(&m, &a), m * d, "m diag(a), trial {trial}");
        }
    }

    #[test]
    fn angle_between_ignores_quaternion_sign() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!(angle_between(&q, &neg) < 1e-7);
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.25);
        assert!((angle_between(&q, &(r * q)) - 0.25).abs() < 1e-9);
    }

    #[test]
    fn wxyz_round_trip_has_nonnegative_w() {
        let q = quat_from_wxyz([-0.5, 0.5, 0.5, 0.5]).expect("valid");
        let w = quat_to_wxyz(&q);
        assert!(w[0] >= 0.0);
        assert!(quat_from_wxyz([0.0; 4]).is_none());
        assert!(quat_from_wxyz([f64::NAN, 0.0, 0.0, 1.0]).is_none());
    }
}
