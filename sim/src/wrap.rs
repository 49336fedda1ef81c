//! Muscle-path wrapping over cylinders and spheres: pure geometry in the surface's own frame.
//!
//! The path between two fixed points P and Q wraps over a surface when the straight segment would
//! pass through it, or when a side point says the path must pass on the other side. The wrapped
//! path is the shortest one around the surface on the chosen side: straight to a tangent point,
//! along the surface, straight from a second tangent point.
//!
//! - Cylinder (axis = local z): the problem is solved in the xy projection (a circle); the axial
//!   coordinate is spread linearly along the unrolled length, so the wrapped part is a helix
//!   (the geodesic on a cylinder).
//! - Sphere: the path lies in the plane through the centre, P and Q (a great circle).
//!
//! Rules (the same as MuJoCo's spatial-tendon wrapping, so path lengths agree with MyoTorso):
//! no wrap when P or Q lies inside the circle; no wrap when the segment's closest point to the
//! centre lies outside the circle and, if there is a side point, on the side point's side;
//! otherwise wrap on the side of the side point, or, without one, the shorter way around.

use nalgebra::{Vector2, Vector3};

/// A wrapped path section in the surface frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrapped {
    /// Tangent point where the path reaches the surface (coming from P).
    pub t1: Vector3<f64>,
    /// Tangent point where the path leaves the surface (going to Q).
    pub t2: Vector3<f64>,
    /// Length of the path on the surface between t1 and t2, m.
    pub arc_length: f64,
}

/// Wrap over a circle of radius `r` at the origin in 2-D. Returns the tangent points and the arc
/// angle (radians, >= 0) when the path wraps.
#[inline(always)]
fn wrap_circle(
    p: Vector2<f64>,
    q: Vector2<f64>,
    side: Option<Vector2<f64>>,
    r: f64,
) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
    let r2 = r * r;
    let (lp2, lq2) = (p.norm_squared(), q.norm_squared());
    if lp2 <= r2 || lq2 <= r2 || r <= 0.0 {
        return None;
    }
    let d = q - p;
    let dd = d.norm_squared();
    if dd < 1e-24 {
        return None;
    }
    let t = (-(d.dot(&p)) / dd).clamp(0.0, 1.0);
    let closest = p + d * t;
    let side = side.filter(|s| s.norm_squared() > 1e-24);
    if closest.norm_squared() > r2 {
        match side {
            None => return None,
            Some(s) if s.dot(&closest) >= 0.0 => return None,
            Some(_) => {}
        }
    }
    // Tangent directions without trigonometry: from P (at distance lp) the tangent points lie at
    // the angle acos(r / lp) either side of P's direction, i.e. P's direction turned by the
    // rotation (cos, sin) = (r / lp, sqrt(1 - (r / lp)^2)); likewise for Q.
    let (lp, lq) = (lp2.sqrt(), lq2.sqrt());
    let (ph, qh) = (p / lp, q / lq);
    let (cp, cq) = (r / lp, r / lq);
    let (sp, sq) = (
        (1.0 - cp * cp).max(0.0).sqrt(),
        (1.0 - cq * cq).max(0.0).sqrt(),
    );
    let perp = |v: Vector2<f64>| Vector2::new(-v.y, v.x);
    let turn = |v: Vector2<f64>, c: f64, s: f64| v * c + perp(v) * s;
    // Counter-clockwise (increasing angle) and clockwise candidates: (t1, t2), the arc running
    // counter-clockwise from t1 to t2, or clockwise. Each arc's half angle is known from its two
    // tangent directions (`HalfAngle`), which is all the choice between them needs; only the
    // chosen arc's angle is computed.
    let ccw = (turn(ph, cp, sp), turn(qh, cq, -sq));
    let cw = (turn(ph, cp, -sp), turn(qh, cq, sq));
    let (half_c, half_w) = (HalfAngle::new(&ccw.0, &ccw.1), HalfAngle::new(&cw.1, &cw.0));
    let pick_ccw = match side {
        Some(s) => {
            // The side whose arc midpoint points more towards the side point.
            let dccw = s.dot(&turn(ccw.0, half_c.cos, half_c.sin));
            let dcw = s.dot(&turn(cw.0, half_w.cos, -half_w.sin));
            // A tie (both midpoints equally towards the side point, up to rounding) goes to the
            // shorter arc.
            if (dccw - dcw).abs() <= 1e-12 * s.norm() {
                half_c.order() <= half_w.order()
            } else {
                dccw > dcw
            }
        }
        None => half_c.order() <= half_w.order(),
    };
    let (u1, u2, arc) = if pick_ccw {
        (ccw.0, ccw.1, ccw_angle(&ccw.0, &ccw.1))
    } else {
        (cw.0, cw.1, ccw_angle(&cw.1, &cw.0))
    };
    let (t1, t2) = (u1 * r, u2 * r);
    Some((t1, t2, arc))
}

/// The sine and cosine of half the counter-clockwise angle from unit direction `a` to unit
/// direction `b` (the angle in [0, 2 pi), so the half angle in [0, pi)), from the chord and the
/// sum of the two directions: `|b - a| = 2 sin(theta / 2)` and `|a + b| = 2 |cos(theta / 2)|`,
/// the cosine negative past half a turn. Both are off by no more than the directions' own
/// rounding (a few units in the last place, absolute), so a midpoint turned by them is as
/// accurate as one turned by `sin_cos` of the half angle, at any angle.
#[derive(Debug, Clone, Copy)]
struct HalfAngle {
    sin: f64,
    cos: f64,
}

impl HalfAngle {
    #[inline(always)]
    fn new(a: &Vector2<f64>, b: &Vector2<f64>) -> Self {
        let sin = 0.5 * (b - a).norm();
        let cos = 0.5 * (a + b).norm();
        let past_half_turn = a.x * b.y - a.y * b.x < 0.0;
        Self {
            sin,
            cos: if past_half_turn { -cos } else { cos },
        }
    }

    /// A number that grows with the angle, from 0 (no turn) to 2 (a full turn): the half
    /// angle's pseudo-angle `1 - cos / (|cos| + sin)`. Its slope in the half angle is between
    /// 1/2 and 1, so it orders two arcs as their angles do down to the rounding of the
    /// directions.
    #[inline(always)]
    fn order(&self) -> f64 {
        1.0 - self.cos / (self.cos.abs() + self.sin)
    }
}

/// The counter-clockwise angle from direction `a` to direction `b`, in [0, 2 pi).
fn ccw_angle(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let t = (a.x * b.y - a.y * b.x).atan2(a.dot(b));
    if t < 0.0 {
        t + std::f64::consts::TAU
    } else {
        t
    }
}

/// Wrap the segment P-Q over an infinite cylinder of radius `r` about the local z axis.
#[inline(always)]
pub fn wrap_cylinder(
    p: &Vector3<f64>,
    q: &Vector3<f64>,
    side: Option<&Vector3<f64>>,
    r: f64,
) -> Option<Wrapped> {
    let (t1, t2, angle) = wrap_circle(p.xy(), q.xy(), side.map(|s| s.xy()), r)?;
    let la = (t1 - p.xy()).norm();
    let arc = r * angle;
    let lb = (q.xy() - t2).norm();
    let total = la + arc + lb;
    let dz = q.z - p.z;
    let (z1, z2) = if total > 0.0 {
        (p.z + dz * la / total, p.z + dz * (la + arc) / total)
    } else {
        (p.z, q.z)
    };
    Some(Wrapped {
        t1: Vector3::new(t1.x, t1.y, z1),
        t2: Vector3::new(t2.x, t2.y, z2),
        arc_length: (arc * arc + (z2 - z1) * (z2 - z1)).sqrt(),
    })
}

/// Wrap the segment P-Q over a sphere of radius `r` at the origin.
#[inline(always)]
pub fn wrap_sphere(
    p: &Vector3<f64>,
    q: &Vector3<f64>,
    side: Option<&Vector3<f64>>,
    r: f64,
) -> Option<Wrapped> {
    let lp = p.norm();
    if lp <= r || q.norm() <= r {
        return None;
    }
    // Plane through the centre, P and Q; when they are collinear, use the side point (or any
    // direction perpendicular to P) to define it.
    let e1 = p / lp;
    let mut n = p.cross(q);
    if n.norm_squared() < 1e-20 * lp * lp * q.norm_squared() {
        let helper = side
            .copied()
            .filter(|s| s.cross(&e1).norm_squared() > 1e-20)
            .unwrap_or_else(|| {
                if e1.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                }
            });
        n = e1.cross(&helper);
    }
    let n = n.normalize();
    let e2 = n.cross(&e1);
    let to2 = |v: &Vector3<f64>| Vector2::new(v.dot(&e1), v.dot(&e2));
    let (t1, t2, angle) = wrap_circle(to2(p), to2(q), side.map(to2), r)?;
    let back = |v: Vector2<f64>| e1 * v.x + e2 * v.y;
    Some(Wrapped {
        t1: back(t1),
        t2: back(t2),
        arc_length: r * angle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path_len(p: &Vector3<f64>, q: &Vector3<f64>, w: &Wrapped) -> f64 {
        (w.t1 - p).norm() + w.arc_length + (q - w.t2).norm()
    }

    #[test]
    fn segment_clear_of_cylinder_does_not_wrap() {
        let p = Vector3::new(-1.0, 2.0, 0.0);
        let q = Vector3::new(1.0, 2.0, 0.3);
        assert!(wrap_cylinder(&p, &q, None, 0.5).is_none());
    }

    #[test]
    fn symmetric_cylinder_wrap_has_analytic_length() {
        // P and Q at distance d on opposite sides: tangent length sqrt(d^2 - r^2) each, arc
        // angle pi - 2 acos(r/d).
        let (r, d) = (0.5, 2.0);
        let p = Vector3::new(-d, 0.0, 0.0);
        let q = Vector3::new(d, 0.0, 0.0);
        let w = wrap_cylinder(&p, &q, Some(&Vector3::new(0.0, 1.0, 0.0)), r).expect("wraps");
        let expected =
            2.0 * (d * d - r * r).sqrt() + r * (std::f64::consts::PI - 2.0 * (r / d).acos());
        assert!((path_len(&p, &q, &w) - expected).abs() < 1e-12);
        assert!(
            w.t1.y > 0.0 && w.t2.y > 0.0,
            "wraps on the side point's side"
        );
        let w2 = wrap_cylinder(&p, &q, Some(&Vector3::new(0.0, -1.0, 0.0)), r).expect("wraps");
        assert!(w2.t1.y < 0.0);
    }

    #[test]
    fn cylinder_wrap_is_a_helix_with_unrolled_length() {
        let (r, d, dz) = (0.5, 2.0, 0.7);
        let p = Vector3::new(-d, 0.0, 0.0);
        let q = Vector3::new(d, 0.0, dz);
        let w = wrap_cylinder(&p, &q, Some(&Vector3::new(0.0, 1.0, 0.0)), r).expect("wraps");
        let flat = 2.0 * (d * d - r * r).sqrt() + r * (std::f64::consts::PI - 2.0 * (r / d).acos());
        let expected = (flat * flat + dz * dz).sqrt();
        assert!((path_len(&p, &q, &w) - expected).abs() < 1e-12);
    }

    #[test]
    fn side_point_forces_wrap_on_the_far_side() {
        // Segment passes above the circle; side point below forces wrapping underneath.
        let p = Vector3::new(-2.0, 0.6, 0.0);
        let q = Vector3::new(2.0, 0.6, 0.0);
        assert!(wrap_cylinder(&p, &q, Some(&Vector3::new(0.0, 1.0, 0.0)), 0.5).is_none());
        let w = wrap_cylinder(&p, &q, Some(&Vector3::new(0.0, -1.0, 0.0)), 0.5).expect("forced");
        assert!(w.t1.y < 0.0 && w.t2.y < 0.0);
    }

    #[test]
    fn point_inside_surface_does_not_wrap() {
        let p = Vector3::new(0.1, 0.0, 0.0);
        let q = Vector3::new(2.0, 0.0, 0.0);
        assert!(wrap_cylinder(&p, &q, None, 0.5).is_none());
        assert!(wrap_sphere(&p, &q, None, 0.5).is_none());
    }

    #[test]
    fn sphere_wrap_is_a_great_circle() {
        let (r, d) = (0.5, 2.0);
        let p = Vector3::new(-d, 0.0, 0.3);
        let q = Vector3::new(d, 0.0, 0.3);
        // The plane through the centre, P and Q; P and Q are at distance sqrt(d^2 + 0.09) and
        // subtend the angle between them.
        let w = wrap_sphere(&p, &q, None, r).expect("wraps");
        let lp = p.norm();
        let ang = p.angle(&q);
        let expected = 2.0 * (lp * lp - r * r).sqrt() + r * (ang - 2.0 * (r / lp).acos());
        assert!((path_len(&p, &q, &w) - expected).abs() < 1e-12);
        assert!((w.t1.norm() - r).abs() < 1e-12 && (w.t2.norm() - r).abs() < 1e-12);
    }

    #[test]
    fn wrapped_path_is_never_shorter_than_the_chord() {
        let mut s = 0.3f64;
        for _ in 0..200 {
            s = (s * 9301.0 + 49297.0) % 233280.0;
            let u = s / 233280.0;
            let p = Vector3::new(-1.0 - u, 0.2 * (u - 0.5), u);
            let q = Vector3::new(1.0 + u, -0.3 * u, -u);
            if let Some(w) = wrap_cylinder(&p, &q, None, 0.4) {
                assert!(path_len(&p, &q, &w) >= (q - p).norm() - 1e-12);
            }
        }
    }

    /// The half angle's sine and cosine from the chord are those of `sin_cos` to a few units in
    /// the last place, and its order is that of the angles, at every angle from no turn to a
    /// full one, the ends and half a turn included.
    #[test]
    fn half_angles_from_the_chord_match_the_trigonometric_ones() {
        let dir = |t: f64| Vector2::new(t.cos(), t.sin());
        let mut angles: Vec<f64> = (0..2000)
            .map(|k| k as f64 * std::f64::consts::TAU / 2000.0)
            .collect();
        let pi = std::f64::consts::PI;
        angles.extend([
            1e-9,
            1e-5,
            pi - 1e-9,
            pi + 1e-9,
            std::f64::consts::TAU - 1e-9,
        ]);
        let mut seen: Vec<(f64, f64)> = Vec::new();
        for (k, &theta) in angles.iter().enumerate() {
            // Start directions spread around the circle.
            let a = dir(0.37 * k as f64);
            let b = nalgebra::Rotation2::new(theta) * a;
            let h = HalfAngle::new(&a, &b);
            let angle = ccw_angle(&a, &b);
            let (sin, cos) = (0.5 * angle).sin_cos();
            assert!(
                (h.sin - sin).abs() < 1e-15,
                "sin at {theta}: {} vs {sin}",
                h.sin
            );
            assert!(
                (h.cos - cos).abs() < 1e-15,
                "cos at {theta}: {} vs {cos}",
                h.cos
            );
            seen.push((angle, h.order()));
        }
        seen.sort_by(|x, y| x.0.total_cmp(&y.0));
        for pair in seen.windows(2) {
            let ((a0, k0), (a1, k1)) = (pair[0], pair[1]);
            assert!(
                a1 - a0 < 1e-12 || k1 > k0,
                "angles {a0} < {a1} ordered {k0} >= {k1}"
            );
        }
    }
}
