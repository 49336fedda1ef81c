//! FDAT's approach: the reference it tracks on the way to the target (docs/model.md, FDAT).
//!
//! Asked to close a step change of target at its time constant, FDAT's one-step QP drives the
//! muscles hard at first and then cannot take the activation back fast enough (deactivation takes
//! tens of milliseconds): in extension the trunk overshoots by up to 20 degrees. So FDAT tracks a
//! minimum-jerk blend from the pose where its tracking started to the target over
//! `approach_time` seconds, and the target itself after that:
//!
//! ```text
//! x = (t + h - t0) / T,   s(x) = 10 x^3 - 15 x^4 + 6 x^5   (s, s' and s'' vanish at both ends)
//! q_ref = exp(s log(q* q0^-1)) q0,   omega_ref = (ds/dt) log(q* q0^-1)     (orientations)
//! p_ref = p0 + s (p* - p0),          v_ref = (ds/dt) (p* - p0)             (positions)
//! ```
//!
//! evaluated at the end of the coming step (`t + h`), with `t0` and the poses `q0`, `p0` those of
//! the first FDAT step after a reset or a state change.

use nalgebra::{UnitQuaternion, Vector3};

use crate::data::Data;
use crate::kinematics::Pose;
use crate::model::BodyId;

/// The reference's phase at one step: where the blend stands and how fast it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    /// Every body's pose where tracking started.
    pub origin: Vec<Pose>,
    /// Blend from the origin (0) to the target (1).
    pub s: f64,
    /// Its rate, 1/s.
    pub s_dot: f64,
}

/// The minimum-jerk blend `s(x)` and its slope `ds/dx` on `x` in [0, 1] (clamped outside).
pub fn min_jerk(x: f64) -> (f64, f64) {
    let x = x.clamp(0.0, 1.0);
    let x2 = x * x;
    (
        x2 * x * (10.0 - 15.0 * x + 6.0 * x2),
        30.0 * x2 * (1.0 - x) * (1.0 - x),
    )
}

impl Approach {
    /// The reference orientation of `body` on its way to `target` and its angular velocity
    /// (world frame, rad/s).
    pub fn orientation(
        &self,
        body: BodyId,
        target: &UnitQuaternion<f64>,
    ) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let q0 = self.origin[body.0].rotation;
        let delta = (target * q0.inverse()).scaled_axis();
        (
            UnitQuaternion::from_scaled_axis(delta * self.s) * q0,
            delta * self.s_dot,
        )
    }

    /// The reference position of `body`'s centre on its way to `target` and its velocity.
    pub fn position(&self, body: BodyId, target: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let p0 = self.origin[body.0].position;
        let delta = target - p0;
        (p0 + delta * self.s, delta * self.s_dot)
    }
}

/// Where the reference started: kept by the tracker between steps.
#[derive(Debug, Clone, Default)]
pub struct ApproachStart {
    start: Option<(f64, Vec<Pose>)>,
}

impl ApproachStart {
    /// Forget the start (on reset or a state change): the next step starts a new approach.
    pub fn clear(&mut self) {
        self.start = None;
    }

    /// The reference's phase for the step from `data.time` to `data.time + h`, starting the
    /// approach here if none is under way; `None` once it has ended (or with `duration` 0): the
    /// target itself is tracked.
    pub fn phase(&mut self, data: &Data, duration: f64, h: f64) -> Option<Approach> {
        if duration <= 0.0 {
            return None;
        }
        let (t0, origin) = self
            .start
            .get_or_insert_with(|| (data.time, data.poses.clone()));
        let x = (data.time + h - *t0) / duration;
        if x >= 1.0 {
            return None;
        }
        let (s, ds) = min_jerk(x);
        Some(Approach {
            origin: origin.clone(),
            s,
            s_dot: ds / duration,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blend_starts_and_ends_at_rest() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        let (s, ds) = min_jerk(1.0);
        assert!((s - 1.0).abs() < 1e-15 && ds.abs() < 1e-15);
        assert_eq!(min_jerk(2.0), min_jerk(1.0));
        // Symmetric about the middle, where it is fastest (15/8).
        let (s, ds) = min_jerk(0.5);
        assert!((s - 0.5).abs() < 1e-15 && (ds - 1.875).abs() < 1e-12);
        // The slope is the derivative of the value.
        for i in 1..100 {
            let x = i as f64 / 100.0;
            let e = 1e-6;
            let fd = (min_jerk(x + e).0 - min_jerk(x - e).0) / (2.0 * e);
            assert!((fd - min_jerk(x).1).abs() < 1e-8, "x {x}");
        }
    }

    #[test]
    fn the_reference_runs_from_the_origin_to_the_target() {
        let q0 = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let target = UnitQuaternion::from_euler_angles(-0.3, 0.4, 0.5);
        let p0 = Vector3::new(0.1, 0.2, 0.3);
        let origin = vec![Pose::new(p0, q0)];
        let at = |s, s_dot| Approach {
            origin: origin.clone(),
            s,
            s_dot,
        };
        let (q, w) = at(0.0, 0.0).orientation(BodyId(0), &target);
        assert!(q.angle_to(&q0) < 1e-12 && w.norm() == 0.0);
        let (q, _) = at(1.0, 0.0).orientation(BodyId(0), &target);
        assert!(q.angle_to(&target) < 1e-12);
        // Along the way: the angular velocity is the rate of the reference orientation.
        let (e, rate) = (1e-6, 2.0);
        let (qa, w) = at(0.4, rate).orientation(BodyId(0), &target);
        let (qb, _) = at(0.4 + e * rate, rate).orientation(BodyId(0), &target);
        let fd = (qb * qa.inverse()).scaled_axis() / e;
        assert!((fd - w).norm() < 1e-6, "{fd} vs {w}");
        let pt = Vector3::new(-0.1, 0.0, 0.5);
        let (p, v) = at(0.25, 4.0).position(BodyId(0), &pt);
        assert!((p - (p0 + (pt - p0) * 0.25)).norm() < 1e-15);
        assert!((v - (pt - p0) * 4.0).norm() < 1e-15);
    }
}
